"""The ROS 2 mission against the batch runner: simulated-to-wall time ratio, odometry->wrench latency, CPU, memory.

    .venv/bin/python benchmarks/ros.py [--duration 30] [--repeats 3] [--scenario paper] [--memory-duration 600]

Prints one JSON object.  Every round runs each set-up once (round-robin, so the load of this shared
machine hits all of them alike); the numbers are medians over ``--repeats`` rounds:

* ``batch``: ``auv_bringup.batch.run_scenario`` (the same controller core and plant in a plain loop);
* ``in_process``: ``auv_bringup.mission.run_mission`` -- the three nodes in one process, one
  ``EventsExecutor``, lockstep on sim time (no bag, no figures);
* ``in_process_bag``: the same recording every contract topic and ``/clock`` into an MCAP bag;
* ``processes``: one OS process per node over DDS (Fast DDS, localhost), lockstep.

Per set-up: ``realtime_factor`` (simulated seconds per wall second of the stepping: for the ROS runs
from the sim's first step to its last, timed inside the sim; planning and start-up excluded in every
set-up, as in the batch runner's own figure), ``wall_s``; for the ROS
runs ``latency_ms`` (odometry published by the sim -> the wrench for that stamp received by the sim:
both DDS hops, the controller's deserialisation, core and serialisation; median and p99 over all
steps), ``cpu_s`` (in one process: wall time spent in each node's step callbacks; with processes:
user + system CPU of each process from ``/proc``, start-up and planning included) and the check that
the run reproduced the batch (``final_position_diff_m``).

``memory``: resident memory (``VmRSS`` of ``/proc``) of each node over ``--memory-duration`` simulated
seconds (600) flat out (lockstep, as fast as possible), the nodes with their own default parameters
for the history (``keep_history: true``, no ``log_file``: the open-ended ``ros2 run`` case), once with
the three nodes in one process (``one_process``: that process's RSS; the nodes' history buffers in
``history_bytes``) and once with one process per node (``processes``: each node's RSS).  ``start``
is sampled at the sim's first step (imports, vehicle model and plan done), ``end`` when the sim
reaches the duration, ``peak`` is the largest of the samples taken every 0.5 wall seconds; growth =
end - start.  ``aims``: the issue's targets.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _batch(scenario, duration):
    from auv_bringup.batch import run_scenario
    r = run_scenario(scenario, duration=duration)
    return {'realtime_factor': r.metrics['realtime_factor'], 'wall_s': r.metrics['wall_time_s'],
            'final_position': r.series['g'][-1, :3, 3]}


def _mission(scenario, duration, processes, bag, out):
    from auv_bringup.mission import run_mission
    s = run_mission(scenario, out, processes=processes, record_bag=bag, progress=False, figures=False,
                    duration=duration, timeout_s=900.0)
    series = np.load(Path(out) / 'series.npz')
    ros = s['ros']
    return {'realtime_factor': s['realtime_factor'], 'wall_s': s['details']['wall_time_s'],
            'latency_median_ms': ros['odom_to_wrench_latency']['median_ms'],
            'latency_p99_ms': ros['odom_to_wrench_latency']['p99_ms'],
            'cpu_s': ros['cpu_s'], 'unanswered_steps': ros['unanswered_steps'],
            'final_position': series['g'][-1, :3, 3]}


def _rss_mb(pid: int | str = 'self') -> float | None:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _open_ended_parameters(scenario, out, duration):
    """Each node's mission parameters, but with the nodes' own defaults for the history (keep_history:
    true, no log_file) as an open-ended ``ros2 run`` has them, and the run ``duration`` long."""
    from auv_bringup.graph import node_parameters
    from auv_bringup.scenarios import load_scenario
    sc = load_scenario(scenario).with_changes(duration=duration)
    params = node_parameters(sc, out)
    for p in params.values():
        for key in ('keep_history', 'history_length', 'log_file'):
            p.pop(key, None)
    return params


def _memory_one_process(scenario, duration, out):
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from auv_bringup.graph import NODES
    from auv_msgs_py.nodes import make_executor
    params = _open_ended_parameters(scenario, out, duration)
    context = rclpy.Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    nodes = {}
    try:
        for node in NODES:
            cls = node.load_class()
            nodes[node.name] = cls(context=context, parameter_overrides=[Parameter(k, value=v)
                                                                        for k, v in params[node.name].items()])
            if node.name == 'planner_node':
                nodes[node.name].wait_for_plan()
        sim = nodes['sim_node']
        ex = make_executor(context)
        for n in nodes.values():
            ex.add_node(n)
        start = peak = None
        wall0 = time.perf_counter()
        last = 0.0
        while not sim.finished:
            ex.spin_once(timeout_sec=0.1)
            now = time.perf_counter()
            if start is None and sim.k >= 1:
                start = peak = _rss_mb()
            elif start is not None and now - last >= 0.5:
                last, peak = now, max(peak, _rss_mb())
        end = _rss_mb()
        wall = time.perf_counter() - wall0
        history = {'sim_node': sim._steps.nbytes + sim._latencies.nbytes,
                   'controller_node': nodes['controller_node']._hist.nbytes}
        ex.shutdown()
    finally:
        for n in nodes.values():
            n.destroy_node()
        context.try_shutdown()
    return {'rss_mb': {'start': start, 'end': end, 'peak': max(peak, end), 'growth': end - start},
            'history_bytes': history, 'sim_steps': sim.stats['steps'], 'realtime_factor': duration / wall}


def _memory_processes(scenario, duration, out):
    import subprocess

    import rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    from auv_bringup.graph import NODES
    from auv_bringup.mission_outputs import write_params_files
    from auv_msgs_py import conversions, topics
    from auv_msgs_py.domain import claim_domain_id, isolation_environment
    from auv_msgs_py.nodes import make_executor
    params = _open_ended_parameters(scenario, out, duration)
    files = write_params_files(params, Path(out))
    claim = claim_domain_id(holder='benchmarks/ros.py')
    env = dict(os.environ, **isolation_environment(claim.domain_id))
    context = rclpy.Context()
    rclpy.init(args=[], context=context, domain_id=claim.domain_id, signal_handler_options=SignalHandlerOptions.NO)
    procs, sim_t = {}, [0.0]
    t0 = 1.0
    try:
        monitor = Node('memory_monitor', context=context)
        topics.create_subscription(monitor, topics.CLOCK, lambda m: sim_t.__setitem__(
            0, conversions.stamp_to_ns(m.clock) * 1e-9 - t0))
        ex = make_executor(context)
        ex.add_node(monitor)
        for node in NODES:
            procs[node.name] = subprocess.Popen([sys.executable, '-m', node.module, '--ros-args', '--params-file',
                                                 str(files[node.name])], env=env, stdout=subprocess.DEVNULL,
                                                stderr=subprocess.DEVNULL)
        start, peak, last = None, {}, 0.0
        wall0 = time.perf_counter()
        while sim_t[0] < duration - 1e-6:
            ex.spin_once(timeout_sec=0.1)
            if any(p.poll() is not None for p in procs.values()):
                raise RuntimeError('a node process died')
            if time.perf_counter() - wall0 > 1800:
                raise RuntimeError(f'no end after 1800 s (sim time {sim_t[0]:.1f} s)')
            now = time.perf_counter()
            if start is None and sim_t[0] > 0.0:
                start = {n: _rss_mb(p.pid) for n, p in procs.items()}
                peak = dict(start)
                loop0 = now
            elif start is not None and now - last >= 0.5:
                last = now
                peak = {n: max(peak[n], _rss_mb(p.pid) or 0.0) for n, p in procs.items()}
        end = {n: _rss_mb(p.pid) for n, p in procs.items()}
        wall = time.perf_counter() - loop0
        ex.shutdown()
        monitor.destroy_node()
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(2)
        for p in procs.values():
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        context.try_shutdown()
        claim.release()
    return {'rss_mb': {n: {'start': start[n], 'end': end[n], 'peak': max(peak[n], end[n]),
                           'growth': end[n] - start[n]} for n in procs}, 'realtime_factor': duration / wall}


def _median_dict(runs: list[dict]) -> dict:
    out = {}
    for key in runs[0]:
        vals = [r[key] for r in runs]
        if isinstance(vals[0], dict):
            out[key] = _median_dict(vals)
        elif isinstance(vals[0], (int, float)) and not isinstance(vals[0], bool) and None not in vals:
            out[key] = statistics.median(vals)
        else:
            out[key] = vals[0]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', default='paper')
    ap.add_argument('--duration', type=float, default=30.0, help='simulated seconds per run (default 30)')
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--memory-duration', type=float, default=600.0,
                    help='simulated seconds of the memory runs (default 600; 0 skips them)')
    args = ap.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
    os.environ.setdefault('MPLBACKEND', 'Agg')
    setups = ('batch', 'in_process', 'in_process_bag', 'processes')
    runs: dict[str, list] = {k: [] for k in setups}
    with tempfile.TemporaryDirectory(prefix='bench_ros_') as tmp:
        for r in range(args.repeats):
            for k in setups:
                out = Path(tmp) / f'{k}_{r}'
                if k == 'batch':
                    runs[k].append(_batch(args.scenario, args.duration))
                else:
                    runs[k].append(_mission(args.scenario, args.duration, k == 'processes', k == 'in_process_bag',
                                            out))
                print(f'round {r + 1}/{args.repeats}: {k} {runs[k][-1]["realtime_factor"]:.1f}x',
                      file=sys.stderr)
        memory = {}
        if args.memory_duration > 0:
            for k, fn in (('one_process', _memory_one_process), ('processes', _memory_processes)):
                memory[k] = fn(args.scenario, args.memory_duration, Path(tmp) / f'memory_{k}')
                print(f'memory {k}: {json.dumps(memory[k]["rss_mb"])}', file=sys.stderr)
    ref = runs['batch'][0]['final_position']
    result = {'scenario': args.scenario, 'duration_s': args.duration, 'repeats': args.repeats,
              'machine': {'cpus': os.cpu_count(), 'python': platform.python_version(),
                          'load_average': os.getloadavg()}}
    for k in setups:
        diffs = [float(np.abs(x['final_position'] - ref).max()) for x in runs[k]]
        for x in runs[k]:
            x.pop('final_position')
        result[k] = _median_dict(runs[k])
        result[k]['final_position_diff_m'] = max(diffs)
    result['ratios'] = {
        'in_process_vs_batch': result['in_process']['realtime_factor'] / result['batch']['realtime_factor'],
        'processes_vs_batch': result['processes']['realtime_factor'] / result['batch']['realtime_factor'],
        'bag_cost': 1.0 - result['in_process_bag']['realtime_factor'] / result['in_process']['realtime_factor'],
    }
    result['aims'] = {
        'in_process_realtime_factor': {'aim': '>= 45', 'value': result['in_process']['realtime_factor'],
                                       'met': result['in_process']['realtime_factor'] >= 45.0},
        'in_process_latency_p99_ms': {'aim': '<= 2', 'value': result['in_process']['latency_p99_ms'],
                                      'met': result['in_process']['latency_p99_ms'] <= 2.0},
    }
    if memory:
        result['memory'] = dict(memory, duration_s=args.memory_duration)
        growth = {'one_process': memory['one_process']['rss_mb']['growth'],
                  **{f'processes.{n}': v['growth'] for n, v in memory['processes']['rss_mb'].items()}}
        result['aims']['rss_growth_mb_per_node'] = {'aim': '< 20', 'value': growth,
                                                    'met': all(v < 20.0 for v in growth.values())}
    print(json.dumps(result, indent=1))
    return 0


if __name__ == '__main__':
    start = time.perf_counter()
    code = main()
    print(f'benchmarks/ros.py: {time.perf_counter() - start:.0f} s', file=sys.stderr)
    raise SystemExit(code)
