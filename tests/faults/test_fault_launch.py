"""A launched mission in a terminal (issue 21, items 1 and 2): Ctrl-C however often, and a run that ends.

``tests/launch_like.py`` is the process tree of ``ros2 launch auv_bringup mission.launch.py`` (the four
nodes of the launch file as its children, in its process group, with launch's shutdown: SIGINT to each
child, SIGTERM after 5 s, SIGKILL after 10 s, and the launch file's ``OnProcessExit`` of the sim).

* Item 1: a terminal's Ctrl-C goes to the whole process group and launch forwards its own SIGINT: the group
  gets SIGINT twice, 50 ms apart, at several moments of a mission (the plan being made, the loop running,
  the run just ended while the launch shuts down).  Every node must exit 0 without escalation (no
  ``Fatal Python error: Aborted``, no ``KeyboardInterrupt``), and the bag must be complete: the
  independent MCAP reader (``mcap``, no code of this project) finds its summary and footer, and no
  temporary ``metadata.yaml.tmp`` is left.
* Item 2: a run with a duration ends by itself: the sim says so on ``sim/end`` and exits, the launch
  stops the others, everything exits 0; the controller goes quiet after the end (no "waiting for odom").
  ``duration: 0`` keeps running until a signal, which ``sim/end`` then names.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fault_helpers import PY, kill_tree, node_cmd, shm_clean, text, wait_for

from auv_msgs_py.bag import bag_info, read_bag

LAUNCH_LIKE = Path(__file__).resolve().parents[1] / 'launch_like.py'
NODES = ('planner_node', 'controller_node', 'sim_node', 'recorder_node')


@pytest.fixture(autouse=True)
def _clean_shm():
    yield
    shm_clean()


def _launch(out: Path, duration: float) -> subprocess.Popen:
    # its own session: the group a terminal's Ctrl-C reaches (the launcher and every node)
    return subprocess.Popen([PY, str(LAUNCH_LIKE), str(out), '--duration', str(duration)], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _log(out: Path, name: str) -> str:
    return text(out / 'logs' / f'{name}.log')


def _mcap_footer(bag: Path) -> bool:
    """The independent reader (the ``mcap`` package) finds the summary section and the footer."""
    from mcap.reader import make_reader
    (path,) = bag.glob('*.mcap')
    with open(path, 'rb') as f:
        reader = make_reader(f)
        return reader.get_summary() is not None and reader.get_header() is not None


def _check_clean_exit(out: Path, proc: subprocess.Popen) -> dict:
    assert proc.wait(timeout=90) == 0, (json.loads(text(out / 'exits.json') or '{}'), _tails(out))
    exits = json.loads((out / 'exits.json').read_text())
    assert exits['exits'] == dict.fromkeys(NODES, 0) and exits['escalated'] == {}, (exits, _tails(out))
    for name in NODES:
        log = _log(out, name)
        for bad in ('Traceback', 'KeyboardInterrupt', 'Fatal Python error', 'terminate called'):
            assert bad not in log, f'{name}: {log[-2000:]}'
    bag = out / 'bag'
    assert not list(bag.glob('*.tmp')), list(bag.iterdir())
    assert _mcap_footer(bag)
    info = bag_info(bag)
    assert info.message_count > 0
    return exits


def _tails(out: Path) -> str:
    return '\n'.join(f'--- {n}\n' + _log(out, n)[-1500:] for n in NODES)


def _ctrl_c_twice(proc: subprocess.Popen) -> None:
    os.killpg(proc.pid, signal.SIGINT)          # the terminal's, to the whole group
    time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)          # and launch's (the test's killpg reaches the nodes again)


# DDS discovery between the recorder and a node that came up after it (the start order varies) takes a
# fraction of a second: a SIGINT within it loses that node's last messages, whatever the code does
DISCOVERY_S = 0.5


def _logged_at(out: Path, name: str, needle: str) -> float | None:
    """The wall time stamp of the first log line of ``name`` containing ``needle`` (``[INFO] [sec.ns] ...``)."""
    for line in _log(out, name).splitlines():
        if needle in line and line.count('[') >= 2:
            try:
                return float(line.split('[', 2)[2].split(']', 1)[0])
            except ValueError:
                return None
    return None


def _planning(out: Path) -> bool:
    """The planner is planning, the sim and the recorder are up and have had time to discover each other."""
    if 'planning goal' not in _log(out, 'planner_node') or 'plan 1:' in _log(out, 'planner_node'):
        return False
    up = [_logged_at(out, 'sim_node', 'started:'), _logged_at(out, 'recorder_node', 'recording')]
    return None not in up and time.time() >= max(up) + DISCOVERY_S


# when: a condition on the run's folder after which the group gets the two SIGINTs
MOMENTS = {
    'planning': _planning,
    'running': lambda out: 'new reference' in _log(out, 'controller_node')
    and (out / 'bag').is_dir() and _bag_seconds(out) >= 1.0,
    'ended': lambda out: 'reached the end of the run' in _log(out, 'sim_node'),
}


def _bag_seconds(out: Path) -> float:
    try:
        info = bag_info(out / 'bag', recover=True)
    except Exception:  # noqa: BLE001 - not written yet
        return 0.0
    return info.duration_s


@pytest.mark.parametrize('moment', list(MOMENTS))
def test_ctrl_c_twice_to_the_launched_group_stops_every_node_cleanly(moment, tmp_path):
    out = tmp_path / 'launch'
    proc = _launch(out, duration=60.0 if moment != 'ended' else 4.0)
    try:
        reached = wait_for(lambda: MOMENTS[moment](out), 120, period=0.02)
        if moment == 'planning' and not reached:
            pytest.skip('the plan was made before the nodes were all up (a fast machine): nothing to test')
        assert reached, _tails(out)
        _ctrl_c_twice(proc)
        exits = _check_clean_exit(out, proc)
    finally:
        if proc.poll() is None:
            kill_tree(proc)
    # at the end the sim may already be gone (the launch's own shutdown) or still lingering for its last acks
    assert exits['shutdown'] in (('sim_node exited', 'SIGINT') if moment == 'ended' else ('SIGINT',))
    for name in NODES:
        if not (moment == 'ended' and name == 'sim_node'):
            assert f'{name}: stopped by SIGINT' in _log(out, name), _log(out, name)[-1500:]
    ends = [{kv.key: kv.value for kv in msg.values}['reason'] for _, _, msg in read_bag(out / 'bag', ['/sim/end'])]
    assert ends == {'planning': ['SIGINT'], 'running': ['SIGINT'], 'ended': ['duration']}[moment], ends


def test_a_launched_run_with_a_duration_ends_by_itself(tmp_path):
    out = tmp_path / 'launch'
    proc = _launch(out, duration=5.0)
    try:
        _check_clean_exit(out, proc)
    finally:
        if proc.poll() is None:
            kill_tree(proc)
    exits = json.loads((out / 'exits.json').read_text())
    assert exits['shutdown'] == 'sim_node exited'              # the launch file's OnProcessExit, no Ctrl-C
    assert 'sim_node: stopped by' not in _log(out, 'sim_node')
    ends = [msg for _, _, msg in read_bag(out / 'bag', ['/sim/end'])]
    assert len(ends) == 1
    values = {kv.key: kv.value for kv in ends[0].values}
    assert values['reason'] == 'duration' and float(values['end_time_s']) == pytest.approx(6.0)
    # the controller went quiet at the end: it said so once and waited for nothing afterwards
    ctl = _log(out, 'controller_node')
    after = ctl.split('the run ended', 1)[1]
    assert 'waiting for' not in after and 'watchdog' not in after, ctl[-2000:]
    odom = [m for _, _, m in read_bag(out / 'bag', ['/odom'])]
    assert odom[-1].header.stamp.sec == 6 and odom[-1].header.stamp.nanosec == 0      # the run's last step recorded


def test_a_run_without_a_duration_keeps_going_and_names_the_signal_that_stops_it(tmp_path):
    # the sim alone, free-running at 5x real time (no controller needed): duration 0 = until stopped
    log = tmp_path / 'sim.log'
    cmd = node_cmd('auv_sim.node', {'duration': 0.0, 'lockstep': False, 'real_time_factor': 5.0,
                                    'use_sim_time': False})
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from auv_msgs_py import topics
    ctx = rclpy.Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('end_watcher', context=ctx)
    ends = []
    topics.create_subscription(node, topics.SIM_END, ends.append)
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    with open(log, 'w') as handle:
        proc = subprocess.Popen(cmd, stdout=handle, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        assert wait_for(lambda: 'started' in text(log), 30), text(log)
        deadline = time.monotonic() + 4.0
        while time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        assert proc.poll() is None and not ends                  # running, no end announced
        proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 20.0
        while not ends and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        assert proc.wait(timeout=20) == 0, text(log)
    finally:
        if proc.poll() is None:
            kill_tree(proc)
        ex.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
    assert ends, text(log)
    values = {kv.key: kv.value for kv in ends[0].values}
    assert values['reason'] == 'SIGTERM' and float(values['sim_time_s']) > 1.0, values
    assert 'sim_node: stopped by SIGTERM' in text(log)


if __name__ == '__main__':
    sys.exit(pytest.main([__file__]))
