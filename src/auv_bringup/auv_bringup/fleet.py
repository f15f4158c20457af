"""The closed loop of many campaign runs at once: numpy along a run axis (``--engine vectorised``).

:func:`run_fleet` is ``batch.run_scenario`` for a batch of rows: the same scenario, controller
settings, models, plan and disturbances per run, then the plant (``auv_sim.fleet.PlantStack``:
RKMK4 of the REMUS model with the disturbances), the controller core (``auv_controller.fleet.
ControllerStack``: observer, guidance with its hold, station keeping, outer loop) and the
reference of every run stepped together, one numpy operation for all the runs; the time series of
each run then go through the same ``metrics.compute_metrics``.  The kernels are second
implementations of the scalar ones, operation for operation, so each run's metrics equal the scalar
path's (bit for bit where measured, and within 1e-9 m by test: ``tests/test_fleet.py``); the
scalar loop stays the reference.

Runs whose controllers differ in structure (the variants: observer on or off, guidance law, hold)
go in separate stacks of one batch; numbers (seed, disturbance scale, gains, model mismatch, goal)
vary freely within a stack.  A run that diverges is a ``diverged`` row (the others go on); one whose
plan failed, a ``plan_failed`` row.  ``wall_time_s`` of a run is its stack's loop time divided by the
runs in it (``realtime_factor`` follows from it).

:func:`unsupported` says why a campaign cannot use this path (an ocean current, the LOS shuttle hold,
a full ``k3`` matrix, a vehicle outside Prestero's form); ``auv-campaign --engine auto`` then uses
the scalar one.
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from .campaign import Campaign
from .campaign_results import PlanFailure, classify_failure, failure_record, input_values, metric_values

__all__ = ['run_fleet', 'batch_key', 'unsupported']


def batch_key(campaign: Campaign, row: dict):
    """Rows of one key can share a stack: the variants can (masks), the non-numeric settings may not."""
    return tuple(sorted((k, v) for k, v in row['controller'].items() if isinstance(v, (str, bool))))


class _NoTrajectory:
    """A stand-in reference for building a core whose trajectory the fleet never samples."""

    T_f = 0.0

    def sample(self, t):
        return np.eye(4), np.zeros(6), np.zeros(6)


class _Memo:
    """A bounded memo of pure set-up functions (their results are not modified by the runs): the rows of
    a batch share a few configurations, and each costs several YAML reads to build (``batch``'s helpers
    read the controller's, the vehicle's and the disturbances' files on every call)."""

    def __init__(self, size: int = 256):
        self.size = size
        self.data: dict = {}

    def get(self, key, make):
        try:
            return self.data[key]
        except KeyError:
            if len(self.data) >= self.size:
                self.data.pop(next(iter(self.data)))
            value = self.data[key] = make()
            return value


_MEMO = _Memo()


def _setup(campaign: Campaign, row: dict, plan):
    """Everything a row's run needs: scenario, core, models, disturbances (the scalar runner's choices:
    ``run_config.controller_config``, ``batch.make_models``, ``Scenario.disturbance_config``, memoised)."""
    import json

    from auv_controller.core import ControllerCore
    from auv_sim.disturbances import Disturbances

    from .batch import make_models, make_plan
    from .run_config import VARIANTS, controller_config
    sc = campaign.scenario_of(row)
    ctl_key = ('cfg', json.dumps([sc.controller, row['variant'], sc.control_dt], sort_keys=True, default=str))
    cfg = _MEMO.get(ctl_key, lambda: controller_config(sc, row['variant']))
    model_key = ('models', getattr(sc, 'vehicle', ''), sc.actuation, sc.model_scale, sc.model_seed)
    plant_model, ctl_model, limits = _MEMO.get(model_key, lambda: make_models(sc))
    if plan is None:
        plan = make_plan(sc, VARIANTS[row['variant']]['planner'])
    # the fleet reads a core's parameters and never steps it: one core per configuration
    core = _MEMO.get(('core', ctl_key, model_key),
                     lambda: ControllerCore(_NoTrajectory(), ctl_model, limits, cfg, actuation=sc.actuation))
    dist_key = ('dist', json.dumps([sc.name, sc.disturbances], sort_keys=True, default=str))
    dist = Disturbances(_MEMO.get(dist_key, sc.disturbance_config), seed=sc.seed, dt=sc.plant_dt)
    return sc, plan, core, plant_model, ctl_model, limits, dist


def _unsupported_run(sc, core, plant_model, ctl_model, dist) -> str | None:
    from auv_controller.fleet import unsupported_core
    from auv_sim.fleet import unsupported_disturbances, unsupported_model
    return (unsupported_core(core) or unsupported_model(plant_model) or unsupported_model(ctl_model)
            or unsupported_disturbances(dist))


def unsupported(campaign: Campaign) -> str | None:
    """Why the campaign's rows cannot run vectorised (None when they can): checked on one row of every
    controller structure the campaign's axes make (variants, actuation, non-numeric settings)."""
    axes = {}
    for a in ('variant', 'actuation'):
        if a in campaign.grid:
            axes[a] = campaign.grid[a]
        elif a in campaign.sampled:
            s = campaign.sampled[a]
            axes[a] = list(s.args)
    for a in campaign.controller_axes:
        values = campaign.grid[a] if a in campaign.grid else (
            list(campaign.sampled[a].args) if campaign.sampled[a].kind == 'choice' else [])
        values = [v for v in values if isinstance(v, (str, bool))]
        if values:
            axes[a] = values
    base = campaign.row(0)
    for combo in itertools.product(*axes.values()):
        row = dict(base, controller=dict(base['controller']))
        for a, v in zip(axes, combo):
            if a.startswith('controller.'):
                row['controller'][a[len('controller.'):]] = v
            else:
                row[a] = v
        try:
            sc, _, core, plant_model, ctl_model, _, dist = _setup(campaign, row, PlanFailure('not needed'))
        except Exception:        # noqa: BLE001 - a row that cannot be set up fails alike on both paths
            continue
        why = _unsupported_run(sc, core, plant_model, ctl_model, dist)
        if why:
            return f'{why} (variant {row["variant"]}, {row["actuation"]})'
    return None


def run_fleet(campaign: Campaign, rows: list[dict], plans: list) -> list[dict]:
    """Result rows of ``rows`` (each with its plan, a ``PlanFailure`` or None) on the vectorised path,
    in the order given (module docstring)."""
    from auv_controller.fleet import compatible, structure_of
    records: list = [None] * len(rows)
    runs = []
    for i, (row, plan) in enumerate(zip(rows, plans)):
        if isinstance(plan, PlanFailure):
            records[i] = failure_record(row, 'plan_failed', plan.reason, 'vectorised')
            continue
        try:
            sc, plan, core, plant_model, ctl_model, limits, dist = _setup(campaign, row, plan)
            why = _unsupported_run(sc, core, plant_model, ctl_model, dist)
            if why:
                raise ValueError(f'not vectorisable: {why}')
        except Exception as exc:          # noqa: BLE001 - failures are rows
            status, reason = classify_failure(exc)
            records[i] = failure_record(row, status, reason, 'vectorised')
            continue
        runs.append((i, row, sc, plan, core, plant_model, ctl_model, limits, dist))
    # Stacks: runs with the same plant, steps and duration whose controllers can share one (compatible).
    # (The plant models and cores are memoised objects: their keys and structures once per object.)
    groups: list[tuple[tuple, list, set]] = []
    model_keys, core_structures = {}, {}
    for r in runs:
        sc, core, plant_model = r[2], r[4], r[5]
        if id(plant_model) not in model_keys:
            model_keys[id(plant_model)] = tuple(plant_model.params.to_dict().items())
        if id(core) not in core_structures:
            core_structures[id(core)] = structure_of(core)
        key = (sc.plant_dt, sc.control_dt, sc.duration, model_keys[id(plant_model)])
        st = core_structures[id(core)]
        for k, members, structures in groups:
            if k == key and (st in structures or compatible(list(structures) + [st])):
                members.append(r)
                structures.add(st)
                break
        else:
            groups.append((key, [r], {st}))
    for _, members, _ in groups:
        for i, rec in _run_stack(members):
            records[i] = rec
    return records


def _run_stack(group):
    """One stack of runs through the closed loop; yields ``(index, record)``."""
    from auv_controller.fleet import ControllerStack
    from auv_sim.fleet import DisturbanceStack, ModelStack, PlantStack

    from .batch import achievable
    from .metrics import compute_metrics

    sc0 = group[0][2]
    n = len(group)
    control_dt, h = sc0.control_dt, sc0.plant_dt
    ratio = sc0.control_ratio
    n_ctl = int(round(sc0.duration / control_dt))
    times = np.arange(n_ctl) * control_dt
    # The references on the control grid k dt, k <= n_ctl, once per distinct plan: the samples the scalar
    # runner's PrecomputedTrajectory takes (one sample_many on the same times).
    ref_of, Gs, Vs, Vds = {}, [], [], []
    pidx = np.empty(n, dtype=np.int64)
    grid = np.arange(n_ctl + 1) * control_dt
    for j, r in enumerate(group):
        traj = r[3].trajectory
        key = id(traj)
        if key not in ref_of:
            ref_of[key] = len(Gs)
            g_, V_, Vd_ = traj.sample_many(grid)
            Gs.append(g_)
            Vs.append(V_)
            Vds.append(Vd_)
        pidx[j] = ref_of[key]
    G_ref, V_ref_all, Vd_ref = np.stack(Gs), np.stack(Vs), np.stack(Vds)
    limits = [r[7] for r in group]
    plant = PlantStack(ModelStack([group[0][5]], n), np.stack([lim.tau_max for lim in limits]),
                       np.stack([lim.actuated for lim in limits]), DisturbanceStack([r[8] for r in group]), h,
                       np.stack([r[2].g0 for r in group]))
    ctl = ControllerStack([r[4] for r in group], ModelStack([r[6] for r in group]))
    # The series metrics.compute_metrics reads (the pose's top three rows: its last row is 0 0 0 1), about
    # 0.34 kB per control step and run: a batch of 512 runs of 100 s at 20 Hz holds 350 MB.
    rec = {'g': np.empty((n_ctl, n, 3, 4)), 'nu': np.empty((n_ctl, n, 6)), 'V_ref': np.empty((n_ctl, n, 6)),
           'd_hat': np.empty((n_ctl, n, 6)), 'tau': np.empty((n_ctl, n, 6)),
           'saturated': np.empty((n_ctl, n, 6), dtype=bool), 'd': np.empty((n_ctl, n, 6)),
           'd_smooth': np.empty((n_ctl, n, 6))}
    diverged = np.zeros(n, dtype=bool)
    reason = [''] * n
    wall0 = time.perf_counter()
    with np.errstate(all='ignore'):          # a diverging run's NaNs stay in its own lane
        for k, t_k in enumerate(times.tolist()):
            g = plant.g
            nu = plant.nu_array
            bad = ~(np.isfinite(g).all(axis=(1, 2)) & np.isfinite(nu).all(axis=1)) & ~diverged
            if bad.any():
                for j in np.nonzero(bad)[0]:
                    reason[j] = (f'ValueError: controller step needs a finite pose (4, 4) and twist (6,) '
                                 f'(non-finite state at t = {t_k:.2f} s)')
                diverged |= bad
            p = pidx
            tau, tau_d, sat, d_hat, V_ref = ctl.step(t_k, g, nu, G_ref[p, k], V_ref_all[p, k], Vd_ref[p, k],
                                                      V_ref_all[p, k + 1], Vd_ref[p, k + 1])
            bad = ~np.isfinite(tau_d).all(axis=1) & ~diverged
            if bad.any():
                for j in np.nonzero(bad)[0]:
                    reason[j] = f'FloatingPointError: outer loop produced a non-finite force (t = {t_k:.2f} s)'
                diverged |= bad
            rec['g'][k], rec['nu'][k], rec['V_ref'][k], rec['d_hat'][k] = g[:, :3], nu, V_ref, d_hat
            rec['tau'][k], rec['saturated'][k] = tau, sat
            applied, _ = plant.saturate_array(tau)     # held over the control step: the same values each step
            d_acc, s_acc = plant.step_array(applied)
            for _ in range(ratio - 1):
                d, s = plant.step_array(applied)
                d_acc, s_acc = d_acc + d, s_acc + s
            if k + 1 < n_ctl:
                rec['d'][k + 1] = d_acc / ratio
                rec['d_smooth'][k + 1] = s_acc / ratio
    wall = time.perf_counter() - wall0
    rec['d'][0] = 0.0
    rec['d_smooth'][0] = 0.0
    for j, r in enumerate(group):
        i, row, sc, plan, core = r[:5]
        if diverged[j] or not np.isfinite(rec['nu'][:, j]).all() or not np.isfinite(rec['g'][:, j]).all():
            yield i, failure_record(row, 'diverged', reason[j] or f'FloatingPointError: scenario {sc.name}: the '
                                    'closed loop diverged (non-finite state)', 'vectorised')
            continue
        p = pidx[j]
        S = {key: arr[:, j] for key, arr in rec.items()}
        g_j = np.empty((n_ctl, 4, 4))
        g_j[:, :3] = S['g']
        g_j[:, 3] = (0.0, 0.0, 0.0, 1.0)
        S['g'] = g_j
        S['g_star'] = G_ref[p, :n_ctl]
        S['V_star'] = V_ref_all[p, :n_ctl]
        S['V_star_dot'] = Vd_ref[p, :n_ctl]
        S['t'] = times
        traj = plan.trajectory
        try:
            metrics = compute_metrics(S, sc.gd, float(traj.T_f), control_dt, duration=sc.duration,
                                      actuated=r[7].actuated, achievable=achievable(sc, r[5], r[7], r[8].config))
        except FloatingPointError as exc:
            yield i, failure_record(row, 'diverged', f'FloatingPointError: {exc}', 'vectorised')
            continue
        metrics['wall_time_s'] = wall / n
        metrics['realtime_factor'] = sc.duration / (wall / n) if wall > 0 else None
        if hasattr(traj, 'tau_unactuated_peak'):
            metrics['tau_unactuated_peak'] = np.asarray(traj.tau_unactuated_peak, dtype=float).tolist()
        out = input_values(row)
        hold_mode = None if ctl.station is None or not ctl.has_station[j] else ctl.station.kind(j)
        out.update(status='ok', reason='', engine='vectorised', hold_mode=hold_mode)
        out.update(metric_values(metrics))
        yield i, out
