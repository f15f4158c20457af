"""Record topics into a rosbag2 bag: ``recorder_node`` and an in-process API.

* :class:`BagSubscriber` subscribes (``raw=True``: the CDR bytes as published, no decode and
  re-encode) to a list of topics on an existing node and writes every message into a
  :class:`auv_msgs_py.bag_write.BagRecorder` with the node's clock at reception (the sim time when the
  node has ``use_sim_time``; messages that arrive while that clock still reads 0 are written
  at its first non-zero time).  Contract topics (``auv_msgs_py.topics``) are subscribed with the
  contract's type and QoS and their offered QoS goes into the bag;
  any other topic is discovered from the graph and subscribed with a QoS adapted to its
  publishers (reliable / transient local only if every publisher is), as ``ros2 bag record``
  does.
* :func:`attach_recorder` is the one-call form for a process that already spins nodes (the
  main mission job): give it a node or an executor.
* :class:`RecorderNode` (console script ``recorder_node``, ``ros2 run auv_msgs_py recorder_node``)
  takes its topic list, output folder, storage and flush period as parameters
  (``config/recorder_node.yaml``) and closes the bag cleanly on Ctrl-C / SIGTERM.

The bag is flushed every ``flush_period`` wall seconds (a steady-clock timer, so it happens
even while the sim time stands still), so a SIGKILL loses at most that much data.  When the storage
fails (a full disk), recording stops with one error line, :attr:`BagSubscriber.error` says why, the
bag is left unfinished (never labelled complete; readable up to its last flush with ``--recover``),
and ``recorder_node`` exits with status 1.
"""

from __future__ import annotations

# First: a Ctrl-C or SIGTERM while the imports below load (a second or more) stops the node cleanly.
from auv_msgs_py.stop_signals import catch_early  # isort: skip

catch_early(__name__, 'recorder_node')

import sys
import threading
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile

from auv_msgs_py import topics as contract
from auv_msgs_py.bag_types import STORAGES, BagError, message_class, normalize_type
from auv_msgs_py.bag_write import BagRecorder
from auv_msgs_py.inputs import excerpt
from auv_msgs_py.params import ParameterError, ParamSpec, declare_parameters, load_defaults
from auv_msgs_py.paths import config_file

__all__ = ['BagSubscriber', 'RecorderNode', 'attach_recorder', 'contract_topics', 'ALL', 'PARAMS', 'main']

NODE_NAME = 'recorder_node'
ALL = 'all'  # in a topic list: every contract topic (and /clock)
_EARLY_MAX = 10_000  # messages held while the clock reads 0 (sim time not started yet)
_SUB_DEPTH = 100  # the recorder's own queue per topic


def contract_topics() -> dict[str, Any]:
    """The contract's topics by name (``auv_msgs_py.topics.TOPICS``: ``.name``, ``.type``, ``.qos``)."""
    return {t.name: t for t in contract.TOPICS.values()}


def _expand(names: Sequence[str]) -> list[str]:
    out: list[str] = []
    for name in names:
        items = list(contract_topics()) if name == ALL else [name]
        for item in items:
            if item not in out:
                out.append(item)
    return out


def _adapted_qos(infos):
    """A QoS that receives from every publisher in ``infos`` (TopicEndpointInfo list)."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    transient = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(depth=max([10] + [int(i.qos_profile.depth) for i in infos]),
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE)


class BagSubscriber:
    """Record ``topic_names`` seen by ``node`` into ``recorder``.

    Parameters
    ----------
    node : an rclpy ``Node`` that is (or will be) spun; its clock stamps the messages.
    recorder : an open :class:`BagRecorder`; closed by :meth:`close`.
    topic_names : names (relative ones resolve in the node's namespace; ``'all'`` = every
        contract topic); a ``'name=pkg/msg/Type'`` (or ``name:pkg/msg/Type``) entry gives the type
        of a topic outside the contract (else it is discovered from its publishers).
    flush_period_s : wall seconds between flushes.
    owns_node : remove ``node`` from ``executor`` and destroy it in :meth:`close` (set by
        :func:`attach_recorder`).

    Call :meth:`close` while the executor is not spinning (after the mission loop), or from
    the executor's own thread.
    """

    def __init__(self, node, recorder: BagRecorder, topic_names: Sequence[str] = (ALL,), *,
                 flush_period_s: float = 1.0, owns_node: bool = False, executor=None,
                 discovery_period_s: float = 0.5):
        from rclpy.clock import Clock, ClockType

        self.node = node
        self.recorder = recorder
        self._owns_node = owns_node
        self._executor = executor
        self._lock = threading.Lock()
        self._subs: dict[str, Any] = {}
        self._pending: dict[str, str | None] = {}  # resolved name -> explicit type or None
        self._closed = False
        self._early: list[tuple[str, bytes]] = []
        known = {node.resolve_topic_name(n): t for n, t in contract_topics().items()}
        if not topic_names:
            raise BagError('topics: the list of topics to record is empty')
        for entry in _expand(topic_names):
            sep = '=' if '=' in entry else ':'
            name, _, explicit = entry.partition(sep)
            if not name:
                raise BagError(f'topics: {excerpt(entry)} has no topic name')
            try:
                resolved = node.resolve_topic_name(name)
            except Exception as exc:  # noqa: BLE001 - rclpy raises InvalidTopicNameException & co.
                raise BagError(f'topics: {excerpt(name)} is not a valid topic name ({exc})'.splitlines()[0]) from None
            if explicit:
                message_class(normalize_type(explicit))  # fail now on an unknown type
            if resolved in known and not explicit:
                spec = known[resolved]
                self._subscribe(resolved, spec.type, spec.qos)
            else:
                self._pending[resolved] = explicit or None
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._flush_timer = node.create_timer(flush_period_s, self._flush, clock=steady)
        self._discover_timer = None
        if self._pending:
            self._discover()
            self._discover_timer = node.create_timer(discovery_period_s, self._discover, clock=steady)

    error: str | None = None     # why recording stopped (the storage failed: a full disk), else None

    def _fail(self, exc: BaseException) -> None:
        # A callback must not raise (the executor would print a traceback and stop spinning): recording
        # stops, the reason is logged once and kept in ``error`` for the owner to report.
        if self.error is None:
            self.error = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            self.node.get_logger().error(f'recording stopped: {self.error}')

    def _flush(self) -> None:
        if self._closed or self.error is not None:
            return
        try:
            self.recorder.flush()
        except BagError as exc:
            self._fail(exc)

    @property
    def topics(self) -> list[str]:
        """Resolved names of the topics subscribed so far."""
        return list(self._subs)

    def unmatched(self, expected: dict[str, int]) -> dict[str, int]:
        """Topics (resolved names) whose subscription has matched fewer publishers than ``expected`` says
        (name -> publishers still missing); a topic not subscribed yet counts as none matched."""
        out = {}
        for name, want in expected.items():
            sub = self._subs.get(name)
            have = sub.get_publisher_count() if sub is not None else 0
            if have < want:
                out[name] = want - have
        return out

    @property
    def pending(self) -> list[str]:
        """Topics asked for whose type is not known yet (no publisher seen)."""
        return list(self._pending)

    def _subscribe(self, resolved: str, msg_type, qos) -> None:
        self.recorder.add_topic(resolved, msg_type, qos)
        clock = self.node.get_clock()
        write = self.recorder.write

        def on_message(data: bytes, _topic=resolved) -> None:
            if self._closed or self.error is not None:
                return
            t_ns = clock.now().nanoseconds
            try:
                if t_ns == 0 or self._early:
                    self._hold(_topic, data, t_ns)
                else:
                    write(_topic, data, t_ns)
            except BagError as exc:
                self._fail(exc)

        # The bag keeps the offered (contract) QoS; the subscription itself keeps a deeper queue
        # (depth is not part of QoS matching) so a busy executor does not lose best-effort samples.
        sub_qos = QoSProfile(history=qos.history, depth=qos.depth, reliability=qos.reliability,
                             durability=qos.durability)
        if qos.durability != DurabilityPolicy.TRANSIENT_LOCAL and qos.history == HistoryPolicy.KEEP_LAST:
            sub_qos.depth = max(qos.depth, _SUB_DEPTH)
        self._subs[resolved] = self.node.create_subscription(msg_type, resolved, on_message, sub_qos, raw=True)

    def _hold(self, topic: str, data: bytes, t_ns: int) -> None:
        # On sim time the clock reads 0 until the first /clock arrives (a plan, the first /clock
        # itself): keep those messages and write them, in order, at the first real time, so the
        # bag does not start with a jump from 0.
        with self._lock:
            if t_ns == 0 and len(self._early) < _EARLY_MAX:
                self._early.append((topic, data))
                return
            early, self._early = self._early, []
        for topic_, data_ in early:
            self.recorder.write(topic_, data_, t_ns)
        self.recorder.write(topic, data, t_ns)

    def _discover(self) -> None:
        with self._lock:
            for resolved, explicit in list(self._pending.items()):
                infos = self.node.get_publishers_info_by_topic(resolved)
                types = sorted({i.topic_type for i in infos})
                if explicit is None and not types:
                    continue  # no publisher yet
                if explicit is None and len(types) > 1:
                    self.node.get_logger().warning(f'not recording {resolved}: publishers disagree on its '
                                                   f'type ({", ".join(types)})', throttle_duration_sec=10.0)
                    continue
                msgtype = normalize_type(explicit or types[0])
                if explicit is not None and not infos:
                    from rclpy.qos import QoSProfile
                    qos = QoSProfile(depth=10)
                else:
                    qos = _adapted_qos(infos)
                self._subscribe(resolved, message_class(msgtype), qos)
                del self._pending[resolved]
            if not self._pending and self._discover_timer is not None:
                self._discover_timer.cancel()

    def close(self) -> None:
        """Stop recording and close the bag (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for timer in (self._flush_timer, self._discover_timer):
            if timer is not None:
                timer.cancel()
                self.node.destroy_timer(timer)
        for sub in self._subs.values():
            self.node.destroy_subscription(sub)
        with self._lock:
            early, self._early = self._early, []
        try:
            for topic, data in early:  # the clock never started: keep them at time 0
                self.recorder.write(topic, data, 0)
        except BagError as exc:
            self._fail(exc)
        self.recorder.close()          # raises BagError if the storage failed (the bag stays unfinished)
        if self._owns_node:
            if self._executor is not None:
                self._executor.remove_node(self.node)
            self.node.destroy_node()


def attach_recorder(node_or_executor, out_dir: str | Path, topics: Sequence[str] | None = None, *,
                    storage: str = 'mcap', flush_period_s: float = 1.0, node_name: str = 'bag_recorder',
                    use_sim_time: bool | None = None, custom_data: dict[str, str] | None = None,
                    node_kwargs: dict | None = None) -> BagSubscriber:
    """Start recording ``topics`` (default: every contract topic and ``/clock``) into bag ``out_dir``.

    ``node_or_executor``: an rclpy ``Node`` (its subscriptions and clock are used; spin it as
    usual) or an ``Executor`` (a node ``node_name`` is created in the executor's context and
    added to it; ``use_sim_time`` sets its clock, ``node_kwargs`` go to its ``Node``, e.g.
    ``namespace``).  ``custom_data`` (strings) goes into the bag's
    ``metadata.yaml``, e.g. ``{'scenario': 'paper', 'params/controller_node': <params-file text>}``
    (``auv-bag plot`` and ``replay-controller`` use ``params/<node>`` entries).  Returns the
    :class:`BagSubscriber`; call its ``close()`` before shutting rclpy down to finish the bag.
    """
    from rclpy.executors import Executor
    from rclpy.parameter import Parameter

    # rclpy.experimental.EventsExecutor is no rclpy.executors.Executor subclass: duck-type it.
    is_executor = isinstance(node_or_executor, Executor) or (
        not isinstance(node_or_executor, Node) and all(hasattr(node_or_executor, a)
                                                       for a in ('add_node', 'remove_node', 'context')))
    if not (is_executor or isinstance(node_or_executor, Node)):
        raise BagError(f'attach_recorder: expected an rclpy Node or Executor, got {excerpt(node_or_executor)}')
    recorder = BagRecorder(out_dir, storage, flush_period_s=flush_period_s)
    node = None
    try:
        for key, value in (custom_data or {}).items():
            recorder.set_custom_data(key, value)
        if is_executor:
            overrides = [] if use_sim_time is None else [Parameter('use_sim_time', value=bool(use_sim_time))]
            node = Node(node_name, context=node_or_executor.context, parameter_overrides=overrides,
                        **(node_kwargs or {}))
            node_or_executor.add_node(node)
            return BagSubscriber(node, recorder, list(topics) if topics is not None else [ALL],
                                 flush_period_s=flush_period_s, owns_node=True, executor=node_or_executor)
        return BagSubscriber(node_or_executor, recorder, list(topics) if topics is not None else [ALL],
                             flush_period_s=flush_period_s)
    except BaseException:
        recorder.close()
        _remove_empty_bag(Path(out_dir))
        if node is not None:
            node_or_executor.remove_node(node)
            node.destroy_node()
        raise


PARAMS = [
    ParamSpec('topics', 'string_array', "topics to record; 'all' = every contract topic and /clock; "
              "'name=pkg/msg/Type' for a topic outside the contract (else its type is discovered)",
              read_only=True),
    ParamSpec('output', 'string', "bag folder to create ('' = ./bag_<UTC date>_<time>)", read_only=True),
    ParamSpec('storage', 'string', 'rosbag2 storage plugin', choices=STORAGES, read_only=True),
    ParamSpec('flush_period', 'double', 'wall seconds between flushes (data at risk on SIGKILL)',
              low=0.01, high=3600.0, read_only=True),
]


def _remove_empty_bag(path: Path) -> None:
    """Remove a bag this module has just created and never written to (a start that failed)."""
    import shutil

    from auv_msgs_py.bag import bag_info
    try:
        if bag_info(path).message_count == 0:
            shutil.rmtree(path)
    except (BagError, OSError):
        pass


class RecorderNode(Node):
    """``recorder_node``: records the ``topics`` parameter's topics into bag ``output``."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        defaults = load_defaults(config_file('auv_msgs_py', 'recorder_node.yaml'), NODE_NAME)
        self.params = declare_parameters(self, PARAMS, defaults)
        out = self.params['output'] or datetime.now(UTC).strftime('bag_%Y%m%d_%H%M%S')
        self.bag_path = Path(out)
        recorder = BagRecorder(self.bag_path, self.params['storage'], flush_period_s=self.params['flush_period'])
        try:
            self.session = BagSubscriber(self, recorder, self.params['topics'],
                                         flush_period_s=self.params['flush_period'])
        except BaseException:
            recorder.close()
            _remove_empty_bag(self.bag_path)
            raise
        self.get_logger().info(f'recording {", ".join(self.session.topics + self.session.pending)} '
                               f'into {self.bag_path} ({self.params["storage"]})')

    def close(self) -> None:
        """Finish the bag (idempotent: the bag is closed exactly once)."""
        session = getattr(self, 'session', None)
        if session is not None:
            session.close()

    def exit_status(self) -> int | None:
        """For :func:`auv_msgs_py.nodes.run_node`: 1 once the storage failed (recording stopped), else None."""
        if self.session.error is None:
            return None
        print(f'{NODE_NAME}: {self.session.error}', file=sys.stderr)
        return 1

    def stopping(self, reason: str, executor) -> None:
        """Stopped by a signal: take what already arrived (e.g. the last messages of a run that just ended,
        before ``ros2 launch`` stops every node) before the bag is closed."""
        from auv_msgs_py.nodes import drain
        drain(executor, DRAIN_S)

    def destroy_node(self):
        try:
            self.close()
        finally:
            super().destroy_node()


DRAIN_S = 0.3   # wall s the recorder spins on after a stop signal, to write what is already queued


def main(args=None) -> int:
    """Console script ``recorder_node [--ros-args -p topics:="[odom, controller/wrench]" -p output:=DIR]``.

    Signals as for every node (``auv_msgs_py.nodes.run_node``): any number of SIGINT / SIGTERM stop it
    between callbacks, and the bag is closed once, outside the signal handler (summary, footer, final
    ``metadata.yaml``).  Exit 0; 2 for a bad parameter; 1 when the storage failed (the bag stays unfinished).
    """
    from auv_msgs_py.nodes import run_node
    return run_node(RecorderNode, NODE_NAME, args, errors=(ParameterError, BagError))


if __name__ == '__main__':
    raise SystemExit(main())
