"""Degenerate-goal sweep for the underactuated planner: prints one JSON object.

Goals (start = identity, unit weights): zero translation with a single rotation about x, y or z by
+-10 ... +-179 deg; translation along one axis only (+-10 m) with a single rotation; tiny translations
(1e-3 m) with and without roll; corners of the test box (+-30 m, roll +-45, pitch +-60, yaw 180).
Reports per kind: goals, converged (residual <= 1e-9), worst residual, median / max solve time, and
the failures.  ``--quick`` runs a subset.

    .venv/bin/python benchmarks/plan_degenerate.py [--quick]
"""

import itertools
import json
import sys
import time

import numpy as np

from auv_msgs_py import se3
from auv_planner.planner import PlanningError, plan


def goals(quick=False):
    angles = (10, 20, 45, 90, 135, 179) if not quick else (20, 90, 179)
    out = []
    for ax, a, sg in itertools.product(range(3), angles, (1, -1)):
        rpy = [0.0, 0.0, 0.0]
        rpy[ax] = sg * a
        out.append(('rotation-in-place', [0.0, 0.0, 0.0], rpy))
    rots = ([30, 0, 0], [-45, 0, 0], [0, 30, 0], [0, -60, 0], [0, 0, 90], [0, 0, 180], [0, 0, 0])
    for ax, sg, rpy in itertools.product(range(3), (1, -1), rots if not quick else rots[::2]):
        xyz = [0.0, 0.0, 0.0]
        xyz[ax] = 10.0 * sg
        out.append(('one-axis-translation', xyz, list(rpy)))
    for ax, rpy in itertools.product(range(3), ([0, 0, 0], [20, 0, 0], [0, 0, 90])):
        xyz = [0.0, 0.0, 0.0]
        xyz[ax] = 1e-3
        out.append(('tiny-translation', xyz, list(rpy)))
    for sx, sy, sz in itertools.product((1, -1), repeat=3):
        if quick and sy < 0:
            continue
        out.append(('box-corner', [30.0 * sx, 30.0 * sy, 30.0 * sz], [45.0 * sx, 60.0 * sz, 180.0]))
    return out


def main():
    quick = '--quick' in sys.argv
    plan(None, se3.make_pose(np.eye(3), np.array([5.0, 1.0, 0.0])), time_law=None)   # warm up
    rows = []
    for kind, xyz, rpy in goals(quick):
        gd = se3.make_pose(se3.rpy_to_rotmat(np.radians(rpy)), np.array(xyz))
        t0 = time.perf_counter()
        try:
            p = plan(None, gd, time_law=None)
            row = {'kind': kind, 'xyz': xyz, 'rpy_deg': rpy, 'converged': bool(p.residual_norm <= 1e-9),
                   'residual': p.residual_norm, 'cost': p.cost, 'start': p.start}
        except PlanningError as e:
            row = {'kind': kind, 'xyz': xyz, 'rpy_deg': rpy, 'converged': False, 'residual': None,
                   'error': str(e)}
        row['time_s'] = time.perf_counter() - t0
        rows.append(row)
        print(json.dumps(row), file=sys.stderr)
    summary = {}
    for kind in dict.fromkeys(r['kind'] for r in rows):
        rs = [r for r in rows if r['kind'] == kind]
        ts = [r['time_s'] for r in rs]
        res = [r['residual'] for r in rs if r['residual'] is not None]
        summary[kind] = {'goals': len(rs), 'converged': sum(r['converged'] for r in rs),
                         'worst_residual': max(res) if res else None,
                         'median_time_s': float(np.median(ts)), 'max_time_s': float(np.max(ts)),
                         'failures': [[r['xyz'], r['rpy_deg']] for r in rs if not r['converged']]}
    print(json.dumps({'summary': summary, 'total': len(rows), 'converged': sum(r['converged'] for r in rows)}))


if __name__ == '__main__':
    main()
