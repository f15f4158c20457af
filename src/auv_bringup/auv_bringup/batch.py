"""The paper's closed loop without ROS: plan, then controller core + plant in one Python loop.

:func:`run_scenario` takes a scenario (``scenarios.py``), plans with ``auv_planner.planner.plan``,
and steps the controller core (``core.ControllerCore``: observer (16)-(17), guidance, outer loop
(22)) and the plant (``auv_sim.plant.Plant``: REMUS 100, RKMK4, the scenario's disturbances) for
the scenario's duration.  After ``T_f`` the reference holds the goal pose at rest (the
trajectory's contract).

How ``T_f`` relates to the limits.  The plan is timed against a *fraction* of the actuator limits
(``planner.limit_fraction``, 0.4-0.5 in the shipped scenarios): the time law makes the planned force
``tau*`` touch ``fraction x tau_max`` on its binding axis, and the rest of the range is the
outer loop's authority to cancel disturbances and correct errors.  At the full limits (the
paper's own tuning of ``T_f``) the surge thruster is already at 7 N for the plan alone, the
paper's surge disturbance (1 N + 6 N sinusoid + 8 N random) then saturates it for most of the
manoeuvre, and the error grows while it does.  Half the range covers the smooth part of the
disturbance (7 N peak) only in part, so the choice is a compromise between speed (``T_f`` grows
as ``1/sqrt(fraction)`` for drag-bound motion) and authority.  For the underactuated vehicle a
slow plan is not free either: REMUS holds depth through hull lift, which fades with speed.
Measured on ``paper`` (``benchmarks/mission.py`` ``limit_fraction_sweep``, medians over seeds 0-19):
fraction 0.3 / 0.4 / 0.45 / 0.5 / 0.7 / 1.0 gives ``T_f`` = 50.8 / 44.0 / 41.5 / 39.3 / 33.2 / 27.8 s
and a manoeuvre-phase max position error of 0.46 / 0.39 / 0.35 / 0.42 / 0.55 / 1.19 m; the shipped
scenarios with the paper's disturbances use 0.45.

Ablations (``variant=``): ``run_config.VARIANTS``.

Timing: the control step is an integer multiple of the plant step; the command is held between
control steps.  The same ``ControllerCore.step(t, g, nu)`` is what the ROS controller node calls.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from auv_controller.core import ControllerConfig, ControllerCore
from auv_msgs_py.inputs import excerpt
from auv_planner.reference import PrecomputedTrajectory
from auv_sim.vehicle import load_vehicle

from .metrics import compute_metrics
from .run_config import VARIANTS, controller_config
from .scenario_fields import ScenarioError
from .scenarios import Scenario, load_scenario

__all__ = ['run_scenario', 'MissionResult', 'make_plan', 'make_models', 'achievable']


@dataclass
class MissionResult:
    """A closed-loop run: ``scenario``, ``variant``, ``plan`` (the planner's ``Plan`` or None when a
    trajectory was given), ``trajectory``, ``series`` (dict of arrays, see ``metrics.py``),
    ``metrics`` (dict), ``config`` (the ControllerConfig used), ``wall_time_s``, ``hold_mode`` (the
    station keeper's mode at the end, ``'hover'``/``'loiter'``, or None: no station keeping)."""

    scenario: Scenario
    variant: str
    plan: object
    trajectory: object
    series: dict
    metrics: dict
    config: ControllerConfig
    wall_time_s: float
    hold_mode: str | None = None


def _stack(rows: list, shape: tuple, dtype=float) -> np.ndarray:
    """``rows`` (K arrays or sequences) stacked as one array of ``shape`` (K, ...) and ``dtype``."""
    return np.array(rows, dtype=dtype).reshape(shape)


def make_models(scenario: Scenario):
    """``(plant_model, controller_model, limits)`` of a scenario (the controller's model mismatch)."""
    plant = load_vehicle(scenario.vehicle or None, scenario.actuation)
    ctl = load_vehicle(scenario.vehicle or None, scenario.actuation, scale=scenario.model_scale,
                       seed=scenario.model_seed)
    return plant.model, ctl.model, plant.limits


def achievable(scenario: Scenario, plant_model, limits, disturbance_config=None):
    """What physics allows the run's hold: ``metrics.achievable_hold`` of the plant under the expected value
    of the scenario's disturbance (``DisturbanceConfig.mean_force``), or None where the steady-state analysis
    does not apply (full actuation, an ocean current, a vehicle outside Prestero's form)."""
    from auv_sim.steady_state import unsupported_model

    from .metrics import achievable_hold
    cfg = scenario.disturbance_config() if disturbance_config is None else disturbance_config
    if scenario.actuation != 'underactuated' or cfg.has_current or unsupported_model(plant_model):
        return None
    return achievable_hold(plant_model, limits, cfg.mean_force)


def make_plan(scenario: Scenario, planner_overrides: dict | None = None):
    """Plan the scenario's manoeuvre with its own model instance; returns the planner's ``Plan``.

    The time law is computed against ``limit_fraction`` x the actuator limits (module docstring).
    The plan waits for the planner's compiled kernels (``kernels.settled``; a warm cache loads in ~0.3 s): the
    numpy path the planner takes until they are loaded agrees with them only to round-off (1e-25 in the
    costate), and a run must give the same bits wherever it runs (a campaign's workers, ``auv-mission --batch``).
    """
    from auv_planner import kernels
    from auv_planner.planner import PlanningError, plan
    kernels.settled()           # one code path for every plan of the process: bit for bit run to run
    pl = dict(scenario.planner, **(planner_overrides or {}))
    vehicle = load_vehicle(scenario.vehicle or None, scenario.actuation)
    weights = pl['weights'] if isinstance(pl['weights'], str) else tuple(pl['weights'])
    result = plan(scenario.g0, scenario.gd, weights=weights, actuation=scenario.actuation,
                  steps=pl['steps'], integrator=pl['integrator'], time_law=pl['time_law'], model=vehicle.model,
                  limits=vehicle.limits, margin=pl['limit_fraction'], stage=pl['stage'],
                  steady_disturbance=scenario.planned_disturbance(pl.get('steady_disturbance')),
                  terminal_pitch='hold' if pl.get('terminal_pitch', 'hold') == 'hold' else None)
    if not result.converged:
        raise PlanningError(f'scenario {scenario.name}: the plan to {scenario.gd[:3, 3].tolist()} did not converge '
                            f'(residual {result.residual_norm:.3g})')
    return result


def run_scenario(scenario: Scenario | str, *, variant: str = 'full', seed: int | None = None,
                 duration: float | None = None, controller: dict | None = None, trajectory=None,
                 plan_result=None, limits=None) -> MissionResult:
    """Run one closed-loop mission.

    Parameters
    ----------
    scenario : Scenario or str
        A scenario or its name / file (``scenarios.load_scenario``).
    variant : str
        ``'full'`` or an ablation of :data:`VARIANTS`.
    seed : int, optional
        Overrides the scenario's disturbance seed.
    duration : float, optional
        Overrides the scenario's duration [s].
    controller : dict, optional
        Controller settings overriding the defaults, the scenario's and the variant's.
    trajectory : object with ``sample``/``sample_many``/``T_f``, optional
        Use this reference instead of planning (tests); ``plan_result`` reuses a plan.
    limits : ``auv_sim.actuators.ActuatorLimits``, optional
        Replace the vehicle's actuator limits (plant and controller alike; the plan keeps the
        vehicle's), e.g. to test the control law without saturation.

    Returns
    -------
    MissionResult
        ``series``: ``t`` (K,), ``g``, ``g_star`` (K, 4, 4), ``nu``, ``V_star``, ``V_ref``, ``V_star_dot``,
        ``d_hat``, ``d``, ``d_smooth``, ``tau``, ``tau_demand`` (K, 6), ``saturated`` (K, 6) bool, with
        ``K = duration / control_dt`` control samples at ``t_k = k control_dt``; ``metrics``: see
        ``metrics.compute_metrics`` (plus ``wall_time_s``, ``realtime_factor``).
    """
    from auv_sim.disturbances import Disturbances
    from auv_sim.plant import Plant

    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if variant not in VARIANTS:
        raise ScenarioError(f'unknown variant {excerpt(variant)}; expected one of {", ".join(VARIANTS)}')
    changes = {}
    if seed is not None:
        changes['seed'] = seed
    if duration is not None:
        changes['duration'] = duration
    if changes:
        scenario = scenario.with_changes(**changes)
    var = VARIANTS[variant]
    cfg = controller_config(scenario, variant, controller)

    plant_model, ctl_model, vehicle_limits = make_models(scenario)
    limits = vehicle_limits if limits is None else limits
    if trajectory is None:
        if plan_result is None:
            plan_result = make_plan(scenario, var['planner'])
        trajectory = plan_result.trajectory
    T_f = float(trajectory.T_f)

    ratio = scenario.control_ratio
    h = scenario.plant_dt
    n_ctl = int(round(scenario.duration / scenario.control_dt))
    times = np.arange(n_ctl) * scenario.control_dt
    traj = PrecomputedTrajectory(trajectory, scenario.control_dt, n_ctl + 1)

    dist = Disturbances(scenario.disturbance_config(), seed=scenario.seed, dt=h)
    plant = Plant(plant_model, limits, dist, dt=h, g0=scenario.g0)
    core = ControllerCore(traj, ctl_model, limits, cfg, actuation=scenario.actuation)

    # The loop keeps references (the plant replaces g and builds nu anew every step, the core returns
    # fresh arrays) and stacks them after the timed loop.
    gs, nus, outs = [], [], []
    step, plant_step = core.step, plant.step
    wall0 = time.perf_counter()
    for t_k in times.tolist():
        g, nu = plant.g, plant.nu
        out = step(t_k, g, nu)
        gs.append(g)
        nus.append(nu)
        outs.append(out)
        tau = out.tau.tolist()
        for _ in range(ratio):
            plant_step(tau)
    wall = time.perf_counter() - wall0
    S = {'g': _stack(gs, (n_ctl, 4, 4)), 'g_star': _stack([o.g_star for o in outs], (n_ctl, 4, 4)),
         'nu': _stack(nus, (n_ctl, 6))}
    for key in ('V_star', 'V_star_dot', 'V_ref', 'd_hat', 'd', 'd_smooth', 'tau', 'tau_demand'):
        S[key] = np.empty((n_ctl, 6)) if key in ('d', 'd_smooth') else _stack([getattr(o, key) for o in outs],
                                                                                (n_ctl, 6))
    S['saturated'] = _stack([o.saturated for o in outs], (n_ctl, 6), dtype=bool)
    # Diagnostics, after the timed loop: the disturbance the plant applied over each control
    # interval (a pure function of the seed and the plant's step times t0 + j h, so recomputing it
    # gives the plant's values exactly), and its smooth part; sample k describes the interval that
    # ended at t_k, which is what d_hat_k estimates (0 at k = 0).
    n_plant = n_ctl * ratio
    t_plant = [plant.t0 + j * plant.dt for j in range(n_plant)]
    d_all = np.array([dist.force_tuple(tj) for tj in t_plant]).reshape(n_ctl, ratio, 6).mean(axis=1)
    s_all = np.array([dist.smooth_tuple(tj) for tj in t_plant]).reshape(n_ctl, ratio, 6).mean(axis=1)
    S['d'][0] = 0.0
    S['d'][1:] = d_all[:-1]
    S['d_smooth'][0] = 0.0
    S['d_smooth'][1:] = s_all[:-1]
    if not (np.all(np.isfinite(S['nu'])) and np.all(np.isfinite(S['g']))):
        raise FloatingPointError(f'scenario {scenario.name}: the closed loop diverged (non-finite state)')
    S['t'] = times
    metrics = compute_metrics(S, scenario.gd, T_f, scenario.control_dt, duration=scenario.duration,
                              actuated=limits.actuated,
                              achievable=achievable(scenario, plant_model, limits, dist.config))
    metrics['wall_time_s'] = wall
    metrics['realtime_factor'] = scenario.duration / wall if wall > 0 else None
    metrics['variant'] = variant
    metrics['seed'] = scenario.seed
    if hasattr(trajectory, 'tau_unactuated_peak'):
        metrics['tau_unactuated_peak'] = np.asarray(trajectory.tau_unactuated_peak, dtype=float).tolist()
    hold_mode = core.station.hold_kind if core.station is not None else None
    return MissionResult(scenario, variant, plan_result, trajectory, S, metrics, cfg, wall, hold_mode)
