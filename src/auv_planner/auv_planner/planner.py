"""The planner's single entry point, :func:`plan` (paper Steps 1-4), used by the CLI, the batch
runner and the ROS node.

Pipeline:

1. Check the input (poses, weights, names, step count); ``D = g0^-1 gd`` (left invariance).
2. Starts (:mod:`starts`): the fully actuated product-metric optimum, and for the underactuated
   vehicle the forward/backward x short/long-roll boundary-layer paths.
3. Multiple shooting (:mod:`multiple_shooting`) on ``K`` segments, all starts in one batch, first at
   a coarse step count per segment, then the distinct converged optima refined at the requested
   step count; the lowest cost wins and the number of distinct local optima is reported
   (:mod:`kinematic_plan`; a replan from the previous plan: :mod:`warm_start`; fully actuated
   isotropic weights: :mod:`product_metric`).
4. The discrete extremal (:class:`integrators.Extremal`, :mod:`plan_assembly`) and the time law
   (:class:`time_law.Trajectory`) with the vehicle model's inverse dynamics; for the underactuated
   vehicle the dynamic stage on it (:mod:`second_stage`).

The input's defaults and checks: :mod:`plan_inputs`; the answer (:class:`Plan` or an error): :mod:`plan_result`.
"""

from __future__ import annotations

import math
import time

import numpy as np

from auv_msgs_py import se3

from . import kernels
from .extremals import ExtremalInputError, actuated_mask, check_weights
from .integrators import IntegratorInputError, check_integrator, split_applies
from .kinematic_plan import Budget, solve_kinematic
from .multiple_shooting import SolveInterrupted
from .plan_assembly import trivial_plan
from .plan_inputs import (
    DEFAULTS,
    MAX_SEGMENTS,
    STAGES,
    STEADY_DISTURBANCE_MAX,
    check_max_time,
    check_pose,
    check_steady_disturbance,
    default_limits,
    default_model,
    energy_weights_of,
    load_defaults,
)
from .plan_result import Plan, PlanInputError, PlanningError, PlanningTimeout, PlanRefused, TimeLawInfeasible, goal_text
from .product_metric import solve_isotropic
from .second_stage import run_dynamic_stage
from .starts import isotropic
from .time_law import TimeLawError, Trajectory, check_time_law

__all__ = ['plan', 'Plan', 'PlanningError', 'PlanningTimeout', 'TimeLawInfeasible', 'PlanInputError', 'PlanRefused',
           'STAGES', 'check_steady_disturbance', 'STEADY_DISTURBANCE_MAX',
           'load_defaults', 'DEFAULTS', 'default_model', 'default_limits']

# |log(g0^-1 gd)| below which the goal is the start (round-off of g0^-1 gd is ~1e-16)
_AT_GOAL = 1e-12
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
    max_time = check_max_time(cfg['max_time'] if isinstance(max_time, str) and max_time == 'default' else max_time)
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
    g0 = np.eye(4) if g0 is None else check_pose('g0', g0)
    if gd is None:
        raise PlanInputError('gd: the goal pose is required')
    gd = check_pose('gd', gd)
    weights_mode = 'given'
    try:
        mask = actuated_mask(actuation)
        if isinstance(weights, str):
            if weights != 'energy':
                raise ExtremalInputError(f"weights: expected 6 numbers or 'energy', got {weights!r}")
            weights_mode = 'energy'
            weights = energy_weights_of((default_model() if model is None else model).M, actuation)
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
        if seg_wanted < 1 or seg_wanted != float(segments) or seg_wanted > MAX_SEGMENTS:
            raise ValueError
    except (TypeError, ValueError, OverflowError):
        raise PlanInputError(f'segments: must be an integer in [1, {MAX_SEGMENTS}], got {segments!r}') from None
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
    budget = Budget(t_start, max_time, cancel)
    result = None
    if rest <= _AT_GOAL:
        result = trivial_plan(g0, gd, c, cinv, actuation, integrator, steps, rest, t_start)
    elif segments_given is None and actuation == 'full' and isotropic(c) and warm_start is None:
        result = solve_isotropic(g0, gd, se3.inverse(g0) @ gd, c, cinv, actuation, integrator, steps,
                                 tol * max(1.0, float(np.linalg.norm(gd[:3, 3] - g0[:3, 3])) / 100.0), t_start)
    if result is None:
        try:
            result = solve_kinematic(g0, gd, c, cinv, actuation, integrator, None if auto_steps else steps, auto_steps,
                                     seg_wanted, mesh, tol, max_iter, cfg, budget, auto_integrator=auto_integrator,
                                     warm_start=warm_start, auto_mesh=auto_mesh)
        except SolveInterrupted as e:
            elapsed = time.perf_counter() - t_start
            best = min(budget.best_residual, e.best_residual)
            why = ('cancelled' if budget.cancel is not None and bool(budget.cancel())
                   and not (budget.deadline is not None and time.perf_counter() > budget.deadline)
                   else f'no plan within max_time={max_time:g} s')
            tol_eff = tol * max(1.0, float(np.linalg.norm(gd[:3, 3] - g0[:3, 3])) / 100.0)
            raise PlanningTimeout(f'{why} for {goal_text(gd)}: stopped after {elapsed:.2f} s '
                                  f'(best residual {best:.3e}, tol {tol_eff:.1e})', elapsed, best) from None
    result.weights_mode = weights_mode
    trajectory, reason = _time_law(result.extremal, actuation, time_law, model, limits, margin)
    result.trajectory = trajectory
    result.time_law_error = reason
    if time_law is not None and trajectory is None:
        raise TimeLawInfeasible(f'no time law for the converged plan: {reason}', result)
    if (stage == 'dynamic' and actuation == 'underactuated' and result.converged and trajectory is not None
            and trajectory.T_f > 0.0):
        run_dynamic_stage(result, g0, gd, model, limits, margin, terminal_pitch, dynamic_options, budget,
                          steady_disturbance)
    elif actuation == 'underactuated' and trajectory is not None and trajectory.T_f > 0.0:
        # the paper's plan alone: whether X, M, N can fly it is not checked (tau_unactuated_peak says
        # what Y, Z, K it needs)
        result.answer = 'unchecked'
    return result
