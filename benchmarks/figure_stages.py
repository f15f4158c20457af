"""The two planning stages on one goal behind the start, and the vehicle flying each (calm water, perfect
model, the batch closed loop): ``docs/figures/stages_goal_behind.png`` and one JSON line of the numbers.

    .venv/bin/python benchmarks/figure_stages.py [--goal -11 -8 15] [--out docs/figures/stages_goal_behind.png]

Top: the plans and the flown paths seen from above (north up, east right) and from the side (north
against depth, down is down); bottom: position error to the plan against time, with T_f of each plan.
"""

from __future__ import annotations

import argparse
import json
import os

os.environ.setdefault('OMP_NUM_THREADS', '1')

import numpy as np  # noqa: E402

from auv_bringup.batch import run_scenario  # noqa: E402
from auv_bringup.scenario_fields import ScenarioPose  # noqa: E402
from auv_bringup.scenarios import load_scenario  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--goal', nargs=3, type=float, default=[-11.0, -8.0, 15.0])
    ap.add_argument('--duration', type=float, default=180.0)
    ap.add_argument('--out', default='docs/figures/stages_goal_behind.png')
    args = ap.parse_args(argv)
    sc = load_scenario('calm').with_changes(goal=ScenarioPose(tuple(args.goal), (0.0, 0.0, 0.0)),
                                            duration=args.duration)
    runs = {}
    for variant, label in (('kinematic-plan', 'kinematic (paper)'), ('dynamic-plan', 'dynamic stage')):
        r = run_scenario(sc, variant=variant)
        t = r.series['t']
        g_plan = r.trajectory.sample_many(t)[0]
        err = np.linalg.norm(r.series['g'][:, :3, 3] - g_plan[:, :3, 3], axis=1)
        runs[label] = {'t': t, 'plan': r.trajectory.path(801)[:, :3, 3], 'flown': r.series['g'][:, :3, 3],
                       'err': err, 'T_f': r.trajectory.T_f, 'metrics': r.metrics}
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig = plt.figure(figsize=(11.0, 7.5))
    ax_top, ax_side = fig.add_subplot(2, 2, 1), fig.add_subplot(2, 2, 2)
    ax_err = fig.add_subplot(2, 1, 2)
    colours = {'kinematic (paper)': 'tab:red', 'dynamic stage': 'tab:blue'}
    for label, d in runs.items():
        c = colours[label]
        ax_top.plot(d['plan'][:, 1], d['plan'][:, 0], '--', color=c, lw=1.2, label=f'{label}: plan')
        ax_top.plot(d['flown'][:, 1], d['flown'][:, 0], '-', color=c, lw=1.0, alpha=0.8, label=f'{label}: flown')
        ax_side.plot(d['plan'][:, 0], d['plan'][:, 2], '--', color=c, lw=1.2)
        ax_side.plot(d['flown'][:, 0], d['flown'][:, 2], '-', color=c, lw=1.0, alpha=0.8)
        m = d['metrics']
        ax_err.semilogy(d['t'], np.maximum(d['err'], 1e-4), color=c,
                        label=f"{label}: T_f {d['T_f']:.0f} s, max error 5 s..T_f {m['max_position_error_m']:.2f} m")
        ax_err.axvline(d['T_f'], color=c, ls=':', lw=0.8)
    for ax in (ax_top, ax_side):
        ax.plot([0.0], [0.0], 'ko', ms=4)
    ax_top.plot([args.goal[1]], [args.goal[0]], 'k*', ms=9)
    ax_side.plot([args.goal[0]], [args.goal[2]], 'k*', ms=9)
    ax_top.set_xlabel('east [m]')
    ax_top.set_ylabel('north [m]')
    ax_top.set_aspect('equal', 'datalim')
    ax_top.legend(fontsize=7)
    ax_side.set_xlabel('north [m]')
    ax_side.set_ylabel('depth [m]')
    ax_side.invert_yaxis()
    ax_side.set_aspect('equal', 'datalim')
    ax_err.set_xlabel('t [s]')
    ax_err.set_ylabel('|position - plan| [m] (log)')
    ax_err.legend(fontsize=8)
    ax_err.grid(True, which='both', alpha=0.3)
    fig.suptitle(f'goal {args.goal} m, heading north, from rest at the origin: scenario calm '
                 f'(no disturbance, perfect model)', fontsize=10)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(json.dumps({'figure': args.out, 'goal': args.goal, **{
        label: {'T_f': d['T_f'], 'max_position_error_m': d['metrics']['max_position_error_m'],
                'final_position_error_m': d['metrics']['final_position_error_m']} for label, d in runs.items()}}))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
