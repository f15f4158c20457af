"""numpy <-> ROS message conversions (``auv_msgs_py.conversions``).

Round trips: vectors, positions and covariances bit-for-bit, rotations to 1e-15, stamps to the
nanosecond (integer nanoseconds exactly).  Every bad input gets a ``ConversionError`` whose
message starts with the message field it concerns.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import (
    Accel,
    AccelStamped,
    Pose,
    PoseStamped,
    Transform,
    Twist,
    TwistStamped,
    Wrench,
    WrenchStamped,
)
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry, Path
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import MultiDOFJointTrajectory

from auv_msgs_py import conversions as cv
from auv_msgs_py import se3
from auv_msgs_py.conversions import ConversionError

EXAMPLES = settings(max_examples=150, deadline=None)
ANY_FINITE = st.floats(allow_nan=False, allow_infinity=False)   # subnormals, -0.0, 1e308 included
vec6 = st.lists(ANY_FINITE, min_size=6, max_size=6).map(lambda x: np.array(x, dtype=float))
NS = st.integers(0, (2**31 - 1) * 10**9 + 999_999_999)


def bits(a) -> np.ndarray:
    """The IEEE bit patterns: equality of these is bit-for-bit equality (distinguishes -0.0)."""
    return np.ascontiguousarray(np.asarray(a, dtype=float)).view(np.uint64)


@st.composite
def poses(draw):
    xi = np.array(draw(st.lists(st.floats(-3.2, 3.2), min_size=6, max_size=6)))
    g = se3.exp(xi)
    g[:3, 3] = draw(st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3))
    return g


def raises(message: str):
    """``pytest.raises(ConversionError)`` matching the message literally from its start."""
    import re
    return pytest.raises(ConversionError, match='^' + re.escape(message))


# ---------------------------------------------------------------------------------------------
# Time

def test_time_by_hand():
    t = cv.time_from_seconds(12.5)
    assert (t.sec, t.nanosec) == (12, 500_000_000)
    assert cv.stamp_to_ns(t) == 12_500_000_000
    assert cv.stamp_to_seconds(t) == 12.5
    assert cv.seconds_to_ns(0.1) == 100_000_000
    assert cv.seconds_to_ns(1.1) == 1_100_000_000
    assert cv.seconds_to_ns(0.9999999999) == 1_000_000_000          # rounds up, carries into sec
    t = cv.time_from_seconds(0.9999999999)
    assert (t.sec, t.nanosec) == (1, 0)
    d = cv.duration_from_seconds(-0.25)
    assert (d.sec, d.nanosec) == (-1, 750_000_000)                 # Duration: floor sec, nanosec >= 0
    assert cv.duration_to_seconds(d) == -0.25
    assert cv.duration_to_ns(cv.duration_from_ns(-1)) == -1
    assert isinstance(cv.clock_msg(3.0), Clock) and cv.clock_msg(3.0).clock.sec == 3


@EXAMPLES
@given(NS)
def test_stamp_ns_round_trip_is_exact(ns):
    msg = cv.time_from_ns(ns)
    assert cv.stamp_to_ns(msg) == ns
    assert cv.stamp_to_ns(cv.time_from_ns(cv.stamp_to_ns(msg))) == ns


@EXAMPLES
@given(st.integers(0, 2_000_000 * 10**9))
def test_stamp_seconds_round_trip_to_the_nanosecond(ns):
    # Exact below about 2.2e6 s (float spacing < 0.5 ns); sim time starts at 1 s.
    t = cv.ns_to_seconds(ns)
    assert cv.seconds_to_ns(t) == ns
    assert cv.stamp_to_ns(cv.time_from_seconds(cv.stamp_to_seconds(cv.time_from_ns(ns)))) == ns


@EXAMPLES
@given(st.floats(0.0, 1e6))
def test_seconds_to_stamp_is_within_half_a_nanosecond(t):
    ns = cv.stamp_to_ns(cv.time_from_seconds(t))
    assert abs(ns - t * 1e9) <= 0.5 + 1e-6 * max(1.0, t)


@EXAMPLES
@given(st.integers(-(2**31) * 10**9, (2**31 - 1) * 10**9))
def test_duration_round_trip(ns):
    d = cv.duration_from_ns(ns)
    assert 0 <= d.nanosec < 10**9
    assert cv.duration_to_ns(d) == ns


def test_rclpy_time_and_time_messages_are_accepted_as_stamps():
    from rclpy.time import Time as RclpyTime
    msg = cv.twist_stamped(np.zeros(6), RclpyTime(seconds=5, nanoseconds=7))
    assert cv.stamp_to_ns(msg.header.stamp) == 5_000_000_007
    stamp = Time(sec=3, nanosec=4)
    msg = cv.pose_stamped(np.eye(4), stamp)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (3, 4)
    assert msg.header.stamp is not stamp                            # copied, not shared
    assert cv.stamp_to_ns(cv.wrench_stamped(np.zeros(6), np.int64(2)).header.stamp) == 2 * 10**9


@pytest.mark.parametrize('func, arg, message', [
    (cv.time_from_seconds, -1.0, 'stamp: -1000000000 ns is negative'),
    (cv.time_from_seconds, math.nan, 'stamp: nan is not finite'),
    (cv.time_from_seconds, math.inf, 'stamp: inf is not finite'),
    (cv.time_from_seconds, True, 'stamp: expected a real number, got bool'),
    (cv.time_from_seconds, '1.0', 'stamp: expected a real number, got str'),
    (cv.time_from_seconds, 2.0**31, 'stamp: 2147483648000000000 ns is beyond the int32 seconds'),
    (cv.time_from_ns, 1.5, 'stamp: expected integer nanoseconds, got 1.5'),
    (cv.time_from_ns, -3, 'stamp: -3 ns is negative'),
    (cv.time_from_ns, None, 'stamp: expected integer nanoseconds, got NoneType'),
    (cv.duration_from_seconds, math.nan, 'duration: nan is not finite'),
    (cv.duration_from_ns, 2**31 * 10**9, 'duration: 2147483648000000000 ns is beyond the int32 seconds'),
    (cv.stamp_to_ns, Time(sec=1, nanosec=1_500_000_000), 'header.stamp.nanosec: 1500000000 is not in [0, 1e9)'),
    (cv.stamp_to_ns, Time(sec=-1, nanosec=0), 'header.stamp.sec: -1 is negative'),
    (cv.stamp_to_ns, 1.0, 'header.stamp: expected a builtin_interfaces Time or Duration, got float'),
    (cv.duration_to_ns, Duration(sec=0, nanosec=10**9), 'duration.nanosec: 1000000000 is not in [0, 1e9)'),
    (cv.clock_msg, 'now', 'clock: expected a builtin_interfaces/Time, rclpy Time or float seconds, got str'),
])
def test_bad_times(func, arg, message):
    with raises(message):
        func(arg)


def test_bad_header():
    with raises("header.frame_id: expected a non-empty frame id, got ''"):
        cv.twist_stamped(np.zeros(6), 1.0, '')
    with raises('header.frame_id: expected a non-empty frame id, got None'):
        cv.pose_stamped(np.eye(4), 1.0, None)
    with raises('header.stamp: -1000000000 ns is negative'):
        cv.wrench_stamped(np.zeros(6), -1.0)
    with raises('header.stamp: expected a builtin_interfaces/Time'):
        cv.accel_stamped(np.zeros(6), [1.0])


# ---------------------------------------------------------------------------------------------
# Twist, Accel, Wrench

KINDS = [
    # to_msg, stamped, to_array, bare class, stamped class, field, part names
    (cv.twist_msg, cv.twist_stamped, cv.twist_to_array, Twist, TwistStamped, 'twist', ('linear', 'angular')),
    (cv.accel_msg, cv.accel_stamped, cv.accel_to_array, Accel, AccelStamped, 'accel', ('linear', 'angular')),
    (cv.wrench_msg, cv.wrench_stamped, cv.wrench_to_array, Wrench, WrenchStamped, 'wrench', ('force', 'torque')),
]
IDS = [k[5] for k in KINDS]


@pytest.mark.parametrize('kind', KINDS, ids=IDS)
@EXAMPLES
@given(x=vec6)
def test_six_vector_round_trips_bit_for_bit(kind, x):
    to_msg, stamped, to_array, bare_cls, stamped_cls, field, parts = kind
    msg = to_msg(x)
    assert isinstance(msg, bare_cls)
    np.testing.assert_array_equal(bits(to_array(msg)), bits(x))
    smsg = stamped(x, 7.25, 'base_link_frd')
    assert isinstance(smsg, stamped_cls)
    np.testing.assert_array_equal(bits(to_array(smsg, frame_id='base_link_frd')), bits(x))
    # Back to a message: the same message.
    assert to_msg(to_array(msg)) == msg
    # The layout: linear/force first, as nu = [u, v, w, p, q, r] and tau = [X, Y, Z, K, M, N].
    first, second = getattr(msg, parts[0]), getattr(msg, parts[1])
    np.testing.assert_array_equal(bits([first.x, first.y, first.z, second.x, second.y, second.z]), bits(x))


@pytest.mark.parametrize('kind', KINDS, ids=IDS)
@pytest.mark.parametrize('index', range(6))
@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_non_finite_six_vectors_are_refused_both_ways(kind, index, bad):
    to_msg, stamped, to_array, _, _, field, parts = kind
    name = f'{field}.{parts[index // 3]}.{"xyz"[index % 3]}'
    x = np.arange(6, dtype=float)
    x[index] = bad
    with raises(f'{name}: {bad} is not finite'):
        to_msg(x)
    with raises(f'{name}: {bad} is not finite'):
        stamped(x, 1.0, 'base_link_frd')
    msg = to_msg(np.zeros(6))
    setattr(getattr(msg, parts[index // 3]), 'xyz'[index % 3], bad)
    with raises(f'{name}: {bad} is not finite'):
        to_array(msg)


def test_twist_message_example_from_the_brief():
    msg = Twist()
    msg.linear.x = math.nan
    with raises('twist.linear.x: nan'):
        cv.twist_to_array(msg)


@pytest.mark.parametrize('kind', KINDS, ids=IDS)
def test_bad_six_vector_inputs(kind):
    to_msg, stamped, to_array, bare_cls, stamped_cls, field, _ = kind
    with raises(f'{field}: expected'):
        to_msg(np.zeros(5))
    with raises(f'{field}: expected'):
        to_msg(np.zeros((2, 6)))
    with raises(f'{field}: expected'):
        to_msg('abcdef')
    with raises(f'{field}: expected {bare_cls.__name__} or {stamped_cls.__name__}, got Pose'):
        to_array(Pose())
    with raises("header.frame_id: 'base_link' is not the expected frame 'base_link_frd'"):
        to_array(stamped(np.zeros(6), 1.0, 'base_link'), frame_id='base_link_frd')
    with raises(f'{field}: a bare {bare_cls.__name__} has no frame id to check'):
        to_array(to_msg(np.zeros(6)), frame_id='base_link_frd')


# ---------------------------------------------------------------------------------------------
# Poses

@EXAMPLES
@given(poses())
def test_pose_round_trip(g):
    msg = cv.pose_msg(g)
    g2 = cv.pose_to_matrix(msg)
    np.testing.assert_array_equal(bits(g2[:3, 3]), bits(g[:3, 3]))
    np.testing.assert_allclose(g2[:3, :3], g[:3, :3], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(g2[3], [0, 0, 0, 1])
    assert msg.orientation.w >= 0.0
    # Message -> matrix -> message: the same position, the same quaternion to 1e-15.
    msg2 = cv.pose_msg(g2)
    assert (msg2.position.x, msg2.position.y, msg2.position.z) == (msg.position.x, msg.position.y, msg.position.z)
    q1 = np.array([msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w])
    q2 = np.array([msg2.orientation.x, msg2.orientation.y, msg2.orientation.z, msg2.orientation.w])
    np.testing.assert_allclose(q2, q1, rtol=0, atol=1e-15)


@EXAMPLES
@given(poses())
def test_pose_stamped_round_trip(g):
    msg = cv.pose_stamped(g, cv.time_from_ns(123_456_789_012), 'map_ned')
    assert msg.header.frame_id == 'map_ned'
    got = cv.read_stamped(msg, 'map_ned')
    assert got.stamp_ns == 123_456_789_012 and got.frame_id == 'map_ned'
    np.testing.assert_array_equal(bits(got.value[:3, 3]), bits(g[:3, 3]))
    np.testing.assert_allclose(got.value, g, rtol=0, atol=1e-15 * (1 + np.abs(g).max()))
    np.testing.assert_array_equal(cv.pose_stamped_to_pose(msg, frame_id='map_ned'), got.value)


@EXAMPLES
@given(st.lists(ANY_FINITE, min_size=3, max_size=3), st.lists(st.floats(-1, 1), min_size=4, max_size=4))
def test_pq_round_trip(p, q):
    q = np.array(q)
    n = np.linalg.norm(q)
    q = q / n if n > 1e-3 else np.array([0.0, 0.0, 0.0, 1.0])
    p2, q2 = cv.pose_to_pq(cv.pose_msg_from_pq(p, q))
    np.testing.assert_array_equal(bits(p2), bits(p))
    np.testing.assert_allclose(q2, q, rtol=0, atol=4e-16)            # a renormalisation at most
    # A quaternion read from a message is passed through when it is already unit.
    p3, q3 = cv.pose_to_pq(cv.pose_msg_from_pq(p2, q2))
    np.testing.assert_allclose(q3, q2, rtol=0, atol=4e-16)


def test_read_stamped_dispatch_and_values():
    nu = np.array([1.0, -2.0, 3.0, -0.1, 0.2, -0.3])
    for msg in (cv.twist_stamped(nu, 2.0), cv.accel_stamped(nu, 2.0), cv.wrench_stamped(nu, 2.0)):
        got = cv.read_stamped(msg, 'base_link_frd')
        np.testing.assert_array_equal(got.value, nu)
        assert got.stamp_ns == 2 * 10**9 and got.frame_id == 'base_link_frd'
    with raises('message: expected a Pose/Twist/Accel/WrenchStamped, got Twist'):
        cv.read_stamped(Twist())


def test_quaternion_within_tolerance_is_normalised():
    msg = cv.pose_msg(se3.exp([1, 2, 3, 0.4, -0.2, 0.9]))
    o = msg.orientation
    q = np.array([o.x, o.y, o.z, o.w])
    for scale in (1 + 9e-7, 1 - 9e-7):
        o.x, o.y, o.z, o.w = (q * scale).tolist()
        _, q2 = cv.pose_to_pq(msg)
        assert abs(np.linalg.norm(q2) - 1.0) <= 4.5e-16
        np.testing.assert_allclose(q2, q, rtol=0, atol=1e-15)
        R = cv.pose_to_matrix(msg)[:3, :3]
        assert np.abs(R.T @ R - np.eye(3)).max() <= 2e-15


@pytest.mark.parametrize('q, norm', [
    ([0.0, 0.0, 0.0, 0.5], '0.5'),
    ([0.0, 0.0, 0.0, 1.000002], '1.000002'),
    ([0.0, 0.0, 0.0, 0.0], '0'),
    ([1.0, 1.0, 1.0, 1.0], '2'),
])
def test_non_unit_quaternions_are_refused(q, norm):
    msg = PoseStamped()
    msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, msg.pose.orientation.w = q
    with raises(f'pose.orientation: quaternion norm {norm} is not 1 (tolerance 1e-6)'):
        cv.pose_stamped_to_pose(msg)
    with raises(f'pose.orientation: quaternion norm {norm} is not 1 (tolerance 1e-6)'):
        cv.pose_msg_from_pq(np.zeros(3), q)


@pytest.mark.parametrize('attr, value, message', [
    ('position.x', math.nan, 'pose.position.x: nan is not finite'),
    ('position.z', math.inf, 'pose.position.z: inf is not finite'),
    ('orientation.y', math.nan, 'pose.orientation.y: nan is not finite'),
    ('orientation.w', -math.inf, 'pose.orientation.w: -inf is not finite'),
])
def test_non_finite_pose_messages_are_refused(attr, value, message):
    msg = PoseStamped()
    part, comp = attr.split('.')
    setattr(getattr(msg.pose, part), comp, value)
    with raises(message):
        cv.pose_stamped_to_pose(msg)
    with raises(message):
        cv.pose_to_matrix(msg.pose)


def _pose_with(**changes):
    g = se3.exp([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    for (i, j), v in changes.get('entries', {}).items():
        g[i, j] = v
    return g


@pytest.mark.parametrize('g, message', [
    (_pose_with(entries={(0, 3): math.nan}), 'pose.position.x: nan is not finite'),
    (_pose_with(entries={(2, 3): -math.inf}), 'pose.position.z: -inf is not finite'),
    (_pose_with(entries={(1, 1): math.nan}), 'pose.orientation: rotation matrix has non-finite entries'),
    (_pose_with(entries={(0, 0): 1.5}), 'pose.orientation: rotation matrix is not orthonormal'),
    (np.diag([1.0, 1.0, -1.0, 1.0]), 'pose.orientation: rotation matrix is a reflection (det < 0)'),
    (_pose_with(entries={(3, 0): 1.0}), 'pose: last row [1.0, 0.0, 0.0, 1.0] is not [0, 0, 0, 1]'),
    (np.eye(3), 'pose: expected a 4x4 pose matrix, got shape (3, 3)'),
    ('pose', 'pose: expected a 4x4 pose matrix'),
])
def test_bad_pose_matrices_are_refused(g, message):
    with raises(message):
        cv.pose_msg(g)
    with raises(message):
        cv.pose_stamped(g, 1.0, 'map_ned')


def test_slightly_non_orthonormal_rotation_is_accepted():
    # An integrator's drift of 1e-9 is fine; the quaternion is the nearest unit one.
    g = se3.exp([0, 0, 0, 0.3, 0.2, 0.1])
    g[:3, :3] *= 1 + 1e-9
    q = cv.pose_to_pq(cv.pose_msg(g))[1]
    assert abs(np.linalg.norm(q) - 1) <= 1e-15


def test_bad_pose_messages():
    with raises('pose: expected a geometry_msgs/Pose, got Twist'):
        cv.pose_to_matrix(Twist())
    with raises('pose_stamped: expected a geometry_msgs/PoseStamped, got Pose'):
        cv.pose_stamped_to_pose(Pose())
    msg = cv.pose_stamped(np.eye(4), 1.0, 'map')
    with raises("header.frame_id: 'map' is not the expected frame 'map_ned'"):
        cv.pose_stamped_to_pose(msg, frame_id='map_ned')
    with raises("pose.position: expected 3 values, got shape (2,)"):
        cv.pose_msg_from_pq([1.0, 2.0], [0, 0, 0, 1.0])
    with raises('pose.position.y: nan is not finite'):
        cv.pose_msg_from_pq([1.0, math.nan, 0.0], [0, 0, 0, 1.0])
    with raises('pose.orientation: expected 4 values (x, y, z, w), got shape (3,)'):
        cv.pose_msg_from_pq([1.0, 2.0, 3.0], [0, 0, 1.0])


# ---------------------------------------------------------------------------------------------
# Odometry

def _odometry_arrays(seed=0):
    rng = np.random.default_rng(seed)
    g = se3.exp(rng.normal(size=6) * [30, 30, 30, 1, 1, 1])
    nu = rng.normal(size=6)
    L = rng.normal(size=(6, 6))
    return g, nu, L @ L.T, np.diag(rng.uniform(size=6))


def test_odometry_round_trip():
    g, nu, Cp, Ct = _odometry_arrays()
    msg = cv.odometry_from_state(g, nu, cv.time_from_ns(5_000_000_001), 'map_ned', 'base_link_frd', Cp, Ct)
    assert isinstance(msg, Odometry)
    assert (msg.header.frame_id, msg.child_frame_id) == ('map_ned', 'base_link_frd')
    d = cv.odometry_to_arrays(msg, world_frame='map_ned', body_frame='base_link_frd')
    np.testing.assert_array_equal(bits(d.nu), bits(nu))
    np.testing.assert_array_equal(bits(d.g[:3, 3]), bits(g[:3, 3]))
    np.testing.assert_allclose(d.g[:3, :3], g[:3, :3], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(bits(d.pose_covariance), bits(Cp))
    np.testing.assert_array_equal(bits(d.twist_covariance), bits(Ct))
    assert d.stamp_ns == 5_000_000_001
    g2, nu2 = cv.odometry_to_state(msg, world_frame='map_ned', body_frame='base_link_frd')
    np.testing.assert_array_equal(g2, d.g)
    np.testing.assert_array_equal(nu2, d.nu)
    # Arrays -> message -> arrays -> message: the second message equals the first except for
    # rounding of the quaternion (positions, twist and covariances identical).
    msg2 = cv.odometry_from_state(d.g, d.nu, msg.header.stamp, d.frame_id, d.child_frame_id,
                                  d.pose_covariance, d.twist_covariance)
    assert msg2.twist == msg.twist and msg2.pose.pose.position == msg.pose.pose.position
    np.testing.assert_array_equal(msg2.pose.covariance, msg.pose.covariance)
    # Survives serialisation (what goes on the wire).
    back = deserialize_message(serialize_message(msg), Odometry)
    np.testing.assert_array_equal(cv.odometry_to_arrays(back).nu, nu)


def test_odometry_defaults():
    g, nu, _, _ = _odometry_arrays(1)
    msg = cv.odometry_from_state(g, nu, 1.0)
    assert (msg.header.frame_id, msg.child_frame_id) == ('map_ned', 'base_link_frd')
    d = cv.odometry_to_arrays(msg)
    np.testing.assert_array_equal(d.pose_covariance, np.zeros((6, 6)))
    np.testing.assert_array_equal(d.twist_covariance, np.zeros((6, 6)))
    # 36 flat values are accepted as well as 6x6.
    msg = cv.odometry_from_state(g, nu, 1.0, pose_covariance=np.arange(36.0))
    np.testing.assert_array_equal(cv.odometry_to_arrays(msg).pose_covariance, np.arange(36.0).reshape(6, 6))


def test_bad_odometry():
    g, nu, Cp, _ = _odometry_arrays(2)
    bad_nu = nu.copy()
    bad_nu[5] = math.nan
    with raises('twist.twist.angular.z: nan is not finite'):
        cv.odometry_from_state(g, bad_nu, 1.0)
    bad_g = g.copy()
    bad_g[1, 3] = math.inf
    with raises('pose.pose.position.y: inf is not finite'):
        cv.odometry_from_state(bad_g, nu, 1.0)
    bad_C = Cp.copy()
    bad_C[1, 1] = math.nan
    with raises('pose.covariance[7]: nan is not finite'):
        cv.odometry_from_state(g, nu, 1.0, pose_covariance=bad_C)
    with raises('twist.covariance: expected a 6x6 covariance (or 36 values), got shape (6,)'):
        cv.odometry_from_state(g, nu, 1.0, twist_covariance=np.ones(6))
    with raises("child_frame_id: expected a non-empty frame id, got ''"):
        cv.odometry_from_state(g, nu, 1.0, child_frame_id='')

    msg = cv.odometry_from_state(g, nu, 1.0)
    with raises("header.frame_id: 'map_ned' is not the expected frame 'map'"):
        cv.odometry_to_state(msg, world_frame='map')
    with raises("child_frame_id: 'base_link_frd' is not the expected frame 'base_link'"):
        cv.odometry_to_state(msg, body_frame='base_link')
    msg.pose.pose.orientation.w *= 2.0
    with raises('pose.pose.orientation: quaternion norm'):
        cv.odometry_to_state(msg)
    msg = cv.odometry_from_state(g, nu, 1.0)
    msg.twist.twist.linear.y = math.nan
    with raises('twist.twist.linear.y: nan is not finite'):
        cv.odometry_to_state(msg)
    msg = cv.odometry_from_state(g, nu, 1.0)
    msg.twist.covariance[35] = math.inf
    with raises('twist.covariance[35]: inf is not finite'):
        cv.odometry_to_arrays(msg)
    msg = cv.odometry_from_state(g, nu, 1.0)
    msg.header.stamp.nanosec = 2_000_000_000
    with raises('header.stamp.nanosec: 2000000000 is not in [0, 1e9)'):
        cv.odometry_to_arrays(msg)
    with raises('odometry: expected a nav_msgs/Odometry, got Pose'):
        cv.odometry_to_state(Pose())


# ---------------------------------------------------------------------------------------------
# Path

def _stack(K, seed=0):
    rng = np.random.default_rng(seed)
    return se3.exp(rng.normal(size=(K, 6)) * [10, 10, 10, 1, 1, 1])


def test_path_round_trip():
    P = _stack(50)
    stamps = 10**9 + np.arange(50, dtype=np.int64) * 100_000_000
    msg = cv.path_to_msg(P, cv.time_from_ns(10**9), 'map_ned', stamps_ns=stamps)
    assert isinstance(msg, Path) and len(msg.poses) == 50
    assert all(p.header.frame_id == 'map_ned' for p in msg.poses)
    d = cv.path_to_arrays(msg, frame_id='map_ned')
    np.testing.assert_array_equal(d.stamps_ns, stamps)
    assert d.stamp_ns == 10**9 and d.frame_id == 'map_ned'
    np.testing.assert_array_equal(bits(d.poses[:, :3, 3]), bits(P[:, :3, 3]))
    np.testing.assert_allclose(d.poses, P, rtol=0, atol=1e-14)
    # Message -> arrays -> message gives the same message (up to quaternion rounding).
    msg2 = cv.path_to_msg(d.poses, msg.header.stamp, d.frame_id, stamps_ns=d.stamps_ns)
    for a, b in zip(msg.poses, msg2.poses):
        assert a.header == b.header and a.pose.position == b.pose.position


def test_path_stamps_variants():
    P = _stack(3, 1)
    d = cv.path_to_arrays(cv.path_to_msg(P, 2.0))
    np.testing.assert_array_equal(d.stamps_ns, [2 * 10**9] * 3)            # default: the header stamp
    d = cv.path_to_arrays(cv.path_to_msg(P, 2.0, stamps=[2.0, 2.5, 3.0]))
    np.testing.assert_array_equal(d.stamps_ns, [2_000_000_000, 2_500_000_000, 3_000_000_000])
    # The planner passes np.round(...) floats as nanoseconds.
    d = cv.path_to_arrays(cv.path_to_msg(P, 2.0, stamps_ns=np.round(np.array([2.0, 2.1, 2.2]) * 1e9)))
    np.testing.assert_array_equal(d.stamps_ns, [2_000_000_000, 2_100_000_000, 2_200_000_000])
    empty = cv.path_to_arrays(cv.path_to_msg(np.zeros((0, 4, 4)), 1.0))
    assert empty.poses.shape == (0, 4, 4) and empty.stamps_ns.shape == (0,)


def test_bad_paths():
    P = _stack(4, 2)
    with raises('poses: expected a stack of 4x4 poses (K, 4, 4), got shape (4, 4)'):
        cv.path_to_msg(P[0], 1.0)
    bad = P.copy()
    bad[2, 1, 3] = math.nan
    with raises('poses[2].pose.position.y: nan is not finite'):
        cv.path_to_msg(bad, 1.0)
    with raises('poses.header.stamp: expected 4 stamps, got shape (3,)'):
        cv.path_to_msg(P, 1.0, stamps_ns=[1, 2, 3])
    with raises('poses.header.stamp: give stamps_ns or stamps (seconds), not both'):
        cv.path_to_msg(P, 1.0, stamps_ns=[1, 2, 3, 4], stamps=[1.0, 2, 3, 4])
    with raises('poses.header.stamp[1]: expected integer nanoseconds, got 1.5'):
        cv.path_to_msg(P, 1.0, stamps_ns=[1, 1.5, 3, 4])
    with raises('poses[3].header.stamp: -4 ns is negative'):
        cv.path_to_msg(P, 1.0, stamps_ns=[1, 2, 3, -4])
    with raises('poses.header.stamp[0]: nan is not finite'):
        cv.path_to_msg(P, 1.0, stamps=[math.nan, 2, 3, 4])

    msg = cv.path_to_msg(P, 1.0, 'map_ned')
    with raises("header.frame_id: 'map_ned' is not the expected frame 'map'"):
        cv.path_to_arrays(msg, frame_id='map')
    msg.poses[1].header.frame_id = 'map'
    with raises("poses[1].header.frame_id: 'map' is not the path frame 'map_ned'"):
        cv.path_to_arrays(msg)
    msg = cv.path_to_msg(P, 1.0, 'map_ned')
    msg.poses[3].pose.orientation.w = 3.0
    with raises('poses[3].pose.orientation: quaternion norm'):
        cv.path_to_arrays(msg)
    msg = cv.path_to_msg(P, 1.0, 'map_ned')
    msg.poses[0].header.frame_id = ''                                        # empty inherits
    assert cv.path_to_arrays(msg).poses.shape == (4, 4, 4)
    with raises('path: expected a nav_msgs/Path, got Odometry'):
        cv.path_to_arrays(Odometry())


# ---------------------------------------------------------------------------------------------
# The planner's reference (MultiDOFJointTrajectory)

def _reference(K=40, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(K) * 0.05
    return t, _stack(K, seed), rng.normal(size=(K, 6)), rng.normal(size=(K, 6))


def test_reference_round_trip():
    t, P, V, Vd = _reference()
    msg = cv.reference_to_msg(t, P, V, Vd, cv.time_from_ns(3 * 10**9), 'map_ned', 'base_link_frd')
    assert isinstance(msg, MultiDOFJointTrajectory)
    assert list(msg.joint_names) == ['base_link_frd'] and len(msg.points) == len(t)
    pt = msg.points[1]
    assert (pt.time_from_start.sec, pt.time_from_start.nanosec) == (0, 50_000_000)
    assert isinstance(pt.transforms[0], Transform)
    d = cv.reference_to_arrays(msg, frame_id='map_ned', joint_name='base_link_frd')
    np.testing.assert_array_equal(bits(d.V), bits(V))
    np.testing.assert_array_equal(bits(d.V_dot), bits(Vd))
    np.testing.assert_array_equal(bits(d.poses[:, :3, 3]), bits(P[:, :3, 3]))
    np.testing.assert_allclose(d.poses, P, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(d.t_ns, np.round(t * 1e9).astype(np.int64))
    np.testing.assert_allclose(d.t, t, rtol=0, atol=5e-10)                # quantised to the ns
    assert d.stamp_ns == 3 * 10**9 and d.frame_id == 'map_ned' and d.joint_name == 'base_link_frd'
    # Message -> arrays -> message: identical times, velocities, accelerations, translations.
    msg2 = cv.reference_to_msg(d.t, d.poses, d.V, d.V_dot, msg.header.stamp, d.frame_id, d.joint_name)
    for a, b in zip(msg.points, msg2.points):
        assert a.time_from_start == b.time_from_start
        assert a.velocities == b.velocities and a.accelerations == b.accelerations
        assert a.transforms[0].translation == b.transforms[0].translation
    back = deserialize_message(serialize_message(msg), MultiDOFJointTrajectory)
    np.testing.assert_array_equal(cv.reference_to_arrays(back).V, V)


def test_bad_references_to_msg():
    t, P, V, Vd = _reference(5)
    with raises('points[3].time_from_start: 0.1 s is not after the previous point'):
        cv.reference_to_msg(np.array([0.0, 0.05, 0.1, 0.1, 0.2]), P, V, Vd, 1.0)
    with raises('points[0].time_from_start: nan is not finite'):
        cv.reference_to_msg(np.array([math.nan, 0.05, 0.1, 0.15, 0.2]), P, V, Vd, 1.0)
    with raises('points.velocities: expected (5, 6) twists, got shape (4, 6)'):
        cv.reference_to_msg(t, P, V[:4], Vd, 1.0)
    with raises('points.transforms: expected (5, 4, 4) poses, got shape (5, 3, 3)'):
        cv.reference_to_msg(t, P[:, :3, :3], V, Vd, 1.0)
    with raises('points.time_from_start: expected a 1-D array of times, got shape ()'):
        cv.reference_to_msg(0.0, P, V, Vd, 1.0)
    bad = V.copy()
    bad[2, 3] = math.inf
    with raises('points[2].velocities[0].angular.x: inf is not finite'):
        cv.reference_to_msg(t, P, bad, Vd, 1.0)
    bad = Vd.copy()
    bad[4, 0] = math.nan
    with raises('points[4].accelerations[0].linear.x: nan is not finite'):
        cv.reference_to_msg(t, P, V, bad, 1.0)
    bad = P.copy()
    bad[1, 0, 3] = math.nan
    with raises('points[1].transforms[0].translation.x: nan is not finite'):
        cv.reference_to_msg(t, bad, V, Vd, 1.0)
    bad = P.copy()
    bad[1, :3, :3] *= 2.0
    with raises('points[1].transforms[0].rotation: rotation matrix is not orthonormal'):
        cv.reference_to_msg(t, bad, V, Vd, 1.0)
    with raises("joint_names[0]: expected a non-empty frame id, got ''"):
        cv.reference_to_msg(t, P, V, Vd, 1.0, joint_name='')


def test_bad_references_from_msg():
    t, P, V, Vd = _reference(5)

    def fresh():
        return cv.reference_to_msg(t, P, V, Vd, 1.0, 'map_ned', 'base_link_frd')

    with raises("header.frame_id: 'map_ned' is not the expected frame 'map'"):
        cv.reference_to_arrays(fresh(), frame_id='map')
    with raises("joint_names[0]: 'base_link_frd' is not the expected frame 'base_link'"):
        cv.reference_to_arrays(fresh(), joint_name='base_link')
    msg = fresh()
    msg.joint_names = ['a', 'b']
    with raises("joint_names: expected exactly one joint (the body), got ['a', 'b']"):
        cv.reference_to_arrays(msg)
    msg = fresh()
    msg.points[2].velocities = []
    with raises('points[2].velocities: expected 1 entry (one joint), got 0'):
        cv.reference_to_arrays(msg)
    msg = fresh()
    msg.points[1].transforms = [Transform(), Transform()]
    with raises('points[1].transforms: expected 1 entry (one joint), got 2'):
        cv.reference_to_arrays(msg)
    msg = fresh()
    msg.points[3].time_from_start = Duration(sec=0, nanosec=50_000_000)
    with raises('points[3].time_from_start: 0.05 s is not after points[2] (0.1 s)'):
        cv.reference_to_arrays(msg)
    msg = fresh()
    msg.points[0].transforms[0].rotation.w = 0.5
    msg.points[0].transforms[0].rotation.x = 0.0
    msg.points[0].transforms[0].rotation.y = 0.0
    msg.points[0].transforms[0].rotation.z = 0.0
    with raises('points[0].transforms[0].rotation: quaternion norm 0.5 is not 1 (tolerance 1e-6)'):
        cv.reference_to_arrays(msg)
    msg = fresh()
    msg.points[4].transforms[0].translation.z = math.nan
    with raises('points[4].transforms[0].translation.z: nan is not finite'):
        cv.reference_to_arrays(msg)
    msg = fresh()
    msg.points[1].accelerations[0].angular.y = -math.inf
    with raises('points[1].accelerations[0].angular.y: -inf is not finite'):
        cv.reference_to_arrays(msg)
    with raises('reference: expected a trajectory_msgs/MultiDOFJointTrajectory, got Path'):
        cv.reference_to_arrays(Path())


def test_stamp_lead_refusal_judges_nothing_before_the_clock_and_refuses_beyond_the_limit():
    lead = 1_000_000_000
    for stamp in (1, 10**18):
        assert cv.stamp_lead_refusal(stamp, 0, lead) is None             # no clock yet: cannot be judged
    now = 5_000_000_000
    assert cv.stamp_lead_refusal(now + lead, now, lead) is None        # exactly at the limit: taken
    why = cv.stamp_lead_refusal(now + lead + 1, now, lead)
    assert why.startswith('stamp ahead of the clock: ') and 'allowed 1 s' in why
