"""A campaign's result rows: their columns (the row's inputs, then every metric of a run), one run on the
scalar path (:func:`run_row`: ``batch.run_scenario``, the loop of ``auv-mission --batch``), the plan of a row
(:func:`plan_for`) and how a run that did not finish becomes a row (:func:`failure_record`, the
:data:`STATUSES`).  The vectorised path (``fleet``) builds its rows with the same functions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .campaign import Campaign
from .run_config import VARIANTS

__all__ = ['STATUSES', 'PlanFailure', 'input_columns', 'metric_columns', 'metric_columns_cached', 'input_values',
           'failure_record', 'classify_failure', 'plan_for', 'metric_values', 'run_row']

STATUSES = ('ok', 'plan_failed', 'diverged', 'error')


@dataclass(frozen=True)
class PlanFailure:
    """A plan that could not be made (the reason, one line): every run that needs it is a ``plan_failed`` row."""

    reason: str


def input_columns(campaign: Campaign) -> list[tuple[str, str]]:
    """``(name, type)`` of a result row's input columns; type ``int``, ``float``, ``str``, ``bool``,
    ``list`` (of floats) or ``int?`` (nullable)."""
    cols = [('run', 'int'), ('scenario', 'str'), ('variant', 'str'), ('seed', 'int'), ('actuation', 'str'),
            ('duration', 'float'), ('disturbance_scale', 'float'), ('model_scale', 'float'), ('model_seed', 'int?'),
            ('goal_x', 'float'), ('goal_y', 'float'), ('goal_z', 'float'),
            ('goal_roll_deg', 'float'), ('goal_pitch_deg', 'float'), ('goal_yaw_deg', 'float')]
    for axis in campaign.controller_axes:
        if axis in campaign.grid:
            v = campaign.grid[axis][0]
        else:
            s = campaign.sampled[axis]
            v = s.args[0] if s.kind == 'choice' else (1 if s.kind == 'integers' else 1.0)
        cols.append((axis, 'list' if isinstance(v, list) else 'str' if isinstance(v, str)
                     else 'bool' if isinstance(v, bool) else 'float'))
    return cols


def metric_columns() -> list[tuple[str, str]]:
    """``(name, type)`` of every metric of a run: the batch summary's keys (``metrics.SUMMARY_KEYS``,
    ``scenario`` aside) first, then the rest of ``metrics.compute_metrics`` and the runner's extras.
    Found by evaluating ``compute_metrics`` on a tiny synthetic run, so a new metric becomes a
    column without a second list to keep in step."""
    from .metrics import SUMMARY_KEYS, compute_metrics
    K = 8
    g = np.broadcast_to(np.eye(4), (K, 4, 4)).copy()
    z = np.zeros((K, 6))
    series = {'t': np.arange(K) * 1.0, 'g': g, 'g_star': g, 'nu': z, 'V_star': z, 'V_ref': z, 'V_star_dot': z,
              'd_hat': z, 'd': z, 'd_smooth': z, 'tau': z, 'tau_demand': z, 'saturated': np.zeros((K, 6), bool)}
    m = compute_metrics(series, np.eye(4), T_f=2.0, control_dt=1.0, t_skip=1.0, duration=float(K),
                        actuated=[True] * 6)
    m.update(wall_time_s=0.0, realtime_factor=0.0, tau_unactuated_peak=[0.0] * 6, achievable_hold_mode='hover')
    names = [k for k in SUMMARY_KEYS if k not in ('scenario', 'duration')]
    names += [k for k in m if k not in names and k != 'duration']

    def kind(v):
        return 'list' if isinstance(v, list) else 'bool' if isinstance(v, bool) else 'str' if isinstance(v, str) \
            else 'float'
    return [(k, kind(m.get(k))) for k in names]


def input_values(row: dict) -> dict:
    x, y, z = row['goal_xyz']
    roll, pitch, yaw = row['goal_rpy_deg']
    out = {k: row[k] for k in ('run', 'scenario', 'variant', 'seed', 'actuation', 'duration', 'disturbance_scale',
                               'model_scale', 'model_seed')}
    out.update(goal_x=x, goal_y=y, goal_z=z, goal_roll_deg=roll, goal_pitch_deg=pitch, goal_yaw_deg=yaw)
    for k, v in row['controller'].items():
        out['controller.' + k] = v
    return out


def failure_record(row: dict, status: str, reason: str, engine: str) -> dict:
    """The result row of a run that did not finish: its inputs, ``status``, ``reason``, no metrics."""
    rec = input_values(row)
    rec.update(status=status, reason=reason.splitlines()[0][:500] if reason else '', engine=engine)
    return rec


def classify_failure(exc: BaseException) -> tuple[str, str]:
    from auv_planner.planner import PlanningError
    msg = f'{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ""}'
    if isinstance(exc, PlanningError):
        return 'plan_failed', msg
    if isinstance(exc, FloatingPointError):
        return 'diverged', msg
    if isinstance(exc, ValueError) and 'finite' in str(exc):
        # the controller core refuses a non-finite state: the plant blew up
        return 'diverged', msg
    return 'error', msg


def plan_for(campaign: Campaign, row: dict):
    """The plan of a row (``batch.make_plan`` with the variant's planner settings), or a
    :class:`PlanFailure` with the reason: never raises for a plan that cannot be made."""
    from .batch import make_plan
    try:
        return make_plan(campaign.scenario_of(row), VARIANTS[row['variant']]['planner'])
    except Exception as exc:          # noqa: BLE001 - a failed plan is a row, whatever the reason
        return PlanFailure(classify_failure(exc)[1])


def metric_values(metrics: dict) -> dict:
    """The metric columns of a finished run (plain floats and lists; a missing key is null)."""
    from .metrics import jsonable
    out = {}
    for name, _ in metric_columns_cached():
        out[name] = jsonable(metrics.get(name))
    return out


_METRIC_COLUMNS = None


def metric_columns_cached():
    global _METRIC_COLUMNS
    if _METRIC_COLUMNS is None:
        _METRIC_COLUMNS = metric_columns()
    return _METRIC_COLUMNS


def run_row(campaign: Campaign, row: dict, plan=None) -> dict:
    """Run one row on the scalar path (``batch.run_scenario``, the loop ``auv-mission --batch`` runs)
    and return its result row: inputs, ``status`` (``ok``, ``plan_failed``, ``diverged``, ``error``),
    ``reason`` and every metric.  ``plan``: the row's plan (shared by the runs of one goal) or a
    :class:`PlanFailure`; None plans here.  Never raises for a failing run: failures are data."""
    from .batch import run_scenario
    if isinstance(plan, PlanFailure):
        return failure_record(row, 'plan_failed', plan.reason, 'scalar')
    try:
        sc = campaign.scenario_of(row)
        res = run_scenario(sc, variant=row['variant'], plan_result=plan)
    except Exception as exc:          # noqa: BLE001 - failures are rows
        status, reason = classify_failure(exc)
        return failure_record(row, status, reason, 'scalar')
    rec = input_values(row)
    rec.update(status='ok', reason='', engine='scalar', hold_mode=getattr(res, 'hold_mode', None))
    rec.update(metric_values(res.metrics))
    return rec
