"""The unbatched SE(3) fast paths on arrays: many vehicles at once, bit for bit the single paths.

:mod:`auv_msgs_py.se3_single`'s ``exp_single`` / ``so3_rotate_single`` / ``so3_log_single`` / ``log_single``
on arrays of shape ``(N,)`` (one entry per vehicle), for the campaigns' vectorised closed loop
(``auv_sim.fleet``, ``auv_controller.fleet``).
"""

from __future__ import annotations

import numpy as np

from .se3_series import A_SERIES, B_SERIES, C_SERIES, D_SERIES, LOG_PI_BRANCH, SERIES_THETA

__all__ = ['exp_many', 'so3_rotate_many', 'so3_log_many', 'log_many']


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
    """``se3_single.coefficients_single`` per entry of ``theta`` (N,)."""
    t2 = theta * theta
    tiny = t2 < 0.01
    out5 = (1.0 + t2 * (-1.0 / 6 + t2 * (1.0 / 120 + t2 * (-1.0 / 5040 + t2 / 362880))),
            0.5 + t2 * (-1.0 / 24 + t2 * (1.0 / 720 + t2 * (-1.0 / 40320 + t2 / 3628800))),
            1.0 / 6 + t2 * (-1.0 / 120 + t2 * (1.0 / 5040 + t2 * (-1.0 / 362880 + t2 / 39916800))))
    if tiny.all():
        return out5
    series = []
    for coeffs in (A_SERIES, B_SERIES, C_SERIES):
        acc = np.full(np.shape(theta), coeffs[-1])
        for c in coeffs[-2::-1]:
            acc = acc * t2 + c
        series.append(acc)
    with np.errstate(divide='ignore', invalid='ignore'):
        s, c = np.sin(theta), np.cos(theta)
        closed = (s / theta, (1.0 - c) / (theta * theta), (theta - s) / (theta * theta * theta))
    mid = theta < SERIES_THETA
    return tuple(np.where(tiny, a, np.where(mid, b, cl)) for a, b, cl in zip(out5, series, closed))


def _so3_exp_parts_many(wx, wy, wz):
    theta = _pow_half(wx * wx + wy * wy + wz * wz)
    A, B, C = _coefficients_many(theta)
    xx, yy, zz, xy, xz, yz = wx * wx, wy * wy, wz * wz, wx * wy, wx * wz, wy * wz
    E = [1.0 - B * (yy + zz), -A * wz + B * xy, A * wy + B * xz,
         A * wz + B * xy, 1.0 - B * (xx + zz), -A * wx + B * yz,
         -A * wy + B * xz, A * wx + B * yz, 1.0 - B * (xx + yy)]
    big = theta >= SERIES_THETA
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
    """``se3_single.exp_single`` for N twists: ``xi`` (6, N) (or six (N,) arrays) -> poses (N, 4, 4)."""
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
    """``se3_single.so3_rotate_single`` for N rotation vectors ``w`` and vectors ``a`` (three (N,) arrays each)."""
    wx, wy, wz = w
    ax, ay, az = a
    A, B, _ = _coefficients_many(_pow_half(wx * wx + wy * wy + wz * wz))
    cx, cy, cz = wy * az - wz * ay, wz * ax - wx * az, wx * ay - wy * ax
    dx, dy, dz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
    return ax + A * cx + B * dx, ay + A * cy + B * dy, az + A * cz + B * dz


def so3_log_many(R):
    """``se3_single.so3_log_single`` for N rotations: ``R`` a 3x3 nested sequence of (N,) arrays -> three (N,)
    arrays."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    sx, sy, sz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)
    sin_t = _pow_half(sx * sx + sy * sy + sz * sz)
    cos_t = 0.5 * (r00 + r11 + r22 - 1.0)
    theta = np.arctan2(sin_t, cos_t)
    with np.errstate(divide='ignore', invalid='ignore'):
        ratio = np.where(theta < 1e-4, 1.0 + theta * theta / 6.0, theta / sin_t)
    wx, wy, wz = ratio * sx, ratio * sy, ratio * sz
    far = theta > LOG_PI_BRANCH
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
    """``se3_single.log_single`` for N poses: ``T`` a 3x4 nested sequence of (N,) arrays (the top rows) -> six
    (N,) arrays."""
    wx, wy, wz = so3_log_many([row[:3] for row in T])
    t2 = wx * wx + wy * wy + wz * wz
    theta = _pow_half(t2)
    D = np.full(np.shape(t2), D_SERIES[-1])
    for c in D_SERIES[-2::-1]:
        D = D * t2 + c
    big = theta >= SERIES_THETA
    if big.any():
        with np.errstate(divide='ignore', invalid='ignore'):
            Dc = (1.0 - 0.5 * theta * np.sin(theta) / (1.0 - np.cos(theta))) / t2
        D = np.where(big, Dc, D)
    px, py, pz = T[0][3], T[1][3], T[2][3]
    cx, cy, cz = wy * pz - wz * py, wz * px - wx * pz, wx * py - wy * px
    dx, dy, dz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
    return (px - 0.5 * cx + D * dx, py - 0.5 * cy + D * dy, pz - 0.5 * cz + D * dz, wx, wy, wz)
