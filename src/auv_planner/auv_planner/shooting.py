"""Single shooting for the initial costate (paper Steps 1-3), batched over starts.

Unknown: ``mu0 in R^6``.  Residual (MATH.md): ``r(mu0) = vee(log(gd^-1 g(1; mu0)))``, with
``g(1; mu0) = g0 h(1)`` and ``h`` the extremal from the identity (left invariance).  Solved by a
Levenberg-Marquardt iteration written for a batch of starts: every iteration integrates, in one
batched call, each start's trial point and its 6 forward-difference perturbations (7 trajectories
per start), so the Jacobian costs about as much numpy overhead as the residual alone.  A rejected
trial keeps the previous point and Jacobian and raises the damping.

The paper's Euler-angle error ``S(P0) = |eta(g(1)) - eta_d|`` (13) is provided for comparison
(angle differences wrapped to ``(-pi, pi]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from auv_msgs_py import se3

from .integrators import propagate

__all__ = ['ShootingResult', 'endpoint_residual', 'solve', 'euler_error']

_FD_REL = 1e-7


@dataclass
class ShootingResult:
    """Per-start outcome of :func:`solve` (arrays over starts ``S``)."""

    mu0: np.ndarray          # (S, 6)
    residual: np.ndarray     # (S, 6)
    residual_norm: np.ndarray  # (S,)
    cost: np.ndarray         # (S,) J of the discrete extremal
    iterations: np.ndarray   # (S,) LM iterations used
    converged: np.ndarray    # (S,) bool
    evaluations: int         # batched integrations performed


def endpoint_residual(D_inv: np.ndarray, R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``vee(log(D^-1 h(1)))`` for relative goal ``D = g0^-1 gd``; ``(B,3,3), (B,3) -> (B,6)``."""
    return se3.log(D_inv @ se3.make_pose(R, p))


def _evaluate(mu: np.ndarray, cinv: np.ndarray, D_inv: np.ndarray, steps: int, integrator: str):
    """Residual, FD Jacobian and cost at each row of ``mu (S, 6)`` (one batched integration)."""
    S = mu.shape[0]
    delta = _FD_REL * (1.0 + np.abs(mu))                      # (S, 6)
    pts = np.repeat(mu[:, None, :], 7, axis=1)                # (S, 7, 6)
    idx = np.arange(6)
    pts[:, 1 + idx, idx] += delta
    cb = cinv if np.ndim(cinv) == 1 else np.repeat(cinv, 7, axis=0)
    R, p, _, J = propagate(pts.reshape(-1, 6), cb, steps, integrator)
    res = endpoint_residual(D_inv, R, p).reshape(S, 7, 6)
    r = res[:, 0]
    jac = np.swapaxes((res[:, 1:] - r[:, None, :]) / delta[:, :, None], 1, 2)   # (S, 6 res, 6 var)
    return r, jac, J.reshape(S, 7)[:, 0]


def solve(mu_starts: np.ndarray, cinv: np.ndarray, D: np.ndarray, steps: int, integrator: str,
          tol: float = 1e-10, max_iter: int = 60, lam0: float = 1e-3) -> ShootingResult:
    """Levenberg-Marquardt on ``r(mu0) = 0`` from every row of ``mu_starts (S, 6)`` at once.

    ``cinv`` (6,) or (S, 6) inverse weights; ``D = g0^-1 gd`` (4,4); ``tol`` on ``|r|``.
    A start stops when ``|r| <= tol``, when the damping exceeds 1e12 (stalled), or after
    ``max_iter`` iterations.
    """
    mu = np.array(mu_starts, dtype=float).reshape(-1, 6)
    S = mu.shape[0]
    cinv = np.asarray(cinv, dtype=float)
    per_start = cinv.ndim == 2
    D_inv = se3.inverse(np.asarray(D, dtype=float))
    r, jac, cost = _evaluate(mu, cinv, D_inv, steps, integrator)
    nrm = np.linalg.norm(r, axis=1)
    lam = np.full(S, lam0)
    iters = np.zeros(S, dtype=int)
    evals = 1
    eye = np.eye(6)
    for _ in range(max_iter):
        active = (nrm > tol) & (lam < 1e12) & np.all(np.isfinite(mu), axis=1)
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
        except np.linalg.LinAlgError:   # singular even with damping: minimum-norm step
            step = -(np.linalg.pinv(A + damp) @ g)[:, :, 0]
        trial = mu[a] + step
        ca = cinv[a] if per_start else cinv
        rt, jt, ct = _evaluate(trial, ca, D_inv, steps, integrator)
        evals += 1
        nt = np.linalg.norm(rt, axis=1)
        ok = np.isfinite(nt) & (nt < nrm[a])
        acc = a[ok]
        mu[acc], r[acc], jac[acc], cost[acc], nrm[acc] = trial[ok], rt[ok], jt[ok], ct[ok], nt[ok]
        lam[acc] = np.maximum(lam[acc] * 0.1, 1e-12)
        rej = a[~ok]
        lam[rej] *= 10.0
        iters[a] += 1
    return ShootingResult(mu0=mu, residual=r, residual_norm=nrm, cost=cost, iterations=iters,
                          converged=nrm <= tol, evaluations=evals)


def _rpy(R) -> tuple[float, float, float]:
    """``se3.rotmat_to_rpy`` of one rotation in Python floats (called once per plan)."""
    return (math.atan2(R[2][1], R[2][2]), -math.asin(min(1.0, max(-1.0, R[2][0]))), math.atan2(R[1][0], R[0][0]))


def _wrap1(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def euler_error(g_end: np.ndarray, gd: np.ndarray) -> float:
    """The paper's ``S(P0) = |eta(g(1)) - eta_d|`` (13), ``eta = [x y z phi theta psi]``."""
    a = np.asarray(g_end, dtype=float).tolist()
    b = np.asarray(gd, dtype=float).tolist()
    dpos = [a[i][3] - b[i][3] for i in range(3)]
    ra, rb = _rpy(a), _rpy(b)
    dang = [_wrap1(x - y) for x, y in zip(ra, rb)]
    return math.sqrt(sum(x * x for x in dpos) + sum(x * x for x in dang))
