"""Goals that arrive (issue 21, item 3): the README's ``ros2 topic pub --once`` goal, ten times in a row.

``ros2 topic pub --once`` (ros2cli 0.32.2) publishes as soon as *one* subscription has matched and exits
0.1 s later.  With a second subscriber on ``/goal_pose`` (the recorder of a launch, a ``ros2 topic echo``)
the planner often matched only after the message went out, and a volatile goal is then gone: the README's
command reached the planner 2 of 6 times.  The planner therefore also subscribes ``goal_pose`` latched
(``topics.GOAL_POSE_LATCHED``), and the README's command publishes transient local and stays 3 s, so a
planner that matches late still gets the goal; the copy that also comes on its volatile subscription is
dropped.  Here: the planner as its own process, a second subscriber beside it, and ten one-shot publishers,
each a fresh process (``tests/one_shot_pub.py``: what ``ros2 topic pub`` does, with the README's flags read
from its ROS walk-through, docs/ROS_INSTALL.md), each with another goal: every goal must be planned, once.
A long-lived volatile publisher (RViz's goal tool: reliable, volatile) is planned too.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from ros_helpers import spin_until

from auv_msgs_py import conversions, se3, topics

REPO = Path(__file__).resolve().parents[1]
ONE_SHOT = Path(__file__).resolve().parent / 'one_shot_pub.py'


def readme_pub_flags() -> list[str]:
    """The options of the README's ``ros2 topic pub --once ... /goal_pose`` command (its ROS walk-through,
    docs/ROS_INSTALL.md since issue 20)."""
    text = (REPO / 'docs' / 'ROS_INSTALL.md').read_text()
    m = re.search(r'ros2 topic pub (.*?) /goal_pose geometry_msgs/msg/PoseStamped', text)
    assert m, 'docs/ROS_INSTALL.md has no ros2 topic pub command for /goal_pose'
    flags = shlex.split(m.group(1))
    assert '--once' in flags
    return [f for f in flags if f != '--once']


def test_the_readme_goal_command_is_latched():
    flags = readme_pub_flags()
    assert flags[flags.index('--qos-durability') + 1] == 'transient_local'
    assert float(flags[flags.index('--keep-alive') + 1]) >= 1.0
    assert topics.GOAL_POSE_LATCHED.durability.name == 'TRANSIENT_LOCAL'
    assert topics.GOAL_POSE.qos_spec.durability.name == 'VOLATILE'        # RViz's goal tool publishes volatile


def _planned(log: Path, x: float) -> int:
    return len(re.findall(rf'planning goal \[{x:g}, 1, 0\] m', log.read_text()))


@pytest.mark.slow
def test_ten_one_shot_goals_from_fresh_processes_are_each_planned_once(ctx, tmp_path):
    log = tmp_path / 'planner.log'
    with open(log, 'w') as handle:
        proc = subprocess.Popen([sys.executable, '-m', 'auv_planner.node', '--ros-args', '-p', 'use_sim_time:=false',
                                 '-p', 'plan_on_start:=false'], stdout=handle, stderr=subprocess.STDOUT)
    watcher = Node('goal_echo', context=ctx)      # the second subscriber: the recorder, a `ros2 topic echo`
    echoed = []
    topics.create_subscription(watcher, topics.GOAL_POSE, echoed.append)
    ex = EventsExecutor(context=ctx)
    ex.add_node(watcher)
    flags = readme_pub_flags()
    try:
        assert spin_until(ex, lambda: 'waiting for a goal' in log.read_text(), 60.0), log.read_text()
        for i in range(10):
            x = 10.0 + i
            pub = subprocess.Popen([sys.executable, str(ONE_SHOT), str(x), '1', '0', *flags])
            assert spin_until(ex, lambda pub=pub: pub.poll() is not None, 60.0)
            assert pub.returncode == 0
        assert spin_until(ex, lambda: _planned(log, 19.0) >= 1, 30.0), log.read_text()[-3000:]
        # RViz's goal tool: a long-lived reliable volatile publisher
        rviz = Node('rviz_goal_tool', context=ctx)
        ex.add_node(rviz)
        goal = rviz.create_publisher(topics.GOAL_POSE.type, '/goal_pose', 5)
        assert spin_until(ex, lambda: goal.get_subscription_count() >= 2, 30.0)
        time.sleep(0.5)
        goal.publish(conversions.pose_stamped(se3.make_pose(se3.rpy_to_rotmat([0.0, 0.0, 1.5707963]),
                                                            [30.0, 1.0, 0.0]), conversions.time_from_ns(0), 'map_ned'))
        assert spin_until(ex, lambda: _planned(log, 30.0) == 1, 30.0), log.read_text()[-3000:]
        time.sleep(1.0)
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        ex.shutdown()
    text = log.read_text()
    assert [_planned(log, 10.0 + i) for i in range(10)] == [1] * 10, text[-4000:]     # each once
    assert _planned(log, 30.0) == 1 and 'Traceback' not in text
    assert 'incompatible QoS' not in text, text[-3000:]          # the volatile publisher: no false alarm
