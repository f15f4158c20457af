"""Memory of a finite ``auv-mission`` against its duration (issue 21, item 6: "flat in the duration").

    flock /tmp/auv-bench.lock .venv/bin/python benchmarks/mission_memory.py [--durations 300 1800]
        [--scenario calm] [--processes] [--bag]

Runs ``auv-mission --scenario SCENARIO --duration D --no-bag --out <tmp>`` as a child process for each
duration (the figures drawn, as by default: read from ``series.npz`` a piece at a time, a long curve drawn as
its min/max envelope, ``auv_bringup.figures``; ``--no-figures`` leaves them out), ``--repeats`` rounds, and samples its
resident memory (``VmRSS``) every 0.2 s.  ``peak_children_mb`` is the kernel's high-water mark of the
whole process (``ru_maxrss``: the run, the series, the metrics and the figures), ``loop_growth_mb`` the RSS
at the end of the closed loop minus at 30 % of it ("mission: 100%" vs "mission: 30%" on stderr), the issue's
measure (128 MB over the last three quarters of 1800 s before).  Prints one JSON object: per duration the
medians over the rounds, and ``peak_growth_mb`` = peak(longest) - peak(shortest), the aim being < 20 MB.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def run_once(scenario: str, duration: float, processes: bool, bag: bool, figures: bool = True) -> dict:
    with tempfile.TemporaryDirectory(prefix='auv_mem_') as tmp:
        cmd = [sys.executable, '-m', 'auv_bringup.mission', '--scenario', scenario, '--duration', str(duration),
               '--out', str(Path(tmp) / 'run')]
        cmd += ([] if bag else ['--no-bag']) + (['--processes'] if processes else []) + ([] if figures else
                                                                                         ['--no-figures'])
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        marks: dict[str, float] = {}
        samples: list[tuple[float, float]] = []

        tail = ''

        def read_progress():
            nonlocal tail
            for line in proc.stderr:
                tail = (tail + line)[-4000:]
                if line.startswith('mission: ') and line.strip().endswith('%'):
                    marks[line.split()[1]] = _rss_mb(proc.pid) or float('nan')

        reader = threading.Thread(target=read_progress, daemon=True)
        reader.start()
        t0 = time.monotonic()
        while proc.poll() is None:
            rss = _rss_mb(proc.pid)
            if rss is not None:
                samples.append((time.monotonic() - t0, rss))
            time.sleep(0.2)
        proc.wait()
        reader.join(timeout=5)
        if proc.returncode != 0:
            raise RuntimeError(f'{" ".join(cmd)} exited with {proc.returncode}: {tail[-2000:]}')
        series = Path(tmp) / 'run' / 'series.npz'
        series_mb = series.stat().st_size / 2**20 if series.exists() else None
    import resource
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0     # the largest child so far
    return {'peak_children_mb': peak, 'sampled_peak_mb': max(r for _, r in samples), 'rss_at': marks,
            'loop_growth_mb': marks.get('100%', float('nan')) - marks.get('30%', float('nan')),
            'wall_s': time.monotonic() - t0, 'series_npz_mb': series_mb}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--durations', type=float, nargs='+', default=[300.0, 1800.0])
    ap.add_argument('--scenario', default='calm')
    ap.add_argument('--repeats', type=int, default=1)
    ap.add_argument('--processes', action='store_true')
    ap.add_argument('--bag', action='store_true')
    ap.add_argument('--no-figures', action='store_true', help='the runs without figures')
    args = ap.parse_args(argv)
    # ru_maxrss of RUSAGE_CHILDREN is the largest child so far: run the shortest first, each in a fresh
    # benchmark child of its own, so each figure is that run's own peak
    rounds: dict[float, list[dict]] = {d: [] for d in args.durations}
    for _ in range(args.repeats):
        for d in sorted(args.durations):
            out = subprocess.run([sys.executable, __file__, '--_one', str(d), args.scenario, str(int(args.processes)),
                                  str(int(args.bag)), str(int(not args.no_figures))], capture_output=True, text=True,
                                 check=True)
            rounds[d].append(json.loads(out.stdout))
    med = {str(d): {k: statistics.median(r[k] for r in rs) for k in ('peak_children_mb', 'sampled_peak_mb',
                                                                         'loop_growth_mb', 'wall_s')}
           | {'series_npz_mb': rs[0]['series_npz_mb'], 'rss_at_first_round': rs[0]['rss_at']}
           for d, rs in rounds.items()}
    lo, hi = str(min(args.durations)), str(max(args.durations))
    print(json.dumps({
        'benchmark': 'mission_memory', 'scenario': args.scenario, 'processes': args.processes, 'bag': args.bag,
        'figures': not args.no_figures,
        'repeats': args.repeats, 'by_duration': med,
        'peak_growth_mb': med[hi]['peak_children_mb'] - med[lo]['peak_children_mb'],
        'aims': {'peak_growth_mb_below': 20.0},
        'machine': {'python': platform.python_version(), 'cpus': os.cpu_count(), 'load': os.getloadavg()},
    }, indent=1))
    return 0


if __name__ == '__main__':
    if len(sys.argv) > 1 and sys.argv[1] == '--_one':
        d, scenario, processes, bag, figures = float(sys.argv[2]), sys.argv[3], *(a == '1' for a in sys.argv[4:7])
        print(json.dumps(run_once(scenario, d, processes, bag, figures)))
        raise SystemExit(0)
    raise SystemExit(main())
