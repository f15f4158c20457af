"""``auv-mission``: the paper's closed-loop mission from the command line.

::

    auv-mission --batch --scenario NAME [--seed S] [--out DIR] [--json]
                [--variant full|no-observer|no-pose-feedback|paper-literal] [--duration T]

``--batch`` runs the ROS-free closed loop (``auv_bringup.batch.run_scenario``): plan, then
controller core + plant.  ``--json`` prints one JSON object with the keys of
``metrics.SUMMARY_KEYS``; ``--out DIR`` writes ``summary.json`` (that object plus the full metrics
under ``"details"``), ``series.npz`` (the time series) and the figures (``figures.py``).
Without ``--batch`` it is the main job: the three ROS 2 nodes (planner, controller, simulator) in one
process with rclpy executors, sim time, lockstep (``auv_bringup.mission.main_ros``; ``--processes``
runs each node as its own OS process over DDS).  Exit status: 0 success, 2 bad input (one line on
stderr naming it; also an ``--out`` that holds an earlier ROS run, without ``--overwrite``), 3 when the
planner finds no plan, 1 when the closed loop diverges or the output cannot be written (a full disk, a
read-only folder: one line, and nothing partial is left looking whole), 130 when interrupted (after
writing what ran).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from auv_msgs_py.cli_support import ArgumentParser, cli_main, output_path

__all__ = ['main', 'build_parser']


def build_parser() -> argparse.ArgumentParser:
    from .run_config import VARIANTS
    p = ArgumentParser(prog='auv-mission',
                       description="The paper's closed-loop mission (planner, controller, REMUS 100).",
                       epilog='Without --batch: the ROS 2 node suite in one process (sim time, lockstep), with the '
                              'further options --processes, --no-bag, --no-figures, --no-progress, '
                              '--real-time-factor R, --timeout S and --domain-id N (default: a private ROS domain '
                              'of the run).')
    p.add_argument('--batch', action='store_true', help='run the ROS-free batch loop')
    p.add_argument('--scenario', default='paper', help='scenario name or YAML file (default: paper)')
    p.add_argument('--seed', type=int, default=None, help='disturbance seed (default: the scenario\'s)')
    p.add_argument('--duration', type=float, default=None, help='run length [s] (default: the scenario\'s)')
    p.add_argument('--variant', default='full', choices=sorted(VARIANTS), help='controller variant (ablations)')
    p.add_argument('--out', type=output_path, default=None, help='folder for summary.json, series.npz and the figures')
    p.add_argument('--json', action='store_true', help='print the summary as one JSON object')
    p.add_argument('--no-figures', action='store_true', help='with --out: skip the PNG figures')
    p.add_argument('--overwrite', action='store_true',
                   help='accepted in both modes; a batch run always replaces the previous batch files of --out as '
                        'one set (the ROS mode refuses an --out holding a run without it)')
    return p


def _write_batch_output(args, result, summ: dict, limits) -> int:
    """``--out``: the figures, ``series.npz`` and ``summary.json`` (last) as one set (``auv_msgs_py.atomic.FileSet``):
    all written under temporary names and renamed at the end, so a failure (a full disk, a read-only folder)
    leaves the folder as it was; a previous run's files of the same names are replaced together.  Returns
    the exit status (0, or 2: ``--out`` is not a folder, 1: the output could not be written)."""
    from auv_msgs_py.atomic import WRITE_WAIT_S, FileSet, OutputBusyError, OutputLock, write_error_line

    from .figures import FIGURE_NAMES, save_figures
    from .metrics import jsonable

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        sys.stderr.write(f'auv-mission: error: --out {args.out}: exists and is not a folder\n')
        return 2
    try:
        # the folder's one lock: a ROS run or a campaign writing there refuses this, a batch writer is waited for
        with OutputLock(out, 'auv-mission', wait_s=WRITE_WAIT_S), \
                FileSet(out, [*FIGURE_NAMES, 'series.npz', 'summary.json']) as files:
            if not args.no_figures:
                save_figures(result, out, limits=limits, files=files)
            np.savez_compressed(files.path('series.npz'), **result.series)
            files.write('summary.json', json.dumps(dict(summ, variant=result.variant, seed=result.scenario.seed,
                                                        details=jsonable(result.metrics)), indent=2) + '\n')
    except OutputBusyError as exc:
        sys.stderr.write(f'auv-mission: error: --out {exc} (nothing of this run was written)\n')
        return 2
    except OSError as exc:
        sys.stderr.write(f'auv-mission: {write_error_line(exc)} (nothing of this run was written to {args.out})\n')
        return 1
    return 0


@cli_main
def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if '--batch' not in argv and not {'-h', '--help'} & set(argv):
        from .mission import main_ros
        return main_ros(argv)
    args = build_parser().parse_args(argv)
    from auv_controller.core import ConfigError
    from auv_planner.planner import PlanInputError, PlanningError

    from .batch import make_models, run_scenario
    from .metrics import jsonable, summary

    if args.seed is not None and args.seed < 0:
        sys.stderr.write(f'auv-mission: error: --seed must be >= 0, got {args.seed}\n')
        return 2
    if args.duration is not None and not (np.isfinite(args.duration) and args.duration > 0):
        sys.stderr.write(f'auv-mission: error: --duration must be a positive number of seconds, got {args.duration}\n')
        return 2
    try:
        result = run_scenario(args.scenario, variant=args.variant, seed=args.seed, duration=args.duration)
    except (PlanInputError, ConfigError) as exc:
        sys.stderr.write(f'auv-mission: error: {exc}\n')
        return 2
    except PlanningError as exc:
        sys.stderr.write(f'auv-mission: planning failed: {exc}\n')
        return 3
    except FloatingPointError as exc:
        sys.stderr.write(f'auv-mission: the closed loop failed: {exc}\n')
        return 1
    except MemoryError:     # the time series of an absurd --duration: bad input, not a numpy traceback
        what = f'--duration {args.duration}' if args.duration is not None else f'{args.scenario}: duration'
        sys.stderr.write(f'auv-mission: error: {what}: too long to hold the time series in memory\n')
        return 2
    except ValueError as exc:
        sys.stderr.write(f'auv-mission: error: {str(exc).splitlines()[0]}\n')
        return 2
    summ = jsonable(summary(result.metrics, result.scenario.name))
    if args.out:
        code = _write_batch_output(args, result, summ, make_models(result.scenario)[2])
        if code:
            return code
    if args.json:
        print(json.dumps(summ))
    else:
        m = result.metrics

        def f(key, nd=3):
            v = m.get(key)
            return 'n/a' if v is None else f'{v:.{nd}f}'
        print(f'{result.scenario.name} ({result.variant}, seed {result.scenario.seed}): T_f = {f("T_f", 2)} s; '
              f'max position error {f("max_position_error_m")} m (5 s..T_f), final {f("final_position_error_m")} m; '
              f'RMS velocity error {f("rms_velocity_error", 4)}; observer smooth ratio '
              f'{f("observer_rms_error_smooth_ratio")}; {f("realtime_factor", 0)}x real time'
              + (f'; wrote {args.out}' if args.out else ''))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
