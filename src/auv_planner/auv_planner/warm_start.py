"""Replanning from a moving vehicle: the previous plan's remaining extremal, restarted at the node nearest
to the vehicle, as the only start (:func:`warm_solve`)."""

from __future__ import annotations

import math
import time

import numpy as np

from auv_msgs_py import se3

from .integrators import split_applies
from .multiple_shooting import solve_multiple
from .plan_assembly import assemble, choose_segments
from .plan_inputs import MAX_SEGMENTS
from .plan_result import Plan
from .shooting import euler_error
from .starts import joint_times, stiffness

__all__ = ['warm_solve']


def _warm_guess(prev, g0, D, s_j):
    """``(m, joints)`` from a previous plan's extremal, restarted at the node nearest to ``g0``:
    the rest of it, ``s in [s*, 1]``, rescaled to ``[0, 1]`` (so the costate scales by ``1 - s*``)."""
    ex = prev.extremal
    d = np.linalg.norm(se3.log(se3.inverse(g0)[None] @ ex.g), axis=1)
    k = int(np.argmin(d))
    s_star = float(ex.s[k])
    if s_star >= 1.0 - 1e-6:
        return None
    g_old, mu_old, _, _ = ex.evaluate(s_star + np.asarray(s_j) * (1.0 - s_star))
    G = se3.inverse(g0)[None] @ g_old
    G[0], G[-1] = np.eye(4), D
    m = se3.Ad(se3.inverse(g_old[0]) @ g0).T @ (mu_old[0] * (1.0 - s_star))
    return m, G


def warm_solve(g0, gd, c, cinv, actuation, integrator, steps, seg_wanted, mesh, tol, max_iter, cfg, budget, prev):
    """Replanning from a moving vehicle: solve from the previous plan's remaining extremal only (it
    keeps its family; no other start is tried).  ``None`` when that does not converge."""
    if not hasattr(prev, 'extremal') or getattr(prev, 'actuation', actuation) != actuation:
        return None
    D = se3.inverse(g0) @ gd
    lam = stiffness(D, c, actuation)
    if steps is None:           # the planner's own segmentation (as the first attempt of solve_kinematic)
        K = max(seg_wanted, int(min(MAX_SEGMENTS // 2, math.ceil(lam / 2.0))))
        steps = -(-max(cfg['steps'], 4 * K) // K) * K
    else:
        K = choose_segments(steps, seg_wanted)
    n = steps // K
    if getattr(prev, 'integrator', None) == 'split4' and split_applies(cinv):
        integrator = 'split4'       # a symmetric goal's previous plan: keep its roll-conserving scheme
    s_j = joint_times(K, lam, graded=(mesh == 'graded'))
    guess = _warm_guess(prev, g0, D, s_j)
    if guess is None:
        return None
    tol = tol * max(1.0, float(np.linalg.norm(D[:3, 3])) / 100.0)
    r = solve_multiple(guess[0][None], guess[1][None], cinv, n, integrator, s_j, tol=tol, max_iter=max_iter,
                       deadline=budget.deadline, cancel=budget.cancel)
    if not r.converged[0]:
        return None
    extremal = assemble(g0, r.m[0], r.joints[0], cinv, s_j, n, integrator)
    g_end = extremal.g[-1]
    diag = extremal.diagnostics()
    return Plan(converged=True, cost=float(r.cost[0]), residual_norm=float(r.residual_norm[0]),
                endpoint_error=float(np.linalg.norm(se3.log(se3.inverse(gd) @ g_end))),
                euler_error=euler_error(g_end, gd), costate0=r.m[0].copy(), iterations=int(r.iterations[0]),
                local_optima_seen=1, solve_time_s=time.perf_counter() - budget.t_start, extremal=extremal,
                trajectory=None, g0=g0, gd=gd, weights=c, actuation=actuation, integrator=integrator,
                steps=steps, segments=K, start='warm-start', energy_drift=diag['energy_drift'],
                casimir_drift=diag['casimir_drift'], momentum_drift=diag['momentum_drift'],
                candidates=[{'start': 'warm-start', 'cost': float(r.cost[0]), 'converged': True}])
