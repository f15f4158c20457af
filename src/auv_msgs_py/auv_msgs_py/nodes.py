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
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter

from auv_msgs_py.params import ParameterError, ParamSpec, declare_parameters, load_defaults
from auv_msgs_py.paths import config_file

__all__ = ['ConfiguredNode', 'HistoryNode', 'HISTORY_CHUNK_ROWS', 'apply_sim_time_default', 'make_executor',
           'run_node', 'PARENT_PID_ENV', 'STOP_LINE', 'STOP_REASONS', 'stop_reason_of', 'drain']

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

    @property
    def log_written(self) -> bool:
        """Whether :meth:`write_log` wrote the log (at the end of the run, or when asked)."""
        return self._log_written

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


def drain(executor, seconds: float) -> None:
    """Spin ``executor`` for ``seconds`` more wall seconds: what is already queued gets its callbacks."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)


#: The last line a node run by :func:`run_node` prints on stderr when a signal (or its parent's death) stopped
#: it: ``<node>: stopped by <SIGINT|SIGTERM|SIGHUP|parent>``; :func:`stop_reason_of` reads it back (a runner's
#: log).
STOP_LINE = '{name}: stopped by {reason}'
STOP_REASONS = ('SIGINT', 'SIGTERM', 'SIGHUP', 'parent')


def stop_reason_of(text: str, name: str) -> str | None:
    """The reason of the :data:`STOP_LINE` of node ``name`` in ``text`` (its output), or None."""
    prefix = f'{name}: stopped by '
    for line in reversed(text.splitlines()):
        if line.startswith(prefix) and line[len(prefix):].strip() in STOP_REASONS:
            return line[len(prefix):].strip()
    return None


def run_node(factory, name: str, args=None, *, errors: tuple = (ParameterError,)) -> int:
    """Console-script body shared by the nodes: build ``factory()`` and spin it until Ctrl-C, SIGTERM, SIGHUP
    or the node's own end.

    Signals never raise inside rclpy: rclpy's own handlers are off, and SIGINT, SIGTERM and SIGHUP
    (:data:`auv_msgs_py.cli_support.STOP_SIGNALS`, any number of them, e.g. a terminal's Ctrl-C to the
    process group plus the one ``ros2 launch`` forwards; after SIGHUP a closed terminal's stdout/stderr go to
    /dev/null, ``cli_support.on_stop_signal``) only set a
    flag that the ``spin_once`` loop polls (an ``EventsExecutor`` spin would ignore it, TOOLCHAIN.md).  The
    handlers stay through the teardown and the signals are ignored after it, so a late signal is harmless too
    (a default handler there raised ``KeyboardInterrupt`` inside rclpy's C++ teardown, ``Fatal Python error:
    Aborted``, or killed the process while the interpreter finalised).
    The node then stops between callbacks: its ``stopping(reason)`` (if any) is called, then it is destroyed
    (writes its log), the executor is shut down and rclpy too, all outside the signal handler; the last line
    on stderr is :data:`STOP_LINE`, and the exit status is 0.

    A node may end by itself: its ``exit_status()`` (if any) returns None to go on, else the exit status.
    An error of ``errors`` at start (a rejected parameter) or while destroying the node (the recorder's bag
    that cannot be closed): one line on stderr, exit 2 (at start) or 1.  ROS arguments that rclpy refuses (a
    malformed or missing ``--params-file``): one line, exit 2.  A write that fails in a callback (a full disk):
    one line and exit 1.  Started by a runner that sets :data:`PARENT_PID_ENV`, the node also stops (cleanly,
    log written) when that process dies, even by SIGKILL.
    """
    from rclpy.signals import SignalHandlerOptions

    from auv_msgs_py import stop_signals

    stop_signals.install()              # already done by the node module's catch_early when run as a program
    stop = stop_signals.received        # Ctrl-C, SIGTERM, SIGHUP alike (cli_support.STOP_SIGNALS)
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - rclpy raises RCLError on bad --ros-args (e.g. a malformed --params-file)
        print(f'{name}: bad ROS arguments ({str(exc).splitlines()[0]})', file=sys.stderr)
        return 2
    node = executor = None
    code = 0
    parent = _die_with_parent(stop)
    try:
        if not stop:                     # (a Ctrl-C while the node's modules were loading: do not start it)
            node = factory()
            gc.collect()
            gc.freeze()                  # the start-up heap out of the cyclic GC's reach (latency)
            executor = make_executor()
            executor.add_node(node)
        exit_status = getattr(node, 'exit_status', None)
        while rclpy.ok() and not stop:
            executor.spin_once(timeout_sec=0.1)
            if parent is not None and os.getppid() != parent:
                stop.append('parent')
            status = exit_status() if exit_status is not None else None
            if status is not None:
                code = status
                break
        if stop and node is not None:
            if stop[0] == 'parent':
                node.get_logger().warning(f'the process that started this node ({parent}) is gone: stopping')
            stopping = getattr(node, 'stopping', None)
            if stopping is not None:
                stopping(stop[0], executor)
    except errors as exc:
        print(f'{name}: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:
        # a write that failed in a callback (a full disk under the history spill): one line and exit 1, not a
        # traceback; what the node holds is still written on the way out if it can be
        from auv_msgs_py.atomic import write_error_line
        print(f'{name}: {write_error_line(exc)}; stopping', file=sys.stderr)
        code = 1
    except KeyboardInterrupt:            # not from our handlers; a caller's own
        stop.append('SIGINT')
    finally:
        if node is not None:
            try:
                node.destroy_node()
            except errors as exc:
                print(f'{name}: {exc}', file=sys.stderr)
                code = code or 1
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown()
        # Stopping anyway: from here a late signal must not kill the process.  Ignored, not our handler: the
        # interpreter's finalisation resets a Python handler to the default (a SIGINT then kills it, exit -2).
        for sig in stop_signals.STOP_SIGNALS + ((signal.SIGUSR1,) if parent is not None else ()):
            signal.signal(sig, signal.SIG_IGN)
    if stop:
        print(STOP_LINE.format(name=name, reason=stop[0]), file=sys.stderr, flush=True)
    return code
