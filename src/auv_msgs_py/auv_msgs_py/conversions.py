"""numpy <-> ROS 2 messages: the one place where arrays meet the wire (``CONVENTIONS.md``).

Arrays are float64 in the suite's conventions: a pose is a 4x4 matrix ``g`` (body-to-world,
position in the world frame), a twist ``nu = [u, v, w, p, q, r]`` and an acceleration are body-frame
6-vectors (linear first), a wrench ``tau = [X, Y, Z, K, M, N]``.  Messages carry the same numbers
(``geometry_msgs/Twist.linear`` = ``(u, v, w)``, ...); frames are named by the frame ids, never
converted here (see ``frames`` for ENU/FLU).

Validation, both ways: every value must be finite, quaternions must be unit (normalised when
``|1 - |q|| <= 1e-6``, refused beyond), rotation matrices orthonormal, stamped messages must carry
the expected frame id when one is given.  A bad value raises :class:`ConversionError` whose message
starts with the message field it concerns, e.g.
``pose.orientation: quaternion norm 0.5 is not 1 (tolerance 1e-6)`` or
``twist.linear.x: nan is not finite``.

Round trips: vectors and positions are bit-for-bit; rotations go through a quaternion and back
to about 1e-15; times are quantised to the message's nanoseconds (integer nanoseconds round-trip
exactly).  Time stamps are accepted as ``builtin_interfaces/Time`` messages, ``rclpy.time.Time``
objects or float seconds; readers return integer nanoseconds (exact) where a stamp is returned.
"""

from __future__ import annotations

import math
import numbers
from typing import NamedTuple

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import (
    Accel,
    AccelStamped,
    Point,
    Pose,
    PoseStamped,
    Quaternion,
    Transform,
    Twist,
    TwistStamped,
    Vector3,
    Wrench,
    WrenchStamped,
)
from nav_msgs.msg import Odometry, Path
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from auv_msgs_py import se3
from auv_msgs_py.frames import BODY_FRAME_ID, WORLD_FRAME_ID
from auv_msgs_py.inputs import excerpt

__all__ = [
    'ConversionError', 'QUATERNION_TOLERANCE', 'GOAL_QUATERNION_TOLERANCE', 'ROTATION_TOLERANCE', 'NS_PER_S',
    # time
    'seconds_to_ns', 'ns_to_seconds', 'time_from_ns', 'time_from_seconds', 'stamp_to_ns', 'stamp_to_seconds',
    'stamp_lead_refusal',
    'duration_from_ns', 'duration_from_seconds', 'duration_to_ns', 'duration_to_seconds', 'clock_msg',
    'header_msg',
    # vectors and poses
    'twist_msg', 'accel_msg', 'wrench_msg', 'twist_stamped', 'accel_stamped', 'wrench_stamped',
    'twist_to_array', 'accel_to_array', 'wrench_to_array',
    'pose_msg', 'pose_msg_from_pq', 'pose_stamped', 'pose_to_matrix', 'pose_to_pq', 'pose_stamped_to_pose',
    'Stamped', 'read_stamped',
    # composite messages
    'OdometryData', 'odometry_from_state', 'odometry_to_state', 'odometry_to_arrays',
    'PathData', 'path_to_msg', 'path_to_arrays',
    'ReferenceData', 'reference_to_msg', 'reference_to_arrays',
]

NS_PER_S = 1_000_000_000
#: Largest accepted ``|1 - |q||`` of an incoming quaternion (normalised below, refused above).
QUATERNION_TOLERANCE = 1e-6
#: The same for a goal a person typed (``ros2 topic pub ... orientation: {z: 0.7071, w: 0.7071}`` has
#: ``|q| = 0.99998``): normalised within 1e-3, refused beyond.
GOAL_QUATERNION_TOLERANCE = 1e-3
#: Largest accepted ``max |R^T R - I|`` of an outgoing rotation matrix.
ROTATION_TOLERANCE = 1e-6
_INT32_MAX = 2**31 - 1

_XYZ = ('x', 'y', 'z')
_QUAT = ('x', 'y', 'z', 'w')


class ConversionError(ValueError):
    """A value that cannot cross the wire; the message starts with the field it concerns."""


# ---------------------------------------------------------------------------------------------
# Checks

def _fmt(x: float) -> str:
    return f'{x:.9g}'


def _fmt_tol(x: float) -> str:
    """``1e-06`` -> ``1e-6``."""
    mantissa, exponent = f'{x:.0e}'.split('e')
    return f'{mantissa}e{int(exponent)}'


def _finite_scalar(x, field: str) -> float:
    if isinstance(x, bool) or not isinstance(x, numbers.Real):
        raise ConversionError(f'{field}: expected a real number, got {type(x).__name__}')
    x = float(x)
    if not math.isfinite(x):
        raise ConversionError(f'{field}: {x} is not finite')
    return x


def _array(x, shape: tuple[int, ...], field: str, what: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConversionError(f'{field}: expected {what}, got {type(x).__name__} ({exc})') from None
    if a.shape != shape:
        raise ConversionError(f'{field}: expected {what}, got shape {a.shape}')
    return a


def _check_finite(a: np.ndarray, names: list[str]) -> None:
    """Raise for the first non-finite entry of the flat array ``a``, naming ``names[i]``."""
    bad = ~np.isfinite(a.ravel())
    if bad.any():
        i = int(np.argmax(bad))
        raise ConversionError(f'{names[i]}: {a.ravel()[i]} is not finite')


def _vector_names(field: str, parts: tuple[str, str]) -> list[str]:
    return [f'{field}.{p}.{c}' for p in parts for c in _XYZ]


def _check_frame(actual: str, expected: str | None, field: str) -> str:
    if expected is not None and actual != expected:
        raise ConversionError(f'{field}: {excerpt(actual)} is not the expected frame {excerpt(expected)}')
    return actual


def _frame_id(frame_id, field: str) -> str:
    if not isinstance(frame_id, str) or not frame_id:
        raise ConversionError(f'{field}: expected a non-empty frame id, got {excerpt(frame_id)}')
    return frame_id


# ---------------------------------------------------------------------------------------------
# Time

def seconds_to_ns(t, field: str = 'stamp') -> int:
    """Float seconds -> integer nanoseconds, rounded to the nearest nanosecond."""
    t = _finite_scalar(t, field)
    s = math.floor(t)
    n = round((t - s) * NS_PER_S)   # t - floor(t) is exact in floating point
    return int(s) * NS_PER_S + int(n)


def ns_to_seconds(ns: int) -> float:
    """Integer nanoseconds -> float seconds (the float nearest to ``ns * 1e-9`` up to one rounding)."""
    s, n = divmod(int(ns), NS_PER_S)
    return s + n / NS_PER_S


def _int_ns(ns, field: str) -> int:
    """Integer nanoseconds from an int or an integral float (e.g. the result of ``np.round``)."""
    if isinstance(ns, bool) or not isinstance(ns, numbers.Real):
        raise ConversionError(f'{field}: expected integer nanoseconds, got {type(ns).__name__}')
    if isinstance(ns, numbers.Integral):
        return int(ns)
    x = float(ns)
    if not (math.isfinite(x) and x.is_integer()):
        raise ConversionError(f'{field}: expected integer nanoseconds, got {excerpt(x)}')
    return int(x)


def time_from_ns(ns, field: str = 'stamp') -> Time:
    """``builtin_interfaces/Time`` from integer nanoseconds ``>= 0``."""
    ns = _int_ns(ns, field)
    if ns < 0:
        raise ConversionError(f'{field}: {ns} ns is negative (ROS time starts at 0)')
    sec, nanosec = divmod(ns, NS_PER_S)
    if sec > _INT32_MAX:
        raise ConversionError(f'{field}: {ns} ns is beyond the int32 seconds of builtin_interfaces/Time')
    return Time(sec=sec, nanosec=nanosec)


def time_from_seconds(t, field: str = 'stamp') -> Time:
    """``builtin_interfaces/Time`` from float seconds ``>= 0`` (rounded to the nanosecond)."""
    return time_from_ns(seconds_to_ns(t, field), field)


def _time_parts(msg, field: str) -> tuple[int, int]:
    sec, nanosec = getattr(msg, 'sec', None), getattr(msg, 'nanosec', None)
    if not isinstance(sec, int) or not isinstance(nanosec, int):
        raise ConversionError(f'{field}: expected a builtin_interfaces Time or Duration, got {type(msg).__name__}')
    if not 0 <= nanosec < NS_PER_S:
        raise ConversionError(f'{field}.nanosec: {nanosec} is not in [0, 1e9)')
    return sec, nanosec


def stamp_to_ns(msg: Time, field: str = 'header.stamp') -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time`` (exact)."""
    sec, nanosec = _time_parts(msg, field)
    if sec < 0:
        raise ConversionError(f'{field}.sec: {sec} is negative')
    return sec * NS_PER_S + nanosec


def stamp_lead_refusal(stamp_ns: int, now_ns: int, max_lead_ns: int) -> str | None:
    """Why a message stamped ``stamp_ns`` must be dropped as being from the future, or ``None``.

    ``now_ns`` is the receiving node's clock (0: no clock yet, e.g. sim time before the first ``/clock``:
    nothing can be judged then).  A stamp more than ``max_lead_ns`` ahead of it is refused: taken, it
    would make every later message look like it goes backwards.  The reason starts with a fixed
    phrase before its ``:`` (the diagnostics count drops by it).
    """
    if now_ns <= 0 or stamp_ns - now_ns <= max_lead_ns:
        return None
    return (f'stamp ahead of the clock: {stamp_ns} ns is {(stamp_ns - now_ns) * 1e-9:.3f} s after the clock '
            f'({now_ns} ns; allowed {max_lead_ns * 1e-9:g} s)')


def stamp_to_seconds(msg: Time, field: str = 'header.stamp') -> float:
    """Float seconds of a ``builtin_interfaces/Time``."""
    return ns_to_seconds(stamp_to_ns(msg, field))


def duration_from_ns(ns, field: str = 'duration') -> Duration:
    """``builtin_interfaces/Duration`` from integer nanoseconds (may be negative)."""
    sec, nanosec = divmod(_int_ns(ns, field), NS_PER_S)   # floor division: nanosec in [0, 1e9) as the message wants
    if not -_INT32_MAX - 1 <= sec <= _INT32_MAX:
        raise ConversionError(f'{field}: {ns} ns is beyond the int32 seconds of builtin_interfaces/Duration')
    return Duration(sec=sec, nanosec=nanosec)


def duration_from_seconds(t, field: str = 'duration') -> Duration:
    """``builtin_interfaces/Duration`` from float seconds (rounded to the nanosecond)."""
    return duration_from_ns(seconds_to_ns(t, field), field)


def duration_to_ns(msg: Duration, field: str = 'duration') -> int:
    sec, nanosec = _time_parts(msg, field)
    return sec * NS_PER_S + nanosec


def duration_to_seconds(msg: Duration, field: str = 'duration') -> float:
    return ns_to_seconds(duration_to_ns(msg, field))


def _as_time(stamp, field: str = 'header.stamp') -> Time:
    """A ``Time`` from a Time message, an ``rclpy.time.Time`` (``.to_msg()``) or float seconds."""
    if isinstance(stamp, Time):
        stamp_to_ns(stamp, field)   # validates
        return Time(sec=stamp.sec, nanosec=stamp.nanosec)
    if hasattr(stamp, 'to_msg') and hasattr(stamp, 'nanoseconds'):
        return time_from_ns(stamp.nanoseconds, field)
    if isinstance(stamp, numbers.Real) and not isinstance(stamp, bool):
        return time_from_seconds(stamp, field)
    raise ConversionError(f'{field}: expected a builtin_interfaces/Time, rclpy Time or float seconds, '
                          f'got {type(stamp).__name__}')


def header_msg(stamp, frame_id: str, field: str = 'header') -> Header:
    """``std_msgs/Header`` with a validated stamp and a non-empty frame id."""
    return Header(stamp=_as_time(stamp, f'{field}.stamp'), frame_id=_frame_id(frame_id, f'{field}.frame_id'))


def clock_msg(stamp) -> Clock:
    """``rosgraph_msgs/Clock`` for ``/clock``."""
    return Clock(clock=_as_time(stamp, 'clock'))


# ---------------------------------------------------------------------------------------------
# 6-vectors: twist, acceleration, wrench

_KINDS = {
    # kind: (message class, stamped class, stamped field, (part names), description)
    'twist': (Twist, TwistStamped, 'twist', ('linear', 'angular'), 'a twist (u, v, w, p, q, r)'),
    'accel': (Accel, AccelStamped, 'accel', ('linear', 'angular'), 'an acceleration (6 values)'),
    'wrench': (Wrench, WrenchStamped, 'wrench', ('force', 'torque'), 'a wrench (X, Y, Z, K, M, N)'),
}


def _six_to_msg(kind: str, values, field: str):
    cls, _, _, parts, what = _KINDS[kind]
    a = _array(values, (6,), field, f'{what}: 6 values')
    _check_finite(a, _vector_names(field, parts))
    x = a.tolist()
    return cls(**{parts[0]: Vector3(x=x[0], y=x[1], z=x[2]), parts[1]: Vector3(x=x[3], y=x[4], z=x[5])})


def _six_from_msg(kind: str, msg, field: str, frame_id: str | None) -> np.ndarray:
    cls, stamped_cls, stamped_field, parts, _ = _KINDS[kind]
    if isinstance(msg, stamped_cls):
        _check_frame(msg.header.frame_id, frame_id, 'header.frame_id')
        msg = getattr(msg, stamped_field)
    elif not isinstance(msg, cls):
        raise ConversionError(f'{field}: expected {cls.__name__} or {stamped_cls.__name__}, '
                              f'got {type(msg).__name__}')
    elif frame_id is not None:
        raise ConversionError(f'{field}: a bare {cls.__name__} has no frame id to check against {excerpt(frame_id)}')
    a, b = getattr(msg, parts[0]), getattr(msg, parts[1])
    out = np.array([a.x, a.y, a.z, b.x, b.y, b.z], dtype=float)
    _check_finite(out, _vector_names(field, parts))
    return out


def twist_msg(nu) -> Twist:
    """``geometry_msgs/Twist`` of a body twist ``nu`` (6,): linear = (u, v, w), angular = (p, q, r)."""
    return _six_to_msg('twist', nu, 'twist')


def accel_msg(nu_dot) -> Accel:
    """``geometry_msgs/Accel`` of a body acceleration (6,) (``V*dot`` of the planner)."""
    return _six_to_msg('accel', nu_dot, 'accel')


def wrench_msg(tau) -> Wrench:
    """``geometry_msgs/Wrench`` of a body wrench ``tau`` (6,): force = (X, Y, Z), torque = (K, M, N)."""
    return _six_to_msg('wrench', tau, 'wrench')


def twist_stamped(nu, stamp, frame_id: str = BODY_FRAME_ID) -> TwistStamped:
    """``geometry_msgs/TwistStamped`` (body twist; frame id = the body frame)."""
    return TwistStamped(header=header_msg(stamp, frame_id), twist=_six_to_msg('twist', nu, 'twist'))


def accel_stamped(nu_dot, stamp, frame_id: str = BODY_FRAME_ID) -> AccelStamped:
    """``geometry_msgs/AccelStamped`` (body acceleration)."""
    return AccelStamped(header=header_msg(stamp, frame_id), accel=_six_to_msg('accel', nu_dot, 'accel'))


def wrench_stamped(tau, stamp, frame_id: str = BODY_FRAME_ID) -> WrenchStamped:
    """``geometry_msgs/WrenchStamped`` (body wrench)."""
    return WrenchStamped(header=header_msg(stamp, frame_id), wrench=_six_to_msg('wrench', tau, 'wrench'))


def twist_to_array(msg, frame_id: str | None = None, field: str = 'twist') -> np.ndarray:
    """``nu`` (6,) of a ``Twist`` or ``TwistStamped`` (whose frame id must be ``frame_id`` if given)."""
    return _six_from_msg('twist', msg, field, frame_id)


def accel_to_array(msg, frame_id: str | None = None, field: str = 'accel') -> np.ndarray:
    """(6,) of an ``Accel`` or ``AccelStamped``."""
    return _six_from_msg('accel', msg, field, frame_id)


def wrench_to_array(msg, frame_id: str | None = None, field: str = 'wrench') -> np.ndarray:
    """``tau`` (6,) of a ``Wrench`` or ``WrenchStamped``."""
    return _six_from_msg('wrench', msg, field, frame_id)


# ---------------------------------------------------------------------------------------------
# Poses

def _check_pose_matrix(g, field: str, pos: str = 'position', rot: str = 'orientation') -> np.ndarray:
    g = _array(g, (4, 4), field, 'a 4x4 pose matrix')
    _check_finite(g[:3, 3], [f'{field}.{pos}.{c}' for c in _XYZ])
    R = g[:3, :3]
    if not np.isfinite(R).all():
        raise ConversionError(f'{field}.{rot}: rotation matrix has non-finite entries')
    if not np.array_equal(g[3], [0.0, 0.0, 0.0, 1.0]):
        raise ConversionError(f'{field}: last row {g[3].tolist()} is not [0, 0, 0, 1]')
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > ROTATION_TOLERANCE:
        raise ConversionError(f'{field}.{rot}: rotation matrix is not orthonormal '
                              f'(max |R^T R - I| = {_fmt(err)}, tolerance {_fmt_tol(ROTATION_TOLERANCE)})')
    if np.linalg.det(R) < 0.0:
        raise ConversionError(f'{field}.{rot}: rotation matrix is a reflection (det < 0)')
    return g


def _pose_from_pq(p: np.ndarray, q: np.ndarray) -> Pose:
    p, q = p.tolist(), q.tolist()
    return Pose(position=Point(x=p[0], y=p[1], z=p[2]), orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))


def _unit_quaternion(q: np.ndarray, field: str, tolerance: float = QUATERNION_TOLERANCE) -> np.ndarray:
    _check_finite(q, [f'{field}.{c}' for c in _QUAT])
    n = float(np.sqrt(q @ q))
    if not abs(1.0 - n) <= tolerance:
        raise ConversionError(f'{field}: quaternion norm {_fmt(n)} is not 1 (tolerance {_fmt_tol(tolerance)}): '
                              f'(x, y, z, w) = ({", ".join(_fmt(float(c)) for c in q)})')
    return q if n == 1.0 else q / n


def pose_msg(g, field: str = 'pose') -> Pose:
    """``geometry_msgs/Pose`` of a 4x4 pose (quaternion ``(x, y, z, w)`` with ``w >= 0``)."""
    g = _check_pose_matrix(g, field)
    return _pose_from_pq(g[:3, 3], se3.rotmat_to_quat(g[:3, :3]))


def pose_msg_from_pq(position, quaternion, field: str = 'pose') -> Pose:
    """``geometry_msgs/Pose`` of a position (3,) and a unit quaternion (4,) ``(x, y, z, w)``."""
    p = _array(position, (3,), f'{field}.position', '3 values')
    _check_finite(p, [f'{field}.position.{c}' for c in _XYZ])
    q = _unit_quaternion(_array(quaternion, (4,), f'{field}.orientation', '4 values (x, y, z, w)'),
                         f'{field}.orientation')
    return _pose_from_pq(p, q)


def pose_stamped(g, stamp, frame_id: str = WORLD_FRAME_ID) -> PoseStamped:
    """``geometry_msgs/PoseStamped`` of a 4x4 pose in ``frame_id``."""
    return PoseStamped(header=header_msg(stamp, frame_id), pose=pose_msg(g, 'pose'))


def _pq(p, o, field: str, pos: str, rot: str, tolerance: float = QUATERNION_TOLERANCE
        ) -> tuple[np.ndarray, np.ndarray]:
    position = np.array([p.x, p.y, p.z], dtype=float)
    _check_finite(position, [f'{field}.{pos}.{c}' for c in _XYZ])
    q = _unit_quaternion(np.array([o.x, o.y, o.z, o.w], dtype=float), f'{field}.{rot}', tolerance)
    return position, q


def pose_to_pq(msg: Pose, field: str = 'pose', quaternion_tolerance: float = QUATERNION_TOLERANCE
               ) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) and unit quaternion (4,) of a ``Pose`` (normalised within ``quaternion_tolerance``)."""
    if not isinstance(msg, Pose):
        raise ConversionError(f'{field}: expected a geometry_msgs/Pose, got {type(msg).__name__}')
    return _pq(msg.position, msg.orientation, field, 'position', 'orientation', quaternion_tolerance)


def pose_to_matrix(msg: Pose, field: str = 'pose', quaternion_tolerance: float = QUATERNION_TOLERANCE) -> np.ndarray:
    """4x4 pose of a ``geometry_msgs/Pose``."""
    p, q = pose_to_pq(msg, field, quaternion_tolerance)
    return se3.make_pose(se3.quat_to_rotmat(q), p)


def pose_stamped_to_pose(msg: PoseStamped, frame_id: str | None = None,
                         quaternion_tolerance: float = QUATERNION_TOLERANCE) -> np.ndarray:
    """4x4 pose of a ``PoseStamped`` whose frame id must be ``frame_id`` (when given); a quaternion within
    ``quaternion_tolerance`` of unit norm is normalised (:data:`GOAL_QUATERNION_TOLERANCE` for typed goals)."""
    if not isinstance(msg, PoseStamped):
        raise ConversionError(f'pose_stamped: expected a geometry_msgs/PoseStamped, got {type(msg).__name__}')
    _check_frame(msg.header.frame_id, frame_id, 'header.frame_id')
    return pose_to_matrix(msg.pose, 'pose', quaternion_tolerance)


class Stamped(NamedTuple):
    """A stamped value read from a message: ``value`` (4x4 pose or (6,) vector), stamp, frame id."""

    value: np.ndarray
    stamp_ns: int
    frame_id: str


def read_stamped(msg, frame_id: str | None = None) -> Stamped:
    """Value, stamp (ns) and frame id of a ``PoseStamped``, ``TwistStamped``, ``AccelStamped`` or
    ``WrenchStamped``; the frame id must be ``frame_id`` when given."""
    if isinstance(msg, PoseStamped):
        value = pose_stamped_to_pose(msg, frame_id)
    elif isinstance(msg, TwistStamped):
        value = twist_to_array(msg, frame_id)
    elif isinstance(msg, AccelStamped):
        value = accel_to_array(msg, frame_id)
    elif isinstance(msg, WrenchStamped):
        value = wrench_to_array(msg, frame_id)
    else:
        raise ConversionError(f'message: expected a Pose/Twist/Accel/WrenchStamped, got {type(msg).__name__}')
    return Stamped(value, stamp_to_ns(msg.header.stamp), msg.header.frame_id)


# ---------------------------------------------------------------------------------------------
# Odometry

class OdometryData(NamedTuple):
    """``nav_msgs/Odometry`` as arrays: pose ``g`` (4,4) of ``child_frame_id`` in ``frame_id``,
    body twist ``nu`` (6,), covariances (6,6) (zeros when unset), stamp in ns."""

    g: np.ndarray
    nu: np.ndarray
    stamp_ns: int
    frame_id: str
    child_frame_id: str
    pose_covariance: np.ndarray
    twist_covariance: np.ndarray


def _covariance(C, field: str) -> np.ndarray:
    if C is None:
        return np.zeros(36)
    a = np.asarray(C, dtype=float)
    if a.shape not in ((6, 6), (36,)):
        raise ConversionError(f'{field}: expected a 6x6 covariance (or 36 values), got shape {a.shape}')
    a = a.reshape(36)
    _check_finite(a, [f'{field}[{i}]' for i in range(36)])
    return a


def odometry_from_state(g, nu, stamp, frame_id: str = WORLD_FRAME_ID, child_frame_id: str = BODY_FRAME_ID,
                        pose_covariance=None, twist_covariance=None) -> Odometry:
    """``nav_msgs/Odometry``: pose of ``child_frame_id`` in ``frame_id``, twist ``nu`` in the body frame.

    ``g`` (4,4), ``nu`` (6,), covariances (6,6) or (36,) in ROS order (x, y, z, rot x, rot y, rot z),
    zeros when omitted.
    """
    msg = Odometry(header=header_msg(stamp, frame_id),
                   child_frame_id=_frame_id(child_frame_id, 'child_frame_id'))
    msg.pose.pose = pose_msg(g, 'pose.pose')
    msg.twist.twist = _six_to_msg('twist', nu, 'twist.twist')
    msg.pose.covariance = _covariance(pose_covariance, 'pose.covariance')
    msg.twist.covariance = _covariance(twist_covariance, 'twist.covariance')
    return msg


def odometry_to_arrays(msg: Odometry, world_frame: str | None = None,
                       body_frame: str | None = None) -> OdometryData:
    """All of a ``nav_msgs/Odometry`` as arrays; frame ids checked against the given ones."""
    if not isinstance(msg, Odometry):
        raise ConversionError(f'odometry: expected a nav_msgs/Odometry, got {type(msg).__name__}')
    _check_frame(msg.header.frame_id, world_frame, 'header.frame_id')
    _check_frame(msg.child_frame_id, body_frame, 'child_frame_id')
    g = pose_to_matrix(msg.pose.pose, 'pose.pose')
    nu = _six_from_msg('twist', msg.twist.twist, 'twist.twist', None)
    pc = np.array(msg.pose.covariance, dtype=float)
    tc = np.array(msg.twist.covariance, dtype=float)
    _check_finite(pc, [f'pose.covariance[{i}]' for i in range(36)])
    _check_finite(tc, [f'twist.covariance[{i}]' for i in range(36)])
    return OdometryData(g, nu, stamp_to_ns(msg.header.stamp), msg.header.frame_id, msg.child_frame_id,
                        pc.reshape(6, 6), tc.reshape(6, 6))


def odometry_to_state(msg: Odometry, world_frame: str | None = None,
                      body_frame: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(g (4,4), nu (6,))`` of a ``nav_msgs/Odometry``."""
    d = odometry_to_arrays(msg, world_frame, body_frame)
    return d.g, d.nu


# ---------------------------------------------------------------------------------------------
# Path

class PathData(NamedTuple):
    """``nav_msgs/Path`` as arrays: poses (K,4,4), per-pose stamps (K,) int64 ns, header stamp, frame."""

    poses: np.ndarray
    stamps_ns: np.ndarray
    stamp_ns: int
    frame_id: str


def _stamps_ns(stamps_ns, stamps, K: int, default_ns: int, field: str) -> list[int]:
    if stamps_ns is not None and stamps is not None:
        raise ConversionError(f'{field}: give stamps_ns or stamps (seconds), not both')
    if stamps_ns is None and stamps is None:
        return [default_ns] * K
    if stamps_ns is not None:
        a = np.asarray(stamps_ns)
        if a.shape != (K,):
            raise ConversionError(f'{field}: expected {K} stamps, got shape {a.shape}')
        return [_int_ns(x, f'{field}[{i}]') for i, x in enumerate(a.tolist())]
    a = np.asarray(stamps, dtype=float)
    if a.shape != (K,):
        raise ConversionError(f'{field}: expected {K} stamps, got shape {a.shape}')
    return [seconds_to_ns(x, f'{field}[{i}]') for i, x in enumerate(a.tolist())]


def path_to_msg(poses, stamp, frame_id: str = WORLD_FRAME_ID, stamps_ns=None, stamps=None) -> Path:
    """``nav_msgs/Path`` of a stack of poses (K,4,4) in ``frame_id``.

    Each ``PoseStamped`` gets the stamp ``stamps_ns[k]`` (integer ns) or ``stamps[k]`` (float
    seconds), or the header stamp when neither is given.
    """
    P = np.asarray(poses, dtype=float)
    if P.ndim != 3 or P.shape[1:] != (4, 4):
        raise ConversionError(f'poses: expected a stack of 4x4 poses (K, 4, 4), got shape {P.shape}')
    header = header_msg(stamp, frame_id)
    ns = _stamps_ns(stamps_ns, stamps, P.shape[0], stamp_to_ns(header.stamp), 'poses.header.stamp')
    msg = Path(header=header)
    msg.poses = [PoseStamped(header=Header(stamp=time_from_ns(n, f'poses[{k}].header.stamp'), frame_id=frame_id),
                             pose=pose_msg(P[k], f'poses[{k}].pose'))
                 for k, n in enumerate(ns)]
    return msg


def path_to_arrays(msg: Path, frame_id: str | None = None) -> PathData:
    """Poses, stamps and frame of a ``nav_msgs/Path``; each pose's frame id must be the path's
    (or empty)."""
    if not isinstance(msg, Path):
        raise ConversionError(f'path: expected a nav_msgs/Path, got {type(msg).__name__}')
    frame = _check_frame(msg.header.frame_id, frame_id, 'header.frame_id')
    K = len(msg.poses)
    poses = np.empty((K, 4, 4))
    stamps = np.empty(K, dtype=np.int64)
    for k, ps in enumerate(msg.poses):
        if ps.header.frame_id not in ('', frame):
            raise ConversionError(f'poses[{k}].header.frame_id: {excerpt(ps.header.frame_id)} is not the path '
                                  f'frame {excerpt(frame)}')
        poses[k] = pose_to_matrix(ps.pose, f'poses[{k}].pose')
        stamps[k] = stamp_to_ns(ps.header.stamp, f'poses[{k}].header.stamp')
    return PathData(poses, stamps, stamp_to_ns(msg.header.stamp), frame)


# ---------------------------------------------------------------------------------------------
# The planner's reference: trajectory_msgs/MultiDOFJointTrajectory

class ReferenceData(NamedTuple):
    """The planner's reference as arrays: ``t`` (K,) seconds from ``stamp_ns``, poses ``g*`` (K,4,4),
    body twists ``V*`` (K,6), body accelerations ``V*dot`` (K,6), ``t_ns`` (K,) exact ns."""

    t: np.ndarray
    poses: np.ndarray
    V: np.ndarray
    V_dot: np.ndarray
    stamp_ns: int
    frame_id: str
    joint_name: str
    t_ns: np.ndarray


def _transform(g: np.ndarray, field: str) -> Transform:
    g = _check_pose_matrix(g, field, 'translation', 'rotation')
    p, q = g[:3, 3].tolist(), se3.rotmat_to_quat(g[:3, :3]).tolist()
    return Transform(translation=Vector3(x=p[0], y=p[1], z=p[2]),
                     rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))


def reference_to_msg(t, poses, V, V_dot, stamp, frame_id: str = WORLD_FRAME_ID,
                     joint_name: str = BODY_FRAME_ID) -> MultiDOFJointTrajectory:
    """``trajectory_msgs/MultiDOFJointTrajectory`` of the reference motion (paper Step 4).

    ``t`` (K,) seconds after ``stamp`` (strictly increasing, ``time_from_start``), ``poses`` (K,4,4)
    ``g*`` in ``frame_id``, ``V`` (K,6) body twists ``V*``, ``V_dot`` (K,6) body accelerations
    ``V*dot``.  One joint, named after the body frame; per point one transform, one velocity and
    one acceleration (the velocities and accelerations are body-frame, as ``nu``).
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise ConversionError(f'points.time_from_start: expected a 1-D array of times, got shape {t.shape}')
    K = t.shape[0]
    P = _array(poses, (K, 4, 4), 'points.transforms', f'({K}, 4, 4) poses')
    Va = _array(V, (K, 6), 'points.velocities', f'({K}, 6) twists')
    Vd = _array(V_dot, (K, 6), 'points.accelerations', f'({K}, 6) accelerations')
    msg = MultiDOFJointTrajectory(header=header_msg(stamp, frame_id),
                                  joint_names=[_frame_id(joint_name, 'joint_names[0]')])
    points = []
    prev = None
    for k in range(K):
        f = f'points[{k}]'
        ns = seconds_to_ns(t[k], f'{f}.time_from_start')
        if prev is not None and ns <= prev:
            raise ConversionError(f'{f}.time_from_start: {_fmt(t[k])} s is not after the previous point')
        prev = ns
        points.append(MultiDOFJointTrajectoryPoint(
            transforms=[_transform(P[k], f'{f}.transforms[0]')],
            velocities=[_six_to_msg('twist', Va[k], f'{f}.velocities[0]')],
            accelerations=[_six_to_msg('twist', Vd[k], f'{f}.accelerations[0]')],
            time_from_start=duration_from_ns(ns, f'{f}.time_from_start')))
    msg.points = points
    return msg


def reference_to_arrays(msg: MultiDOFJointTrajectory, frame_id: str | None = None,
                        joint_name: str | None = None) -> ReferenceData:
    """The arrays of :func:`reference_to_msg` back, with every field checked."""
    if not isinstance(msg, MultiDOFJointTrajectory):
        raise ConversionError(f'reference: expected a trajectory_msgs/MultiDOFJointTrajectory, '
                              f'got {type(msg).__name__}')
    frame = _check_frame(msg.header.frame_id, frame_id, 'header.frame_id')
    if len(msg.joint_names) != 1:
        raise ConversionError(f'joint_names: expected exactly one joint (the body), got {list(msg.joint_names)}')
    joint = _check_frame(msg.joint_names[0], joint_name, 'joint_names[0]')
    K = len(msg.points)
    t_ns = np.empty(K, dtype=np.int64)
    poses, V, V_dot = np.empty((K, 4, 4)), np.empty((K, 6)), np.empty((K, 6))
    for k, pt in enumerate(msg.points):
        f = f'points[{k}]'
        for name in ('transforms', 'velocities', 'accelerations'):
            n = len(getattr(pt, name))
            if n != 1:
                raise ConversionError(f'{f}.{name}: expected 1 entry (one joint), got {n}')
        t_ns[k] = duration_to_ns(pt.time_from_start, f'{f}.time_from_start')
        if k and t_ns[k] <= t_ns[k - 1]:
            raise ConversionError(f'{f}.time_from_start: {ns_to_seconds(t_ns[k])} s is not after '
                                  f'points[{k - 1}] ({ns_to_seconds(t_ns[k - 1])} s)')
        tr = pt.transforms[0]
        p, q = _pq(tr.translation, tr.rotation, f'{f}.transforms[0]', 'translation', 'rotation')
        poses[k] = se3.make_pose(se3.quat_to_rotmat(q), p)
        V[k] = _six_from_msg('twist', pt.velocities[0], f'{f}.velocities[0]', None)
        V_dot[k] = _six_from_msg('twist', pt.accelerations[0], f'{f}.accelerations[0]', None)
    t = np.array([ns_to_seconds(n) for n in t_ns.tolist()], dtype=float)
    return ReferenceData(t, poses, V, V_dot, stamp_to_ns(msg.header.stamp), frame, joint, t_ns)
