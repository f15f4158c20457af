"""Fingerprints of closed-loop runs, to compare two checkouts: a refactor that claims "the same results" must
give the same fingerprints.  Prints one JSON object.

    .venv/bin/python benchmarks/fingerprint.py [--scenarios paper paper-full ...] [--seeds 0 1]

Per ``scenario/seed`` (``auv_bringup.batch.run_scenario``, the full controller): the final and max position
errors and a SHA-256 (first 16 hex digits) of the bytes of the series ``g``, ``nu``, ``tau`` and ``d_hat``
over the whole run; run it in each checkout's venv and compare the outputs (``diff``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os

os.environ.setdefault('OMP_NUM_THREADS', '1')

import numpy as np  # noqa: E402

from auv_bringup.batch import run_scenario  # noqa: E402

SCENARIOS = ['paper', 'paper-full', 'turn-dive', 'calm', 'reversal', 'paper-model']


def fingerprint(scenario: str, seed: int) -> dict:
    result = run_scenario(scenario, seed=seed)
    h = hashlib.sha256()
    for key in ('g', 'nu', 'tau', 'd_hat'):
        h.update(np.ascontiguousarray(np.asarray(result.series[key], dtype=float)).tobytes())
    m = result.metrics
    return {'final_position_error_m': m['final_position_error_m'], 'max_position_error_m': m['max_position_error_m'],
            'series_sha256': h.hexdigest()[:16]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scenarios', nargs='+', default=SCENARIOS)
    ap.add_argument('--seeds', nargs='+', type=int, default=[0, 1])
    args = ap.parse_args()
    out = {f'{s}/{seed}': fingerprint(s, seed) for s in args.scenarios for seed in args.seeds}
    print(json.dumps({'benchmark': 'fingerprint', 'runs': out}, indent=1))


if __name__ == '__main__':
    main()
