"""Compiled kernels of the multiple-shooting solver (numba, ``cache=True``), scalar code on 6-vectors.

The numpy path (:mod:`integrators`, :mod:`multiple_shooting`) batches (starts) x (segments) x 7
trajectories per call, but a plan is small (128 steps, 32 segments, a few starts), so numpy's
per-call overhead on 6-vectors dominated it (~60 % of a plan in the RKMK4 stages).  These kernels
run the same arithmetic as scalar loops:

* :func:`flow` - one extremal segment (paper's scheme or RKMK4, the formulas of :mod:`integrators`
  and ``auv_msgs_py.se3.exp_cm`` / ``coadjoint_cm`` / ``bracket_cm``), end pose and cost;
* :func:`ms_evaluate` - the multiple-shooting residuals ``r_j = log(g_{j+1}^-1 g_j h_j)`` and the
  Jacobian blocks of :mod:`multiple_shooting` (``dr_j/dmu_j`` by forward differences of the
  segment flow, relative step 1e-7; the pose couplings in closed form), for every start;
* :func:`arrow_solve` - the damped normal equations, block-tridiagonal sweep plus a 6x6 Schur
  complement (6x6 Cholesky factorisations).

numba is optional: without it (or with ``AUV_PLANNER_NUMBA=0``) the planner runs the numpy path,
which the tests check equal to these kernels.  The on-disk cache goes next to this file when that
is writable, else to ``NUMBA_CACHE_DIR`` (set here to a per-user directory when it is not set), so a
read-only, non-editable install still caches its compiled code.
"""

from __future__ import annotations

import math
import os
import tempfile
import threading

import numpy as np

__all__ = ['AVAILABLE', 'INTEGRATOR_IDS', 'flow', 'flow_nodes', 'ms_evaluate', 'arrow_solve', 'apply_step',
           'conservation', 'assemble', 'lu_factor', 'lu_solve', 'orthonormalize', 'matmul', 'warm_up', 'ready',
           'wait_compiled', 'settled', 'cache_dir', 'SETTLE_S']

INTEGRATOR_IDS = {'paper': 0, 'rkmk4': 1, 'split4': 2}
_Y1 = 1.0 / (2.0 - 2.0 ** (1.0 / 3.0))
_Y2 = 1.0 - 2.0 * _Y1


def _writable(path: str) -> bool:
    try:
        os.makedirs(path, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=path, prefix='.probe', delete=True)
        probe.close()
        return True
    except OSError:
        return False


def _choose_cache_dir() -> str | None:
    """Where numba's cache lives: beside the source when writable, else a per-user directory."""
    if os.environ.get('NUMBA_CACHE_DIR'):
        return os.environ['NUMBA_CACHE_DIR']
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), '__pycache__')
    if _writable(here):
        return None                      # numba's default (in-tree) locator
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    for root in (base, tempfile.gettempdir()):
        d = os.path.join(root, f'auv_planner-numba-{os.getuid() if hasattr(os, "getuid") else "user"}')
        if _writable(d):
            return d
    return None


AVAILABLE = False
_CACHE_DIR = None
if os.environ.get('AUV_PLANNER_NUMBA', '1') != '0':
    try:
        _CACHE_DIR = _choose_cache_dir()
        if _CACHE_DIR is not None and not os.environ.get('NUMBA_CACHE_DIR'):
            os.environ['NUMBA_CACHE_DIR'] = _CACHE_DIR
        import numba
        if _CACHE_DIR is not None:
            numba.config.CACHE_DIR = _CACHE_DIR
        AVAILABLE = True
    except ImportError:          # pragma: no cover - numba is pinned in requirements.lock
        AVAILABLE = False


def cache_dir() -> str | None:
    """The directory of the compiled-code cache (``None``: beside the source, numba's default)."""
    return _CACHE_DIR


if AVAILABLE:
    def _jit(f):
        return numba.njit(cache=True, nogil=True, error_model='numpy')(f)
else:  # pragma: no cover
    def _jit(f):
        return f

# series threshold of the exponential (as se3.exp_cm) and the log's D coefficient series (se3._D_SERIES)
_EXP_POLY2 = 0.0625       # (0.25 rad)^2: below, the exponential's coefficients by their series
_LOG_SERIES = 0.5
_D0, _D1, _D2, _D3 = 1 / 12, 1 / 720, 1 / 30240, 1 / 1209600
_D4, _D5, _D6, _D7 = 1 / 47900160, 691 / 1307674368000, 1 / 74724249600, 3617 / 10670622842880000
_FD_REL = 1e-7
_FD_CENTRAL = 6e-6      # ~ eps^(1/3): central differences, error ~1e-10 relative
_FD_FIVE = 7e-4         # ~ eps^(1/5): the five-point stencil, error ~1e-12 relative


@_jit
def _exp(vx, vy, vz, wx, wy, wz):
    """``exp(hat(v, w)) = [[E, t], [0, 1]]`` of one twist (se3.exp_cm): returns ``E`` row-major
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


@_jit
def _coad(F, m0, m1, m2, m3, m4, m5):
    """``Ad_F^T mu = (E^T mu_v, E^T (mu_w + mu_v x t))`` for ``F`` = :func:`_exp`'s 12-tuple
    (se3.coadjoint_cm)."""
    e00, e01, e02, e10, e11, e12, e20, e21, e22, t0, t1, t2 = F
    b0 = m3 + m1 * t2 - m2 * t1
    b1 = m4 + m2 * t0 - m0 * t2
    b2 = m5 + m0 * t1 - m1 * t0
    return (e00 * m0 + e10 * m1 + e20 * m2, e01 * m0 + e11 * m1 + e21 * m2, e02 * m0 + e12 * m1 + e22 * m2,
            e00 * b0 + e10 * b1 + e20 * b2, e01 * b0 + e11 * b1 + e21 * b2, e02 * b0 + e12 * b1 + e22 * b2)


@_jit
def _bracket(a0, a1, a2, a3, a4, a5, b0, b1, b2, b3, b4, b5):
    """``[a, b] = (w_a x v_b + v_a x w_b, w_a x w_b)`` (se3.bracket_cm)."""
    return (a4 * b2 - a5 * b1 + a1 * b5 - a2 * b4,
            a5 * b0 - a3 * b2 + a2 * b3 - a0 * b5,
            a3 * b1 - a4 * b0 + a0 * b4 - a1 * b3,
            a4 * b5 - a5 * b4,
            a5 * b3 - a3 * b5,
            a3 * b4 - a4 * b3)


@_jit
def _stage(mu, c, u):
    """RKMK4 stage (integrators._stage): ``m = Ad_exp(u)^T mu``, ``f = dH/dmu(m)``,
    ``k = f + [u,f]/2 + [u,[u,f]]/12``; returns ``k`` (6 floats) and the running cost ``2 H(m)``."""
    F = _exp(u[0], u[1], u[2], u[3], u[4], u[5])
    m = _coad(F, mu[0], mu[1], mu[2], mu[3], mu[4], mu[5])
    f0, f1, f2, f3, f4, f5 = m[0] * c[0], m[1] * c[1], m[2] * c[2], m[3] * c[3], m[4] * c[4], m[5] * c[5]
    L = f0 * m[0] + f1 * m[1] + f2 * m[2] + f3 * m[3] + f4 * m[4] + f5 * m[5]
    a = _bracket(u[0], u[1], u[2], u[3], u[4], u[5], f0, f1, f2, f3, f4, f5)
    b = _bracket(u[0], u[1], u[2], u[3], u[4], u[5], a[0], a[1], a[2], a[3], a[4], a[5])
    k = (f0 + 0.5 * a[0] + b[0] / 12.0, f1 + 0.5 * a[1] + b[1] / 12.0, f2 + 0.5 * a[2] + b[2] / 12.0,
         f3 + 0.5 * a[3] + b[3] / 12.0, f4 + 0.5 * a[4] + b[4] / 12.0, f5 + 0.5 * a[5] + b[5] / 12.0)
    return k, L


@_jit
def _flow_split(mu, c, h, n):
    """``'split4'`` (integrators._step_split4): Yoshida's triple jump of Strang steps of the exact
    surge flow and the exact pitch-yaw flow (``c_q = c_r``); ``mu_p`` is conserved to round-off."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    p0, p1, p2 = 0.0, 0.0, 0.0
    m0, m1, m2, m3, m4, m5 = mu
    cu, ci = c[0], c[4]
    J = 0.0
    for _ in range(n):
        for jump in range(3):
            tau = (_Y2 if jump == 1 else _Y1) * h
            for part in range(3):
                if part != 1:                      # surge for tau / 2: translation d along body x
                    d = 0.5 * tau * cu * m0
                    J += 0.5 * tau * cu * m0 * m0
                    p0 += r00 * d
                    p1 += r10 * d
                    p2 += r20 * d
                    m4, m5 = m4 + m2 * d, m5 - m1 * d
                else:                              # pitch-yaw for tau: R = exp(tau (w0 + k e_x)) Rx(-k tau)
                    k = ci * m3
                    J += tau * ci * (m4 * m4 + m5 * m5)
                    A = _exp(0.0, 0.0, 0.0, tau * k, tau * ci * m4, tau * ci * m5)
                    B = _exp(0.0, 0.0, 0.0, -tau * k, 0.0, 0.0)
                    F = _mul12(A, B)
                    e00, e01, e02, e10, e11, e12, e20, e21, e22 = F[0], F[1], F[2], F[3], F[4], F[5], F[6], F[7], F[8]
                    r00, r01, r02 = (r00 * e00 + r01 * e10 + r02 * e20, r00 * e01 + r01 * e11 + r02 * e21,
                                     r00 * e02 + r01 * e12 + r02 * e22)
                    r10, r11, r12 = (r10 * e00 + r11 * e10 + r12 * e20, r10 * e01 + r11 * e11 + r12 * e21,
                                     r10 * e02 + r11 * e12 + r12 * e22)
                    r20, r21, r22 = (r20 * e00 + r21 * e10 + r22 * e20, r20 * e01 + r21 * e11 + r22 * e21,
                                     r20 * e02 + r21 * e12 + r22 * e22)
                    m0, m1, m2, m3, m4, m5 = (e00 * m0 + e10 * m1 + e20 * m2, e01 * m0 + e11 * m1 + e21 * m2,
                                              e02 * m0 + e12 * m1 + e22 * m2, e00 * m3 + e10 * m4 + e20 * m5,
                                              e01 * m3 + e11 * m4 + e21 * m5, e02 * m3 + e12 * m4 + e22 * m5)
    return (r00, r01, r02, r10, r11, r12, r20, r21, r22, p0, p1, p2), (m0, m1, m2, m3, m4, m5), J


@_jit
def _flow(mu0, cinv, h, n, integrator):
    """:func:`flow` returning tuples: ``(R row-major 9, p 3)``, ``mu (6)``, cost."""
    c = (cinv[0], cinv[1], cinv[2], cinv[3], cinv[4], cinv[5])
    mu = (mu0[0], mu0[1], mu0[2], mu0[3], mu0[4], mu0[5])
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    p0, p1, p2 = 0.0, 0.0, 0.0
    J = 0.0
    hh = 0.5 * h
    h6 = h / 6.0
    if integrator == 2:
        return _flow_split(mu, c, h, n)
    for _ in range(n):
        k1 = (mu[0] * c[0], mu[1] * c[1], mu[2] * c[2], mu[3] * c[3], mu[4] * c[4], mu[5] * c[5])
        L1 = k1[0] * mu[0] + k1[1] * mu[1] + k1[2] * mu[2] + k1[3] * mu[3] + k1[4] * mu[4] + k1[5] * mu[5]
        if integrator == 0:
            v = (h * k1[0], h * k1[1], h * k1[2], h * k1[3], h * k1[4], h * k1[5])
            J += h * L1
        else:
            # stages 2-4 in one loop (one inlined copy of the stage): u = a k_prev, weights 2, 2, 1
            acc = k1
            Lacc = L1
            kp = k1
            for st in range(3):
                a = hh if st < 2 else h
                w = 2.0 if st < 2 else 1.0
                kp, L = _stage(mu, c, (a * kp[0], a * kp[1], a * kp[2], a * kp[3], a * kp[4], a * kp[5]))
                acc = (acc[0] + w * kp[0], acc[1] + w * kp[1], acc[2] + w * kp[2], acc[3] + w * kp[3],
                       acc[4] + w * kp[4], acc[5] + w * kp[5])
                Lacc += w * L
            v = (h6 * acc[0], h6 * acc[1], h6 * acc[2], h6 * acc[3], h6 * acc[4], h6 * acc[5])
            J += h6 * Lacc
        F = _exp(v[0], v[1], v[2], v[3], v[4], v[5])
        e00, e01, e02, e10, e11, e12, e20, e21, e22, t0, t1, t2 = F
        # g <- g F: p += R t, R <- R E (se3.compose_cm)
        p0 += r00 * t0 + r01 * t1 + r02 * t2
        p1 += r10 * t0 + r11 * t1 + r12 * t2
        p2 += r20 * t0 + r21 * t1 + r22 * t2
        r00, r01, r02 = (r00 * e00 + r01 * e10 + r02 * e20, r00 * e01 + r01 * e11 + r02 * e21,
                         r00 * e02 + r01 * e12 + r02 * e22)
        r10, r11, r12 = (r10 * e00 + r11 * e10 + r12 * e20, r10 * e01 + r11 * e11 + r12 * e21,
                         r10 * e02 + r11 * e12 + r12 * e22)
        r20, r21, r22 = (r20 * e00 + r21 * e10 + r22 * e20, r20 * e01 + r21 * e11 + r22 * e21,
                         r20 * e02 + r21 * e12 + r22 * e22)
        mu = _coad(F, mu[0], mu[1], mu[2], mu[3], mu[4], mu[5])
    return (r00, r01, r02, r10, r11, r12, r20, r21, r22, p0, p1, p2), mu, J


@_jit
def flow(mu0, cinv, h, n, integrator, R, p, mu):
    """Integrate one extremal segment of ``n`` steps of size ``h`` from ``g = I``, costate ``mu0``;
    ``integrator`` 0 = the paper's scheme, 1 = RKMK4 (:data:`INTEGRATOR_IDS`).

    Writes the end pose ``R (3,3), p (3,)`` and costate ``mu (6,)``; returns the cost of the segment
    (``integrators`` module doc: the paper's exact piecewise-constant cost, RKMK4's stage quadrature).
    """
    g, m, J = _flow(mu0, cinv, h, n, integrator)
    for i in range(3):
        p[i] = g[9 + i]
        for j in range(3):
            R[i, j] = g[3 * i + j]
    for i in range(6):
        mu[i] = m[i]
    return J


@_jit
def _log(R, p, out):
    """``log([[R, p], [0, 1]])`` (se3.log_single) into ``out (6,)``."""
    v = _log12((R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2], p[0], p[1], p[2]))
    for i in range(6):
        out[i] = v[i]


@_jit
def _log12(g):
    """``log`` of a pose given as 12 floats (R row-major, p): 6 floats (se3.log_single)."""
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


@_jit
def _mul12(a, b):
    """Product of two poses given as 12 floats (R row-major, p)."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22, ap0, ap1, ap2 = a
    b00, b01, b02, b10, b11, b12, b20, b21, b22, bp0, bp1, bp2 = b
    return (a00 * b00 + a01 * b10 + a02 * b20, a00 * b01 + a01 * b11 + a02 * b21, a00 * b02 + a01 * b12 + a02 * b22,
            a10 * b00 + a11 * b10 + a12 * b20, a10 * b01 + a11 * b11 + a12 * b21, a10 * b02 + a11 * b12 + a12 * b22,
            a20 * b00 + a21 * b10 + a22 * b20, a20 * b01 + a21 * b11 + a22 * b21, a20 * b02 + a21 * b12 + a22 * b22,
            ap0 + a00 * bp0 + a01 * bp1 + a02 * bp2, ap1 + a10 * bp0 + a11 * bp1 + a12 * bp2,
            ap2 + a20 * bp0 + a21 * bp1 + a22 * bp2)


@_jit
def _Ad(R, p, out):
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


@_jit
def _ad(x, out):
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


@_jit
def _inv_pose(R, p, Ri, pi):
    for i in range(3):
        for j in range(3):
            Ri[i, j] = R[j, i]
    for i in range(3):
        pi[i] = -(Ri[i, 0] * p[0] + Ri[i, 1] * p[1] + Ri[i, 2] * p[2])


@_jit
def _mul_pose(Ra, pa, Rb, pb, Rc, pc):
    """``(Rc, pc) = (Ra, pa) (Rb, pb)`` (outputs distinct from inputs)."""
    for i in range(3):
        pc[i] = pa[i] + Ra[i, 0] * pb[0] + Ra[i, 1] * pb[1] + Ra[i, 2] * pb[2]
        for j in range(3):
            Rc[i, j] = Ra[i, 0] * Rb[0, j] + Ra[i, 1] * Rb[1, j] + Ra[i, 2] * Rb[2, j]


@_jit
def _matmul6(A, B, C):
    for i in range(6):
        for j in range(6):
            s = 0.0
            for k in range(6):
                s += A[i, k] * B[k, j]
            C[i, j] = s


@_jit
def ms_evaluate(m, joints, cinv, seg_h, n, integrator, r, dm, dgj, dgn, cost, jac):
    """Residuals, Jacobian blocks and cost of the multiple-shooting system for every start.

    ``m (S,6)``, ``joints (S,K+1,4,4)``, ``cinv (S,6)``, ``seg_h (K,)``; writes ``r (S,K,6)``,
    ``dm, dgj, dgn (S,K,6,6)`` (multiple_shooting._evaluate: ``dr_j/dm``, ``dr_j/dg_j``,
    ``dr_j/dg_{j+1}``) and ``cost (S,)``.  ``jac``: 0 residuals and cost only, 1 the ``dr_j/dmu_j``
    blocks by forward differences (relative step 1e-7, error ~1e-8), 2 by central differences (~1e-10),
    3 by the five-point stencil (~1e-12: refine_valley's softest directions are at ~3e-10 of the largest).
    """
    S = m.shape[0]
    K = joints.shape[1] - 1
    Rj = np.empty((3, 3))
    pj = np.empty(3)
    Rn_i = np.empty((3, 3))
    pn_i = np.empty(3)
    Cr = np.empty((3, 3))
    Cp = np.empty(3)
    Rh = np.empty((3, 3))
    ph = np.empty(3)
    RE = np.empty((3, 3))
    pE = np.empty(3)
    Ri = np.empty((3, 3))
    pi = np.empty(3)
    R2 = np.empty((3, 3))
    p2 = np.empty(3)
    Adg = np.empty((6, 6))
    A6 = np.empty((6, 6))
    B6 = np.empty((6, 6))
    Jri = np.empty((6, 6))
    adr = np.empty((6, 6))
    G = np.empty((6, 6))
    Kmat = np.empty((6, 6))
    mu = np.empty(6)
    pert = np.empty(6)
    r0 = np.empty(6)
    for s in range(S):
        cs = cinv[s]
        cost[s] = 0.0
        for j in range(K):
            for a in range(3):
                pj[a] = joints[s, j, a, 3]
                for b in range(3):
                    Rj[a, b] = joints[s, j, a, b]
            for a in range(3):
                p2[a] = joints[s, j + 1, a, 3]
                for b in range(3):
                    R2[a, b] = joints[s, j + 1, a, b]
            _inv_pose(R2, p2, Rn_i, pn_i)
            _mul_pose(Rn_i, pn_i, Rj, pj, Cr, Cp)                  # C = g_{j+1}^-1 g_j
            _Ad(Rj, pj, Adg)
            for a in range(6):                                     # mu_j = Ad_{g_j}^T m
                acc = 0.0
                for b in range(6):
                    acc += Adg[b, a] * m[s, b]
                mu[a] = acc
            C12 = (Cr[0, 0], Cr[0, 1], Cr[0, 2], Cr[1, 0], Cr[1, 1], Cr[1, 2], Cr[2, 0], Cr[2, 1], Cr[2, 2],
                   Cp[0], Cp[1], Cp[2])
            # the segment flow and its 6 forward-difference copies, or 12 central ones (jac = 2; one
            # call site: one inlined copy)
            ndir = 0 if jac == 0 else (6 if jac == 1 else (12 if jac == 2 else 24))
            for i in range(-1, ndir):
                d = 0.0
                c = 0
                q = 0
                for a in range(6):
                    pert[a] = mu[a]
                if i >= 0:
                    c = i % 6
                    q = i // 6                      # stencil point: +d, -d, +2d, -2d
                    d = (_FD_REL if jac == 1 else (_FD_CENTRAL if jac == 2 else _FD_FIVE)) * (1.0 + abs(mu[c]))
                    pert[c] += (1.0 if q == 0 else (-1.0 if q == 1 else (2.0 if q == 2 else -2.0))) * d
                hk, _, Jseg = _flow(pert, cs, seg_h[j], n, integrator)
                Eg = _mul12(C12, hk)
                rk = _log12(Eg)
                if i < 0:
                    cost[s] += Jseg
                    for a in range(6):
                        r0[a] = rk[a]
                        r[s, j, a] = rk[a]
                    for a in range(3):
                        ph[a] = hk[9 + a]
                        pE[a] = Eg[9 + a]
                        for b in range(3):
                            Rh[a, b] = hk[3 * a + b]
                            RE[a, b] = Eg[3 * a + b]
                elif jac == 1:
                    for a in range(6):
                        G[a, i] = (rk[a] - r0[a]) / d
                elif jac == 2:
                    if q == 0:
                        for a in range(6):
                            G[a, c] = rk[a]
                    else:
                        for a in range(6):
                            G[a, c] = (G[a, c] - rk[a]) / (2.0 * d)
                else:                               # (8 f(+d) - 8 f(-d) - f(+2d) + f(-2d)) / 12 d
                    w = 8.0 if q == 0 else (-8.0 if q == 1 else (-1.0 if q == 2 else 1.0))
                    for a in range(6):
                        G[a, c] = w * rk[a] if q == 0 else G[a, c] + w * rk[a]
                    if q == 3:
                        for a in range(6):
                            G[a, c] /= 12.0 * d
            if jac == 0:
                continue
            # Jr^-1(r) = I + ad_r/2 + ad_r^2/12
            _ad(r0, adr)
            _matmul6(adr, adr, B6)
            for a in range(6):
                for b in range(6):
                    Jri[a, b] = 0.5 * adr[a, b] + B6[a, b] / 12.0 + (1.0 if a == b else 0.0)
            # dm = G Ad_{g_j}^T
            for a in range(6):
                for b in range(6):
                    acc = 0.0
                    for k in range(6):
                        acc += G[a, k] * Adg[b, k]
                    dm[s, j, a, b] = acc
            # Kmat(mu) d = ad_d^T mu: column i = ad(e_i)^T mu
            for i in range(6):
                for a in range(6):
                    pert[a] = 1.0 if a == i else 0.0
                _ad(pert, A6)
                for a in range(6):
                    acc = 0.0
                    for b in range(6):
                        acc += A6[b, a] * mu[b]
                    Kmat[a, i] = acc
            _matmul6(G, Kmat, B6)
            _inv_pose(Rh, ph, Ri, pi)                               # Ad(h^-1)
            _Ad(Ri, pi, A6)
            _matmul6(Jri, A6, G)
            for a in range(6):
                for b in range(6):
                    dgj[s, j, a, b] = B6[a, b] + G[a, b]
            _inv_pose(RE, pE, Ri, pi)                               # -Jr^-1 Ad(E^-1)
            _Ad(Ri, pi, A6)
            _matmul6(Jri, A6, G)
            for a in range(6):
                for b in range(6):
                    dgn[s, j, a, b] = -G[a, b]


@_jit
def _chol_solve(A, B, ncols, L):
    """Solve ``A X = B`` in place of ``B (6, ncols)`` for SPD ``A (6,6)`` (Cholesky); False if not SPD."""
    for i in range(6):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return False
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    for c in range(ncols):
        for i in range(6):
            s = B[i, c]
            for k in range(i):
                s -= L[i, k] * B[k, c]
            B[i, c] = s / L[i, i]
        for i in range(5, -1, -1):
            s = B[i, c]
            for k in range(i + 1, 6):
                s -= L[k, i] * B[k, c]
            B[i, c] = s / L[i, i]
    return True


@_jit
def arrow_solve(r, dm, dgj, dgn, lam, step):
    """LM step of every start: ``(J^T J + lam diag(J^T J)) x = -J^T r`` (multiple_shooting._solve_arrow).

    Unknowns ``x = (dm (6), d_1 ... d_{K-1} (6 each))``; ``r (S,K,6)``, blocks ``(S,K,6,6)``,
    ``lam (S,)``; writes ``step (S, 6K)``.  Returns a bool array (S,): False where a factorisation
    failed (the caller raises the damping).
    """
    S, K = r.shape[0], r.shape[1]
    n = K - 1
    ok = np.ones(S, dtype=np.bool_)
    L = np.empty((6, 6))
    Amm = np.empty((6, 6))
    bm = np.empty(6)
    Td = np.empty((max(n, 1), 6, 6))
    Toff = np.empty((max(n - 1, 1), 6, 6))
    Cb = np.empty((max(n, 1), 6, 6))
    X = np.empty((max(n, 1), 6, 7))       # T^-1 [by, C] built by the sweep
    Lf = np.empty((max(n, 1), 6, 6))
    W = np.empty((6, 7))
    tmp = np.empty((6, 6))
    sch = np.empty((6, 7))
    for s in range(S):
        lm = lam[s]
        # Amm, bm
        for a in range(6):
            bm[a] = 0.0
            for b in range(6):
                Amm[a, b] = 0.0
        for k in range(K):
            for a in range(6):
                acc = 0.0
                for i in range(6):
                    acc += dm[s, k, i, a] * r[s, k, i]
                bm[a] -= acc
                for b in range(a, 6):
                    acc = 0.0
                    for i in range(6):
                        acc += dm[s, k, i, a] * dm[s, k, i, b]
                    Amm[a, b] += acc
        for a in range(6):
            for b in range(a):
                Amm[a, b] = Amm[b, a]
        # joint j (1..K-1) appears in residual j (dgj[j]) and j-1 (dgn[j-1]); index q = j-1
        for q in range(n):
            j = q + 1
            for a in range(6):
                acc = 0.0
                for i in range(6):
                    acc += dgj[s, j, i, a] * r[s, j, i] + dgn[s, j - 1, i, a] * r[s, j - 1, i]
                X[q, a, 0] = -acc
                for b in range(6):
                    t1 = 0.0
                    t2 = 0.0
                    for i in range(6):
                        t1 += dgj[s, j, i, a] * dgj[s, j, i, b] + dgn[s, j - 1, i, a] * dgn[s, j - 1, i, b]
                        t2 += dgj[s, j, i, a] * dm[s, j, i, b] + dgn[s, j - 1, i, a] * dm[s, j - 1, i, b]
                    Td[q, a, b] = t1
                    Cb[q, a, b] = t2
                    X[q, a, 1 + b] = t2
            if q < n - 1:
                for a in range(6):
                    for b in range(6):
                        acc = 0.0
                        for i in range(6):
                            acc += dgj[s, j, i, a] * dgn[s, j, i, b]
                        Toff[q, a, b] = acc
        # damping: A + lam (diag(A) + 1e-12 (1 + max diag(A))) on the diagonal
        dmax = 0.0
        for a in range(6):
            dmax = max(dmax, Amm[a, a])
        eps = 1e-12 * (1.0 + dmax)
        for a in range(6):
            Amm[a, a] += lm * (Amm[a, a] + eps)
        for q in range(n):
            dmax = 0.0
            for a in range(6):
                dmax = max(dmax, Td[q, a, a])
            eps = 1e-12 * (1.0 + dmax)
            for a in range(6):
                Td[q, a, a] += lm * (Td[q, a, a] + eps)
        good = True
        # forward sweep: D_q = T_qq - U^T D_{q-1}^-1 U, rhs_q -= U^T D_{q-1}^-1 rhs_{q-1}
        for q in range(n):
            if q > 0:
                # Lf[q-1] = D_{q-1}^-1 U  (U = Toff[q-1], block (q-1, q))
                for a in range(6):
                    for b in range(6):
                        tmp[a, b] = Toff[q - 1, a, b]
                for a in range(6):
                    for b in range(6):
                        Lf[q - 1, a, b] = tmp[a, b]
                if not _chol_solve(Td[q - 1], Lf[q - 1], 6, L):
                    good = False
                    break
                for a in range(6):
                    for b in range(6):
                        acc = 0.0
                        for i in range(6):
                            acc += Toff[q - 1, i, a] * Lf[q - 1, i, b]
                        Td[q, a, b] -= acc
                    for c in range(7):
                        acc = 0.0
                        for i in range(6):
                            acc += Lf[q - 1, i, a] * X[q - 1, i, c]
                        X[q, a, c] -= acc
        if good and n > 0:
            # back substitution: X_q = D_q^-1 (rhs'_q - U_q X_{q+1})
            for q in range(n - 1, -1, -1):
                for a in range(6):
                    for c in range(7):
                        W[a, c] = X[q, a, c]
                if q < n - 1:
                    for a in range(6):
                        for c in range(7):
                            acc = 0.0
                            for i in range(6):
                                acc += Toff[q, a, i] * X[q + 1, i, c]
                            W[a, c] -= acc
                if not _chol_solve(Td[q], W, 7, L):
                    good = False
                    break
                for a in range(6):
                    for c in range(7):
                        X[q, a, c] = W[a, c]
        if not good:
            ok[s] = False
            continue
        # Schur complement for m: (Amm - C^T T^-1 C) zm = bm - C^T T^-1 by
        for a in range(6):
            for b in range(6):
                acc = 0.0
                for q in range(n):
                    for i in range(6):
                        acc += Cb[q, i, a] * X[q, i, 1 + b]
                tmp[a, b] = Amm[a, b] - acc
            acc = 0.0
            for q in range(n):
                for i in range(6):
                    acc += Cb[q, i, a] * X[q, i, 0]
            sch[a, 0] = bm[a] - acc
        for a in range(6):           # symmetrise against round-off
            for b in range(a):
                v = 0.5 * (tmp[a, b] + tmp[b, a])
                tmp[a, b] = v
                tmp[b, a] = v
        if not _chol_solve(tmp, sch, 1, L):
            ok[s] = False
            continue
        for a in range(6):
            step[s, a] = sch[a, 0]
        for q in range(n):
            for a in range(6):
                acc = X[q, a, 0]
                for b in range(6):
                    acc -= X[q, a, 1 + b] * sch[b, 0]
                step[s, 6 + 6 * q + a] = acc
    return ok


@_jit
def apply_step(joints, step, out):
    """Joint update of an LM step: ``g_j <- g_j exp(d_j)`` for the inner joints (multiple_shooting._apply);
    ``joints (S,K+1,4,4)``, ``step (S, 6K)`` (``m`` part first, unused here), writes ``out``."""
    S, Kp1 = joints.shape[0], joints.shape[1]
    for s in range(S):
        for j in range(Kp1):
            for a in range(4):
                for b in range(4):
                    out[s, j, a, b] = joints[s, j, a, b]
        for j in range(1, Kp1 - 1):
            o = 6 * j
            F = _exp(step[s, o], step[s, o + 1], step[s, o + 2], step[s, o + 3], step[s, o + 4], step[s, o + 5])
            g = (joints[s, j, 0, 0], joints[s, j, 0, 1], joints[s, j, 0, 2], joints[s, j, 1, 0], joints[s, j, 1, 1],
                 joints[s, j, 1, 2], joints[s, j, 2, 0], joints[s, j, 2, 1], joints[s, j, 2, 2],
                 joints[s, j, 0, 3], joints[s, j, 1, 3], joints[s, j, 2, 3])
            q = _mul12(g, F)
            for a in range(3):
                out[s, j, a, 3] = q[9 + a]
                for b in range(3):
                    out[s, j, a, b] = q[3 * a + b]


@_jit
def flow_nodes(mu0, cinv, h, n, integrator, R, p, mu, J):
    """Node states of ``K`` segments: ``mu0 (K,6)``, ``h (K,)``; writes ``R (n+1,K,3,3)``,
    ``p (n+1,K,3)``, ``mu (n+1,K,6)`` (from ``g = I``, as ``integrators.propagate(record=True)``) and
    the costs ``J (K,)``."""
    K = mu0.shape[0]
    one = np.empty(6)
    for k in range(K):
        for a in range(3):
            p[0, k, a] = 0.0
            for b in range(3):
                R[0, k, a, b] = 1.0 if a == b else 0.0
        for a in range(6):
            mu[0, k, a] = mu0[k, a]
        J[k] = 0.0
        g = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
        for i in range(n):
            for a in range(6):
                one[a] = mu[i, k, a]
            # one step from the identity, then composed: the same arithmetic as a continued flow
            hk, mk, Jk = _flow(one, cinv, h[k], 1, integrator)
            g = _mul12(g, hk)
            J[k] += Jk
            for a in range(3):
                p[i + 1, k, a] = g[9 + a]
                for b in range(3):
                    R[i + 1, k, a, b] = g[3 * a + b]
            for a in range(6):
                mu[i + 1, k, a] = mk[a]



@_jit
def conservation(g, mu, cinv):
    """``(energy_drift, casimir_drift, momentum_drift)`` of node arrays ``g (N,4,4), mu (N,6)``
    (integrators.Extremal.diagnostics: max relative changes of H, of the Casimirs ``|mu_v|^2`` and
    ``mu_v . mu_w``, and of the spatial momentum ``m = Ad_{g^-1}^T mu``)."""
    N = g.shape[0]
    H0 = 0.0
    for a in range(6):
        H0 += 0.5 * cinv[a] * mu[0, a] * mu[0, a]
    c10 = mu[0, 0] ** 2 + mu[0, 1] ** 2 + mu[0, 2] ** 2
    c20 = mu[0, 0] * mu[0, 3] + mu[0, 1] * mu[0, 4] + mu[0, 2] * mu[0, 5]
    scale = 0.0
    for a in range(6):
        scale += mu[0, a] * mu[0, a]
    m0 = np.empty(6)
    mk = np.empty(6)
    dH = 0.0
    dC = 0.0
    dm = 0.0
    n0 = 0.0
    for k in range(N):
        H = 0.0
        for a in range(6):
            H += 0.5 * cinv[a] * mu[k, a] * mu[k, a]
        dH = max(dH, abs(H - H0))
        c1 = mu[k, 0] ** 2 + mu[k, 1] ** 2 + mu[k, 2] ** 2
        c2 = mu[k, 0] * mu[k, 3] + mu[k, 1] * mu[k, 4] + mu[k, 2] * mu[k, 5]
        dC = max(dC, abs(c1 - c10), abs(c2 - c20))
        # m = Ad_{g^-1}^T mu = (R mu_v, R mu_w + p x (R mu_v))
        for a in range(3):
            mk[a] = g[k, a, 0] * mu[k, 0] + g[k, a, 1] * mu[k, 1] + g[k, a, 2] * mu[k, 2]
            mk[3 + a] = g[k, a, 0] * mu[k, 3] + g[k, a, 1] * mu[k, 4] + g[k, a, 2] * mu[k, 5]
        px, py, pz = g[k, 0, 3], g[k, 1, 3], g[k, 2, 3]
        mk[3] += py * mk[2] - pz * mk[1]
        mk[4] += pz * mk[0] - px * mk[2]
        mk[5] += px * mk[1] - py * mk[0]
        if k == 0:
            for a in range(6):
                m0[a] = mk[a]
                n0 += mk[a] * mk[a]
        else:
            d = 0.0
            for a in range(6):
                d += (mk[a] - m0[a]) ** 2
            dm = max(dm, math.sqrt(d))
    return (dH / max(abs(H0), 1e-300), dC / max(scale, 1e-300), dm / max(math.sqrt(n0), 1e-300))


@_jit
def assemble(g0, m, joints, cinv, h, n, integrator, g_out, mu_out):
    """Node arrays of a solved multiple-shooting extremal (planner._assemble): segment ``j`` starts
    at joint ``G_j`` with ``mu_j = Ad_{G_j}^T m`` and takes ``n`` steps of ``h[j]``; writes the world
    poses ``g0 G_j h_j(i)`` into ``g_out (K n + 1, 4, 4)`` and the costates into ``mu_out``; returns
    the cost."""
    K = joints.shape[0] - 1
    Ad = np.empty((6, 6))
    Rj = np.empty((3, 3))
    pj = np.empty(3)
    mu = np.empty(6)
    g0t = (g0[0, 0], g0[0, 1], g0[0, 2], g0[1, 0], g0[1, 1], g0[1, 2], g0[2, 0], g0[2, 1], g0[2, 2],
           g0[0, 3], g0[1, 3], g0[2, 3])
    J = 0.0
    for j in range(K):
        for a in range(3):
            pj[a] = joints[j, a, 3]
            for b in range(3):
                Rj[a, b] = joints[j, a, b]
        _Ad(Rj, pj, Ad)
        for a in range(6):
            acc = 0.0
            for b in range(6):
                acc += Ad[b, a] * m[b]
            mu[a] = acc
        g = _mul12(g0t, (Rj[0, 0], Rj[0, 1], Rj[0, 2], Rj[1, 0], Rj[1, 1], Rj[1, 2], Rj[2, 0], Rj[2, 1], Rj[2, 2],
                         pj[0], pj[1], pj[2]))
        last = n + 1 if j == K - 1 else n
        for i in range(last):
            q = j * n + i
            for a in range(3):
                g_out[q, a, 3] = g[9 + a]
                g_out[q, 3, a] = 0.0
                for b in range(3):
                    g_out[q, a, b] = g[3 * a + b]
            g_out[q, 3, 3] = 1.0
            for a in range(6):
                mu_out[q, a] = mu[a]
            if i < n:
                hk, mk, Jk = _flow(mu, cinv, h[j], 1, integrator)
                g = _mul12(g, hk)
                J += Jk
                for a in range(6):
                    mu[a] = mk[a]
    return J

@_jit
def lu_factor(A, piv):
    """In-place LU factorisation with partial pivoting of ``A (n, n)``: ``P A = L U`` (unit ``L``
    below the diagonal, ``U`` on and above it), row swaps in ``piv (n,)``; False when a pivot is zero.

    For :func:`multiple_shooting.refine_valley`'s 100-400 sized systems, which are sparse (block
    bidiagonal with dense columns last): each elimination step updates only the pivot row's nonzero
    columns in the rows with a nonzero below the pivot (the same arithmetic as the dense loop, zeros
    skipped; measured ~15x faster at n = 196).  The BLAS behind ``np.linalg.solve`` runs such systems
    multi-threaded, which on a shared 2-core machine was measured 30x slower (11 ms vs 0.35 ms for
    n = 192) than a single-threaded dense loop."""
    n = A.shape[0]
    good = True
    cols = np.empty(n, dtype=np.int64)
    for k in range(n):
        p = k
        big = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                p = i
        piv[k] = p
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
        d = A[k, k]
        if d == 0.0:
            good = False
            continue
        nc = 0
        for j in range(k + 1, n):
            if A[k, j] != 0.0:
                cols[nc] = j
                nc += 1
        for i in range(k + 1, n):
            if A[i, k] != 0.0:
                f = A[i, k] / d
                A[i, k] = f
                for q in range(nc):
                    j = cols[q]
                    A[i, j] -= f * A[k, j]
    return good


@_jit
def lu_solve(LU, piv, B, trans):
    """Solve ``A X = B`` (``trans = 0``) or ``A^T X = B`` (``trans = 1``) in place of ``B (n, k)`` with
    :func:`lu_factor`'s output."""
    n, k = B.shape[0], B.shape[1]
    if trans == 0:
        for i in range(n):
            p = piv[i]
            if p != i:
                for c in range(k):
                    B[i, c], B[p, c] = B[p, c], B[i, c]
        for c in range(k):
            for i in range(n):
                acc = B[i, c]
                for j in range(i):
                    acc -= LU[i, j] * B[j, c]
                B[i, c] = acc
            for i in range(n - 1, -1, -1):
                acc = B[i, c]
                for j in range(i + 1, n):
                    acc -= LU[i, j] * B[j, c]
                B[i, c] = acc / LU[i, i]
    else:
        for c in range(k):
            for i in range(n):                      # U^T z = b
                acc = B[i, c]
                for j in range(i):
                    acc -= LU[j, i] * B[j, c]
                B[i, c] = acc / LU[i, i]
            for i in range(n - 1, -1, -1):          # L^T w = z
                acc = B[i, c]
                for j in range(i + 1, n):
                    acc -= LU[j, i] * B[j, c]
                B[i, c] = acc
        for i in range(n - 1, -1, -1):
            p = piv[i]
            if p != i:
                for c in range(k):
                    B[i, c], B[p, c] = B[p, c], B[i, c]


@_jit
def orthonormalize(X):
    """Modified Gram-Schmidt, twice, on the columns of ``X (n, k)`` in place."""
    n, k = X.shape[0], X.shape[1]
    for _ in range(2):
        for c in range(k):
            for q in range(c):
                acc = 0.0
                for i in range(n):
                    acc += X[i, q] * X[i, c]
                for i in range(n):
                    X[i, c] -= acc * X[i, q]
            acc = 0.0
            for i in range(n):
                acc += X[i, c] * X[i, c]
            nrm = math.sqrt(acc)
            if nrm > 0.0:
                for i in range(n):
                    X[i, c] /= nrm


@_jit
def matmul(A, B, out):
    """``out = A @ B`` for small dense operands (single-threaded)."""
    n, m, k = A.shape[0], A.shape[1], B.shape[1]
    for i in range(n):
        for c in range(k):
            acc = 0.0
            for j in range(m):
                acc += A[i, j] * B[j, c]
            out[i, c] = acc


_READY = threading.Event()
_START_LOCK = threading.Lock()
_THREAD: threading.Thread | None = None
_ERROR: list = []


def _warm_up_thread():
    try:
        warm_up()
        _READY.set()
    except Exception as e:  # noqa: BLE001 - a kernel that cannot compile leaves the numpy path in use
        _ERROR.append(e)


def ready(wait: float = 0.0) -> bool:
    """True when the kernels are compiled (or loaded from the cache) and may be called.

    The first call starts compiling them in a background thread (a fresh install with a cold cache
    takes ~10 s on the 2-core machine; loading a warm cache ~0.3 s) and waits at most ``wait``
    seconds: meanwhile the planner runs the numpy path, so no plan waits for the compiler.
    """
    global _THREAD
    if not AVAILABLE:
        return False
    if _READY.is_set():
        return True
    with _START_LOCK:
        if _THREAD is None:
            _THREAD = threading.Thread(target=_warm_up_thread, name='auv_planner-numba-warm-up', daemon=True)
            _THREAD.start()
    return _READY.wait(wait) if wait > 0.0 else _READY.is_set()


#: How long :func:`settled` waits for the kernels [s] (a cold cache compiles in ~10 s on the 2-core machine).
SETTLE_S = 600.0


def settled(timeout: float = SETTLE_S) -> bool:
    """Wait until the kernels are ready (compiled, or loaded from the cache) or have failed to compile; True when
    the compiled path is in use.

    Afterwards every plan of the process runs one path.  The compiled kernels and the numpy path agree to
    round-off, not bit for bit (``tau_unactuated_peak`` of ``paper``: 2.5e-7 relative), so a plan made while
    the cache was still loading (:func:`ready` waits 1 s, then plans on the numpy path) gave another run's rows
    other bits: two runs of one campaign differed in 300 of 400 rows (issue 22, item 14).  The runners whose
    results are compared (``auv-mission --batch``, campaigns, the planner node, ``auv-plan``) call this first.
    """
    if not AVAILABLE:
        return False
    if ready():
        return True
    thread = _THREAD
    if thread is not None:
        thread.join(timeout)
    return _READY.is_set()


def wait_compiled(timeout: float | None = None) -> bool:
    """Wait for a background compilation started by :func:`ready` (so that its cache is written
    before the process exits); True when the kernels are ready."""
    if _THREAD is not None:
        _THREAD.join(timeout)
    return _READY.is_set()


def warm_up() -> None:
    """Compile (or load from the cache) every kernel on a tiny problem, with the argument types the
    planner passes."""
    if not AVAILABLE:
        return
    S, K = 1, 2
    m = np.array([[1.0, 0.1, 0.0, 0.0, 0.2, 0.1]])
    joints = np.tile(np.eye(4), (S, K + 1, 1, 1))
    joints[:, K, 0, 3] = 1.0
    cinv = np.ones((S, 6))
    r = np.empty((S, K, 6))
    blocks = [np.empty((S, K, 6, 6)) for _ in range(3)]
    cost = np.empty(S)
    cinv_u = np.array([[1.0, 0.0, 0.0, 0.0, 1.0, 1.0]])
    for integ in (0, 1, 2):
        ms_evaluate(m, joints, cinv if integ < 2 else cinv_u, np.full(K, 0.5), 2, integ, r, *blocks, cost, 1)
    step = np.empty((S, 6 * K))
    arrow_solve(r, *blocks, np.full(S, 1e-3), step)
    out = np.empty_like(joints)
    apply_step(joints, step, out)
    for integ in (0, 1, 2):
        flow_nodes(np.ascontiguousarray(m), np.ones(6), np.full(1, 0.5), 2, integ, np.empty((3, 1, 3, 3)),
                   np.empty((3, 1, 3)), np.empty((3, 1, 6)), np.empty(1))
        R, p, mu = np.empty((3, 3)), np.empty(3), np.empty(6)
        flow(m[0], np.ones(6), 0.5, 2, integ, R, p, mu)
    conservation(np.tile(np.eye(4), (2, 1, 1)), np.ones((2, 6)), np.ones(6))
    A = np.eye(3) + 0.1
    piv = np.empty(3, dtype=np.int64)
    lu_factor(A, piv)
    X = np.ones((3, 2))
    lu_solve(A, piv, X, 0)
    lu_solve(A, piv, X, 1)
    orthonormalize(X)
    matmul(A, X, np.empty((3, 2)))
    for integ in (0, 1, 2):
        assemble(np.eye(4), m[0], joints[0], np.array([1.0, 0.0, 0.0, 0.0, 1.0, 1.0]), np.full(K, 0.5), 2, integ,
                 np.empty((2 * K + 1, 4, 4)), np.empty((2 * K + 1, 6)))


if __name__ == '__main__':      # python -m auv_planner.kernels: compile and cache (e.g. after install)
    import time as _time
    _t0 = _time.perf_counter()
    warm_up()
    print(f'auv_planner kernels: numba {"available" if AVAILABLE else "not available"}, '
          f'cache {cache_dir() or "beside the source"}, {_time.perf_counter() - _t0:.2f} s')
