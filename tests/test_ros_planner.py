"""planner_node (auv_planner.node.PlannerNode): parameters, the latched plan, replanning on goal_pose,
failed plans, streamed references, bad messages."""

import math
import re

import numpy as np
import pytest
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import spin_until

import auv_planner.node as planner_node
from auv_msgs_py import conversions, se3, topics
from auv_msgs_py.diagnostics import ERROR
from auv_msgs_py.params import ParameterError
from auv_planner.node import PlannerNode, reference_times
from auv_planner.planner import PlanningError

WORLD, BODY = 'map_ned', 'base_link_frd'
T0 = 1_000_000_000
# the paper's plan (a few ms a plan): these are the node's mechanics; the dynamic stage through the node is
# test_ros_mission's
FAST = {'goal_position': [6.0, 0.0, 0.0], 'steps': 64, 'stage': 'kinematic'}


def make(ctx, **params):
    params = {**FAST, **params}
    node = PlannerNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    node.wait_for_plan(timeout=60.0)          # the initial plan is made in the node's worker thread
    return node


class Listener(Node):
    def __init__(self, context):
        super().__init__('listener', context=context)
        self.refs, self.paths, self.poses, self.twists, self.accels, self.diags = [], [], [], [], [], []
        for t, store in ((topics.REFERENCE, self.refs), (topics.PATH, self.paths), (topics.POSE_REF, self.poses),
                         (topics.TWIST_REF, self.twists), (topics.ACCEL_REF, self.accels),
                         (topics.DIAGNOSTICS, self.diags)):
            topics.create_subscription(self, t, store.append)
        self.clock = topics.create_publisher(self, topics.CLOCK)
        self.odom = topics.create_publisher(self, topics.ODOM)
        self.goal = topics.create_publisher(self, topics.GOAL_POSE)

    def planner_status(self):
        out = [s for a in self.diags for s in a.status if 'planner' in s.name]
        return out[-1] if out else None


def test_reference_times_are_integer_nanoseconds_covering_T_f():
    t = reference_times(1.234, 0.01)
    assert t[0] == 0.0 and t[-1] >= 1.234 and t[-2] < 1.234
    assert np.array_equal(np.round(t * 1e9).astype(np.int64), np.arange(len(t)) * 10_000_000)


@pytest.mark.parametrize('name,value,needle', [
    ('weights', [1.0, 1.0, 1.0, 1.0, 1.0, -1.0], 'weights[5]'), ('weights', [1.0, 1.0], 'weights'),
    ('steps', 1, 'steps'), ('integrator', 'euler', 'euler'), ('time_law', 'bang-bang', 'bang-bang'),
    ('limit_fraction', 0.0, 'limit_fraction'), ('reference_dt', 0.0, 'reference_dt'),
    ('goal_position', [0.0, math.nan, 0.0], 'goal_position'), ('vehicle_file', '/nonexistent.yaml', 'vehicle_file'),
])
def test_rejects_invalid_parameters_at_start(ctx, name, value, needle):
    with pytest.raises(ParameterError, match=re.escape(needle)):
        make(ctx, plan_on_start=False, **{name: value})
    make(ctx, plan_on_start=False).destroy_node()


def test_rejects_invalid_parameters_on_set(ctx):
    node = make(ctx, plan_on_start=False)
    for name, value in [('weights', [1.0] * 5), ('steps', 1), ('limit_fraction', 2.0), ('time_law', 'x')]:
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and name in result.reason
    assert node.set_parameters([Parameter('steps', value=96)])[0].successful and node.p['steps'] == 96
    assert not node.set_parameters([Parameter('reference_rate', value=5.0)])[0].successful   # read-only
    node.destroy_node()


def test_plans_at_start_and_latches_the_plan_for_late_subscribers(ctx):
    node = make(ctx)
    assert node.plan is not None and node.plan.converged and node.plan_stamp_ns == T0
    listener = Listener(ctx)                                    # joins after the plan was published
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(listener)
    assert spin_until(ex, lambda: listener.refs and listener.paths, 10.0)
    data = conversions.reference_to_arrays(listener.refs[-1], WORLD, BODY)
    assert data.stamp_ns == T0 and data.t_ns[1] == int(round(node.p['reference_dt'] * 1e9))
    assert data.t[-1] >= node.plan.trajectory.T_f
    g, V, V_dot = node.plan.trajectory.sample_many(data.t)
    assert np.abs(data.poses - g).max() < 1e-12 and np.abs(data.V - V).max() < 1e-12
    assert np.allclose(data.poses[-1][:3, 3], [6.0, 0.0, 0.0], atol=1e-6)
    ex.shutdown()
    node.destroy_node()
    listener.destroy_node()


def test_replans_from_the_latest_odometry_on_goal_pose_and_streams_references(ctx):
    node = make(ctx, reference_rate=50.0)
    listener = Listener(ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(listener)
    assert spin_until(ex, lambda: listener.goal.get_subscription_count() > 0 and listener.refs, 10.0)
    # streamed references follow the node clock
    for k in range(1, 30):
        listener.clock.publish(conversions.clock_msg(conversions.time_from_ns(T0 + k * 10_000_000)))
        spin_until(ex, lambda: False, 0.005)
    assert spin_until(ex, lambda: listener.poses and listener.twists and listener.accels, 5.0)
    assert conversions.stamp_to_ns(listener.twists[-1].header.stamp) > T0
    # the vehicle is at x = 2 m at t = 1.3 s; a new goal is planned from there, starting then
    stamp = conversions.time_from_ns(T0 + 300_000_000)
    g_now = se3.make_pose(np.eye(3), np.array([2.0, 0.0, 0.0]))
    listener.odom.publish(conversions.odometry_from_state(g_now, np.zeros(6), stamp, WORLD, BODY))
    spin_until(ex, lambda: node._odom_raw is not None, 5.0)
    goal = se3.make_pose(se3.rpy_to_rotmat(np.array([0.0, 0.0, 0.3])), np.array([8.0, 2.0, 0.0]))
    n = len(listener.refs)
    listener.goal.publish(conversions.pose_stamped(goal, stamp, WORLD))
    assert spin_until(ex, lambda: len(listener.refs) > n, 20.0)
    data = conversions.reference_to_arrays(listener.refs[-1], WORLD, BODY)
    assert data.stamp_ns == T0 + 300_000_000 and node.stats['plans'] == 2
    assert np.allclose(data.poses[0][:3, 3], [2.0, 0.0, 0.0], atol=1e-9)
    assert np.abs(se3.log(se3.inverse(goal) @ data.poses[-1])).max() < 1e-6
    ex.shutdown()
    node.destroy_node()
    listener.destroy_node()


def test_failed_plan_keeps_the_previous_one_and_reports_it(ctx, monkeypatch):
    node = make(ctx)
    first = node.plan
    listener = Listener(ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(listener)
    assert spin_until(ex, lambda: listener.goal.get_subscription_count() > 0 and listener.refs, 10.0)

    def failing(*args, **kwargs):
        raise PlanningError('no start converged for the goal [1e6, 0, 0] (residual 3.2)')

    monkeypatch.setattr(planner_node, 'plan', failing)
    n = len(listener.refs)
    goal = se3.make_pose(np.eye(3), np.array([1e6, 0.0, 0.0]))
    listener.goal.publish(conversions.pose_stamped(goal, conversions.time_from_ns(T0), WORLD))
    assert spin_until(ex, lambda: node.stats['failures'] == 1, 10.0)
    assert node.plan is first and len(listener.refs) == n
    assert spin_until(ex, lambda: (s := listener.planner_status()) is not None and s.level == ERROR, 5.0)
    assert 'keeping the previous' in listener.planner_status().message
    ex.shutdown()
    node.destroy_node()
    listener.destroy_node()


def test_bad_goals_are_dropped_and_counted(ctx):
    node = make(ctx)
    listener = Listener(ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(listener)
    assert spin_until(ex, lambda: listener.goal.get_subscription_count() > 0, 10.0)
    stamp = conversions.time_from_ns(T0)
    nan = conversions.pose_stamped(np.eye(4), stamp, WORLD)
    nan.pose.position.x = math.nan
    nonunit = conversions.pose_stamped(np.eye(4), stamp, WORLD)
    nonunit.pose.orientation.w = 2.0
    wrong = conversions.pose_stamped(np.eye(4), stamp, 'odom')
    for m in (nan, nonunit, wrong):
        listener.goal.publish(m)
    assert spin_until(ex, lambda: node.drops.total == 3, 10.0)
    assert node.stats['plans'] == 1
    ex.shutdown()
    node.destroy_node()
    listener.destroy_node()


def test_a_rep105_goal_in_map_enu_is_converted_once(ctx):
    from auv_msgs_py import frames
    node = make(ctx)
    listener = Listener(ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(listener)
    assert spin_until(ex, lambda: listener.goal.get_subscription_count() > 0 and listener.refs, 10.0)
    goal_ned = se3.make_pose(se3.rpy_to_rotmat(np.array([0.0, 0.0, 0.3])), np.array([5.0, 1.0, 0.0]))
    goal_enu = frames.ned_to_enu_pose(goal_ned)              # what RViz sends in 'map'
    assert np.allclose(goal_enu[:3, 3], [1.0, 5.0, 0.0])
    listener.goal.publish(conversions.pose_stamped(goal_enu, conversions.time_from_ns(T0), 'map'))
    assert spin_until(ex, lambda: node.stats['plans'] == 2, 20.0)
    assert np.abs(se3.log(se3.inverse(goal_ned) @ node.plan.gd)).max() < 1e-12
    ex.shutdown()
    node.destroy_node()
    listener.destroy_node()


def test_a_goal_flood_logs_at_most_a_line_a_second(ctx, tmp_path):
    """Issue 22, item 15: a 1 kHz goal flood wrote a "planning goal" line per goal (14 000 in a minute); now
    at most one a wall second, the request number counting the rest.  A real node process, its log counted."""
    import subprocess
    import sys
    import time

    from geometry_msgs.msg import PoseStamped
    log = tmp_path / 'planner.log'
    with open(log, 'w') as handle:
        proc = subprocess.Popen([sys.executable, '-m', 'auv_planner.node', '--ros-args', '-p', 'plan_on_start:=false',
                                 '-p', 'use_sim_time:=false'], stdout=handle, stderr=subprocess.STDOUT)
    node = Node('goal_flood', context=ctx)
    pub = node.create_publisher(PoseStamped, topics.GOAL_POSE.name, topics.GOAL_POSE.qos)
    try:
        t0 = time.monotonic()
        while pub.get_subscription_count() == 0 and time.monotonic() - t0 < 60:
            time.sleep(0.05)
        assert pub.get_subscription_count() > 0, log.read_text()
        msg = PoseStamped()
        msg.header.frame_id = 'map_ned'
        msg.pose.orientation.w = 1.0
        sent, t0 = 0, time.monotonic()
        while time.monotonic() - t0 < 3.0:          # a burst of 10 a millisecond: about 1 kHz, more when idle
            for _ in range(10):
                msg.pose.position.x = 5.0 + (sent % 7)
                pub.publish(msg)
                sent += 1
            time.sleep(0.01)
        time.sleep(1.5)
    finally:
        node.destroy_node()
        proc.send_signal(2)
        proc.wait(timeout=30)
    text = log.read_text()
    lines = [ln for ln in text.splitlines() if 'planning goal' in ln]
    requests = [int(m) for m in re.findall(r'request (\d+)\)', text)]
    assert sent > 500 and len(lines) <= 6, f'{len(lines)} "planning goal" lines for {sent} goals'
    assert requests and max(requests) > 20, (sent, requests, text[-2000:])      # the lines count the requests
    for other in ('dropped the plan', 'a goal before any odometry'):
        assert len([ln for ln in text.splitlines() if other in ln]) <= 6, other


def test_a_plan_too_long_to_publish_is_a_failed_plan_before_anything_is_allocated(ctx, monkeypatch):
    """Issue 22, item 11: a near-zero thrust limit gave T_f = 6.3e11 s, and the node tried to allocate 91 TiB
    of reference; now the plan fails in one line naming T_f, before any allocation."""
    monkeypatch.setattr(planner_node, 'MAX_REFERENCE_POINTS', 100)      # 100 points = 5 s at 0.05 s
    node = make(ctx, plan_on_start=False, reference_dt=0.05)
    ok = node.replan(np.eye(4), se3.make_pose(np.eye(3), np.array([20.0, 0.0, 0.0])), 1_000_000_000)
    assert not ok and node.plan is None
    assert 'points of planner/reference' in node.stats['last_error'] and 'T_f = ' in node.stats['last_error']
    node.destroy_node()
