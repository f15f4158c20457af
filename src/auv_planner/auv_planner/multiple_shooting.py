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

import time
from dataclasses import dataclass

import numpy as np

from auv_msgs_py import se3

from . import kernels
from .flow_kernels import INTEGRATOR_IDS
from .integrators import propagate
from .linalg_kernels import lu_factor, lu_solve, orthonormalize
from .shooting_kernels import apply_step, arrow_solve, ms_evaluate

__all__ = ['MultipleShootingResult', 'SolveInterrupted', 'solve_multiple', 'refine_chord', 'refine_valley',
           'orbit_tangent']


class SolveInterrupted(RuntimeError):
    """The deadline passed (or ``cancel()`` returned True) during :func:`solve_multiple`."""

    def __init__(self, best_residual: float, iterations: int):
        super().__init__(f'interrupted after {iterations} iterations (best residual {best_residual:.3e})')
        self.best_residual = best_residual
        self.iterations = iterations

# Levenberg-Marquardt damping: times the first factor after an accepted step, the second after a rejected one
DAMPING = (0.2, 8.0)
_FD_REL = 1e-7
_FD_CENTRAL = 6e-6       # ~ eps^(1/3): central differences, error ~1e-10 relative
_FD_FIVE = 7e-4          # ~ eps^(1/5): the five-point stencil, error ~1e-12 relative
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


def _evaluate(m, joints, cinv, seg_steps, integrator, seg_h, jac=1):
    """Residuals ``r (S, K, 6)``, Jacobian blocks and cost ``(S,)`` of the multiple-shooting system.

    Blocks (all ``(S, K, 6, 6)``): ``dm[j] = dr_j/dm``, ``dgj[j] = dr_j/dg_j``, ``dgn[j] = dr_j/dg_{j+1}``
    (``dgj[0]`` and ``dgn[K-1]`` belong to the fixed end poses and are not used).  ``jac``: 1 forward
    differences for ``dr_j/dmu_j`` (relative step 1e-7, error ~1e-8), 2 central ones (~1e-10), 3 the
    five-point stencil (~1e-12, :func:`refine_valley`), 0 as 1 (the numpy path always returns the blocks).
    """
    S, Kp1 = joints.shape[:2]
    K = Kp1 - 1
    P = {2: 13, 3: 25}.get(jac, 7)
    gj = joints[:, :K]                                                   # (S, K, 4, 4)
    Adg = se3.Ad(gj)
    mu = np.einsum('skba,sb->ska', Adg, m)                               # Ad_{g_j}^T m
    delta = {2: _FD_CENTRAL, 3: _FD_FIVE}.get(jac, _FD_REL) * (1.0 + np.abs(mu))   # (S, K, 6)
    pts = np.repeat(mu[:, :, None, :], P, axis=2)                        # (S, K, P, 6)
    idx = np.arange(6)
    for q, f in enumerate((1.0, -1.0, 2.0, -2.0)[:(P - 1) // 6]):
        pts[:, :, 1 + 6 * q + idx, idx] += f * delta
    cb = cinv if np.ndim(cinv) == 1 else np.repeat(cinv, K * P, axis=0)
    hb = np.broadcast_to(np.asarray(seg_h, dtype=float)[None, :, None], (S, K, P)).reshape(-1)
    R, p, _, J = propagate(pts.reshape(-1, 6), cb, seg_steps, integrator, h=hb)
    h = se3.make_pose(R, p).reshape(S, K, P, 4, 4)
    nxt_inv = se3.inverse(joints[:, 1:])                                # (S, K, 4, 4)
    E = (nxt_inv @ gj)[:, :, None] @ h                                   # (S, K, P, 4, 4)
    res = se3.log(E)                                                     # (S, K, P, 6)
    r = res[:, :, 0]
    dd = delta[:, :, :, None]
    if P == 13:
        G = (res[:, :, 1:7] - res[:, :, 7:13]) / (2.0 * dd)
    elif P == 25:
        G = (8.0 * (res[:, :, 1:7] - res[:, :, 7:13]) - (res[:, :, 13:19] - res[:, :, 19:25])) / (12.0 * dd)
    else:
        G = (res[:, :, 1:] - r[:, :, None]) / dd
    G = np.swapaxes(G, 2, 3)                                             # (S, K, 6, 6)
    h0, E0 = h[:, :, 0], E[:, :, 0]
    Jri = _jr_inv(r)
    dm = G @ np.swapaxes(Adg, -1, -2)
    dgj = G @ _kmat(mu) + Jri @ se3.Ad(se3.inverse(h0))
    dgn = -Jri @ se3.Ad(se3.inverse(E0))
    cost = J.reshape(S, K, P)[:, :, 0].sum(axis=1)
    return r, (dm, dgj, dgn), cost


def _evaluate_compiled(m, joints, cinv, seg_steps, integrator, seg_h, jac=True):
    """:func:`_evaluate` by the compiled kernel (:func:`shooting_kernels.ms_evaluate`), same outputs."""
    S, Kp1 = joints.shape[:2]
    K = Kp1 - 1
    cs = np.empty((S, 6))
    cs[:] = cinv
    r = np.empty((S, K, 6))
    blocks = tuple(np.empty((S, K, 6, 6)) for _ in range(3))
    cost = np.empty(S)
    ms_evaluate(np.ascontiguousarray(m, dtype=float), np.ascontiguousarray(joints, dtype=float), cs,
                np.ascontiguousarray(seg_h, dtype=float), int(seg_steps),
                INTEGRATOR_IDS[integrator], r, *blocks, cost, int(jac))
    return r, blocks, cost


_NO_BLOCKS = np.empty((1, 1, 6, 6))      # ms_evaluate's block outputs, not touched with jac = 0


def _residual_compiled(m, joints, cinv, seg_steps, integrator, seg_h):
    """Residuals ``(S, K, 6)`` and cost ``(S,)`` by the compiled kernel, without the Jacobian."""
    S, Kp1 = joints.shape[:2]
    cs = np.empty((S, 6))
    cs[:] = cinv
    r = np.empty((S, Kp1 - 1, 6))
    cost = np.empty(S)
    ms_evaluate(np.ascontiguousarray(m, dtype=float), np.ascontiguousarray(joints, dtype=float), cs,
                np.ascontiguousarray(seg_h, dtype=float), int(seg_steps),
                INTEGRATOR_IDS[integrator], r, _NO_BLOCKS, _NO_BLOCKS, _NO_BLOCKS, cost, 0)
    return r, cost


def _solve_compiled(r, blocks, lam):
    """:func:`_solve_arrow` by the compiled kernel: ``(dy (S, 6(K-1)), dm (S, 6), ok (S,))``."""
    S, K = r.shape[:2]
    step = np.zeros((S, 6 * K))
    ok = arrow_solve(r, *blocks, np.ascontiguousarray(lam, dtype=float), step)
    return step[:, 6:], step[:, :6], ok


def _normal_blocks(r, blocks):
    """Blocks of ``A = J^T J`` and ``b = -J^T r`` (arrowhead: block-tridiagonal in the joints,
    dense border for ``m``).  Returns ``Tdiag (S,K-1,6,6)``, ``Toff (S,K-2,6,6)`` (joint j, j+1),
    ``C (S,K-1,6,6)`` (joint, m), ``Amm (S,6,6)``, ``by (S,K-1,6)``, ``bm (S,6)``."""
    dm, dgj, dgn = blocks
    tr = lambda X: np.swapaxes(X, -1, -2)  # noqa: E731
    Amm = np.einsum('skia,skib->sab', dm, dm)
    bm = -np.einsum('skia,ski->sa', dm, r)
    # joint j (1..K-1) appears in residual j (as dgj[j]) and residual j-1 (as dgn[j-1])
    Tdiag = tr(dgj[:, 1:]) @ dgj[:, 1:] + tr(dgn[:, :-1]) @ dgn[:, :-1]
    Toff = tr(dgj[:, 1:-1]) @ dgn[:, 1:-1]
    C = tr(dgj[:, 1:]) @ dm[:, 1:] + tr(dgn[:, :-1]) @ dm[:, :-1]
    by = -(np.einsum('skia,ski->ska', dgj[:, 1:], r[:, 1:]) + np.einsum('skia,ski->ska', dgn[:, :-1], r[:, :-1]))
    return Tdiag, Toff, C, Amm, by, bm


def _solve_arrow(Tdiag, Toff, C, Amm, by, bm, lam):
    """Solve the damped normal equations ``(A + lam diag(A)) x = b`` by block-tridiagonal
    elimination of the joints (block Cholesky-like, stable for the SPD damped system) and a 6x6
    Schur complement for ``m``: O(K) small solves instead of one dense (6K)^3 solve."""
    S, n = Tdiag.shape[:2]
    eye = np.eye(6)
    lam = lam[:, None, None]

    def damp(A):
        d = np.einsum('...ii->...i', A)
        lm = lam[..., None] if A.ndim == 4 else lam
        return A + lm * (eye * (d[..., None, :] + 1e-12 * (1.0 + d.max(-1))[..., None, None]))

    Amm_d = damp(Amm)
    if n == 0:
        return np.zeros((S, 0)), np.linalg.solve(Amm_d, bm[..., None])[..., 0]
    Td = damp(Tdiag)
    rhs = np.concatenate([by[..., None], C], axis=-1)                    # (S, n, 6, 7)
    # Block LDL^T sweep: Dinv_j = (T_jj - U^T Dinv_{j-1} U)^-1, one 6x6 inverse per joint.
    Dinv = [np.linalg.inv(Td[:, 0])]
    Rp = [rhs[:, 0]]
    Ls = []
    for j in range(1, n):
        U = Toff[:, j - 1]                                              # block (j-1, j)
        L = np.swapaxes(U, -1, -2) @ Dinv[-1]                           # U^T D^-1 (D symmetric)
        Ls.append(L)
        Dinv.append(np.linalg.inv(Td[:, j] - L @ U))
        Rp.append(rhs[:, j] - L @ Rp[-1])
    X = [None] * n
    X[n - 1] = Dinv[n - 1] @ Rp[n - 1]
    for j in range(n - 2, -1, -1):
        X[j] = Dinv[j] @ (Rp[j] - Toff[:, j] @ X[j + 1])
    X = np.stack(X, axis=1)                                              # (S, n, 6, 7) = T^-1 [by, C]
    Ty, TC = X[..., 0], X[..., 1:]
    schur = Amm_d - np.einsum('snia,snib->sab', C, TC)
    zm = np.linalg.solve(schur, (bm - np.einsum('snia,sni->sa', C, Ty))[..., None])[..., 0]
    y = Ty - np.einsum('snab,sb->sna', TC, zm)
    return y.reshape(S, -1), zm


def _apply(m, joints, step, compiled=False):
    if compiled:
        out = np.empty_like(joints)
        apply_step(joints, np.ascontiguousarray(step), out)
        return m + step[:, :6], out
    K = joints.shape[1] - 1
    m2 = m + step[:, :6]
    j2 = joints.copy()
    if K > 1:
        d = step[:, 6:].reshape(-1, K - 1, 6)
        j2[:, 1:K] = joints[:, 1:K] @ se3.exp(d)
    return m2, j2


def solve_multiple(m0: np.ndarray, joints0: np.ndarray, cinv: np.ndarray, seg_steps: int, integrator: str,
                   s_joints: np.ndarray, tol: float = 1e-9, max_iter: int = 60,
                   lam0: float = 1e-6, patience: float | None = 2.0, compiled: bool | None = None,
                   deadline: float | None = None, cancel=None, stall: int | None = None,
                   damping: tuple[float, float] | None = None) -> MultipleShootingResult:
    """Levenberg-Marquardt on the multiple-shooting system, for ``S`` starts at once.

    ``m0 (S, 6)`` spatial-momentum guesses, ``joints0 (S, K+1, 4, 4)`` joint-pose guesses with
    ``joints0[:, 0] = I`` and ``joints0[:, K] = D``; ``seg_steps`` integrator steps per segment;
    ``s_joints (K+1,)`` the virtual times of the joints (0 ... 1; segment j takes ``seg_steps``
    equal steps of ``(s_{j+1} - s_j) / seg_steps``); ``tol`` on the 2-norm of the stacked residual.
    ``patience``: once a first start has converged after ``k`` iterations, the others get at most
    ``patience * k + 10`` iterations in all (they are there to find other local optima, not to hold
    up the answer); ``None`` disables it.  ``stall``: a start whose residual has not halved within
    that many iterations stops (the ill-conditioned extremals Levenberg-Marquardt creeps on, which
    :func:`refine_valley` finishes; the others have usually halved it every 1-3 iterations).
    """
    seg_h = np.diff(np.asarray(s_joints, dtype=float)) / seg_steps
    lam_down, lam_up = DAMPING if damping is None else damping
    m = np.array(m0, dtype=float).reshape(-1, 6)
    joints = np.array(joints0, dtype=float)
    S = m.shape[0]
    cinv = np.asarray(cinv, dtype=float)
    per_start = cinv.ndim == 2
    use_kernels = kernels.ready() if compiled is None else (compiled and kernels.ready())
    evaluate = _evaluate_compiled if use_kernels else _evaluate
    with np.errstate(all='ignore'):
        r, blocks, cost = evaluate(m, joints, cinv, seg_steps, integrator, seg_h)
    nrm = np.linalg.norm(r.reshape(S, -1), axis=1)
    nrm = np.where(np.isfinite(nrm), nrm, np.inf)
    lam = np.full(S, lam0)
    iters = np.zeros(S, dtype=int)
    limit = max_iter
    ref_nrm, ref_it = nrm.copy(), np.zeros(S, dtype=int)
    stalled = np.zeros(S, dtype=bool)
    for it in range(max_iter):
        if it >= limit:
            break
        if (deadline is not None and time.perf_counter() > deadline) or (cancel is not None and cancel()):
            if np.any(nrm <= tol):
                break               # a start has converged: stop the others, return what we have
            raise SolveInterrupted(float(np.min(nrm)), it)
        if stall is not None:
            better = nrm <= 0.5 * ref_nrm
            ref_nrm[better], ref_it[better] = nrm[better], it
            stalled |= it - ref_it > stall
        active = (nrm > tol) & (lam < 1e12) & np.isfinite(nrm) & ~stalled
        if not active.any():
            break
        a = np.flatnonzero(active)
        every = a.size == S           # no fancy-index copies of the blocks when every start is active
        with np.errstate(all='ignore'):
            if use_kernels:
                dy, dmm, solved = _solve_compiled(r if every else r[a], blocks if every else
                                                  tuple(B[a] for B in blocks), lam[a])
                if not solved.all():
                    lam[a[~solved]] *= 8.0
                    iters[a[~solved]] += 1
                    a, dy, dmm = a[solved], dy[solved], dmm[solved]
                    if a.size == 0:
                        continue
            else:
                nb = _normal_blocks(r[a], tuple(B[a] for B in blocks))
                try:
                    dy, dmm = _solve_arrow(*nb, lam[a])
                except np.linalg.LinAlgError:
                    lam[a] *= 8.0
                    iters[a] += 1
                    continue
            step = np.concatenate([dmm, dy], axis=1)
            mt, jt = _apply(m[a], joints[a], step, use_kernels)
            ca = cinv[a] if per_start else cinv
            if use_kernels:
                # the trial's residual alone (1/7 of a Jacobian's flows), the Jacobian only where the
                # step is taken (about half the trials are rejected on the slow, stiff goals); the
                # same numbers as evaluating both at once: the same flows in the same order
                rt, ct = _residual_compiled(mt, jt, ca, seg_steps, integrator, seg_h)
                nt = np.linalg.norm(rt.reshape(len(a), -1), axis=1)  # a diverged trial step: inf, rejected
                take = np.flatnonzero(np.isfinite(nt) & (nt < nrm[a]))
                _, bt, _ = evaluate(mt[take], jt[take], ca[take] if per_start else ca, seg_steps, integrator, seg_h)
            else:
                rt, bt, ct = evaluate(mt, jt, ca, seg_steps, integrator, seg_h)
                nt = np.linalg.norm(rt.reshape(len(a), -1), axis=1)
                take = np.arange(len(a))
            # a Jacobian with a non-finite entry is rejected too (one reduction per block array)
            finite_j = np.isfinite(bt[0].sum(axis=(1, 2, 3)) + bt[1].sum(axis=(1, 2, 3)) + bt[2].sum(axis=(1, 2, 3)))
        okt = np.isfinite(nt[take]) & (nt[take] < nrm[a[take]]) & finite_j
        ok = np.zeros(len(a), dtype=bool)
        ok[take[okt]] = True
        acc = a[ok]
        m[acc], joints[acc], r[acc], cost[acc], nrm[acc] = mt[ok], jt[ok], rt[ok], ct[ok], nt[ok]
        for B, Bt in zip(blocks, bt):
            B[acc] = Bt[okt]
        lam[acc] = np.maximum(lam[acc] * lam_down, 1e-12)
        lam[a[~ok]] *= lam_up
        iters[a] += 1
        if patience is not None and limit == max_iter and np.any(nrm <= tol):
            limit = min(max_iter, int(patience * (it + 1)) + 10)
    return MultipleShootingResult(m=m, joints=joints, residual_norm=nrm, cost=cost, iterations=iters,
                                  converged=nrm <= tol)


def refine_chord(m0: np.ndarray, joints0: np.ndarray, cinv: np.ndarray, seg_steps: int, integrator: str,
                 s_joints: np.ndarray, jac_steps: int, tol: float = 1e-10, max_iter: int = 8,
                 compiled: bool | None = None) -> MultipleShootingResult:
    """Chord (simplified Newton) refinement at ``seg_steps`` steps per segment with the Jacobian
    of the ``jac_steps`` discretisation, computed once at the start point.

    For a start that already solves a nearby discretisation (the coarse pass, or the closed-form
    fully actuated optimum): the fine residual is small and the coarse Jacobian is within O(h^4) of
    the fine one, so each iteration gains several digits at the cost of one residual evaluation
    (1/7 of a Jacobian's).  A start whose residual does not at least halve per iteration stops
    (``converged`` False) and the caller falls back to Levenberg-Marquardt.
    """
    m = np.array(m0, dtype=float).reshape(-1, 6)
    joints = np.array(joints0, dtype=float)
    S = m.shape[0]
    cinv = np.asarray(cinv, dtype=float)
    use_kernels = kernels.ready() if compiled is None else (compiled and kernels.ready())
    evaluate = _evaluate_compiled if use_kernels else _evaluate
    sj = np.asarray(s_joints, dtype=float)
    with np.errstate(all='ignore'):
        _, blocks, _ = evaluate(m, joints, cinv, jac_steps, integrator, np.diff(sj) / jac_steps)
        seg_h = np.diff(sj) / seg_steps
        if use_kernels:
            r, _, cost = _evaluate_compiled(m, joints, cinv, seg_steps, integrator, seg_h, jac=False)
        else:
            r, _, cost = _evaluate(m, joints, cinv, seg_steps, integrator, seg_h)
    nrm = np.linalg.norm(r.reshape(S, -1), axis=1)
    nrm = np.where(np.isfinite(nrm), nrm, np.inf)
    iters = np.zeros(S, dtype=int)
    active = nrm > tol
    lam = np.full(S, 1e-12)
    per_start = cinv.ndim == 2
    err = np.seterr(all='ignore')
    try:
        for _ in range(max_iter):
            a = np.flatnonzero(active)
            if a.size == 0:
                break
            every = a.size == S
            ra, ba = (r, blocks) if every else (r[a], tuple(B[a] for B in blocks))
            if use_kernels:
                dy, dmm, solved = _solve_compiled(ra, ba, lam[a])
            else:
                try:
                    dy, dmm = _solve_arrow(*_normal_blocks(ra, ba), lam[a])
                    solved = np.ones(a.size, dtype=bool)
                except np.linalg.LinAlgError:
                    solved = np.zeros(a.size, dtype=bool)
                    dy, dmm = np.zeros((a.size, 6 * (joints.shape[1] - 2))), np.zeros((a.size, 6))
            step = np.concatenate([dmm, dy], axis=1)
            mt, jt = _apply(m if every else m[a], joints if every else joints[a], step, use_kernels)
            ca = cinv[a] if per_start else cinv
            if use_kernels:
                rt, _, ct = _evaluate_compiled(mt, jt, ca, seg_steps, integrator, seg_h, jac=False)
            else:
                rt, _, ct = _evaluate(mt, jt, ca, seg_steps, integrator, seg_h)
            nt = np.linalg.norm(rt.reshape(a.size, -1), axis=1)
            good = solved & np.isfinite(nt) & (nt <= 0.5 * nrm[a])
            acc = a[good]
            m[acc], joints[acc], r[acc], cost[acc], nrm[acc] = mt[good], jt[good], rt[good], ct[good], nt[good]
            iters[a] += 1
            active[a[~good]] = False
            active &= nrm > tol
    finally:
        np.seterr(**err)
    return MultipleShootingResult(m=m, joints=joints, residual_norm=nrm, cost=cost, iterations=iters,
                                  converged=nrm <= tol)


def _dense_jacobian(dm, dgj, dgn) -> np.ndarray:
    """``dr/dx`` of one start, ``x = (m, d_1 .. d_{K-1})`` (the layout of :func:`_apply`'s step),
    from its blocks ``(K, 6, 6)``: ``(6K, 6K)``."""
    K = dm.shape[0]
    J4 = np.zeros((K, 6, K, 6))
    jj = np.arange(K)
    J4[jj, :, 0, :] = dm
    J4[jj[1:], :, jj[1:], :] = dgj[1:]
    J4[jj[:-1], :, jj[:-1] + 1, :] = dgn[:-1]
    return J4.reshape(6 * K, 6 * K)


class _LU:
    """A dense LU factorisation, compiled (single-threaded: see :func:`linalg_kernels.lu_factor`) when the
    kernels are ready, else numpy's (which re-factorises on every solve)."""

    def __init__(self, A: np.ndarray, compiled: bool):
        self.compiled = compiled
        if compiled:
            self.LU = np.array(A, dtype=float, order='C')
            self.piv = np.empty(A.shape[0], dtype=np.int64)
            if not lu_factor(self.LU, self.piv):
                raise np.linalg.LinAlgError('singular matrix')
        else:
            self.A = np.array(A, dtype=float)

    def solve(self, B: np.ndarray, trans: bool = False) -> np.ndarray:
        B2 = np.array(B, dtype=float, order='C').reshape(B.shape[0], -1)
        if self.compiled:
            lu_solve(self.LU, self.piv, B2, 1 if trans else 0)
            out = B2
        else:
            out = np.linalg.solve(self.A.T if trans else self.A, B2)
        return out.reshape(B.shape)


def _orth(X: np.ndarray, compiled: bool) -> np.ndarray:
    if compiled:
        X = np.array(X, dtype=float, order='C')
        orthonormalize(X)
        return X
    return np.linalg.qr(X)[0]


def _soft_subspace(Js: np.ndarray, X: np.ndarray, compiled: bool, rounds: int = 3, extra=None):
    """The singular triplets of ``Js`` with the smallest singular values, by inverse subspace
    iteration from ``X (n, k)``: ``(sigma (k,), U (n, k), V (n, k))``, ascending ``sigma``.

    Everything comes from solves with ``Js`` (accurate for the small singular values, whose
    components they amplify), never from products ``Js V`` (``sigma u`` plus the Jacobian's own error,
    ~1e-10 |J|: meaningless below sigma ~ 1e-8).  ``Y = Js^-T X = sum_i u_i v_i^T X / sigma_i``: its
    singular vectors are the ``u_i``, its singular values ``1 / sigma_i``.  ``extra (n, q)``: also
    return the left vectors ``Js^-T extra`` normalised (the orbit's, :func:`refine_valley`)."""
    n = Js.shape[0]
    try:
        lu = _LU(Js, compiled)
    except np.linalg.LinAlgError:        # exactly singular in floating point: the null space is the soft one
        lu = _LU(Js + 1e-14 * np.eye(n), compiled)
    for _ in range(rounds):
        X = _orth(lu.solve(lu.solve(X, trans=True)), compiled)
    Y = lu.solve(X, trans=True)
    Qy = _orth(Y, compiled)
    A, S, Bt = np.linalg.svd(Qy.T @ Y)            # k x k
    order = np.argsort(-S)                        # largest 1/sigma first
    sig = 1.0 / np.maximum(S[order], 1e-300)
    U, V = (Qy @ A)[:, order], (X @ Bt.T)[:, order]
    if extra is None:
        return sig, U, V
    E = lu.solve(extra, trans=True)
    return sig, U, V, E / np.maximum(np.linalg.norm(E, axis=0), 1e-300)


def orbit_tangent(m: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """``d/dalpha`` of the rotation about body x of an extremal (joints ``Rx(a) g_j Rx(-a)``, momentum
    ``(Rx(a) m_v, Rx(a) m_w)``) in the unknowns of :func:`_apply` (``m``, then the right perturbations
    ``d_j = Ad_{g_j^-1} e_roll - e_roll`` of the inner joints): ``(6K,)``."""
    K = joints.shape[0] - 1
    out = np.zeros(6 * K)
    out[:6] = [0.0, -m[2], m[1], 0.0, -m[5], m[4]]
    R, p = joints[1:K, :3, :3], joints[1:K, :3, 3]
    ex = np.array([1.0, 0.0, 0.0])
    d = np.empty((K - 1, 6))
    d[:, :3] = -np.einsum('kji,kj->ki', R, np.cross(p, ex))
    d[:, 3:] = R[:, 0, :] - ex
    out[6:] = d.reshape(-1)
    return out


# refine_valley: singular values (of the column-scaled Jacobian) below these are soft / null
_SOFT_SIGMA = 1e-3
_NULL_SIGMA = 1e-11
# refine_valley gives up when the residual has not dropped by 20 % in this many iterations (it slides
# along a valley at a few % an iteration: 60 m + 45 deg roll, 6 % from 5.6e-10)
_PATIENCE = 6
# refine_valley's Jacobian blocks: central differences (forward ones, ~1e-8, blur its soft directions at
# ~4e-8 of the largest singular value); the five-point stencil (3, ~1e-12) gave the same extremals in the
# same iterations on the hard goals, measured, at twice the cost
_VALLEY_JAC = 2


def refine_valley(m0: np.ndarray, joints0: np.ndarray, cinv: np.ndarray, seg_steps: int, integrator: str,
                  s_joints: np.ndarray, tol: float = 1e-10, max_iter: int = 40, soft_dim: int = 4,
                  symmetric_x: bool = False, deadline: float | None = None, cancel=None) -> MultipleShootingResult:
    """Newton's method for the ill-conditioned extremals that Levenberg-Marquardt stalls on.

    Two kinds of near-singular directions appear in the multiple-shooting Jacobian (measured on 20 m
    + 179 deg roll, 32 segments: singular values 7e-13, 3.9e-8, 1.3e-4, then >= 5e-2, largest 3.1):

    * an exact null direction when the goal is symmetric about body x (every rotation of an extremal
      about x is one, with the same residual): it must not be moved along;
    * soft directions of extremals with an internal layer (a turn in the middle of a straight run,
      whose position along the run changes the residual only by ~exp(-lambda d), d its distance
      to the ends): the solution lies far along them (~0.6 in scaled units), on a curved valley.

    Levenberg-Marquardt works on ``J^T J`` (condition number squared: the soft directions are below
    its round-off) and each of its steps must lower the residual, which along a curved valley limits
    it to steps of ~sigma_soft / curvature; it creeps (measured: 1 % per iteration).  Here, with a
    Jacobian of central differences (~1e-10 relative, forward differences' 1e-8 would blur sigma =
    4e-8), each iteration finds the soft subspace of the column-scaled Jacobian (inverse subspace
    iteration, warm-started), takes the Newton step with the soft components capped to a trust
    radius and the null ones zeroed (a bordered system: ``[[J, U_s], [V_s^T, 0]]``, well-conditioned),
    then chord corrections with the same bordered matrix (which move only across the valley), and
    accepts it when the residual has dropped.  One start (``m0 (6,)`` or ``(1, 6)``).

    ``symmetric_x``: the goal is symmetric about body x and the integrator equivariant (``'split4'``):
    the orbit tangent (:func:`orbit_tangent`) is a border direction with a zero step.  Away from a
    solution the orbit is not a null direction of the Jacobian (its singular value is ~|r|), but no
    step along it can lower ``|r|`` (the residual only rotates): a Newton step that moves along it
    (measured: t ~ 0.5) is rejected.
    """
    m = np.array(m0, dtype=float).reshape(1, 6)
    joints = np.array(joints0, dtype=float).reshape((1,) + np.shape(joints0)[-3:])
    cinv = np.asarray(cinv, dtype=float)
    sj = np.asarray(s_joints, dtype=float)
    seg_h = np.diff(sj) / seg_steps
    use_kernels = kernels.ready()
    evaluate = _evaluate_compiled if use_kernels else _evaluate
    K = joints.shape[1] - 1
    n = 6 * K

    def resid(mm, jj):
        with np.errstate(all='ignore'):
            rr, _, cc = evaluate(mm, jj, cinv, seg_steps, integrator, seg_h, jac=0) if use_kernels else \
                _evaluate(mm, jj, cinv, seg_steps, integrator, seg_h)
        v = rr[0].reshape(-1)
        nv = float(np.linalg.norm(v))
        return v, (nv if np.isfinite(nv) else np.inf), float(cc[0])

    with np.errstate(all='ignore'):
        r, blocks, cost = evaluate(m, joints, cinv, seg_steps, integrator, seg_h, jac=_VALLEY_JAC)
    r = r[0].reshape(-1)
    nrm = float(np.linalg.norm(r))
    cost = float(cost[0])
    X = np.linalg.qr(np.random.default_rng(0).standard_normal((n, min(soft_dim, n))))[0]
    perm = np.concatenate([np.arange(6, n), np.arange(6)])
    unperm = np.argsort(perm)
    radius = 0.1
    its = 0
    history = [nrm]
    for _ in range(max_iter):
        if not np.isfinite(nrm) or nrm <= tol:
            break
        if len(history) > _PATIENCE and nrm > 0.8 * history[-_PATIENCE - 1]:
            break                  # no progress (a far start, or a fold of the residual): give up
        if (deadline is not None and time.perf_counter() > deadline) or (cancel is not None and cancel()):
            raise SolveInterrupted(nrm, its)
        its += 1
        # the unknowns reordered (joints, then m: the dense columns last, so that the LU of the
        # block-bidiagonal Jacobian fills in only within its band, see lu_factor)
        J = _dense_jacobian(*(B[0] for B in blocks))[:, perm]
        if not np.all(np.isfinite(J)):
            break
        scale = np.maximum(np.linalg.norm(J, axis=0), 1e-300)
        Js = J / scale
        vo = None
        if symmetric_x:
            vo = orbit_tangent(m[0], joints[0])[perm] * scale
            vo /= max(np.linalg.norm(vo), 1e-300)
            X = X - np.outer(vo, vo @ X)           # deflated: the other soft directions
        if vo is None:
            sig, U, V = _soft_subspace(Js, X, use_kernels)
        else:
            sig, U, V, uo = _soft_subspace(Js, X, use_kernels, extra=vo[:, None])
            uo = uo[:, 0]
        X = V
        soft = sig < _SOFT_SIGMA
        null = sig < _NULL_SIGMA
        if vo is not None:
            keep = np.abs(V.T @ vo) < 0.9           # the orbit again (at a solution it is a null direction)
            soft, null = soft & keep, null & keep
        Us, Vs = U[:, soft], V[:, soft]
        t_newton = np.where(null[soft], 0.0, -(Us.T @ r) / np.where(null[soft], 1.0, sig[soft]))
        if vo is not None:
            # the orbit first, the soft directions orthogonalised against it (a soft vector close to
            # the orbit would make the bordered matrix nearly singular); their Newton step projected
            step_soft = Vs @ t_newton
            Vs = _orth(np.column_stack([vo, Vs]), use_kernels)
            Us = _orth(np.column_stack([uo, Us]), use_kernels)
            t_newton = Vs.T @ step_soft
            t_newton[0] = 0.0
        k = Us.shape[1]
        Bm = np.zeros((n + k, n + k))
        Bm[:n, :n] = Js
        Bm[:n, n:] = Us
        Bm[n:, :n] = Vs.T
        try:
            lub = _LU(Bm, use_kernels)
        except np.linalg.LinAlgError:
            break
        accepted = False
        for attempt in range(6):
            t = np.clip(t_newton, -radius, radius)       # each soft direction capped on its own
            tn = float(np.max(np.abs(t_newton), initial=0.0))
            y = lub.solve(np.concatenate([-r, t]))[:n]
            if attempt >= 2:            # far from the valley: damp the step across it as well
                y = y * 0.5 ** (attempt - 1)
            mt, jt = _apply(m, joints, (y / scale)[unperm][None], use_kernels)
            rt, nt, ct = resid(mt, jt)
            for _corr in range(4):           # chord corrections across the valley (soft components fixed)
                if not np.isfinite(nt) or nt <= tol:
                    break
                yc = lub.solve(np.concatenate([-rt, np.zeros(k)]))[:n]
                mc, jc = _apply(mt, jt, (yc / scale)[unperm][None], use_kernels)
                rc, nc, cc = resid(mc, jc)
                if not nc < 0.5 * nt:
                    if nc < nt:
                        mt, jt, rt, nt, ct = mc, jc, rc, nc, cc
                    break
                mt, jt, rt, nt, ct = mc, jc, rc, nc, cc
            if nt < nrm:
                accepted = True
                break
            radius *= 0.25
        if not accepted:
            break
        if tn > radius * 0.999:
            radius = min(radius * 3.0, 10.0)
        m, joints, cost = mt, jt, ct
        with np.errstate(all='ignore'):
            r, blocks, cst = evaluate(m, joints, cinv, seg_steps, integrator, seg_h, jac=_VALLEY_JAC)
        r = r[0].reshape(-1)
        nrm = float(np.linalg.norm(r))
        nrm = nrm if np.isfinite(nrm) else np.inf
        history.append(nrm)
    return MultipleShootingResult(m=m, joints=joints, residual_norm=np.array([nrm]), cost=np.array([cost]),
                                  iterations=np.array([its]), converged=np.array([nrm <= tol]))
