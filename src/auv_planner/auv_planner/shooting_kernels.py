"""Compiled multiple-shooting system: the residuals ``r_j = log(g_{j+1}^-1 g_j h_j)`` and Jacobian blocks of
:mod:`multiple_shooting` (``dr_j/dmu_j`` by differences of the segment flow, the pose couplings in closed
form) for every start, the damped normal equations (block-tridiagonal sweep plus a 6x6 Schur complement,
6x6 Cholesky factorisations) and the joint update of a step."""

from __future__ import annotations

import math

import numpy as np

from .flow_kernels import flow_tuple
from .lie_kernels import Ad_into, ad_into, exp12, inv_pose, log12, matmul6, mul12, mul_pose
from .numba_config import jit

__all__ = ['ms_evaluate', 'arrow_solve', 'apply_step']

_FD_REL = 1e-7
_FD_CENTRAL = 6e-6      # ~ eps^(1/3): central differences, error ~1e-10 relative
_FD_FIVE = 7e-4         # ~ eps^(1/5): the five-point stencil, error ~1e-12 relative


@jit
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
            inv_pose(R2, p2, Rn_i, pn_i)
            mul_pose(Rn_i, pn_i, Rj, pj, Cr, Cp)                  # C = g_{j+1}^-1 g_j
            Ad_into(Rj, pj, Adg)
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
                hk, _, Jseg = flow_tuple(pert, cs, seg_h[j], n, integrator)
                Eg = mul12(C12, hk)
                rk = log12(Eg)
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
            ad_into(r0, adr)
            matmul6(adr, adr, B6)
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
                ad_into(pert, A6)
                for a in range(6):
                    acc = 0.0
                    for b in range(6):
                        acc += A6[b, a] * mu[b]
                    Kmat[a, i] = acc
            matmul6(G, Kmat, B6)
            inv_pose(Rh, ph, Ri, pi)                               # Ad(h^-1)
            Ad_into(Ri, pi, A6)
            matmul6(Jri, A6, G)
            for a in range(6):
                for b in range(6):
                    dgj[s, j, a, b] = B6[a, b] + G[a, b]
            inv_pose(RE, pE, Ri, pi)                               # -Jr^-1 Ad(E^-1)
            Ad_into(Ri, pi, A6)
            matmul6(Jri, A6, G)
            for a in range(6):
                for b in range(6):
                    dgn[s, j, a, b] = -G[a, b]


@jit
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


@jit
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


@jit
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
            F = exp12(step[s, o], step[s, o + 1], step[s, o + 2], step[s, o + 3], step[s, o + 4], step[s, o + 5])
            g = (joints[s, j, 0, 0], joints[s, j, 0, 1], joints[s, j, 0, 2], joints[s, j, 1, 0], joints[s, j, 1, 1],
                 joints[s, j, 1, 2], joints[s, j, 2, 0], joints[s, j, 2, 1], joints[s, j, 2, 2],
                 joints[s, j, 0, 3], joints[s, j, 1, 3], joints[s, j, 2, 3])
            q = mul12(g, F)
            for a in range(3):
                out[s, j, a, 3] = q[9 + a]
                for b in range(3):
                    out[s, j, a, b] = q[3 * a + b]
