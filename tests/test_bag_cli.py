"""``auv-bag`` info / recover / play: output, one-line errors with exit 2, replay timing."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from test_bag_io import WRENCH, _abandon, mission_stream, qos_for, wrench, write_stream

from auv_msgs_py.bag import bag_info, read_bag
from auv_msgs_py.bag_write import BagRecorder

CLI = [sys.executable, '-m', 'auv_bringup.bag_cli']
# Play tests publish on topics of their own: another test's node still alive in this process's
# ROS domain cannot add messages to what the listener counts.
NS = f'/bag_cli_{os.getpid()}'
PLAYED = (f'{NS}/controller/wrench', WRENCH[1])
CLOCK_T = f'{NS}/clock'


def run_cli(*args, timeout=60):
    return subprocess.run(['timeout', '-k', '5', str(timeout), *CLI, *map(str, args)], capture_output=True,
                          text=True, timeout=timeout + 10, env=dict(os.environ))


@pytest.fixture(scope='module')
def mission_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('cli') / 'mission'
    write_stream(path, mission_stream(seconds=1.0))
    return path


def test_info_text_and_json(mission_bag):
    r = run_cli('info', mission_bag)
    assert r.returncode == 0, r.stderr
    assert 'mcap (complete)' in r.stdout
    assert '/odom' in r.stdout and 'nav_msgs/msg/Odometry' in r.stdout and 'reliable keep_last(10)' in r.stdout
    r = run_cli('info', mission_bag, '--json')
    info = json.loads(r.stdout)
    assert info['topics']['/odom']['count'] == 100
    assert info['topics']['/controller/wrench']['type'] == 'geometry_msgs/msg/WrenchStamped'
    assert info['message_count'] == sum(t['count'] for t in info['topics'].values())
    assert info['duration_s'] == pytest.approx(0.99 + 2e-6, abs=1e-9)  # last: d_hat at 0.99 s + 2 us


def _one_line_error(r):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('auv-bag: '), r.stderr
    assert 'Traceback' not in r.stderr
    return lines[0]


def test_bad_bags_give_one_line_and_exit_2(tmp_path, mission_bag):
    assert 'no such bag' in _one_line_error(run_cli('info', tmp_path / 'nope'))
    dead, _ = _abandon(tmp_path / 'k', 'mcap', 50, 5)
    line = _one_line_error(run_cli('info', dead))
    assert 'incomplete or truncated' in line and 'recover' in line
    # Damaged in the middle of a chunk: the chunk CRC catches it when the data is read.
    import shutil
    bad = tmp_path / 'bad'
    shutil.copytree(mission_bag, bad)
    f = bad / 'mission.mcap'
    data = bytearray(f.read_bytes())
    data[len(data) // 3:len(data) // 3 + 32] = b'\x00' * 32
    f.write_bytes(bytes(data))
    assert 'corrupt' in _one_line_error(run_cli('play', bad, '--rate', '0', '--delay', '0'))
    assert run_cli('info', bad).returncode == 0  # the summary is intact; --check reads the data too
    assert 'corrupt' in _one_line_error(run_cli('info', bad, '--check'))
    assert run_cli('info', mission_bag, '--check').returncode == 0
    assert 'invalid choice' in _one_line_error(run_cli('nope'))
    assert '--rate' in _one_line_error(run_cli('play', mission_bag, '--rate', '-1'))
    assert '--delay' in _one_line_error(run_cli('play', mission_bag, '--rate', '0', '--delay', 'inf'))
    assert '--delay' in _one_line_error(run_cli('play', mission_bag, '--rate', '0', '--delay', 'nan'))
    assert '--wait-for-subscribers' in _one_line_error(run_cli('play', mission_bag, '--wait-for-subscribers', 'nan'))
    assert "no topic 'nope'" in _one_line_error(run_cli('play', mission_bag, '--topics', 'nope'))


def test_unwritable_outputs_give_one_line_and_exit_2(tmp_path, mission_bag):
    a_file = tmp_path / 'a_file'
    a_file.write_text('x')
    missing = tmp_path / 'no' / 'such' / 'dir'
    assert str(a_file) in _one_line_error(run_cli('plot', mission_bag, '--out', a_file))
    assert str(missing) in _one_line_error(run_cli('plot', mission_bag, '--out', tmp_path / 'figs',
                                                   '--metrics', missing / 'm.json'))
    assert str(missing) in _one_line_error(run_cli('replay-controller', mission_bag, '--out', missing / 'r.npz'))


def test_info_and_recover_of_killed_bag(tmp_path):
    dead, msgs = _abandon(tmp_path / 'k', 'sqlite3', 120, 7)
    r = run_cli('info', dead, '--recover')
    assert r.returncode == 0 and 'INCOMPLETE' in r.stdout and '120 msgs' in r.stdout, r.stdout + r.stderr
    r = run_cli('recover', dead, '--out', tmp_path / 'fixed', '--storage', 'mcap')
    assert r.returncode == 0, r.stderr
    assert 'not recovered: recovered' not in r.stdout, r.stdout
    info = bag_info(tmp_path / 'fixed')
    assert info.complete and info.storage == 'mcap' and info.message_count == 120
    assert [m for _, _, m in read_bag(tmp_path / 'fixed')] == msgs[:120]
    # an MCAP one said "what was not recovered: recovered" (issue 21, item 8)
    dead, _ = _abandon(tmp_path / 'm', 'mcap', 120, 7)
    r = run_cli('recover', dead, '--out', tmp_path / 'fixed_mcap')
    assert r.returncode == 0, r.stderr
    assert 'not recovered: recovered' not in r.stdout and 'what was not recovered: ' in r.stdout, r.stdout


class _Listener:
    """Subscribes in this process and keeps (receive wall time, message) per topic."""

    def __init__(self, topics, depth=None):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        from rosgraph_msgs.msg import Clock

        from auv_msgs_py.bag_types import message_class

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('listener', context=self.context)
        self.got = {t: [] for t, _ in topics}
        for name, msgtype in topics:
            cls = Clock if name == CLOCK_T else message_class(msgtype)
            qos = qos_for(WRENCH[0]) if name != CLOCK_T else QoSProfile(depth=10)
            if depth:
                qos = QoSProfile(depth=depth, reliability=qos.reliability, durability=qos.durability)
            self.node.create_subscription(cls, name, lambda m, n=name: self.got[n].append((time.monotonic(), m)),
                                          qos)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while not self._stop:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self):
        self._stop = True
        self.thread.join(5)
        self.node.destroy_node()
        self.context.try_shutdown()


def _timed_bag(path, n=21, dt_ns=50_000_000, t0=5_000_000_000):
    with BagRecorder(path) as rec:
        rec.add_topic(*PLAYED, qos_for(WRENCH[0]))
        for k in range(n):
            rec.write(PLAYED[0], wrench(t0 + k * dt_ns, np.full(6, float(k))), t0 + k * dt_ns)
    return [t0 + k * dt_ns for k in range(n)]


@pytest.mark.parametrize('rate', [1.0, 2.0])
def test_play_keeps_recorded_timing(tmp_path, rate):
    times = _timed_bag(tmp_path / 'b')
    listener = _Listener([PLAYED])
    try:
        r = run_cli('play', tmp_path / 'b', '--rate', rate, '--wait-for-subscribers', 10, '--delay', 0.2, '--json')
        time.sleep(0.2)
    finally:
        listener.close()
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1]) == {PLAYED[0]: len(times)}
    got = listener.got[PLAYED[0]]
    assert [m.wrench.force.x for _, m in got] == [float(k) for k in range(len(times))]
    arrival = np.array([t for t, _ in got])
    want = (np.array(times) - times[0]) * 1e-9 / rate
    # Spacing as recorded (a 1 s span at rate 1, 0.5 s at rate 2): the span within 10 %, the
    # typical message within 10 ms of its slot, none off by more than 100 ms (a loaded machine).
    # (aligned on the median offset; the first fifth left out of the span and the worst error: the first
    # samples over a new connection may come late, and a listener stalled by a loaded machine at the start
    # receives them late, 0.13 s once in a full suite, while the player keeps its own schedule)
    err = (arrival - want) - np.median(arrival - want)
    k = max(1, len(want) // 5)
    assert abs((arrival[-1] - arrival[k]) - (want[-1] - want[k])) < 0.1 * want[-1], err
    assert np.median(np.abs(err)) < 0.01 and np.max(np.abs(err[k:])) < 0.1, err


def test_play_as_fast_as_possible_with_clock(tmp_path):
    times = _timed_bag(tmp_path / 'b', n=11, dt_ns=1_000_000_000)  # 10 s recorded
    # A burst of 11: the reader's history must hold them all until its callback runs (a
    # keep-last-10 reader drops the oldest, as with `ros2 bag play`).
    listener = _Listener([PLAYED, (CLOCK_T, 'rosgraph_msgs/msg/Clock')], depth=100)
    try:
        t_start = time.monotonic()
        r = run_cli('play', tmp_path / 'b', '--rate', 0, '--clock', '--clock-topic', CLOCK_T,
                    '--wait-for-subscribers', 10, '--delay', 0.2)
        elapsed = time.monotonic() - t_start
        time.sleep(0.2)
    finally:
        listener.close()
    assert r.returncode == 0, r.stderr
    assert elapsed < 8.0  # far less than the 10 s recorded
    clocks = [m.clock.sec * 1_000_000_000 + m.clock.nanosec for _, m in listener.got[CLOCK_T]]
    assert clocks == times
    assert len(listener.got[PLAYED[0]]) == len(times)


def _subcommands(parser) -> dict[str, list[str]]:
    import argparse
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {name: sorted(opt for a in sub._actions for opt in a.option_strings)
            for name, sub in action.choices.items()}


def test_generic_part_in_layer_1_and_the_full_command_in_bringup(mission_bag):
    """``auv_msgs_py.bag_cli`` holds info/play/recover; ``auv-bag`` (auv_bringup.bag_cli) adds
    replay-controller and plot to the same parser, with the generic subcommands' flags unchanged."""
    from auv_bringup import bag_cli as full
    from auv_msgs_py import bag_cli as generic
    base = _subcommands(generic.build_parser())
    assert sorted(base) == ['info', 'play', 'recover']
    cmds = _subcommands(generic.build_parser((full.add_commands,)))
    assert sorted(cmds) == ['info', 'play', 'plot', 'recover', 'replay-controller']
    assert {k: cmds[k] for k in base} == base
    assert '--overrides' in cmds['replay-controller'] and '--sim-params' in cmds['plot']
    r = subprocess.run(['timeout', '-k', '5', '60', sys.executable, '-m', 'auv_msgs_py.bag_cli', 'info',
                        str(mission_bag), '--json'], capture_output=True, text=True, timeout=70)
    assert r.returncode == 0 and json.loads(r.stdout)['topics']['/odom']['count'] == 100, r.stderr
    r = subprocess.run(['timeout', '-k', '5', '60', sys.executable, '-m', 'auv_msgs_py.bag_cli', 'plot',
                        str(mission_bag)], capture_output=True, text=True, timeout=70)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
