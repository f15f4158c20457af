"""planner_node's ROS-native interfaces, with real nodes and executors: goals from goal_pose (hand-typed
quaternions), from the goal parameters and from ~/replan; planner/markers; answering while it plans."""

import math
import threading

import numpy as np
import pytest
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from ros_helpers import spin_until
from std_srvs.srv import Trigger

import auv_planner.node as planner_node
from auv_msgs_py import conversions, se3, topics
from auv_planner.node import PlannerNode
from auv_planner.planner import PlanningError

WORLD, BODY = 'map_ned', 'base_link_frd'
T0 = 1_000_000_000
# the paper's plan (a few ms a plan): the node's interfaces; the dynamic stage through the node is test_ros_mission's
FAST = {'goal_position': [6.0, 0.0, 0.0], 'steps': 64, 'markers.rate': 20.0, 'stage': 'kinematic'}


class User(Node):
    """What a user or RViz does: sends goals, calls ~/replan, sets parameters, listens."""

    def __init__(self, context):
        super().__init__('user', context=context)
        self.paths, self.refs, self.markers, self.diags = [], [], [], []
        self.subs = {t.key: topics.create_subscription(self, t, store.append)
                     for t, store in ((topics.PATH, self.paths), (topics.REFERENCE, self.refs),
                                      (topics.MARKERS, self.markers), (topics.DIAGNOSTICS, self.diags))}
        self.goal = topics.create_publisher(self, topics.GOAL_POSE)
        self.clock = topics.create_publisher(self, topics.CLOCK)
        self.odom = topics.create_publisher(self, topics.ODOM)
        self.sim_dist = topics.create_publisher(self, topics.SIM_DISTURBANCE)
        self.estimate = topics.create_publisher(self, topics.DISTURBANCE_ESTIMATE)
        self.replan = self.create_client(Trigger, '/planner_node/replan')
        self.params = AsyncParameterClient(self, 'planner_node')

    def status(self):
        out = [s for a in self.diags for s in a.status if 'planner' in s.name]
        return out[-1] if out else None


@pytest.fixture
def world(ctx):
    node = PlannerNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in FAST.items()])
    user = User(ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(user)
    assert spin_until(ex, lambda: node.stats['plans'] == 1 and user.paths and user.goal.get_subscription_count(), 30)
    yield node, user, ex
    ex.shutdown()
    user.destroy_node()
    node.destroy_node()


def _goal_msg(position, quat, frame=WORLD):
    msg = conversions.pose_stamped(np.eye(4), conversions.time_from_ns(T0), frame)
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in position)
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in quat)
    return msg


def _path_end(path_msg) -> np.ndarray:
    return conversions.path_to_arrays(path_msg, WORLD).poses[-1]


def test_a_hand_typed_quaternion_is_normalised_within_1e_3_and_refused_beyond(world):
    node, user, ex = world
    # ros2 topic pub ... orientation: {z: 0.7071, w: 0.7071}: |q| = 0.99999, off by 1e-5 > the wire's 1e-6
    n = len(user.paths)
    user.goal.publish(_goal_msg([4.0, 3.0, 0.0], [0.0, 0.0, 0.7071, 0.7071]))
    assert spin_until(ex, lambda: node.stats['plans'] == 2 and len(user.paths) > n, 30)
    end = _path_end(user.paths[-1])
    assert np.allclose(end[:3, 3], [4.0, 3.0, 0.0], atol=1e-6)
    assert se3.rotmat_to_rpy(end[:3, :3])[2] == pytest.approx(math.pi / 2, abs=1e-6)
    # the boundary: |q| = 1 - 0.99e-3 is normalised, |q| = 1 + 1.01e-3 refused, naming the field and the value
    c = math.sqrt(0.5)
    inside = np.array([0.0, 0.0, c, c]) * (1.0 - 0.99e-3)
    outside = np.array([0.0, 0.0, c, c]) * (1.0 + 1.01e-3)
    tol = conversions.GOAL_QUATERNION_TOLERANCE
    assert tol == 1e-3
    g = conversions.pose_stamped_to_pose(_goal_msg([1, 2, 3], inside), WORLD, quaternion_tolerance=tol)
    assert np.allclose(g[:3, :3].T @ g[:3, :3], np.eye(3), atol=1e-15)
    with pytest.raises(conversions.ConversionError,
                       match=r'^pose\.orientation: quaternion norm 1\.00101 is not 1 \(tolerance 1e-3\): '
                             r'\(x, y, z, w\) = \(0, 0, 0\.70782\d*, 0\.70782\d*\)'):
        conversions.pose_stamped_to_pose(_goal_msg([1, 2, 3], outside), WORLD, quaternion_tolerance=tol)
    user.goal.publish(_goal_msg([5.0, -2.0, 0.0], inside))
    assert spin_until(ex, lambda: node.stats['plans'] == 3, 30)
    user.goal.publish(_goal_msg([5.0, -2.0, 0.0], outside))
    assert spin_until(ex, lambda: node.drops.counts['goal_pose: pose.orientation'] == 1, 10)
    spin_until(ex, lambda: False, 0.3)
    assert node.stats['plans'] == 3 and not node.planning


def test_goal_parameters_and_the_replan_service_replan_from_the_latest_odometry(world):
    node, user, ex = world
    assert user.params.wait_for_services(5.0) and user.replan.wait_for_service(5.0)
    n = len(user.paths)
    fut = user.params.set_parameters([Parameter('goal_position', value=[5.0, 2.0, 1.0])])
    assert spin_until(ex, lambda: fut.done() and node.stats['plans'] == 2 and len(user.paths) > n, 30)
    assert fut.result().results[0].successful
    assert np.allclose(_path_end(user.paths[-1])[:3, 3], [5.0, 2.0, 1.0], atol=1e-6)
    fut = user.params.set_parameters([Parameter('goal_rpy', value=[0.0, 0.0, -0.5])])
    assert spin_until(ex, lambda: fut.done() and node.stats['plans'] == 3 and len(user.paths) > n + 1, 30)
    end = _path_end(user.paths[-1])
    assert np.allclose(end[:3, 3], [5.0, 2.0, 1.0], atol=1e-6)
    assert se3.rotmat_to_rpy(end[:3, :3])[2] == pytest.approx(-0.5, abs=1e-6)
    # a bad goal parameter is refused with its name and the node keeps its plan
    fut = user.params.set_parameters([Parameter('goal_position', value=[5.0, math.nan, 1.0])])
    assert spin_until(ex, lambda: fut.done(), 10)
    assert not fut.result().results[0].successful and 'goal_position[1]' in fut.result().results[0].reason
    # ~/replan: the same goal again, from where the odometry says the vehicle is now
    g_now = se3.make_pose(se3.rpy_to_rotmat(np.array([0.0, 0.0, 0.2])), np.array([1.0, 0.5, 0.0]))
    user.odom.publish(conversions.odometry_from_state(g_now, np.zeros(6), conversions.time_from_ns(T0 + 7 * 10**8),
                                                      WORLD, BODY))
    assert spin_until(ex, lambda: node._odom_raw is not None, 5)
    n = len(user.refs)
    call = user.replan.call_async(Trigger.Request())
    assert spin_until(ex, lambda: call.done(), 5)
    assert call.result().success and '[5, 2, 1] m' in call.result().message
    assert spin_until(ex, lambda: node.stats['plans'] == 4 and len(user.refs) > n, 30)
    data = conversions.reference_to_arrays(user.refs[-1], WORLD, BODY)
    assert data.stamp_ns == T0 + 7 * 10**8 and np.allclose(data.poses[0], g_now, atol=1e-12)
    assert np.allclose(data.poses[-1][:3, 3], [5.0, 2.0, 1.0], atol=1e-6)


def test_markers_show_vehicle_goal_path_and_world_frame_disturbances(world):
    node, user, ex = world
    R = se3.rpy_to_rotmat(np.array([0.1, -0.2, math.pi / 2]))
    g = se3.make_pose(R, np.array([1.0, 2.0, 3.0]))
    stamp = conversions.time_from_ns(T0 + 10**8)
    d_body, d_hat_body = np.array([10.0, 0.0, -4.0, 1, 2, 3]), np.array([0.0, 5.0, 0.0, 0, 0, 0])

    def full():
        return user.markers and {m.ns for m in user.markers[-1].markers} >= {'vehicle', 'disturbance',
                                                                              'disturbance_estimate'}
    k = 0
    while not full() and k < 200:       # the markers follow the node (sim) clock; the planner subscribes
        k += 1                          # the disturbances once planner/markers has a subscriber
        user.odom.publish(conversions.odometry_from_state(g, np.zeros(6), stamp, WORLD, BODY))
        user.sim_dist.publish(conversions.wrench_stamped(d_body, stamp, BODY))
        user.estimate.publish(conversions.wrench_stamped(d_hat_body, stamp, BODY))
        user.clock.publish(conversions.clock_msg(conversions.time_from_ns(T0 + k * 50_000_000)))
        spin_until(ex, lambda: False, 0.02)
    assert full()
    by_ns = {}
    for array in user.markers:                                     # the path and goal come every 5 s
        by_ns.update({m.ns: m for m in array.markers})
    assert set(by_ns) == {'vehicle', 'goal', 'path', 'disturbance', 'disturbance_estimate'}
    assert all(m.header.frame_id == WORLD for m in by_ns.values())
    assert np.allclose(conversions.pose_to_matrix(by_ns['vehicle'].pose), g, atol=1e-12)   # pose = odometry
    assert by_ns['vehicle'].scale.x == pytest.approx(node.model.params.L)
    assert np.allclose(conversions.pose_to_matrix(by_ns['goal'].pose), node.goal, atol=1e-12)
    path = np.array([[p.x, p.y, p.z] for p in by_ns['path'].points])
    planned = conversions.path_to_arrays(user.paths[-1], WORLD).poses[:, :3, 3]
    assert path.shape == planned.shape and np.abs(path - planned).max() < 1e-12         # the plan's poses
    scale = node.p['markers.force_scale']
    for ns, d in (('disturbance', d_body), ('disturbance_estimate', d_hat_body)):
        a, b = (np.array([p.x, p.y, p.z]) for p in by_ns[ns].points)
        assert np.allclose(a, g[:3, 3])
        assert np.allclose((b - a) / scale, R @ d[:3], atol=1e-9), ns      # the world-frame force
    # nobody watching: no markers, and the per-plant-step disturbance subscription goes
    assert len(node._dist_subs) == 2
    user.destroy_subscription(user.subs['markers'])
    for j in range(1, 40):
        user.clock.publish(conversions.clock_msg(conversions.time_from_ns(T0 + (k + j) * 50_000_000)))
        if spin_until(ex, lambda: not node._dist_subs, 0.05):
            break
    assert node._dist_subs == []


def test_the_node_answers_parameters_diagnostics_and_replan_while_it_plans(world, monkeypatch):
    """A plan that takes long (here: blocked until released) runs in the worker: parameters, /diagnostics
    (naming the goal being planned) and ~/replan answer meanwhile; a newer goal supersedes it; a failed
    plan keeps the previous one, which is still published."""
    node, user, ex = world
    release = threading.Event()
    calls = []

    def slow(*args, **kwargs):
        calls.append(args[1][:3, 3].tolist())
        release.wait(30.0)
        raise PlanningError('no plan within max_time=2 s (test)')

    monkeypatch.setattr(planner_node, 'plan', slow)
    first_plan, n_paths = node.plan, len(user.paths)
    user.goal.publish(_goal_msg([1e5, 0.0, 0.0], [0, 0, 0, 1]))
    assert spin_until(ex, lambda: node.planning and calls, 10)
    got = user.params.get_parameters(['steps', 'goal_position'])
    assert spin_until(ex, got.done, 5) and got.result().values[0].integer_value == 64
    for k in range(1, 40):                                        # diagnostics follow the sim clock
        user.clock.publish(conversions.clock_msg(conversions.time_from_ns(T0 + k * 100_000_000)))
        spin_until(ex, lambda: False, 0.01)
    status = user.status()
    values = {kv.key: kv.value for kv in status.values}
    assert '[100000, 0, 0] m' in values['planning'] and 'planning goal [100000, 0, 0] m' in status.message
    call = user.replan.call_async(Trigger.Request())               # supersedes the far goal (same goal again)
    assert spin_until(ex, call.done, 5) and call.result().success
    release.set()
    assert spin_until(ex, lambda: not node.planning and node.stats['failures'] == 1, 10)
    spin_until(ex, lambda: False, 0.2)
    assert node.stats['superseded'] == 1 and len(calls) == 2
    assert node.plan is first_plan and len(user.paths) == n_paths
    assert '[100000, 0, 0] m' in node.stats['last_error'] and 'max_time=2 s' in node.stats['last_error']
    assert node.sampled is not None                                 # the previous plan still streams
