"""``auv_msgs_py.nodes.run_node`` and ``auv_msgs_py.stop_signals`` on their own (issue 21's signal handling): a
stand-in node run as a program gets the stop signals as a flag, its ``stopping`` is called once with the
first signal, the last stderr line names that signal, exit 0; ``catch_early`` installs the flag handlers
exactly when the module runs as the node's program.  The real nodes under signals: tests/faults."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from auv_msgs_py import stop_signals
from auv_msgs_py.nodes import STOP_LINE, stop_reason_of

_NODE = textwrap.dedent('''
    import sys
    from pathlib import Path

    from rclpy.node import Node

    from auv_msgs_py.nodes import run_node

    out = Path(sys.argv[1])

    class Fake(Node):
        def __init__(self):
            super().__init__('fake_node')
            (out / 'ready').write_text('')

        def stopping(self, reason, executor):
            with open(out / 'stopping', 'a') as f:
                f.write(reason + '\\n')

        def destroy_node(self):
            (out / 'destroyed').write_text('')
            super().destroy_node()

    raise SystemExit(run_node(Fake, 'fake_node'))
''')


@pytest.mark.parametrize('volley', [(signal.SIGINT, signal.SIGTERM, signal.SIGINT), (signal.SIGTERM, signal.SIGTERM)],
                         ids=['SIGINT-SIGTERM-SIGINT', 'SIGTERM-SIGTERM'])
def test_a_volley_of_signals_stops_the_node_once_with_the_first_signal(tmp_path, volley):
    """Signals sent back to back are all pending when the interpreter next looks, and it runs their handlers
    in signal-number order (SIGINT before SIGTERM), so the first volley leaves ``['SIGINT', 'SIGTERM', ...]``
    in the flag: ``stopping`` and the stop line name the first, once."""
    script = tmp_path / 'fake_node.py'
    script.write_text(_NODE)
    proc = subprocess.Popen([sys.executable, str(script), str(tmp_path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not (tmp_path / 'ready').exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        assert (tmp_path / 'ready').exists(), proc.communicate(timeout=10)
        time.sleep(0.3)
        for sig in volley:                        # back to back: all land before the loop looks
            os.kill(proc.pid, sig)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    name = signal.Signals(volley[0]).name
    assert proc.returncode == 0, err
    assert 'Traceback' not in err and 'KeyboardInterrupt' not in err, err
    assert (tmp_path / 'stopping').read_text().splitlines() == [name]       # once, with the first signal
    assert (tmp_path / 'destroyed').exists()
    assert err.rstrip().splitlines()[-1] == STOP_LINE.format(name='fake_node', reason=name)
    assert stop_reason_of(err, 'fake_node') == name


@pytest.mark.parametrize('module,argv0,executable,installed', [
    ('__main__', '/ws/src/auv_sim/auv_sim/node.py', 'sim_node', True),        # python -m auv_sim.node
    ('auv_sim.node', '/ws/install/bin/sim_node', 'sim_node', True),          # ros2 run / launch: the script
    ('auv_sim.node', '/ws/.venv/bin/pytest', 'sim_node', False),             # imported by a test
    ('auv_sim.node', '/ws/install/bin/controller_node', 'sim_node', False),   # imported by another node
])
def test_catch_early_installs_the_handlers_only_when_the_module_runs_the_node(monkeypatch, module, argv0,
                                                                              executable, installed):
    calls = []
    monkeypatch.setattr(stop_signals, 'install', lambda: calls.append(True))
    monkeypatch.setattr(sys, 'argv', [argv0])
    stop_signals.catch_early(module, executable)
    assert calls == ([True] if installed else [])


def test_stop_reason_of_reads_the_last_stop_line_of_that_node_only():
    text = '\n'.join(['sim_node: stopped by SIGINT', 'controller_node: stopped by SIGTERM', 'noise',
                      'sim_node: stopped by nothing', 'sim_node: stopped by SIGHUP', 'tail'])
    assert stop_reason_of(text, 'sim_node') == 'SIGHUP'
    assert stop_reason_of(text, 'controller_node') == 'SIGTERM'
    assert stop_reason_of(text, 'planner_node') is None
