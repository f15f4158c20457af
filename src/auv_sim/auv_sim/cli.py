"""``auv-simulate``: open-loop runs of the REMUS 100 plant from a force table.

    auv-simulate --tau tau.csv --duration T [--dt h] [--actuation underactuated|full]
                 [--disturbance paper|none|FILE] [--seed S] [--params FILE]
                 [--init-xyz X Y Z] [--init-rpy-deg R P Y] [--init-nu u v w p q r] --out states.csv

``tau.csv``: header ``t,X,Y,Z,K,M,N`` (any column order), body-frame generalised forces in N and
N m, piecewise constant from each row's time to the next (zero before the first row), times
non-decreasing.  ``states.csv``: ``t,x,y,z,qx,qy,qz,qw,u,v,w,p,q,r,dX,dY,dZ,dK,dM,dN``: NED
position (m), body-to-NED quaternion, body velocities, and the disturbance applied over the step
that starts at ``t``; one row per step from ``t = 0`` to ``ceil(T / h) h``.  The default start is
at rest at the origin, level.  Saturation (which axis, how long) is reported on stderr.

Exit status: 0 success; 1 the run diverged (a non-finite state, or ``|nu|`` beyond
``auv_sim.plant.NU_DIVERGED``): one line naming the step and time, nothing written; 2 bad input (one line
naming the file, row and column, or the flag: ``--dt`` must lie in [``DT_MIN``, ``DT_MAX``] of
``auv_sim.plant``), or ``--out`` cannot be written (a full disk, a read-only folder: one line, and the
previous file, if any, is left as it was: the table is written to a temporary file and renamed).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import warnings
from pathlib import Path

import numpy as np

from auv_msgs_py import se3
from auv_msgs_py.atomic import WRITE_WAIT_S, OutputBusyError, OutputLock, atomic_file
from auv_msgs_py.cli_support import ArgumentParser, cli_main, output_path
from auv_msgs_py.inputs import MAX_TABLE_BYTES, excerpt, read_bytes

from .actuators import MODES
from .disturbances import DisturbanceConfig, DisturbanceConfigError, Disturbances
from .plant import DT_MAX, DT_MIN, Plant, divergence
from .vehicle import VehicleError, load_vehicle

__all__ = ['main', 'read_tau_csv', 'TauTable', 'InputError', 'STATE_COLUMNS']

TAU_COLUMNS = ('t', 'X', 'Y', 'Z', 'K', 'M', 'N')
STATE_COLUMNS = ('t', 'x', 'y', 'z', 'qx', 'qy', 'qz', 'qw', 'u', 'v', 'w', 'p', 'q', 'r',
                 'dX', 'dY', 'dZ', 'dK', 'dM', 'dN')


class InputError(ValueError):
    """Bad command-line input; the message is the one line printed before exit status 2."""


class TauTable:
    """Piecewise-constant force table: ``times`` (K,), ``tau`` (K, 6); ``at(t)`` the row in force."""

    def __init__(self, times: np.ndarray, tau: np.ndarray):
        self.times = times
        self.tau = tau
        self._rows = tau.tolist()

    def at(self, t: float) -> list[float]:
        # The last row whose time is <= t (1e-9 s guard against accumulated round-off).
        i = int(np.searchsorted(self.times, t + 1e-9, side='right')) - 1
        return self._rows[i] if i >= 0 else [0.0] * 6


def read_tau_csv(path: str | Path) -> TauTable:
    """Read and check ``tau.csv``; raise :class:`InputError` naming the row and the column."""
    path = Path(path)
    data = read_bytes(path, 'force table (CSV)', InputError, MAX_TABLE_BYTES)    # /dev/zero: one line, not 24 GB
    try:
        text = data.decode('utf-8-sig')   # a spreadsheet's byte-order mark is not part of 't'
    except UnicodeDecodeError as exc:
        raise InputError(f'{path}: not a text CSV file (byte {exc.start} is not UTF-8)') from None
    rows = list(csv.reader(line for line in text.splitlines() if line.strip() and not line.lstrip().startswith('#')))
    if not rows:
        raise InputError(f'{path}: empty file (expected a header {",".join(TAU_COLUMNS)})')
    header = [h.strip() for h in rows[0]]
    for col in TAU_COLUMNS:
        if col not in header:
            raise InputError(f'{path}: missing column {excerpt(col)} (header: {",".join(header)})')
    for col in header:
        if col not in TAU_COLUMNS:
            raise InputError(f'{path}: unknown column {excerpt(col)} (expected {",".join(TAU_COLUMNS)})')
    if len(set(header)) != len(header):
        raise InputError(f'{path}: duplicate column in header {",".join(header)}')
    index = [header.index(c) for c in TAU_COLUMNS]
    if len(rows) < 2:
        raise InputError(f'{path}: no data rows')
    data = np.empty((len(rows) - 1, 7))
    for r, row in enumerate(rows[1:], start=1):
        if len(row) != len(header):
            raise InputError(f'{path}: row {r}: {len(row)} fields, the header has {len(header)}')
        for j, (col, k) in enumerate(zip(TAU_COLUMNS, index)):
            cell = row[k].strip()
            try:
                value = float(cell)
            except ValueError:
                raise InputError(f'{path}: row {r}, column {excerpt(col)}: not a number ({excerpt(cell)})') from None
            if not math.isfinite(value):
                raise InputError(f'{path}: row {r}, column {excerpt(col)}: not finite ({excerpt(cell)})')
            data[r - 1, j] = value
        if r > 1 and data[r - 1, 0] < data[r - 2, 0]:
            raise InputError(f"{path}: row {r}, column 't': time decreases ({excerpt(float(data[r - 1, 0]))} after "
                             f'{excerpt(float(data[r - 2, 0]))})')
    return TauTable(data[:, 0].copy(), data[:, 1:].copy())


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog='auv-simulate', description='Open-loop REMUS 100 run from a force table.')
    p.add_argument('--tau', required=True, help='CSV with columns t,X,Y,Z,K,M,N (body frame, piecewise constant)')
    p.add_argument('--duration', required=True, type=float, help='simulated time T (s)')
    p.add_argument('--dt', type=float, default=0.01, help='integration step h (s, default 0.01)')
    p.add_argument('--actuation', choices=MODES, default='underactuated', help='actuated axes (default X, M, N)')
    p.add_argument('--disturbance', default='none', help="'paper', 'none' (default) or a disturbance YAML file")
    p.add_argument('--seed', type=int, default=0, help='seed of the random disturbance (default 0)')
    p.add_argument('--params', default=None, help='vehicle YAML (default: config/remus100.yaml)')
    p.add_argument('--init-xyz', nargs=3, type=float, metavar=('X', 'Y', 'Z'), default=(0.0, 0.0, 0.0),
                   help='initial NED position (m)')
    p.add_argument('--init-rpy-deg', nargs=3, type=float, metavar=('R', 'P', 'Y'), default=(0.0, 0.0, 0.0),
                   help='initial roll, pitch, yaw (deg, zyx)')
    p.add_argument('--init-nu', nargs=6, type=float, metavar=('u', 'v', 'w', 'p', 'q', 'r'),
                   default=(0.0,) * 6, help='initial body velocities (m/s, rad/s)')
    p.add_argument('--out', type=output_path, required=True, help='output CSV of states')
    return p


def _finite(name: str, values) -> None:
    for v in np.atleast_1d(values):
        if not math.isfinite(v):
            raise InputError(f'{name} must be finite, got {excerpt(float(v))}')


def run(args: argparse.Namespace) -> str:
    """Run the simulation described by parsed ``args``; returns the saturation report line."""
    _finite('--duration', args.duration)
    _finite('--dt', args.dt)
    if args.duration <= 0:
        raise InputError(f'--duration must be > 0, got {excerpt(args.duration)}')
    if args.dt <= 0:
        raise InputError(f'--dt must be > 0, got {excerpt(args.dt)}')
    if not DT_MIN <= args.dt <= DT_MAX:
        raise InputError(f'--dt must lie in [{DT_MIN:g}, {DT_MAX:g}] s, got {excerpt(args.dt)}')
    if args.seed < 0:
        raise InputError(f'--seed must be >= 0, got {args.seed}')
    _finite('--init-xyz', args.init_xyz)
    _finite('--init-rpy-deg', args.init_rpy_deg)
    _finite('--init-nu', args.init_nu)
    table = read_tau_csv(args.tau)
    try:
        vehicle = load_vehicle(args.params, args.actuation)
    except VehicleError as exc:
        raise InputError(f'--params: {exc}') from None
    try:
        if args.disturbance in ('paper', 'none'):
            cfg = DisturbanceConfig.preset(args.disturbance)
        else:
            cfg = DisturbanceConfig.from_yaml(args.disturbance)
    except DisturbanceConfigError as exc:
        raise InputError(f'--disturbance: {exc}') from None
    except UnicodeDecodeError as exc:
        raise InputError(f'--disturbance: {args.disturbance}: not a text file '
                         f'(byte {exc.start} is not UTF-8)') from None
    dist = Disturbances(cfg, seed=args.seed, dt=args.dt)
    g0 = se3.make_pose(se3.rpy_to_rotmat(np.radians(np.array(args.init_rpy_deg))), np.array(args.init_xyz))
    plant = Plant(vehicle.model, vehicle.limits, dist, dt=args.dt, g0=g0,
                  nu0=np.array(args.init_nu))
    steps = int(math.ceil(args.duration / args.dt - 1e-9))
    try:
        out = np.empty((steps + 1, len(STATE_COLUMNS)))
    except (MemoryError, ValueError, OverflowError):     # e.g. a typo in --duration: not numpy's traceback
        raise InputError(f'--duration {excerpt(args.duration)} / --dt {excerpt(args.dt)}: too many steps ({steps}) '
                         'to hold the output in memory') from None
    with warnings.catch_warnings():
        # a blow-up is detected on each row below and reported in one line, not as numpy warnings
        warnings.simplefilter('ignore', RuntimeWarning)
        _integrate(plant, table, out, steps)
    try:
        # the folder's one lock (auv_msgs_py.atomic.OutputLock): no write into a folder another command fills
        with OutputLock(Path(args.out).parent, 'auv-simulate', wait_s=WRITE_WAIT_S, create=False), \
                atomic_file(args.out, 'w', newline='', mkdir=False) as fh:
            fh.write(','.join(STATE_COLUMNS) + '\n')
            np.savetxt(fh, out, delimiter=',', fmt='%.17g')
    except OutputBusyError as exc:
        raise InputError(f'--out: {exc}') from None
    except OSError as exc:
        raise InputError(f'--out: cannot write {args.out} ({exc.strerror})') from None
    return plant.saturation_report()


def _integrate(plant: Plant, table: TauTable, out: np.ndarray, steps: int) -> None:
    """Fill ``out`` row by row; raise ``RuntimeError`` naming the step at the first diverged state."""
    for n in range(steps + 1):
        t = plant.t
        g = plant.g
        out[n, 0] = t
        out[n, 1:4] = g[:3, 3]
        out[n, 4:8] = se3.rotmat_to_quat(g[:3, :3])
        out[n, 8:14] = plant.nu
        if n < steps:
            res = plant.step(table.at(t))
            out[n, 14:20] = res.d
        else:
            out[n, 14:20] = plant.disturbance_at(t)
        why = divergence(g, out[n, 8:14]) if np.all(np.isfinite(out[n])) else 'non-finite state'
        if why:
            raise RuntimeError(f'the simulation diverged at step {n} (t = {t:.6g} s): {why}; nothing written')


@cli_main
def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        report = run(args)
    except InputError as exc:
        print(f'auv-simulate: error: {exc}', file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f'auv-simulate: error: {exc}', file=sys.stderr)
        return 1
    print(f'auv-simulate: {report}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
