"""Compiled flows of the extremal: one segment by the paper's scheme, RKMK4 or ``'split4'`` (the formulas of
:mod:`integrators`), the node states of many segments, a solved extremal's node arrays and its
conservation diagnostics."""

from __future__ import annotations

import math

import numpy as np

from .lie_kernels import Ad_into, bracket, coad12, exp12, mul12
from .numba_config import jit

__all__ = ['INTEGRATOR_IDS', 'flow', 'flow_tuple', 'flow_nodes', 'conservation', 'assemble']

INTEGRATOR_IDS = {'paper': 0, 'rkmk4': 1, 'split4': 2}
_Y1 = 1.0 / (2.0 - 2.0 ** (1.0 / 3.0))
_Y2 = 1.0 - 2.0 * _Y1


@jit
def _stage(mu, c, u):
    """RKMK4 stage (integrators._stage): ``m = Ad_exp(u)^T mu``, ``f = dH/dmu(m)``,
    ``k = f + [u,f]/2 + [u,[u,f]]/12``; returns ``k`` (6 floats) and the running cost ``2 H(m)``."""
    F = exp12(u[0], u[1], u[2], u[3], u[4], u[5])
    m = coad12(F, mu[0], mu[1], mu[2], mu[3], mu[4], mu[5])
    f0, f1, f2, f3, f4, f5 = m[0] * c[0], m[1] * c[1], m[2] * c[2], m[3] * c[3], m[4] * c[4], m[5] * c[5]
    L = f0 * m[0] + f1 * m[1] + f2 * m[2] + f3 * m[3] + f4 * m[4] + f5 * m[5]
    a = bracket(u[0], u[1], u[2], u[3], u[4], u[5], f0, f1, f2, f3, f4, f5)
    b = bracket(u[0], u[1], u[2], u[3], u[4], u[5], a[0], a[1], a[2], a[3], a[4], a[5])
    k = (f0 + 0.5 * a[0] + b[0] / 12.0, f1 + 0.5 * a[1] + b[1] / 12.0, f2 + 0.5 * a[2] + b[2] / 12.0,
         f3 + 0.5 * a[3] + b[3] / 12.0, f4 + 0.5 * a[4] + b[4] / 12.0, f5 + 0.5 * a[5] + b[5] / 12.0)
    return k, L


@jit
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
                    A = exp12(0.0, 0.0, 0.0, tau * k, tau * ci * m4, tau * ci * m5)
                    B = exp12(0.0, 0.0, 0.0, -tau * k, 0.0, 0.0)
                    F = mul12(A, B)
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


@jit
def flow_tuple(mu0, cinv, h, n, integrator):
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
        F = exp12(v[0], v[1], v[2], v[3], v[4], v[5])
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
        mu = coad12(F, mu[0], mu[1], mu[2], mu[3], mu[4], mu[5])
    return (r00, r01, r02, r10, r11, r12, r20, r21, r22, p0, p1, p2), mu, J


@jit
def flow(mu0, cinv, h, n, integrator, R, p, mu):
    """Integrate one extremal segment of ``n`` steps of size ``h`` from ``g = I``, costate ``mu0``;
    ``integrator`` 0 = the paper's scheme, 1 = RKMK4 (:data:`INTEGRATOR_IDS`).

    Writes the end pose ``R (3,3), p (3,)`` and costate ``mu (6,)``; returns the cost of the segment
    (``integrators`` module doc: the paper's exact piecewise-constant cost, RKMK4's stage quadrature).
    """
    g, m, J = flow_tuple(mu0, cinv, h, n, integrator)
    for i in range(3):
        p[i] = g[9 + i]
        for j in range(3):
            R[i, j] = g[3 * i + j]
    for i in range(6):
        mu[i] = m[i]
    return J


@jit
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
            hk, mk, Jk = flow_tuple(one, cinv, h[k], 1, integrator)
            g = mul12(g, hk)
            J[k] += Jk
            for a in range(3):
                p[i + 1, k, a] = g[9 + a]
                for b in range(3):
                    R[i + 1, k, a, b] = g[3 * a + b]
            for a in range(6):
                mu[i + 1, k, a] = mk[a]


@jit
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


@jit
def assemble(g0, m, joints, cinv, h, n, integrator, g_out, mu_out):
    """Node arrays of a solved multiple-shooting extremal (plan_assembly.assemble): segment ``j`` starts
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
        Ad_into(Rj, pj, Ad)
        for a in range(6):
            acc = 0.0
            for b in range(6):
                acc += Ad[b, a] * m[b]
            mu[a] = acc
        g = mul12(g0t, (Rj[0, 0], Rj[0, 1], Rj[0, 2], Rj[1, 0], Rj[1, 1], Rj[1, 2], Rj[2, 0], Rj[2, 1], Rj[2, 2],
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
                hk, mk, Jk = flow_tuple(mu, cinv, h[j], 1, integrator)
                g = mul12(g, hk)
                J += Jk
                for a in range(6):
                    mu[a] = mk[a]
    return J
