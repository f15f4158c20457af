"""Exact live replay (issue 21, item 4): ``auv-bag play --lockstep`` into a running ``controller_node``.

Played as recorded (``auv-bag play --clock``), a mission's bag reached a live controller with the first
odometry before the plan, faster than it answered (keep-last queues overflowed) and with a watchdog firing:
1992 of 2001 stamps answered, M and N 1-3 N m off the recorded wrenches.  ``--lockstep`` gates like the
mission: it waits for the controller's subscriptions, sends the plan first, and sends each odometry (with
``/clock`` at its stamp) once the previous one is answered.  Here a real ``auv-mission`` bag (in one process,
8 s of ``paper``) is played into ``controller_node`` started as its own process with the parameters the bag
stores; every recorded wrench must come back to 1e-9 (in fact bit for bit), for every recorded stamp.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from rclpy.node import Node

from auv_msgs_py import conversions
from auv_msgs_py.bag import bag_info, read_bag
from auv_msgs_py.bag_cli import play_bag


@pytest.mark.slow
def test_lockstep_play_into_a_live_controller_reproduces_the_recorded_wrenches(ctx, tmp_path):
    from auv_bringup.mission import run_mission

    out = tmp_path / 'mission'
    run_mission('paper', out, duration=8.0, record_bag=True, figures=False, progress=False)
    bag = out / 'bag'
    info = bag_info(bag)
    params = tmp_path / 'controller_node.yaml'
    params.write_text(info.custom_data['params/controller_node'])
    log = tmp_path / 'controller.log'
    with open(log, 'w') as handle:
        proc = subprocess.Popen([sys.executable, '-m', 'auv_controller.node', '--ros-args', '--params-file',
                                 str(params)], stdout=handle, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    player = Node('bag_player', context=ctx)
    answers = {}
    try:
        counts = play_bag(bag, topics=['/odom', '/planner/reference'], clock=True, lockstep=True, node=player,
                          answers=answers, lockstep_timeout_s=60.0, linger_s=0.2)
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        player.destroy_node()
    assert counts['/planner/reference'] == 1
    recorded = {}
    for _, _, msg in read_bag(bag, ['/controller/wrench']):
        recorded.setdefault(conversions.stamp_to_ns(msg.header.stamp), conversions.wrench_to_array(msg))
    odom_stamps = {conversions.stamp_to_ns(m.header.stamp) for _, _, m in read_bag(bag, ['/odom'])}
    assert len(recorded) >= 150 and set(answers) == odom_stamps and set(recorded) <= set(answers)
    live = np.array([conversions.wrench_to_array(answers[s]) for s in sorted(recorded)])
    rec = np.array([recorded[s] for s in sorted(recorded)])
    assert np.max(np.abs(live - rec)) <= 1e-9, np.max(np.abs(live - rec), axis=0)
    assert np.array_equal(live, rec)                                    # bit for bit, as the offline replay
    text = log.read_text()
    assert 'watchdog' not in text and 'Traceback' not in text, text


def test_lockstep_play_without_a_controller_is_one_line(tmp_path):
    from rclpy.serialization import serialize_message
    from test_bag_cli import _one_line_error, run_cli

    from auv_msgs_py import topics
    from auv_msgs_py.bag_write import BagRecorder
    bag = tmp_path / 'b'
    rec = BagRecorder(bag, 'mcap')
    rec.add_topic('/odom', topics.ODOM.type, topics.ODOM.qos)
    odom = conversions.odometry_from_state(np.eye(4), np.zeros(6), conversions.time_from_ns(10**9))
    rec.write('/odom', serialize_message(odom), 10**9)
    rec.close()
    err = _one_line_error(run_cli('play', bag, '--lockstep', '--lockstep-timeout', '1'))
    assert 'nothing matched /odom' in err and 'controller' in err, err
