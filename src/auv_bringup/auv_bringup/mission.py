"""The main job: the closed-loop mission with the three ROS 2 nodes, sim time, lockstep.

:func:`run_mission` runs a scenario (``auv_bringup.scenarios``; ``paper`` by default) with
``planner_node``, ``controller_node`` and ``sim_node``:

* ``processes=False`` (default): the three nodes in this process, spun by one rclpy
  ``EventsExecutor`` (polled with ``spin_once`` so Ctrl-C stops it: TOOLCHAIN.md);
* ``processes=True``: each node in its own OS process (``python -m auv_sim.node --ros-args
  --params-file ...`` with this interpreter), talking over DDS; this process only records.

Both run on a private ROS domain by default (:class:`MissionDomain`: a claimed id, localhost-only
discovery), so two missions on one machine never mix; ``domain_id`` (``--domain-id``) joins a
visible one instead.  The nodes and their parameters come from one table, ``auv_bringup.graph`` (also behind
``launch/mission.launch.py``).  Both are lockstep runs on sim time: the sim starts ``/clock`` at
1 s and advances a step only
when the controller has answered that step's odometry, so the run is deterministic for a seed
and reproduces the batch runner (``auv_bringup.batch``) when in one process.

The output folder gets ``params/<node>.yaml`` (the exact parameters of each node),
``sim_log.npz`` and ``controller_log.npz`` (the run's histories), ``summary.json`` (the batch
runner's metrics for the run, plus timing), the figures (``auv_bringup.figures``), and with
``record_bag`` the bag of every contract topic and ``/clock`` in ``bag/``.  On Ctrl-C the
mission stops cleanly, keeps what was written and writes the summary of the part that ran
(``"interrupted": true``).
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
import yaml

from auv_bringup.graph import NODES, RECORDER, clock_start, fixed_parameters, node_parameters
from auv_bringup.metrics import jsonable
from auv_msgs_py.cli_support import STOP_SIGNALS, ArgumentParser, on_stop_signal, output_path
from auv_msgs_py.inputs import excerpt

__all__ = ['run_mission', 'main_ros', 'node_parameters', 'MissionError']


class MissionError(RuntimeError):
    """The mission could not run (a node failed to start, a process died, a timeout)."""




def _overrides(values: dict) -> list:
    from rclpy.parameter import Parameter
    return [Parameter(k, value=v) for k, v in values.items()]


def _write_params_files(params: dict[str, dict], out: Path) -> dict[str, Path]:
    """``params/<node>.yaml``: each node's parameters as a ``--params-file`` (namespaces nested, as rcl reads them)."""
    from auv_msgs_py.atomic import atomic_write
    from auv_msgs_py.params import nest_parameters
    files = {}
    for name, values in params.items():
        path = out / 'params' / f'{name}.yaml'
        atomic_write(path, yaml.safe_dump({name: {'ros__parameters': nest_parameters(values)}}, sort_keys=False))
        files[name] = path
    return files


# ------------------------------------------------------------------------------------------------
# Progress

class _Progress:
    """A bar on stderr when it is a terminal, else a line per 10 %; nothing when disabled."""

    def __init__(self, total_s: float, enabled: bool):
        self.total = max(total_s, 1e-9)
        self.enabled = enabled
        self.tty = enabled and sys.stderr.isatty()
        self._last_wall = 0.0
        self._last_decile = -1
        self._wall0 = time.perf_counter()

    def update(self, sim_s: float, force: bool = False) -> None:
        if not self.enabled:
            return
        frac = min(max(sim_s / self.total, 0.0), 1.0)
        now = time.perf_counter()
        if self.tty:
            if force or now - self._last_wall >= 0.2:
                self._last_wall = now
                width = 30
                fill = int(round(frac * width))
                rate = sim_s / max(now - self._wall0, 1e-9)
                sys.stderr.write(f'\r[{"#" * fill}{"." * (width - fill)}] {100 * frac:5.1f}%  '
                                 f't = {sim_s:6.1f} / {self.total:.1f} s  ({rate:5.1f}x real time) ')
                sys.stderr.flush()
        else:
            decile = int(frac * 10 + 1e-9)
            if decile > self._last_decile:
                self._last_decile = decile
                sys.stderr.write(f'mission: {10 * decile}%\n')
                sys.stderr.flush()

    def close(self) -> None:
        if self.tty:
            sys.stderr.write('\n')
            sys.stderr.flush()


# ------------------------------------------------------------------------------------------------
# Histories -> the batch runner's series

SERIES_CHUNK = 1024     # control samples per piece of the series built from the logs (memory: a piece at a time)
SERIES_COLUMNS = {'t': ((), float), 'g': ((4, 4), float), 'nu': ((6,), float), 'g_star': ((4, 4), float),
                  'V_star': ((6,), float), 'V_star_dot': ((6,), float), 'V_ref': ((6,), float), 'd_hat': ((6,), float),
                  'tau': ((6,), float), 'tau_demand': ((6,), float), 'saturated': ((6,), bool), 'd': ((6,), float),
                  'd_smooth': ((6,), float)}
_CONTROLLER_COLUMNS = ('g_star', 'V_star', 'V_star_dot', 'V_ref', 'd_hat', 'tau', 'tau_demand', 'saturated')


def _controller_rows(t_ns: np.ndarray, wanted: np.ndarray) -> tuple[np.ndarray, int]:
    """Index of the controller's answer to each wanted stamp; a stamp not answered (a lockstep timeout) holds the
    previous answer; the series ends before a first stamp not answered.  Returns (rows, unanswered)."""
    if not len(wanted):
        return np.zeros(0, dtype=np.int64), 0
    if len(t_ns) and np.all(np.diff(t_ns) > 0):
        idx = np.minimum(np.searchsorted(t_ns, wanted), max(len(t_ns) - 1, 0))
        found = t_ns[idx] == wanted if len(t_ns) else np.zeros(len(wanted), dtype=bool)
    else:                                     # not in stamp order (never in a run): the first answer per stamp
        by_stamp = {}
        for i, s_ in enumerate(t_ns.tolist()):
            by_stamp.setdefault(int(s_), i)
        idx = np.array([by_stamp.get(int(w), -1) for w in wanted.tolist()], dtype=np.int64)
        found = idx >= 0
    if not found[0]:
        return np.zeros(0, dtype=np.int64), 1
    filled = np.where(found, np.arange(len(found)), 0)
    np.maximum.accumulate(filled, out=filled)               # the latest answered sample at or before each
    return idx[filled].astype(np.int64), int(np.count_nonzero(~found))


def stream_series(scenario, sim_log: Path, ctl_log: Path, out_path: Path, *, actuated=None,
                  errors: bool = True) -> tuple[dict, dict | None]:
    """The series of ``auv_bringup.batch.run_scenario`` from the sim's and the controller's logs (``.npz``),
    built and written to ``out_path`` (``series.npz``) :data:`SERIES_CHUNK` control samples at a time, so the
    memory it takes does not grow with the run's duration.

    Control samples ``k`` at ``t_k = k control_dt`` are matched to the controller's answers by stamp; a step
    the controller did not answer (a lockstep timeout) holds the previous answer and is counted.  With
    ``errors``, also the per-sample errors the metrics are reduced from (``metrics.sample_errors``, joined).
    Returns ``({'control_samples': K, 'unanswered_steps': n}, errors or None)``.
    """
    from auv_bringup.metrics import join_errors, sample_errors
    from auv_msgs_py.history import History, NpzColumns, write_npz_streamed
    from auv_sim.disturbances import Disturbances

    sc = scenario
    ratio = sc.control_ratio
    h = sc.plant_dt
    dt_ns = int(round(h * 1e9))
    t0_ns = int(round(clock_start() * 1e9))
    sim, ctl = NpzColumns(sim_log), NpzColumns(ctl_log)
    n_states = sim.shape('g')[0]
    n_ctl = min(int(round(sc.duration / sc.control_dt)), (n_states - 1) // ratio + 1 if n_states else 0)
    wanted = t0_ns + np.arange(n_ctl, dtype=np.int64) * (ratio * dt_ns)
    rows, missing = _controller_rows(ctl.load('t_ns').astype(np.int64), wanted)
    K = len(rows)
    dist = Disturbances(sc.disturbance_config(), seed=sc.seed, dt=h)
    parts_dir = out_path.with_name(out_path.name + '.parts')
    series = History(SERIES_COLUMNS, chunk_rows=SERIES_CHUNK, spill_dir=parts_dir)
    pieces = []
    try:
        for k0 in range(0, K, SERIES_CHUNK):
            k1 = min(K, k0 + SERIES_CHUNK)
            S = {'t': np.arange(k0, k1) * sc.control_dt}
            for key in ('g', 'nu'):
                S[key] = sim.rows(key, k0 * ratio, (k1 - 1) * ratio + 1)[::ratio]
            r = rows[k0:k1]
            lo = int(r.min())
            for key in _CONTROLLER_COLUMNS:
                S[key] = ctl.rows(key, lo, int(r.max()) + 1)[r - lo]
            S['saturated'] = S['saturated'].astype(bool)
            # the disturbance over the control interval that ends at each sample (0 at k = 0), as the batch runner
            first = max(k0, 1)
            d_plant = sim.rows('d', (first - 1) * ratio, (k1 - 1) * ratio)
            S['d'] = np.zeros((k1 - k0, 6))
            S['d_smooth'] = np.zeros((k1 - k0, 6))
            for k in range(first, k1):
                a = (k - 1) * ratio - (first - 1) * ratio
                S['d'][k - k0] = np.sum(d_plant[a:a + ratio], axis=0) / ratio
                acc = np.zeros(6)
                for j in range((k - 1) * ratio, k * ratio):
                    acc += dist.smooth_tuple(j * h)
                S['d_smooth'][k - k0] = acc / ratio
            series.extend(**S)
            if errors:
                pieces.append(sample_errors(S, actuated))
        write_npz_streamed(out_path, {key: (series, key) for key in SERIES_COLUMNS}, {})
    finally:
        series.discard()
    joined = join_errors(pieces) if errors and pieces else None
    return {'control_samples': K, 'unanswered_steps': missing}, joined


def _latency_stats(latencies) -> dict:
    lat = np.asarray(latencies, dtype=float)
    if lat.size == 0:
        return {'samples': 0, 'median_ms': None, 'p99_ms': None, 'max_ms': None}
    return {'samples': int(lat.size), 'median_ms': float(np.median(lat) * 1e3),
            'p99_ms': float(np.percentile(lat, 99) * 1e3), 'max_ms': float(lat.max() * 1e3)}


def _proc_cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of a live process (Linux ``/proc``)."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return None


# ------------------------------------------------------------------------------------------------
# The run

class _Interrupt:
    """Ctrl-C (SIGINT), SIGTERM or SIGHUP (a closed terminal; ``auv_msgs_py.cli_support.STOP_SIGNALS``) while
    the mission runs: set :attr:`requested`; the spin loop then stops between two callbacks and the mission
    writes what ran (no exception inside a node's callback, so no traceback).  A second Ctrl-C raises
    ``KeyboardInterrupt`` (e.g. to abort a long planning).

    :attr:`by` says who cut the run short: ``{'node': 'auv-mission', 'signal': 'SIGINT'}`` for this process,
    or, set by the runner, a node that stopped before the end (``{'node': 'sim_node', 'signal': 'SIGTERM'}``)."""

    RUNNER = 'auv-mission'

    def __init__(self):
        self.requested = False
        self.by: dict | None = None
        self._old = {}

    def __enter__(self):
        import threading
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS:
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        on_stop_signal(signum)
        if self.requested and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.requested = True
        if self.by is None:
            self.by = {'node': self.RUNNER, 'signal': signal.Signals(signum).name}

    @property
    def interrupted(self) -> bool:
        return self.by is not None

    def __exit__(self, *exc):
        for sig, handler in self._old.items():
            signal.signal(sig, handler)
        return False


def _freeze_heap() -> None:
    """Move everything built so far (modules, models, the plan) out of the cyclic GC's reach: a full
    collection of that heap in the middle of a step costs milliseconds of odometry->wrench latency."""
    import gc
    gc.collect()
    gc.freeze()


# ------------------------------------------------------------------------------------------------
# The ROS domain: private to the run unless --domain-id says otherwise

class MissionDomain:
    """Where the mission's nodes talk (two missions in one domain would answer each other's odometry).

    ``domain_id=None``: a private domain, claimed with ``auv_msgs_py.domain.claim_domain_id`` (no other
    claimant on this machine gets it) and localhost-only discovery (no other machine reaches it).  A
    given ``domain_id`` (``--domain-id``, to watch the run from RViz or ``ros2``) keeps the environment's
    discovery range; it is claimed too, so a second ``auv-mission`` on the same id is refused at once, and
    the mission stops with an error when another node of the mission's names appears there
    (:meth:`check_alone`).
    """

    def __init__(self, domain_id: int | None = None):
        from auv_msgs_py.domain import DomainInUse, claim_domain_id, isolation_environment
        self.private = domain_id is None
        try:
            self.claim = claim_domain_id(domain_id, holder='auv-mission')
        except DomainInUse as exc:
            raise MissionError(f'--domain-id {domain_id}: {exc}; two missions in one domain would mix: leave '
                               '--domain-id out (a private domain) or pick another') from None
        self.domain_id = self.claim.domain_id
        self.env = isolation_environment(self.domain_id, localhost=self.private)
        self._next_check = 0.0

    def describe(self) -> str:
        if self.private:
            return (f'ROS domain {self.domain_id} (private to this run, localhost only; --domain-id N joins a '
                    'visible one)')
        return f'ROS domain {self.domain_id} (--domain-id; visible to other ROS 2 nodes there)'

    def child_env(self) -> dict:
        return dict(os.environ, **self.env)

    def context(self):
        """A fresh rclpy context on this domain, without rclpy's signal handlers (:class:`_Interrupt` owns
        Ctrl-C and the spin_once loop polls it: TOOLCHAIN.md, EventsExecutor.spin() would ignore it)."""
        import rclpy
        from rclpy.signals import SignalHandlerOptions
        context = rclpy.Context()
        saved = {k: os.environ.get(k) for k in self.env}
        os.environ.update(self.env)              # rcl reads the discovery range when the context starts
        try:
            rclpy.init(args=[], context=context, domain_id=self.domain_id,
                       signal_handler_options=SignalHandlerOptions.NO)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        return context

    def foreign_nodes(self, node, own: int = 0) -> list[str]:
        """Names of the mission's nodes seen on the domain more than ``own`` times (0 before our nodes exist)."""
        names = [n for n, _ in node.get_node_names_and_namespaces()]
        return sorted({m.name for m in NODES if names.count(m.name) > own})

    def check_empty(self, context, wait_s: float = 1.5) -> None:
        """Before the nodes start on a given domain: refuse when nodes of the mission's names are there."""
        if self.private:
            return
        from rclpy.node import Node
        probe = Node('mission_domain_probe', context=context)
        try:
            time.sleep(wait_s)                   # DDS discovery of what is already there
            found = self.foreign_nodes(probe)
        finally:
            probe.destroy_node()
        if found:
            raise MissionError(f'--domain-id {self.domain_id}: {", ".join(found)} already run there (another '
                               'mission?); two missions in one domain would mix: pick another id or leave '
                               '--domain-id out')

    def check_alone(self, node) -> None:
        """During the run (at most once a wall second): stop with an error when a second node of one of the
        mission's names has joined the domain."""
        now = time.monotonic()
        if now < self._next_check:
            return
        self._next_check = now + 1.0
        found = self.foreign_nodes(node, own=1)
        if found:
            raise MissionError(f'another {", ".join(found)} joined ROS domain {self.domain_id} during the run: the '
                               'two missions would mix, stopping (leave --domain-id out for a private domain)')

    def release(self) -> None:
        self.claim.release()


def _bag_custom_data(sc, params: dict) -> dict[str, str]:
    """What ``auv-bag plot`` / ``replay-controller`` need to rebuild the run from the bag alone: the
    scenario name, each node's parameters (params-file YAML) and the controller's effective settings."""
    import dataclasses

    from auv_controller.settings import config_from_settings
    from auv_msgs_py.params import nest_parameters
    config = config_from_settings(params['controller_node'])
    data = {'scenario': sc.name,
            # what the bag must cover (auv_msgs_py.bag: "complete" means from this first step on)
            'first_step_ns': str(int(round(clock_start() * 1e9))), 'coverage_topic': '/odom', 'run_status': 'running',
            'controller_config': yaml.safe_dump(jsonable(dataclasses.asdict(config)), sort_keys=False)}
    for name, values in params.items():
        data[f'params/{name}'] = yaml.safe_dump({name: {'ros__parameters': nest_parameters(values)}},
                                                sort_keys=False)
    return data


def _record(node, out: Path, custom_data: dict[str, str]):
    """Record the mission's bag on ``node`` with the recorder settings of ``mission.yaml``."""
    from auv_msgs_py.recorder import attach_recorder
    rec = fixed_parameters(RECORDER.name)
    return attach_recorder(node, out / 'bag', rec['topics'], storage=rec['storage'], custom_data=custom_data)


def _attach_bag(context, executor, out: Path, custom_data: dict[str, str]):
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    node = Node('mission_recorder', context=context, parameter_overrides=[Parameter('use_sim_time', value=True)])
    executor.add_node(node)
    return node, _record(node, out, custom_data)


WAIT_LOG_S = 3.0          # wall s: the runner says what it waits for at most this often (tests make it short)
MATCH_TIMEOUT_S = 60.0    # wall s for the recorder to match every publisher before the sim is released


def _say(text: str) -> None:
    sys.stderr.write(f'mission: {text}\n')
    sys.stderr.flush()


class _StallLog:
    """A waiting runner never looks hung: what it waits for, on stderr, at most every :data:`WAIT_LOG_S`."""

    def __init__(self):
        self._last_progress = self._last_log = time.monotonic()
        self._last_value = None

    def update(self, value, waiting_for) -> None:
        """``value`` (e.g. the sim time) moved: reset; else every WAIT_LOG_S log ``waiting_for()``."""
        now = time.monotonic()
        if value != self._last_value:
            self._last_value, self._last_progress = value, now
            return
        if now - self._last_progress >= WAIT_LOG_S and now - self._last_log >= WAIT_LOG_S:
            self._last_log = now
            _say(f'waiting {now - self._last_progress:.0f} s for {waiting_for()}')


class _StartGate:
    """Hold the sim (started ``paused``) until the recorder has matched every publisher of the mission
    (``graph.PUBLISHERS``) and holds the first step's odometry and the latched plan, then release it: the
    bag covers the run from its first step (issue 11, item 7).  ``release()`` sets the sim's ``paused`` to
    false and returns True when done (or a future, or None: try again)."""

    def __init__(self, bag, release):
        from auv_bringup.graph import PUBLISHERS
        from auv_msgs_py import topics
        self.bag, self._release = bag, release
        self.done = False
        self.waited_s = 0.0
        self._future = None
        self._t0 = time.monotonic()
        self._last_log = self._t0
        node = bag.node
        self.expected = {node.resolve_topic_name(topics.TOPICS[k].name): len(v)
                         for k, v in PUBLISHERS.items() if v and node.resolve_topic_name(topics.TOPICS[k].name)
                         in bag.topics}
        # in the bag before the first step: the first odometry (the sim resends it while held) and the latched
        # plan (a replay needs the reference before the odometry it answers)
        self.must_hold = [node.resolve_topic_name(t.name) for t in (topics.ODOM, topics.REFERENCE, topics.PATH)
                          if node.resolve_topic_name(t.name) in self.expected]
        # ... and an answer to that odometry recorded after the plan (the controller answers each resend): a
        # replay then knows the controller had the plan when it answered the first step
        self._answer_topic = node.resolve_topic_name(topics.WRENCH.name)
        self._answers_at_plan: int | None = None

    def missing(self) -> str:
        gaps = self.bag.unmatched(self.expected)
        parts = [f'{n} ({k} publisher{"s" if k > 1 else ""})' for n, k in sorted(gaps.items())]
        if not gaps:
            counts = self.bag.recorder.counts
            parts += [f'the first {t} message' for t in self.must_hold if not counts.get(t)]
            if not parts and self._answer_topic in self.expected:
                answers = counts.get(self._answer_topic, 0)
                if self._answers_at_plan is None:
                    self._answers_at_plan = answers
                if answers <= self._answers_at_plan:
                    parts.append(f'an answer on {self._answer_topic} after the plan')
        return ', '.join(parts)

    def poll(self) -> None:
        if self.done:
            return
        now = time.monotonic()
        if self._future is not None:
            if self._future.done():
                result = self._future.result()
                ok = result is not None and all(r.successful for r in result.results)
                if not ok:
                    raise MissionError(f'could not release sim_node (set paused false): {result}')
                self.done, self.waited_s = True, now - self._t0
            return
        missing = self.missing()
        if not missing:
            out = self._release()
            if out is True:
                self.done, self.waited_s = True, now - self._t0
                return
            if out is not None:
                self._future = out
                return
            missing = 'the parameter service of sim_node'

        if now - self._t0 > MATCH_TIMEOUT_S:
            raise MissionError(f'the recorder did not match {missing} within {MATCH_TIMEOUT_S:g} s: the sim was '
                               'never released (is a node not starting? see logs/)')
        if now - self._last_log >= WAIT_LOG_S:
            self._last_log = now
            _say(f'waiting {now - self._t0:.0f} s for the recorder to match {missing} (the sim is held at its '
                 'first step)')


class _RunClock:
    """The run's ``/clock`` under ``auv_msgs_py.clock_guard.ClockGuard``: one source (the sim), never backwards,
    never past the run's end; :meth:`check` (in the runner's loop) raises :class:`MissionError` on the first
    violation (the bag is then closed as failed, the folder stays incomplete).  ``subscribe``: a raw ``/clock``
    subscription of ``node`` feeds the guard (the in-process mode; the processes mode feeds it from its own)."""

    def __init__(self, sc, node, subscribe: bool = False):
        from auv_msgs_py.clock_guard import ClockGuard
        t0 = clock_start()
        self.guard = ClockGuard(start_ns=int(round(t0 * 1e9)), end_ns=int(round((t0 + sc.duration) * 1e9)))
        self.node = node
        self._next = 0.0
        if subscribe:
            self.guard.attach(node)

    def check(self) -> None:
        now = time.monotonic()
        if now >= self._next:               # the graph query at most once a wall second
            self._next = now + 1.0
            self.guard.poll(self.node)
        if self.guard.error:
            raise MissionError(f'{self.guard.error}: stopping the run (leave --domain-id out for a private domain)')


def _monitor_node(context, executor):
    """A node of the runner that watches the run's ``/clock`` (in-process mode)."""
    from rclpy.node import Node
    node = Node('mission_clock_monitor', context=context)
    executor.add_node(node)
    return node


def _run_in_process(sc, out: Path, params: dict, record_bag: bool, progress: _Progress, timeout_s: float | None,
                    intr: _Interrupt, domain: MissionDomain):
    from auv_msgs_py.nodes import make_executor

    cls = {node.name: node.load_class() for node in NODES}       # the same table as the launch file

    context = domain.context()
    nodes, bag, rec_node, executor, sim = [], None, None, None, None
    info = {'interrupted': False}
    try:
        domain.check_empty(context)
        executor = make_executor(context)
        wall0 = time.perf_counter()
        planner = cls['planner_node'](context=context, parameter_overrides=_overrides(params['planner_node']))
        nodes.append(planner)
        planner.wait_for_plan(stop=lambda: intr.requested)    # planned in its worker; the sim has not started
        if intr.requested:
            raise KeyboardInterrupt
        if planner.plan is None:
            from auv_planner.planner import PlanningError
            raise PlanningError(planner.stats['last_error'] or 'no plan')
        info['plan_wall_s'] = time.perf_counter() - wall0
        controller = cls['controller_node'](context=context,
                                            parameter_overrides=_overrides(params['controller_node']))
        nodes.append(controller)
        if record_bag:
            rec_node, bag = _attach_bag(context, executor, out, _bag_custom_data(sc, params))
        # started paused when recording: released once the recorder holds the first step (the files keep false)
        sim = cls['sim_node'](context=context, parameter_overrides=_overrides(dict(params['sim_node'],
                                                                                   paused=bag is not None)))
        nodes.append(sim)
        for n in nodes:
            executor.add_node(n)
        gate = _in_process_gate(bag, sim)
        stall = _StallLog()
        clock = _RunClock(sc, monitor := _monitor_node(context, executor), subscribe=True)
        nodes.append(monitor)
        _freeze_heap()
        loop0 = time.perf_counter()
        while not sim.finished and not intr.requested:
            executor.spin_once(timeout_sec=0.1)
            if planner.planning:
                # A goal during the run (--domain-id): lockstep holds the world while the planner's worker
                # plans, as for every other computation, so the new plan starts where the vehicle is.
                planner.wait_for_plan(stop=lambda: intr.requested)
            progress.update(sim.sim_time)
            domain.check_alone(sim)
            clock.check()
            _check_bag(bag)
            if gate is not None:
                gate.poll()
            stall.update(sim.k, lambda: sim.waiting_for() or 'the sim to step')
            if timeout_s is not None and time.perf_counter() - loop0 > timeout_s:
                raise MissionError(f'the mission did not finish within {timeout_s} s of wall time '
                                   f'(sim time {sim.sim_time:.2f} s)')
        info['interrupted'], info['interrupted_by'] = intr.interrupted, intr.by
        info['recorder_wait_s'] = gate.waited_s if gate is not None else None
        info['loop_wall_s'] = sim.stepping_wall_s or (time.perf_counter() - loop0)
        progress.update(sim.sim_time, force=True)
        info['sim_time_s'] = sim.sim_time
        info['latency'] = _latency_stats(sim.latencies)
        info['cpu_s'] = {'sim_node': sim.stats['cpu_s'], 'controller_node': controller.stats['cpu_s'],
                         'planner_node': planner.stats['last_plan_wall_s'],
                         'process_total': time.process_time()}
        info['lockstep_timeouts'] = sim.stats['lockstep_timeouts']
        info['diverged'] = sim.diverged
        info['dropped_messages'] = {'sim_node': sim.drops.total, 'controller_node': controller.drops.total}
        # the histories streamed to disk while the run went (log_file): written whole now, never held in memory
        for node in (sim, controller):
            if not node.log_written:
                node.write_log()
        plan = planner.plan
        plan_doc = plan.to_dict()
        from auv_msgs_py.atomic import atomic_write
        atomic_write(out / 'plan.json', json.dumps(dict(plan_doc, plan_start_ns=planner.plan_stamp_ns), indent=1))
        return plan_doc, info
    finally:
        import gc
        gc.unfreeze()
        _close_bag(bag, intr, sim is not None and sim.diverged)
        for n in nodes + ([rec_node] if rec_node is not None else []):
            try:
                n.destroy_node()
            except Exception:  # noqa: BLE001 - best effort at shutdown
                pass
        if executor is not None:
            executor.shutdown()
        context.try_shutdown()


def _in_process_gate(bag, sim):
    if bag is None:
        return None
    from rclpy.parameter import Parameter

    def release():
        result = sim.set_parameters([Parameter('paused', value=False)])[0]
        if not result.successful:
            raise MissionError(f'could not release sim_node: {result.reason}')
        return True
    return _StartGate(bag, release)


def _run_processes(sc, out: Path, params: dict, record_bag: bool, progress: _Progress, timeout_s: float | None,
                   intr: _Interrupt, domain: MissionDomain):
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from auv_msgs_py import conversions, topics
    from auv_msgs_py.nodes import STOP_REASONS, drain, make_executor, stop_reason_of

    files = _write_params_files(params, out)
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

        clock = _RunClock(sc, monitor)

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
            bag = _record(monitor, out, _bag_custom_data(sc, params))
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
        stall = _StallLog()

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
            _check_bag(bag)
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
        _close_bag(bag, intr, _sim_log_diverged(out))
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
    info['latency'] = _latency_stats(sim_npz.load('latencies') if 'latencies' in sim_npz else [])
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
    return _StartGate(bag, release)


def _check_bag(bag) -> None:
    """The mission cannot go on recording nothing: a bag whose storage failed (a full disk) ends the run."""
    if bag is not None and bag.error is not None:
        raise MissionError(f'recording failed: {bag.error}')


def _close_bag(bag, intr=None, sim_diverged: bool = False) -> None:
    """Say how the run ended in the bag (``run_status``: complete, interrupted, diverged or failed: why), then
    close it; a close that fails is raised (one line) unless another exception is already on its way."""
    import sys as _sys

    from auv_msgs_py.bag import BagError
    if bag is None:
        return
    failing = _sys.exc_info()[1]
    if failing is not None:
        status = f'failed: {str(failing).splitlines()[0] if str(failing) else type(failing).__name__}'
    elif intr is not None and intr.interrupted:
        status = 'interrupted'
    else:
        status = 'diverged' if sim_diverged else 'complete'
    try:
        if bag.error is None:
            bag.recorder.set_custom_data('run_status', status)
            if status == 'interrupted':
                bag.recorder.set_custom_data('interrupted_by', f'{intr.by["node"]} ({intr.by["signal"]})')
    except BagError:
        pass
    try:
        bag.close()
    except BagError as exc:
        if _sys.exc_info()[1] is None:
            raise MissionError(f'recording failed: {exc}') from None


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


def run_mission(scenario='paper', out_dir='out/mission', processes: bool = False, record_bag: bool = True,
                progress: bool = True, *, duration: float | None = None, seed: int | None = None,
                real_time_factor: float = 0.0, timeout_s: float | None = None, figures: bool = True,
                overwrite: bool = False, domain_id: int | None = None) -> dict:
    """Run the closed-loop mission with the ROS 2 nodes; write ``out_dir``; return the summary dict.

    Parameters
    ----------
    scenario : str, path or ``Scenario``
        ``auv_bringup.scenarios.load_scenario`` name or file (default ``'paper'``).
    out_dir : str or Path
        Output folder (created): ``summary.json``, figures, logs, ``params/``, ``bag/``.
    processes : bool
        One OS process per node over DDS instead of one process with an executor.
    record_bag : bool
        Record every contract topic and ``/clock`` into ``out_dir/bag`` (MCAP).
    progress : bool
        Progress on stderr (a bar on a terminal, a line per 10 % otherwise).
    duration, seed : optional
        Override the scenario's duration [s] and disturbance seed.
    real_time_factor : float
        0 = as fast as possible (lockstep); 1 = real time.
    timeout_s : float, optional
        Wall-clock limit of the run; :class:`MissionError` beyond it.
    figures : bool
        Draw the figures (``auv_bringup.figures``) into ``out_dir``.
    overwrite : bool
        ``out_dir`` may hold an earlier run: it is replaced whole when this run completes (moved aside first,
        deleted at the end, put back if this run fails: :class:`auv_msgs_py.atomic.RunFolder`).  Without it
        such a folder is refused (``RunFolderError``, a ``ValueError``) before anything is written.
    domain_id : int, optional
        The ROS domain of the nodes; ``None`` (default): a private one (:class:`MissionDomain`).

    Returns
    -------
    dict
        What ``auv-mission --batch --out`` writes as ``summary.json``, for the ROS run: the
        ``auv_bringup.metrics.SUMMARY_KEYS`` (``scenario``, ``T_f``, ``final_position_error_m``, ...,
        ``realtime_factor``), ``variant``, ``seed``, ``details`` (the batch runner's full metrics dict:
        ``compute_metrics`` plus ``wall_time_s``, ``realtime_factor``, ``tau_unactuated_peak``, ...), and
        ``interrupted``, ``interrupted_by`` (who cut the run short: ``{'node': 'sim_node', 'signal': 'SIGTERM'}``,
        ``auv-mission`` itself for a Ctrl-C of the runner; None for a run that reached its end), ``diverged``,
        ``ros`` (mode, odometry->wrench latency, CPU per node, drops,
        lockstep timeouts, the plan, the bag, the figures).  The same object is written to
        ``out_dir/summary.json``.

    The folder holds one run: ``INCOMPLETE`` (a marker) while it is written, ``summary.json`` written
    last (the figures, ``series.npz`` and it are renamed into place together), so a run killed on the
    way is labelled incomplete and never looks whole.

    Raises ``auv_planner.planner.PlanningError`` (no plan), ``ScenarioError`` / ``ParameterError`` /
    ``RunFolderError`` (bad input), :class:`MissionError` (a node process died, the timeout), ``OSError``
    (an output could not be written: ``auv_msgs_py.atomic.WriteError``).  A failed run that replaced an
    earlier one puts it back and keeps its own files in ``out_dir/.failed-run-<pid>/`` (the exception's
    ``partial_run`` attribute).
    """
    from auv_bringup.scenarios import load_scenario

    sc = load_scenario(scenario)
    changes = {}
    if duration is not None:
        changes['duration'] = float(duration)
    if seed is not None:
        changes['seed'] = int(seed)
    if changes:
        sc = sc.with_changes(**changes)
    out = Path(out_dir)
    domain = MissionDomain(domain_id)          # refused (in use) before anything is written
    try:
        folder = _open_run_folder(out, overwrite)
        try:
            doc = _mission_into(sc, out, processes, record_bag, progress, real_time_factor, timeout_s, figures,
                                domain)
        except BaseException as exc:
            where = folder.fail()
            if where is not None and where != out:
                try:
                    exc.partial_run = where
                except AttributeError:
                    pass
            raise
        folder.complete()
    finally:
        domain.release()
    return doc


# What a run writes at the top of its folder (the figures: auv_bringup.figures.FIGURE_NAMES; a node's history
# streams to <log>.parts/ while it runs, left behind only by a killed node).
RUN_ENTRIES = ('summary.json', 'series.npz', 'plan.json', 'sim_log.npz', 'controller_log.npz', 'params', 'logs',
               'bag', 'manoeuvre_3d.png', 'disturbances.png', 'velocity_error.png', 'position_error.png',
               'actuators.png', 'sim_log.npz.parts', 'controller_log.npz.parts')


def _open_run_folder(out: Path, overwrite: bool):
    """The run's folder (``auv_msgs_py.atomic.RunFolder``), checked and cleared before anything is written."""
    from auv_msgs_py.atomic import RunFolder, RunFolderError
    folder = RunFolder(out, RUN_ENTRIES, overwrite=overwrite)
    try:
        folder.start()
    except RunFolderError as exc:
        raise RunFolderError(f'--out {exc}') from None
    except OSError as exc:       # e.g. a read-only parent: the output cannot be made, bad input (exit 2)
        raise RunFolderError(f'out_dir (--out) {excerpt(str(out))}: cannot create the folder '
                             f'({exc.strerror})') from None
    return folder


def _mission_into(sc, out: Path, processes: bool, record_bag: bool, progress: bool, real_time_factor: float,
                  timeout_s: float | None, figures: bool, domain) -> dict:
    """The mission into the prepared folder ``out`` (:func:`run_mission`); returns the summary."""
    from auv_bringup.figures import FIGURE_NAMES
    from auv_msgs_py.atomic import FileSet

    # every mode streams the sim's and the controller's histories to their logs (memory flat in the duration)
    params = node_parameters(sc, out, real_time_factor=real_time_factor, log_files=True)
    _write_params_files(params, out)
    if progress:
        sys.stderr.write(f'auv-mission: {domain.describe()}\n')
    bar = _Progress(sc.duration, progress)
    try:
        with _Interrupt() as intr:
            run = _run_processes if processes else _run_in_process
            plan_doc, info = run(sc, out, params, record_bag, bar, timeout_s, intr, domain)
    finally:
        bar.close()
    with FileSet(out, [*FIGURE_NAMES, 'series.npz', 'summary.json']) as files:      # renamed together at the end
        return _outputs_into(sc, out, processes, record_bag, real_time_factor, figures, domain, plan_doc, info, files)


def _outputs_into(sc, out: Path, processes: bool, record_bag: bool, real_time_factor: float, figures: bool, domain,
                  plan_doc: dict, info: dict, files) -> dict:
    """The series, the metrics, the figures and the summary of a run whose logs are in ``out``, staged in ``files``
    (renamed into place together by the caller: the summary, the marker of a whole run, last)."""
    from auv_bringup.batch import achievable, make_models
    from auv_bringup.metrics import SUMMARY_KEYS, metrics_from_errors

    T_f = float(plan_doc['T_f'])
    plant_model, _, limits = make_models(sc)
    wall = info.get('loop_wall_s') or float('nan')
    sim_s = info.get('sim_time_s', 0.0)
    metrics: dict = {'T_f': T_f}
    diverged = bool(info.get('diverged'))
    series_path = files.path('series.npz')
    match, errors = stream_series(sc, out / 'sim_log.npz', out / 'controller_log.npz', series_path,
                                  actuated=limits.actuated, errors=not diverged)
    if match['control_samples'] >= 2 and not diverged:
        # exactly the batch runner's metrics (auv_bringup.batch.run_scenario), on the ROS run's series
        ran = None if info.get('interrupted') else sc.duration        # interrupted: the samples that ran
        try:
            metrics = metrics_from_errors(errors, sc.gd, T_f, sc.control_dt, duration=ran,
                                          achievable=achievable(sc, plant_model, limits))
        except FloatingPointError:
            diverged = True
            metrics = {'T_f': T_f}
    metrics.update({'wall_time_s': wall, 'realtime_factor': sim_s / wall if wall and wall > 0 else None,
                    'variant': 'full', 'seed': sc.seed, 'tau_unactuated_peak': plan_doc.get('tau_unactuated_peak')})
    # summary.json as the batch command writes it (metrics.summary keys, variant, seed, details) + ROS facts
    doc = {k: metrics.get(k) for k in SUMMARY_KEYS}
    doc['scenario'] = sc.name
    by = info.get('interrupted_by')
    if by is not None:                       # who, which signal, and how far the run got of its duration
        by = dict(by, sim_time_s=sim_s, duration_s=float(sc.duration))
    doc.update(variant='full', seed=sc.seed, details=metrics, interrupted=bool(info.get('interrupted')),
               diverged=diverged, interrupted_by=by)
    doc['ros'] = {
        'mode': 'processes' if processes else 'in-process', 'lockstep': True,
        'real_time_factor_setting': real_time_factor, 'sim_time_s': sim_s,
        'odom_to_wrench_latency': info.get('latency'), 'cpu_s': info.get('cpu_s'),
        'lockstep_timeouts': info.get('lockstep_timeouts'), 'dropped_messages': info.get('dropped_messages'),
        'control_samples': match['control_samples'], 'unanswered_steps': match['unanswered_steps'],
        'plan': {k: plan_doc.get(k) for k in ('converged', 'cost', 'residual_norm', 'T_f', 'time_law',
                                               'solve_time_s')},
        'bag': str(out / 'bag') if record_bag else None,
        'bag_coverage': _bag_coverage(out / 'bag') if record_bag else None,
        'recorder_wait_s': info.get('recorder_wait_s'),
        'domain_id': domain.domain_id, 'domain': 'private' if domain.private else 'given',
    }
    # the figures, the series and the summary (the marker of a whole run, last) renamed into place together
    if figures and match['control_samples'] >= 2 and not diverged:
        from auv_msgs_py.history import NpzColumns
        # read from the file a piece at a time (figures.py: long curves drawn as their min/max envelope)
        doc['ros']['figures'] = _figures(sc, NpzColumns(series_path), metrics, limits, out, files)
    files.write('summary.json', json.dumps(jsonable(doc), indent=1) + '\n')
    return doc


def _bag_coverage(path: Path) -> dict:
    """What the closed bag covers: ``complete`` (from the run's first step, of a run that ended), the bag
    time span [s] (sim time: the recorder follows /clock) and, if not complete, why."""
    from auv_msgs_py.bag import BagError, bag_info
    try:
        info = bag_info(path)
    except BagError as exc:
        return {'complete': False, 'note': str(exc), 'start_s': None, 'end_s': None}
    return {'complete': info.complete, 'note': info.note, 'start_s': info.start_ns * 1e-9,
            'end_s': info.end_ns * 1e-9, 'messages': info.message_count}


def _figures(sc, series, metrics: dict, limits, out: Path, files=None) -> list[str]:
    """The figures of ``series`` (``NpzColumns`` of ``series.npz``); the plan drawn is the reference of the series
    up to the first sample past ``T_f`` (the figure samples it on ``[0, T_f]`` only: the same curve)."""
    from types import SimpleNamespace

    from auv_bringup.figures import save_figures
    from auv_planner.reference import SampledReference
    k_end = min(series.shape('t')[0], int(np.ceil(float(metrics['T_f']) / sc.control_dt)) + 2)
    t = series.rows('t', 0, k_end)
    plan = SampledReference(np.round(t * 1e9).astype(np.int64), series.rows('g_star', 0, k_end),
                            series.rows('V_star', 0, k_end), series.rows('V_star_dot', 0, k_end))
    result = SimpleNamespace(scenario=sc, variant='full (ROS)', series=series, metrics=metrics, trajectory=plan)
    return [str(p) for p in save_figures(result, out, limits=limits, files=files)]


def _kept(exc: BaseException) -> str:
    """The end of the one-line error of a failed run that had replaced an earlier one (put back)."""
    where = getattr(exc, 'partial_run', None)
    return f' (the previous run is back in place; this one is kept in {where})' if where else ''


def main_ros(argv=None) -> int:
    """``auv-mission`` without ``--batch``: the mission with the ROS 2 nodes.

    Exit status: 0 success; 2 bad input (one line on stderr naming it; also an ``--out`` that holds an
    earlier run, without ``--overwrite``: nothing is touched); 3 no plan; 1 the closed loop diverged, the
    mission could not run, or an output could not be written (a full disk: one line); 130 interrupted
    (after writing what ran).
    """
    from auv_bringup.metrics import SUMMARY_KEYS
    from auv_controller.core import ConfigError
    from auv_planner.planner import PlanInputError, PlanningError

    ap = ArgumentParser(prog='auv-mission', description='Run the closed-loop mission with the ROS 2 planner, '
                        'controller and simulator nodes (lockstep, sim time); --batch runs it without ROS.')
    ap.add_argument('--scenario', default='paper', help='scenario name or YAML file (default: paper)')
    ap.add_argument('--out', type=output_path, default='out/mission', help='output folder (default: out/mission)')
    ap.add_argument('--processes', action='store_true', help='one OS process per node over DDS')
    ap.add_argument('--json', action='store_true', help='print the summary as JSON on stdout')
    ap.add_argument('--no-bag', action='store_true', help='do not record the bag')
    ap.add_argument('--no-figures', action='store_true', help='do not draw the figures')
    ap.add_argument('--no-progress', action='store_true', help='no progress on stderr')
    ap.add_argument('--duration', type=float, help='override the scenario duration [s]')
    ap.add_argument('--seed', type=int, help='override the disturbance seed')
    ap.add_argument('--real-time-factor', type=float, default=0.0,
                    help='pace the sim (1 = real time; default 0 = as fast as possible)')
    ap.add_argument('--timeout', type=float, help='wall-clock limit [s]')
    ap.add_argument('--overwrite', action='store_true',
                    help='replace a run already in --out, whole, when this one completes (without it such a '
                         'folder is refused before anything is written)')
    ap.add_argument('--domain-id', type=int, help='run the nodes on this ROS domain (visible to ros2 / RViz '
                    'there); default: a private domain of this run, localhost only')
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    if args.duration is not None and not (np.isfinite(args.duration) and args.duration > 0):
        print(f'auv-mission: error: --duration must be a positive number of seconds, got {args.duration}',
              file=sys.stderr)
        return 2
    if args.seed is not None and args.seed < 0:
        print(f'auv-mission: error: --seed must be >= 0, got {args.seed}', file=sys.stderr)
        return 2
    from auv_sim.node import MIN_REAL_TIME_FACTOR
    if not (np.isfinite(args.real_time_factor) and (args.real_time_factor == 0
                                                    or MIN_REAL_TIME_FACTOR <= args.real_time_factor <= 1000)):
        print(f'auv-mission: error: --real-time-factor must be 0 (as fast as possible) or in '
              f'[{MIN_REAL_TIME_FACTOR:g}, 1000], got {args.real_time_factor}', file=sys.stderr)
        return 2
    if args.timeout is not None and not (np.isfinite(args.timeout) and args.timeout > 0):
        print(f'auv-mission: error: --timeout must be > 0, got {args.timeout}', file=sys.stderr)
        return 2
    from auv_msgs_py.domain import MAX_DOMAIN_ID
    if args.domain_id is not None and not 0 <= args.domain_id <= MAX_DOMAIN_ID:
        print(f'auv-mission: error: --domain-id must be in [0, {MAX_DOMAIN_ID}], got {args.domain_id}',
              file=sys.stderr)
        return 2
    try:
        summary = run_mission(args.scenario, args.out, processes=args.processes, record_bag=not args.no_bag,
                              progress=not args.no_progress, duration=args.duration, seed=args.seed,
                              real_time_factor=args.real_time_factor, timeout_s=args.timeout,
                              figures=not args.no_figures, overwrite=args.overwrite, domain_id=args.domain_id)
    except PlanningError as exc:
        print(f'auv-mission: planning failed: {exc}'.splitlines()[0] + _kept(exc), file=sys.stderr)
        return 3
    except (ConfigError, PlanInputError, ValueError) as exc:
        print(f'auv-mission: error: {str(exc).splitlines()[0]}{_kept(exc)}', file=sys.stderr)
        return 2
    except MissionError as exc:
        print(f'auv-mission: {str(exc).splitlines()[0]}{_kept(exc)}', file=sys.stderr)
        return 1
    except OSError as exc:
        from auv_msgs_py.atomic import write_error_line
        print(f'auv-mission: {write_error_line(exc)}{_kept(exc)}', file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        print(f'auv-mission: interrupted{_kept(exc)}', file=sys.stderr)
        return 130
    if args.json:
        print(json.dumps(jsonable(dict({k: summary.get(k) for k in SUMMARY_KEYS}, ros=summary['ros']))))
    else:
        m = summary

        def f(key, nd=3):
            v = m.get(key)
            return 'n/a' if v is None else f'{v:.{nd}f}'
        print(f'{m["scenario"]} (ROS 2, {m["ros"]["mode"]}, seed {m["seed"]}): T_f = {f("T_f", 2)} s; '
              f'max position error {f("max_position_error_m")} m (5 s..T_f), final {f("final_position_error_m")} m; '
              f'{m["ros"]["sim_time_s"]:.1f} s simulated at {f("realtime_factor", 1)}x real time; wrote {args.out}')
    if summary.get('diverged'):
        print('auv-mission: the closed loop diverged (non-finite state)', file=sys.stderr)
        return 1
    if summary.get('interrupted'):
        by = summary.get('interrupted_by') or {}
        print(f'auv-mission: interrupted by {by.get("node", "?")} ({by.get("signal", "?")}) at '
              f'{by.get("sim_time_s") or 0:.1f} s of the run\'s {by.get("duration_s") or 0:g} s: the summary covers '
              'the part that ran ("interrupted": true)', file=sys.stderr)
        return 130
    return 0


if __name__ == '__main__':
    raise SystemExit(main_ros())
