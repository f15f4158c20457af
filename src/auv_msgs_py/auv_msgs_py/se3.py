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
3x3 matmuls); a single twist, pose or rotation goes through the unbatched Python-float paths of
:mod:`auv_msgs_py.se3_single` (same formulas; tests/test_se3.py checks batched against looped results).
The series and thresholds live in :mod:`auv_msgs_py.se3_series`; the component-major kernels of the
planner's integrators in :mod:`auv_msgs_py.se3_cm`, the single paths' numba forms (compiled loops along a run
axis) in :mod:`auv_msgs_py.se3_kernels`.

The typed wrapper :class:`SE3` follows the spirit of ``jaxlie``: ``SE3.exp(xi)``, ``T.log()``,
``T1 @ T2``, ``T.inverse()``, ``T.adjoint()``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .se3_series import A_SERIES, B_SERIES, C_SERIES, D_SERIES, LOG_PI_BRANCH, SERIES_THETA, horner
from .se3_single import exp_single, log_single, so3_exp_single, so3_log_single

__all__ = [
    'SE3', 'skew', 'unskew', 'hat', 'vee', 'so3_exp', 'so3_log', 'so3_left_jacobian',
    'so3_left_jacobian_inverse', 'exp', 'log', 'compose', 'inverse', 'act', 'Ad', 'ad',
    'coadjoint', 'make_pose', 'rotation', 'translation', 'quat_to_rotmat', 'rotmat_to_quat',
    'rpy_to_rotmat', 'rotmat_to_rpy', 'rotation_angle',
]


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


def _coefficients(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``A = sin t/t``, ``B = (1 - cos t)/t^2``, ``C = (t - sin t)/t^3`` without cancellation."""
    small = theta < SERIES_THETA
    t2 = theta * theta
    # Evaluate only the branches the batch needs (a planner's steps are all small, for instance).
    if small.all():
        return horner(t2, A_SERIES), horner(t2, B_SERIES), horner(t2, C_SERIES)
    t = np.where(small, 1.0, theta)
    s, c = np.sin(t), np.cos(t)
    A, B, C = s / t, (1.0 - c) / (t * t), (t - s) / (t * t * t)
    if not small.any():
        return A, B, C
    return (np.where(small, horner(t2, A_SERIES), A), np.where(small, horner(t2, B_SERIES), B),
            np.where(small, horner(t2, C_SERIES), C))


def _polish_rotation(E: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """One Newton-Schulz step ``E <- E (3 I - E^T E) / 2`` towards the nearest rotation.

    Rodrigues' formula in floating point leaves ``|E^T E - I|`` at about 2.5e-15 for angles
    near pi (the ``B W^2`` term has entries of size 2 whose rounding does not cancel); one step
    brings it to round-off (about 4e-16) and also halves the error against the exact matrix.
    Below the series threshold the formula is already at round-off and is left untouched.
    """
    err = np.swapaxes(E, -1, -2) @ E - np.eye(3)
    return E - np.where((theta >= SERIES_THETA)[..., None, None], 0.5 * (E @ err), 0.0)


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
    h = np.where(theta >= SERIES_THETA, 0.5, 0.0)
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
    small = theta < SERIES_THETA
    t = np.where(small, 1.0, theta)
    D = np.where(small, horner(theta * theta, D_SERIES),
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
    big = theta > LOG_PI_BRANCH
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
    small = t2 < SERIES_THETA * SERIES_THETA
    t = np.where(small, 1.0, np.sqrt(t2))
    D = np.where(small, horner(t2, D_SERIES), (1.0 - 0.5 * t * np.sin(t) / (1.0 - np.cos(t))) / (t * t))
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
