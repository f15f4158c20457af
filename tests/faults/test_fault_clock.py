"""Issue 22, item 8: a foreign ``/clock`` that jumps.

A second ``/clock`` publisher in the mission's domain (1 s, 0.5 s, 0, then 1e9 s): the run went on, the
watchdog commanded a zero wrench "for 999999974.95 s", the bag's duration became 1e9 s and it was labelled
incomplete for the wrong reason.  The one guard, ``auv_msgs_py.clock_guard.ClockGuard`` in the runner: one
source of ``/clock``, never backwards, never past the run's end; the first violation ends the run in one line,
the bag labelled ``failed: ...`` and the folder incomplete.
"""

from __future__ import annotations

import subprocess
import time

import pytest
from fault_helpers import PY, shm_clean, text, wait_for

from auv_msgs_py.domain import claim_domain_id


def test_the_guard_takes_the_sims_clock_and_refuses_a_jump_back_one_past_the_end_and_a_second_source():
    from auv_msgs_py.clock_guard import ClockGuard
    g = ClockGuard(start_ns=1_000_000_000, end_ns=31_000_000_000)
    for t in (1_000_000_000, 1_000_000_000, 1_100_000_000, 25_000_000_000, 31_000_000_000, 31_500_000_000):
        g.stamp(t)                                     # resends repeat a time; dropped samples skip ahead
    g.publishers(1)
    assert g.error is None
    for bad, needle in ((500_000_000, 'went back'), (10 ** 18, 'beyond the run'), (0, 'went back')):
        g2 = ClockGuard(start_ns=1_000_000_000, end_ns=31_000_000_000)
        g2.stamp(2_000_000_000)
        g2.stamp(bad)
        assert needle in g2.error, (bad, g2.error)
    g3 = ClockGuard(start_ns=1_000_000_000)
    g3.stamp(0)
    assert 'before the run' in g3.error
    g4 = ClockGuard()
    g4.publishers(2)
    assert '2 publishers of /clock' in g4.error


@pytest.mark.parametrize('processes', [False, True], ids=['in-process', 'processes'])
def test_a_foreign_clock_that_jumps_ends_the_run_in_one_line_and_the_bag_says_failed(tmp_path, processes):
    import rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock

    from auv_msgs_py import topics
    from auv_msgs_py.bag import bag_info

    out, log = tmp_path / 'run', tmp_path / 'mission.log'
    for _attempt in range(5):        # a free id can be claimed by another process between our release and its claim
        with claim_domain_id() as free:
            n = free.domain_id
        handle = open(log, 'w')
        proc = subprocess.Popen(['timeout', '-k', '5', '150', PY, '-m', 'auv_bringup.mission', '--scenario', 'calm',
                                 '--duration', '30', '--real-time-factor', '1', '--no-figures', '--domain-id', str(n),
                                 '--out', str(out)] + (['--processes'] if processes else []),
                                stdout=handle, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        handle.close()
        if not wait_for(lambda p=proc: p.poll() is not None and 'is in use by' in text(log), 3.0):
            break
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=n, signal_handler_options=SignalHandlerOptions.NO)
    try:
        assert wait_for(lambda: 'mission: 10%' in text(log) or proc.poll() is not None, 90), text(log)
        assert proc.poll() is None, text(log)
        node = Node('foreign_clock', context=context)
        pub = node.create_publisher(Clock, '/clock', topics.CLOCK.qos)
        t0 = time.monotonic()
        for sec in (1, 0.5, 0, 1e9):
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = int(sec), int(round((sec % 1) * 1e9))
            for _ in range(5):
                pub.publish(msg)
                time.sleep(0.1)
        code = proc.wait(timeout=60)
        stopped = time.monotonic() - t0
        node.destroy_node()
    finally:
        if proc.poll() is None:
            proc.kill()
        context.try_shutdown()
        shm_clean()
    assert code == 1, text(log)
    assert stopped < 20, stopped
    lines = [ln for ln in text(log).splitlines() if ln.startswith('auv-mission:') and 'ROS domain' not in ln]
    assert len(lines) == 1 and '/clock' in lines[0] and 'clock source' in lines[0], text(log)
    assert 'Traceback' not in text(log)
    assert (out / 'INCOMPLETE').is_file() and not (out / 'summary.json').exists()
    info = bag_info(out / 'bag')
    assert not info.complete and info.custom_data['run_status'].startswith('failed'), info.custom_data
    assert '/clock' in info.custom_data['run_status']
