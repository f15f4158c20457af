"""Plumbing shared by every node of the suite: start-up, executors and the console-script body.

Each node is a thin adapter (ARCHITECTURE.md); what they all do the same way lives here once:

* :class:`ConfiguredNode` declares the node's parameters from its ``config/<node>.yaml`` defaults
  (:mod:`auv_msgs_py.params`) and removes a node that fails to start from its context.
* :func:`make_executor` builds rclpy's ``EventsExecutor`` (TOOLCHAIN.md: 2-3x the throughput of the
  single-threaded one), polled with ``spin_once``.
* :func:`run_node` is the body of the ``sim_node`` / ``planner_node`` / ``controller_node`` scripts.
"""

from __future__ import annotations

import gc
import io
import math
import os
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter

from auv_msgs_py.params import ParameterError, ParamSpec, declare_parameters, load_defaults
from auv_msgs_py.paths import config_file

__all__ = ['ConfiguredNode', 'HistoryNode', 'HISTORY_CHUNK_ROWS', 'apply_sim_time_default', 'make_executor',
           'run_node', 'PARENT_PID_ENV']

#: Rows per in-memory chunk of a node's history (a chunk of sim steps is about 340 kB).
HISTORY_CHUNK_ROWS = 1024


def apply_sim_time_default(node: Node, defaults: dict) -> None:
    """Give ``use_sim_time`` the config default unless the caller or the command line set it."""
    overrides = getattr(node, '_parameter_overrides', {})
    if 'use_sim_time' in defaults and 'use_sim_time' not in overrides:
        node.set_parameters([Parameter('use_sim_time', value=bool(defaults['use_sim_time']))])


class ConfiguredNode(Node):
    """A node whose ``_setup()`` runs after ``Node.__init__``; ``kwargs`` go to :class:`rclpy.node.Node`.

    A node that cannot start (e.g. :class:`~auv_msgs_py.params.ParameterError`) is destroyed before
    the error propagates, so it does not linger in the context (a test that goes on, an embedded run).
    """

    def __init__(self, node_name: str, **kwargs):
        super().__init__(node_name, **kwargs)
        try:
            self._setup()
        except BaseException:
            Node.destroy_node(self)
            raise

    def _setup(self) -> None:
        raise NotImplementedError

    def declare_from_config(self, package: str, node_name: str, specs: Sequence[ParamSpec],
                            on_change: Callable[[dict], None] | None = None) -> dict:
        """Declare ``specs`` with the defaults of ``<package>/config/<node_name>.yaml``; return the values."""
        defaults = load_defaults(config_file(package, f'{node_name}.yaml'), node_name)
        apply_sim_time_default(self, defaults)
        return declare_parameters(self, specs, defaults, on_change=on_change)


class HistoryNode(ConfiguredNode):
    """A :class:`ConfiguredNode` that keeps its run history in bounded memory and can write it as ``.npz``
    (the sim and the controller).

    Subclasses declare ``keep_history``, ``history_length`` and ``log_file`` parameters, build their
    tables with :meth:`make_history` and provide :meth:`_log_content`.  With ``log_file`` set, the
    history streams to disk in chunks (``<log_file>.parts/``, removed when the node is destroyed) and
    the whole run is written; without it, the last ``history_length`` seconds stay in memory
    (:class:`auv_msgs_py.history.History`).  The log is written atomically (``auv_msgs_py.atomic``: a
    temporary file, fsync, then a rename) and, if ``log_file`` is set, once more when the node is destroyed
    unless it was already written.
    """

    _log_written = False

    def make_history(self, columns: dict, rows_per_second: float):
        """A :class:`~auv_msgs_py.history.History` of ``columns`` for this node's parameters."""
        from auv_msgs_py.history import History

        histories = self.__dict__.setdefault('_histories', [])
        if self.p['log_file']:
            spill = Path(self.p['log_file'] + '.parts') / str(len(histories))
            hist = History(columns, chunk_rows=HISTORY_CHUNK_ROWS, spill_dir=spill)
        else:
            rows = max(int(math.ceil(self.p['history_length'] * rows_per_second)), 1)
            hist = History(columns, chunk_rows=min(HISTORY_CHUNK_ROWS, rows), max_rows=rows)
        histories.append(hist)
        return hist

    def _log_content(self) -> tuple[dict, dict]:
        """``(histories, extra)`` for :func:`auv_msgs_py.history.write_npz_streamed`."""
        raise NotImplementedError

    def write_log(self, path=None):
        """Write :meth:`_log_content` as ``.npz`` to ``path`` (default: the ``log_file`` parameter)."""
        from auv_msgs_py.history import write_npz_streamed

        path = path or self.p['log_file']
        if not path:
            return None
        from auv_msgs_py.atomic import atomic_path
        path = Path(path)
        histories, extra = self._log_content()
        with atomic_path(path) as tmp:
            write_npz_streamed(tmp, histories, extra)
        self._log_written = True
        return path

    def destroy_node(self):
        if self.p.get('log_file') and not self._log_written:
            try:
                self.write_log()
            except OSError as exc:
                self.get_logger().error(f'cannot write {self.p["log_file"]}: {exc}')
        for hist in self.__dict__.get('_histories', []):
            hist.discard()
        if self.p.get('log_file'):
            try:
                Path(self.p['log_file'] + '.parts').rmdir()
            except OSError:
                pass
        return super().destroy_node()


def make_executor(context=None):
    """rclpy's ``EventsExecutor``, to be polled with ``spin_once`` (its ``spin()`` ignores SIGINT).

    Its constructor calls ``faulthandler.enable()``, which needs a stderr with a file descriptor:
    under a replaced ``sys.stderr`` (pytest's capture, an IDE, a notebook) the process's own is used.
    """
    from rclpy.experimental import EventsExecutor
    try:
        return EventsExecutor(context=context)
    except io.UnsupportedOperation:
        saved, sys.stderr = sys.stderr, sys.__stderr__
        try:
            return EventsExecutor(context=context)
        finally:
            sys.stderr = saved


# Set by a runner that starts nodes as its children (auv-mission --processes): the pid they must die with.
PARENT_PID_ENV = 'AUV_SE3_PARENT_PID'


def _die_with_parent(stop: list) -> int | None:
    """With ``$AUV_SE3_PARENT_PID`` set: ask the kernel for SIGUSR1 when the parent dies (Linux
    ``prctl(PR_SET_PDEATHSIG)``; a signal of its own, since the dying parent may still be ``getppid()`` when it
    arrives; the spin loop also polls ``getppid()``, which covers other systems), so a runner killed with
    SIGKILL leaves no node behind; each node then stops as on Ctrl-C (writes its log)."""
    raw = os.environ.get(PARENT_PID_ENV, '')
    if not raw.isdigit():
        return None
    parent = int(raw)
    signal.signal(signal.SIGUSR1, lambda signum, frame: stop.append('parent'))
    if sys.platform.startswith('linux'):
        try:
            import ctypes
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGUSR1), 0, 0, 0)        # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:                # the parent died before the signal was armed
        stop.append('parent')
    return parent


def run_node(factory, name: str, args=None) -> int:
    """Console-script body shared by the nodes: build ``factory()`` and spin it until Ctrl-C, SIGTERM or SIGHUP.

    rclpy's own signal handlers are off: a first signal sets a flag that the ``spin_once`` loop polls
    (an ``EventsExecutor`` spin would ignore it, TOOLCHAIN.md), so the node stops between callbacks,
    writes its log and exits 0 with no traceback.  A parameter rejected at start, or ROS arguments
    that rclpy refuses (a malformed or missing ``--params-file``): one line on stderr, exit 2.  Started by
    a runner that sets :data:`PARENT_PID_ENV`, the node also stops (cleanly, log written) when that
    process dies, even by SIGKILL.
    """
    from rclpy.signals import SignalHandlerOptions

    from auv_msgs_py.cli_support import STOP_SIGNALS, on_stop_signal

    def _stop(signum, frame):
        on_stop_signal(signum)
        stop.append(signum)

    stop = []
    previous = {sig: signal.signal(sig, _stop) for sig in STOP_SIGNALS}    # Ctrl-C, SIGTERM, SIGHUP alike
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - rclpy raises RCLError on bad --ros-args (e.g. a malformed --params-file)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        print(f'{name}: bad ROS arguments ({str(exc).splitlines()[0]})', file=sys.stderr)
        return 2
    node = None
    code = 0
    parent = _die_with_parent(stop)
    try:
        node = factory()
        gc.collect()
        gc.freeze()                      # the start-up heap out of the cyclic GC's reach (latency)
        executor = make_executor()
        executor.add_node(node)
        while rclpy.ok() and not stop:
            executor.spin_once(timeout_sec=0.1)
            if parent is not None and os.getppid() != parent:
                stop.append('parent')
        if 'parent' in stop:
            node.get_logger().warning(f'the process that started this node ({parent}) is gone: stopping')
    except ParameterError as exc:
        print(f'{name}: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:
        # a write that failed in a callback (a full disk under the history spill): one line and exit 1, not a
        # traceback; what the node holds is still written on the way out if it can be
        from auv_msgs_py.atomic import write_error_line
        print(f'{name}: {write_error_line(exc)}; stopping', file=sys.stderr)
        code = 1
    except KeyboardInterrupt:
        pass
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if parent is not None:
            signal.signal(signal.SIGUSR1, signal.SIG_IGN)      # stopping anyway: a late one must not kill us
    return code
