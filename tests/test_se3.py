"""Invariants and reference values of ``auv_msgs_py.se3`` (MATH.md; paper (2), (3), Theorem 1).

Reference rotations come from ``scipy.spatial.transform.Rotation``; the screw-motion value is the
closed form of a quarter circle (radius ``|v| / theta``).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from auv_msgs_py import se3

PI = np.pi
EXAMPLES = settings(max_examples=300, deadline=None)

# Angle regimes: exactly zero, inside the Taylor-series range, across the series threshold (0.5),
# across the log branch switch (pi/2), and up to pi - 1e-6 (MATH.md accuracy target).
ANGLES = st.one_of(
    st.just(0.0),
    st.floats(1e-300, 1e-12),
    st.floats(1e-12, 1e-4),
    st.floats(1e-4, 0.5),
    st.floats(0.49, 0.51),
    st.floats(PI / 2 - 1e-3, PI / 2 + 1e-3),
    st.floats(0.5, PI - 1e-3),
    st.floats(PI - 1e-3, PI - 1e-6),
    st.just(PI - 1e-6),
)
COMPONENT = st.floats(-10.0, 10.0, allow_nan=False)


@st.composite
def unit_vectors(draw):
    a = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(3)])
    n = np.linalg.norm(a)
    if n < 1e-3:
        a, n = np.array([0.0, 0.0, 1.0]), 1.0
    return a / n


@st.composite
def rotvecs(draw, angles=ANGLES):
    return draw(angles) * draw(unit_vectors())


@st.composite
def twists(draw, angles=ANGLES):
    v = np.array([draw(COMPONENT) for _ in range(3)])
    return np.concatenate([v, draw(rotvecs(angles))])


@st.composite
def poses(draw):
    return se3.exp(draw(twists(st.floats(0.0, PI))))


def _orth_error(R):
    return np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max()


# ---------------------------------------------------------------------------------------------
# exp / log

@EXAMPLES
@given(twists())
def test_log_exp_round_trip(xi):
    assert np.abs(se3.log(se3.exp(xi)) - xi).max() <= 1e-12


@EXAMPLES
@given(twists())
def test_exp_is_on_the_group(xi):
    T = se3.exp(xi)
    R = T[:3, :3]
    assert _orth_error(R) <= 1e-15
    assert abs(np.linalg.det(R) - 1.0) <= 1e-15
    assert np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0])


def test_exp_on_group_in_batch_near_pi():
    # The worst case of plain Rodrigues (|R^T R - I| about 2.5e-15 before the polishing step).
    rng = np.random.default_rng(7)
    axis = rng.normal(size=(20000, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    theta = rng.uniform(1.5, PI, 20000)
    xi = np.concatenate([rng.normal(size=(20000, 3)), axis * theta[:, None]], axis=1)
    assert _orth_error(se3.exp(xi)[:, :3, :3]) <= 1e-15
    assert _orth_error(se3.so3_exp(xi[:, 3:])) <= 1e-15


@EXAMPLES
@given(poses())
def test_exp_log_round_trip_on_poses(T):
    assert np.abs(se3.exp(se3.log(T)) - T).max() <= 1e-13


def test_log_at_exactly_pi_gives_a_valid_logarithm():
    for axis in np.eye(3).tolist() + [[1.0, 1.0, 0.0], [1.0, -2.0, 3.0]]:
        a = np.asarray(axis) / np.linalg.norm(axis)
        T = se3.exp(np.concatenate([[0.3, -0.2, 1.0], PI * a]))
        xi = se3.log(T)
        assert abs(np.linalg.norm(xi[3:]) - PI) <= 1e-12
        assert np.abs(se3.exp(xi) - T).max() <= 1e-13


def test_exp_reference_values():
    # Pure rotation: exp of (0, 0, 0, 0, 0, pi/2) is Rz(pi/2).
    T = se3.exp([0, 0, 0, 0, 0, PI / 2])
    np.testing.assert_allclose(T[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=3e-16)
    np.testing.assert_array_equal(T[:3, 3], 0.0)
    # Screw motion: surge 1 m/s while turning pi/2 rad about z drives a quarter circle of radius
    # 2/pi, ending at (2/pi, 2/pi, 0) heading along +y.
    T = se3.exp([1, 0, 0, 0, 0, PI / 2])
    np.testing.assert_allclose(T[:3, 3], [2 / PI, 2 / PI, 0.0], atol=3e-16)
    np.testing.assert_allclose(T[:3, 0], [0.0, 1.0, 0.0], atol=3e-16)
    # Pure translation.
    np.testing.assert_array_equal(se3.exp([1.5, -2, 3, 0, 0, 0]), se3.make_pose(np.eye(3), [1.5, -2, 3]))


def test_exp_is_continuous_across_the_series_threshold():
    a = np.array([0.36, -0.48, 0.8])
    v = np.array([1.0, 2.0, -3.0])
    below = se3.exp(np.concatenate([v, np.nextafter(0.5, 0.0) * a]))
    above = se3.exp(np.concatenate([v, 0.5 * a]))
    assert np.abs(below - above).max() <= 1e-15


@EXAMPLES
@given(twists(st.floats(0.0, 2 * PI - 0.5)))  # V is singular at 2 pi
def test_left_jacobian_inverse(xi):
    w = xi[3:]
    V = se3.so3_left_jacobian(w)
    assert np.abs(V @ se3.so3_left_jacobian_inverse(w) - np.eye(3)).max() <= 1e-11


@settings(max_examples=50, deadline=None)
@given(rotvecs(st.floats(0.0, PI)))
def test_left_jacobian_is_the_average_rotation(w):
    # V(w) = int_0^1 exp(s skew(w)) ds (MATH.md's V matrix); Gauss-Legendre is exact to 1e-15 here.
    s, wts = np.polynomial.legendre.leggauss(20)
    s, wts = 0.5 * (s + 1.0), 0.5 * wts
    V = np.einsum('k,kij->ij', wts, se3.so3_exp(s[:, None] * w))
    assert np.abs(V - se3.so3_left_jacobian(w)).max() <= 1e-14


# ---------------------------------------------------------------------------------------------
# Adjoints

@EXAMPLES
@given(poses(), poses())
def test_Ad_is_a_homomorphism(A, B):
    lhs = se3.Ad(se3.compose(A, B))
    rhs = se3.Ad(A) @ se3.Ad(B)
    assert np.abs(lhs - rhs).max() <= 1e-12 * (1 + np.abs(lhs).max())


@EXAMPLES
@given(poses(), twists())
def test_Ad_conjugates_hat(T, xi):
    lhs = se3.hat(se3.Ad(T) @ xi)
    rhs = T @ se3.hat(xi) @ se3.inverse(T)
    assert np.abs(lhs - rhs).max() <= 1e-12 * (1 + np.abs(rhs).max())


@EXAMPLES
@given(poses(), twists(st.floats(0.0, 3.0)))
def test_exp_commutes_with_conjugation(g, xi):
    lhs = se3.exp(se3.Ad(g) @ xi)
    rhs = g @ se3.exp(xi) @ se3.inverse(g)
    assert np.abs(lhs - rhs).max() <= 1e-11 * (1 + np.abs(rhs).max())


@EXAMPLES
@given(twists(), twists())
def test_ad_is_the_lie_bracket(xi, eta):
    X, Y = se3.hat(xi), se3.hat(eta)
    np.testing.assert_allclose(se3.hat(se3.ad(xi) @ eta), X @ Y - Y @ X, rtol=0, atol=1e-12)


@EXAMPLES
@given(poses(), poses(), twists())
def test_coadjoint_is_a_left_action(A, B, mu):
    lhs = se3.coadjoint(se3.compose(A, B), mu)
    rhs = se3.coadjoint(A, se3.coadjoint(B, mu))
    assert np.abs(lhs - rhs).max() <= 1e-11 * (1 + np.abs(rhs).max())


@EXAMPLES
@given(poses(), twists(), twists())
def test_coadjoint_preserves_the_pairing(T, mu, xi):
    # <Ad*_T mu, Ad_T xi> = <mu, xi>: the coadjoint action is dual to the adjoint one.
    lhs = se3.coadjoint(T, mu) @ (se3.Ad(T) @ xi)
    assert abs(lhs - mu @ xi) <= 1e-10 * (1 + np.abs(mu).max() * np.abs(xi).max())


def test_coadjoint_gives_the_papers_costate_update():
    # Theorem 1: mu_{k+1} = Ad_{exp(h xi)}^T mu_k = coadjoint(exp(-h xi), mu_k).
    xi = np.array([1.0, 0.1, -0.2, 0.3, 0.5, -0.4])
    mu = np.array([0.2, -1.0, 0.5, 0.1, 0.3, 0.7])
    h = 0.05
    np.testing.assert_allclose(se3.coadjoint(se3.exp(-h * xi), mu), se3.Ad(se3.exp(h * xi)).T @ mu,
                               rtol=0, atol=1e-15)


# ---------------------------------------------------------------------------------------------
# Rotations against scipy

@EXAMPLES
@given(rotvecs(st.floats(0.0, PI)))
def test_so3_exp_matches_scipy(w):
    np.testing.assert_allclose(se3.so3_exp(w), Rotation.from_rotvec(w).as_matrix(), rtol=0, atol=1e-15)


@EXAMPLES
@given(rotvecs(st.floats(0.0, PI - 1e-6)))
def test_so3_log_matches_scipy(w):
    R = Rotation.from_rotvec(w).as_matrix()
    np.testing.assert_allclose(se3.so3_log(R), Rotation.from_matrix(R).as_rotvec(), rtol=0, atol=1e-9)
    np.testing.assert_allclose(se3.so3_log(R), w, rtol=0, atol=1e-9)


@EXAMPLES
@given(rotvecs(st.floats(0.0, PI)))
def test_quaternions_match_scipy(w):
    rot = Rotation.from_rotvec(w)
    q = se3.rotmat_to_quat(rot.as_matrix())
    q_ref = rot.as_quat()  # scipy's order is (x, y, z, w), as ROS
    q_ref = q_ref if q_ref[3] >= 0 else -q_ref
    if abs(q_ref[3]) < 1e-12:  # w = 0: q and -q are both canonical
        q_ref = q_ref * np.sign(q_ref @ q)
    np.testing.assert_allclose(q, q_ref, rtol=0, atol=1e-15)
    assert q[3] >= 0.0
    np.testing.assert_allclose(se3.quat_to_rotmat(q_ref), rot.as_matrix(), rtol=0, atol=1e-15)


@EXAMPLES
@given(st.floats(-PI, PI), st.floats(-PI / 2 + 1e-3, PI / 2 - 1e-3), st.floats(-PI, PI))
def test_rpy_matches_scipy_zyx(phi, theta, psi):
    # Fossen's R = Rz(psi) Ry(theta) Rx(phi) is scipy's intrinsic 'ZYX' sequence (psi, theta, phi).
    rot = Rotation.from_euler('ZYX', [psi, theta, phi])
    R = se3.rpy_to_rotmat([phi, theta, psi])
    np.testing.assert_allclose(R, rot.as_matrix(), rtol=0, atol=1e-15)
    np.testing.assert_allclose(se3.rotmat_to_rpy(R), [phi, theta, psi], rtol=0, atol=1e-9)


@EXAMPLES
@given(st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4))
def test_quaternion_round_trips(q):
    q = np.asarray(q)
    n = np.linalg.norm(q)
    if n < 1e-3:
        q, n = np.array([0.0, 0.0, 0.0, 1.0]), 1.0
    q = q / n
    R = se3.quat_to_rotmat(q)
    assert _orth_error(R) <= 1.5e-15  # the quaternion formula itself (a few ulp), not exp
    q2 = se3.rotmat_to_quat(R)
    sign = 1.0 if q2 @ q >= 0 else -1.0
    np.testing.assert_allclose(q2, sign * q, rtol=0, atol=1e-15)
    np.testing.assert_allclose(se3.quat_to_rotmat(q2), R, rtol=0, atol=1e-15)


def test_quaternion_reference_values():
    # ROS order (x, y, z, w): a quarter turn about z is (0, 0, sin(pi/4), cos(pi/4)).
    s = np.sqrt(0.5)
    np.testing.assert_allclose(se3.rotmat_to_quat(se3.so3_exp([0, 0, PI / 2])), [0, 0, s, s], atol=3e-16)
    np.testing.assert_array_equal(se3.rotmat_to_quat(np.eye(3)), [0, 0, 0, 1])
    np.testing.assert_array_equal(se3.quat_to_rotmat([1.0, 0, 0, 0]), np.diag([1.0, -1.0, -1.0]))


# ---------------------------------------------------------------------------------------------
# Batching and the typed API

def _looped(f, *arrays, core_ndims):
    batch = arrays[0].shape[:arrays[0].ndim - core_ndims[0]]
    out = [f(*(a[idx] for a in arrays)) for idx in np.ndindex(batch)]
    return np.stack(out).reshape(batch + np.shape(out[0]))


@pytest.mark.parametrize('func, ndims', [
    (se3.exp, (1,)), (se3.log, (2,)), (se3.hat, (1,)), (se3.vee, (2,)), (se3.Ad, (2,)), (se3.ad, (1,)),
    (se3.inverse, (2,)), (se3.compose, (2, 2)), (se3.coadjoint, (2, 1)), (se3.act, (2, 1)),
    (se3.so3_exp, (1,)), (se3.so3_log, (2,)), (se3.so3_left_jacobian, (1,)),
    (se3.so3_left_jacobian_inverse, (1,)), (se3.quat_to_rotmat, (1,)), (se3.rotmat_to_quat, (2,)),
    (se3.rpy_to_rotmat, (1,)), (se3.rotmat_to_rpy, (2,)),
])
def test_batched_equals_looped(func, ndims):
    rng = np.random.default_rng(3)
    batch = (3, 4)
    xi = rng.normal(size=batch + (6,)) * np.array([2, 2, 2, 1, 1, 1])
    xi[0, 0, 3:] *= 1e-9                                   # series branch
    xi[1, 1, 3:] *= (PI - 1e-7) / np.linalg.norm(xi[1, 1, 3:])  # near-pi branch
    T = se3.exp(xi)
    q = rng.normal(size=batch + (4,))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    by_name = {
        se3.exp: (xi,), se3.log: (T,), se3.hat: (xi,), se3.vee: (se3.hat(xi),), se3.Ad: (T,),
        se3.ad: (xi,), se3.inverse: (T,), se3.compose: (T, T[::-1, ::-1]), se3.coadjoint: (T, xi),
        se3.act: (T, xi[..., :3]), se3.so3_exp: (xi[..., 3:],), se3.so3_log: (T[..., :3, :3],),
        se3.so3_left_jacobian: (xi[..., 3:],), se3.so3_left_jacobian_inverse: (xi[..., 3:],),
        se3.quat_to_rotmat: (q,), se3.rotmat_to_quat: (T[..., :3, :3],),
        se3.rpy_to_rotmat: (xi[..., 3:],), se3.rotmat_to_rpy: (T[..., :3, :3],),
    }
    args = by_name[func]
    batched = func(*args)
    looped = _looped(func, *args, core_ndims=ndims)
    assert batched.shape == looped.shape
    np.testing.assert_allclose(batched, looped, rtol=0, atol=1e-14)


def test_hat_vee_skew_exact():
    xi = np.array([1.0, -2.0, 3.5, 0.25, -0.5, 4.0])
    np.testing.assert_array_equal(se3.vee(se3.hat(xi)), xi)
    a, b = np.array([1.0, 2.0, 3.0]), np.array([-4.0, 0.5, 2.0])
    np.testing.assert_array_equal(se3.skew(a) @ b, np.cross(a, b))
    np.testing.assert_array_equal(se3.unskew(se3.skew(a)), a)


def test_inverse_is_exact_on_rotation_and_matches_linalg():
    T = se3.exp([1.0, -2.0, 0.5, 0.3, -1.2, 2.0])
    Ti = se3.inverse(T)
    np.testing.assert_array_equal(Ti[:3, :3], T[:3, :3].T)
    np.testing.assert_allclose(Ti, np.linalg.inv(T), rtol=0, atol=1e-14)
    np.testing.assert_allclose(se3.compose(T, Ti), np.eye(4), rtol=0, atol=1e-15)


def test_se3_class_api():
    xi1 = np.array([1.0, 0.2, -0.3, 0.1, 0.4, -0.7])
    xi2 = np.array([-0.5, 1.0, 0.3, 2.0, -0.1, 0.2])
    A, B = se3.SE3.exp(xi1), se3.SE3.exp(xi2)
    np.testing.assert_array_equal(A.matrix, se3.exp(xi1))
    np.testing.assert_allclose(A.log(), xi1, rtol=0, atol=1e-14)
    np.testing.assert_array_equal((A @ B).matrix, se3.compose(A.matrix, B.matrix))
    np.testing.assert_allclose((A.inverse() @ A).matrix, np.eye(4), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(A.adjoint(), se3.Ad(A.matrix))
    p = np.array([0.5, -1.0, 2.0])
    np.testing.assert_allclose(A @ p, A.rotation @ p + A.translation, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(A.rotation, A.matrix[:3, :3])
    np.testing.assert_array_equal(A.translation, A.matrix[:3, 3])
    q = A.quat_xyzw()
    np.testing.assert_allclose(se3.SE3.from_quat_translation(q, A.translation).matrix, A.matrix, atol=1e-15)
    np.testing.assert_allclose(se3.SE3.from_rpy_translation(A.rpy(), A.translation).matrix, A.matrix,
                               atol=1e-15)
    np.testing.assert_array_equal(se3.SE3.from_rotation_translation(A.rotation, A.translation).matrix, A.matrix)
    ident = se3.SE3.identity((2, 3))
    assert ident.matrix.shape == (2, 3, 4, 4)
    np.testing.assert_array_equal(ident.matrix[1, 2], np.eye(4))
    # Batched values compose elementwise.
    batch = se3.SE3.exp(np.stack([xi1, xi2]))
    np.testing.assert_allclose((batch @ batch.inverse()).matrix, np.broadcast_to(np.eye(4), (2, 4, 4)),
                               atol=1e-15)
    np.testing.assert_allclose(batch.log(), np.stack([xi1, xi2]), atol=1e-14)


@pytest.mark.parametrize('scale', [1e-3, 0.2, 2.0])
def test_uniform_batches_take_the_same_values(scale):
    # Batches whose angles are all below (or all above) the series threshold, or all below pi/2
    # for log, skip the other branch; they must agree with the element-by-element results.
    rng = np.random.default_rng(11)
    xi = rng.normal(size=(50, 6))
    xi[:, 3:] *= scale / np.linalg.norm(xi[:, 3:], axis=1, keepdims=True)
    T = se3.exp(xi)
    for k in range(len(xi)):
        np.testing.assert_allclose(T[k], se3.exp(xi[k]), rtol=0, atol=1e-15)
        np.testing.assert_allclose(se3.so3_exp(xi[:, 3:])[k], se3.so3_exp(xi[k, 3:]), rtol=0, atol=1e-15)
    np.testing.assert_allclose(se3.log(T), xi, rtol=0, atol=1e-13)
    np.testing.assert_allclose(se3.log(T), np.stack([se3.log(t) for t in T]), rtol=0, atol=1e-15)
