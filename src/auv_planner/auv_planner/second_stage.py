"""The second stage of :func:`planner.plan`: the dynamic stage (:mod:`dynamic`) run on the converged
kinematic plan, in place (:func:`run_dynamic_stage`), and the answer it gives: ``'planned'``, ``'adjusted'``
(with what was changed from the goal the vehicle cannot hold) or a refusal (:class:`plan_result.PlanRefused`);
the arrival pitch of the station keeper's hold (:func:`hold_arrival_pitch`)."""

from __future__ import annotations

import math
import time

import numpy as np

from auv_msgs_py import se3

from . import dynamic
from .plan_inputs import default_limits, default_model
from .plan_result import Plan, PlanRefused

__all__ = ['run_dynamic_stage', 'hold_arrival_pitch']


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


def run_dynamic_stage(result: Plan, g0, gd, model, limits, margin, terminal_pitch, options, budget,
                      steady_disturbance=None) -> None:
    """Replace the kinematic plan's trajectory by the dynamic stage's (:mod:`dynamic`), in place; the
    answer and its changes from what the goal asks that the vehicle cannot hold."""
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
                                        steady_disturbance=steady_disturbance, cancel=budget.cancel)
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
                                            options=options, deadline=budget.deadline,
                                            cancel=budget.cancel)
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
