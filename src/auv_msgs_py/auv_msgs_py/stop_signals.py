"""SIGINT, SIGTERM and SIGHUP as a flag from a node process's first instruction on, before its heavy imports.

Loading numpy, scipy, numba and rclpy takes a node about a second (several on a loaded machine); a Ctrl-C
meanwhile used to raise ``KeyboardInterrupt`` inside an import (a traceback, exit -2).  So each node module
calls :func:`catch_early` before anything else: run as a program (``python -m <module>``, or its console
script as ``ros2 run`` / ``ros2 launch`` start it), every signal of :data:`STOP_SIGNALS` (the suite's stop
signals, ``cli_support.STOP_SIGNALS``: SIGINT, SIGTERM, SIGHUP) from then on only appends its name to
:data:`received` (after SIGHUP a closed terminal's stdout/stderr go to /dev/null,
``cli_support.on_stop_signal``), which :func:`auv_msgs_py.nodes.run_node` polls; imported as a library (a
test, the in-process mission) nothing changes.  Standard library only (``cli_support`` is too).
"""

from __future__ import annotations

import os
import signal
import sys

from auv_msgs_py.cli_support import STOP_SIGNALS, on_stop_signal  # standard library only, too

__all__ = ['received', 'install', 'catch_early', 'STOP_SIGNALS']

#: Names of the stop signals received since :func:`install` (``'SIGINT'``, ``'SIGTERM'``, ``'SIGHUP'``), oldest
#: first; ``run_node`` also appends ``'parent'`` when the process that started the node is gone.
received: list[str] = []


def _on_signal(signum, frame) -> None:
    on_stop_signal(signum)
    received.append(signal.Signals(signum).name)


def install() -> None:
    """From now on SIGINT, SIGTERM and SIGHUP only append to :data:`received` (for the life of the process)."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, _on_signal)


def catch_early(module_name: str, executable: str) -> None:
    """:func:`install` if this process runs the node: its module as ``__main__`` (``python -m``) or its
    console script ``executable`` (``ros2 run <pkg> <executable>``, a launch file's ``Node``)."""
    if module_name == '__main__' or os.path.basename(sys.argv[0] if sys.argv else '') == executable:
        install()
