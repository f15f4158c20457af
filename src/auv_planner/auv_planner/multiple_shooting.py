"""Multiple shooting for the SE(3) extremal BVP (MATH.md, "the standard cure"), batched over starts.

Single shooting is ill-conditioned on long or twisting manoeuvres.  Here the horizon is cut into
``K`` segments with joint poses ``g_0 = I, g_1, ..., g_{K-1}, g_K = D`` (relative goal
``D = g0^-1 gd``).  Costate continuity needs no unknowns: both integrators conserve the spatial
momentum ``m = Ad_{g^-1}^T mu`` exactly, so every segment starts from ``mu_j = Ad_{g_j}^T m`` with
one shared ``m`` (6 numbers), and when the poses join up the costates join up too.  Unknowns:
``m`` and the ``K - 1`` inner joints (6K numbers); residuals: ``r_j = log(g_{j+1}^-1 g_j h_j)``
with ``h_j`` the segment's flow from ``mu_j`` (6K numbers).  Square, block-sparse, small: solved
densely by Levenberg-Marquardt.

Jacobian: ``dr_j/dmu_j`` by forward differences (each segment's 6 perturbed copies in the same
batched integration as all segments of all starts), the pose couplings in closed form:

* ``m``:       ``G_j Ad_{g_j}^T``;
* ``g_j``:     ``G_j Kmat(mu_j) + Jr^-1(r_j) Ad_{h_j^-1}``   (right perturbation ``g_j exp(d)``);
* ``g_{j+1}``: ``-Jr^-1(r_j) Ad_{E_j^-1}``, ``E_j = g_{j+1}^-1 g_j h_j``;

with ``Kmat(mu) d = ad_d^T mu`` and ``Jr^-1(r) = I + ad_r/2 + ad_r^2/12`` (exact to O(|r|^3),
enough for a Newton iteration whose residual goes to 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auv_msgs_py import se3

from .integrators import propagate

__all__ = ['MultipleShootingResult', 'solve_multiple']

_FD_REL = 1e-7
# ad(e_i) for the 6 basis twists: Kmat(mu)[:, i] = ad_{e_i}^T mu.
_AD_BASIS = se3.ad(np.eye(6))


@dataclass
class MultipleShootingResult:
    m: np.ndarray              # (S, 6) spatial momentum in the start frame (= mu0 for g0 = I)
    joints: np.ndarray         # (S, K+1, 4, 4)
    residual_norm: np.ndarray  # (S,)
    cost: np.ndarray           # (S,)
    iterations: np.ndarray     # (S,)
    converged: np.ndarray      # (S,)


def _kmat(mu):
    """``Kmat(mu) d = ad_d^T mu`` for ``mu (..., 6)``: ``(..., 6, 6)``."""
    # (ad_d^T mu)_a = sum_b ad(d)_{ba} mu_b with ad(d) = sum_i d_i ad(e_i).
    return np.einsum('iba,...b->...ai', _AD_BASIS, mu)


def _jr_inv(r):
    adr = se3.ad(r)
    return np.eye(6) + 0.5 * adr + (adr @ adr) / 12.0


def _evaluate(m, joints, cinv, seg_steps, integrator, seg_h):
    """Residuals (S, K, 6), Jacobian (S, 6K, 6K) and cost (S,) of the multiple-shooting system."""
    S, Kp1 = joints.shape[:2]
    K = Kp1 - 1
    gj = joints[:, :K]                                                   # (S, K, 4, 4)
    mu = np.einsum('skba,sb->ska', se3.Ad(gj), m)                       # Ad_{g_j}^T m
    delta = _FD_REL * (1.0 + np.abs(mu))                                 # (S, K, 6)
    pts = np.repeat(mu[:, :, None, :], 7, axis=2)                        # (S, K, 7, 6)
    idx = np.arange(6)
    pts[:, :, 1 + idx, idx] += delta
    cb = cinv if np.ndim(cinv) == 1 else np.repeat(cinv, K * 7, axis=0)
    hb = np.broadcast_to(np.asarray(seg_h, dtype=float)[None, :, None], (S, K, 7)).reshape(-1)
    R, p, _, J = propagate(pts.reshape(-1, 6), cb, seg_steps, integrator, h=hb)
    h = se3.make_pose(R, p).reshape(S, K, 7, 4, 4)
    nxt_inv = se3.inverse(joints[:, 1:])                                # (S, K, 4, 4)
    E = nxt_inv[:, :, None] @ gj[:, :, None] @ h                         # (S, K, 7, 4, 4)
    res = se3.log(E)                                                     # (S, K, 7, 6)
    r = res[:, :, 0]
    G = np.swapaxes((res[:, :, 1:] - r[:, :, None]) / delta[:, :, :, None], 2, 3)   # (S, K, 6, 6)
    h0, E0 = h[:, :, 0], E[:, :, 0]
    Jri = _jr_inv(r)
    jac = np.zeros((S, 6 * K, 6 * K))
    AdT = np.swapaxes(se3.Ad(gj), -1, -2)
    dm = G @ AdT                                                          # (S, K, 6, 6)
    dgj = G @ _kmat(mu) + Jri @ se3.Ad(se3.inverse(h0))
    dgn = -Jri @ se3.Ad(se3.inverse(E0))
    for j in range(K):
        rows = slice(6 * j, 6 * j + 6)
        jac[:, rows, 0:6] = dm[:, j]
        if j >= 1:
            jac[:, rows, 6 * j:6 * j + 6] = dgj[:, j]
        if j + 1 <= K - 1:
            jac[:, rows, 6 * (j + 1):6 * (j + 1) + 6] = dgn[:, j]
    cost = J.reshape(S, K, 7)[:, :, 0].sum(axis=1)
    return r.reshape(S, 6 * K), jac, cost


def _apply(m, joints, step):
    K = joints.shape[1] - 1
    m2 = m + step[:, :6]
    j2 = joints.copy()
    if K > 1:
        d = step[:, 6:].reshape(-1, K - 1, 6)
        j2[:, 1:K] = joints[:, 1:K] @ se3.exp(d)
    return m2, j2


def solve_multiple(m0: np.ndarray, joints0: np.ndarray, cinv: np.ndarray, seg_steps: int, integrator: str,
                   s_joints: np.ndarray, tol: float = 1e-9, max_iter: int = 60,
                   lam0: float = 1e-6, patience: float | None = 2.0) -> MultipleShootingResult:
    """Levenberg-Marquardt on the multiple-shooting system, for ``S`` starts at once.

    ``m0 (S, 6)`` spatial-momentum guesses, ``joints0 (S, K+1, 4, 4)`` joint-pose guesses with
    ``joints0[:, 0] = I`` and ``joints0[:, K] = D``; ``seg_steps`` integrator steps per segment;
    ``s_joints (K+1,)`` the virtual times of the joints (0 ... 1; segment j takes ``seg_steps``
    equal steps of ``(s_{j+1} - s_j) / seg_steps``); ``tol`` on the 2-norm of the stacked residual.
    """
    seg_h = np.diff(np.asarray(s_joints, dtype=float)) / seg_steps
    m = np.array(m0, dtype=float).reshape(-1, 6)
    joints = np.array(joints0, dtype=float)
    S = m.shape[0]
    cinv = np.asarray(cinv, dtype=float)
    per_start = cinv.ndim == 2
    with np.errstate(all='ignore'):
        r, jac, cost = _evaluate(m, joints, cinv, seg_steps, integrator, seg_h)
    nrm = np.linalg.norm(r, axis=1)
    nrm = np.where(np.isfinite(nrm), nrm, np.inf)
    lam = np.full(S, lam0)
    iters = np.zeros(S, dtype=int)
    n = jac.shape[-1]
    eye = np.eye(n)
    limit = max_iter
    for it in range(max_iter):
        if it >= limit:
            break
        active = (nrm > tol) & (lam < 1e12) & np.isfinite(nrm)
        if not active.any():
            break
        a = np.flatnonzero(active)
        Ja, ra = jac[a], r[a]
        A = np.swapaxes(Ja, 1, 2) @ Ja
        g = np.swapaxes(Ja, 1, 2) @ ra[:, :, None]
        dA = np.einsum('sii->si', A)
        damp = lam[a, None, None] * (eye * (dA[:, None, :] + 1e-12 * (1.0 + dA.max(axis=1))[:, None, None]))
        try:
            step = -np.linalg.solve(A + damp, g)[:, :, 0]
        except np.linalg.LinAlgError:
            step = -(np.linalg.pinv(A + damp) @ g)[:, :, 0]
        mt, jt = _apply(m[a], joints[a], step)
        with np.errstate(all='ignore'):
            rt, Jt, ct = _evaluate(mt, jt, cinv[a] if per_start else cinv, seg_steps, integrator, seg_h)
        nt = np.linalg.norm(rt, axis=1)
        ok = np.isfinite(nt) & (nt < nrm[a]) & np.all(np.isfinite(Jt), axis=(1, 2))
        acc = a[ok]
        m[acc], joints[acc], r[acc], jac[acc], cost[acc], nrm[acc] = mt[ok], jt[ok], rt[ok], Jt[ok], ct[ok], nt[ok]
        lam[acc] = np.maximum(lam[acc] * 0.2, 1e-12)
        lam[a[~ok]] *= 8.0
        iters[a] += 1
        if patience is not None and limit == max_iter and np.any(nrm <= tol):
            limit = min(max_iter, int(patience * (it + 1)) + 10)
    return MultipleShootingResult(m=m, joints=joints, residual_norm=nrm, cost=cost, iterations=iters,
                                  converged=nrm <= tol)
