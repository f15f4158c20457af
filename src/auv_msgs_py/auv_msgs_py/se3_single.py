"""Unbatched SE(3) fast paths: one twist, rotation or pose in Python floats, no numpy per-call overhead.

The same closed forms as :mod:`auv_msgs_py.se3`'s batched ``exp`` / ``log`` / ``so3_exp`` / ``so3_log`` /
``rotmat_to_quat`` (same series below ``SERIES_THETA``, the same one-step Newton-Schulz polish above it, the
same ``log`` branches), for the simulator's integrator, the controller's per-step pose error and the nodes'
per-tick pose messages; ``se3``'s functions dispatch a single twist, pose or rotation here.
:mod:`auv_msgs_py.se3_kernels` compiles these operation for operation for loops along a run axis.
"""

from __future__ import annotations

import numpy as np

from .se3_series import A_SERIES, B_SERIES, C_SERIES, D_SERIES, LOG_PI_BRANCH, SERIES_THETA

__all__ = ['coefficients_single', 'so3_exp_single', 'exp_single', 'so3_rotate_single', 'so3_log_single',
           'log_single', 'rotmat_to_quat_single']


# ---------------------------------------------------------------------------------------------
# Unbatched fast paths (appended for the simulator's integrator, helper "sim"): one twist, Python
# floats.  On a single 3- or 6-vector numpy's per-call overhead dominates (``exp`` takes ~50 us,
# these ~3 us); same formulas as ``se3.so3_exp`` / ``se3.exp``, series below ``SERIES_THETA`` and
# the same one-step polish above it, tested equal to them to round-off (tests/test_sim_plant.py).

def coefficients_single(theta: float) -> tuple[float, float, float]:
    """``A = sin t/t``, ``B = (1 - cos t)/t^2``, ``C = (t - sin t)/t^3`` of one angle, as ``se3``'s batched ones."""
    t2 = theta * theta
    if t2 < 0.01:
        # theta < 0.1 (every integrator step): five terms are exact to < 3e-18.
        return (1.0 + t2 * (-1.0 / 6 + t2 * (1.0 / 120 + t2 * (-1.0 / 5040 + t2 / 362880))),
                0.5 + t2 * (-1.0 / 24 + t2 * (1.0 / 720 + t2 * (-1.0 / 40320 + t2 / 3628800))),
                1.0 / 6 + t2 * (-1.0 / 120 + t2 * (1.0 / 5040 + t2 * (-1.0 / 362880 + t2 / 39916800))))
    if theta < SERIES_THETA:
        t2 = theta * theta
        out = []
        for coeffs in (A_SERIES, B_SERIES, C_SERIES):
            acc = coeffs[-1]
            for c in coeffs[-2::-1]:
                acc = acc * t2 + c
            out.append(acc)
        return out[0], out[1], out[2]
    s, c = float(np.sin(theta)), float(np.cos(theta))
    return s / theta, (1.0 - c) / (theta * theta), (theta - s) / (theta * theta * theta)


def _so3_exp_parts(wx: float, wy: float, wz: float):
    theta = (wx * wx + wy * wy + wz * wz) ** 0.5
    A, B, C = coefficients_single(theta)
    xx, yy, zz, xy, xz, yz = wx * wx, wy * wy, wz * wz, wx * wy, wx * wz, wy * wz
    # W^2 = w w^T - |w|^2 I
    E = [1.0 - B * (yy + zz), -A * wz + B * xy, A * wy + B * xz,
         A * wz + B * xy, 1.0 - B * (xx + zz), -A * wx + B * yz,
         -A * wy + B * xz, A * wx + B * yz, 1.0 - B * (xx + yy)]
    if theta >= SERIES_THETA:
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
    """``se3.exp`` for one twist ``(v, w)`` (6 numbers) -> pose (4, 4), without numpy overhead."""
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
    A, B, _ = coefficients_single((wx * wx + wy * wy + wz * wz) ** 0.5)
    cx, cy, cz = wy * az - wz * ay, wz * ax - wx * az, wx * ay - wy * ax          # w x a
    dx, dy, dz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx          # w x (w x a)
    return ax + A * cx + B * dx, ay + A * cy + B * dy, az + A * cz + B * dz


# ---------------------------------------------------------------------------------------------
# Unbatched logarithms (appended for the controller's per-step pose error, helper "control"):
# one rotation / pose, Python floats, the same branches as ``se3.so3_log`` / ``se3.log``, tested
# equal to them to 1e-12 (tests/test_control_se3_single.py).

def so3_log_single(R) -> tuple[float, float, float]:
    """``se3.so3_log`` of one rotation (3x3 nested sequence or array) -> 3 floats, ``|w| <= pi``."""
    r00, r01, r02 = float(R[0][0]), float(R[0][1]), float(R[0][2])
    r10, r11, r12 = float(R[1][0]), float(R[1][1]), float(R[1][2])
    r20, r21, r22 = float(R[2][0]), float(R[2][1]), float(R[2][2])
    sx, sy, sz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)
    sin_t = (sx * sx + sy * sy + sz * sz) ** 0.5
    cos_t = 0.5 * (r00 + r11 + r22 - 1.0)
    theta = float(np.arctan2(sin_t, cos_t))
    if theta <= LOG_PI_BRANCH:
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
    """``se3.log`` of one pose (4x4) -> 6 floats ``(v, w)``."""
    wx, wy, wz = so3_log_single(T)
    t2 = wx * wx + wy * wy + wz * wz
    theta = t2 ** 0.5
    if theta < SERIES_THETA:
        D = D_SERIES[-1]
        for c in D_SERIES[-2::-1]:
            D = D * t2 + c
    else:
        D = (1.0 - 0.5 * theta * float(np.sin(theta)) / (1.0 - float(np.cos(theta)))) / t2
    px, py, pz = float(T[0][3]), float(T[1][3]), float(T[2][3])
    # V^-1 p = p - (w x p)/2 + D w x (w x p)
    cx, cy, cz = wy * pz - wz * py, wz * px - wx * pz, wx * py - wy * px
    dx, dy, dz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
    return (px - 0.5 * cx + D * dx, py - 0.5 * cy + D * dy, pz - 0.5 * cz + D * dz, wx, wy, wz)


def rotmat_to_quat_single(R) -> tuple[float, float, float, float]:
    """``se3.rotmat_to_quat`` of one rotation (a 3x3 matrix, or a 4x4 pose's rotation block) -> 4 floats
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
