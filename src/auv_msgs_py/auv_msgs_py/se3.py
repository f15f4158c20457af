"""SE(3) and se(3) in closed form: the single home of the suite's Lie group maths.

Conventions (``docs/MATH.md``):

* A pose is the 4x4 matrix ``g = [[R, r], [0, 1]]``, ``R`` body-to-world, ``r`` the position
  of the body origin in the world frame (NED in this suite).
* A twist is ``xi = (v, w)`` in R^6, linear part first (Fossen's ``nu = [u, v, w, p, q, r]``).
  ``hat(xi) = [[skew(w), v], [0, 0]]``.  Kinematics: ``g' = g hat(xi)`` (paper (2), (8)).
* A costate / wrench is a dual vector ``mu = (mu_v, mu_w)`` paired with twists by the dot product.

Every function accepts a leading batch shape: a twist array of shape ``(..., 6)``, a pose array of
shape ``(..., 4, 4)``.  Near ``theta = 0`` the trigonometric coefficients are evaluated from their
Taylor series, and ``log`` has a dedicated branch for ``theta`` near ``pi``, so that the round trip
``log(exp(xi)) = xi`` holds to about 1e-15 (absolute) up to ``theta = pi - 1e-6``.  ``exp`` and
``so3_exp`` end with one Newton-Schulz step, so that ``max |R^T R - I| <= 1e-15`` (plain Rodrigues
leaves about 2.5e-15 near pi).  Batches are computed entry by entry (elementwise numpy, no stacked
3x3 matmuls); a single twist, pose or rotation goes through the unbatched Python-float paths at
the end of the module (same formulas; tests/test_se3.py checks batched against looped results).

The typed wrapper :class:`SE3` follows the spirit of ``jaxlie``: ``SE3.exp(xi)``, ``T.log()``,
``T1 @ T2``, ``T.inverse()``, ``T.adjoint()``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    'SE3', 'skew', 'unskew', 'hat', 'vee', 'so3_exp', 'so3_log', 'so3_left_jacobian',
    'so3_left_jacobian_inverse', 'exp', 'log', 'compose', 'inverse', 'act', 'Ad', 'ad',
    'coadjoint', 'make_pose', 'rotation', 'translation', 'quat_to_rotmat', 'rotmat_to_quat',
    'rpy_to_rotmat', 'rotmat_to_rpy', 'rotation_angle',
]

# Below this angle the coefficients come from their Taylor series (see _coefficients).
_SERIES_THETA = 0.5
# Above this angle log takes the symmetric-part branch (robust near theta = pi).
_LOG_PI_BRANCH = np.pi / 2


def skew(w: np.ndarray) -> np.ndarray:
    """Skew matrix ``skew(w) a = w x a``; shape ``(..., 3) -> (..., 3, 3)``."""
    w = np.asarray(w, dtype=float)
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1] = -w[..., 2]
    out[..., 0, 2] = w[..., 1]
    out[..., 1, 0] = w[..., 2]
    out[..., 1, 2] = -w[..., 0]
    out[..., 2, 0] = -w[..., 1]
    out[..., 2, 1] = w[..., 0]
    return out


def unskew(W: np.ndarray) -> np.ndarray:
    """Inverse of :func:`skew` (antisymmetric part); shape ``(..., 3, 3) -> (..., 3)``."""
    W = np.asarray(W, dtype=float)
    return 0.5 * np.stack([W[..., 2, 1] - W[..., 1, 2],
                           W[..., 0, 2] - W[..., 2, 0],
                           W[..., 1, 0] - W[..., 0, 1]], axis=-1)


def hat(xi: np.ndarray) -> np.ndarray:
    """se(3) matrix of a twist ``xi = (v, w)`` (MATH.md, paper (3)); ``(..., 6) -> (..., 4, 4)``."""
    xi = np.asarray(xi, dtype=float)
    out = np.zeros(xi.shape[:-1] + (4, 4))
    out[..., :3, :3] = skew(xi[..., 3:])
    out[..., :3, 3] = xi[..., :3]
    return out


def vee(X: np.ndarray) -> np.ndarray:
    """Inverse of :func:`hat`; ``(..., 4, 4) -> (..., 6)``."""
    X = np.asarray(X, dtype=float)
    return np.concatenate([X[..., :3, 3], unskew(X[..., :3, :3])], axis=-1)


def _series(t2: np.ndarray, coeffs: tuple[float, ...]) -> np.ndarray:
    """Evaluate ``sum_k coeffs[k] t2**k`` by Horner's rule."""
    acc = np.full_like(t2, coeffs[-1])
    for c in coeffs[-2::-1]:
        acc = acc * t2 + c
    return acc


def _fact(n: int) -> float:
    out = 1.0
    for k in range(2, n + 1):
        out *= k
    return out


# Taylor coefficients in theta^2 (enough terms for 1e-17 truncation error below theta = 0.5).
_A_SERIES = tuple((-1) ** k / _fact(2 * k + 1) for k in range(9))   # sin t / t
_B_SERIES = tuple((-1) ** k / _fact(2 * k + 2) for k in range(9))   # (1 - cos t) / t^2
_C_SERIES = tuple((-1) ** k / _fact(2 * k + 3) for k in range(9))   # (t - sin t) / t^3
# (1 - (t/2) cot(t/2)) / t^2 = sum_k |B_{2k+2}| t^{2k} / (2k+2)!  (Bernoulli numbers)
_D_SERIES = (1 / 12, 1 / 720, 1 / 30240, 1 / 1209600, 1 / 47900160, 691 / 1307674368000 / 1,
             1 / 74724249600 / 1, 3617 / 10670622842880000)


def _coefficients(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``A = sin t/t``, ``B = (1 - cos t)/t^2``, ``C = (t - sin t)/t^3`` without cancellation."""
    small = theta < _SERIES_THETA
    t2 = theta * theta
    # Evaluate only the branches the batch needs (a planner's steps are all small, for instance).
    if small.all():
        return _series(t2, _A_SERIES), _series(t2, _B_SERIES), _series(t2, _C_SERIES)
    t = np.where(small, 1.0, theta)
    s, c = np.sin(t), np.cos(t)
    A, B, C = s / t, (1.0 - c) / (t * t), (t - s) / (t * t * t)
    if not small.any():
        return A, B, C
    return (np.where(small, _series(t2, _A_SERIES), A), np.where(small, _series(t2, _B_SERIES), B),
            np.where(small, _series(t2, _C_SERIES), C))


def _polish_rotation(E: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """One Newton-Schulz step ``E <- E (3 I - E^T E) / 2`` towards the nearest rotation.

    Rodrigues' formula in floating point leaves ``|E^T E - I|`` at about 2.5e-15 for angles
    near pi (the ``B W^2`` term has entries of size 2 whose rounding does not cancel); one step
    brings it to round-off (about 4e-16) and also halves the error against the exact matrix.
    Below the series threshold the formula is already at round-off and is left untouched.
    """
    err = np.swapaxes(E, -1, -2) @ E - np.eye(3)
    return E - np.where((theta >= _SERIES_THETA)[..., None, None], 0.5 * (E @ err), 0.0)


# Batched kernels written entry by entry: on a batch of 3x3 matrices numpy's stacked matmul costs
# about 50 ns per matrix (and several times that with a transposed operand), an elementwise
# operation about 0.5 ns per element, so Rodrigues and the polishing step cost far less this way
# (benchmarks/se3.py).  The arithmetic is that of the matrix forms above, term for term.

def _rotation_entries(x, y, z, theta, A, B) -> list:
    """``I + A W + B W^2`` (``W^2 = w w^T - |w|^2 I``) then :func:`_polish_rotation`, as 9 arrays."""
    xx, yy, zz = x * x, y * y, z * z
    Bxy, Bxz, Byz = B * (x * y), B * (x * z), B * (y * z)
    Ax, Ay, Az = A * x, A * y, A * z
    e = (1.0 - B * (yy + zz), Bxy - Az, Bxz + Ay,
         Bxy + Az, 1.0 - B * (xx + zz), Byz - Ax,
         Bxz - Ay, Byz + Ax, 1.0 - B * (xx + yy))
    e00, e01, e02, e10, e11, e12, e20, e21, e22 = e
    # S = (E^T E - I) / 2 where polished, 0 below the series threshold; then E <- E - E S.
    h = np.where(theta >= _SERIES_THETA, 0.5, 0.0)
    s00 = h * (e00 * e00 + e10 * e10 + e20 * e20 - 1.0)
    s11 = h * (e01 * e01 + e11 * e11 + e21 * e21 - 1.0)
    s22 = h * (e02 * e02 + e12 * e12 + e22 * e22 - 1.0)
    s01 = h * (e00 * e01 + e10 * e11 + e20 * e21)
    s02 = h * (e00 * e02 + e10 * e12 + e20 * e22)
    s12 = h * (e01 * e02 + e11 * e12 + e21 * e22)
    S = ((s00, s01, s02), (s01, s11, s12), (s02, s12, s22))
    rows = ((e00, e01, e02), (e10, e11, e12), (e20, e21, e22))
    return [r[j] - (r[0] * S[0][j] + r[1] * S[1][j] + r[2] * S[2][j]) for r in rows for j in range(3)]


def _cross(ax, ay, az, bx, by, bz) -> tuple:
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


def rotation_angle(w: np.ndarray) -> np.ndarray:
    """``|w|`` over the last axis."""
    w = np.asarray(w, dtype=float)
    return np.sqrt(np.sum(w * w, axis=-1))


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula ``exp(skew(w))``; ``(..., 3) -> (..., 3, 3)``."""
    w = np.asarray(w, dtype=float)
    if w.shape == (3,):
        return np.array(so3_exp_single(w)).reshape(3, 3)   # no per-operation numpy overhead
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    theta = np.sqrt(x * x + y * y + z * z)
    A, B, _ = _coefficients(theta)
    return np.stack(_rotation_entries(x, y, z, theta, A, B), axis=-1).reshape(w.shape[:-1] + (3, 3))


def so3_left_jacobian(w: np.ndarray) -> np.ndarray:
    """Left Jacobian of SO(3), the ``V`` matrix of MATH.md; ``(..., 3) -> (..., 3, 3)``."""
    w = np.asarray(w, dtype=float)
    _, B, C = _coefficients(rotation_angle(w))
    W = skew(w)
    return np.eye(3) + B[..., None, None] * W + C[..., None, None] * (W @ W)


def so3_left_jacobian_inverse(w: np.ndarray) -> np.ndarray:
    """``V^-1 = I - W/2 + D W^2`` with ``D = (1 - (t/2) cot(t/2)) / t^2``; valid for ``|w| < 2 pi``."""
    w = np.asarray(w, dtype=float)
    theta = rotation_angle(w)
    small = theta < _SERIES_THETA
    t = np.where(small, 1.0, theta)
    D = np.where(small, _series(theta * theta, _D_SERIES),
                 (1.0 - 0.5 * t * np.sin(t) / (1.0 - np.cos(t))) / (t * t))
    W = skew(w)
    return np.eye(3) - 0.5 * W + D[..., None, None] * (W @ W)


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of ``R`` with ``|w| <= pi``; ``(..., 3, 3) -> (..., 3)``.

    The angle is ``atan2(|s|, (tr R - 1)/2)`` with ``s = unskew(R)`` (well conditioned everywhere);
    below ``pi/2`` the axis is ``s / sin(theta)``, above it the axis comes from the symmetric part
    ``(R + R^T)/2 - cos(theta) I = (1 - cos theta) a a^T``, which stays accurate up to ``pi``.
    """
    R = np.asarray(R, dtype=float)
    if R.shape == (3, 3):
        return np.array(so3_log_single(R))                  # no per-operation numpy overhead
    s = unskew(R)
    sin_t = rotation_angle(s)
    cos_t = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    theta = np.arctan2(sin_t, cos_t)
    # Branch 1: theta <= pi/2.  theta / sin(theta) = 1 + t^2/6 + 7 t^4/360 + ...
    small = theta < 1e-4
    ratio = np.where(small, 1.0 + theta * theta / 6.0,
                     theta / np.where(small, 1.0, sin_t))
    w_small = ratio[..., None] * s
    big = theta > _LOG_PI_BRANCH
    if not big.any():
        return w_small
    # Branch 2: theta > pi/2, axis from the symmetric part.
    S = 0.5 * (R + np.swapaxes(R, -1, -2)) - cos_t[..., None, None] * np.eye(3)
    diag = np.diagonal(S, axis1=-2, axis2=-1)
    k = np.argmax(diag, axis=-1)
    col = np.take_along_axis(S, k[..., None, None], axis=-1)[..., 0]
    dk = np.take_along_axis(diag, k[..., None], axis=-1)[..., 0]
    denom = np.sqrt(np.maximum(dk * (1.0 - cos_t), 1e-300))
    axis = col / denom[..., None]
    sign = np.where(np.sum(axis * s, axis=-1) < 0.0, -1.0, 1.0)
    w_big = (sign * theta)[..., None] * axis
    return np.where(big[..., None], w_big, w_small)


def make_pose(R: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Assemble ``[[R, r], [0, 1]]``; ``(..., 3, 3), (..., 3) -> (..., 4, 4)``."""
    R = np.asarray(R, dtype=float)
    r = np.asarray(r, dtype=float)
    shape = np.broadcast_shapes(R.shape[:-2], r.shape[:-1])
    out = np.zeros(shape + (4, 4))
    out[..., :3, :3] = R
    out[..., :3, 3] = r
    out[..., 3, 3] = 1.0
    return out


def rotation(T: np.ndarray) -> np.ndarray:
    """Rotation block of a pose."""
    return np.asarray(T)[..., :3, :3]


def translation(T: np.ndarray) -> np.ndarray:
    """Translation column of a pose."""
    return np.asarray(T)[..., :3, 3]


def exp(xi: np.ndarray) -> np.ndarray:
    """Closed-form exponential ``exp(hat(xi)) = [[E, V v], [0, 1]]`` (MATH.md; paper Thm 1).

    ``xi``: twist(s) ``(..., 6)`` = ``(v, w)``.  Returns poses ``(..., 4, 4)``.
    """
    xi = np.asarray(xi, dtype=float)
    if xi.shape == (6,):
        return exp_single(xi)                               # no per-operation numpy overhead
    vx, vy, vz, x, y, z = (xi[..., i] for i in range(6))
    theta = np.sqrt(x * x + y * y + z * z)
    A, B, C = _coefficients(theta)
    out = np.empty(xi.shape[:-1] + (4, 4))
    e = _rotation_entries(x, y, z, theta, A, B)
    # V v = v + B (w x v) + C w x (w x v)   (V = I + B W + C W^2)
    c = _cross(x, y, z, vx, vy, vz)
    d = _cross(x, y, z, *c)
    for i, vi in enumerate((vx, vy, vz)):
        out[..., i, 0], out[..., i, 1], out[..., i, 2] = e[3 * i], e[3 * i + 1], e[3 * i + 2]
        out[..., i, 3] = vi + B * c[i] + C * d[i]
    out[..., 3, :3] = 0.0
    out[..., 3, 3] = 1.0
    return out


def log(T: np.ndarray) -> np.ndarray:
    """Inverse of :func:`exp` with rotation angle in ``[0, pi]``; ``(..., 4, 4) -> (..., 6)``."""
    T = np.asarray(T, dtype=float)
    if T.shape == (4, 4):
        return np.array(log_single(T))                      # no per-operation numpy overhead
    w = so3_log(T[..., :3, :3])
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    t2 = x * x + y * y + z * z
    small = t2 < _SERIES_THETA * _SERIES_THETA
    t = np.where(small, 1.0, np.sqrt(t2))
    D = np.where(small, _series(t2, _D_SERIES), (1.0 - 0.5 * t * np.sin(t) / (1.0 - np.cos(t))) / (t * t))
    # V^-1 p = p - (w x p)/2 + D w x (w x p), as so3_left_jacobian_inverse(w) @ p
    px, py, pz = T[..., 0, 3], T[..., 1, 3], T[..., 2, 3]
    c = _cross(x, y, z, px, py, pz)
    d = _cross(x, y, z, *c)
    return np.stack([px - 0.5 * c[0] + D * d[0], py - 0.5 * c[1] + D * d[1], pz - 0.5 * c[2] + D * d[2],
                     x, y, z], axis=-1)


def compose(T1: np.ndarray, T2: np.ndarray) -> np.ndarray:
    """Group product ``T1 T2`` (broadcasting)."""
    return np.asarray(T1, dtype=float) @ np.asarray(T2, dtype=float)


def inverse(T: np.ndarray) -> np.ndarray:
    """``T^-1 = [[R^T, -R^T r], [0, 1]]``, exact (no matrix inversion)."""
    T = np.asarray(T, dtype=float)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_pose(Rt, -np.einsum('...ij,...j->...i', Rt, T[..., :3, 3]))


def act(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Apply a pose to points: ``R p + r``; ``(..., 4, 4), (..., 3) -> (..., 3)``."""
    T = np.asarray(T, dtype=float)
    return np.einsum('...ij,...j->...i', T[..., :3, :3], np.asarray(p, dtype=float)) + T[..., :3, 3]


def Ad(T: np.ndarray) -> np.ndarray:
    """Adjoint ``Ad_T = [[R, skew(r) R], [0, R]]`` on ``(v, w)``: ``hat(Ad_T xi) = T hat(xi) T^-1``."""
    T = np.asarray(T, dtype=float)
    R, r = T[..., :3, :3], T[..., :3, 3]
    out = np.zeros(T.shape[:-2] + (6, 6))
    out[..., :3, :3] = R
    out[..., 3:, 3:] = R
    out[..., :3, 3:] = skew(r) @ R
    return out


def ad(xi: np.ndarray) -> np.ndarray:
    """Small adjoint ``ad_xi = [[skew(w), skew(v)], [0, skew(w)]]``: ``ad_xi eta = [xi, eta]``."""
    xi = np.asarray(xi, dtype=float)
    W, Vh = skew(xi[..., 3:]), skew(xi[..., :3])
    out = np.zeros(xi.shape[:-1] + (6, 6))
    out[..., :3, :3] = W
    out[..., 3:, 3:] = W
    out[..., :3, 3:] = Vh
    return out


def coadjoint(T: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Coadjoint action ``Ad*_T mu = Ad_{T^-1}^T mu`` on dual vectors ``(..., 6)``.

    It is a left action (``Ad*_{T1 T2} = Ad*_{T1} Ad*_{T2}``).  The paper's costate update
    ``mu_{k+1} = Ad_{exp(h xi)}^T mu_k`` (Theorem 1) is ``coadjoint(exp(-h xi), mu_k)``.
    """
    return np.einsum('...ji,...j->...i', Ad(inverse(T)), np.asarray(mu, dtype=float))


# ---------------------------------------------------------------------------------------------
# Rotations: quaternions (ROS order x, y, z, w) and Fossen's zyx Euler angles.

def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` to rotation matrix; ``(..., 4) -> (..., 3, 3)``.

    The quaternion is used as given: callers check its norm (see ``conversions``).  The diagonal
    uses the homogeneous form ``(w^2 + x^2) - (y^2 + z^2)`` rather than ``1 - 2 (y^2 + z^2)``:
    it keeps the matrix -> quaternion -> matrix round trip below 1e-15 (about 9e-16, against
    1.3e-15 for the other form, measured over 2e5 random rotations).
    """
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz, ww = x * x, y * y, z * z, w * w
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = (ww + xx) - (yy + zz)
    out[..., 0, 1] = 2 * (x * y - z * w)
    out[..., 0, 2] = 2 * (x * z + y * w)
    out[..., 1, 0] = 2 * (x * y + z * w)
    out[..., 1, 1] = (ww + yy) - (xx + zz)
    out[..., 1, 2] = 2 * (y * z - x * w)
    out[..., 2, 0] = 2 * (x * z - y * w)
    out[..., 2, 1] = 2 * (y * z + x * w)
    out[..., 2, 2] = (ww + zz) - (xx + yy)
    return out


def rotmat_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix to unit quaternion ``(x, y, z, w)`` with ``w >= 0`` (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R, axis1=-2, axis2=-1)
    d = np.stack([R[..., 0, 0], R[..., 1, 1], R[..., 2, 2], tr], axis=-1)
    k = np.argmax(d, axis=-1)
    # Four candidate formulas; each is accurate when its pivot is the largest.
    qx = np.stack([1 + R[..., 0, 0] - R[..., 1, 1] - R[..., 2, 2],
                   R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0],
                   R[..., 2, 1] - R[..., 1, 2]], axis=-1)
    qy = np.stack([R[..., 0, 1] + R[..., 1, 0],
                   1 - R[..., 0, 0] + R[..., 1, 1] - R[..., 2, 2],
                   R[..., 1, 2] + R[..., 2, 1], R[..., 0, 2] - R[..., 2, 0]], axis=-1)
    qz = np.stack([R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1],
                   1 - R[..., 0, 0] - R[..., 1, 1] + R[..., 2, 2],
                   R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    qw = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                   R[..., 1, 0] - R[..., 0, 1], 1 + tr], axis=-1)
    cand = np.stack([qx, qy, qz, qw], axis=-2)
    q = np.take_along_axis(cand, k[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0.0, -q, q)


def rpy_to_rotmat(rpy: np.ndarray) -> np.ndarray:
    """Fossen's zyx Euler angles ``(phi, theta, psi)`` to ``R = Rz(psi) Ry(theta) Rx(phi)``."""
    rpy = np.asarray(rpy, dtype=float)
    cf, sf = np.cos(rpy[..., 0]), np.sin(rpy[..., 0])
    ct, st = np.cos(rpy[..., 1]), np.sin(rpy[..., 1])
    cp, sp = np.cos(rpy[..., 2]), np.sin(rpy[..., 2])
    out = np.empty(rpy.shape[:-1] + (3, 3))
    out[..., 0, 0] = cp * ct
    out[..., 0, 1] = -sp * cf + cp * st * sf
    out[..., 0, 2] = sp * sf + cp * cf * st
    out[..., 1, 0] = sp * ct
    out[..., 1, 1] = cp * cf + sf * st * sp
    out[..., 1, 2] = -cp * sf + st * sp * cf
    out[..., 2, 0] = -st
    out[..., 2, 1] = ct * sf
    out[..., 2, 2] = ct * cf
    return out


def rotmat_to_rpy(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rpy_to_rotmat` (display and the paper's ``S(P0)`` only)."""
    R = np.asarray(R, dtype=float)
    phi = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    theta = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    psi = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([phi, theta, psi], axis=-1)


# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SE3:
    """A pose (or a batch of poses) as a typed value, in the spirit of ``jaxlie.SE3``.

    ``matrix`` has shape ``(..., 4, 4)``.  ``T1 @ T2`` composes, ``T @ p`` maps points ``(..., 3)``.
    """

    matrix: np.ndarray

    @staticmethod
    def identity(batch_shape: tuple[int, ...] = ()) -> SE3:
        return SE3(np.broadcast_to(np.eye(4), tuple(batch_shape) + (4, 4)).copy())

    @staticmethod
    def exp(xi: np.ndarray) -> SE3:
        return SE3(exp(xi))

    @staticmethod
    def from_rotation_translation(R: np.ndarray, r: np.ndarray) -> SE3:
        return SE3(make_pose(R, r))

    @staticmethod
    def from_quat_translation(q_xyzw: np.ndarray, r: np.ndarray) -> SE3:
        return SE3(make_pose(quat_to_rotmat(q_xyzw), r))

    @staticmethod
    def from_rpy_translation(rpy: np.ndarray, r: np.ndarray) -> SE3:
        return SE3(make_pose(rpy_to_rotmat(rpy), r))

    @property
    def rotation(self) -> np.ndarray:
        return self.matrix[..., :3, :3]

    @property
    def translation(self) -> np.ndarray:
        return self.matrix[..., :3, 3]

    def quat_xyzw(self) -> np.ndarray:
        return rotmat_to_quat(self.rotation)

    def rpy(self) -> np.ndarray:
        return rotmat_to_rpy(self.rotation)

    def log(self) -> np.ndarray:
        return log(self.matrix)

    def inverse(self) -> SE3:
        return SE3(inverse(self.matrix))

    def adjoint(self) -> np.ndarray:
        return Ad(self.matrix)

    def __matmul__(self, other):
        if isinstance(other, SE3):
            return SE3(self.matrix @ other.matrix)
        return act(self.matrix, other)


# ---------------------------------------------------------------------------------------------
# Unbatched fast paths (appended for the simulator's integrator, helper "sim"): one twist, Python
# floats.  On a single 3- or 6-vector numpy's per-call overhead dominates (``exp`` takes ~50 us,
# these ~3 us); same formulas as :func:`so3_exp` / :func:`exp`, series below ``_SERIES_THETA`` and
# the same one-step polish above it, tested equal to them to round-off (tests/test_sim_plant.py).

def _coefficients_single(theta: float) -> tuple[float, float, float]:
    t2 = theta * theta
    if t2 < 0.01:
        # theta < 0.1 (every integrator step): five terms are exact to < 3e-18.
        return (1.0 + t2 * (-1.0 / 6 + t2 * (1.0 / 120 + t2 * (-1.0 / 5040 + t2 / 362880))),
                0.5 + t2 * (-1.0 / 24 + t2 * (1.0 / 720 + t2 * (-1.0 / 40320 + t2 / 3628800))),
                1.0 / 6 + t2 * (-1.0 / 120 + t2 * (1.0 / 5040 + t2 * (-1.0 / 362880 + t2 / 39916800))))
    if theta < _SERIES_THETA:
        t2 = theta * theta
        out = []
        for coeffs in (_A_SERIES, _B_SERIES, _C_SERIES):
            acc = coeffs[-1]
            for c in coeffs[-2::-1]:
                acc = acc * t2 + c
            out.append(acc)
        return out[0], out[1], out[2]
    s, c = float(np.sin(theta)), float(np.cos(theta))
    return s / theta, (1.0 - c) / (theta * theta), (theta - s) / (theta * theta * theta)


def _so3_exp_parts(wx: float, wy: float, wz: float):
    theta = (wx * wx + wy * wy + wz * wz) ** 0.5
    A, B, C = _coefficients_single(theta)
    xx, yy, zz, xy, xz, yz = wx * wx, wy * wy, wz * wz, wx * wy, wx * wz, wy * wz
    # W^2 = w w^T - |w|^2 I
    E = [1.0 - B * (yy + zz), -A * wz + B * xy, A * wy + B * xz,
         A * wz + B * xy, 1.0 - B * (xx + zz), -A * wx + B * yz,
         -A * wy + B * xz, A * wx + B * yz, 1.0 - B * (xx + yy)]
    if theta >= _SERIES_THETA:
        # One Newton-Schulz step, as _polish_rotation: E <- E - E (E^T E - I) / 2.
        e = [[E[0], E[1], E[2]], [E[3], E[4], E[5]], [E[6], E[7], E[8]]]
        err = [[sum(e[k][i] * e[k][j] for k in range(3)) - (1.0 if i == j else 0.0) for j in range(3)]
               for i in range(3)]
        E = [e[i][j] - 0.5 * sum(e[i][k] * err[k][j] for k in range(3)) for i in range(3) for j in range(3)]
    return E, B, C, (xx, yy, zz, xy, xz, yz)


def so3_exp_single(w) -> list[float]:
    """Rodrigues' formula for one rotation vector: 9 floats, row-major (``so3_exp(w).ravel()``)."""
    E, _, _, _ = _so3_exp_parts(float(w[0]), float(w[1]), float(w[2]))
    return E


def exp_single(xi) -> np.ndarray:
    """:func:`exp` for one twist ``(v, w)`` (6 numbers) -> pose (4, 4), without numpy overhead."""
    vx, vy, vz = float(xi[0]), float(xi[1]), float(xi[2])
    wx, wy, wz = float(xi[3]), float(xi[4]), float(xi[5])
    E, B, C, (xx, yy, zz, xy, xz, yz) = _so3_exp_parts(wx, wy, wz)
    # V = I + B W + C W^2
    tx = (1.0 - C * (yy + zz)) * vx + (-B * wz + C * xy) * vy + (B * wy + C * xz) * vz
    ty = (B * wz + C * xy) * vx + (1.0 - C * (xx + zz)) * vy + (-B * wx + C * yz) * vz
    tz = (-B * wy + C * xz) * vx + (B * wx + C * yz) * vy + (1.0 - C * (xx + yy)) * vz
    return np.array([[E[0], E[1], E[2], tx], [E[3], E[4], E[5], ty], [E[6], E[7], E[8], tz],
                     [0.0, 0.0, 0.0, 1.0]])


def so3_rotate_single(w, a) -> tuple[float, float, float]:
    """``so3_exp(w) @ a`` for one rotation vector and one 3-vector (Rodrigues on the vector)."""
    wx, wy, wz = float(w[0]), float(w[1]), float(w[2])
    ax, ay, az = float(a[0]), float(a[1]), float(a[2])
    A, B, _ = _coefficients_single((wx * wx + wy * wy + wz * wz) ** 0.5)
    cx, cy, cz = wy * az - wz * ay, wz * ax - wx * az, wx * ay - wy * ax          # w x a
    dx, dy, dz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx          # w x (w x a)
    return ax + A * cx + B * dx, ay + A * cy + B * dy, az + A * cz + B * dz


# ---------------------------------------------------------------------------------------------
# Unbatched logarithms (appended for the controller's per-step pose error, helper "control"):
# one rotation / pose, Python floats, the same branches as :func:`so3_log` / :func:`log`, tested
# equal to them to 1e-12 (tests/test_control_se3_single.py).

def so3_log_single(R) -> tuple[float, float, float]:
    """:func:`so3_log` of one rotation (3x3 nested sequence or array) -> 3 floats, ``|w| <= pi``."""
    r00, r01, r02 = float(R[0][0]), float(R[0][1]), float(R[0][2])
    r10, r11, r12 = float(R[1][0]), float(R[1][1]), float(R[1][2])
    r20, r21, r22 = float(R[2][0]), float(R[2][1]), float(R[2][2])
    sx, sy, sz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)
    sin_t = (sx * sx + sy * sy + sz * sz) ** 0.5
    cos_t = 0.5 * (r00 + r11 + r22 - 1.0)
    theta = float(np.arctan2(sin_t, cos_t))
    if theta <= _LOG_PI_BRANCH:
        ratio = 1.0 + theta * theta / 6.0 if theta < 1e-4 else theta / sin_t
        return ratio * sx, ratio * sy, ratio * sz
    # Near pi: the axis from the symmetric part (R + R^T)/2 - cos(theta) I = (1 - cos theta) a a^T.
    S = ((r00 - cos_t, 0.5 * (r01 + r10), 0.5 * (r02 + r20)),
         (0.5 * (r01 + r10), r11 - cos_t, 0.5 * (r12 + r21)),
         (0.5 * (r02 + r20), 0.5 * (r12 + r21), r22 - cos_t))
    k = max(range(3), key=lambda i: S[i][i])
    denom = max(S[k][k] * (1.0 - cos_t), 1e-300) ** 0.5
    ax, ay, az = S[0][k] / denom, S[1][k] / denom, S[2][k] / denom
    sign = -1.0 if ax * sx + ay * sy + az * sz < 0.0 else 1.0
    return sign * theta * ax, sign * theta * ay, sign * theta * az


def log_single(T) -> tuple[float, ...]:
    """:func:`log` of one pose (4x4) -> 6 floats ``(v, w)``."""
    wx, wy, wz = so3_log_single(T)
    t2 = wx * wx + wy * wy + wz * wz
    theta = t2 ** 0.5
    if theta < _SERIES_THETA:
        D = _D_SERIES[-1]
        for c in _D_SERIES[-2::-1]:
            D = D * t2 + c
    else:
        D = (1.0 - 0.5 * theta * float(np.sin(theta)) / (1.0 - float(np.cos(theta)))) / t2
    px, py, pz = float(T[0][3]), float(T[1][3]), float(T[2][3])
    # V^-1 p = p - (w x p)/2 + D w x (w x p)
    cx, cy, cz = wy * pz - wz * py, wz * px - wx * pz, wx * py - wy * px
    dx, dy, dz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
    return (px - 0.5 * cx + D * dx, py - 0.5 * cy + D * dy, pz - 0.5 * cz + D * dz, wx, wy, wz)


def rotmat_to_quat_single(R) -> tuple[float, float, float, float]:
    """:func:`rotmat_to_quat` of one rotation (a 3x3 matrix, or a 4x4 pose's rotation block) -> 4 floats
    ``(x, y, z, w)`` with ``w >= 0``: the same Shepperd pivots, without numpy's per-call overhead (the
    simulator publishes one pose per step)."""
    r00, r01, r02 = float(R[0][0]), float(R[0][1]), float(R[0][2])
    r10, r11, r12 = float(R[1][0]), float(R[1][1]), float(R[1][2])
    r20, r21, r22 = float(R[2][0]), float(R[2][1]), float(R[2][2])
    tr = r00 + r11 + r22
    d = (r00, r11, r22, tr)
    k = max(range(4), key=d.__getitem__)           # first largest, as np.argmax
    if k == 0:
        q = (1.0 + r00 - r11 - r22, r01 + r10, r02 + r20, r21 - r12)
    elif k == 1:
        q = (r01 + r10, 1.0 - r00 + r11 - r22, r12 + r21, r02 - r20)
    elif k == 2:
        q = (r02 + r20, r12 + r21, 1.0 - r00 - r11 + r22, r10 - r01)
    else:
        q = (r21 - r12, r02 - r20, r10 - r01, 1.0 + tr)
    n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) ** 0.5
    s = -1.0 / n if q[3] < 0.0 else 1.0 / n
    return q[0] * s, q[1] * s, q[2] * s, q[3] * s


# ---- component-major batched kernels --------------------------------------------------------------------
# Vectors ``(3, B)``, matrices ``(3, 3, B)``, costates / twists ``(6, B)`` (batch axis last).  Used by the
# planner's Lie group integrators, which advance (starts) x (segments) x 7 trajectories at once: numpy's
# batched 3x3 matmul costs ~40 ns per product, several times an elementwise update, so these work on
# components with explicit cross products.  Same closed forms as :func:`exp` and :func:`coadjoint`
# (without the Newton-Schulz polish; tests/test_planner_integrators.py checks them equal to 1e-14).
# Below this angle the exponential's coefficients use their series (the closed forms lose nothing that
# matters above it: (t - sin t)/t^3 loses digits as t -> 0 but multiplies W^2 = O(t^2)).
_CM_SERIES_THETA = 1e-4


def cross_cm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of component-major vectors ``a, b (3, B) -> (3, B)``."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def exp_cm(v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``exp(hat(v, w)) = [[E, t], [0, 1]]`` component-major: ``v, w (3, B) -> E (3, 3, B), t (3, B)``.

    ``E = cos(th) I + (sin th / th) W + ((1 - cos th) / th^2) w w^T`` (Rodrigues), ``t = V v`` with
    ``V = I + ((1 - cos th) / th^2) W + ((th - sin th) / th^3) W^2`` (MATH.md), ``th = |w|``.
    """
    th2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    th = np.sqrt(th2)
    small = th < _CM_SERIES_THETA
    if small.any():
        t_ = np.where(small, 1.0, th)
        s = np.sin(t_)
        A = np.where(small, 1.0 - th2 / 6.0, s / t_)
        B = np.where(small, 0.5 - th2 / 24.0, 2.0 * (np.sin(0.5 * t_) / t_) ** 2)
        C = np.where(small, 1.0 / 6.0 - th2 / 120.0, (t_ - s) / (t_ * t_ * t_))
    else:
        s = np.sin(th)
        A = s / th
        B = 2.0 * (np.sin(0.5 * th) / th) ** 2
        C = (th - s) / (th2 * th)
    wxv = cross_cm(w, v)
    t = v + B * wxv + C * cross_cm(w, wxv)
    # E = cos(t) I + A W + B w w^T  (W^2 = w w^T - t^2 I)
    E = (B * w)[:, None, :] * w[None, :, :]
    c = 1.0 - B * th2
    Aw = A * w
    E[0, 0] += c
    E[1, 1] += c
    E[2, 2] += c
    E[0, 1] -= Aw[2]
    E[0, 2] += Aw[1]
    E[1, 0] += Aw[2]
    E[1, 2] -= Aw[0]
    E[2, 0] -= Aw[1]
    E[2, 1] += Aw[0]
    return E, t


def coadjoint_cm(E: np.ndarray, t: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """``Ad_F^T mu = (E^T mu_v, E^T (mu_w + mu_v x t))`` for ``F = [[E, t], [0, 1]]``, component-major:
    ``E (3, 3, B), t (3, B), mu (6, B) -> (6, B)`` (the costate update of paper (13))."""
    X = np.concatenate([mu[:3], mu[3:] + cross_cm(mu[:3], t)]).reshape(2, 3, 1, -1)
    return (E[None] * X).sum(axis=1).reshape(6, -1)


def bracket_cm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Lie bracket ``[a, b] = ad_a b = (w_a x v_b + v_a x w_b, w_a x w_b)`` of twists ``(6, B)``."""
    return np.concatenate([cross_cm(a[3:], b[:3]) + cross_cm(a[:3], b[3:]), cross_cm(a[3:], b[3:])])


def compose_cm(R: np.ndarray, p: np.ndarray, E: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``[[R, p], [0, 1]] [[E, t], [0, 1]]`` component-major: ``(R E, p + R t)``, ``R, E (3, 3, B)``,
    ``p, t (3, B)``."""
    p = p + (R * t[None]).sum(axis=1)
    R = (R[:, :, None, :] * E[None]).sum(axis=1)
    return R, p


def exp_parts(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row-major :func:`exp_cm`: ``xi (B, 6) -> E (B, 3, 3), t (B, 3)`` (``exp(hat(xi))`` unpacked)."""
    xi = np.asarray(xi, dtype=float).T
    E, t = exp_cm(xi[:3], xi[3:])
    return np.moveaxis(E, -1, 0), t.T


def coadjoint_parts(E: np.ndarray, t: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Row-major :func:`coadjoint_cm`: ``E (B, 3, 3), t (B, 3), mu (B, 6) -> Ad_F^T mu (B, 6)``."""
    return coadjoint_cm(np.moveaxis(E, 0, -1), t.T, np.asarray(mu, dtype=float).T).T


__all__ += ['cross_cm', 'exp_cm', 'coadjoint_cm', 'bracket_cm', 'compose_cm', 'exp_parts', 'coadjoint_parts']


# ---- the unbatched fast paths on arrays: many vehicles at once ------------------------------------------
# The formulas of so3_rotate_single / exp_single / so3_log_single / log_single, operation for operation,
# on arrays of shape (N,) (one entry per vehicle; appended for the campaigns' vectorised closed loop,
# helper "campaign"), each branch taken per entry by a mask.  Python's ``x ** 0.5`` is libm's pow, which
# is not always the correctly rounded sqrt: np.power with an array exponent calls the same pow, so these
# give the single paths' results bit for bit (tests/test_fleet.py).

def _pow_half(x: np.ndarray) -> np.ndarray:
    """``x ** 0.5`` per entry as Python computes it for a float (libm ``pow``, not ``sqrt``)."""
    return np.power(x, np.full(np.shape(x), 0.5))


def _coefficients_many(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_coefficients_single` per entry of ``theta`` (N,)."""
    t2 = theta * theta
    tiny = t2 < 0.01
    out5 = (1.0 + t2 * (-1.0 / 6 + t2 * (1.0 / 120 + t2 * (-1.0 / 5040 + t2 / 362880))),
            0.5 + t2 * (-1.0 / 24 + t2 * (1.0 / 720 + t2 * (-1.0 / 40320 + t2 / 3628800))),
            1.0 / 6 + t2 * (-1.0 / 120 + t2 * (1.0 / 5040 + t2 * (-1.0 / 362880 + t2 / 39916800))))
    if tiny.all():
        return out5
    series = []
    for coeffs in (_A_SERIES, _B_SERIES, _C_SERIES):
        acc = np.full(np.shape(theta), coeffs[-1])
        for c in coeffs[-2::-1]:
            acc = acc * t2 + c
        series.append(acc)
    with np.errstate(divide='ignore', invalid='ignore'):
        s, c = np.sin(theta), np.cos(theta)
        closed = (s / theta, (1.0 - c) / (theta * theta), (theta - s) / (theta * theta * theta))
    mid = theta < _SERIES_THETA
    return tuple(np.where(tiny, a, np.where(mid, b, cl)) for a, b, cl in zip(out5, series, closed))


def _so3_exp_parts_many(wx, wy, wz):
    theta = _pow_half(wx * wx + wy * wy + wz * wz)
    A, B, C = _coefficients_many(theta)
    xx, yy, zz, xy, xz, yz = wx * wx, wy * wy, wz * wz, wx * wy, wx * wz, wy * wz
    E = [1.0 - B * (yy + zz), -A * wz + B * xy, A * wy + B * xz,
         A * wz + B * xy, 1.0 - B * (xx + zz), -A * wx + B * yz,
         -A * wy + B * xz, A * wx + B * yz, 1.0 - B * (xx + yy)]
    big = theta >= _SERIES_THETA
    if big.any():
        # The single path's Newton-Schulz step, where it takes it; sum() starts from the integer 0.
        e = [[E[0], E[1], E[2]], [E[3], E[4], E[5]], [E[6], E[7], E[8]]]
        err = [[(0 + e[0][i] * e[0][j] + e[1][i] * e[1][j] + e[2][i] * e[2][j]) - (1.0 if i == j else 0.0)
                for j in range(3)] for i in range(3)]
        P = [e[i][j] - 0.5 * (0 + e[i][0] * err[0][j] + e[i][1] * err[1][j] + e[i][2] * err[2][j])
             for i in range(3) for j in range(3)]
        E = [np.where(big, p, x) for p, x in zip(P, E)]
    return E, B, C, (xx, yy, zz, xy, xz, yz)


def exp_many(xi) -> np.ndarray:
    """:func:`exp_single` for N twists: ``xi`` (6, N) (or six (N,) arrays) -> poses (N, 4, 4)."""
    vx, vy, vz, wx, wy, wz = xi
    E, B, C, (xx, yy, zz, xy, xz, yz) = _so3_exp_parts_many(wx, wy, wz)
    tx = (1.0 - C * (yy + zz)) * vx + (-B * wz + C * xy) * vy + (B * wy + C * xz) * vz
    ty = (B * wz + C * xy) * vx + (1.0 - C * (xx + zz)) * vy + (-B * wx + C * yz) * vz
    tz = (-B * wy + C * xz) * vx + (B * wx + C * yz) * vy + (1.0 - C * (xx + yy)) * vz
    out = np.zeros((np.shape(vx)[0], 4, 4))
    out[:, 0, 0], out[:, 0, 1], out[:, 0, 2], out[:, 0, 3] = E[0], E[1], E[2], tx
    out[:, 1, 0], out[:, 1, 1], out[:, 1, 2], out[:, 1, 3] = E[3], E[4], E[5], ty
    out[:, 2, 0], out[:, 2, 1], out[:, 2, 2], out[:, 2, 3] = E[6], E[7], E[8], tz
    out[:, 3, 3] = 1.0
    return out


def so3_rotate_many(w, a):
    """:func:`so3_rotate_single` for N rotation vectors ``w`` and vectors ``a`` (three (N,) arrays each)."""
    wx, wy, wz = w
    ax, ay, az = a
    A, B, _ = _coefficients_many(_pow_half(wx * wx + wy * wy + wz * wz))
    cx, cy, cz = wy * az - wz * ay, wz * ax - wx * az, wx * ay - wy * ax
    dx, dy, dz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
    return ax + A * cx + B * dx, ay + A * cy + B * dy, az + A * cz + B * dz


def so3_log_many(R):
    """:func:`so3_log_single` for N rotations: ``R`` a 3x3 nested sequence of (N,) arrays -> three (N,) arrays."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    sx, sy, sz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)
    sin_t = _pow_half(sx * sx + sy * sy + sz * sz)
    cos_t = 0.5 * (r00 + r11 + r22 - 1.0)
    theta = np.arctan2(sin_t, cos_t)
    with np.errstate(divide='ignore', invalid='ignore'):
        ratio = np.where(theta < 1e-4, 1.0 + theta * theta / 6.0, theta / sin_t)
    wx, wy, wz = ratio * sx, ratio * sy, ratio * sz
    far = theta > _LOG_PI_BRANCH
    if not far.any():
        return wx, wy, wz
    S = ((r00 - cos_t, 0.5 * (r01 + r10), 0.5 * (r02 + r20)),
         (0.5 * (r01 + r10), r11 - cos_t, 0.5 * (r12 + r21)),
         (0.5 * (r02 + r20), 0.5 * (r12 + r21), r22 - cos_t))
    # k = the first index of the largest diagonal entry (max over range(3) keeps the first).
    d0, d1, d2 = S[0][0], S[1][1], S[2][2]
    k0 = (d0 >= d1) & (d0 >= d2)
    k1 = ~k0 & (d1 >= d2)
    col = [np.where(k0, S[i][0], np.where(k1, S[i][1], S[i][2])) for i in range(3)]
    skk = np.where(k0, d0, np.where(k1, d1, d2))
    denom = _pow_half(np.maximum(skk * (1.0 - cos_t), 1e-300))
    ax, ay, az = col[0] / denom, col[1] / denom, col[2] / denom
    sign = np.where(ax * sx + ay * sy + az * sz < 0.0, -1.0, 1.0)
    return (np.where(far, sign * theta * ax, wx), np.where(far, sign * theta * ay, wy),
            np.where(far, sign * theta * az, wz))


def log_many(T):
    """:func:`log_single` for N poses: ``T`` a 3x4 nested sequence of (N,) arrays (the top rows) -> six (N,) arrays."""
    wx, wy, wz = so3_log_many([row[:3] for row in T])
    t2 = wx * wx + wy * wy + wz * wz
    theta = _pow_half(t2)
    D = np.full(np.shape(t2), _D_SERIES[-1])
    for c in _D_SERIES[-2::-1]:
        D = D * t2 + c
    big = theta >= _SERIES_THETA
    if big.any():
        with np.errstate(divide='ignore', invalid='ignore'):
            Dc = (1.0 - 0.5 * theta * np.sin(theta) / (1.0 - np.cos(theta))) / t2
        D = np.where(big, Dc, D)
    px, py, pz = T[0][3], T[1][3], T[2][3]
    cx, cy, cz = wy * pz - wz * py, wz * px - wx * pz, wx * py - wy * px
    dx, dy, dz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
    return (px - 0.5 * cx + D * dx, py - 0.5 * cy + D * dy, pz - 0.5 * cz + D * dz, wx, wy, wz)


__all__ += ['exp_many', 'so3_rotate_many', 'so3_log_many', 'log_many']
