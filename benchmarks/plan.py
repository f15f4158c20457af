"""Planner benchmark: prints one JSON object (every ratio measured side by side in this run).

* ``table``: per goal (33 goals of all kinds: the README's cases, seeded random goals in the test box,
  lateral / backward / in-place / tiny goals, near-symmetric and hard goals, fully actuated with
  isotropic and anisotropic weights), the median wall time of ``plan(time_law=None)`` (warm, ``R``
  repeats) and of CasADi 3.8 + IPOPT direct multiple shooting of the same problem
  (``plan_ipopt.py``: N = 200, RK4, started from the straight line + slerp), interleaved goal by goal;
  both costs, both residuals / statuses, and the relative cost difference; and beside them the tight
  baseline (``plan_ipopt.IpoptQuatBaseline``: unit quaternion state, one SX graph, N = 4 lambda in
  [40, 200] per goal), whose medians and ratio are under ``medians.<mode>.tight`` (also over the goals
  where all three converge).
* ``medians``: over the goals where both converge, per actuation mode: our median, IPOPT's median,
  their ratio (and the median of per-goal ratios); our worst case; the goals IPOPT failed on or
  ended on a costlier local optimum (> 1e-3 relative: its transcription alone is ~1e-5..2e-4 above).
* ``optimality``: where both converge, the planner's cost is never above IPOPT's by more than 1e-6
  relative (IPOPT's transcription is coarser: its costs are ~1e-5 above ours on smooth goals).
* ``first_plan``: ``auv-plan``-like first plan in a fresh process, with a cold kernel cache (an empty
  ``NUMBA_CACHE_DIR``: the state right after a fresh install that did not warm it) and warm.
* ``replan``: replanning from a moving vehicle (on the previous plan at s = 0.1, 0.3, 0.5, with a small
  offset), cold and with ``warm_start`` = the previous plan: median times and the cost difference.
* ``convergence``: cost error against step count of both integrators (observed order).
* ``aims``: the issue's targets evaluated from the numbers above.

Run: ``.venv/bin/python benchmarks/plan.py [--quick] [--repeats R] [--no-ipopt]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from auv_msgs_py import se3
from auv_planner import kernels
from auv_planner.planner import PlanningError, plan

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

# the tight baseline's wall-time cap per solve [s] (its failures, like the other baseline's, take minutes
# to reach 3000 iterations; a capped solve counts as failed, as it would anyway)
TIGHT_WALL_S = 60.0


def _pose(xyz, rpy_deg):
    return se3.make_pose(se3.rpy_to_rotmat(np.radians(rpy_deg)), np.asarray(xyz, dtype=float))


def goal_set():
    """``(name, actuation, weights, gd)`` for the 33 goals (fixed seed)."""
    out = [
        ('paper24_straight', [20, 0, 0], [0, 0, 0]),
        ('turn_150_README', [5, 15, 2], [0, 10, 150]),
        ('turn_120', [6, 8, 3], [10, 15, 120]),
        ('lateral', [0, 15, -5], [0, 0, 0]),
        ('dive_pitch30', [15, 0, 10], [0, 30, 0]),
        ('u_turn', [-10, 5, 0], [0, 0, 180]),
        ('roll40_offset', [12, 4, -3], [40, 0, 20]),
        ('far_corner', [-28, 25, 20], [-30, -45, 135]),
        ('backward_10', [-10, 0, 0], [0, 0, 0]),
        ('yaw_90_in_place', [0, 0, 0], [0, 0, 90]),
        ('roll_90_in_place', [0, 0, 0], [90, 0, 0]),
        ('tiny_1mm_sway', [0, 1e-3, 0], [0, 0, 0]),
        ('run_x_roll30_symmetric', [10, 0, 0], [30, 0, 0]),
        ('run_x_roll30_pitch0.05', [10, 0, 0], [30, 0.05, 0]),
        ('run_x_roll30_sway1cm', [10, 0.01, 0], [30, 0, 0]),
        ('run_20_roll179', [20, 0, 0], [179, 0, 0]),
        ('far_100m', [80, -50, 30], [0, 20, -60]),
    ]
    goals = [(n, 'underactuated', (1.0,) * 6, _pose(x, r)) for n, x, r in out]
    rng = np.random.default_rng(2026)
    for i in range(8):
        xyz = rng.uniform(-30, 30, 3)
        rpy = [rng.uniform(-45, 45), rng.uniform(-60, 60), rng.uniform(-180, 180)]
        goals.append((f'random_{i}', 'underactuated', (1.0,) * 6, _pose(xyz, rpy)))
    full = [('full_paper24', [20, 0, 0], [0, 0, 0]), ('full_depth_3m', [10, 0, 3], [0, 0, 0]),
            ('full_turn', [5, 15, 2], [0, 10, 150]), ('full_lateral', [0, 15, -5], [0, 0, 0]),
            ('full_roll45', [-12, 18, 6], [45, 30, -100]), ('full_far_corner', [-28, 25, 20], [-30, -45, 135])]
    goals += [(n, 'full', (1.0,) * 6, _pose(x, r)) for n, x, r in full]
    goals.append(('full_aniso_turn', 'full', (1.0, 4.0, 4.0, 2.0, 1.0, 1.0), _pose([5, 15, 2], [0, 10, 150])))
    goals.append(('full_aniso_lateral', 'full', (2.0, 1.0, 3.0, 1.0, 2.0, 0.5), _pose([0, 15, -5], [20, 0, 0])))
    return goals


def _time_ours(gd, actuation, weights, repeats):
    ts, p, err = [], None, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        try:
            with np.errstate(all='ignore'):
                p = plan(None, gd, weights=weights, actuation=actuation, time_law=None)
        except PlanningError as e:
            err = ' '.join(str(e).split())[:200]
        ts.append(time.perf_counter() - t0)
    return p, err, float(np.median(ts)), float(np.max(ts))


def bench_table(repeats, ipopt_repeats, use_ipopt):
    baselines = {}
    rows = []
    for name, actuation, weights, gd in goal_set():
        p, err, t_ours, t_ours_max = _time_ours(gd, actuation, weights, repeats)
        row = {'goal': name, 'actuation': actuation, 'weights': list(weights),
               'xyz': gd[:3, 3].tolist(), 'rpy_deg': np.degrees(se3.rotmat_to_rpy(gd[:3, :3])).round(4).tolist(),
               'ours_s': t_ours, 'ours_max_s': t_ours_max, 'ours_cost': None if p is None else p.cost,
               'ours_residual': None if p is None else p.residual_norm, 'ours_error': err,
               'ours_start': None if p is None else p.start}
        if use_ipopt:
            key = (actuation, tuple(weights))
            if key not in baselines:
                from plan_ipopt import IpoptBaseline, IpoptQuatBaseline
                baselines[key] = (IpoptBaseline(weights=weights, actuation=actuation),
                                  IpoptQuatBaseline(weights=weights, actuation=actuation,
                                                    ipopt_options={'max_wall_time': TIGHT_WALL_S}))
            # the two baselines side by side, goal by goal: 'ipopt' (12-state matrix transcription, N = 200)
            # and 'ipopt_tight' (unit quaternion state, N per goal)
            for tag, base in zip(('ipopt', 'ipopt_tight'), baselines[key]):
                sols = [base.solve(None, gd) for _ in range(ipopt_repeats)]
                b = sols[-1]
                row.update({f'{tag}_s': float(np.median([s['time_s'] for s in sols])), f'{tag}_cost': b['cost'],
                            f'{tag}_status': b['status'], f'{tag}_iterations': b['iterations'],
                            f'{tag}_success': b['success'], f'{tag}_endpoint_error': b['endpoint_error']})
                if 'N' in b:
                    row[f'{tag}_N'] = b['N']
                if p is not None and b['success']:
                    row[f'cost_rel_ours_minus_{tag}'] = (p.cost - b['cost']) / b['cost'] if b['cost'] else 0.0
                    row[f'speed_ratio_{tag}' if tag != 'ipopt' else 'speed_ratio'] = row[f'{tag}_s'] / t_ours
        rows.append(row)
        print(f"{name:28s} {actuation:13s} ours {t_ours * 1e3:8.2f} ms  J={row['ours_cost']}"
              + (f"  ipopt {row['ipopt_s'] * 1e3:8.1f} ms  J={row['ipopt_cost']:.6f} {row['ipopt_status']}"
                 f"  tight(N={row['ipopt_tight_N']}) {row['ipopt_tight_s'] * 1e3:8.1f} ms"
                 f"  J={row['ipopt_tight_cost']:.6f} {row['ipopt_tight_status']}"
                 if use_ipopt else ''), file=sys.stderr)
    return rows


def summarise(rows, use_ipopt):
    out = {}
    for mode in ('underactuated', 'full'):
        rs = [r for r in rows if r['actuation'] == mode]
        ours_ok = [r for r in rs if r['ours_cost'] is not None]
        d = {'goals': len(rs), 'ours_converged': len(ours_ok),
             'ours_median_s': float(np.median([r['ours_s'] for r in ours_ok])) if ours_ok else None,
             'ours_worst_s': float(np.max([r['ours_s'] for r in rs])),
             'ours_worst_goal': max(rs, key=lambda r: r['ours_s'])['goal']}
        if use_ipopt:
            both = [r for r in rs if r['ours_cost'] is not None and r.get('ipopt_success')]
            d.update({
                'both_converged': len(both),
                'ours_median_s_where_both': float(np.median([r['ours_s'] for r in both])) if both else None,
                'ipopt_median_s_where_both': float(np.median([r['ipopt_s'] for r in both])) if both else None,
                'ipopt_median_s_all': float(np.median([r['ipopt_s'] for r in rs])),
                'ipopt_failed': [r['goal'] for r in rs if not r.get('ipopt_success')],
                # IPOPT's transcription (200 piecewise-constant controls) is ~1e-5..2e-4 above the optimum;
                # beyond 1e-3 it ended on a costlier local optimum
                'ipopt_transcription_excess_median': float(np.median([-r['cost_rel_ours_minus_ipopt'] for r in both]))
                if both else None,
                'ipopt_costlier_local_optimum_gt_1e-3': [r['goal'] for r in both
                                                         if r['cost_rel_ours_minus_ipopt'] < -1e-3],
                'ours_above_ipopt_by_gt_1e-6': [r['goal'] for r in both if r['cost_rel_ours_minus_ipopt'] > 1e-6],
                'ipopt_worst_s': float(np.max([r['ipopt_s'] for r in rs])),
            })
            if both:
                d['median_ratio_ipopt_over_ours'] = d['ipopt_median_s_where_both'] / d['ours_median_s_where_both']
                d['median_of_per_goal_ratios'] = float(np.median([r['speed_ratio'] for r in both]))
            # the tight baseline, over the goals where it and ours converge
            bt = [r for r in rs if r['ours_cost'] is not None and r.get('ipopt_tight_success')]
            t = {'both_converged': len(bt),
                 'ours_median_s_where_both': float(np.median([r['ours_s'] for r in bt])) if bt else None,
                 'ipopt_tight_median_s_where_both': float(np.median([r['ipopt_tight_s'] for r in bt])) if bt else None,
                 'ipopt_tight_failed': [r['goal'] for r in rs if not r.get('ipopt_tight_success')],
                 'N_per_goal': {r['goal']: r.get('ipopt_tight_N') for r in rs},
                 'ipopt_tight_transcription_excess_median': float(np.median(
                     [-r['cost_rel_ours_minus_ipopt_tight'] for r in bt])) if bt else None,
                 'ipopt_tight_costlier_local_optimum_gt_2e-3': [r['goal'] for r in bt
                                                               if r['cost_rel_ours_minus_ipopt_tight'] < -2e-3],
                 'ours_above_ipopt_tight_by_gt_1e-6': [r['goal'] for r in bt
                                                       if r['cost_rel_ours_minus_ipopt_tight'] > 1e-6]}
            if bt:
                t['median_ratio_ipopt_tight_over_ours'] = (t['ipopt_tight_median_s_where_both']
                                                           / t['ours_median_s_where_both'])
                t['median_of_per_goal_ratios'] = float(np.median([r['speed_ratio_ipopt_tight'] for r in bt]))
            # all three converged: both ratios over the same goals
            b3 = [r for r in both if r.get('ipopt_tight_success')]
            if b3:
                om = float(np.median([r['ours_s'] for r in b3]))
                t['where_all_three'] = {'goals': len(b3), 'ours_median_s': om,
                                        'ipopt_median_s': float(np.median([r['ipopt_s'] for r in b3])),
                                        'ipopt_tight_median_s': float(np.median([r['ipopt_tight_s'] for r in b3])),
                                        'ratio_ipopt_over_ours': float(np.median([r['ipopt_s'] for r in b3])) / om,
                                        'ratio_ipopt_tight_over_ours':
                                            float(np.median([r['ipopt_tight_s'] for r in b3])) / om}
            d['tight'] = t
        out[mode] = d
    if use_ipopt:
        allb = [r for r in rows if r['ours_cost'] is not None and r.get('ipopt_success')]
        out['all'] = {'ours_median_s': float(np.median([r['ours_s'] for r in allb])),
                      'ipopt_median_s': float(np.median([r['ipopt_s'] for r in allb])),
                      'median_of_per_goal_ratios': float(np.median([r['speed_ratio'] for r in allb])),
                      'median_ratio_ipopt_over_ours': float(np.median([r['ipopt_s'] for r in allb]))
                      / float(np.median([r['ours_s'] for r in allb]))}
    return out


_FIRST_PLAN = r'''
import json, sys, time
t0 = time.perf_counter()
import numpy as np
from auv_msgs_py import se3
from auv_planner.planner import plan
from auv_planner import kernels
t1 = time.perf_counter()
p = plan(None, se3.make_pose(se3.rpy_to_rotmat(np.radians([0, 10, 150])), np.array([5.0, 15, 2])))
t2 = time.perf_counter()
compiled_first = kernels.ready()
kernels.wait_compiled()
t3 = time.perf_counter()
p2 = plan(None, se3.make_pose(se3.rpy_to_rotmat(np.radians([0, 10, 150])), np.array([5.0, 15, 2])))
t4 = time.perf_counter()
print(json.dumps({'import_s': t1 - t0, 'first_plan_s': t2 - t1, 'first_plan_used_kernels': compiled_first,
                  'until_kernels_ready_s': t3 - t0, 'second_plan_s': t4 - t3, 'cost': p.cost, 'cost2': p2.cost}))
'''


def bench_first_plan():
    """First plan (with the time law) in a fresh interpreter: cold kernel cache, then warm."""
    out = {}
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d)
        for label in ('cold_cache', 'warm_cache'):
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, '-c', _FIRST_PLAN], env=env, capture_output=True, text=True,
                               timeout=600)
            res = json.loads(r.stdout.strip().splitlines()[-1]) if r.returncode == 0 else {'error': r.stderr[-400:]}
            res['process_s'] = time.perf_counter() - t0
            out[label] = res
    return out


def bench_replan(repeats):
    """Replanning from a moving vehicle: plan a goal, put the vehicle on the plan at virtual time s
    (plus a 0.2 m / 2 deg offset), replan cold and with ``warm_start`` = the previous plan."""
    out = []
    rng = np.random.default_rng(4)
    for name, xyz, rpy in (('turn_150_README', [5, 15, 2], [0, 10, 150]), ('u_turn', [-10, 5, 0], [0, 0, 180]),
                           ('random_goal', [18.0, -12.0, 6.0], [10, -20, 100])):
        gd = _pose(xyz, rpy)
        prev = plan(None, gd, time_law=None)
        for s in (0.1, 0.3, 0.5):
            g, _, _, _ = prev.extremal.evaluate(np.array([s]))
            g0 = g[0] @ se3.exp(np.concatenate([0.2 * rng.normal(size=3) / np.sqrt(3),
                                                np.radians(2.0) * rng.normal(size=3) / np.sqrt(3)]))
            tc, tw = [], []
            for _ in range(repeats):
                t0 = time.perf_counter()
                cold = plan(g0, gd, time_law=None)
                tc.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                warm = plan(g0, gd, time_law=None, warm_start=prev)
                tw.append(time.perf_counter() - t0)
            out.append({'goal': name, 's': s, 'cold_s': float(np.median(tc)), 'warm_s': float(np.median(tw)),
                        'cold_cost': cold.cost, 'warm_cost': warm.cost, 'warm_start_used': warm.start == 'warm-start',
                        'warm_iterations': warm.iterations, 'warm_residual': warm.residual_norm})
    return {'rows': out, 'median_cold_s': float(np.median([r['cold_s'] for r in out])),
            'median_warm_s': float(np.median([r['warm_s'] for r in out])),
            'warm_cost_above_cold_max_rel': float(max((r['warm_cost'] - r['cold_cost']) / r['cold_cost'] for r in out))}


def bench_convergence():
    """Cost error against steps (reference: 4096 steps) on the turning goal, 8 segments."""
    gd = _pose([6, 8, 3], [10, 15, 120])
    ref = plan(None, gd, steps=4096, segments=8, integrator='rkmk4', time_law=None)
    out = {'reference_cost': ref.cost}
    for integ in ('paper', 'rkmk4'):
        rows = []
        for N in (32, 64, 128, 256, 512):
            p = plan(None, gd, steps=N, segments=8, integrator=integ, time_law=None)
            rows.append({'steps': N, 'cost_rel_error': abs(p.cost - ref.cost) / ref.cost})
        e = np.array([r['cost_rel_error'] for r in rows])
        out[integ] = {'rows': rows, 'observed_order': [float(x) for x in np.log2(e[:-1] / e[1:])]}
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--quick', action='store_true', help='1 repeat each, no first-plan and convergence sections')
    ap.add_argument('--repeats', type=int, default=5, help='timed repeats of each plan (median)')
    ap.add_argument('--ipopt-repeats', type=int, default=2)
    ap.add_argument('--no-ipopt', action='store_true', help='skip the CasADi baseline')
    args = ap.parse_args()
    t0 = time.perf_counter()
    kernels.ready(wait=600)
    repeats = 1 if args.quick else args.repeats
    use_ipopt = not args.no_ipopt
    # warm every path once (first call of each code path, IPOPT's first solve)
    plan(None, _pose([5, 15, 2], [0, 10, 150]), time_law=None)
    rows = bench_table(repeats, 1 if args.quick else args.ipopt_repeats, use_ipopt)
    med = summarise(rows, use_ipopt)
    first = None if args.quick else bench_first_plan()
    conv = None if args.quick else bench_convergence()
    replan = bench_replan(repeats)
    under, full = med['underactuated'], med['full']
    iso_full = [r for r in rows if r['actuation'] == 'full' and len(set(r['weights'])) == 1]
    within100 = [r for r in rows if np.linalg.norm(r['xyz']) <= 100.0]
    aims = {
        'median_ratio_ipopt_over_ours_underactuated': under.get('median_ratio_ipopt_over_ours'),
        'median_ratio_ipopt_over_ours_all': med.get('all', {}).get('median_ratio_ipopt_over_ours'),
        'ten_times_faster_underactuated': (under.get('median_ratio_ipopt_over_ours') or 0) >= 10.0,
        'median_ratio_ipopt_tight_over_ours_underactuated':
            under.get('tight', {}).get('median_ratio_ipopt_tight_over_ours'),
        'ten_times_faster_than_tight_underactuated':
            (under.get('tight', {}).get('median_ratio_ipopt_tight_over_ours') or 0) >= 10.0,
        'worst_case_s_within_100m': float(max(r['ours_s'] for r in within100)),
        'worst_case_goal': max(within100, key=lambda r: r['ours_s'])['goal'],
        'worst_case_le_1s': bool(max(r['ours_s'] for r in within100) <= 1.0),
        'full_isotropic_max_s': float(max(r['ours_s'] for r in iso_full)),
        'full_isotropic_le_1ms': bool(max(r['ours_s'] for r in iso_full) <= 1e-3),
        'all_residuals_le_1e-9': bool(all(r['ours_residual'] is not None and r['ours_residual'] <= 1e-9
                                          for r in rows if r['ours_cost'] is not None)),
        'goals_without_plan': [r['goal'] for r in rows if r['ours_cost'] is None],
        'cost_never_above_ipopt_by_1e-6': (not under.get('ours_above_ipopt_by_gt_1e-6')
                                           and not full.get('ours_above_ipopt_by_gt_1e-6')) if use_ipopt else None,
        'first_plan_cold_cache_s': None if first is None else first['cold_cache'].get('first_plan_s'),
        'first_plan_warm_cache_s': None if first is None else first['warm_cache'].get('first_plan_s'),
    }
    print(json.dumps({'aims': aims, 'medians': med, 'table': rows, 'first_plan': first, 'replan': replan,
                      'convergence': conv,
                      'kernels': {'numba': kernels.AVAILABLE, 'cache_dir': kernels.cache_dir()},
                      'total_benchmark_s': time.perf_counter() - t0}, indent=1))


if __name__ == '__main__':
    main()
