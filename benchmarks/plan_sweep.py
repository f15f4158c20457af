"""Planner robustness sweeps: prints one JSON object (per goal: cost, residual, start, CPU and wall time).

* ``unit``: seeded random goals in the test box (+-30 m, |roll| <= 45 deg, |pitch| <= 60 deg, any yaw),
  underactuated, unit weights, from the identity;
* ``weights``: the same box with random weights (log-uniform in [0.1, 10]) and random start poses
  (+-10 m, |roll|, |pitch| <= 30 deg, any yaw);
* ``symmetric``: goals symmetric about body x (``(Rx(phi), (L, 0, 0))``: runs with roll, rolls in
  place) and nearly symmetric ones (0.05-1 deg of pitch or yaw, 1-5 cm of sway or heave off them).

The summary gives failures, the slowest goals and time quantiles.  ``--compare FILE`` (an earlier
output of this script, e.g. from another branch) adds per-goal cost differences: costlier
(> 1e-7 relative), cheaper, and the CPU-time medians side by side.

Run: ``.venv/bin/python benchmarks/plan_sweep.py [--unit N] [--weights N] [--symmetric] [--seed S]
[--max-time S] [--compare FILE]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from auv_msgs_py import se3
from auv_planner import kernels
from auv_planner.planner import PlanningError, plan


def _pose(xyz, rpy_deg):
    return se3.make_pose(se3.rpy_to_rotmat(np.radians(rpy_deg)), np.asarray(xyz, dtype=float))


def _box_goal(rng):
    """A goal in the test box: +-30 m, |roll| <= 45 deg, |pitch| <= 60 deg, any yaw."""
    xyz = rng.uniform(-30, 30, 3)
    return _pose(xyz, [rng.uniform(-45, 45), rng.uniform(-60, 60), rng.uniform(-180, 180)])


def unit_goals(n, seed):
    rng = np.random.default_rng(seed)
    return [(f'unit_{i}', None, _box_goal(rng), (1.0,) * 6) for i in range(n)]


def weight_goals(n, seed):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        gd = _box_goal(rng)
        w = tuple(float(x) for x in np.exp(rng.uniform(np.log(0.1), np.log(10.0), 6)))
        g0 = _pose(rng.uniform(-10, 10, 3), [rng.uniform(-30, 30), rng.uniform(-30, 30), rng.uniform(-180, 180)])
        out.append((f'weights_{i}', g0, gd, w))
    return out


def symmetric_goals():
    out = []
    for L, phi in [(20, 179), (10, 30), (10, 90), (10, 150), (5, 150), (20, 120), (20, 60), (10, 60), (-8, 45),
                   (3, 20), (30, 179), (10, 179), (40, 90), (0, 20), (0, 90), (0, 179), (15, -100), (-12, 135),
                   (25, 30), (60, 45)]:
        out.append((f'sym_{L}m_roll{phi}', None, _pose([L, 0, 0], [phi, 0, 0]), (1.0,) * 6))
    for L, phi, kind, v in [(10, 30, 'pitch', 0.05), (10, 30, 'sway', 0.01), (20, 179, 'pitch', 0.1),
                            (10, 90, 'yaw', 0.2), (20, 120, 'sway', 0.05), (5, 150, 'pitch', 1.0),
                            (10, 60, 'heave', 0.02), (-8, 45, 'pitch', 0.5)]:
        xyz, rpy = [L, 0.0, 0.0], [phi, 0.0, 0.0]
        if kind in ('pitch', 'yaw'):
            rpy[1 if kind == 'pitch' else 2] = v
        else:
            xyz[1 if kind == 'sway' else 2] = v
        out.append((f'near_{L}m_roll{phi}_{kind}{v}', None, _pose(xyz, rpy), (1.0,) * 6))
    return out


def run(goals, max_time):
    rows = []
    for name, g0, gd, w in goals:
        t0, c0 = time.perf_counter(), time.process_time()
        row = {'goal': name, 'xyz': gd[:3, 3].tolist(),
               'rpy_deg': np.degrees(se3.rotmat_to_rpy(gd[:3, :3])).round(4).tolist(), 'weights': list(w)}
        try:
            with np.errstate(all='ignore'):
                p = plan(g0, gd, weights=w, time_law=None, max_time=max_time)
            row.update(cost=p.cost, residual=p.residual_norm, start=p.start, segments=p.segments,
                       integrator=p.integrator)
        except PlanningError as e:
            row.update(cost=None, error=' '.join(str(e).split())[:200])
        row.update(wall_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0)
        rows.append(row)
        print(f"{name:32s} {row['cpu_s']:7.3f} s  J={row.get('cost')}", file=sys.stderr)
    return rows


def summary(rows):
    ok = [r for r in rows if r['cost'] is not None]
    cpu = np.array([r['cpu_s'] for r in rows])
    return {'goals': len(rows), 'converged': len(ok), 'failed': [r['goal'] for r in rows if r['cost'] is None],
            'max_residual': max((r['residual'] for r in ok), default=None),
            'cpu_s_median': float(np.median(cpu)), 'cpu_s_p90': float(np.quantile(cpu, 0.9)),
            'cpu_s_max': float(cpu.max()), 'wall_s_max': float(max(r['wall_s'] for r in rows)),
            'slowest': [(r['goal'], round(r['cpu_s'], 3)) for r in sorted(rows, key=lambda r: -r['cpu_s'])[:5]]}


def compare(rows, ref_rows):
    ref = {r['goal']: r for r in ref_rows}
    costlier, cheaper, both = [], [], []
    for r in rows:
        q = ref.get(r['goal'])
        if q is None or r['cost'] is None or q.get('cost') is None:
            continue
        d = (r['cost'] - q['cost']) / q['cost']
        both.append((r['cpu_s'], q['cpu_s']))
        if d > 1e-7:
            costlier.append((r['goal'], q['cost'], r['cost'], d))
        elif d < -1e-7:
            cheaper.append((r['goal'], q['cost'], r['cost'], d))
    return {'compared': len(both), 'costlier_gt_1e-7': costlier, 'cheaper_gt_1e-7': cheaper,
            'cpu_s_median_this': float(np.median([a for a, _ in both])) if both else None,
            'cpu_s_median_reference': float(np.median([b for _, b in both])) if both else None,
            'only_this_converged': [r['goal'] for r in rows if r['cost'] is not None
                                    and ref.get(r['goal'], {}).get('cost', 0) is None],
            'only_reference_converged': [r['goal'] for r in rows if r['cost'] is None
                                         and ref.get(r['goal'], {}).get('cost') is not None]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--unit', type=int, default=60, help='random unit-weight goals')
    ap.add_argument('--weights', type=int, default=0, help='random-weight goals from random start poses')
    ap.add_argument('--symmetric', action='store_true', help='goals symmetric and nearly symmetric about x')
    ap.add_argument('--seed', type=int, default=2027)
    ap.add_argument('--max-time', type=float, default=60.0)
    ap.add_argument('--compare', help='an earlier output of this script')
    args = ap.parse_args()
    kernels.ready(wait=600)
    plan(None, _pose([5, 15, 2], [0, 10, 150]), time_law=None)          # warm every path once
    out = {'seed': args.seed, 'max_time_s': args.max_time, 'sets': {}}
    sets = {'unit': unit_goals(args.unit, args.seed) if args.unit else [],
            'weights': weight_goals(args.weights, args.seed) if args.weights else [],
            'symmetric': symmetric_goals() if args.symmetric else []}
    ref = json.load(open(args.compare)) if args.compare else None
    for key, goals in sets.items():
        if not goals:
            continue
        rows = run(goals, args.max_time)
        d = {'summary': summary(rows), 'rows': rows}
        if ref is not None and key in ref.get('sets', {}):
            d['compare'] = compare(rows, ref['sets'][key]['rows'])
        out['sets'][key] = d
    print(json.dumps(out, indent=1))


if __name__ == '__main__':
    main()
