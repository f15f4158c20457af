"""The RKMK4 step of the plant (4) on scalars or along a run axis: the Lie bracket, ``dexp^-1``, the stages.

Munthe-Kaas's Runge-Kutta method on the classical RK4 tableau (``plant.py``'s docstring): over a step
``g_n exp(Theta)``, ``Theta' = dexp^-1_{-Theta}(nu) = nu + [Theta, nu]/2 + [Theta, [Theta, nu]]/12``.  Written
once on plain arithmetic so that floats (the scalar plant without numba, and with the ocean current) and
numba (``run_kernels``: :func:`dexpinv_s` compiled as it stands, its stages transcribed) run the same
operations in the same order.
"""

from __future__ import annotations

__all__ = ['bracket', 'dexpinv', 'dexpinv_s', 'rkmk4_increment']


def bracket(a, b):
    """``[a, b] = ad_a b = (w_a x v_b + v_a x w_b, w_a x w_b)`` on twists ``(v, w)`` (``se3.ad``)."""
    av0, av1, av2, aw0, aw1, aw2 = a
    bv0, bv1, bv2, bw0, bw1, bw2 = b
    return (aw1 * bv2 - aw2 * bv1 + av1 * bw2 - av2 * bw1,
            aw2 * bv0 - aw0 * bv2 + av2 * bw0 - av0 * bw2,
            aw0 * bv1 - aw1 * bv0 + av0 * bw1 - av1 * bw0,
            aw1 * bw2 - aw2 * bw1,
            aw2 * bw0 - aw0 * bw2,
            aw0 * bw1 - aw1 * bw0)


def dexpinv(theta, xi):
    """``xi + [theta, xi]/2 + [theta, [theta, xi]]/12`` on se(3) twists (6 floats each)."""
    b1 = bracket(theta, xi)
    b2 = bracket(theta, b1)
    return [xi[0] + 0.5 * b1[0] + b2[0] / 12.0, xi[1] + 0.5 * b1[1] + b2[1] / 12.0,
            xi[2] + 0.5 * b1[2] + b2[2] / 12.0, xi[3] + 0.5 * b1[3] + b2[3] / 12.0,
            xi[4] + 0.5 * b1[4] + b2[4] / 12.0, xi[5] + 0.5 * b1[5] + b2[5] / 12.0]


def rkmk4_increment(acc, rotate, nu, k_row, f, h, h2, h6, two):
    """One RKMK4 step of (4) from ``nu`` (six components) with ``k_row = R^T e3``: ``(theta, nu_next)``, the
    increment ``g <- g exp(theta)``.  The components are floats (``Plant``'s pure-Python path, with
    ``so3_rotate_single``); ``run_kernels.advance_runs`` transcribes it operation for operation, so the same
    bits."""
    k0, k1, k2 = k_row
    f0, f1, f2, f3, f4, f5 = f
    u, v, w, p, q, r = nu
    # Stage 1 at Theta = 0: K1 = nu0.
    a10, a11, a12, a13, a14, a15 = acc(u, v, w, p, q, r, k0, k1, k2, f0, f1, f2, f3, f4, f5)
    # Stage 2: Theta = h/2 K1, nu = nu0 + h/2 a1.
    t0, t1, t2, t3, t4, t5 = h2 * u, h2 * v, h2 * w, h2 * p, h2 * q, h2 * r
    n0, n1, n2, n3, n4, n5 = u + h2 * a10, v + h2 * a11, w + h2 * a12, p + h2 * a13, q + h2 * a14, r + h2 * a15
    j0, j1, j2 = rotate((-t3, -t4, -t5), k_row)
    a20, a21, a22, a23, a24, a25 = acc(n0, n1, n2, n3, n4, n5, j0, j1, j2, f0, f1, f2, f3, f4, f5)
    K20, K21, K22, K23, K24, K25 = dexpinv_s(t0, t1, t2, t3, t4, t5, n0, n1, n2, n3, n4, n5)
    # Stage 3: Theta = h/2 K2, nu = nu0 + h/2 a2.
    t0, t1, t2, t3, t4, t5 = h2 * K20, h2 * K21, h2 * K22, h2 * K23, h2 * K24, h2 * K25
    n0, n1, n2, n3, n4, n5 = u + h2 * a20, v + h2 * a21, w + h2 * a22, p + h2 * a23, q + h2 * a24, r + h2 * a25
    j0, j1, j2 = rotate((-t3, -t4, -t5), k_row)
    a30, a31, a32, a33, a34, a35 = acc(n0, n1, n2, n3, n4, n5, j0, j1, j2, f0, f1, f2, f3, f4, f5)
    K30, K31, K32, K33, K34, K35 = dexpinv_s(t0, t1, t2, t3, t4, t5, n0, n1, n2, n3, n4, n5)
    # Stage 4: Theta = h K3, nu = nu0 + h a3.
    t0, t1, t2, t3, t4, t5 = h * K30, h * K31, h * K32, h * K33, h * K34, h * K35
    n0, n1, n2, n3, n4, n5 = u + h * a30, v + h * a31, w + h * a32, p + h * a33, q + h * a34, r + h * a35
    j0, j1, j2 = rotate((-t3, -t4, -t5), k_row)
    a40, a41, a42, a43, a44, a45 = acc(n0, n1, n2, n3, n4, n5, j0, j1, j2, f0, f1, f2, f3, f4, f5)
    K40, K41, K42, K43, K44, K45 = dexpinv_s(t0, t1, t2, t3, t4, t5, n0, n1, n2, n3, n4, n5)
    theta = (h6 * (u + two * (K20 + K30) + K40), h6 * (v + two * (K21 + K31) + K41),
             h6 * (w + two * (K22 + K32) + K42), h6 * (p + two * (K23 + K33) + K43),
             h6 * (q + two * (K24 + K34) + K44), h6 * (r + two * (K25 + K35) + K45))
    nu_next = (u + h6 * (a10 + two * (a20 + a30) + a40), v + h6 * (a11 + two * (a21 + a31) + a41),
               w + h6 * (a12 + two * (a22 + a32) + a42), p + h6 * (a13 + two * (a23 + a33) + a43),
               q + h6 * (a14 + two * (a24 + a34) + a44), r + h6 * (a15 + two * (a25 + a35) + a45))
    return theta, nu_next


def dexpinv_s(t0, t1, t2, t3, t4, t5, x0, x1, x2, x3, x4, x5):
    """:func:`dexpinv` on 12 scalars (``theta``, ``xi``) -> 6-tuple; the same operations in the same order."""
    # b = [theta, xi] (bracket with a = theta: v = t0..t2, w = t3..t5)
    b0 = t4 * x2 - t5 * x1 + t1 * x5 - t2 * x4
    b1 = t5 * x0 - t3 * x2 + t2 * x3 - t0 * x5
    b2 = t3 * x1 - t4 * x0 + t0 * x4 - t1 * x3
    b3 = t4 * x5 - t5 * x4
    b4 = t5 * x3 - t3 * x5
    b5 = t3 * x4 - t4 * x3
    # c = [theta, b]
    c0 = t4 * b2 - t5 * b1 + t1 * b5 - t2 * b4
    c1 = t5 * b0 - t3 * b2 + t2 * b3 - t0 * b5
    c2 = t3 * b1 - t4 * b0 + t0 * b4 - t1 * b3
    c3 = t4 * b5 - t5 * b4
    c4 = t5 * b3 - t3 * b5
    c5 = t3 * b4 - t4 * b3
    return (x0 + 0.5 * b0 + c0 / 12.0, x1 + 0.5 * b1 + c1 / 12.0, x2 + 0.5 * b2 + c2 / 12.0,
            x3 + 0.5 * b3 + c3 / 12.0, x4 + 0.5 * b4 + c4 / 12.0, x5 + 0.5 * b5 + c5 / 12.0)
