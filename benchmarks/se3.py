"""Speed of ``auv_msgs_py.se3`` beside ``scipy.spatial.transform.Rotation``, measured in one run.

Prints one JSON object.  For exp, log and compose:

* ``se3``: our SE(3) functions on one element (``single_us``, time per call) and on a batch of
  ``N`` (``batch_us`` per call of the whole batch, ``batch_per_element_us``);
* ``so3``: the rotation part alone, ours (``so3_exp``, ``so3_log``, ``R1 @ R2``) beside scipy's
  ``Rotation.from_rotvec(w).as_matrix()``, ``Rotation.from_matrix(R).as_rotvec()`` and
  ``Rotation * Rotation`` (objects built outside the timed region), single and batched;
  ``ratio_scipy_over_ours`` > 1 means ours is faster.

Every number is the median over ``--repeats`` repeats of a timed loop (``time.perf_counter``);
each repeat runs the call enough times to last about ``--target-ms``.  ``accuracy`` reports
the round-trip error and the distance from the group on the benchmark's own random batch.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import numpy as np
import scipy
from scipy.spatial.transform import Rotation

from auv_msgs_py import se3, se3_single


def per_call_us(fn, repeats: int, target_ms: float) -> float:
    """Median over ``repeats`` of the time per call of ``fn()``, in microseconds."""
    fn()                                           # warm-up (imports, caches)
    t0 = time.perf_counter()
    fn()
    once = max(time.perf_counter() - t0, 1e-7)
    number = max(1, int(target_ms * 1e-3 / once))
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        samples.append((time.perf_counter() - t0) / number)
    return statistics.median(samples) * 1e6


def random_twists(rng, n: int) -> np.ndarray:
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    theta = rng.uniform(0.0, np.pi, size=n)          # the whole range, both branches of log
    return np.concatenate([rng.normal(size=(n, 3)) * 5.0, axis * theta[:, None]], axis=1)


def entry(single: float, batch: float, n: int) -> dict:
    return {'single_us': round(single, 3), 'batch_us': round(batch, 2),
            'batch_per_element_us': round(batch / n, 4)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--n', type=int, default=1000, help='batch size (default 1000)')
    ap.add_argument('--repeats', type=int, default=15, help='repeats per measurement (median reported)')
    ap.add_argument('--target-ms', type=float, default=20.0, help='duration of one repeat (ms)')
    args = ap.parse_args(argv)
    if args.n < 1 or args.repeats < 1 or args.target_ms <= 0:
        print('se3 benchmark: --n and --repeats must be >= 1 and --target-ms > 0', file=sys.stderr)
        return 2
    n, reps, tms = args.n, args.repeats, args.target_ms

    rng = np.random.default_rng(0)
    xi_b = random_twists(rng, n)
    xi_1 = xi_b[0].copy()
    T_b = se3.exp(xi_b)
    T2_b = se3.exp(random_twists(rng, n))
    T_1, T2_1 = T_b[0].copy(), T2_b[0].copy()
    w_b, w_1 = xi_b[:, 3:].copy(), xi_1[3:].copy()
    R_b, R2_b = T_b[:, :3, :3].copy(), T2_b[:, :3, :3].copy()
    R_1, R2_1 = R_b[0].copy(), R2_b[0].copy()
    rot_b, rot2_b = Rotation.from_matrix(R_b), Rotation.from_matrix(R2_b)
    rot_1, rot2_1 = Rotation.from_matrix(R_1), Rotation.from_matrix(R2_1)

    def t(fn):
        return per_call_us(fn, reps, tms)

    out_se3 = {
        'exp': entry(t(lambda: se3.exp(xi_1)), t(lambda: se3.exp(xi_b)), n),
        'log': entry(t(lambda: se3.log(T_1)), t(lambda: se3.log(T_b)), n),
        'compose': entry(t(lambda: se3.compose(T_1, T2_1)), t(lambda: se3.compose(T_b, T2_b)), n),
    }
    if hasattr(se3, 'exp_single'):                  # the simulator's unbatched fast path
        out_se3['exp_single'] = {'single_us': round(t(lambda: se3_single.exp_single(xi_1)), 3)}

    pairs = {
        'exp': ((lambda: se3.so3_exp(w_1), lambda: se3.so3_exp(w_b)),
                (lambda: Rotation.from_rotvec(w_1).as_matrix(), lambda: Rotation.from_rotvec(w_b).as_matrix()),
                'so3_exp(w) vs Rotation.from_rotvec(w).as_matrix()'),
        'log': ((lambda: se3.so3_log(R_1), lambda: se3.so3_log(R_b)),
                (lambda: Rotation.from_matrix(R_1).as_rotvec(), lambda: Rotation.from_matrix(R_b).as_rotvec()),
                'so3_log(R) vs Rotation.from_matrix(R).as_rotvec()'),
        'compose': ((lambda: R_1 @ R2_1, lambda: R_b @ R2_b),
                    (lambda: rot_1 * rot2_1, lambda: rot_b * rot2_b),
                    'R1 @ R2 vs Rotation * Rotation (prebuilt objects)'),
    }
    out_so3 = {}
    for name, ((o1, ob), (s1, sb), what) in pairs.items():
        ours = entry(t(o1), t(ob), n)
        ref = entry(t(s1), t(sb), n)
        out_so3[name] = {
            'what': what, 'ours': ours, 'scipy': ref,
            'ratio_scipy_over_ours': {'single': round(ref['single_us'] / ours['single_us'], 3),
                                      'batch': round(ref['batch_us'] / ours['batch_us'], 3)},
        }

    R = T_b[:, :3, :3]
    accuracy = {
        'log_exp_round_trip_max_abs': float(np.abs(se3.log(T_b) - xi_b).max()),
        'exp_max_abs_RtR_minus_I': float(np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max()),
        'so3_exp_max_abs_diff_vs_scipy': float(np.abs(se3.so3_exp(w_b) - Rotation.from_rotvec(w_b).as_matrix()).max()),
    }

    result = {
        'benchmark': 'se3',
        'n_batch': n, 'repeats': reps, 'target_ms_per_repeat': tms, 'statistic': 'median', 'unit': 'us',
        'se3': out_se3, 'so3': out_so3, 'accuracy': accuracy,
        'environment': {'python': platform.python_version(), 'numpy': np.__version__, 'scipy': scipy.__version__,
                        'machine': platform.machine(), 'cpus': os.cpu_count()},
    }
    print(json.dumps(result, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
