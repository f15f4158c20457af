"""What both mission runners share (``mission_in_process``, ``mission_processes``): the error of a run that
could not go on, the progress on stderr, Ctrl-C and the other stop signals, the heap frozen before the loop,
the log of what a waiting runner waits for, the guard of the run's ``/clock``, the latency statistics.
"""

from __future__ import annotations

import signal
import sys
import time

import numpy as np

from auv_bringup.graph import clock_start
from auv_msgs_py.cli_support import STOP_SIGNALS, on_stop_signal

__all__ = ['MissionError', 'Progress', 'Interrupt', 'freeze_heap', 'latency_stats', 'WAIT_LOG_S', 'say', 'StallLog',
           'RunClock']


class MissionError(RuntimeError):
    """The mission could not run (a node failed to start, a process died, a timeout)."""


class Progress:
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


def latency_stats(latencies) -> dict:
    lat = np.asarray(latencies, dtype=float)
    if lat.size == 0:
        return {'samples': 0, 'median_ms': None, 'p99_ms': None, 'max_ms': None}
    return {'samples': int(lat.size), 'median_ms': float(np.median(lat) * 1e3),
            'p99_ms': float(np.percentile(lat, 99) * 1e3), 'max_ms': float(lat.max() * 1e3)}


class Interrupt:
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


def freeze_heap() -> None:
    """Move everything built so far (modules, models, the plan) out of the cyclic GC's reach: a full
    collection of that heap in the middle of a step costs milliseconds of odometry->wrench latency."""
    import gc
    gc.collect()
    gc.freeze()


WAIT_LOG_S = 3.0          # wall s: the runner says what it waits for at most this often (tests make it short)


def say(text: str) -> None:
    sys.stderr.write(f'mission: {text}\n')
    sys.stderr.flush()


class StallLog:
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
            say(f'waiting {now - self._last_progress:.0f} s for {waiting_for()}')


class RunClock:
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
