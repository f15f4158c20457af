"""The mission with one OS process per node (``python -m <module> --ros-args --params-file ...`` with this
interpreter), talking over DDS; this process watches ``/clock``, records and stops the children
(``mission.run_mission`` with ``processes=True``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from auv_bringup.graph import NODES, clock_start
from auv_bringup.mission_bag import StartGate, bag_custom_data, check_bag, close_bag, record_on
from auv_bringup.mission_domain import MissionDomain
from auv_bringup.mission_outputs import write_params_files
from auv_bringup.mission_support import Interrupt, MissionError, Progress, RunClock, StallLog, latency_stats

__all__ = ['run_processes']


def run_processes(sc, out: Path, params: dict, record_bag: bool, progress: Progress, timeout_s: float | None,
                  intr: Interrupt, domain: MissionDomain):
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from auv_msgs_py import conversions, topics
    from auv_msgs_py.nodes import STOP_REASONS, drain, make_executor, stop_reason_of

    files = write_params_files(params, out)
    logs = out / 'logs'
    logs.mkdir(parents=True, exist_ok=True)
    context = domain.context()
    procs: dict[str, subprocess.Popen] = {}
    log_handles = []
    monitor, bag, executor = None, None, None
    info = {'interrupted': False}
    sim_t = [0.0]
    t0 = clock_start()
    end_ns = int(round((t0 + sc.duration) * 1e9))
    try:
        domain.check_empty(context)
        executor = make_executor(context)
        monitor = Node('mission_monitor', context=context, parameter_overrides=[Parameter('use_sim_time', value=True)])

        clock = RunClock(sc, monitor)

        def on_clock(msg):
            sim_t[0] = conversions.stamp_to_ns(msg.clock) * 1e-9 - t0
            clock.guard.stamp(conversions.stamp_to_ns(msg.clock))

        planner_error = []

        def on_diagnostics(msg):
            for st in msg.status:
                values = {kv.key: kv.value for kv in st.values}
                if 'planner' in st.name and values.get('plans') == '0' and values.get('failures', '0') != '0':
                    planner_error.append(values.get('last_error') or st.message)

        ends = []               # the sim's sim/end (how the run ended; latched)

        def on_end(msg):
            ends.append({kv.key: kv.value for kv in msg.values})

        topics.create_subscription(monitor, topics.CLOCK, on_clock)
        topics.create_subscription(monitor, topics.DIAGNOSTICS, on_diagnostics)
        topics.create_subscription(monitor, topics.SIM_END, on_end)
        executor.add_node(monitor)
        if record_bag:
            bag = record_on(monitor, out, bag_custom_data(sc, params))
        wall0 = time.perf_counter()
        for node in NODES:                           # planner first: its latched plan waits for the others
            name = node.name
            handle = open(logs / f'{name}.log', 'w')
            log_handles.append(handle)
            # the sim starts paused when recording (released by the gate); the params file keeps paused: false
            extra = ['-p', 'paused:=true'] if (name == 'sim_node' and bag is not None) else []
            procs[name] = subprocess.Popen(
                [sys.executable, '-m', node.module, '--ros-args', '--params-file', str(files[name]), *extra],
                stdout=handle, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=_child_env(domain))
        gate = _processes_gate(bag, monitor)
        stall = StallLog()

        def waiting_for():
            stopped = [n for n, p in procs.items() if p.poll() is None and _proc_state(p.pid) in ('T', 't')]
            if sim_t[0] <= 0.0:
                return 'the nodes to start and the sim to publish /clock (see logs/*.log)'
            if stopped:           # named: the run goes on when it gets SIGCONT
                return (f'sim_node: the sim time has stood at {sim_t[0]:.2f} s: {", ".join(stopped)} '
                        f'{"is" if len(stopped) == 1 else "are"} stopped (SIGSTOP; see {logs}/)')
            return (f'sim_node: the sim time has stood at {sim_t[0]:.2f} s (a stopped or stalled sim, or a '
                    f'controller that does not answer? see {logs / "sim_node.log"})')
        sim_log = out / 'sim_log.npz'
        loop0 = None
        # until the sim says the run ended (it writes its log first), a node stops before the end, or Ctrl-C
        while not (ends and sim_log.exists()) and not intr.requested:
            executor.spin_once(timeout_sec=0.05)
            check_bag(bag)
            if gate is not None:
                gate.poll()
            stall.update(sim_t[0], waiting_for)
            if loop0 is None and sim_t[0] > 0.0:
                loop0 = time.perf_counter()
            progress.update(sim_t[0])
            domain.check_alone(monitor)
            clock.check()
            if planner_error:
                from auv_planner.planner import PlanningError
                raise PlanningError(planner_error[-1])
            if ends and ends[-1].get('reason') in STOP_REASONS:
                intr.by = intr.by or {'node': 'sim_node', 'signal': ends[-1]['reason']}
            gone = [name for name, p in procs.items() if p.poll() is not None]
            if gone and not intr.requested:
                drain(executor, 0.3)                 # a Ctrl-C reaches the children too: let ours land; a sim/end
                if intr.requested or (ends and sim_log.exists()):
                    break
                name = gone[0]
                reason = stop_reason_of(_text(logs / f'{name}.log'), name)
                if reason is None:                   # not stopped by a signal: it failed (or was killed)
                    raise MissionError(f'{name} exited with status {procs[name].returncode} '
                                       f'(see {logs / (name + ".log")}): {_tail(logs / (name + ".log"))}')
                intr.by = intr.by or {'node': name, 'signal': reason}
                break
            if timeout_s is not None and time.perf_counter() - wall0 > timeout_s:
                raise MissionError(f'the mission did not finish within {timeout_s} s of wall time '
                                   f'(sim time {sim_t[0]:.2f} s)')
        if ends and ends[-1].get('reason') in STOP_REASONS and intr.by is None:
            intr.by = {'node': 'sim_node', 'signal': ends[-1]['reason']}
        info['interrupted'], info['interrupted_by'] = intr.interrupted, intr.by
        info['recorder_wait_s'] = gate.waited_s if gate is not None else None
        if not intr.interrupted:
            sim_t[0] = (end_ns * 1e-9) - t0
        info['loop_wall_s'] = time.perf_counter() - (loop0 or wall0)
        info['wall_s_with_start'] = time.perf_counter() - wall0
        progress.update(sim_t[0], force=True)
        info['cpu_s'] = {name: _proc_cpu_s(p.pid) for name, p in procs.items()}
        # inside the try: a node that cannot stop cleanly fails the run before the bag is labelled
        problems = _stop_processes(procs)
        if problems:
            raise MissionError('; '.join(problems))
        missing = [f for f in ('sim_log.npz', 'controller_log.npz', 'plan.json') if not (out / f).is_file()]
        if missing:
            raise MissionError(f'a node did not leave its log in {out}: {", ".join(missing)} missing '
                               f'(see {logs}/)')
    finally:
        _stop_processes(procs)
        for handle in log_handles:
            handle.close()
        close_bag(bag, intr, _sim_log_diverged(out))
        if monitor is not None:
            monitor.destroy_node()
        if executor is not None:
            executor.shutdown()
        context.try_shutdown()
    from auv_msgs_py.history import NpzColumns
    try:
        sim_npz, ctl_npz = NpzColumns(out / 'sim_log.npz'), NpzColumns(out / 'controller_log.npz')
        plan_doc = json.loads((out / 'plan.json').read_text())
    except (OSError, ValueError, KeyError) as exc:
        raise MissionError(f'a node did not leave its log in {out}: {exc}') from None

    def scalar(npz, key, default):
        return npz.load(key).item() if key in npz else default
    n = sim_npz.shape('t')[0]
    info['sim_time_s'] = float(sim_npz.rows('t', n - 1, n)[0]) if n else 0.0
    stepping = float(scalar(sim_npz, 'stepping_wall_s', np.nan))
    if np.isfinite(stepping):
        info['loop_wall_s'] = stepping                 # the sim's own first step -> last step
    info['latency'] = latency_stats(sim_npz.load('latencies') if 'latencies' in sim_npz else [])
    info['diverged'] = bool(scalar(sim_npz, 'diverged', False))
    info['lockstep_timeouts'] = int(scalar(sim_npz, 'lockstep_timeouts', 0)) if 'lockstep_timeouts' in sim_npz \
        else None
    info['cpu_s']['sim_node_callbacks'] = float(scalar(sim_npz, 'cpu_s', np.nan))
    info['cpu_s']['controller_node_callbacks'] = float(scalar(ctl_npz, 'cpu_s', np.nan))
    return plan_doc, info


def _sim_log_diverged(out: Path) -> bool:
    try:
        return bool(np.load(out / 'sim_log.npz').get('diverged', False))
    except (OSError, ValueError):
        return False


def _child_env(domain) -> dict:
    """The node processes' environment: the mission's domain, plus the pid they must die with
    (auv_msgs_py.nodes.run_node: a parent-death signal, so a SIGKILLed runner leaves no node running)."""
    from auv_msgs_py.nodes import PARENT_PID_ENV
    return dict(domain.child_env(), **{PARENT_PID_ENV: str(os.getpid())})


def _processes_gate(bag, monitor):
    if bag is None:
        return None
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    client = AsyncParameterClient(monitor, 'sim_node')

    def release():
        if not client.services_are_ready():
            return None                      # not yet: try again at the next poll
        return client.set_parameters([Parameter('paused', value=False)])
    return StartGate(bag, release)


def _text(path: Path) -> str:
    try:
        return path.read_text(errors='replace')
    except OSError:
        return ''


def _tail(path: Path, n: int = 3) -> str:
    try:
        lines = [ln for ln in path.read_text(errors='replace').splitlines() if ln.strip()]
    except OSError:
        return ''
    return ' | '.join(lines[-n:])


def _proc_state(pid: int) -> str:
    """The state letter of a live process (Linux ``/proc``: ``R``, ``S``, ``T`` stopped, ``t`` traced, ...)."""
    try:
        return Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except (OSError, IndexError):
        return ''


def _stop_processes(procs: dict, timeout_s: float = 10.0) -> list[str]:
    """SIGINT each child (they write their logs and exit), then wait; kill what hangs.  Returns one phrase per
    node that did not stop cleanly: stopped (SIGSTOP, never continued: it cannot take SIGINT, so it is killed at
    once), or still running ``timeout_s`` after SIGINT."""
    problems = []
    for name, p in procs.items():
        if p.poll() is None:
            if _proc_state(p.pid) in ('T', 't'):
                problems.append(f'{name} (process {p.pid}) was stopped (SIGSTOP) and never continued: it answered '
                                'nothing since and left no log; killed')
                p.kill()
            else:
                p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout_s
    for name, p in procs.items():
        try:
            p.wait(timeout=max(deadline - time.monotonic(), 0.1))
        except subprocess.TimeoutExpired:
            problems.append(f'{name} (process {p.pid}) did not stop within {timeout_s:g} s of SIGINT; killed')
            p.kill()
            p.wait(timeout=5)
    return problems


def _proc_cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of a live process (Linux ``/proc``)."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return None
