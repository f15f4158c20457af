"""planner_node as a process with a far goal (reliability: "one goal_pose at 1e5 m never finishes, uses
~750 MB, and the node stops answering parameters, diagnostics and SIGTERM").

The goal is planned in the node's worker under ``max_planning_time``: while it runs, a parameter get and
``/diagnostics`` (naming the goal) are answered; the miss is one log line naming the goal, the previous
plan stays (still latched on planner/path); a second far goal is interrupted by SIGTERM and the process
exits at once, cleanly.
"""

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter_client import AsyncParameterClient
from ros_helpers import spin_until
from std_srvs.srv import Trigger

from auv_msgs_py import conversions, se3, topics
from auv_msgs_py.diagnostics import ERROR

FAR = '[100000, 0, 0] m'


def _rss_mb(pid):
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
    return None


def _planner_status(diags, start=0):
    found = [s for a in diags[start:] for s in a.status if 'planner' in s.name]
    return found[-1] if found else None


@pytest.mark.slow
def test_a_far_goal_misses_its_deadline_in_one_line_and_the_node_keeps_answering(ctx, tmp_path):
    log = open(tmp_path / 'planner.log', 'w+')
    # the paper's plan: its shooting misses the deadline (the dynamic stage refuses such a goal at once,
    # beyond max_horizon_s: tests/test_planner_dynamic.py)
    proc = subprocess.Popen([sys.executable, '-m', 'auv_planner.node', '--ros-args', '-p', 'use_sim_time:=false',
                             '-p', 'max_planning_time:=3.0', '-p', 'diagnostics_period:=0.25',
                             '-p', 'stage:=kinematic'],
                            stdout=log, stderr=subprocess.STDOUT, text=True)
    probe = Node('probe', context=ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(probe)
    diags, paths = [], []
    topics.create_subscription(probe, topics.DIAGNOSTICS, diags.append)
    topics.create_subscription(probe, topics.PATH, paths.append)
    goal = topics.create_publisher(probe, topics.GOAL_POSE)
    params = AsyncParameterClient(probe, 'planner_node')
    replan = probe.create_client(Trigger, '/planner_node/replan')
    far = conversions.pose_stamped(se3.make_pose(np.eye(3), np.array([1e5, 0.0, 0.0])), conversions.time_from_ns(0),
                                   'map_ned')
    try:
        assert spin_until(ex, lambda: paths and goal.get_subscription_count() > 0, 90.0)   # plan 1: 20 m
        first_end = conversions.path_to_arrays(paths[-1], 'map_ned').poses[-1][:3, 3]
        rss0 = _rss_mb(proc.pid)
        goal.publish(far)
        sent = time.monotonic()
        k = len(diags)
        assert spin_until(ex, lambda: (s := _planner_status(diags, k)) is not None
                          and FAR in dict((kv.key, kv.value) for kv in s.values).get('planning', ''), 2.5)
        got = params.get_parameters(['max_planning_time', 'steps'])
        assert spin_until(ex, got.done, 2.0)
        assert got.result().values[0].double_value == 3.0
        assert time.monotonic() - sent < 3.0                    # all of it within the planning window
        status = _planner_status(diags, k)
        assert f'planning goal {FAR}' in status.message
        # the miss: ERROR naming the goal, the previous plan kept
        assert spin_until(ex, lambda: (s := _planner_status(diags)) is not None and s.level == ERROR, 10.0)
        status = _planner_status(diags)
        assert FAR in status.message and re.search(r'within max_(planning_)?time=3 s', status.message)
        assert 'keeping the previous one' in status.message
        assert _rss_mb(proc.pid) - rss0 < 150.0                 # was ~750 MB
        late = Node('late', context=ctx)                        # a late joiner gets the previous plan
        late_paths = []
        topics.create_subscription(late, topics.PATH, late_paths.append)
        ex.add_node(late)
        assert spin_until(ex, lambda: late_paths, 10.0)
        assert np.allclose(conversions.path_to_arrays(late_paths[-1], 'map_ned').poses[-1][:3, 3], first_end)
        assert np.allclose(first_end, [20.0, 0.0, 0.0], atol=1e-6)
        call = replan.call_async(Trigger.Request())             # answers; replans the far goal (in force)
        assert spin_until(ex, call.done, 5.0) and call.result().success and FAR in call.result().message
        spin_until(ex, lambda: False, 0.5)                      # ... which is being planned now
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10.0) == 0
        assert time.monotonic() - t0 < 5.0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        ex.shutdown()
    log.seek(0)
    text = log.read()
    assert 'Traceback' not in text, text[-3000:]
    errors = [ln for ln in text.splitlines() if '[ERROR]' in ln]
    assert len(errors) == 1 and f'planning failed for goal {FAR}' in errors[0], errors
