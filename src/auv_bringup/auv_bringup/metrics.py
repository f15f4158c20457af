"""Closed-loop metrics from a run's time series (issue 5's list), all in SI units.

Input series (``K`` control samples, see ``batch.run_scenario``): ``t`` (K,), ``g`` (K, 4, 4),
``nu`` (K, 6), ``g_star`` (K, 4, 4), ``V_star`` (K, 6), ``d_hat`` (K, 6), ``d`` (K, 6) and
``d_smooth`` (K, 6) (the disturbance applied over the control interval that *ends* at sample k,
so that sample k of ``d_hat`` and of ``d`` describe the same interval), ``tau`` (K, 6) and
``saturated`` (K, 6) over the interval that *starts* at sample k.

Definitions:

* position error ``|r - r*|`` [m]; attitude error ``|log(R*^T R)|`` [rad] (the rotation angle);
* velocity error ``|nu - V*|`` (all six components, m/s and rad/s mixed as in the paper's Fig. 3),
  and per axis;
* phases: ``manoeuvre`` = ``[5 s, T_f]`` (the first 5 s excluded: the observer's start-up),
  ``hold`` = ``[T_f, end]``; ``final`` = the last sample, against the goal ``gd``;
  ``hold_mean_position_error_m``: the mean position error over ``[T_f + 20 s, end]`` (the settled
  hold; None when the run ends before); ``hold_mean_position_error_last_60s_m``: the mean over the
  last 60 s of the run after ``T_f``, ``[max(T_f, end - 60 s), end]`` (what a run's success is judged
  on; None when the plan outlasts the run); ``unfinished``: ``T_f > duration`` (the run ended while
  still en route: not a failed hold);
* what physics allows (issue 19): ``achievable_hold_error_m``, the least steady position error of the
  plant under the run's mean disturbance (``auv_sim.steady_state.best_hold`` on the true model, the
  actuator limits and the disturbance's expected value; None without one: a current, full actuation);
  ``achievable_hold_mode`` (``hover``, ``circle`` or ``none``); ``hold_error_ratio``: the achieved
  mean over the last 60 s against it;
* observer error ``|d_hat - d|`` for ``t >= 5 s``; its smooth-part ratio
  ``RMS|d_hat - d_smooth| / RMS|d_smooth|`` (the random part is white at the plant step and
  cannot be estimated; ``NaN``-free: 0/0 is reported as ``None``);
* saturation time per axis [s] (control samples with the axis clipped x control step);
* ``rms_reference_tracking_error``: RMS of ``|nu - V_ref|`` over the actuated axes for ``t >= 5 s``:
  how well the outer loop (22) tracks what it is asked to (the guidance's corrected reference),
  the quantity the observer acts on directly.
"""

from __future__ import annotations

import math

import numpy as np

from auv_msgs_py import se3

__all__ = ['compute_metrics', 'sample_errors', 'join_errors', 'metrics_from_errors', 'SUMMARY_KEYS',
           'HOLD_SETTLE_S', 'HOLD_WINDOW_S', 'summary', 'jsonable', 'achievable_hold']

HOLD_SETTLE_S = 20.0    # the hold's mean error counts from T_f + this (issue 12: [T_f + 20 s, end])
HOLD_WINDOW_S = 60.0    # success is judged on the mean error over the last 60 s after T_f (issue 19)

SUMMARY_KEYS = ('scenario', 'T_f', 'duration', 'final_position_error_m', 'max_position_error_m',
                'hold_max_position_error_m', 'hold_mean_position_error_m', 'final_attitude_error_rad',
                'rms_velocity_error', 'max_velocity_error', 'observer_rms_error', 'observer_rms_error_smooth_ratio',
                'saturation_time_s', 'realtime_factor', 'hold_mean_position_error_last_60s_m',
                'achievable_hold_error_m', 'hold_error_ratio', 'unfinished')

_ACHIEVABLE: dict = {}


def achievable_hold(model, limits, d_mean):
    """``auv_sim.steady_state.best_hold`` of the plant ``model`` within ``limits`` under the mean
    disturbance ``d_mean`` (memoised: the campaigns ask for the same few again and again)."""
    from auv_sim.steady_state import best_hold
    key = (model.params, tuple(np.asarray(limits.tau_max, dtype=float).tolist()),
           tuple(float(x) for x in d_mean))
    sol = _ACHIEVABLE.get(key)
    if sol is None:
        if len(_ACHIEVABLE) > 4096:
            _ACHIEVABLE.clear()
        sol = _ACHIEVABLE[key] = best_hold(model, limits, d_mean)
    return sol


def _rms(x: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(x * x))) if x.size else None


def _max(x: np.ndarray) -> float | None:
    return float(np.max(x)) if x.size else None


def compute_metrics(series: dict, gd: np.ndarray, T_f: float, control_dt: float, t_skip: float = 5.0,
                    duration: float | None = None, actuated=None, achievable=None) -> dict:
    """The metrics dict of a run (module docstring); plain floats, lists and None only (JSON-ready).
    ``achievable``: the run's :func:`achievable_hold` (a ``HoldSolution``) or None."""
    return metrics_from_errors(sample_errors(series, actuated), gd, T_f, control_dt, t_skip=t_skip,
                               duration=duration, achievable=achievable)


def sample_errors(series: dict, actuated=None) -> dict:
    """What the metrics are reduced from, per control sample (row by row, so it can be computed a piece of the
    series at a time and the pieces joined with :func:`join_errors`): ``t``, the position, attitude,
    velocity (and per axis), reference-tracking and observer errors, the smooth part's magnitude; the
    saturated samples per axis and the largest ``|tau|`` per axis; the last pose ``g_end``."""
    t = series['t']
    g, g_star = series['g'], series['g_star']
    act = np.ones(6, dtype=bool) if actuated is None else np.asarray(actuated, dtype=bool)
    vel_err_axes = series['nu'] - series['V_star']
    return {
        't': np.asarray(t, dtype=float),
        'pos_err': np.linalg.norm(g[:, :3, 3] - g_star[:, :3, 3], axis=1),
        'att_err': se3.rotation_angle(se3.so3_log(np.swapaxes(g_star[:, :3, :3], -1, -2) @ g[:, :3, :3])),
        'vel_err_axes': vel_err_axes,
        'vel_err': np.linalg.norm(vel_err_axes, axis=1),
        'ref_err': np.linalg.norm((series['nu'] - series['V_ref'])[:, act], axis=1) if 'V_ref' in series else None,
        'obs_err': np.linalg.norm(series['d_hat'] - series['d'], axis=1),
        'smooth_err': np.linalg.norm(series['d_hat'] - series['d_smooth'], axis=1),
        'smooth_mag': np.linalg.norm(series['d_smooth'], axis=1),
        'saturated': np.sum(series['saturated'], axis=0),
        'max_abs_tau': np.max(np.abs(series['tau']), axis=0),
        'g_end': np.array(g[-1], dtype=float),
    }


def join_errors(parts: list[dict]) -> dict:
    """:func:`sample_errors` of consecutive pieces of a series, as one (the same numbers as of the whole)."""
    out = {k: np.concatenate([p[k] for p in parts]) for k in ('t', 'pos_err', 'att_err', 'vel_err_axes', 'vel_err',
                                                            'obs_err', 'smooth_err', 'smooth_mag')}
    out['ref_err'] = None if parts[0]['ref_err'] is None else np.concatenate([p['ref_err'] for p in parts])
    out['saturated'] = np.sum([p['saturated'] for p in parts], axis=0)
    out['max_abs_tau'] = np.max([p['max_abs_tau'] for p in parts], axis=0)
    out['g_end'] = parts[-1]['g_end']
    return out


def metrics_from_errors(e: dict, gd: np.ndarray, T_f: float, control_dt: float, t_skip: float = 5.0,
                        duration: float | None = None, achievable=None) -> dict:
    """The metrics dict (:func:`compute_metrics`) from the per-sample errors of :func:`sample_errors`;
    ``achievable`` as in :func:`compute_metrics`."""
    t, pos_err, att_err, vel_err, vel_err_axes = e['t'], e['pos_err'], e['att_err'], e['vel_err'], e['vel_err_axes']
    ref_err = e['ref_err']
    man = (t >= t_skip) & (t <= T_f)
    hold = t >= T_f
    settled = t >= T_f + HOLD_SETTLE_S
    last = hold & (t >= t[-1] - HOLD_WINDOW_S) if len(t) else hold
    after = t >= t_skip
    g_end = e['g_end']
    final_pos = float(np.linalg.norm(g_end[:3, 3] - gd[:3, 3]))
    final_att = float(se3.rotation_angle(se3.so3_log(gd[:3, :3].T @ g_end[:3, :3])))
    obs_err = e['obs_err'][after]
    smooth_err = e['smooth_err'][after]
    smooth_mag = e['smooth_mag'][after]
    smooth_rms = _rms(smooth_mag)
    ratio = None if not smooth_rms else _rms(smooth_err) / smooth_rms
    sat_time = [round(float(c) * control_dt, 9) for c in e['saturated']]
    run_s = float(len(t) * control_dt if duration is None else duration)
    last_mean = float(pos_err[last].mean()) if last.any() else None
    ach = None if achievable is None else achievable.error_m
    ach = ach if ach is None or math.isfinite(ach) else None
    out = {
        'T_f': float(T_f),
        'duration': run_s,
        'final_position_error_m': final_pos,
        'final_attitude_error_rad': final_att,
        'max_position_error_m': _max(pos_err[man]),
        'rms_position_error_m': _rms(pos_err[man]),
        'hold_max_position_error_m': _max(pos_err[hold]),
        'hold_rms_position_error_m': _rms(pos_err[hold]),
        'hold_mean_position_error_m': float(pos_err[settled].mean()) if settled.any() else None,
        'max_attitude_error_rad': _max(att_err[man]),
        'rms_attitude_error_rad': _rms(att_err[man]),
        'hold_max_attitude_error_rad': _max(att_err[hold]),
        'rms_velocity_error': _rms(vel_err),
        'max_velocity_error': _max(vel_err),
        'rms_velocity_error_axes': np.sqrt(np.mean(vel_err_axes ** 2, axis=0)).tolist(),
        'max_velocity_error_axes': np.max(np.abs(vel_err_axes), axis=0).tolist(),
        'manoeuvre_rms_velocity_error': _rms(vel_err[man]),
        'manoeuvre_max_velocity_error': _max(vel_err[man]),
        'rms_reference_tracking_error': None if ref_err is None else _rms(ref_err[after]),
        'observer_rms_error': _rms(obs_err),
        'observer_rms_error_smooth': _rms(smooth_err),
        'observer_rms_error_smooth_ratio': ratio,
        'saturation_time_s': sat_time,
        'max_abs_tau': np.asarray(e['max_abs_tau']).tolist(),
        'hold_mean_position_error_last_60s_m': last_mean,
        'unfinished': bool(T_f > run_s),
        'achievable_hold_error_m': ach,
        'achievable_hold_mode': None if achievable is None else achievable.mode,
        # against a static hover (0 m) the ratio has no meaning: None
        'hold_error_ratio': (last_mean / ach) if last_mean is not None and ach else None,
    }
    for k, v in out.items():
        if isinstance(v, float) and not math.isfinite(v):
            raise FloatingPointError(f'metric {k} is not finite ({v}); the run diverged')
    return out


def summary(metrics: dict, scenario: str) -> dict:
    """The ``--json`` object: exactly :data:`SUMMARY_KEYS`, in that order."""
    m = dict(metrics, scenario=scenario)
    return {k: m[k] for k in SUMMARY_KEYS}


def jsonable(x):
    """``x`` with numpy scalars and arrays as plain Python, non-finite floats as ``None`` (valid JSON)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x
