"""The dynamic stage (auv_planner/dynamic.py) over random goals: answers, solve times, residuals, and the
plant flying each plan open loop on tau* alone.  Prints one JSON object.

    .venv/bin/python benchmarks/plan_dynamic.py --goals 30 --seed 3 [--solver fatrop] [--interval-s 2.5]
        [--steady-disturbance 1 1 5 0 0 0 --terminal-pitch hold]   # what the shipped scenarios plan

Goals uniform in [-20, 20]^3 m around the start at rest, heading uniform in [-180, 180) deg (``--heading
north``: 0).  Per goal: the kinematic plan (stage 1, the paper's) then the dynamic stage; the answer
(planned / adjusted / refused, or kinematic_failed when stage 1 finds no extremal), the dynamic solve time
[wall s], IPOPT iterations, the feasibility residual (max |Y|, |Z|, |K| of the inverse dynamics between
the collocation points), T_f of both stages, and the open-loop error: the plant (auv_sim.plant, 0.01 s;
under the constant ``--steady-disturbance`` the plan was made for) driven by tau*(t) with no feedback,
max position distance to the plan over [0, T_f]; and ``full_T_f``, the fully actuated vehicle's
(kinematic) plan duration to the same goal.  Medians and p90
over the goals; one solve per goal (the NLP of each size is built once per process: the first solve of a
size includes CasADi's set-up, reported apart as ``first_solve_s``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

os.environ.setdefault('OMP_NUM_THREADS', '1')

import numpy as np  # noqa: E402

from auv_msgs_py import se3  # noqa: E402
from auv_planner import dynamic  # noqa: E402
from auv_planner.planner import PlanningError, PlanRefused, default_limits, default_model, plan  # noqa: E402
from auv_sim.disturbances import DisturbanceConfig, Disturbances  # noqa: E402
from auv_sim.plant import Plant  # noqa: E402


def open_loop_error(tr, dt=0.01, d0=None) -> float:
    dist = None
    if d0 is not None and any(d0):
        cfg = DisturbanceConfig.from_dict({'constant': {'enabled': True, 'value': list(d0)}})
        dist = Disturbances(cfg, seed=0, dt=dt)
    plant = Plant(model=default_model(), limits=default_limits('underactuated'), disturbances=dist, dt=dt)
    worst = 0.0
    for k in range(int(round(tr.T_f / dt))):
        t = k * dt
        plant.step(tr.tau_star(t + 0.5 * dt))
        g, _, _ = tr.sample(t + dt)
        worst = max(worst, float(np.linalg.norm(plant.g[:3, 3] - g[:3, 3])))
    return worst


def q(values, p):
    return None if not values else float(np.quantile(values, p))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--goals', type=int, default=30)
    ap.add_argument('--seed', type=int, default=3)
    ap.add_argument('--heading', choices=('random', 'north'), default='random')
    ap.add_argument('--solver', choices=('ipopt', 'fatrop'), default='ipopt')
    ap.add_argument('--interval-s', type=float, default=dynamic.DEFAULTS['interval_s'])
    ap.add_argument('--no-open-loop', action='store_true')
    ap.add_argument('--steady-disturbance', type=float, nargs=6, default=None, metavar='F',
                    help='plan for this body-frame force (X Y Z K M N) [N, N m]; default: calm water')
    ap.add_argument('--terminal-pitch', choices=('free', 'hold'), default='free')
    ap.add_argument('--warm', action='store_true',
                    help='also plan every goal a second time, the NLP of each mesh size built: warm_dynamic_solve_s')
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    opts = {'solver': args.solver, 'interval_s': args.interval_s}
    extra = {'steady_disturbance': args.steady_disturbance,
             'terminal_pitch': 'hold' if args.terminal_pitch == 'hold' else None}
    rows = []
    for _ in range(args.goals):
        xyz = rng.uniform(-20.0, 20.0, 3)
        psi = rng.uniform(-math.pi, math.pi) if args.heading == 'random' else 0.0
        gd = se3.make_pose(se3.rpy_to_rotmat(np.array([0.0, 0.0, psi])), xyz)
        row = {'goal': [round(float(x), 3) for x in xyz], 'heading_deg': round(math.degrees(psi), 2)}
        t0 = time.perf_counter()
        try:
            p = plan(gd=gd, stage='dynamic', dynamic_options=opts, **extra)
            d = p.to_dict()
            row.update(answer=d['answer'], dynamic_solve_s=d['dynamic_solve_time_s'],
                       iterations=d['dynamic_iterations'], attempts=len(d['dynamic_attempts']),
                       residual=d['feasibility_residual'], T_f=d['T_f'], kinematic_T_f=d['kinematic_T_f'],
                       reverse_fraction=d['reverse_fraction'], guess=d['dynamic_guess'])
            if not args.no_open_loop:
                row['open_loop_error_m'] = open_loop_error(p.trajectory, d0=args.steady_disturbance)
        except PlanRefused as e:
            row.update(answer='refused', reason=str(e)[:300])
        except PlanningError as e:
            row.update(answer='kinematic_failed', reason=str(e)[:300])
        row['wall_s'] = time.perf_counter() - t0
        try:
            # the fully actuated vehicle's kinematic plan to the same goal (issue 18: its T_f per goal)
            row['full_T_f'] = plan(gd=gd, actuation='full').trajectory.T_f
        except PlanningError as e:
            row['full_T_f'] = None
            row['full_reason'] = str(e)[:200]
        rows.append(row)
    warm = []
    if args.warm:
        for r in rows:
            if r['answer'] in ('planned', 'adjusted'):
                psi = math.radians(r['heading_deg'])
                gd = se3.make_pose(se3.rpy_to_rotmat(np.array([0.0, 0.0, psi])), np.array(r['goal']))
                warm.append(plan(gd=gd, stage='dynamic', dynamic_options=opts, **extra).dynamic.solve_time_s)
    solved = [r for r in rows if r['answer'] in ('planned', 'adjusted')]
    solve = [r['dynamic_solve_s'] for r in solved]
    out = {
        'benchmark': 'plan_dynamic', 'goals': args.goals, 'seed': args.seed, 'heading': args.heading,
        'solver': args.solver, 'interval_s': args.interval_s, 'steady_disturbance': args.steady_disturbance,
        'terminal_pitch': args.terminal_pitch,
        'answers': {a: sum(r['answer'] == a for r in rows) for a in ('planned', 'adjusted', 'refused',
                                                                     'kinematic_failed')},
        'dynamic_solve_s': {'median': q(solve, 0.5), 'p90': q(solve, 0.9), 'max': max(solve, default=None)},
        'first_solve_s': solved[0]['dynamic_solve_s'] if solved else None,
        'warm_dynamic_solve_s': None if not warm else {'median': q(warm, 0.5), 'p90': q(warm, 0.9), 'max': max(warm)},
        'iterations_median': q([r['iterations'] for r in solved], 0.5),
        'residual_N': {'median': q([r['residual'] for r in solved], 0.5),
                       'max': max((r['residual'] for r in solved), default=None)},
        'open_loop_error_m': None if args.no_open_loop else {
            'median': q([r['open_loop_error_m'] for r in solved], 0.5),
            'p90': q([r['open_loop_error_m'] for r in solved], 0.9),
            'max': max((r['open_loop_error_m'] for r in solved), default=None)},
        'T_f_ratio_dynamic_over_kinematic_median': q([r['T_f'] / r['kinematic_T_f'] for r in solved], 0.5),
        'full_T_f_s': {'median': q([r['full_T_f'] for r in rows if r.get('full_T_f')], 0.5),
                       'min': min((r['full_T_f'] for r in rows if r.get('full_T_f')), default=None),
                       'max': max((r['full_T_f'] for r in rows if r.get('full_T_f')), default=None),
                       'over_180_s': sum(1 for r in rows if (r.get('full_T_f') or 0.0) > 180.0)},
        'rows': rows,
    }
    print(json.dumps(out))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
