"""The planner's single entry point, :func:`plan` (paper Steps 1-4), used by the CLI, the batch
runner and the ROS node.

Pipeline:

1. Check the input (poses, weights, names, step count); ``D = g0^-1 gd`` (left invariance).
2. Starts (:mod:`starts`): the fully actuated product-metric optimum, and for the underactuated
   vehicle the forward/backward x short/long-roll boundary-layer paths.
3. Multiple shooting (:mod:`multiple_shooting`) on ``K`` segments, all starts in one batch, first at
   a coarse step count per segment, then the distinct converged optima refined at the requested
   step count; the lowest cost wins and the number of distinct local optima is reported.
4. The discrete extremal (:class:`integrators.Extremal`) and the time law
   (:class:`time_law.Trajectory`) with the vehicle model's inverse dynamics.

Why multiple shooting for every goal: the heading of an underactuated extremal is a saddle of a
pendulum-like equation with rate ``~ |dr| sqrt(c_u / c_turn)`` (20-50 on 30 m goals with unit
weights), so the sensitivity of ``g(1)`` to ``mu(0)`` is about ``exp(lambda)``, beyond double
precision: single shooting cannot even represent the answer to 1e-9.  On ``K`` segments it is
``exp(lambda / K)``.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from auv_msgs_py import se3

from . import kernels
from .extremals import ExtremalInputError, actuated_mask, check_weights, energy_weights
from .flow_kernels import INTEGRATOR_IDS, flow
from .flow_kernels import assemble as assemble_nodes
from .integrators import Extremal, IntegratorInputError, check_integrator, propagate, split_applies
from .multiple_shooting import SolveInterrupted, refine_chord, refine_valley, solve_multiple
from .shooting import euler_error
from .starts import chord_roll, initial_guesses, isotropic, joint_times, stiffness, turn_angles
from .symmetric import Solution, orbit_seeds, solve_symmetric, symmetric_part
from .time_law import TimeLawError, Trajectory, check_time_law

__all__ = ['plan', 'Plan', 'PlanningError', 'PlanningTimeout', 'TimeLawInfeasible', 'PlanInputError', 'PlanRefused',
           'STAGES', 'check_steady_disturbance', 'STEADY_DISTURBANCE_MAX',
           'load_defaults', 'DEFAULTS', 'default_model', 'default_limits']


class PlanningError(RuntimeError):
    """No start converged; the message names the goal and the residual reached."""


class PlanningTimeout(PlanningError):
    """The deadline (``max_time``) passed, or ``cancel`` asked to stop, before a plan converged; the
    message names the goal, the time limit and the best residual reached."""

    def __init__(self, message: str, elapsed_s: float, best_residual: float):
        super().__init__(message)
        self.elapsed_s = elapsed_s
        self.best_residual = best_residual


class TimeLawInfeasible(PlanningError):
    """The kinematic plan converged but no time law keeps the forces within the limits (no finite
    ``T_f``).  ``plan`` holds the converged :class:`Plan` (``trajectory = None``,
    ``time_law_error`` = the reason), so a caller can still report it."""

    def __init__(self, message: str, plan: Plan):
        super().__init__(message)
        self.plan = plan


class PlanInputError(ValueError):
    """Bad input to :func:`plan` (the message names the field and the value)."""


class PlanRefused(PlanningError):
    """The kinematic plan converged but no dynamically feasible plan exists within the limits (or none was
    found): the planner's third answer, a refusal naming the reason.  ``plan`` holds the kinematic plan."""

    def __init__(self, message: str, plan: Plan):
        super().__init__(message)
        self.plan = plan


DEFAULTS = {
    'steps': 128, 'integrator': 'rkmk4', 'time_law': 'uniform', 'margin': 1.0, 'segments': 32,
    'mesh': 'graded', 'tol': 1e-10, 'coarse_steps_per_segment': 2, 'max_iter': 120, 'max_time': 30.0,
    'stage': 'dynamic',
}
STAGES = ('dynamic', 'kinematic')


@functools.lru_cache(maxsize=1)
def default_model():
    """The shipped vehicle (``auv_sim`` ``config/remus100.yaml``), parsed once per process (the
    vehicle file used to be parsed on every ``plan()`` call: ~20 % of an underactuated plan)."""
    from auv_sim.remus100 import Remus100
    return Remus100()


@functools.lru_cache(maxsize=4)
def default_limits(actuation: str):
    """``ActuatorLimits.for_mode(actuation)`` of :func:`default_model`'s parameters, built once."""
    from auv_sim.actuators import ActuatorLimits
    return ActuatorLimits.for_mode(actuation, default_model().params)


def load_defaults() -> dict:
    """Defaults from ``config/planner.yaml`` of ``auv_planner`` (falls back to :data:`DEFAULTS`)."""
    return dict(_load_defaults())


@functools.lru_cache(maxsize=1)
def _load_defaults() -> dict:
    out = dict(DEFAULTS)
    try:
        import yaml

        from auv_msgs_py.paths import config_file
        with open(config_file('auv_planner', 'planner.yaml')) as f:
            data = yaml.safe_load(f) or {}
        out.update({k: v for k, v in (data.get('planner', data) or {}).items() if k in DEFAULTS})
    except FileNotFoundError:
        pass
    return out


@dataclass
class Plan:
    """Outcome of :func:`plan`.

    ``cost``: J = int_0^1 sum c_i u_i^2 ds of paper (9) on the discrete extremal (see
    :mod:`integrators`); ``residual_norm``: 2-norm of the stacked multiple-shooting residual
    (segment joins and end condition ``log(gd^-1 g(1))``); ``endpoint_error``: ``|log(gd^-1 g(1))|``;
    ``euler_error``: the paper's ``S(P0)`` (13); ``costate0``: ``mu(0)`` (6,), body frame, order
    ``u v w p q r``; ``local_optima_seen``: distinct converged extremals among the starts.
    """

    converged: bool
    cost: float
    residual_norm: float
    endpoint_error: float
    euler_error: float
    costate0: np.ndarray
    iterations: int
    local_optima_seen: int
    solve_time_s: float
    extremal: Extremal
    trajectory: Trajectory | None
    g0: np.ndarray
    gd: np.ndarray
    weights: np.ndarray
    actuation: str
    integrator: str
    steps: int
    segments: int
    start: str
    energy_drift: float
    casimir_drift: float
    momentum_drift: float
    candidates: list = field(default_factory=list)
    weights_mode: str = 'given'
    time_law_error: str | None = None
    # the second stage (dynamic.py): 'dynamic' or 'kinematic' (the paper's plan alone, or a fully actuated
    # vehicle, whose kinematic plan every axis can fly); the answer 'planned' | 'adjusted' (and what was
    # changed) | 'refused' | 'unchecked' (the underactuated vehicle's kinematic plan: not checked)
    stage: str = 'kinematic'
    terminal_pitch: float | None = None   # the dynamic plan's arrival pitch [rad] (None: free)
    answer: str = 'planned'
    changes: list = field(default_factory=list)
    kinematic_trajectory: object = None
    dynamic: object = None

    @property
    def feasibility_residual(self) -> float:
        """Max ``|Y|, |Z|, |K|`` of the plan's inverse dynamics (the force the vehicle cannot apply): the
        dynamic plan's between its collocation points, the kinematic plan's ``tau_unactuated_peak``."""
        if self.dynamic is not None:
            return float(self.dynamic.residual['max_unactuated'])
        tr = self.trajectory
        return None if tr is None else float(np.max(tr.tau_unactuated_peak))

    def to_dict(self) -> dict:
        """JSON-ready summary (the ``auv-plan --json`` keys)."""
        tr = self.trajectory
        d = {
            'converged': bool(self.converged), 'cost': self.cost, 'residual_norm': self.residual_norm,
            'endpoint_error': self.endpoint_error, 'euler_error': self.euler_error,
            'costate0': [float(x) for x in self.costate0], 'iterations': int(self.iterations),
            'local_optima_seen': int(self.local_optima_seen), 'solve_time_s': self.solve_time_s,
            'T_f': None if tr is None else tr.T_f, 'time_law': None if tr is None else tr.time_law,
            'tau_peak': None if tr is None else [float(x) for x in tr.tau_peak],
            'tau_limit': None if tr is None else [float(x) for x in tr.tau_limit],
            'tau_unactuated_peak': None if tr is None else [float(x) for x in tr.tau_unactuated_peak],
            'time_law_feasible': None if tr is None else bool(tr.feasible),
            'casimir_drift': self.casimir_drift, 'energy_drift': self.energy_drift,
            'momentum_drift': self.momentum_drift, 'actuation': self.actuation,
            'integrator': self.integrator, 'steps': int(self.steps), 'segments': int(self.segments),
            'weights': [float(x) for x in self.weights], 'start': self.start,
            'candidates': self.candidates, 'weights_mode': self.weights_mode,
            'time_law_reason': self.time_law_error,
        }
        if tr is None and self.time_law_error is not None:
            d['time_law_feasible'] = False
        dyn = self.dynamic
        kt = self.kinematic_trajectory
        d.update({
            'stage': self.stage, 'answer': self.answer, 'changes': list(self.changes),
            'feasibility_residual': self.feasibility_residual,
            'kinematic_T_f': None if kt is None else kt.T_f,
            'energy': None if dyn is None else dyn.energy_J,
            'dynamic_effort': None if dyn is None else dyn.effort,
            'dynamic_solve_time_s': None if dyn is None else dyn.solve_time_s,
            'dynamic_iterations': None if dyn is None else dyn.iterations,
            'dynamic_guess': None if dyn is None else dyn.guess,
            'dynamic_attempts': None if dyn is None else dyn.attempts,
            'dynamic_residual': None if dyn is None else dyn.residual,
            'reverse_fraction': None if dyn is None else dyn.reverse_fraction,
            # the body-frame force the dynamic plan was made for [N, N m]; None: no dynamic stage
            'steady_disturbance': None if dyn is None else dyn.trajectory.steady_disturbance.tolist(),
            'terminal_pitch_deg': None if self.terminal_pitch is None else math.degrees(self.terminal_pitch),
        })
        return d


def _check_pose(name: str, g) -> np.ndarray:
    try:
        g = np.asarray(g, dtype=float)
    except (TypeError, ValueError):
        raise PlanInputError(f'{name}: not a 4x4 pose matrix: {g!r}') from None
    if g.shape != (4, 4):
        raise PlanInputError(f'{name}: expected a 4x4 pose matrix, got shape {g.shape}')
    a = g.tolist()                  # plain floats: the numpy version took ~90 us a pose
    if not all(math.isfinite(x) for row in a for x in row):
        raise PlanInputError(f'{name}: contains NaN or infinite values: {a}')
    if max(abs(a[0][3]), abs(a[1][3]), abs(a[2][3])) > _MAX_POSITION:
        raise PlanInputError(f'{name}: position beyond {_MAX_POSITION:.0e} m: {g[:3, 3].tolist()}')
    R = [row[:3] for row in a[:3]]
    det = (R[0][0] * (R[1][1] * R[2][2] - R[1][2] * R[2][1]) - R[0][1] * (R[1][0] * R[2][2] - R[1][2] * R[2][0])
           + R[0][2] * (R[1][0] * R[2][1] - R[1][1] * R[2][0]))
    ortho = max(abs(sum(R[k][i] * R[k][j] for k in range(3)) - (1.0 if i == j else 0.0))
                for i in range(3) for j in range(i, 3))
    if ortho > 1e-6 or det < 0.0:
        raise PlanInputError(f'{name}: rotation block is not a rotation matrix')
    if max(abs(a[3][0]), abs(a[3][1]), abs(a[3][2]), abs(a[3][3] - 1.0)) > 1e-12:
        raise PlanInputError(f'{name}: last row must be [0, 0, 0, 1], got {g[3].tolist()}')
    return g


def _choose_segments(steps: int, wanted: int) -> int:
    """The divisor of ``steps`` closest to ``wanted`` (so every segment has the same step count)."""
    divs = [k for k in range(1, steps + 1) if steps % k == 0]
    return min(divs, key=lambda k: (abs(math.log(k / wanted)), -k))


def _distinct(ms: np.ndarray, costs: np.ndarray, rtol: float = 1e-5) -> list[int]:
    keep: list[int] = []
    for i in np.argsort(costs):
        if not any(np.linalg.norm(ms[i] - ms[j]) <= rtol * (1.0 + np.linalg.norm(ms[j])) for j in keep):
            keep.append(int(i))
    return keep


def _assemble(g0, m, joints, cinv, s_j, n, integrator) -> Extremal:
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


def _concat(a, b):
    """Join two :class:`MultipleShootingResult` along the starts."""
    return type(a)(**{f: np.concatenate([getattr(a, f), getattr(b, f)]) for f in
                      ('m', 'joints', 'residual_norm', 'cost', 'iterations', 'converged')})


def _weight_homotopy(D, c, s_j, n, integrator, tol, max_iter, solve_kw=None):
    """Fully actuated, anisotropic weights: continue from the product-metric optimum (weights
    ``(a,a,a,b,b,b)``, geometric means; exact closed form) to ``c`` along ``c_t = c_iso^(1-t) c^t``,
    warm-starting multiple shooting at each step (step in t halved on failure, grown on success)."""
    a, b = np.exp(np.mean(np.log(c[:3]))), np.exp(np.mean(np.log(c[3:])))
    c_iso = np.array([a, a, a, b, b, b])
    _, m, G = initial_guesses(D, c_iso, 'full', s_j)
    t, dt, its = 0.0, 0.25, 0
    res = None
    while t < 1.0:
        t_new = min(1.0, t + dt)
        c_t = c_iso ** (1.0 - t_new) * c ** t_new
        r = solve_multiple(m, G, 1.0 / c_t, n, integrator, s_j, tol=tol if t_new == 1.0 else 1e-6,
                           max_iter=max(20, max_iter // 3), **(solve_kw or {}))
        its += int(r.iterations[0])
        if r.converged[0]:
            t, m, G, res = t_new, r.m, r.joints, r
            dt *= 1.5
        else:
            dt *= 0.5
            if dt < 1.0 / 128:
                return None
    res.iterations = np.array([its])
    return res


# |log(g0^-1 gd)| below which the goal is the start (round-off of g0^-1 gd is ~1e-16)
_AT_GOAL = 1e-12
_MAX_SEGMENTS = 4096
_MAX_POSITION = 1e6    # m; beyond any vehicle's range, and keeps the shooting arithmetic finite
# a plan waits at most this long for the compiled kernels (loading a warm cache takes ~0.3 s; a cold
# cache compiles in the background for ~10 s, and meanwhile plans run the numpy path)
_KERNEL_WAIT_S = 1.0
_ISOTROPIC_SEGMENTS = 4


def _time_law(extremal, actuation, time_law, model, limits, margin):
    """``(trajectory, reason)``: the time law, or ``(None, reason)`` when no finite ``T_f`` exists;
    ``reason`` also names the axes whose hydrostatic load alone exceeds its limit."""
    if time_law is None:
        return None, None
    model = default_model() if model is None else model
    limits = default_limits(actuation) if limits is None else limits
    goal = np.round(extremal.g[-1][:3, 3], 6).tolist()
    try:
        tr = Trajectory(extremal, model, limits, time_law=time_law, margin=margin)
    except TimeLawError as e:
        return None, f'time law {time_law!r} on goal xyz={goal}: {e}'
    if tr.feasible:
        return tr, None
    hyd = getattr(tr, 'hydrostatic_peak', np.zeros(6))
    bad = [f'{ax} {hyd[i]:.3g} > {tr.tau_limit[i]:.3g}' for i, ax in enumerate('XYZKMN')
           if tr.actuated[i] and hyd[i] > tr.tau_limit[i]]
    return tr, (f'time law {time_law!r} on goal xyz={goal}: the hydrostatic load alone exceeds the limit on '
                f'{", ".join(bad)} (the time law was computed against 1.1 x that load there)')


def _x_symmetric(D, c, actuation, eps=1e-3) -> bool:
    """Underactuated, ``c_q = c_r`` and ``D`` (nearly) invariant under conjugation by ``Rx``."""
    if actuation == 'full' or abs(float(c[4]) - float(c[5])) > 1e-9 * abs(float(c[5])):
        return False
    w = se3.so3_log(D[:3, :3])
    # no roll at all: the extremal is a fixed point of the symmetry (straight run), not an orbit
    return bool(abs(w[0]) > eps and np.linalg.norm(w[1:]) <= eps
                and np.linalg.norm(D[1:3, 3]) <= eps * (1.0 + abs(D[0, 3])))


def _trivial_plan(g0, gd, c, cinv, actuation, integrator, steps, rest, t_start) -> Plan:
    """The goal is the start: the rest extremal (``mu = 0``, cost 0, ``T_f = 0``)."""
    extremal = Extremal(g0=g0, mu0=np.zeros(6), cinv=cinv, integrator=integrator, s=np.array([0.0, 1.0]),
                        g=np.stack([g0, g0]), mu=np.zeros((2, 6)), cost=0.0)
    return Plan(converged=True, cost=0.0, residual_norm=rest, endpoint_error=rest, euler_error=euler_error(g0, gd),
                costate0=np.zeros(6), iterations=0, local_optima_seen=1, solve_time_s=time.perf_counter() - t_start,
                extremal=extremal, trajectory=None, g0=g0, gd=gd, weights=c, actuation=actuation,
                integrator=integrator, steps=steps, segments=1, start='at-goal', energy_drift=0.0,
                casimir_drift=0.0, momentum_drift=0.0,
                candidates=[{'start': 'at-goal', 'cost': 0.0, 'converged': True}])


def _goal_text(gd) -> str:
    return (f'goal xyz={np.round(gd[:3, 3], 6).tolist()} '
            f'rpy_deg={np.round(np.degrees(se3.rotmat_to_rpy(gd[:3, :3])), 4).tolist()}')


class _Budget:
    """The deadline and the cancel request of one ``plan()`` call (checked once per LM iteration)."""

    def __init__(self, t_start: float, max_time: float | None, cancel):
        self.t_start = t_start
        self.max_time = max_time
        self.deadline = None if max_time is None else t_start + max_time
        if cancel is not None and not callable(cancel):
            ev = cancel
            cancel = ev.is_set             # a threading.Event (or anything with is_set())
        self.cancel = cancel
        self.best_residual = np.inf

    def expired(self) -> bool:
        return ((self.deadline is not None and time.perf_counter() > self.deadline)
                or (self.cancel is not None and bool(self.cancel())))

    def check(self) -> None:
        if self.expired():
            raise SolveInterrupted(self.best_residual, 0)


# refine (at the full step count) only the coarse optima within this fraction of the cheapest one:
# the coarse costs are within ~1e-6 of the refined ones (RKMK4 at 2 steps per segment)
_REFINE_BAND = 1e-3
# the coarse pass could stop a start whose residual has not halved in this many iterations; measured
# on 100 random-weight goals, 20 lost the cheapest family on 4 and the only converging start on 2
# (stiff weights make Levenberg-Marquardt slow but steady), so it stays off in the general path
_STALL = None
# Levenberg-Marquardt damping factors (after an accepted, a rejected step) on the fallback segmentations:
# the goals that reach them (stiff, anisotropic turning weights) creep along curved valleys, accepting
# every other step; (1/3, 2) instead of (0.2, 8) took 40 % fewer iterations to the same extremals there
# (as the default everywhere it changed the optima reached on 16 of the 28 symmetric sweep goals)
_FALLBACK_DAMPING = (1.0 / 3.0, 2.0)
# chord roll (rad) from which a failed first attempt is followed by the loop-then-run starts
_ROLL_FIRST = math.radians(30.0)
# goals whose attitude changes by more than this (rotation angle of D): the basic starts that did not
# converge on the first segmentation run again on twice the segments even when another one converged, and
# the cheaper plan wins (issue 18: there the segmentation decides which family a start reaches; unit_3 of
# benchmarks/plan_sweep.py: 'backward' 975.40 on 32 segments where 'forward' failed, 'forward' 960.13 on 64;
# the 3 goals of 220 random ones that this made cheaper turn by 118-164 deg, and below 110 deg none did)
_FINER_ANGLE = math.radians(110.0)
_FINER_STALL, _FINER_ITER = 10, 40
# ... and only the starts that ended at least this far from converging there (the six that reached a cheaper
# family on 64 segments ended at 0.031-0.17; of the nine that found nothing, seven at 0.002-0.017)
_FINER_FROM = 0.02
_FOUND = ('m_f', 'G_f', 'nrm_f', 'cost_f', 'conv_f', 'keep', 'names', 'skipped', 'res', 's_j', 'n', 'K', 'steps',
          'it_f', 'okf', 'n_coarse', 'n_coarse_optima', 'ok')


def _solve(g0, gd, c, cinv, actuation, integrator, steps, auto_steps, seg_wanted, mesh, tol, max_iter, cfg,
           budget: _Budget, x_sym_mode: bool = True, auto_integrator: bool = False, split_K: int | None = None,
           warm_start=None, auto_mesh: bool = False, max_attempts: int = 3, stall: int | None = _STALL) -> Plan:
    """The kinematic plan (paper Steps 1-3): multiple shooting from the starts, lowest cost wins."""
    t_start = budget.t_start
    if warm_start is not None:
        warm = _warm_solve(g0, gd, c, cinv, actuation, integrator, steps, seg_wanted, mesh, tol, max_iter, cfg,
                           budget, warm_start)
        if warm is not None:
            return warm
    D = se3.inverse(g0) @ gd
    if x_sym_mode and actuation != 'full' and split_applies(cinv):
        p = _solve_about_x(g0, gd, D, c, cinv, actuation, None if auto_integrator else integrator,
                           None if auto_steps else steps, seg_wanted, mesh, auto_mesh, tol, max_iter, cfg, budget)
        if p is not None:
            return p
    lam = stiffness(D, c, actuation)
    # Far goals: the residual's round-off floor grows with the distance (a 100 km run stalls at
    # ~2.5e-10), so the tolerance is relative beyond 100 m: tol x max(1, |dr| / 100 m).
    tol_given = tol
    tol = tol * max(1.0, float(np.linalg.norm(D[:3, 3])) / 100.0)
    prev_K = None
    # Attempts: the configured segmentation, then twice as many segments (shorter segments are
    # better conditioned: the sensitivity per segment is about exp(lambda / K)).
    best_nrm = np.inf
    base_steps = steps
    ok = okf = np.zeros(0, dtype=int)
    # Stiff goals (large lambda: long, heavy surge weight, light turning weights) need more
    # segments (sensitivity ~ exp(lambda / K) per segment) and, when the step count is not given,
    # more steps (>= 4 per segment, boundary layers of width ~ 1/lambda).
    # (Capped so that the doubling attempts stay within _MAX_SEGMENTS: a 2 km goal, lambda ~ 2000,
    # plans in about 2 s with K ~ lambda / 2 at the first attempt; a cap of 256 took minutes.)
    seg0 = max(seg_wanted, int(min(_MAX_SEGMENTS // 2, math.ceil(lam / 2.0)))) if auto_steps else seg_wanted
    # Goals symmetric about body x (rotation Rx(phi), translation along x) with c_q = c_r: every
    # rotation of an extremal about x is again one, the shooting Jacobian is singular along that
    # orbit and the discrete system has a residual floor of the size of the discretisation error
    # (measured, rkmk4, roll 20 deg in place: 5.8e-10 at 4 steps per segment, 1.8e-11 at 8), so
    # when the step count is ours, take more steps per segment there.
    x_sym = x_sym_mode and _x_symmetric(D, c, actuation)
    # a large roll about the chord: the loop-then-run starts when the basic ones fail
    # (only for goals roughly ahead, both end turns < 90 deg: with the goal facing back along the chord
    # the roll about it is an artefact of how the end turn is chosen, and its loop-then-run start
    # converged to a costlier family than the fallback's, 10 m along x with 180 deg yaw: 259.8 vs 144.0)
    roll_first = actuation != 'full' and chord_roll(D) >= _ROLL_FIRST and \
        float(np.linalg.norm(D[:3, 3])) > 1e-6 and max(turn_angles(D, 1.0)) < 0.5 * math.pi
    base_integrator = integrator
    exact_start = actuation == 'full' and isotropic(c)     # the start is the continuous optimum
    solve_kw = {'deadline': budget.deadline, 'cancel': budget.cancel}

    def no_plan(msg):
        # the symmetric-goal settings failed: the general settings, as a last resort
        if x_sym:
            p = _solve(g0, gd, c, cinv, actuation, base_integrator, None if auto_steps else base_steps, auto_steps,
                       seg_wanted, mesh, tol, max_iter, cfg, budget, x_sym_mode=False)
            p.solve_time_s = time.perf_counter() - t_start
            return p
        if _x_symmetric(D, c, actuation):
            msg += ('; the goal is symmetric about body x (its residual floor is the discretisation error: '
                    "use 'rkmk4' and the default step count, or more steps)")
        raise PlanningError(msg)

    if steps is None:
        steps = cfg['steps']
        base_steps = steps
    per_seg = 4
    # Goals symmetric about body x: RKMK4 lets the roll costate mu_p (the Noether momentum of that
    # symmetry, exactly constant along the true extremals) drift by O(h^4), so the discrete system
    # has no exact solution (residual floor ~ the drift).  The Lie-Poisson splitting 'split4'
    # conserves mu_p to round-off: when the integrator is ours, it is used there.
    # exactly symmetric goals only: near-symmetric ones keep RKMK4 (their families are the general ones')
    split = x_sym and auto_integrator and split_applies(cinv) and _x_symmetric(D, c, actuation, eps=1e-9)
    if split and auto_steps and split_K is None:
        # which family of symmetric extremals the starts reach depends on the segmentation (10 m +
        # 30 deg roll: 122.14 on 32 segments, 124.85 on 64; + 90 deg roll: 174.82 on 32, 164.59 on 64):
        # with the roll floor gone both converge quickly, so solve on both and keep the cheaper
        best, err = None, None
        for kk in (seg_wanted, 2 * seg_wanted):
            try:
                pk = _solve(g0, gd, c, cinv, actuation, integrator, None, True, seg_wanted, mesh, tol_given,
                            max_iter, cfg, budget, x_sym_mode=x_sym_mode, auto_integrator=True, split_K=kk)
            except SolveInterrupted:
                if best is None:
                    raise
                break
            except PlanningError as e:
                err = e
                continue
            if best is None or pk.cost < best.cost:
                best = pk
        if best is None:
            return no_plan(str(err))
        best.solve_time_s = time.perf_counter() - t_start
        return best
    if split:
        integrator = 'split4'
        per_seg = 8 if auto_steps else per_seg       # its error constant is ~10x RKMK4's: 8 steps/segment
        if split_K is not None:
            seg0 = max(seg0, split_K)
    elif auto_steps and x_sym:
        # with a run along x the floor is larger (roll 30 deg, 10 m: 3.8e-8, 1.2e-9 at 8, 16 steps)
        per_seg = 8 if np.linalg.norm(D[:3, 3]) < 0.05 else 32
    levels = sorted({min(_MAX_SEGMENTS, f * seg0) for f in (1, 2, 4)})[:max_attempts]
    # stages: the basic starts; for a large chord roll, the loop-then-run starts on the same segments
    # (only when the basic ones failed: in 60 random goals they never beat them, and adding them to the
    # first batch tripled the median time); then more segments with every start variant.
    # Underactuated, not symmetric about x: on each finer segmentation the basic starts alone first, the
    # other variants only when none of them converges (the 22 fallbacks among 120 random-weight goals,
    # benchmarks/plan_sweep.py --weights 120: the same optima, to 4e-14, one 4.8 % cheaper; a basic start
    # reached the cheapest family in 20 of the 19-start batches, and ran ~6x cheaper alone)
    basic_first = actuation != 'full' and not x_sym and not split
    stages = [(levels[0], 'basic')] + ([(levels[0], 'roll')] if roll_first else [])
    if basic_first and len(levels) > 1 and np.linalg.norm(se3.so3_log(D[:3, :3])) >= _FINER_ANGLE:
        stages.append((levels[1], 'basic-finer'))
    for k in levels[1:]:
        stages += [(k, 'basic-more'), (k, 'extra')] if basic_first else [(k, 'extra')]
    found, failed_first = None, set()    # the cheapest converged stage; the basic starts that failed first
    try:
        for stage_i, (want, stage) in enumerate(stages):
            if stage == 'basic-finer' and found is None:
                continue
            if found is not None and stage != 'basic-finer':
                continue
            attempt = levels.index(want)
            if auto_steps:
                K = want
                steps = max(base_steps, per_seg * K)
                steps = -(-steps // K) * K
            else:
                K = _choose_segments(steps, want)
            if stage in ('extra', 'basic-more', 'basic-finer') and K == prev_K:
                continue
            budget.check()
            if stage != 'basic-more':        # its 'extra' stage follows on the same segments
                prev_K = K
            n = steps // K
            s_j = joint_times(K, lam, graded=(mesh == 'graded'))
            names, m0, G0 = initial_guesses(D, c, actuation, s_j, extra=stage == 'extra' or split, loop_first=x_sym,
                                            roll_first=stage == 'roll')
            if stage == 'basic-finer':
                pick = [i for i, nm in enumerate(names) if nm in failed_first]
                if not pick:
                    continue
                names, m0, G0 = [names[i] for i in pick], m0[pick], G0[pick]
            if stage == 'roll' or (stage == 'extra' and basic_first):
                if stage == 'roll':
                    pick = [i for i, nm in enumerate(names) if 'loop-roll' in nm]
                else:                   # the basic starts have just failed on these segments
                    tried = set(initial_guesses(D, c, actuation, s_j)[0])
                    pick = [i for i, nm in enumerate(names) if nm not in tried]
                if not pick:            # no run to roll before (an in-place goal): nothing new to try
                    continue
                names, m0, G0 = [names[i] for i in pick], m0[pick], G0[pick]
            budget.check()
            # coarse first pass (cheap), but never fewer than 32 steps over the horizon; x-symmetric
            # goals: the coarse steps' residual floor (~1e-6) is above the usual coarse tolerance
            n_coarse = n if exact_start else min(
                n, max(int(cfg['coarse_steps_per_segment']) * (4 if x_sym and not split else 1), -(-32 // K)))
            if stage == 'basic-finer':
                n_coarse = min(n, max(1, -(-32 // K)))      # a family search: one step a segment finds them
            tol_c = tol if n_coarse == n else (1e-6 if x_sym and not split else 1e-7)
            res = None
            if exact_start and stage_i == 0:
                # the closed-form optimum of the continuous problem: a chord refinement with the Jacobian
                # of a quarter of the steps reaches the discrete optimum in 2-3 residual evaluations
                res = refine_chord(m0, G0, cinv, n, integrator, s_j, jac_steps=max(1, n // 4), tol=tol)
                if not res.converged.all():
                    res = None
            if res is None:
                # the finer check looks for another family, not for any plan: a start that stalls there
                # or needs more than _FINER_ITER iterations is dropped (the three goals it made cheaper
                # converged in 16-25; without the cuts u_turn's failing starts took 4-5x the plan's time)
                finer = stage == 'basic-finer'
                res = solve_multiple(m0, G0, cinv, n_coarse, integrator, s_j, tol=tol_c,
                                     max_iter=_FINER_ITER if finer else max_iter * (1 + attempt),
                                     stall=_FINER_STALL if finer else stall,
                                     damping=_FALLBACK_DAMPING if attempt and not finer else None, **solve_kw)
            if actuation == 'full' and not isotropic(c):
                hom = _weight_homotopy(D, c, s_j, n_coarse, integrator, tol_c, max_iter, solve_kw)
                if hom is not None:
                    names = names + ['full-weight-homotopy']
                    res = _concat(res, hom)
            iters = res.iterations.copy()
            ok = np.flatnonzero(res.converged)
            if stage_i == 0:
                failed_first = {names[i] for i in np.flatnonzero(~res.converged & (res.residual_norm >= _FINER_FROM))}
            if ok.size == 0:
                finite = np.where(np.isfinite(res.residual_norm), res.residual_norm, np.inf)
                best_nrm = min(best_nrm, float(np.min(finite)))
                budget.best_residual = min(budget.best_residual, best_nrm)
                continue
            keep = ok[_distinct(res.m[ok], res.cost[ok])]
            if stage == 'basic-finer':
                # only a family cheaper than the plan in hand is worth refining (the coarse costs are within
                # ~1e-6 of the refined ones)
                keep = keep[res.cost[keep] < float(np.min(found['cost_f'][found['okf']])) * (1.0 - 1e-5)]
                if keep.size == 0:
                    continue
            n_coarse_optima = len(keep)
            if n_coarse != n:
                # only the coarse optima that can still be the cheapest after refinement
                band = res.cost[keep] <= np.min(res.cost[keep]) * (1.0 + _REFINE_BAND) + 1e-12
                skipped = keep[~band]
                keep = keep[band]
                # chord iterations with the coarse Jacobian first (one residual evaluation each), then
                # Levenberg-Marquardt at full resolution for any optimum that the chord did not finish
                ref = refine_chord(res.m[keep], res.joints[keep], cinv, n, integrator, s_j, jac_steps=n_coarse, tol=tol)
                redo = np.flatnonzero(~ref.converged)
                if redo.size:
                    lm = solve_multiple(ref.m[redo], ref.joints[redo], cinv, n, integrator, s_j, tol=tol,
                                        max_iter=max_iter, **solve_kw)
                    for f in ('m', 'joints', 'residual_norm', 'cost', 'converged'):
                        getattr(ref, f)[redo] = getattr(lm, f)
                    ref.iterations[redo] += lm.iterations
                m_f, G_f, nrm_f, cost_f, conv_f = ref.m, ref.joints, ref.residual_norm, ref.cost, ref.converged
                it_f = iters[keep] + ref.iterations
            else:
                skipped = keep[:0]
                m_f, G_f, nrm_f, cost_f, conv_f = res.m[keep], res.joints[keep], res.residual_norm[keep], \
                    res.cost[keep], res.converged[keep]
                it_f = iters[keep]
            okf = np.flatnonzero(conv_f)
            if okf.size == 0 and n_coarse != n and not x_sym:
                # the coarse optima did not survive refinement: solve at full resolution from the starts
                ref = solve_multiple(m0, G0, cinv, n, integrator, s_j, tol=tol, max_iter=max_iter, **solve_kw)
                keep = np.arange(len(names))
                skipped = keep[:0]
                m_f, G_f, nrm_f, cost_f, conv_f = ref.m, ref.joints, ref.residual_norm, ref.cost, ref.converged
                it_f = iters + ref.iterations
                okf = np.flatnonzero(conv_f)
            if okf.size:
                if found is None or np.min(cost_f[okf]) < found['cost_f'][found['okf']].min():
                    found = dict(zip(_FOUND, (m_f, G_f, nrm_f, cost_f, conv_f, keep, names, skipped, res, s_j, n, K,
                                          steps, it_f, okf, n_coarse, n_coarse_optima, ok)))
                continue
            refined_fail = (steps, float(np.nanmin(nrm_f)))
            budget.best_residual = min(budget.best_residual, refined_fail[1])
            if not x_sym and stage != 'basic-more':
                break
    except SolveInterrupted:
        if found is None:        # the deadline during the finer check keeps the plan in hand
            raise
    if found is not None:             # the cheapest stage's results
        (m_f, G_f, nrm_f, cost_f, conv_f, keep, names, skipped, res, s_j, n, K, steps, it_f, okf, n_coarse,
         n_coarse_optima, ok) = (found[k] for k in _FOUND)
    if ok.size == 0:
        return no_plan(f'no start converged for {_goal_text(gd)}: best residual {best_nrm:.3e} > tol {tol:.1e}')
    if okf.size == 0:
        return no_plan(
            f'no start converged for goal xyz={np.round(gd[:3, 3], 6).tolist()} after refinement '
            f'to {refined_fail[0]} steps: best residual {refined_fail[1]:.3e} > tol {tol:.1e}')
    distinct = _distinct(m_f[okf], cost_f[okf])
    i = int(okf[np.argmin(cost_f[okf])])
    candidates = [{'start': names[int(keep[j])], 'cost': float(cost_f[j]), 'converged': bool(conv_f[j])}
                  for j in range(len(keep))]
    candidates += [{'start': names[int(j)], 'cost': float(res.cost[j]), 'converged': True, 'refined': False}
                   for j in skipped]
    extremal = _assemble(g0, m_f[i], G_f[i], cinv, s_j, n, integrator)
    g_end = extremal.g[-1]
    endpoint = float(np.linalg.norm(se3.log(se3.inverse(gd) @ g_end)))
    diag = extremal.diagnostics()
    return Plan(converged=True, cost=float(cost_f[i]), residual_norm=float(nrm_f[i]), endpoint_error=endpoint,
                euler_error=euler_error(g_end, gd), costate0=m_f[i].copy(), iterations=int(it_f[i]),
                local_optima_seen=max(len(distinct), n_coarse_optima if n_coarse != n else 0),
                solve_time_s=time.perf_counter() - t_start, extremal=extremal,
                trajectory=None, g0=g0, gd=gd, weights=c, actuation=actuation, integrator=integrator,
                steps=steps, segments=K, start=names[int(keep[i])], energy_drift=diag['energy_drift'],
                casimir_drift=diag['casimir_drift'], momentum_drift=diag['momentum_drift'],
                candidates=candidates)


def _plan_from(g0, gd, c, cinv, actuation, sol: Solution, t_start, candidates, local_optima) -> Plan:
    """A :class:`Plan` of the refined extremal ``sol`` (its nodes, end error and conservation)."""
    extremal = _assemble(g0, sol.m, sol.joints, cinv, sol.s_j, sol.n, sol.integrator)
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


# goals within this distance (symmetry.symmetric_part's eps) of one symmetric about body x are solved
# from the symmetric goal's extremals (orbit_seeds); beyond it the general starts do well (measured:
# pitch 5 deg off converges from either in 5-10 iterations)
_NEAR_SYMMETRIC = 0.02
# |roll| below which a goal along x is a straight run, not an orbit (the general starts solve it)
_MIN_ROLL = 1e-3
_SYM_STEPS_PER_SEGMENT = 8       # 'split4': its error constant is ~10x RKMK4's
# another mesh's family replaces the one in hand only when its coarse cost is below by this fraction (the
# same family on two meshes differs by the discretisation, ~1e-5; the families found there by 0.3-3 %)
_OTHER_MESH_GAIN = 1e-4


def _solve_about_x(g0, gd, D, c, cinv, actuation, integrator, steps, seg_wanted, mesh, auto_mesh, tol, max_iter, cfg,
                   budget):
    """Goals symmetric or nearly symmetric about body x (:mod:`symmetric`): ``None`` when ``D`` is not
    one, or when no extremal converged (the general path then runs).  ``integrator``, ``steps``: the
    caller's (``None``: ours).  An exactly symmetric goal needs ``'split4'`` (with RKMK4 or the paper's
    scheme it has no discrete solution: the general path says so); a nearly symmetric one is solved
    with the caller's integrator from the ``'split4'`` extremals of the symmetric goal."""
    D0, delta, eps = symmetric_part(D)
    phi = abs(float(se3.so3_log(D0[:3, :3])[0]))
    exact = eps <= 1e-10
    if eps > _NEAR_SYMMETRIC or phi < _MIN_ROLL:
        return None
    L = abs(float(D0[0, 3]))
    tol = tol * max(1.0, L / 100.0)
    lam = stiffness(D0, c, actuation)
    # a segment per unit of the saddle rate (twice the general path's): the loops and rolls along long
    # runs need them (60 m + 45 deg roll: 4082 on 48 segments, 3786.03 on 60 and 64, 3942.6 on 32)
    K = max(seg_wanted, int(min(_MAX_SEGMENTS // 2, math.ceil(lam))))
    if steps is not None:
        K = _choose_segments(steps, K)
    # the symmetric families turn in the middle of the run (roll during it, two half-turns) or in
    # loops: the uniform mesh resolves them better than the graded one (measured, 20 m + 179 deg roll:
    # cost error 8e-7 against 1.2e-5 at 256 steps; 40 m + 90 deg: the graded mesh ends 0.5 % higher)
    graded = (mesh == 'graded') if not auto_mesh else lam > 2 * K
    n = max(_SYM_STEPS_PER_SEGMENT, -(-int(cfg['steps']) // K)) if steps is None else steps // K
    # the symmetric goal's extremals with 'split4' (at >= 8 steps a segment: its error constant is ~10x
    # RKMK4's), the actual goal's with the integrator asked for (ours: 'split4', c_q = c_r)
    n_sym = n if integrator in (None, 'split4') else max(n, _SYM_STEPS_PER_SEGMENT)
    integ = 'split4' if integrator is None else integrator
    kw = {'deadline': budget.deadline, 'cancel': budget.cancel}
    sols = solve_symmetric(D0, c, cinv, K, n_sym, graded, tol, **kw)
    if steps is None:
        # which family the starts reach depends on the mesh (issue 18: 10 m + 45 deg roll, 137.33 on the
        # uniform 32 segments, 133.22 on graded ones; 40 m + 90 deg 1879.29 on 40 uniform, 1834.28 on 64
        # graded; 60 m + 45 deg 3859.18 on 60, 3846.17 on 64 graded), so when the step count is ours a
        # second coarse pass runs, on the other grading (the goal's own segmentation, when the mesh is ours)
        # or, for the long runs given more segments, on twice the general segments, graded; only a clearly
        # cheaper family is refined there (one extra pass: a second doubled the median time, for no goal)
        if K > seg_wanted or not auto_mesh:
            meshes = [(min(_MAX_SEGMENTS, 2 * seg_wanted if 2 * seg_wanted > K else 2 * K), graded or auto_mesh)]
        else:
            meshes = [(K, not graded)]
        for Km, gm in meshes:
            nm = max(_SYM_STEPS_PER_SEGMENT, -(-int(cfg['steps']) // Km))
            try:
                more = solve_symmetric(D0, c, cinv, Km, nm, gm, tol, below=sols[0].cost * (1.0 - _OTHER_MESH_GAIN)
                                       if sols else None, **kw)
            except SolveInterrupted:
                if not sols:
                    raise
                break                  # the deadline: the extremals in hand
            if more and (not sols or more[0].cost < sols[0].cost):
                sols = more
    if not sols:
        return None
    n = sols[0].n if steps is None else n
    candidates = [{'start': x.name, 'cost': x.cost, 'converged': True} for x in sols]
    if exact and integ == 'split4':
        return _plan_from(g0, gd, c, cinv, actuation, sols[0], budget.t_start, candidates, len(sols))
    if exact:
        # RKMK4 or the paper's scheme asked for: their roll-costate drift leaves the discrete system
        # of a symmetric goal without an exact solution unless it is below the tolerance; Newton from
        # the 'split4' extremals, and if that does not converge the general path (which says why)
        ms_ = np.array([x.m for x in sols])
        res = solve_multiple(ms_, np.array([x.joints for x in sols]), cinv, n, integ, sols[0].s_j, tol=tol,
                             max_iter=max_iter, patience=None, stall=10, **kw)
        ok = np.flatnonzero(res.converged)
        if ok.size == 0:
            return None             # the general path (it may find a family whose drift is below tol)
        i = int(ok[np.argmin(res.cost[ok])])
        sol = Solution(sols[i].name, res.m[i], res.joints[i], float(res.cost[i]), float(res.residual_norm[i]), True,
                       sols[i].s_j, n, integ, int(res.iterations[i]) + sols[i].iterations)
        return _plan_from(g0, gd, c, cinv, actuation, sol, budget.t_start, candidates, len(sols))
    # nearly symmetric: the symmetric extremals rotated about x to the stationary points of the
    # first-order cost change, then Newton on the actual goal
    names, ms, Gs = [], [], []
    for x in sols[:2]:
        nm, m, G = orbit_seeds(x, D0, D)
        names += nm
        ms.append(m)
        Gs.append(G)
    s_j = sols[0].s_j
    res = solve_multiple(np.concatenate(ms), np.concatenate(Gs), cinv, n, integ, s_j, tol=tol, max_iter=max_iter,
                         patience=None, stall=10, **kw)
    if not res.converged.any():
        # extremals with an internal turn (soft directions) stall: Newton on the valley, from the seed
        # with the lower predicted cost that is closest to converging
        for i in sorted(range(len(names)), key=lambda i: (i % 2, res.residual_norm[i]))[:2]:
            if res.residual_norm[i] > 1e-3:
                continue
            v = refine_valley(res.m[i], res.joints[i], cinv, n, integ, s_j, tol=tol, max_iter=30, **kw)
            res.m[i], res.joints[i], res.cost[i] = v.m[0], v.joints[0], v.cost[0]
            res.residual_norm[i], res.converged[i] = v.residual_norm[0], v.converged[0]
            res.iterations[i] += v.iterations[0]
            if v.converged[0]:
                break
    out = [Solution(names[i], res.m[i], res.joints[i], float(res.cost[i]), float(res.residual_norm[i]), True, s_j, n,
                    integ, int(res.iterations[i])) for i in np.flatnonzero(res.converged)]
    candidates = [{'start': names[i], 'cost': float(res.cost[i]), 'converged': bool(res.converged[i])}
                  for i in range(len(names))]
    # and the general starts (another family may be cheaper once the symmetry is broken), one attempt
    try:
        gen = _solve(g0, gd, c, cinv, actuation, integ, steps, steps is None, seg_wanted, mesh, tol, max_iter, cfg,
                     budget, x_sym_mode=False, max_attempts=1, stall=10)
        out.append(Solution(gen.start, gen.costate0, None, gen.cost, gen.residual_norm, True, None, 0, integ,
                            gen.iterations))
        candidates += gen.candidates
    except SolveInterrupted:
        if not out:
            raise
        gen = None
    except PlanningError:
        gen = None
    if not out:
        return None
    best = min(out, key=lambda x: x.cost)
    if best.joints is None:
        gen.candidates = candidates
        gen.local_optima_seen = len(out)
        gen.solve_time_s = time.perf_counter() - budget.t_start
        return gen
    return _plan_from(g0, gd, c, cinv, actuation, best, budget.t_start, candidates, len(out))


def _rodrigues(w: np.ndarray) -> np.ndarray:
    """``exp(w^)`` (3, 3), plainly (a chord step's Jacobian needs no round-off polish)."""
    th2 = float(w @ w)
    W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th2 < 1e-8:
        A, B = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        A, B = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    return np.eye(3) + A * W + B * (W @ W)


def _so3_jr_inv(w: np.ndarray) -> np.ndarray:
    """Inverse right Jacobian of SO(3)'s exponential: ``exp(w + Jr^-1(w) d) = exp(w) exp(d)`` to first order."""
    th2 = float(w @ w)
    W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th2 < 1e-8:
        k = 1.0 / 12.0 + th2 / 720.0
    else:
        th = math.sqrt(th2)
        k = 1.0 / th2 - (1.0 + math.cos(th)) / (2.0 * th * math.sin(th))
    return np.eye(3) + 0.5 * W + k * (W @ W)


def _endpoint(m, cinv, steps, integrator):
    """``g(1)`` (4, 4) and the cost of the discrete extremal from ``g = I`` with costate ``m``, one segment."""
    if kernels.AVAILABLE and kernels.ready():
        R, p, mu = np.empty((3, 3)), np.empty(3), np.empty(6)
        J = flow(np.ascontiguousarray(m, dtype=float), cinv, 1.0 / steps, steps,
                         INTEGRATOR_IDS[integrator], R, p, mu)
    else:
        Rb, pb, _, Jb = propagate(np.asarray(m, dtype=float)[None], cinv, steps, integrator)
        R, p, J = Rb[0], pb[0], Jb[0]
    g = np.eye(4)
    g[:3, :3], g[:3, 3] = R, p
    return g, float(J)


def _solve_isotropic(g0, gd, D, c, cinv, actuation, integrator, steps, tol, t_start, max_iter=8) -> Plan | None:
    """Fully actuated with isotropic weights ``(a, a, a, b, b, b)``: the product-metric optimum in
    closed form, refined on the discrete extremal by single shooting with the continuous Jacobian.

    The continuous extremal from ``m = (m_v, m_w)`` ends at ``(exp(m_w / b), m_v / a)`` (``mu_w`` is
    constant and the world velocity ``R mu_v / a`` too, MATH.md), so the end residual's Jacobian is
    ``diag(R1^T / a, Jr(m_w / b) / b)``, within the scheme's O(h^4) of the discrete one: each chord step
    gains ~8 digits, and the closed-form start (residual ~1e-8, the discretisation error) converges in
    1-2 steps of one segment flow each.  (It was 4 segments and a chord iteration with a 4x coarser
    Jacobian: 0.7-1.3 ms a plan, measured, against ~0.3 ms.)  ``None`` if it does not converge."""
    a, b = float(c[0]), float(c[3])
    w = se3.so3_log(D[:3, :3])
    m = np.concatenate([a * D[:3, 3], b * w])
    Dinv = se3.inverse(D)
    its = 0
    for _ in range(max_iter + 1):
        g1, J = _endpoint(m, cinv, steps, integrator)
        r = se3.log(Dinv @ g1)
        nrm = float(math.sqrt(float(r @ r)))
        if not math.isfinite(nrm):
            return None
        if nrm <= tol:
            break
        if its == max_iter:
            return None
        its += 1
        wm = m[3:] / b
        m = m - np.concatenate([a * (_rodrigues(wm) @ r[:3]), b * (_so3_jr_inv(wm) @ r[3:])])
    sol = Solution('full', m, np.stack([np.eye(4), D]), J, nrm, True, np.array([0.0, 1.0]), steps, integrator, its)
    return _plan_from(g0, gd, c, cinv, actuation, sol, t_start,
                      [{'start': 'full', 'cost': J, 'converged': True}], 1)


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


def _warm_solve(g0, gd, c, cinv, actuation, integrator, steps, seg_wanted, mesh, tol, max_iter, cfg, budget, prev):
    """Replanning from a moving vehicle: solve from the previous plan's remaining extremal only (it
    keeps its family; no other start is tried).  ``None`` when that does not converge."""
    if not hasattr(prev, 'extremal') or getattr(prev, 'actuation', actuation) != actuation:
        return None
    D = se3.inverse(g0) @ gd
    lam = stiffness(D, c, actuation)
    if steps is None:           # the planner's own segmentation (as the first attempt of _solve)
        K = max(seg_wanted, int(min(_MAX_SEGMENTS // 2, math.ceil(lam / 2.0))))
        steps = -(-max(cfg['steps'], 4 * K) // K) * K
    else:
        K = _choose_segments(steps, seg_wanted)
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
    extremal = _assemble(g0, r.m[0], r.joints[0], cinv, s_j, n, integrator)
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


_ENERGY_CACHE: dict = {}


def _energy_weights_of(M, actuation: str) -> np.ndarray:
    """:func:`extremals.energy_weights`, cached per mass matrix (the barrier solve takes ~50 ms)."""
    M = np.asarray(M, dtype=float)
    key = (M.tobytes(), actuation)
    if key not in _ENERGY_CACHE:
        if len(_ENERGY_CACHE) > 16:
            _ENERGY_CACHE.clear()
        _ENERGY_CACHE[key] = energy_weights(M, actuation)
    return _ENERGY_CACHE[key].copy()


def _check_max_time(max_time) -> float | None:
    if max_time is None:
        return None
    try:
        t = float(max_time)
    except (TypeError, ValueError):
        raise PlanInputError(f'max_time: not a number: {max_time!r}') from None
    if not (t > 0.0 and math.isfinite(t)):
        raise PlanInputError(f'max_time: must be a positive number of seconds, got {max_time!r}')
    return t


def plan(g0=None, gd=None, weights=(1.0,) * 6, actuation: str = 'underactuated', steps=None,
         integrator: str | None = None, time_law: str | None = 'default', model=None, limits=None,
         margin=None, segments=None, mesh=None, tol=None, max_iter=None, max_time='default',
         cancel=None, warm_start=None, stage=None, terminal_pitch=None, dynamic_options=None,
         steady_disturbance=None) -> Plan:
    """Energy-optimal manoeuvre from ``g0`` to ``gd`` (paper (8), (9), Steps 1-4).

    Parameters
    ----------
    g0, gd : (4, 4) poses (NED, body-to-world).  ``g0=None`` is the identity.
    weights : (6,) positive cost weights ``c`` of paper (9), order ``u v w p q r``, or ``'energy'``:
        the kinetic-energy weights of paper (10)-(11) (:func:`extremals.energy_weights` of the
        model's ``M``).
    actuation : ``'underactuated'`` (surge, pitch, yaw) or ``'full'``.
    steps : total integrator steps N over ``s in [0, 1]`` (default from ``config/planner.yaml``).
    integrator : ``'paper'`` (the paper's scheme, order 1), ``'rkmk4'`` (order 4) or ``'split4'`` (order 4,
        underactuated with ``c_q = c_r`` only; conserves the roll costate, used by default for goals
        symmetric about body x).
    time_law : ``'uniform'`` (paper (14)), ``'rest-to-rest'``, or ``None`` for no time law.
    model, limits : ``auv_sim.remus100.Remus100`` and ``auv_sim.actuators.ActuatorLimits``
        (defaults: the vehicle file and ``ActuatorLimits.for_mode(actuation)``, built once per process).
    margin : fraction (0, 1] of the limits the time law may use (default 1.0).
    segments : multiple-shooting segments (the divisor of ``steps`` closest to it is used).
    mesh : ``'graded'`` (joints clustered at the ends, where the boundary layers are) or
        ``'uniform'`` (h = 1/N, the paper's grid).
    tol : convergence tolerance on the residual 2-norm (beyond 100 m: ``tol x |dr| / 100 m``, the
        round-off floor of far goals).
    max_time : seconds (``'default'``: ``config/planner.yaml``, 30 s; ``None``: no limit).  The
        solver checks it once per iteration and stops with :class:`PlanningTimeout`.
    cancel : a callable returning True (or a ``threading.Event``) to stop early, checked as
        ``max_time`` is (:class:`PlanningTimeout`): for a caller that plans off its main thread.
    warm_start : a previous :class:`Plan` to the same goal (replanning from a moving vehicle): the
        rest of its extremal, from the node nearest to ``g0``, is the only start tried first; when it
        converges that plan is returned (``start = 'warm-start'``: same family, other families not
        searched), else the usual starts run.
    stage : ``'dynamic'`` (default, ``config/planner.yaml``): the underactuated vehicle's plan is then the
        second stage's (:mod:`dynamic`), a trajectory of the vehicle's own dynamics from rest at ``g0`` to
        the goal position and heading, with the kinematic plan (the paper's, kept in
        ``kinematic_trajectory``) as its first guess and horizon; ``'kinematic'``: the paper's plan alone.
        A fully actuated vehicle flies its kinematic plan as it is (every axis is actuated): stage
        ``'kinematic'`` for it either way.  Needs a time law.
    terminal_pitch : the pitch to arrive with [rad], None (free: the pitch that costs least) or ``'hold'``: the
        pitch of the station keeper's steady state for ``steady_disturbance`` (``auv_sim.steady_state.best_hold``,
        nose down: the hover's tilt, or the circle's in calm water), within what the plan's share of the pitch
        moment holds at rest (the keeper takes over a vehicle already tilted toward its hold).
    dynamic_options : over :data:`dynamic.DEFAULTS` (mesh width, solver, ...).
    steady_disturbance : the steady part ``d0`` of the disturbance ``d`` of paper (6) that the dynamic stage
        plans with: 6 numbers, body frame ``(X, Y, Z, K, M, N)`` [N, N m] (e.g. the 1, 1, 5 N of the paper's
        constant disturbances), or None (calm water).  The kinematic stage does not use it.

    Returns a :class:`Plan` whose ``answer`` is ``'planned'`` (the goal as given) or ``'adjusted'`` (the
    nearest goal the vehicle can hold: ``changes`` says what, e.g. a goal roll an X/M/N vehicle cannot
    hold); raises :class:`PlanInputError` on bad input, :class:`PlanningError` when no start converges
    (:class:`PlanningTimeout` at the deadline), :class:`TimeLawInfeasible` (with the converged plan in
    ``.plan``) when no finite ``T_f`` exists and :class:`PlanRefused` when no dynamically feasible plan
    was found (the reason in the message).
    """
    kernels.ready(wait=_KERNEL_WAIT_S)         # once per process: load (or start compiling) the kernels
    t_start = time.perf_counter()
    cfg = load_defaults()
    auto_steps = steps is None
    steps = cfg['steps'] if steps is None else steps
    auto_integrator = integrator is None
    integrator = cfg['integrator'] if integrator is None else integrator
    time_law = cfg['time_law'] if time_law == 'default' else time_law
    margin = cfg['margin'] if margin is None else margin
    segments_given = segments
    segments = cfg['segments'] if segments is None else segments
    auto_mesh = mesh is None
    mesh = cfg['mesh'] if mesh is None else mesh
    tol = float(cfg['tol'] if tol is None else tol)
    max_iter = int(cfg['max_iter'] if max_iter is None else max_iter)
    max_time = _check_max_time(cfg['max_time'] if isinstance(max_time, str) and max_time == 'default' else max_time)
    stage = cfg['stage'] if stage is None else stage
    if stage not in STAGES:
        raise PlanInputError(f'stage: unknown name {stage!r} (expected one of {list(STAGES)})')
    if terminal_pitch is not None and not (
            (isinstance(terminal_pitch, str) and terminal_pitch == 'hold')
            or (isinstance(terminal_pitch, (int, float)) and not isinstance(terminal_pitch, bool)
                and math.isfinite(terminal_pitch) and abs(terminal_pitch) < math.pi / 2)):
        raise PlanInputError(f"terminal_pitch: must be None, 'hold' or a number of radians in (-pi/2, pi/2), "
                             f'got {terminal_pitch!r}')

    steady_disturbance = check_steady_disturbance(steady_disturbance)
    g0 = np.eye(4) if g0 is None else _check_pose('g0', g0)
    if gd is None:
        raise PlanInputError('gd: the goal pose is required')
    gd = _check_pose('gd', gd)
    weights_mode = 'given'
    try:
        mask = actuated_mask(actuation)
        if isinstance(weights, str):
            if weights != 'energy':
                raise ExtremalInputError(f"weights: expected 6 numbers or 'energy', got {weights!r}")
            weights_mode = 'energy'
            weights = _energy_weights_of((default_model() if model is None else model).M, actuation)
        c = check_weights(weights)
        integrator, steps = check_integrator(integrator, steps)
        if time_law is not None:
            time_law, margin = check_time_law(time_law, margin)
    except (ExtremalInputError, IntegratorInputError, TimeLawError) as e:
        raise PlanInputError(str(e)) from None
    if mesh not in ('graded', 'uniform'):
        raise PlanInputError(f"mesh: unknown name {mesh!r} (expected 'graded' or 'uniform')")
    try:
        seg_wanted = int(segments)
        if seg_wanted < 1 or seg_wanted != float(segments) or seg_wanted > _MAX_SEGMENTS:
            raise ValueError
    except (TypeError, ValueError, OverflowError):
        raise PlanInputError(f'segments: must be an integer in [1, {_MAX_SEGMENTS}], got {segments!r}') from None
    if not (np.isfinite(tol) and tol > 0.0):
        raise PlanInputError(f'tol: must be a positive number, got {tol!r}')

    if segments_given is None and actuation == 'full' and isotropic(c):
        # the closed-form start is already the continuous optimum and nothing is stiff: 4 segments
        # (fewer joints to solve for; the chord refinement needs one 4-step Jacobian)
        seg_wanted = _ISOTROPIC_SEGMENTS
    cinv = np.where(mask, 1.0 / c, 0.0)
    if integrator == 'split4' and not split_applies(cinv):
        raise PlanInputError("integrator: 'split4' needs the underactuated vehicle with c_q = c_r, "
                             f'got actuation={actuation!r}, weights={c.tolist()}')
    rest = float(np.linalg.norm(se3.log(se3.inverse(g0) @ gd)))
    budget = _Budget(t_start, max_time, cancel)
    result = None
    if rest <= _AT_GOAL:
        result = _trivial_plan(g0, gd, c, cinv, actuation, integrator, steps, rest, t_start)
    elif segments_given is None and actuation == 'full' and isotropic(c) and warm_start is None:
        result = _solve_isotropic(g0, gd, se3.inverse(g0) @ gd, c, cinv, actuation, integrator, steps,
                                  tol * max(1.0, float(np.linalg.norm(gd[:3, 3] - g0[:3, 3])) / 100.0), t_start)
    if result is None:
        try:
            result = _solve(g0, gd, c, cinv, actuation, integrator, None if auto_steps else steps, auto_steps,
                            seg_wanted, mesh, tol, max_iter, cfg, budget, auto_integrator=auto_integrator,
                            warm_start=warm_start, auto_mesh=auto_mesh)
        except SolveInterrupted as e:
            elapsed = time.perf_counter() - t_start
            best = min(budget.best_residual, e.best_residual)
            why = ('cancelled' if budget.cancel is not None and bool(budget.cancel())
                   and not (budget.deadline is not None and time.perf_counter() > budget.deadline)
                   else f'no plan within max_time={max_time:g} s')
            tol_eff = tol * max(1.0, float(np.linalg.norm(gd[:3, 3] - g0[:3, 3])) / 100.0)
            raise PlanningTimeout(f'{why} for {_goal_text(gd)}: stopped after {elapsed:.2f} s '
                                  f'(best residual {best:.3e}, tol {tol_eff:.1e})', elapsed, best) from None
    result.weights_mode = weights_mode
    trajectory, reason = _time_law(result.extremal, actuation, time_law, model, limits, margin)
    result.trajectory = trajectory
    result.time_law_error = reason
    if time_law is not None and trajectory is None:
        raise TimeLawInfeasible(f'no time law for the converged plan: {reason}', result)
    if (stage == 'dynamic' and actuation == 'underactuated' and result.converged and trajectory is not None
            and trajectory.T_f > 0.0):
        _dynamic_stage(result, g0, gd, model, limits, margin, terminal_pitch, dynamic_options, budget,
                       steady_disturbance)
    elif actuation == 'underactuated' and trajectory is not None and trajectory.T_f > 0.0:
        # the paper's plan alone: whether X, M, N can fly it is not checked (tau_unactuated_peak says
        # what Y, Z, K it needs)
        result.answer = 'unchecked'
    return result


def hold_arrival_pitch(model, limits, steady_disturbance, bound: float) -> float | None:
    """The pitch [rad] of the station keeper's steady state under ``steady_disturbance`` (None: calm water),
    nose down as the keeper flies it (``auv_sim.steady_state.best_hold``), within ``+-bound`` (a millirad
    inside: at the bound itself the end is a single point of the feasible set); None (free) where the
    analysis does not apply to the vehicle or finds no steady state."""
    from auv_sim.steady_state import best_hold, unsupported_model
    if unsupported_model(model):
        return None
    d0 = np.zeros(6) if steady_disturbance is None else np.asarray(steady_disturbance, dtype=float)
    sol = best_hold(model, limits, d0, nose='down')
    if not sol.feasible:
        return None
    b = max(bound - 1e-3, 0.0)
    return float(min(b, max(-b, sol.pitch)))


def check_steady_disturbance(value, name: str = 'steady_disturbance'):
    """``value`` as a (6,) float array (None stays None); :class:`PlanInputError` naming ``name`` and the
    value when it is not 6 finite numbers of at most ``STEADY_DISTURBANCE_MAX`` [N, N m] each."""
    if value is None:
        return None
    try:
        if isinstance(value, (str, bytes)) or any(isinstance(x, bool) for x in value):
            raise TypeError
        d0 = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise PlanInputError(f'{name}: must be 6 numbers (X, Y, Z, K, M, N) [N, N m], got {value!r}') from None
    if d0.shape != (6,) or not np.all(np.isfinite(d0)) or np.max(np.abs(d0)) > STEADY_DISTURBANCE_MAX:
        raise PlanInputError(f'{name}: must be 6 finite numbers (X, Y, Z, K, M, N) within '
                             f'+-{STEADY_DISTURBANCE_MAX:g} [N, N m], got {np.round(d0, 6).tolist()}')
    return d0


# A sanity bound only (a campaign scales disturbances by up to 1e6 to test divergence; the paper reaches 15 N).
STEADY_DISTURBANCE_MAX = 1e9


def _dynamic_stage(result: Plan, g0, gd, model, limits, margin, terminal_pitch, options, budget,
                   steady_disturbance=None) -> None:
    """Replace the kinematic plan's trajectory by the dynamic stage's (:mod:`dynamic`), in place; the
    answer and its changes from what the goal asks that the vehicle cannot hold."""
    from . import dynamic
    model = default_model() if model is None else model
    limits = default_limits('underactuated') if limits is None else limits
    changes = []
    rpy = se3.rotmat_to_rpy(gd[:3, :3])
    if abs(rpy[0]) > 1e-9:
        changes.append(f'roll: the goal\'s {math.degrees(rpy[0]):.4g} deg is not held (roll is not actuated: the '
                       f'vehicle arrives with the roll its righting moment leaves)')
    # a tenth of the plan's pitch-moment share left to arrive with (at the bound itself the end is a single
    # point of the feasible set, which the NLP does not find)
    share = 0.9 * float(dict(dynamic.DEFAULTS, **(options or {}))['force_share'])
    bound = dynamic.hold_pitch_bound(model, limits, share)
    hold_chosen = isinstance(terminal_pitch, str)
    tilt_change = None                            # the index of the change saying the goal's pitch gave way to it
    if hold_chosen:                               # 'hold': the keeper's tilt, the plan's own choice
        terminal_pitch = hold_arrival_pitch(model, limits, steady_disturbance, bound)
        hold_chosen = terminal_pitch is not None
        if terminal_pitch is not None and abs(rpy[1]) > 1e-9:
            tilt_change = len(changes)
            changes.append(f'pitch: the goal\'s {math.degrees(rpy[1]):.4g} deg is not held at rest (the vehicle '
                           f'arrives with the hold\'s tilt, {math.degrees(terminal_pitch):.4g} deg: terminal_pitch '
                           f'\'hold\')')
    if terminal_pitch is not None and abs(terminal_pitch) > bound:
        changes.append(f'pitch: {math.degrees(terminal_pitch):.4g} deg capped at {math.degrees(bound):.4g} deg, '
                       f'what the plan\'s share of the pitch moment (x {share:g}) holds at rest')
        terminal_pitch = math.copysign(bound, terminal_pitch)
    if terminal_pitch is None and abs(rpy[1]) > 1e-9:
        changes.append(f'pitch: the goal\'s {math.degrees(rpy[1]):.4g} deg is not held at rest (the vehicle arrives '
                       f'with the pitch that costs least; terminal_pitch, auv-plan --terminal-pitch-deg, sets '
                       f'one within +-{math.degrees(bound):.4g} deg)')
    terminal = dynamic.Terminal(pitch=terminal_pitch)
    dyn = None
    fell_back = False                             # the steady disturbance's plan was not made: calm water
    d0_cap = 10.0 * float(np.max(limits.tau_max))
    if steady_disturbance is not None and np.max(np.abs(steady_disturbance)) > d0_cap:
        changes.append(f'steady disturbance: none of {np.round(steady_disturbance, 4).tolist()} N, N m (beyond '
                       f'{d0_cap:g}, ten times the largest actuator limit: no plan answers it); planned for calm water')
        fell_back = True
    elif steady_disturbance is not None and np.any(steady_disturbance != 0.0):
        # Planned for the steady disturbance first, from the first guess with its longer horizons (a strong one
        # can leave no plan that ends at rest, e.g. 2 N of sway with 10 N of heave): then the calm-water plan,
        # which must still fit in the other half of what is left of the deadline.
        now = time.perf_counter()
        d0_deadline = None if budget.deadline is None else now + 0.5 * max(budget.deadline - now, 0.0)
        try:
            dyn = dynamic.solve_dynamic(g0, gd, model, limits, margin, kinematic=result.trajectory, terminal=terminal,
                                        options=dict(options or {}, max_guesses=1), deadline=d0_deadline,
                                        steady_disturbance=steady_disturbance)
        except dynamic.DynamicStageError as e:
            changes.append(f'steady disturbance: none of {np.round(steady_disturbance, 4).tolist()} N, N m (no '
                           f'feasible plan for it: {e.tried}); planned for calm water')
            fell_back = True
    if dyn is None:
        # The calm-water plan; the hold's tilt is the planner's own wish, not the goal's: where no plan arrives
        # with it (or the steady disturbance's plan failed already), the cheapest arrival pitch.
        tries = [terminal]
        if hold_chosen:
            tries = [dynamic.Terminal()] if fell_back else [terminal, dynamic.Terminal()]
        error = None
        for term in tries:
            if error is not None and budget.deadline is not None and time.perf_counter() > budget.deadline:
                break
            try:
                dyn = dynamic.solve_dynamic(g0, gd, model, limits, margin, kinematic=result.trajectory, terminal=term,
                                            options=options, deadline=budget.deadline)
            except dynamic.DynamicStageError as e:
                error = e
                continue
            if term.pitch is None and hold_chosen:
                terminal_pitch = None
                if tilt_change is not None:
                    changes[tilt_change] = (f'pitch: the goal\'s {math.degrees(rpy[1]):.4g} deg is not held at rest '
                                            f'(the vehicle arrives with the pitch that costs least)')
                if fell_back:
                    changes[-1] += ', with the cheapest arrival pitch'
                else:
                    changes.append(f"pitch: not the hold's tilt (no plan arrives with it: {error}); the cheapest")
            break
        if dyn is None:
            result.stage, result.answer = 'dynamic', 'refused'
            raise PlanRefused(str(error), result) from None
    result.kinematic_trajectory = result.trajectory
    result.trajectory = dyn.trajectory
    result.dynamic = dyn
    result.stage = 'dynamic'
    result.terminal_pitch = terminal_pitch
    result.answer = 'adjusted' if changes else 'planned'
    result.changes = changes
