"""The plant's compiled per-run kernels (numba): the REMUS 100 forces, saturation, disturbances, RKMK4 step.

Each kernel loops over a run axis ``j`` (arrays ``(N, ...)``): the campaigns step thousands of runs with
them (``fleet.PlantStack``) and the scalar :class:`~auv_sim.plant.Plant` is a fleet of one (``N = 1``),
so the ROS sim node, the batch loop and the campaigns integrate with the same code.  They transcribe
``Remus100._N0_prestero`` / ``_make_nu_dot_fast`` and :func:`auv_sim.rkmk.rkmk4_increment` operation for
operation (numpy's float semantics, ``auv_msgs_py.se3_kernels`` for the exponential), so a run's bits are
the pure-Python path's (``tests/test_sim_fastpath.py``, ``tests/test_fleet.py``).
"""

from __future__ import annotations

import math

import numpy as np

from auv_msgs_py import se3_kernels

from .rkmk import dexpinv_s

__all__ = ['AVAILABLE', 'model_rows', 'N0_j', 'nu_dot_j', 'saturate_runs', 'forces_runs', 'N0_runs',
           'advance_runs']

AVAILABLE = se3_kernels.AVAILABLE


def model_rows(model) -> tuple[np.ndarray, np.ndarray]:
    """A Prestero-form ``Remus100``'s coefficients as the kernels read them: its 35 pre-combined
    coefficients and ``M^-1`` row-major (36), one row each."""
    return np.array(model._prestero, dtype=float), np.array(model._Mi, dtype=float)


_jit = se3_kernels.jit


@_jit
def N0_j(P, j, u, v, w, p, q, r, k1, k2, k3):
    """``Remus100._N0_prestero`` for run ``j`` (coefficients ``P[j]``, 35); the expressions of
    ``_make_nu_dot_fast``'s closure, whose ``f + (...)`` is ``f + N0``."""
    WmB, Xuu, Xwq_m, Xqq, Xvr_m, Xrr, mzg = P[j, 0], P[j, 1], P[j, 2], P[j, 3], P[j, 4], P[j, 5], P[j, 6]
    Yvv, Yrr, Yuv, Ywp_m, Yur_m, Ypq = P[j, 7], P[j, 8], P[j, 9], P[j, 10], P[j, 11], P[j, 12]
    Zww, Zqq, Zuw, Zuq_m, Zvp_m, Zrp = P[j, 13], P[j, 14], P[j, 15], P[j, 16], P[j, 17], P[j, 18]
    Kg, Kpp, Kqr = P[j, 19], P[j, 20], P[j, 21]
    Mg, Mww, Mqq, Mrp_I, Muq, Muw, Mvp = P[j, 22], P[j, 23], P[j, 24], P[j, 25], P[j, 26], P[j, 27], P[j, 28]
    Nvv, Nrr, Nuv, Npq_I, Nwp, Nur = P[j, 29], P[j, 30], P[j, 31], P[j, 32], P[j, 33], P[j, 34]
    X = WmB * k1 + Xuu * u * abs(u) + Xwq_m * w * q + Xqq * q * q + Xvr_m * v * r + Xrr * r * r - mzg * p * r
    Y = (WmB * k2 + Yvv * v * abs(v) + Yrr * r * abs(r) + Yuv * u * v + Ywp_m * w * p + Yur_m * u * r
         - mzg * q * r + Ypq * p * q)
    Z = (WmB * k3 + Zww * w * abs(w) + Zqq * q * abs(q) + Zuw * u * w + Zuq_m * u * q + Zvp_m * v * p
         + mzg * (p * p + q * q) + Zrp * r * p)
    K = Kg * k2 + Kpp * p * abs(p) + Kqr * q * r + mzg * (u * r - w * p)
    M = (Mg * k1 + Mww * w * abs(w) + Mqq * q * abs(q) + Mrp_I * r * p + mzg * (v * r - w * q) + Muq * u * q
         + Muw * u * w + Mvp * v * p)
    N = Nvv * v * abs(v) + Nrr * r * abs(r) + Nuv * u * v + Npq_I * p * q + Nwp * w * p + Nur * u * r
    return X, Y, Z, K, M, N


@_jit
def nu_dot_j(P, Mi, j, u, v, w, p, q, r, k1, k2, k3, f0, f1, f2, f3, f4, f5):
    """``Remus100._make_nu_dot_fast``'s closure for run ``j`` (``Mi[j]``: M^-1 row-major, 36)."""
    X, Y, Z, K, M, N = N0_j(P, j, u, v, w, p, q, r, k1, k2, k3)
    a0, a1, a2, a3, a4, a5 = f0 + X, f1 + Y, f2 + Z, f3 + K, f4 + M, f5 + N
    return (Mi[j, 0] * a0 + Mi[j, 2] * a2 + Mi[j, 4] * a4, Mi[j, 7] * a1 + Mi[j, 9] * a3 + Mi[j, 11] * a5,
            Mi[j, 12] * a0 + Mi[j, 14] * a2 + Mi[j, 16] * a4, Mi[j, 19] * a1 + Mi[j, 21] * a3 + Mi[j, 23] * a5,
            Mi[j, 24] * a0 + Mi[j, 26] * a2 + Mi[j, 28] * a4, Mi[j, 31] * a1 + Mi[j, 33] * a3 + Mi[j, 35] * a5)


dexpinv_j = _jit(dexpinv_s)          # rkmk.dexpinv_s compiled as it stands


@_jit
def saturate_runs(tau, c, act, applied, sat):
    """``PlantStack.saturate`` per entry: ``tau`` clipped to ``[-c, c]`` where actuated, else 0."""
    for j in range(tau.shape[0]):
        for i in range(6):
            x, lim = tau[j, i], c[j, i]
            clipped = lim if x > lim else (-lim if x < -lim else x)
            applied[j, i] = clipped if act[j, i] else 0.0
            sat[j, i] = act[j, i] and (x > lim or x < -lim)


@_jit
def forces_runs(t, applied, const, amp, phase, sin_on, omega, row, random_on, use_random, d_out, s_out, f_out):
    """``DisturbanceStack.force_and_smooth(t)`` per run and axis (``const + a sin(omega t + ph)`` on the axes
    any run has a sinusoid on, plus the held random ``row`` where the run has one) and ``f = applied + d``."""
    for j in range(applied.shape[0]):
        rand = use_random and random_on[j]
        for i in range(6):
            s = const[j, i]
            if sin_on[i]:
                s = s + amp[j, i] * math.sin(omega[j] * t + phase[j, i])
            d = s + row[j, i] if rand else s
            s_out[j, i] = s
            d_out[j, i] = d
            f_out[j, i] = applied[j, i] + d


@_jit
def N0_runs(P, x, out):
    """``Remus100._N0_prestero`` for each run ``j``: state ``x[j]`` = (u, v, w, p, q, r, k1, k2, k3) ->
    ``out[:, j]`` = (X, Y, Z, K, M, N)."""
    for j in range(x.shape[0]):
        n0 = N0_j(P, j, x[j, 0], x[j, 1], x[j, 2], x[j, 3], x[j, 4], x[j, 5], x[j, 6], x[j, 7], x[j, 8])
        for i in range(6):
            out[i, j] = n0[i]


@_jit
def advance_runs(nu0, g, f, P, Mi, h, half, nu_out, E_out, g_out, fused):
    """``the RKMK4 step (rkmk.rkmk4_increment)`` for each run ``j``: twist ``nu0[j]``, pose ``g[j]``, force ``f[j]`` ->
    the new twist ``nu_out[j]`` and ``exp(theta)`` in ``E_out[j]``; with ``fused``, also the new pose
    ``g[j] @ E_out[j]`` in ``g_out[j]`` (``se3_kernels.matmul4_into``: only where it is numpy's matmul
    bit for bit), else the caller multiplies.  ``half`` is 0.5 (``se3_kernels``: Python's ``x ** 0.5``)."""
    h2 = 0.5 * h
    h6 = h / 6.0
    rotate = se3_kernels.so3_rotate
    for j in range(nu0.shape[0]):
        kr0, kr1, kr2 = g[j, 2, 0], g[j, 2, 1], g[j, 2, 2]
        f0, f1, f2, f3, f4, f5 = f[j, 0], f[j, 1], f[j, 2], f[j, 3], f[j, 4], f[j, 5]
        u, v, w, p, q, r = nu0[j, 0], nu0[j, 1], nu0[j, 2], nu0[j, 3], nu0[j, 4], nu0[j, 5]
        a10, a11, a12, a13, a14, a15 = nu_dot_j(P, Mi, j, u, v, w, p, q, r, kr0, kr1, kr2, f0, f1, f2, f3, f4, f5)
        t0, t1, t2, t3, t4, t5 = h2 * u, h2 * v, h2 * w, h2 * p, h2 * q, h2 * r
        n0, n1, n2, n3, n4, n5 = u + h2 * a10, v + h2 * a11, w + h2 * a12, p + h2 * a13, q + h2 * a14, r + h2 * a15
        j0, j1, j2 = rotate(-t3, -t4, -t5, kr0, kr1, kr2, half)
        a20, a21, a22, a23, a24, a25 = nu_dot_j(P, Mi, j, n0, n1, n2, n3, n4, n5, j0, j1, j2, f0, f1, f2, f3, f4, f5)
        K20, K21, K22, K23, K24, K25 = dexpinv_j(t0, t1, t2, t3, t4, t5, n0, n1, n2, n3, n4, n5)
        t0, t1, t2, t3, t4, t5 = h2 * K20, h2 * K21, h2 * K22, h2 * K23, h2 * K24, h2 * K25
        n0, n1, n2, n3, n4, n5 = u + h2 * a20, v + h2 * a21, w + h2 * a22, p + h2 * a23, q + h2 * a24, r + h2 * a25
        j0, j1, j2 = rotate(-t3, -t4, -t5, kr0, kr1, kr2, half)
        a30, a31, a32, a33, a34, a35 = nu_dot_j(P, Mi, j, n0, n1, n2, n3, n4, n5, j0, j1, j2, f0, f1, f2, f3, f4, f5)
        K30, K31, K32, K33, K34, K35 = dexpinv_j(t0, t1, t2, t3, t4, t5, n0, n1, n2, n3, n4, n5)
        t0, t1, t2, t3, t4, t5 = h * K30, h * K31, h * K32, h * K33, h * K34, h * K35
        n0, n1, n2, n3, n4, n5 = u + h * a30, v + h * a31, w + h * a32, p + h * a33, q + h * a34, r + h * a35
        j0, j1, j2 = rotate(-t3, -t4, -t5, kr0, kr1, kr2, half)
        a40, a41, a42, a43, a44, a45 = nu_dot_j(P, Mi, j, n0, n1, n2, n3, n4, n5, j0, j1, j2, f0, f1, f2, f3, f4, f5)
        K40, K41, K42, K43, K44, K45 = dexpinv_j(t0, t1, t2, t3, t4, t5, n0, n1, n2, n3, n4, n5)
        se3_kernels.exp_into(h6 * (u + 2.0 * (K20 + K30) + K40), h6 * (v + 2.0 * (K21 + K31) + K41),
                             h6 * (w + 2.0 * (K22 + K32) + K42), h6 * (p + 2.0 * (K23 + K33) + K43),
                             h6 * (q + 2.0 * (K24 + K34) + K44), h6 * (r + 2.0 * (K25 + K35) + K45), half, E_out, j)
        nu_out[j, 0] = u + h6 * (a10 + 2.0 * (a20 + a30) + a40)
        nu_out[j, 1] = v + h6 * (a11 + 2.0 * (a21 + a31) + a41)
        nu_out[j, 2] = w + h6 * (a12 + 2.0 * (a22 + a32) + a42)
        nu_out[j, 3] = p + h6 * (a13 + 2.0 * (a23 + a33) + a43)
        nu_out[j, 4] = q + h6 * (a14 + 2.0 * (a24 + a34) + a44)
        nu_out[j, 5] = r + h6 * (a15 + 2.0 * (a25 + a35) + a45)
        if fused:
            se3_kernels.matmul4_into(g, E_out, g_out, j)
