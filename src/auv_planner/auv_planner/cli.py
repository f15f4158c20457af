"""``auv-plan``: plan an energy-optimal manoeuvre from the command line.

    auv-plan --goal-xyz X Y Z --goal-rpy-deg R P Y [--start-xyz X Y Z --start-rpy-deg R P Y]
             [--weights c_u c_v c_w c_p c_q c_r | --weights energy] [--actuation underactuated|full]
             [--steps N] [--integrator paper|rkmk4] [--time-law uniform|rest-to-rest] [--max-time S]
             [--json] [--out plan.npz]

Positions in metres (NED), angles in degrees, ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (Fossen's zyx).
Exit status: 0 success; 2 bad input (also an existing directory as ``--out``); 3 no plan (no start
converged, or none within ``--max-time``); 4 the plan converged but no time law keeps the forces
within the limits (the plan is still printed, with ``time_law_feasible: false`` and
``time_law_reason``); 5 ``--out`` could not be written (full disk, permissions: nothing is left
at the ``--out`` path).  Every failure is one line on stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile

import numpy as np

from auv_msgs_py import se3
from auv_msgs_py.atomic import WRITE_WAIT_S, OutputBusyError, OutputLock
from auv_msgs_py.cli_support import ArgumentParser, cli_main, output_path
from auv_msgs_py.inputs import excerpt

from . import kernels
from .integrators import INTEGRATORS
from .plan_inputs import STAGES, load_defaults
from .plan_result import PlanInputError, PlanningError, PlanRefused, TimeLawInfeasible
from .planner import plan
from .time_law import TIME_LAWS

EXIT_OK, EXIT_INPUT, EXIT_NO_PLAN, EXIT_TIME_LAW, EXIT_WRITE = 0, 2, 3, 4, 5


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog='auv-plan', description='Energy-optimal SE(3) manoeuvre for REMUS 100 '
                '(Henninger, von Ellenrieder, Biggs: extremals, Lie group integrator, shooting, time law).')
    p.add_argument('--goal-xyz', nargs=3, type=float, required=True, metavar=('X', 'Y', 'Z'),
                   help='goal position in NED (m)')
    p.add_argument('--goal-rpy-deg', nargs=3, type=float, required=True, metavar=('R', 'P', 'Y'),
                   help='goal roll, pitch, yaw (deg), R = Rz(yaw) Ry(pitch) Rx(roll)')
    p.add_argument('--start-xyz', nargs=3, type=float, default=[0.0, 0.0, 0.0], metavar=('X', 'Y', 'Z'))
    p.add_argument('--start-rpy-deg', nargs=3, type=float, default=[0.0, 0.0, 0.0], metavar=('R', 'P', 'Y'))
    p.add_argument('--weights', nargs='+', default=[1.0] * 6, metavar='C',
                   help="cost weights of paper (9): six numbers c_u c_v c_w c_p c_q c_r, or 'energy' (the "
                        "largest diagonal C <= M of the kinetic-energy metric, paper (10)-(11), max det C)")
    p.add_argument('--actuation', default='underactuated', help="'underactuated' (X, M, N) or 'full'")
    p.add_argument('--steps', type=int, default=None, help='integrator steps N (default: config/planner.yaml)')
    p.add_argument('--integrator', default=None, help=f'one of {", ".join(INTEGRATORS)}')
    p.add_argument('--time-law', default='uniform', help=f'one of {", ".join(TIME_LAWS)}')
    p.add_argument('--margin', type=float, default=1.0, help='fraction of the actuator limits to use (0, 1]')
    p.add_argument('--segments', type=int, default=None, help='multiple-shooting segments')
    p.add_argument('--mesh', default=None, help="'graded' or 'uniform'")
    p.add_argument('--max-time', type=float, default=None, metavar='S',
                   help='give up after S seconds of planning, exit 3 (default: config/planner.yaml max_time, 30 s)')
    p.add_argument('--stage', default=None, choices=STAGES,
                   help="'dynamic': the underactuated vehicle's plan is a trajectory of its own dynamics (X, M, N "
                        "within limits, Y = Z = K = 0; auv_planner.dynamic), the paper's plan its first guess; "
                        "'kinematic': the paper's plan alone (default: config/planner.yaml stage)")
    p.add_argument('--terminal-pitch-deg', type=float, default=None, metavar='DEG',
                   help='dynamic stage: the pitch to arrive with (default: free, the cheapest)')
    p.add_argument('--terminal-pitch', default='free', choices=('free', 'hold'),
                   help="dynamic stage: 'hold' arrives with the station keeper's tilt for the steady disturbance "
                        "(what a scenario's planner.terminal_pitch: hold does); 'free' (default): the cheapest")
    p.add_argument('--steady-disturbance', type=float, nargs=6, default=None, metavar=('X', 'Y', 'Z', 'K', 'M', 'N'),
                   help='dynamic stage: the steady body-frame disturbance [N, N m] to plan with, e.g. the '
                        "paper's constant parts 1 1 5 0 0 0 (default: none, calm water)")
    p.add_argument('--json', action='store_true', help='print one JSON object')
    p.add_argument('--out', type=output_path, default=None,
                   help="write the plan (sampled reference and extremal) to an .npz file ('.npz' is appended "
                        'when missing; an existing directory is refused)')
    return p


def _weights(values):
    """``--weights``: six numbers, or the single word ``energy``."""
    if len(values) == 1 and values[0] == 'energy':
        return 'energy'
    if len(values) != 6:
        raise PlanInputError(f"--weights: expected 6 numbers (c_u c_v c_w c_p c_q c_r) or 'energy', got {values}")
    try:
        return [float(v) for v in values]
    except (TypeError, ValueError):
        raise PlanInputError(f"--weights: expected 6 numbers or 'energy', got {values}") from None


def _out_path(path: str) -> str:
    """The file ``--out`` names (``np.savez`` appends ``.npz``); an existing directory is bad input."""
    target = path if path.endswith('.npz') else path + '.npz'
    for p in (path, target):
        if os.path.isdir(p):
            raise PlanInputError(f'--out {excerpt(path)}: is an existing directory '
                                 f'(give a file name, e.g. {path}/plan.npz)')
    return target


def _finite(name: str, values) -> None:
    vals = list(values) if isinstance(values, (list, tuple)) else [values]
    for v in vals:
        if v is not None and not math.isfinite(v):
            raise PlanInputError(f'{name}: must be finite, got {vals}')


def _pose(xyz, rpy_deg) -> np.ndarray:
    return se3.make_pose(se3.rpy_to_rotmat(np.radians(rpy_deg)), np.asarray(xyz, dtype=float))


def _save(path: str, result) -> None:
    """Write the plan to ``path`` atomically: a temporary file beside it, renamed at the end, so a
    failure (full disk, ...) leaves nothing at ``path`` (and the temporary file is removed)."""
    tr = result.trajectory
    ex = result.extremal
    data = {'s_nodes': ex.s, 'g_nodes': ex.g, 'mu_nodes': ex.mu, 'xi_nodes': ex.xi, 'costate0': result.costate0,
            'cost': result.cost, 'weights': result.weights, 'g0': result.g0, 'gd': result.gd,
            'summary_json': json.dumps(result.to_dict())}
    if tr is not None:
        t = tr.times(501)
        g, V, Vd = tr.sample_many(t)
        data.update({'t': t, 'g_star': g, 'V_star': V, 'V_star_dot': Vd, 'tau_star': tr.tau_star(t), 'T_f': tr.T_f})
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix='.' + os.path.basename(path) + '.', suffix='.tmp', dir=d)
    try:
        with os.fdopen(fd, 'wb') as f:
            np.savez(f, **data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


@cli_main
def main(argv=None) -> int:
    try:
        return _main(argv)
    finally:
        # a first run after install compiles the kernels in the background: let it finish (after
        # the output), so that the on-disk cache is written and the next run starts warm
        sys.stdout.flush()
        kernels.wait_compiled()


def _print_text(d) -> None:
    print(f"converged {d['converged']}  cost J = {d['cost']:.6f}  residual {d['residual_norm']:.2e}  "
          f"S(P0) = {d['euler_error']:.2e}  start '{d['start']}'  local optima seen {d['local_optima_seen']}")
    print(f"costate0 (u v w p q r) = {np.array2string(np.array(d['costate0']), precision=4)}")
    print(f"solve {d['solve_time_s'] * 1e3:.1f} ms, {d['iterations']} iterations, {d['segments']} segments "
          f"x {d['steps'] // d['segments']} {d['integrator']} steps")
    if d.get('weights_mode') == 'energy':
        print(f"weights energy (largest diagonal C <= M, max det C): c = "
              f"{np.array2string(np.array(d['weights']), precision=6)}")
    if d['T_f'] is not None:
        print(f"time law {d['time_law']}: T_f = {d['T_f']:.3f} s, tau_peak = "
              f"{np.array2string(np.array(d['tau_peak']), precision=3)}, limit = "
              f"{np.array2string(np.array(d['tau_limit']), precision=3)}, unactuated peak = "
              f"{np.array2string(np.array(d['tau_unactuated_peak']), precision=3)}")
    elif d.get('time_law_reason'):
        print(f"time law {d['time_law'] or 'none'}: infeasible")
    if d.get('stage') == 'dynamic':
        print(f"dynamic stage: {d['answer']}, T_f = {d['T_f']:.3f} s (kinematic {d['kinematic_T_f']:.3f} s), "
              f"feasibility residual {d['feasibility_residual']:.3f} N, energy {d['energy']:.1f} J, "
              f"{d['dynamic_iterations']} iterations, {d['dynamic_solve_time_s']:.2f} s, guess {d['dynamic_guess']}")
        if any(d['steady_disturbance']):
            print(f"  planned for the steady disturbance (X Y Z K M N) = {d['steady_disturbance']} N, N m")
        for change in d['changes']:
            print(f'  changed: {change}')
    elif d.get('answer') == 'unchecked':
        print(f"stage kinematic: the paper's plan alone, not checked against the vehicle's dynamics "
              f"(needs up to {d['feasibility_residual']:.3g} N of Y, Z, K; --stage dynamic plans one it can fly)")


def _main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    time_law_failed = False
    try:
        for name in ('goal_xyz', 'goal_rpy_deg', 'start_xyz', 'start_rpy_deg', 'margin', 'max_time',
                     'terminal_pitch_deg', 'steady_disturbance'):
            _finite('--' + name.replace('_', '-'), getattr(args, name))
        weights = _weights(args.weights)
        if weights != 'energy':
            _finite('--weights', weights)
        max_time = load_defaults()['max_time'] if args.max_time is None else args.max_time
        if not max_time > 0.0:
            raise PlanInputError(f'--max-time: must be a positive number of seconds, got {args.max_time}')
        if args.terminal_pitch == 'hold' and args.terminal_pitch_deg is not None:
            raise PlanInputError(f'--terminal-pitch hold and --terminal-pitch-deg {args.terminal_pitch_deg:g}: '
                                 f'give one of them')
        out_path = _out_path(args.out) if args.out else None
        kernels.settled()       # one code path: the bits of the batch runner's plan (kernels.settled)
        try:
            result = plan(_pose(args.start_xyz, args.start_rpy_deg), _pose(args.goal_xyz, args.goal_rpy_deg),
                          weights=weights, actuation=args.actuation, steps=args.steps,
                          integrator=args.integrator, time_law=args.time_law, margin=args.margin,
                          segments=args.segments, mesh=args.mesh, max_time=max_time, stage=args.stage,
                          terminal_pitch=('hold' if args.terminal_pitch == 'hold' else None)
                          if args.terminal_pitch_deg is None else math.radians(args.terminal_pitch_deg),
                          steady_disturbance=args.steady_disturbance)
        except TimeLawInfeasible as e:
            result = e.plan
            time_law_failed = True
        except PlanRefused as e:
            # the third answer: the converged kinematic plan is no plan the vehicle can fly
            if args.json:
                print(json.dumps(dict(e.plan.to_dict(), refusal=str(e))))
            sys.stderr.write(f'auv-plan: no plan: {e}\n')
            return EXIT_NO_PLAN
    except PlanInputError as e:
        sys.stderr.write(f'auv-plan: bad input: {e}\n')
        return EXIT_INPUT
    except PlanningError as e:
        sys.stderr.write(f'auv-plan: no plan: {e}\n')
        return EXIT_NO_PLAN
    except Exception as e:  # noqa: BLE001 - never a traceback: any other failure is "no plan", on one line
        msg = ' '.join(str(e).split())
        sys.stderr.write(f'auv-plan: no plan: goal xyz={list(args.goal_xyz)} rpy_deg={list(args.goal_rpy_deg)}: '
                         f'{type(e).__name__}: {msg}\n')
        return EXIT_NO_PLAN
    if out_path:
        try:
            # the folder's one lock (auv_msgs_py.atomic.OutputLock): no write into a folder another command fills
            with OutputLock(os.path.dirname(os.path.abspath(out_path)), 'auv-plan', wait_s=WRITE_WAIT_S, create=False):
                _save(out_path, result)
        except OutputBusyError as e:
            sys.stderr.write(f'auv-plan: bad input: --out {e} (nothing written)\n')
            return EXIT_INPUT
        except OSError as e:
            sys.stderr.write(f'auv-plan: cannot write --out {excerpt(out_path)}: {e.strerror or e} (nothing written)\n')
            return EXIT_WRITE
    d = result.to_dict()
    if args.json:
        print(json.dumps(d))
    else:
        _print_text(d)
    if time_law_failed or d['time_law_feasible'] is False:
        sys.stderr.write(f"auv-plan: time law infeasible: {d['time_law_reason']}\n")
        return EXIT_TIME_LAW
    return EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
