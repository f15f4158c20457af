"""The main job: the closed-loop mission with the three ROS 2 nodes, sim time, lockstep.

:func:`run_mission` runs a scenario (``auv_bringup.scenarios``; ``paper`` by default) with
``planner_node``, ``controller_node`` and ``sim_node``:

* ``processes=False`` (default): the three nodes in this process, spun by one rclpy
  ``EventsExecutor`` (polled with ``spin_once`` so Ctrl-C stops it: TOOLCHAIN.md);
* ``processes=True``: each node in its own OS process (``python -m auv_sim.node --ros-args
  --params-file ...`` with this interpreter), talking over DDS; this process only records.

Both run on a private ROS domain by default (:class:`MissionDomain`: a claimed id, localhost-only
discovery), so two missions on one machine never mix; ``domain_id`` (``--domain-id``) joins a
visible one instead.  The nodes and their parameters come from one table, ``auv_bringup.graph`` (also behind
``launch/mission.launch.py``).  Both are lockstep runs on sim time: the sim starts ``/clock`` at
1 s and advances a step only
when the controller has answered that step's odometry, so the run is deterministic for a seed
and reproduces the batch runner (``auv_bringup.batch``) when in one process.

The output folder gets ``params/<node>.yaml`` (the exact parameters of each node),
``sim_log.npz`` and ``controller_log.npz`` (the run's histories), ``summary.json`` (the batch
runner's metrics for the run, plus timing), the figures (``auv_bringup.figures``), and with
``record_bag`` the bag of every contract topic and ``/clock`` in ``bag/``.  On Ctrl-C the
mission stops cleanly, keeps what was written and writes the summary of the part that ran
(``"interrupted": true``).

This module is the entry (:func:`run_mission`, and :func:`main_ros` behind ``auv-mission`` and
``python -m auv_bringup.mission``); the parts live in ``mission_in_process`` and ``mission_processes``
(the two runners), ``mission_domain`` (the ROS domain), ``mission_bag`` (the run's bag and the gate that
holds the sim for it), ``mission_series`` (the logs -> the batch runner's series), ``mission_outputs``
(the folder, the params files, the summary and figures) and ``mission_support`` (what the runners share).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from auv_bringup.graph import node_parameters
from auv_bringup.metrics import jsonable
from auv_bringup.mission_domain import MissionDomain
from auv_bringup.mission_in_process import run_in_process
from auv_bringup.mission_outputs import open_run_folder, write_outputs, write_params_files
from auv_bringup.mission_processes import run_processes
from auv_bringup.mission_support import Interrupt, MissionError, Progress
from auv_msgs_py.cli_support import ArgumentParser, output_path

__all__ = ['run_mission', 'main_ros']


def run_mission(scenario='paper', out_dir='out/mission', processes: bool = False, record_bag: bool = True,
                progress: bool = True, *, duration: float | None = None, seed: int | None = None,
                real_time_factor: float = 0.0, timeout_s: float | None = None, figures: bool = True,
                overwrite: bool = False, domain_id: int | None = None) -> dict:
    """Run the closed-loop mission with the ROS 2 nodes; write ``out_dir``; return the summary dict.

    Parameters
    ----------
    scenario : str, path or ``Scenario``
        ``auv_bringup.scenarios.load_scenario`` name or file (default ``'paper'``).
    out_dir : str or Path
        Output folder (created): ``summary.json``, figures, logs, ``params/``, ``bag/``.
    processes : bool
        One OS process per node over DDS instead of one process with an executor.
    record_bag : bool
        Record every contract topic and ``/clock`` into ``out_dir/bag`` (MCAP).
    progress : bool
        Progress on stderr (a bar on a terminal, a line per 10 % otherwise).
    duration, seed : optional
        Override the scenario's duration [s] and disturbance seed.
    real_time_factor : float
        0 = as fast as possible (lockstep); 1 = real time.
    timeout_s : float, optional
        Wall-clock limit of the run; :class:`MissionError` beyond it.
    figures : bool
        Draw the figures (``auv_bringup.figures``) into ``out_dir``.
    overwrite : bool
        ``out_dir`` may hold an earlier run: it is replaced whole when this run completes (moved aside first,
        deleted at the end, put back if this run fails: :class:`auv_msgs_py.atomic.RunFolder`).  Without it
        such a folder is refused (``RunFolderError``, a ``ValueError``) before anything is written.
    domain_id : int, optional
        The ROS domain of the nodes; ``None`` (default): a private one (:class:`MissionDomain`).

    Returns
    -------
    dict
        What ``auv-mission --batch --out`` writes as ``summary.json``, for the ROS run: the
        ``auv_bringup.metrics.SUMMARY_KEYS`` (``scenario``, ``T_f``, ``final_position_error_m``, ...,
        ``realtime_factor``), ``variant``, ``seed``, ``details`` (the batch runner's full metrics dict:
        ``compute_metrics`` plus ``wall_time_s``, ``realtime_factor``, ``tau_unactuated_peak``, ...), and
        ``interrupted``, ``interrupted_by`` (who cut the run short: ``{'node': 'sim_node', 'signal': 'SIGTERM'}``,
        ``auv-mission`` itself for a Ctrl-C of the runner; None for a run that reached its end), ``diverged``,
        ``ros`` (mode, odometry->wrench latency, CPU per node, drops,
        lockstep timeouts, the plan, the bag, the figures).  The same object is written to
        ``out_dir/summary.json``.

    The folder holds one run: ``INCOMPLETE`` (a marker) while it is written, ``summary.json`` written
    last (the figures, ``series.npz`` and it are renamed into place together), so a run killed on the
    way is labelled incomplete and never looks whole.

    Raises ``auv_planner.planner.PlanningError`` (no plan), ``ScenarioError`` / ``ParameterError`` /
    ``RunFolderError`` (bad input), :class:`MissionError` (a node process died, the timeout), ``OSError``
    (an output could not be written: ``auv_msgs_py.atomic.WriteError``).  A failed run that replaced an
    earlier one puts it back and keeps its own files in ``out_dir/.failed-run-<pid>/`` (the exception's
    ``partial_run`` attribute).
    """
    from auv_bringup.scenarios import load_scenario

    sc = load_scenario(scenario)
    changes = {}
    if duration is not None:
        changes['duration'] = float(duration)
    if seed is not None:
        changes['seed'] = int(seed)
    if changes:
        sc = sc.with_changes(**changes)
    out = Path(out_dir)
    domain = MissionDomain(domain_id)          # refused (in use) before anything is written
    try:
        folder = open_run_folder(out, overwrite)
        try:
            doc = _mission_into(sc, out, processes, record_bag, progress, real_time_factor, timeout_s, figures,
                                domain)
        except BaseException as exc:
            where = folder.fail()
            if where is not None and where != out:
                try:
                    exc.partial_run = where
                except AttributeError:
                    pass
            raise
        folder.complete()
    finally:
        domain.release()
    return doc


def _mission_into(sc, out: Path, processes: bool, record_bag: bool, progress: bool, real_time_factor: float,
                  timeout_s: float | None, figures: bool, domain) -> dict:
    """The mission into the prepared folder ``out`` (:func:`run_mission`); returns the summary."""
    from auv_bringup.figures import FIGURE_NAMES
    from auv_msgs_py.atomic import FileSet

    # every mode streams the sim's and the controller's histories to their logs (memory flat in the duration)
    params = node_parameters(sc, out, real_time_factor=real_time_factor, log_files=True)
    write_params_files(params, out)
    if progress:
        sys.stderr.write(f'auv-mission: {domain.describe()}\n')
    bar = Progress(sc.duration, progress)
    try:
        with Interrupt() as intr:
            run = run_processes if processes else run_in_process
            plan_doc, info = run(sc, out, params, record_bag, bar, timeout_s, intr, domain)
    finally:
        bar.close()
    with FileSet(out, [*FIGURE_NAMES, 'series.npz', 'summary.json']) as files:      # renamed together at the end
        return write_outputs(sc, out, processes, record_bag, real_time_factor, figures, domain, plan_doc, info, files)


def _kept(exc: BaseException) -> str:
    """The end of the one-line error of a failed run that had replaced an earlier one (put back)."""
    where = getattr(exc, 'partial_run', None)
    return f' (the previous run is back in place; this one is kept in {where})' if where else ''


def main_ros(argv=None) -> int:
    """``auv-mission`` without ``--batch``: the mission with the ROS 2 nodes.

    Exit status: 0 success; 2 bad input (one line on stderr naming it; also an ``--out`` that holds an
    earlier run, without ``--overwrite``: nothing is touched); 3 no plan; 1 the closed loop diverged, the
    mission could not run, or an output could not be written (a full disk: one line); 130 interrupted
    (after writing what ran).
    """
    from auv_bringup.metrics import SUMMARY_KEYS
    from auv_controller.core import ConfigError
    from auv_planner.planner import PlanInputError, PlanningError

    ap = ArgumentParser(prog='auv-mission', description='Run the closed-loop mission with the ROS 2 planner, '
                        'controller and simulator nodes (lockstep, sim time); --batch runs it without ROS.')
    ap.add_argument('--scenario', default='paper', help='scenario name or YAML file (default: paper)')
    ap.add_argument('--out', type=output_path, default='out/mission', help='output folder (default: out/mission)')
    ap.add_argument('--processes', action='store_true', help='one OS process per node over DDS')
    ap.add_argument('--json', action='store_true', help='print the summary as JSON on stdout')
    ap.add_argument('--no-bag', action='store_true', help='do not record the bag')
    ap.add_argument('--no-figures', action='store_true', help='do not draw the figures')
    ap.add_argument('--no-progress', action='store_true', help='no progress on stderr')
    ap.add_argument('--duration', type=float, help='override the scenario duration [s]')
    ap.add_argument('--seed', type=int, help='override the disturbance seed')
    ap.add_argument('--real-time-factor', type=float, default=0.0,
                    help='pace the sim (1 = real time; default 0 = as fast as possible)')
    ap.add_argument('--timeout', type=float, help='wall-clock limit [s]')
    ap.add_argument('--overwrite', action='store_true',
                    help='replace a run already in --out, whole, when this one completes (without it such a '
                         'folder is refused before anything is written)')
    ap.add_argument('--domain-id', type=int, help='run the nodes on this ROS domain (visible to ros2 / RViz '
                    'there); default: a private domain of this run, localhost only')
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    if args.duration is not None and not (np.isfinite(args.duration) and args.duration > 0):
        print(f'auv-mission: error: --duration must be a positive number of seconds, got {args.duration}',
              file=sys.stderr)
        return 2
    if args.seed is not None and args.seed < 0:
        print(f'auv-mission: error: --seed must be >= 0, got {args.seed}', file=sys.stderr)
        return 2
    from auv_sim.node import MIN_REAL_TIME_FACTOR
    if not (np.isfinite(args.real_time_factor) and (args.real_time_factor == 0
                                                    or MIN_REAL_TIME_FACTOR <= args.real_time_factor <= 1000)):
        print(f'auv-mission: error: --real-time-factor must be 0 (as fast as possible) or in '
              f'[{MIN_REAL_TIME_FACTOR:g}, 1000], got {args.real_time_factor}', file=sys.stderr)
        return 2
    if args.timeout is not None and not (np.isfinite(args.timeout) and args.timeout > 0):
        print(f'auv-mission: error: --timeout must be > 0, got {args.timeout}', file=sys.stderr)
        return 2
    from auv_msgs_py.domain import MAX_DOMAIN_ID
    if args.domain_id is not None and not 0 <= args.domain_id <= MAX_DOMAIN_ID:
        print(f'auv-mission: error: --domain-id must be in [0, {MAX_DOMAIN_ID}], got {args.domain_id}',
              file=sys.stderr)
        return 2
    try:
        summary = run_mission(args.scenario, args.out, processes=args.processes, record_bag=not args.no_bag,
                              progress=not args.no_progress, duration=args.duration, seed=args.seed,
                              real_time_factor=args.real_time_factor, timeout_s=args.timeout,
                              figures=not args.no_figures, overwrite=args.overwrite, domain_id=args.domain_id)
    except PlanningError as exc:
        print(f'auv-mission: planning failed: {exc}'.splitlines()[0] + _kept(exc), file=sys.stderr)
        return 3
    except (ConfigError, PlanInputError, ValueError) as exc:
        print(f'auv-mission: error: {str(exc).splitlines()[0]}{_kept(exc)}', file=sys.stderr)
        return 2
    except MissionError as exc:
        print(f'auv-mission: {str(exc).splitlines()[0]}{_kept(exc)}', file=sys.stderr)
        return 1
    except OSError as exc:
        from auv_msgs_py.atomic import write_error_line
        print(f'auv-mission: {write_error_line(exc)}{_kept(exc)}', file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        print(f'auv-mission: interrupted{_kept(exc)}', file=sys.stderr)
        return 130
    if args.json:
        print(json.dumps(jsonable(dict({k: summary.get(k) for k in SUMMARY_KEYS}, ros=summary['ros']))))
    else:
        m = summary

        def f(key, nd=3):
            v = m.get(key)
            return 'n/a' if v is None else f'{v:.{nd}f}'
        print(f'{m["scenario"]} (ROS 2, {m["ros"]["mode"]}, seed {m["seed"]}): T_f = {f("T_f", 2)} s; '
              f'max position error {f("max_position_error_m")} m (5 s..T_f), final {f("final_position_error_m")} m; '
              f'{m["ros"]["sim_time_s"]:.1f} s simulated at {f("realtime_factor", 1)}x real time; wrote {args.out}')
    if summary.get('diverged'):
        print('auv-mission: the closed loop diverged (non-finite state)', file=sys.stderr)
        return 1
    if summary.get('interrupted'):
        by = summary.get('interrupted_by') or {}
        print(f'auv-mission: interrupted by {by.get("node", "?")} ({by.get("signal", "?")}) at '
              f'{by.get("sim_time_s") or 0:.1f} s of the run\'s {by.get("duration_s") or 0:g} s: the summary covers '
              'the part that ran ("interrupted": true)', file=sys.stderr)
        return 130
    return 0


if __name__ == '__main__':
    raise SystemExit(main_ros())
