"""A solved multiple-shooting system as a :class:`plan_result.Plan`: the segmentation
(:func:`choose_segments`), the discrete extremal's node arrays stitched from its segments (:func:`assemble`,
compiled or numpy), the Plan of a refined extremal (:func:`plan_from`) and of a goal that is the start
(:func:`trivial_plan`)."""

from __future__ import annotations

import math
import time

import numpy as np

from auv_msgs_py import se3

from . import kernels
from .flow_kernels import INTEGRATOR_IDS
from .flow_kernels import assemble as assemble_nodes
from .integrators import Extremal, propagate
from .plan_result import Plan
from .shooting import euler_error
from .symmetric import Solution

__all__ = ['choose_segments', 'assemble', 'plan_from', 'trivial_plan']


def choose_segments(steps: int, wanted: int) -> int:
    """The divisor of ``steps`` closest to ``wanted`` (so every segment has the same step count)."""
    divs = [k for k in range(1, steps + 1) if steps % k == 0]
    return min(divs, key=lambda k: (abs(math.log(k / wanted)), -k))


def assemble(g0, m, joints, cinv, s_j, n, integrator) -> Extremal:
    """Integrate every segment from its joint and stitch the node arrays."""
    K = joints.shape[0] - 1
    h = np.diff(s_j) / n
    s = (s_j[:K][:, None] + np.arange(n)[None, :] * h[:, None])          # (K, n)
    s_nodes = np.concatenate([s.reshape(-1), [1.0]])
    if kernels.AVAILABLE and kernels.ready():
        g_nodes, mu_nodes = np.empty((K * n + 1, 4, 4)), np.empty((K * n + 1, 6))
        J = assemble_nodes(np.ascontiguousarray(g0, dtype=float), np.ascontiguousarray(m, dtype=float),
                           np.ascontiguousarray(joints, dtype=float), np.ascontiguousarray(cinv, dtype=float),
                           h, n, INTEGRATOR_IDS[integrator], g_nodes, mu_nodes)
        return Extremal(g0=g0, mu0=np.array(m, dtype=float), cinv=cinv, integrator=integrator, s=s_nodes,
                        g=g_nodes, mu=mu_nodes, cost=float(J))
    mu_j = np.einsum('kba,b->ka', se3.Ad(joints[:K]), m)
    Rs, ps, mus, J = propagate(mu_j, cinv, n, integrator, record=True, h=h)
    rel = joints[:K][None] @ se3.make_pose(Rs, ps)                     # (n+1, K, 4, 4)
    g_rel = np.concatenate([np.swapaxes(rel[:n], 0, 1).reshape(-1, 4, 4), rel[n, K - 1][None]])
    mu_nodes = np.concatenate([np.swapaxes(mus[:n], 0, 1).reshape(-1, 6), mus[n, K - 1][None]])
    return Extremal(g0=g0, mu0=m.copy(), cinv=cinv, integrator=integrator, s=s_nodes, g=g0 @ g_rel,
                    mu=mu_nodes, cost=float(J.sum()))


def plan_from(g0, gd, c, cinv, actuation, sol: Solution, t_start, candidates, local_optima) -> Plan:
    """A :class:`Plan` of the refined extremal ``sol`` (its nodes, end error and conservation)."""
    extremal = assemble(g0, sol.m, sol.joints, cinv, sol.s_j, sol.n, sol.integrator)
    g_end = extremal.g[-1]
    diag = extremal.diagnostics()
    K = sol.joints.shape[0] - 1
    return Plan(converged=True, cost=float(sol.cost), residual_norm=float(sol.residual),
                endpoint_error=float(np.linalg.norm(se3.log(se3.inverse(gd) @ g_end))),
                euler_error=euler_error(g_end, gd), costate0=np.array(sol.m, dtype=float),
                iterations=int(sol.iterations), local_optima_seen=int(local_optima),
                solve_time_s=time.perf_counter() - t_start, extremal=extremal, trajectory=None, g0=g0, gd=gd,
                weights=c, actuation=actuation, integrator=sol.integrator, steps=K * sol.n, segments=K,
                start=sol.name, energy_drift=diag['energy_drift'], casimir_drift=diag['casimir_drift'],
                momentum_drift=diag['momentum_drift'], candidates=candidates)


def trivial_plan(g0, gd, c, cinv, actuation, integrator, steps, rest, t_start) -> Plan:
    """The goal is the start: the rest extremal (``mu = 0``, cost 0, ``T_f = 0``)."""
    extremal = Extremal(g0=g0, mu0=np.zeros(6), cinv=cinv, integrator=integrator, s=np.array([0.0, 1.0]),
                        g=np.stack([g0, g0]), mu=np.zeros((2, 6)), cost=0.0)
    return Plan(converged=True, cost=0.0, residual_norm=rest, endpoint_error=rest, euler_error=euler_error(g0, gd),
                costate0=np.zeros(6), iterations=0, local_optima_seen=1, solve_time_s=time.perf_counter() - t_start,
                extremal=extremal, trajectory=None, g0=g0, gd=gd, weights=c, actuation=actuation,
                integrator=integrator, steps=steps, segments=1, start='at-goal', energy_drift=0.0,
                casimir_drift=0.0, momentum_drift=0.0,
                candidates=[{'start': 'at-goal', 'cost': 0.0, 'converged': True}])
