"""The topic contract (``auv_msgs_py.topics``) against CONVENTIONS.md's table, and on real rclpy nodes."""

from __future__ import annotations

import dataclasses
import re
import time
from pathlib import Path

import pytest
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSCompatibility,
    QoSProfile,
    ReliabilityPolicy,
    qos_check_compatible,
    qos_profile_default,
)

from auv_msgs_py import topics

BE, REL = ReliabilityPolicy.BEST_EFFORT, ReliabilityPolicy.RELIABLE
VOL, TL = DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL

# CONVENTIONS.md, "Topics" (transcribed): name -> (type, who publishes, QoS as the table says it).
TABLE = {
    'odom': ('nav_msgs/Odometry', 'sim (or a real navigation stack)', 'reliable, keep last 10'),
    'controller/wrench': ('geometry_msgs/WrenchStamped', 'controller', 'reliable, keep last 10'),
    'planner/path': ('nav_msgs/Path', 'planner', 'reliable, transient local'),
    'planner/reference': ('trajectory_msgs/MultiDOFJointTrajectory', 'planner', 'reliable, transient local'),
    'planner/twist_ref': ('geometry_msgs/TwistStamped', 'planner', 'reliable, keep last 10'),
    'planner/accel_ref': ('geometry_msgs/AccelStamped', 'planner', 'reliable, keep last 10'),
    'planner/pose_ref': ('geometry_msgs/PoseStamped', 'planner', 'reliable, keep last 10'),
    'goal_pose': ('geometry_msgs/PoseStamped', 'a user, RViz', 'reliable'),
    'planner/markers': ('visualization_msgs/MarkerArray', 'planner', 'reliable, keep last 10'),
    'controller/disturbance_estimate': ('geometry_msgs/WrenchStamped', 'controller', 'reliable'),
    'sim/disturbance': ('geometry_msgs/WrenchStamped', 'sim', 'reliable'),
    'sim/end': ('diagnostic_msgs/DiagnosticStatus', 'sim', 'reliable, transient local'),
    '/diagnostics': ('diagnostic_msgs/DiagnosticArray', 'every node', 'default'),
    '/clock': ('rosgraph_msgs/Clock', 'sim, when it owns time', 'clock QoS'),
}

# The header frame each topic carries (CONVENTIONS.md "Units, frames, orders" and the table's notes).
FRAMES = {
    'odom': 'world', 'controller/wrench': 'body', 'planner/path': 'world', 'planner/reference': 'world',
    'planner/twist_ref': 'body', 'planner/accel_ref': 'body', 'planner/pose_ref': 'world',
    'goal_pose': 'world', 'planner/markers': 'world', 'controller/disturbance_estimate': 'body',
    'sim/disturbance': 'body', 'sim/end': None,
    '/diagnostics': None, '/clock': None,
}


def _check_qos(profile: QoSProfile, text: str) -> None:
    """Assert that ``profile`` is what the table's QoS column says."""
    if text == 'default':
        assert profile == qos_profile_default
        return
    if text == 'clock QoS':
        # What rclpy's TimeSource subscribes with (rclpy/time_source.py) and rclcpp's ClockQoS.
        assert (profile.reliability, profile.durability, profile.history, profile.depth) == (BE, VOL,
                                                                                           HistoryPolicy.KEEP_LAST, 1)
        return
    assert profile.reliability == (BE if 'best effort' in text else REL)
    assert profile.durability == (TL if 'transient local' in text else VOL)
    assert profile.history == HistoryPolicy.KEEP_LAST
    m = re.search(r'keep last (\d+)', text)
    if m:
        assert profile.depth == int(m.group(1))
    else:
        assert profile.depth >= 1


def test_registry_matches_the_conventions_table():
    assert sorted(t.name for t in topics.TOPICS.values()) == sorted(TABLE)
    for name, (type_name, publisher, qos_text) in TABLE.items():
        t = topics.by_name(name)
        pkg, msg = type_name.split('/')
        assert t.type_name == f'{pkg}/msg/{msg}'
        assert t.type.__name__ == msg and t.type.__module__.startswith(pkg + '.')
        assert t.publisher == publisher
        _check_qos(t.qos, qos_text)
        assert t.frame == FRAMES[name]


CONVENTIONS_MD = Path(__file__).resolve().parents[1] / 'docs' / 'CONVENTIONS.md'


def test_registry_matches_the_conventions_file_itself():
    # The transcription above could go stale: parse the repository's own design note too.
    path = CONVENTIONS_MD
    rows = {}
    for line in path.read_text(encoding='utf-8').splitlines():
        m = re.match(r'^\|\s*`([^`]+)`\s*\|\s*([^|]+?)\s*\|\s*([^|]+?)\s*\|\s*([^|]+?)\s*\|\s*$', line)
        if m:
            name, type_col, who, qos_text = m.groups()
            rows[name] = (type_col.split()[0], who, qos_text)
    assert rows, f'no topic table found in {path}'
    assert {n: (r[0], r[1]) for n, r in rows.items()} == {n: (r[0], r[1]) for n, r in TABLE.items()}
    for name, (_, _, qos_text) in rows.items():
        _check_qos(topics.by_name(name).qos, qos_text)


def test_names_are_relative_except_diagnostics_and_clock():
    for t in topics.TOPICS.values():
        assert t.name.startswith('/') == (t.key in ('diagnostics', 'clock')), t.name


def test_module_constants_and_keys():
    assert topics.get('odom') is topics.ODOM
    assert topics.get(topics.WRENCH) is topics.WRENCH
    assert topics.WRENCH.name == 'controller/wrench'
    assert topics.REFERENCE.name == 'planner/reference'
    assert topics.SIM_DISTURBANCE.name == 'sim/disturbance'
    assert topics.DISTURBANCE_ESTIMATE.name == 'controller/disturbance_estimate'
    assert {t.key for t in topics.TOPICS.values()} == set(topics.TOPICS)
    for t in topics.TOPICS.values():
        assert getattr(topics, t.key.upper()) is t


def test_frame_defaults():
    assert topics.FRAME_PARAMETERS['world_frame'].default == 'map_ned'
    assert topics.FRAME_PARAMETERS['body_frame'].default == 'base_link_frd'
    assert topics.ODOM.default_frame_id == 'map_ned'
    assert topics.WRENCH.default_frame_id == 'base_link_frd'
    assert topics.CLOCK.default_frame_id is None


def test_contract_is_immutable():
    with pytest.raises(dataclasses.FrozenInstanceError):
        topics.ODOM.name = 'other'
    with pytest.raises(TypeError):
        topics.TOPICS['odom'] = topics.WRENCH
    q = topics.ODOM.qos
    assert q is not topics.ODOM.qos
    q.depth = 100
    assert topics.ODOM.qos.depth == 10


def test_unknown_topics():
    with pytest.raises(topics.UnknownTopicError, match=r"unknown topic key 'odometry'; the contract has: odom, wrench"):
        topics.get('odometry')
    with pytest.raises(KeyError):
        topics.get('cmd_vel')
    with pytest.raises(topics.UnknownTopicError, match="unknown topic name '/odom'"):
        topics.by_name('/odom')


def test_reliable_odom_serves_reliable_and_best_effort_subscribers():
    # CONVENTIONS.md: odom is reliable so that RViz's Odometry display (reliable) and a
    # best-effort probe both receive it.
    best_effort = QoSProfile(depth=5, reliability=BE, durability=VOL)
    for subscriber in (topics.RELIABLE.profile, best_effort, qos_profile_default):
        compat, reason = qos_check_compatible(topics.ODOM.qos, subscriber)
        assert compat != QoSCompatibility.ERROR, reason
    for t in topics.TOPICS.values():
        # Same profile on both ends; a WARNING only says liveliness is left to the RMW's default.
        compat, reason = qos_check_compatible(t.qos, t.qos)
        assert compat != QoSCompatibility.ERROR, (t.name, reason)


# ---------------------------------------------------------------------------------------------
# On real nodes

@pytest.fixture(scope='module')
def context():
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.shutdown(context=ctx)


def _node(context, name, namespace='remus', **kwargs):
    from rclpy.node import Node
    return Node(name, namespace=namespace, context=context, **kwargs)


def test_helpers_create_the_contracts_endpoints(context):
    node = _node(context, 'topics_probe')
    try:
        for t in topics.TOPICS.values():
            pub = topics.create_publisher(node, t.key)
            sub = topics.create_subscription(node, t, lambda msg: None)
            expected = t.name if t.name.startswith('/') else '/remus/' + t.name
            assert pub.topic_name == expected and sub.topic_name == expected
            assert pub.msg_type is t.type and sub.msg_type is t.type
            assert pub.qos_profile == t.qos and sub.qos_profile == t.qos
        with pytest.raises(topics.UnknownTopicError):
            topics.create_publisher(node, 'nope')
    finally:
        node.destroy_node()


def _spin_until(context, nodes, done, timeout=5.0, tick=None):
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=context)
    for n in nodes:
        ex.add_node(n)
    deadline = time.monotonic() + timeout
    try:
        while not done() and time.monotonic() < deadline:
            if tick:
                tick()
            ex.spin_once(timeout_sec=0.05)
    finally:
        ex.shutdown()
    return done()


def test_odom_flows_reliable_and_the_plan_is_latched(context):
    from nav_msgs.msg import Odometry
    from nav_msgs.msg import Path as PathMsg

    pub_node, sub_node = _node(context, 'topics_pub'), _node(context, 'topics_sub')
    try:
        got_odom = []
        topics.create_subscription(sub_node, 'odom', got_odom.append)
        pub_odom = topics.create_publisher(pub_node, 'odom')
        msg = Odometry()
        msg.header.frame_id = 'map_ned'
        assert _spin_until(context, [pub_node, sub_node], lambda: bool(got_odom), tick=lambda: pub_odom.publish(msg))
        assert got_odom[0].header.frame_id == 'map_ned'

        # Transient local: a subscriber created after the plan was published still receives it.
        pub_path = topics.create_publisher(pub_node, 'path')
        path = PathMsg()
        path.header.frame_id = 'plan-1'
        pub_path.publish(path)
        got_path = []
        topics.create_subscription(sub_node, 'path', got_path.append)
        assert _spin_until(context, [pub_node, sub_node], lambda: bool(got_path))
        assert got_path[0].header.frame_id == 'plan-1'
    finally:
        pub_node.destroy_node()
        sub_node.destroy_node()


def test_declare_frame_parameters(context):
    from rclpy.parameter import Parameter

    node = _node(context, 'frames_default')
    try:
        assert topics.declare_frame_parameters(node) == {'world_frame': 'map_ned', 'body_frame': 'base_link_frd'}
        result = node.set_parameters([Parameter('world_frame', value='map')])[0]
        assert not result.successful                                            # read-only
    finally:
        node.destroy_node()
    node = _node(context, 'frames_override', parameter_overrides=[Parameter('body_frame', value='remus_frd')])
    try:
        assert topics.declare_frame_parameters(node)['body_frame'] == 'remus_frd'
    finally:
        node.destroy_node()
    node = _node(context, 'frames_empty', parameter_overrides=[Parameter('world_frame', value='')])
    try:
        with pytest.raises(ValueError, match="parameter world_frame: expected a non-empty frame id, got ''"):
            topics.declare_frame_parameters(node)
    finally:
        node.destroy_node()
