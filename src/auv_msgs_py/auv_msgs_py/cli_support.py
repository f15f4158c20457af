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
  action that kills the process before it writes what it holds.
"""

from __future__ import annotations

import argparse
import functools
import os
import signal
import sys

__all__ = ['cli_main', 'ArgumentParser', 'EXIT_INPUT', 'output_path', 'STOP_SIGNALS']

EXIT_INPUT = 2      # bad input, every command of the suite
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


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
