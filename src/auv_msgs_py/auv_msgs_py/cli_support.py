"""What every command-line tool of the suite does the same way.

:func:`cli_main` wraps a ``main(argv) -> int``: when the reader of standard output goes away
(``auv-mission --json | head``) the command ends quietly with status 1 instead of a
``BrokenPipeError`` traceback, as the Python documentation recommends for pipelines.
"""

from __future__ import annotations

import functools
import os
import sys

__all__ = ['cli_main']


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
