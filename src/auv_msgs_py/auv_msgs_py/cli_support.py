"""What every command-line tool of the suite does the same way.

* :func:`cli_main` wraps a ``main(argv) -> int``: when the reader of standard output goes away
  (``auv-mission --json | head``) the command ends quietly with status 1 instead of a
  ``BrokenPipeError`` traceback, as the Python documentation recommends for pipelines.
* :class:`ArgumentParser` is argparse's with a one-line error: a bad flag is
  ``<prog>: error: <message>`` on stderr and exit status 2 (the suite's "bad input"), without the
  usage block argparse prints by default.
* :func:`output_path` is the ``type=`` of every output flag (``--out``, ``--metrics``): an empty path is
  bad input (``auv-mission --out ""`` wrote the run into the current folder, ``auv-plan --out ""`` nothing).
* :data:`STOP_SIGNALS` are the signals every long-running process of the suite (the mission, its nodes,
  a campaign, ``auv-bag play``) takes as "stop now, keep what ran": Ctrl-C, SIGTERM (a service manager,
  ``timeout``) and SIGHUP (the terminal was closed); each is handled the same way, never by the default
  action that kills the process before it writes what it holds.  :class:`StopSignals` turns them into
  ``KeyboardInterrupt`` (a blocking sleep or wait ends at once: ``auv-bag play --delay 1000`` ignored SIGTERM)
  and :func:`stop_deferred` holds them over a step that must not be cut in half (a Dask cluster starting).
"""

from __future__ import annotations

import argparse
import functools
import os
import signal
import sys

__all__ = ['cli_main', 'ArgumentParser', 'EXIT_INPUT', 'output_path', 'STOP_SIGNALS', 'StopSignals', 'stop_deferred',
           'check_stop', 'on_stop_signal']

EXIT_INPUT = 2      # bad input, every command of the suite
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def on_stop_signal(signum: int) -> None:
    """What every stop-signal handler of the suite does first: after SIGHUP (the terminal was closed) the
    process's standard output and error that were that terminal go to ``/dev/null``, so that writing the
    last progress line or the closing message cannot fail (EIO) and turn a clean stop into a crash."""
    if signum != signal.SIGHUP:
        return
    for fd in (1, 2):
        try:
            if os.isatty(fd):
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, fd)
                os.close(devnull)
        except OSError:
            pass


class StopSignals:
    """While active (a ``with`` block in the main thread), each of :data:`STOP_SIGNALS` raises
    ``KeyboardInterrupt`` where the main thread is, like Ctrl-C; inside :func:`stop_deferred` it is held
    and raised when that block ends.  ``received`` is the last signal number (None: none)."""

    _active: StopSignals | None = None

    def __init__(self):
        self.received: int | None = None
        self._old: dict = {}
        self._defer = 0
        self._pending = False

    def _handle(self, signum, frame):
        on_stop_signal(signum)
        self.received = signum
        if self._defer:
            self._pending = True
            return
        raise KeyboardInterrupt

    def __enter__(self) -> StopSignals:
        import threading
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS:
                self._old[sig] = signal.signal(sig, self._handle)
            StopSignals._active = self
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._old.items():
            signal.signal(sig, handler)
        self._old.clear()
        if StopSignals._active is self:
            StopSignals._active = None


class stop_deferred:
    """A block that a stop signal must not cut in half: under an active :class:`StopSignals` a signal that
    comes meanwhile raises ``KeyboardInterrupt`` when the block ends (a no-op without one); ``drop=True``: it
    is dropped instead (a clean-up that runs because the process is stopping already)."""

    def __init__(self, drop: bool = False):
        self.drop = drop

    def __enter__(self):
        self._stop = StopSignals._active
        if self._stop is not None:
            self._stop._defer += 1
        return self

    def __exit__(self, exc_type, exc, tb):
        stop = self._stop
        if stop is None:
            return False
        stop._defer -= 1
        if not stop._defer and stop._pending:
            stop._pending = False
            if exc_type is None and not self.drop:
                raise KeyboardInterrupt
        return False


def check_stop() -> None:
    """Inside :func:`stop_deferred`: raise ``KeyboardInterrupt`` now if a stop signal is being held (the
    points of a long deferred block where stopping is safe, e.g. between two results of a campaign)."""
    stop = StopSignals._active
    if stop is not None and stop._pending:
        stop._pending = False
        raise KeyboardInterrupt


def output_path(value: str) -> str:
    """``type=`` of an output flag: the path as given; an empty one (or one with a NUL) is refused."""
    if not value.strip():
        raise argparse.ArgumentTypeError('must name a file or folder, got an empty path')
    if '\0' in value:
        raise argparse.ArgumentTypeError('must not contain a NUL character')
    return value


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors are one line on stderr and exit status 2.

    Use it as ``parser_class`` of subparsers too (``add_subparsers(parser_class=ArgumentParser)``).
    """

    def error(self, message):
        sys.stderr.write(f'{self.prog}: error: {message}\n')
        raise SystemExit(EXIT_INPUT)


def cli_main(main):
    """Decorate a console script's ``main(argv=None) -> int`` (see the module docstring)."""

    @functools.wraps(main)
    def wrapper(*args, **kwargs):
        try:
            code = main(*args, **kwargs)
            sys.stdout.flush()
            return code
        except BrokenPipeError:
            # Point stdout at /dev/null so the interpreter's final flush cannot fail again.
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            return 1

    return wrapper
