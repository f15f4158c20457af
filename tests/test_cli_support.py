"""Console scripts end quietly when the reader of their output goes away (``cmd --json | head``)."""

import subprocess
import sys

import pytest

from auv_msgs_py.cli_support import cli_main


def test_a_closed_pipe_is_status_1_without_a_traceback():
    # A child that prints a lot through cli_main into a pipe whose reader closes at once.
    child = ('import sys; from auv_msgs_py.cli_support import cli_main\n'
             'main = cli_main(lambda: [print("x" * 1000) for _ in range(10000)] and 0)\n'
             'sys.exit(main())')
    proc = subprocess.Popen([sys.executable, '-c', child], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.read(10)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 1
    assert 'Traceback' not in err and 'BrokenPipe' not in err


def test_passes_the_exit_status_through():
    assert cli_main(lambda argv=None: 3)() == 3


@pytest.mark.parametrize('module', ['auv_bringup.cli', 'auv_bringup.bag_cli', 'auv_msgs_py.bag_cli', 'auv_sim.cli',
                                    'auv_planner.cli'])
def test_every_command_is_wrapped(module):
    import importlib
    assert getattr(importlib.import_module(module).main, '__wrapped__', None) is not None


@pytest.mark.parametrize('sig', ['SIGINT', 'SIGTERM', 'SIGHUP'])
def test_every_stop_signal_ends_a_wait_at_once_and_a_deferred_block_first(sig):
    """``StopSignals``: each of ``STOP_SIGNALS`` raises KeyboardInterrupt in the main thread (a long sleep ends
    at once); inside ``stop_deferred`` it waits for the block's end; ``check_stop`` takes it inside one."""
    import signal
    import time
    child = ('import sys, time\n'
             'from auv_msgs_py.cli_support import StopSignals, stop_deferred, check_stop\n'
             'with StopSignals() as s:\n'
             '    try:\n'
             '        with stop_deferred():\n'
             '            print("deferred", flush=True)\n'
             '            t = time.monotonic()\n'
             '            while time.monotonic() - t < 1.0: time.sleep(0.01)\n'
             '            print("block done", flush=True)\n'
             '    except KeyboardInterrupt:\n'
             '        print("after the block", s.received, flush=True)\n'
             '    try:\n'
             '        with stop_deferred():\n'
             '            print("polling", flush=True)\n'
             '            while True:\n'
             '                check_stop(); time.sleep(0.01)\n'
             '    except KeyboardInterrupt:\n'
             '        print("check_stop", flush=True)\n'
             '    try:\n'
             '        print("sleeping", flush=True)\n'
             '        time.sleep(1000)\n'
             '    except KeyboardInterrupt:\n'
             '        print("woke", flush=True)\n'
             '        sys.exit(130)\n')
    proc = subprocess.Popen([sys.executable, '-c', child], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    number = getattr(signal, sig)
    seen = []
    for wait_for in ('deferred', 'polling', 'sleeping'):
        while wait_for not in seen:
            seen.append(proc.stdout.readline().strip())
            assert seen[-1] or proc.poll() is None, (seen, proc.stderr.read())
        time.sleep(0.2)
        proc.send_signal(number)
    t0 = time.monotonic()
    assert proc.wait(timeout=10) == 130, proc.stderr.read()
    assert time.monotonic() - t0 < 2
    rest = proc.stdout.read().split('\n')
    assert 'block done' in seen and f'after the block {int(number)}' in seen, seen
    assert 'check_stop' in seen and 'woke' in rest, (seen, rest)
