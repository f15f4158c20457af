"""numba forms of ``se3_single``'s single-twist fast paths, for compiled loops along a run axis.

:func:`coefficients`, :func:`so3_rotate`, :func:`exp_into` and :func:`log` are
``se3_single.coefficients_single`` (compiled as it stands), ``so3_rotate_single``, ``exp_single`` and
``log_single``: the same operations in the same order on float64 scalars (numba compiles the same expressions;
no fast-math, so no reassociation and no fused multiply-add), so the same bits (``tests/test_fleet.py``).  Two
details keep them so: Python's ``x ** 0.5`` is libm's ``pow``, which is not always the correctly rounded
``sqrt``, and LLVM turns ``pow(x, 0.5)`` with a constant exponent into ``sqrt``; so the exponent comes in as
an argument (``half``, 0.5 at run time) and the compiler cannot see it.  ``sin``, ``cos`` and ``atan2`` are
libm's in both (numpy's float64 loops give libm's results here).

Used by ``auv_sim.fleet`` and ``auv_controller.fleet`` (the campaigns' vectorised closed loop).
The pose update ``g @ E`` of 4x4 matrices is numpy's matmul, i.e. BLAS: :func:`matmul4_into` is the
product as the OpenBLAS kernel of this machine forms it (each entry ``0 + fma(a3, b3, fma(a2, b2, fma(a1,
b1, a0 b0)))``), used only when :func:`matmul_matches_numpy` has found it equal to ``np.matmul`` bit for
bit on this machine (random, signed-zero and pose matrices; checked once per process), so another BLAS
or CPU kernel falls back to numpy's matmul instead of changing a bit.

``AVAILABLE`` is False without numba (or with ``AUV_FLEET_NUMBA=0``): the scalar plant then runs its pure-Python
RKMK4 stages (``auv_sim.rkmk``) and the campaigns their rows one by one on the scalar path (issue 20: the
vectorised loop has no numpy twin).
"""

from __future__ import annotations

import math
import os

from .se3_series import D_SERIES, LOG_PI_BRANCH, SERIES_THETA
from .se3_single import coefficients_single

__all__ = ['AVAILABLE', 'jit', 'coefficients', 'so3_rotate', 'exp_into', 'so3_log', 'log', 'matmul4_into',
           'matmul_matches_numpy']

AVAILABLE = False
if os.environ.get('AUV_FLEET_NUMBA', '1') != '0':
    try:
        import numba
        from numba import types as _types
        from numba.extending import intrinsic as _intrinsic
        AVAILABLE = True
    except ImportError:         # pragma: no cover - numba is pinned in requirements.lock
        AVAILABLE = False


def jit(f):
    """``numba.njit`` as the fleet kernels use it (on-disk cache, no GIL, numpy's float semantics: a
    division by zero gives inf/nan as numpy's, never an exception); ``f`` itself without numba."""
    if not AVAILABLE:
        return f
    return numba.njit(cache=True, nogil=True, error_model='numpy')(f)


coefficients = jit(coefficients_single)       # se3_single's own function compiled: A, B, C of theta
_D7, _D6, _D5, _D4, _D3, _D2, _D1, _D0 = D_SERIES[::-1]


@jit
def so3_rotate(wx, wy, wz, ax, ay, az, half):
    """``se3_single.so3_rotate_single``: ``so3_exp(w) @ a`` (``half`` = 0.5, module docstring)."""
    A, B, _ = coefficients((wx * wx + wy * wy + wz * wz) ** half)
    cx, cy, cz = wy * az - wz * ay, wz * ax - wx * az, wx * ay - wy * ax
    dx, dy, dz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
    return ax + A * cx + B * dx, ay + A * cy + B * dy, az + A * cz + B * dz


@jit
def exp_into(vx, vy, vz, wx, wy, wz, half, out, j):
    """``se3_single.exp_single((v, w))`` written into ``out[j]`` (a (N, 4, 4) array)."""
    theta = (wx * wx + wy * wy + wz * wz) ** half
    A, B, C = coefficients(theta)
    xx, yy, zz, xy, xz, yz = wx * wx, wy * wy, wz * wz, wx * wy, wx * wz, wy * wz
    e00, e01, e02 = 1.0 - B * (yy + zz), -A * wz + B * xy, A * wy + B * xz
    e10, e11, e12 = A * wz + B * xy, 1.0 - B * (xx + zz), -A * wx + B * yz
    e20, e21, e22 = -A * wy + B * xz, A * wx + B * yz, 1.0 - B * (xx + yy)
    if theta >= SERIES_THETA:
        # the single path's Newton-Schulz step: err = E^T E - I, E <- E - E err / 2 (sum() from the integer 0)
        r00 = (0.0 + e00 * e00 + e10 * e10 + e20 * e20) - 1.0
        r01 = (0.0 + e00 * e01 + e10 * e11 + e20 * e21) - 0.0
        r02 = (0.0 + e00 * e02 + e10 * e12 + e20 * e22) - 0.0
        r10 = (0.0 + e01 * e00 + e11 * e10 + e21 * e20) - 0.0
        r11 = (0.0 + e01 * e01 + e11 * e11 + e21 * e21) - 1.0
        r12 = (0.0 + e01 * e02 + e11 * e12 + e21 * e22) - 0.0
        r20 = (0.0 + e02 * e00 + e12 * e10 + e22 * e20) - 0.0
        r21 = (0.0 + e02 * e01 + e12 * e11 + e22 * e21) - 0.0
        r22 = (0.0 + e02 * e02 + e12 * e12 + e22 * e22) - 1.0
        e00, e01, e02, e10, e11, e12, e20, e21, e22 = (
            e00 - 0.5 * (0.0 + e00 * r00 + e01 * r10 + e02 * r20),
            e01 - 0.5 * (0.0 + e00 * r01 + e01 * r11 + e02 * r21),
            e02 - 0.5 * (0.0 + e00 * r02 + e01 * r12 + e02 * r22),
            e10 - 0.5 * (0.0 + e10 * r00 + e11 * r10 + e12 * r20),
            e11 - 0.5 * (0.0 + e10 * r01 + e11 * r11 + e12 * r21),
            e12 - 0.5 * (0.0 + e10 * r02 + e11 * r12 + e12 * r22),
            e20 - 0.5 * (0.0 + e20 * r00 + e21 * r10 + e22 * r20),
            e21 - 0.5 * (0.0 + e20 * r01 + e21 * r11 + e22 * r21),
            e22 - 0.5 * (0.0 + e20 * r02 + e21 * r12 + e22 * r22))
    tx = (1.0 - C * (yy + zz)) * vx + (-B * wz + C * xy) * vy + (B * wy + C * xz) * vz
    ty = (B * wz + C * xy) * vx + (1.0 - C * (xx + zz)) * vy + (-B * wx + C * yz) * vz
    tz = (-B * wy + C * xz) * vx + (B * wx + C * yz) * vy + (1.0 - C * (xx + yy)) * vz
    out[j, 0, 0], out[j, 0, 1], out[j, 0, 2], out[j, 0, 3] = e00, e01, e02, tx
    out[j, 1, 0], out[j, 1, 1], out[j, 1, 2], out[j, 1, 3] = e10, e11, e12, ty
    out[j, 2, 0], out[j, 2, 1], out[j, 2, 2], out[j, 2, 3] = e20, e21, e22, tz
    out[j, 3, 0], out[j, 3, 1], out[j, 3, 2], out[j, 3, 3] = 0.0, 0.0, 0.0, 1.0


@jit
def so3_log(r00, r01, r02, r10, r11, r12, r20, r21, r22, half):
    """``se3_single.so3_log_single`` -> ``(wx, wy, wz)``, ``|w| <= pi``."""
    sx, sy, sz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)
    sin_t = (sx * sx + sy * sy + sz * sz) ** half
    cos_t = 0.5 * (r00 + r11 + r22 - 1.0)
    theta = math.atan2(sin_t, cos_t)
    if theta <= LOG_PI_BRANCH:
        ratio = 1.0 + theta * theta / 6.0 if theta < 1e-4 else theta / sin_t
        return ratio * sx, ratio * sy, ratio * sz
    s00, s01, s02 = r00 - cos_t, 0.5 * (r01 + r10), 0.5 * (r02 + r20)
    s11, s12, s22 = r11 - cos_t, 0.5 * (r12 + r21), r22 - cos_t
    # k = max(range(3), key=S[i][i]): the first index of the largest diagonal entry, as max() walks
    skk, a0, a1, a2 = s00, s00, s01, s02
    if s11 > skk:
        skk, a0, a1, a2 = s11, s01, s11, s12
    if s22 > skk:
        skk, a0, a1, a2 = s22, s02, s12, s22
    x = skk * (1.0 - cos_t)
    denom = (1e-300 if 1e-300 > x else x) ** half       # max(x, 1e-300), as Python's max (x when x is nan)
    ax, ay, az = a0 / denom, a1 / denom, a2 / denom
    sign = -1.0 if ax * sx + ay * sy + az * sz < 0.0 else 1.0
    return sign * theta * ax, sign * theta * ay, sign * theta * az


@jit
def log(r00, r01, r02, px, r10, r11, r12, py, r20, r21, r22, pz, half):
    """``se3_single.log_single`` of the pose with top rows ``(r00 r01 r02 px) (r10 ..) (r20 ..)`` -> ``(v, w)``."""
    wx, wy, wz = so3_log(r00, r01, r02, r10, r11, r12, r20, r21, r22, half)
    t2 = wx * wx + wy * wy + wz * wz
    theta = t2 ** half
    if theta < SERIES_THETA:
        D = (((((((_D7 * t2 + _D6) * t2 + _D5) * t2 + _D4) * t2 + _D3) * t2 + _D2) * t2 + _D1) * t2 + _D0)
    else:
        D = (1.0 - 0.5 * theta * math.sin(theta) / (1.0 - math.cos(theta))) / t2
    cx, cy, cz = wy * pz - wz * py, wz * px - wx * pz, wx * py - wy * px
    dx, dy, dz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
    return (px - 0.5 * cx + D * dx, py - 0.5 * cy + D * dy, pz - 0.5 * cz + D * dz, wx, wy, wz)


# ---- 4x4 products as BLAS forms them --------------------------------------------------------------------------

if AVAILABLE:
    @_intrinsic
    def _fma(typingctx, a, b, c):
        """``a * b + c`` with one rounding (LLVM's ``llvm.fma.f64``)."""
        sig = _types.float64(_types.float64, _types.float64, _types.float64)

        def codegen(context, builder, signature, args):
            return builder.fma(*args)
        return sig, codegen
else:  # pragma: no cover
    def _fma(a, b, c):
        return a * b + c


@jit
def matmul4_into(A, B, out, j):
    """``out[j] = A[j] @ B[j]`` for (N, 4, 4) arrays, each entry as the OpenBLAS kernel forms it (module
    docstring; only where :func:`matmul_matches_numpy`)."""
    for r in range(4):
        a0, a1, a2, a3 = A[j, r, 0], A[j, r, 1], A[j, r, 2], A[j, r, 3]
        for c in range(4):
            out[j, r, c] = 0.0 + _fma(a3, B[j, 3, c], _fma(a2, B[j, 2, c], _fma(a1, B[j, 1, c], a0 * B[j, 0, c])))


@jit
def _matmul4_all(A, B, out):
    for j in range(A.shape[0]):
        matmul4_into(A, B, out, j)


_MATMUL_OK = None


def matmul_matches_numpy() -> bool:
    """Whether :func:`matmul4_into` gives ``np.matmul``'s (and the 2-D ``@``'s) bits on this machine: checked
    once per process on 3 x 4096 products (normal entries; entries 0.0, -0.0 or normal; poses)."""
    global _MATMUL_OK
    if _MATMUL_OK is None:
        if not AVAILABLE:
            _MATMUL_OK = False
            return False
        import numpy as np
        rng = np.random.default_rng(20261216)
        n = 4096
        cases = [(rng.normal(size=(n, 4, 4)), rng.normal(size=(n, 4, 4)))]
        pick = rng.integers(0, 3, size=(2, n, 4, 4))
        cases.append(tuple(np.where(pick[i] == 0, 0.0, np.where(pick[i] == 1, -0.0, rng.normal(size=(n, 4, 4))))
                           for i in range(2)))
        poses = rng.normal(size=(2, n, 4, 4))
        poses[:, :, 3] = (0.0, 0.0, 0.0, 1.0)
        poses[:, : n // 2, :3, :3] = np.eye(3)            # the start pose: exact zeros and ones
        cases.append((poses[0], poses[1]))
        ok = True
        for A, B in cases:
            out = np.empty_like(A)
            _matmul4_all(A, B, out)
            ref = np.matmul(A, B)
            two_d = np.array([a @ b for a, b in zip(A[:256], B[:256])])
            ok = ok and np.array_equal(out.view(np.int64), ref.view(np.int64)) and np.array_equal(
                out[:256].view(np.int64), two_d.view(np.int64))
        _MATMUL_OK = bool(ok)
    return _MATMUL_OK
