"""The mission's output folder: what a run writes at its top (:data:`RUN_ENTRIES`), the folder opened for
one run (an earlier run refused, or replaced whole with ``overwrite``: ``auv_msgs_py.atomic.RunFolder``), the
nodes' ``params/`` files, and what is made from a finished run's logs: the series, the batch runner's
metrics, the figures and ``summary.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from auv_bringup.metrics import jsonable
from auv_bringup.mission_bag import bag_coverage
from auv_bringup.mission_series import stream_series
from auv_msgs_py.inputs import excerpt

__all__ = ['RUN_ENTRIES', 'open_run_folder', 'write_params_files', 'write_outputs', 'save_run_figures']


def write_params_files(params: dict[str, dict], out: Path) -> dict[str, Path]:
    """``params/<node>.yaml``: each node's parameters as a ``--params-file`` (namespaces nested, as rcl reads them)."""
    from auv_msgs_py.atomic import atomic_write
    from auv_msgs_py.params import nest_parameters
    files = {}
    for name, values in params.items():
        path = out / 'params' / f'{name}.yaml'
        atomic_write(path, yaml.safe_dump({name: {'ros__parameters': nest_parameters(values)}}, sort_keys=False))
        files[name] = path
    return files


# What a run writes at the top of its folder (the figures: auv_bringup.figures.FIGURE_NAMES; a node's history
# streams to <log>.parts/ while it runs, left behind only by a killed node).
RUN_ENTRIES = ('summary.json', 'series.npz', 'plan.json', 'sim_log.npz', 'controller_log.npz', 'params', 'logs',
               'bag', 'manoeuvre_3d.png', 'disturbances.png', 'velocity_error.png', 'position_error.png',
               'actuators.png', 'sim_log.npz.parts', 'controller_log.npz.parts')


def open_run_folder(out: Path, overwrite: bool):
    """The run's folder (``auv_msgs_py.atomic.RunFolder``), checked and cleared before anything is written."""
    from auv_msgs_py.atomic import RunFolder, RunFolderError
    folder = RunFolder(out, RUN_ENTRIES, overwrite=overwrite)
    try:
        folder.start()
    except RunFolderError as exc:
        raise RunFolderError(f'--out {exc}') from None
    except OSError as exc:       # e.g. a read-only parent: the output cannot be made, bad input (exit 2)
        raise RunFolderError(f'out_dir (--out) {excerpt(str(out))}: cannot create the folder '
                             f'({exc.strerror})') from None
    return folder


def write_outputs(sc, out: Path, processes: bool, record_bag: bool, real_time_factor: float, figures: bool, domain,
                  plan_doc: dict, info: dict, files) -> dict:
    """The series, the metrics, the figures and the summary of a run whose logs are in ``out``, staged in ``files``
    (renamed into place together by the caller: the summary, the marker of a whole run, last)."""
    from auv_bringup.batch import achievable, make_models
    from auv_bringup.metrics import SUMMARY_KEYS, metrics_from_errors

    T_f = float(plan_doc['T_f'])
    plant_model, _, limits = make_models(sc)
    wall = info.get('loop_wall_s') or float('nan')
    sim_s = info.get('sim_time_s', 0.0)
    metrics: dict = {'T_f': T_f}
    diverged = bool(info.get('diverged'))
    series_path = files.path('series.npz')
    match, errors = stream_series(sc, out / 'sim_log.npz', out / 'controller_log.npz', series_path,
                                  actuated=limits.actuated, errors=not diverged)
    if match['control_samples'] >= 2 and not diverged:
        # exactly the batch runner's metrics (auv_bringup.batch.run_scenario), on the ROS run's series
        ran = None if info.get('interrupted') else sc.duration        # interrupted: the samples that ran
        try:
            metrics = metrics_from_errors(errors, sc.gd, T_f, sc.control_dt, duration=ran,
                                          achievable=achievable(sc, plant_model, limits))
        except FloatingPointError:
            diverged = True
            metrics = {'T_f': T_f}
    metrics.update({'wall_time_s': wall, 'realtime_factor': sim_s / wall if wall and wall > 0 else None,
                    'variant': 'full', 'seed': sc.seed, 'tau_unactuated_peak': plan_doc.get('tau_unactuated_peak')})
    # summary.json as the batch command writes it (metrics.summary keys, variant, seed, details) + ROS facts
    doc = {k: metrics.get(k) for k in SUMMARY_KEYS}
    doc['scenario'] = sc.name
    by = info.get('interrupted_by')
    if by is not None:                       # who, which signal, and how far the run got of its duration
        by = dict(by, sim_time_s=sim_s, duration_s=float(sc.duration))
    doc.update(variant='full', seed=sc.seed, details=metrics, interrupted=bool(info.get('interrupted')),
               diverged=diverged, interrupted_by=by)
    doc['ros'] = {
        'mode': 'processes' if processes else 'in-process', 'lockstep': True,
        'real_time_factor_setting': real_time_factor, 'sim_time_s': sim_s,
        'odom_to_wrench_latency': info.get('latency'), 'cpu_s': info.get('cpu_s'),
        'lockstep_timeouts': info.get('lockstep_timeouts'), 'dropped_messages': info.get('dropped_messages'),
        'control_samples': match['control_samples'], 'unanswered_steps': match['unanswered_steps'],
        'plan': {k: plan_doc.get(k) for k in ('converged', 'cost', 'residual_norm', 'T_f', 'time_law',
                                               'solve_time_s')},
        'bag': str(out / 'bag') if record_bag else None,
        'bag_coverage': bag_coverage(out / 'bag') if record_bag else None,
        'recorder_wait_s': info.get('recorder_wait_s'),
        'domain_id': domain.domain_id, 'domain': 'private' if domain.private else 'given',
    }
    # the figures, the series and the summary (the marker of a whole run, last) renamed into place together
    if figures and match['control_samples'] >= 2 and not diverged:
        from auv_msgs_py.history import NpzColumns
        # read from the file a piece at a time (figures.py: long curves drawn as their min/max envelope)
        doc['ros']['figures'] = save_run_figures(sc, NpzColumns(series_path), metrics, limits, out, files)
    files.write('summary.json', json.dumps(jsonable(doc), indent=1) + '\n')
    return doc


def save_run_figures(sc, series, metrics: dict, limits, out: Path, files=None) -> list[str]:
    """The figures of ``series`` (``NpzColumns`` of ``series.npz``); the plan drawn is the reference of the series
    up to the first sample past ``T_f`` (the figure samples it on ``[0, T_f]`` only: the same curve)."""
    from types import SimpleNamespace

    from auv_bringup.figures import save_figures
    from auv_planner.reference import SampledReference
    k_end = min(series.shape('t')[0], int(np.ceil(float(metrics['T_f']) / sc.control_dt)) + 2)
    t = series.rows('t', 0, k_end)
    plan = SampledReference(np.round(t * 1e9).astype(np.int64), series.rows('g_star', 0, k_end),
                            series.rows('V_star', 0, k_end), series.rows('V_star_dot', 0, k_end))
    result = SimpleNamespace(scenario=sc, variant='full (ROS)', series=series, metrics=metrics, trajectory=plan)
    return [str(p) for p in save_figures(result, out, limits=limits, files=files)]
