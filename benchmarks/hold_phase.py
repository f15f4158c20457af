"""Where in the disturbance's cycle the one-sample final error falls (issue 19's finals against its hold means).

    .venv/bin/python benchmarks/hold_phase.py [--scenarios paper turn-dive reversal] [--seeds 0-19]
        [--variant full|dynamic-plan]

The paper's sinusoid (6 N on surge and sway, 0.13 Hz) has phase 0 in every seed, so the sample at
``t = 99.95 s`` (the last control step of a 100 s run) falls at 0.994 of its cycle in every run, and the
hold error oscillates at that frequency (the surge sinusoid saturates X: 3.9 N of trim thrust plus 6 N).
Per scenario this prints, over the seeds: the final error and the mean hold error (median, p90, max), the
median error the run would have ended with at ``T`` = 90, 92, ..., 100 s (the controller does not know the
duration, so that is the error at ``t = T - dt`` of the same run), the median error by tenth of the 0.13 Hz
cycle after ``T_f + 20 s``, and the median of the body-frame error components at the final sample.

The same script runs on the code before issue 19 (``git archive d9a8c2f | tar -x -C /tmp/pre19``, then
``PYTHONPATH=$(ls -d /tmp/pre19/src/*/ | tr '\\n' :)`` in front of the command): the comparison of the
README's hold section.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from auv_bringup.batch import make_plan, run_scenario
from auv_bringup.run_config import VARIANTS
from auv_bringup.scenarios import load_scenario

FREQ_HZ = 0.13       # the paper's sinusoid (auv_sim/config/disturbances_paper.yaml)


def _dist(v) -> dict:
    v = np.asarray(v, dtype=float)
    return {'median': round(float(np.median(v)), 3), 'p90': round(float(np.percentile(v, 90)), 3),
            'max': round(float(v.max()), 3)}


def sweep(name: str, seeds, variant: str) -> dict:
    sc = load_scenario(name)
    plan = make_plan(sc, VARIANTS[variant]['planner'])
    T_f = float(plan.trajectory.T_f)
    fin, hold, errs, ebs = [], [], [], []
    for seed in seeds:
        res = run_scenario(sc, variant=variant, plan_result=plan, seed=seed)
        S = res.series
        e_w = S['g'][:, :3, 3] - sc.gd[:3, 3]
        errs.append(np.linalg.norm(e_w, axis=1))
        ebs.append(S['g'][-1, :3, :3].T @ e_w[-1])            # body-frame error at the final sample
        fin.append(res.metrics['final_position_error_m'])
        hold.append(res.metrics['hold_mean_position_error_m'])
    t = S['t']
    E = np.array(errs)
    dt = float(t[1] - t[0])
    ends = {f'{T:g}': round(float(np.median(E[:, int(round(T / dt)) - 1])), 3)
            for T in np.arange(90.0, t[-1] + dt + 1e-9, 2.0)}
    sel = t >= T_f + 20.0
    tenth = np.minimum((((t[sel] * FREQ_HZ) % 1.0) * 10).astype(int), 9)
    fold = [round(float(np.median(E[:, sel][:, tenth == k])), 3) for k in range(10)]
    return {'T_f': round(T_f, 2), 'final_position_error_m': _dist(fin), 'hold_mean_position_error_m': _dist(hold),
            'median_error_if_ended_at_T_s': ends, 'cycle_phase_of_final': round(float((t[-1] * FREQ_HZ) % 1.0), 3),
            'median_error_by_tenth_of_cycle': fold,
            'median_abs_body_error_at_final_m': np.round(np.median(np.abs(np.array(ebs)), axis=0), 3).tolist()}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scenarios', nargs='+', default=['paper', 'turn-dive', 'reversal'])
    ap.add_argument('--seeds', default='0-19', help='first-last')
    ap.add_argument('--variant', default='full', choices=sorted(VARIANTS))
    a = ap.parse_args(argv)
    lo, hi = (int(x) for x in a.seeds.split('-'))
    out = {name: sweep(name, range(lo, hi + 1), a.variant) for name in a.scenarios}
    print(json.dumps({'seeds': a.seeds, 'variant': a.variant, **out}, indent=1))


if __name__ == '__main__':
    main()
