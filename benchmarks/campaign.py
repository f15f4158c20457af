"""Campaign throughput: simulated vehicle-seconds per wall second, vectorised beside per-process.

A seeds-only campaign (the ``paper`` scenario, variant ``full``, ``--seeds`` seeds of ``--duration``
seconds) through ``auv_bringup.campaign_run.run_campaign`` on one local Dask cluster (one
single-threaded worker process per core), once per engine, alternating, ``--repeats`` times, all in
this process's run:

* ``vectorised``: batches of ``--batch-size`` runs as one numpy closed loop along a run axis
  (``auv_bringup.fleet``);
* ``per_process``: one ``batch.run_scenario`` per task (the loop of ``auv-mission --batch``).

``vehicle_seconds_per_s`` = simulated seconds of all runs / wall time of the campaign (plans, tasks,
results streamed to the Parquet table; the cluster's start-up excluded: it is started once).  Also
each engine's peak resident memory per worker process.  Prints one JSON object (medians)::

    .venv/bin/python benchmarks/campaign.py [--seeds 200] [--duration 100] [--repeats 3] [--batch-size 512]
    .venv/bin/python benchmarks/campaign.py --fleet-sizes 256,512,1024 --duration 20   # one process, per batch size
    .venv/bin/python benchmarks/campaign.py --memory-sizes 512,2048 --duration 20 --batch-size 256

``--memory-sizes``: memory against the number of runs.  Each campaign size runs in a fresh process with a
fresh local cluster (peak resident memory cannot be reset within a process), vectorised engine; reported:
the driver's peak RSS (it streams the rows to the Parquet table) and the largest worker peak RSS (set by
one batch: ``--batch-size`` runs of ``--duration`` s), per size and as the ratio largest / smallest.

The aim (issue 14): >= 5000 vehicle-seconds per second on this 2-core machine for the vectorised path.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path


def _peak_rss_mb() -> float:
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seeds', type=int, default=200)
    ap.add_argument('--duration', type=float, default=100.0)
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--batch-size', type=int, default=512)
    ap.add_argument('--per-process-seeds', type=int, default=None,
                    help='seeds of the per-process runs (default: --seeds / 4, it is the slow one)')
    ap.add_argument('--workers', type=int, default=None)
    ap.add_argument('--fleet-sizes', default=None,
                    help='instead: run_fleet alone in this process (one core) for these batch sizes, e.g. 256,1024 '
                         '(loop_vehicle_seconds_per_s: the loop; vehicle_seconds_per_s: with set-up and metrics)')
    ap.add_argument('--memory-sizes', default=None,
                    help='instead: peak memory of the driver and the workers for these campaign sizes, e.g. 512,2048')
    ap.add_argument('--memory-one', type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.memory_one:
        print(json.dumps(memory_one(args.memory_one, args.duration, args.batch_size, args.workers)))
        return
    if args.memory_sizes:
        print(json.dumps(memory_sizes([int(x) for x in args.memory_sizes.split(',')], args)))
        return
    if args.fleet_sizes:
        print(json.dumps(fleet_sizes([int(x) for x in args.fleet_sizes.split(',')], args.duration, args.repeats)))
        return

    from auv_bringup.campaign import campaign_from_dict
    from auv_bringup.campaign_run import make_client, run_campaign

    def campaign(seeds):
        return campaign_from_dict({'name': f'bench-{seeds}', 'scenario': 'paper', 'duration': args.duration,
                                   'samples': seeds, 'grid': {'variant': ['full']}}, source='benchmarks/campaign.py')

    vec_c = campaign(args.seeds)
    pp_c = campaign(args.per_process_seeds or max(8, args.seeds // 4))
    client, cluster = make_client(None, args.workers, processes=True)
    results = {'vectorised': [], 'per_process': []}
    rss = {'vectorised': [], 'per_process': []}
    try:
        n_workers = len(client.nthreads())
        # warm the workers (imports, the planner's kernels) outside the timed runs
        with tempfile.TemporaryDirectory() as tmp:
            run_campaign(campaign(2), Path(tmp) / 'warm', client=client, engine='vectorised', batch_size=2,
                         progress=False, figures=False)
        for _ in range(args.repeats):
            for engine, c in (('vectorised', vec_c), ('per_process', pp_c)):
                client.run(_reset_rss_marker)
                with tempfile.TemporaryDirectory() as tmp:
                    t0 = time.perf_counter()
                    s = run_campaign(c, Path(tmp) / 'out', client=client,
                                     engine='vectorised' if engine == 'vectorised' else 'scalar',
                                     batch_size=args.batch_size, progress=False, figures=False)
                    wall = time.perf_counter() - t0
                assert s['done'] == c.n_rows and s['status']['ok'] == c.n_rows, s['status']
                sess = s['session']
                results[engine].append({'runs': sess['runs'], 'vehicle_seconds': sess['vehicle_seconds'],
                                        'wall_s': sess['wall_s'], 'wall_with_report_s': wall,
                                        'vehicle_seconds_per_s': sess['vehicle_seconds_per_s']})
                rss[engine].append(max(client.run(_peak_rss_mb).values()))
    finally:
        client.close(timeout=10)
        cluster.close(timeout=10)

    def med(engine, key):
        return statistics.median(r[key] for r in results[engine])

    out = {'benchmark': 'campaign', 'scenario': 'paper', 'variant': 'full', 'duration_s': args.duration,
           'workers': n_workers, 'cores': os.cpu_count(), 'batch_size': args.batch_size, 'repeats': args.repeats,
           'python': platform.python_version(), 'load_average': os.getloadavg()}
    for engine in results:
        out[engine] = {'runs': results[engine][0]['runs'], 'vehicle_seconds': results[engine][0]['vehicle_seconds'],
                       'wall_s': med(engine, 'wall_s'), 'vehicle_seconds_per_s': med(engine, 'vehicle_seconds_per_s'),
                       'all_vehicle_seconds_per_s': [r['vehicle_seconds_per_s'] for r in results[engine]],
                       'worker_peak_rss_mb': max(rss[engine])}
    out['vehicle_seconds_per_s'] = out['vectorised']['vehicle_seconds_per_s']
    out['ratio_vectorised_to_per_process'] = (out['vectorised']['vehicle_seconds_per_s']
                                              / out['per_process']['vehicle_seconds_per_s'])
    out['aim_vehicle_seconds_per_s'] = 5000.0
    out['aim_met'] = out['vehicle_seconds_per_s'] >= 5000.0
    print(json.dumps(out))


def fleet_sizes(sizes, duration, repeats) -> dict:
    """``run_fleet`` of a seeds-only batch of each size, in this process: where the vectorised time goes."""
    from auv_bringup.campaign import campaign_from_dict
    from auv_bringup.campaign_results import plan_for
    from auv_bringup.fleet import run_fleet
    out = {'benchmark': 'campaign.fleet_sizes', 'duration_s': duration, 'repeats': repeats, 'sizes': {},
           'load_average': os.getloadavg()}
    for n in sizes:
        c = campaign_from_dict({'name': 'sizes', 'scenario': 'paper', 'duration': duration, 'samples': n,
                                'grid': {'variant': ['full']}})
        rows = list(c.rows())
        plan = plan_for(c, rows[0])
        tot, loop = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            recs = run_fleet(c, rows, [plan] * n)
            tot.append(time.perf_counter() - t0)
            loop.append(recs[0]['wall_time_s'] * n)
        out['sizes'][n] = {'vehicle_seconds_per_s': n * duration / statistics.median(tot),
                           'loop_vehicle_seconds_per_s': n * duration / statistics.median(loop),
                           'loop_share': statistics.median(loop) / statistics.median(tot)}
    return out


def memory_one(seeds: int, duration: float, batch_size: int, workers) -> dict:
    """One seeds-only campaign of ``seeds`` runs in this (fresh) process: peak RSS of driver and workers."""
    from auv_bringup.campaign import campaign_from_dict
    from auv_bringup.campaign_run import make_client, run_campaign
    from auv_bringup.campaign_store import read_table
    c = campaign_from_dict({'name': f'mem-{seeds}', 'scenario': 'paper', 'duration': duration, 'samples': seeds,
                            'grid': {'variant': ['full']}}, source='benchmarks/campaign.py')
    client, cluster = make_client(None, workers, processes=True)
    try:
        before = _peak_rss_mb()
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            s = run_campaign(c, Path(tmp) / 'out', client=client, engine='vectorised', batch_size=batch_size,
                             progress=False, figures=False)
            wall = time.perf_counter() - t0
            rows = read_table(Path(tmp) / 'out').num_rows
            size_mb = sum(f.stat().st_size for f in (Path(tmp) / 'out').rglob('*') if f.is_file()) / 2**20
        assert s['status']['ok'] == seeds and rows == seeds, s['status']
        return {'runs': seeds, 'wall_s': wall, 'driver_peak_rss_mb': _peak_rss_mb(),
                'driver_peak_rss_before_mb': before, 'worker_peak_rss_mb': max(client.run(_peak_rss_mb).values()),
                'results_folder_mb': size_mb, 'vehicle_seconds_per_s': s['session']['vehicle_seconds_per_s']}
    finally:
        client.close(timeout=10)
        cluster.close(timeout=10)


def memory_sizes(sizes, args) -> dict:
    import subprocess
    import sys
    out = {'benchmark': 'campaign.memory', 'duration_s': args.duration, 'batch_size': args.batch_size,
           'engine': 'vectorised', 'sizes': {}, 'load_average': os.getloadavg()}
    for n in sizes:
        cmd = [sys.executable, __file__, '--memory-one', str(n), '--duration', str(args.duration),
               '--batch-size', str(args.batch_size)] + (['--workers', str(args.workers)] if args.workers else [])
        r = subprocess.run(cmd, capture_output=True, text=True, check=True)
        out['sizes'][n] = json.loads(r.stdout.strip().splitlines()[-1])
    lo, hi = out['sizes'][min(sizes)], out['sizes'][max(sizes)]
    out['runs_ratio'] = max(sizes) / min(sizes)
    out['driver_rss_ratio'] = hi['driver_peak_rss_mb'] / lo['driver_peak_rss_mb']
    out['worker_rss_ratio'] = hi['worker_peak_rss_mb'] / lo['worker_peak_rss_mb']
    return out


def _reset_rss_marker() -> None:
    """(ru_maxrss cannot be reset; the value reported is the worker's peak so far, which the largest
    batch sets: it is measured again after every engine's campaign.)"""


if __name__ == '__main__':
    main()
