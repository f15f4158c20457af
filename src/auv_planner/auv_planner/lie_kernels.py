"""SE(3) on scalars for the compiled kernels: the exponential, coadjoint and bracket of one twist, the
log and products of poses given as 12 floats (``R`` row-major, ``p``), ``Ad`` and ``ad`` into 6x6 arrays
(the formulas of ``auv_msgs_py.se3``: ``exp_cm`` / ``coadjoint_cm`` / ``bracket_cm`` / ``log_single``)."""

from __future__ import annotations

import math

from .numba_config import jit

__all__ = ['exp12', 'coad12', 'bracket', 'log12', 'mul12', 'Ad_into', 'ad_into', 'inv_pose', 'mul_pose',
           'matmul6']

# series threshold of the exponential (as se3_cm.exp_cm) and the log's D coefficient series (se3_series.D_SERIES)
_EXP_POLY2 = 0.0625       # (0.25 rad)^2: below, the exponential's coefficients by their series
_LOG_SERIES = 0.5
_D0, _D1, _D2, _D3 = 1 / 12, 1 / 720, 1 / 30240, 1 / 1209600
_D4, _D5, _D6, _D7 = 1 / 47900160, 691 / 1307674368000, 1 / 74724249600, 3617 / 10670622842880000


@jit
def exp12(vx, vy, vz, wx, wy, wz):
    """``exp(hat(v, w)) = [[E, t], [0, 1]]`` of one twist (se3_cm.exp_cm): returns ``E`` row-major
    (9 floats) then ``t`` (3 floats)."""
    th2 = wx * wx + wy * wy + wz * wz
    if th2 < _EXP_POLY2:
        # below 0.25 rad (every integrator step of a plan): Taylor polynomials in th^2, truncation
        # < 1e-17, no sqrt or sin (they were most of the cost of a step)
        A = 1.0 + th2 * (-1 / 6 + th2 * (1 / 120 + th2 * (-1 / 5040 + th2 * (1 / 362880 + th2 * (-1 / 39916800)))))
        B = 0.5 + th2 * (-1 / 24 + th2 * (1 / 720 + th2 * (-1 / 40320 + th2 * (1 / 3628800 + th2 * (-1 / 479001600)))))
        C = 1 / 6 + th2 * (-1 / 120 + th2 * (1 / 5040 + th2 * (-1 / 362880 + th2 * (1 / 39916800
                                                                                + th2 * (-1 / 6227020800)))))
    else:
        th = math.sqrt(th2)
        s = math.sin(th)
        A = s / th
        hs = math.sin(0.5 * th) / th
        B = 2.0 * hs * hs
        C = (th - s) / (th2 * th)
    cx, cy, cz = wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx
    dx, dy, dz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
    c = 1.0 - B * th2
    Bx, By, Bz = B * wx, B * wy, B * wz
    Ax, Ay, Az = A * wx, A * wy, A * wz
    return (Bx * wx + c, Bx * wy - Az, Bx * wz + Ay,
            By * wx + Az, By * wy + c, By * wz - Ax,
            Bz * wx - Ay, Bz * wy + Ax, Bz * wz + c,
            vx + B * cx + C * dx, vy + B * cy + C * dy, vz + B * cz + C * dz)


@jit
def coad12(F, m0, m1, m2, m3, m4, m5):
    """``Ad_F^T mu = (E^T mu_v, E^T (mu_w + mu_v x t))`` for ``F`` = :func:`exp12`'s 12-tuple
    (se3_cm.coadjoint_cm)."""
    e00, e01, e02, e10, e11, e12, e20, e21, e22, t0, t1, t2 = F
    b0 = m3 + m1 * t2 - m2 * t1
    b1 = m4 + m2 * t0 - m0 * t2
    b2 = m5 + m0 * t1 - m1 * t0
    return (e00 * m0 + e10 * m1 + e20 * m2, e01 * m0 + e11 * m1 + e21 * m2, e02 * m0 + e12 * m1 + e22 * m2,
            e00 * b0 + e10 * b1 + e20 * b2, e01 * b0 + e11 * b1 + e21 * b2, e02 * b0 + e12 * b1 + e22 * b2)


@jit
def bracket(a0, a1, a2, a3, a4, a5, b0, b1, b2, b3, b4, b5):
    """``[a, b] = (w_a x v_b + v_a x w_b, w_a x w_b)`` (se3.bracket_cm)."""
    return (a4 * b2 - a5 * b1 + a1 * b5 - a2 * b4,
            a5 * b0 - a3 * b2 + a2 * b3 - a0 * b5,
            a3 * b1 - a4 * b0 + a0 * b4 - a1 * b3,
            a4 * b5 - a5 * b4,
            a5 * b3 - a3 * b5,
            a3 * b4 - a4 * b3)


@jit
def log12(g):
    """``log`` of a pose given as 12 floats (R row-major, p): 6 floats (se3_single.log_single)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz = g
    sx = 0.5 * (r21 - r12)
    sy = 0.5 * (r02 - r20)
    sz = 0.5 * (r10 - r01)
    sin_t = math.sqrt(sx * sx + sy * sy + sz * sz)
    cos_t = 0.5 * (r00 + r11 + r22 - 1.0)
    theta = math.atan2(sin_t, cos_t)
    if theta <= 0.5 * math.pi:
        ratio = 1.0 + theta * theta / 6.0 if theta < 1e-4 else theta / sin_t
        wx, wy, wz = ratio * sx, ratio * sy, ratio * sz
    else:
        # axis from the symmetric part (R + R^T)/2 - cos(theta) I = (1 - cos theta) a a^T
        d0, d1, d2 = r00 - cos_t, r11 - cos_t, r22 - cos_t
        if d0 >= d1 and d0 >= d2:
            best, c0, c1, c2 = d0, d0, 0.5 * (r10 + r01), 0.5 * (r20 + r02)
        elif d1 >= d2:
            best, c0, c1, c2 = d1, 0.5 * (r01 + r10), d1, 0.5 * (r21 + r12)
        else:
            best, c0, c1, c2 = d2, 0.5 * (r02 + r20), 0.5 * (r12 + r21), d2
        denom = math.sqrt(max(best * (1.0 - cos_t), 1e-300))
        ax, ay, az = c0 / denom, c1 / denom, c2 / denom
        sign = -1.0 if ax * sx + ay * sy + az * sz < 0.0 else 1.0
        wx, wy, wz = sign * theta * ax, sign * theta * ay, sign * theta * az
    t2 = wx * wx + wy * wy + wz * wz
    th = math.sqrt(t2)
    if th < _LOG_SERIES:
        D = _D7
        D = D * t2 + _D6
        D = D * t2 + _D5
        D = D * t2 + _D4
        D = D * t2 + _D3
        D = D * t2 + _D2
        D = D * t2 + _D1
        D = D * t2 + _D0
    else:
        D = (1.0 - 0.5 * th * math.sin(th) / (1.0 - math.cos(th))) / t2
    cx, cy, cz = wy * pz - wz * py, wz * px - wx * pz, wx * py - wy * px
    dx, dy, dz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
    return (px - 0.5 * cx + D * dx, py - 0.5 * cy + D * dy, pz - 0.5 * cz + D * dz, wx, wy, wz)


@jit
def mul12(a, b):
    """Product of two poses given as 12 floats (R row-major, p)."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22, ap0, ap1, ap2 = a
    b00, b01, b02, b10, b11, b12, b20, b21, b22, bp0, bp1, bp2 = b
    return (a00 * b00 + a01 * b10 + a02 * b20, a00 * b01 + a01 * b11 + a02 * b21, a00 * b02 + a01 * b12 + a02 * b22,
            a10 * b00 + a11 * b10 + a12 * b20, a10 * b01 + a11 * b11 + a12 * b21, a10 * b02 + a11 * b12 + a12 * b22,
            a20 * b00 + a21 * b10 + a22 * b20, a20 * b01 + a21 * b11 + a22 * b21, a20 * b02 + a21 * b12 + a22 * b22,
            ap0 + a00 * bp0 + a01 * bp1 + a02 * bp2, ap1 + a10 * bp0 + a11 * bp1 + a12 * bp2,
            ap2 + a20 * bp0 + a21 * bp1 + a22 * bp2)


@jit
def Ad_into(R, p, out):
    """``Ad_g = [[R, p^ R], [0, R]]`` (se3.Ad)."""
    for i in range(6):
        for j in range(6):
            out[i, j] = 0.0
    for i in range(3):
        for j in range(3):
            out[i, j] = R[i, j]
            out[3 + i, 3 + j] = R[i, j]
    for j in range(3):
        out[0, 3 + j] = p[1] * R[2, j] - p[2] * R[1, j]
        out[1, 3 + j] = p[2] * R[0, j] - p[0] * R[2, j]
        out[2, 3 + j] = p[0] * R[1, j] - p[1] * R[0, j]


@jit
def ad_into(x, out):
    """``ad_x = [[w^, v^], [0, w^]]`` (se3.ad)."""
    for i in range(6):
        for j in range(6):
            out[i, j] = 0.0
    v0, v1, v2, w0, w1, w2 = x[0], x[1], x[2], x[3], x[4], x[5]
    for o in (0, 3):
        out[o + 0, o + 1], out[o + 0, o + 2] = -w2, w1
        out[o + 1, o + 0], out[o + 1, o + 2] = w2, -w0
        out[o + 2, o + 0], out[o + 2, o + 1] = -w1, w0
    out[0, 4], out[0, 5] = -v2, v1
    out[1, 3], out[1, 5] = v2, -v0
    out[2, 3], out[2, 4] = -v1, v0


@jit
def inv_pose(R, p, Ri, pi):
    for i in range(3):
        for j in range(3):
            Ri[i, j] = R[j, i]
    for i in range(3):
        pi[i] = -(Ri[i, 0] * p[0] + Ri[i, 1] * p[1] + Ri[i, 2] * p[2])


@jit
def mul_pose(Ra, pa, Rb, pb, Rc, pc):
    """``(Rc, pc) = (Ra, pa) (Rb, pb)`` (outputs distinct from inputs)."""
    for i in range(3):
        pc[i] = pa[i] + Ra[i, 0] * pb[0] + Ra[i, 1] * pb[1] + Ra[i, 2] * pb[2]
        for j in range(3):
            Rc[i, j] = Ra[i, 0] * Rb[0, j] + Ra[i, 1] * Rb[1, j] + Ra[i, 2] * Rb[2, j]


@jit
def matmul6(A, B, C):
    for i in range(6):
        for j in range(6):
            s = 0.0
            for k in range(6):
                s += A[i, k] * B[k, j]
            C[i, j] = s
