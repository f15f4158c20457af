"""The topic contract of the suite, in one module (``CONVENTIONS.md``, "Topics").

Every topic is a frozen :class:`Topic`: its relative name (so a namespace such as ``/remus``
applies to all; ``/diagnostics`` and ``/clock`` are absolute), its message class, its QoS, who
publishes it and which frame its header names.  Nodes never spell a name or a QoS themselves::

    from auv_msgs_py import topics
    pub = topics.create_publisher(node, 'wrench')           # or topics.WRENCH
    sub = topics.create_subscription(node, 'odom', callback)

QoS (``CONVENTIONS.md``): ``odom``, commands and references are reliable, keep last 10 (a
reliable publisher serves reliable and best-effort subscribers alike, so RViz's Odometry display
and a default ``ros2 topic echo`` receive odometry, and the lockstep loop never loses a step's);
the plan (``planner/path``, ``planner/reference``) is reliable and transient local (a late
subscriber gets the latest plan); ``/clock`` uses the clock QoS of rclpy's own time source (best
effort, keep last 1); ``/diagnostics`` the ROS default.

Frame ids on the wire are parameters of every node (:data:`FRAME_PARAMETERS`), with the defaults
``map_ned`` (world) and ``base_link_frd`` (body).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import AccelStamped, PoseStamped, TwistStamped, WrenchStamped
from nav_msgs.msg import Odometry, Path
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

from auv_msgs_py.frames import BODY_FRAME_ID, WORLD_FRAME_ID
from auv_msgs_py.inputs import excerpt

__all__ = [
    'QosSpec', 'RELIABLE', 'LATCHED', 'CLOCK_QOS', 'DEFAULT', 'Topic', 'TOPICS',
    'UnknownTopicError', 'get', 'by_name', 'create_publisher', 'create_subscription', 'topic_name_problem',
    'FrameParameter', 'FRAME_PARAMETERS', 'declare_frame_parameters',
    'ODOM', 'WRENCH', 'PATH', 'REFERENCE', 'TWIST_REF', 'ACCEL_REF', 'POSE_REF', 'GOAL_POSE', 'GOAL_POSE_LATCHED',
    'MARKERS',
    'DISTURBANCE_ESTIMATE', 'SIM_DISTURBANCE', 'SIM_END', 'DIAGNOSTICS', 'CLOCK',
]


@dataclass(frozen=True)
class QosSpec:
    """An immutable QoS description; :attr:`profile` builds a fresh ``rclpy`` ``QoSProfile``."""

    label: str
    reliability: ReliabilityPolicy
    durability: DurabilityPolicy
    depth: int
    history: HistoryPolicy = HistoryPolicy.KEEP_LAST

    @property
    def profile(self) -> QoSProfile:
        # A new object each time: QoSProfile is mutable, and the contract must not be.
        return QoSProfile(history=self.history, depth=self.depth, reliability=self.reliability,
                          durability=self.durability)


RELIABLE = QosSpec('reliable', ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 10)
LATCHED = QosSpec('reliable, transient local', ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL, 1)
# rclpy's TimeSource subscribes to /clock with depth 1, best effort (rclcpp's ClockQoS is the same).
CLOCK_QOS = QosSpec('clock', ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE, 1)
# rclpy's qos_profile_default: reliable, volatile, keep last 10.
DEFAULT = QosSpec('default', ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 10)


@dataclass(frozen=True)
class Topic:
    """One row of the contract.

    ``frame`` says which frame id the header carries: ``'world'`` (``world_frame`` parameter,
    default ``map_ned``), ``'body'`` (``body_frame``, default ``base_link_frd``) or ``None``.
    ``nav_msgs/Odometry`` names both: header = world, ``child_frame_id`` = body.
    """

    key: str
    name: str
    type: type
    qos_spec: QosSpec
    publisher: str
    frame: str | None
    description: str

    @property
    def qos(self) -> QoSProfile:
        """A fresh ``rclpy.qos.QoSProfile`` for this topic."""
        return self.qos_spec.profile

    @property
    def type_name(self) -> str:
        """``'pkg/msg/Name'`` of the message type (as rosbag2 and ``ros2 topic`` spell it)."""
        return f"{self.type.__module__.split('.')[0]}/msg/{self.type.__name__}"

    @property
    def default_frame_id(self) -> str | None:
        """The default frame id of the header (see :data:`FRAME_PARAMETERS`)."""
        return {None: None, 'world': WORLD_FRAME_ID, 'body': BODY_FRAME_ID}[self.frame]


ODOM = Topic('odom', 'odom', Odometry, RELIABLE, 'sim (or a real navigation stack)', 'world',
             'pose of the body frame in the world frame; twist = nu in the body frame')
WRENCH = Topic('wrench', 'controller/wrench', WrenchStamped, RELIABLE, 'controller', 'body',
               'commanded generalised force tau = [X, Y, Z, K, M, N], body frame')
PATH = Topic('path', 'planner/path', Path, LATCHED, 'planner', 'world', 'the planned poses g*(t)')
REFERENCE = Topic('reference', 'planner/reference', MultiDOFJointTrajectory, LATCHED, 'planner', 'world',
                  'the reference motion: poses g*, body twists V*, body accelerations V*dot')
TWIST_REF = Topic('twist_ref', 'planner/twist_ref', TwistStamped, RELIABLE, 'planner', 'body',
                  'the current reference twist V*, body frame')
ACCEL_REF = Topic('accel_ref', 'planner/accel_ref', AccelStamped, RELIABLE, 'planner', 'body',
                  'the current reference acceleration V*dot, body frame')
POSE_REF = Topic('pose_ref', 'planner/pose_ref', PoseStamped, RELIABLE, 'planner', 'world',
                 'the current reference pose g*')
GOAL_POSE = Topic('goal_pose', 'goal_pose', PoseStamped, RELIABLE, 'a user, RViz', 'world',
                  'the goal pose g_d of the next plan')
#: The planner subscribes ``goal_pose`` twice: with the contract's QoS (what RViz's goal tool and a plain
#: ``ros2 topic pub`` offer) and with this one, which a latched publisher (``ros2 topic pub --once
#: --qos-durability transient_local``) also serves when the planner matches it only after the message went
#: out: a one-shot publisher publishes as soon as any one subscriber (the recorder, a ``ros2 topic echo``)
#: has matched, and then exits.  The planner drops the second copy of a goal the two subscriptions share.
GOAL_POSE_LATCHED = LATCHED
MARKERS = Topic('markers', 'planner/markers', MarkerArray, RELIABLE, 'planner', 'world',
                'what RViz shows of a mission: vehicle, goal, planned path, disturbance arrows (world frame)')
DISTURBANCE_ESTIMATE = Topic('disturbance_estimate', 'controller/disturbance_estimate', WrenchStamped, RELIABLE,
                             'controller', 'body', 'the observer estimate d_hat, body frame')
SIM_DISTURBANCE = Topic('sim_disturbance', 'sim/disturbance', WrenchStamped, RELIABLE, 'sim', 'body',
                        'the true disturbance d applied over the step, body frame')
# How the run ended, once, latched (a late subscriber, a controller started after the end, gets it too):
# level OK (the run's duration reached), ERROR (the plant diverged) or WARN (stopped before its end: the
# reason names the signal); values reason, end_time_s (the last step's stamp), sim_time_s, duration_s.
SIM_END = Topic('sim_end', 'sim/end', DiagnosticStatus, LATCHED, 'sim', None,
                'how the run ended: the end of its duration, divergence, or stopped early (and why)')
DIAGNOSTICS = Topic('diagnostics', '/diagnostics', DiagnosticArray, DEFAULT, 'every node', None,
                    'node health')
CLOCK = Topic('clock', '/clock', Clock, CLOCK_QOS, 'sim, when it owns time', None,
              'simulation time (starts at 1 s)')

#: The registry: key -> Topic (read-only).
TOPICS = MappingProxyType({t.key: t for t in (
    ODOM, WRENCH, PATH, REFERENCE, TWIST_REF, ACCEL_REF, POSE_REF, GOAL_POSE, MARKERS, DISTURBANCE_ESTIMATE,
    SIM_DISTURBANCE, SIM_END, DIAGNOSTICS, CLOCK)})


class UnknownTopicError(KeyError):
    """A key or name that is not in the contract."""

    def __str__(self) -> str:
        return str(self.args[0])


def get(key: str | Topic) -> Topic:
    """The :class:`Topic` of a registry key (``'odom'``) or a Topic itself."""
    if isinstance(key, Topic):
        return key
    try:
        return TOPICS[key]
    except (KeyError, TypeError):
        raise UnknownTopicError(f'unknown topic key {excerpt(key)}; the contract has: {", ".join(TOPICS)}') from None


def by_name(name: str) -> Topic:
    """The :class:`Topic` with this name as written in the contract (``'controller/wrench'``)."""
    for t in TOPICS.values():
        if t.name == name:
            return t
    raise UnknownTopicError(f'unknown topic name {excerpt(name)}; the contract has: '
                            f'{", ".join(t.name for t in TOPICS.values())}')


def topic_name_problem(name: str) -> str | None:
    """Why ``name`` is not a valid ROS 2 topic name (one line), or None (rclpy's own rules: ``"bad topic!!"`` and
    ``""`` were an ``InvalidTopicNameException`` traceback of ``auv-bag play --clock-topic``)."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_topic_name import validate_topic_name
    if not isinstance(name, str) or not name:
        return 'a topic name must not be empty'
    try:
        validate_topic_name(name)
    except InvalidTopicNameException as exc:
        return str(exc).strip().splitlines()[0].split(": '")[0].rstrip(':') or 'not a valid topic name'
    return None


def create_publisher(node, key: str | Topic, **kwargs):
    """``node.create_publisher`` with the contract's type, name and QoS (kwargs: e.g. callback_group)."""
    t = get(key)
    return node.create_publisher(t.type, t.name, t.qos, **kwargs)


def create_subscription(node, key: str | Topic, callback, **kwargs):
    """``node.create_subscription`` with the contract's type, name and QoS."""
    t = get(key)
    return node.create_subscription(t.type, t.name, callback, t.qos, **kwargs)


# ---------------------------------------------------------------------------------------------
# Frame ids as node parameters

@dataclass(frozen=True)
class FrameParameter:
    name: str
    default: str
    description: str


FRAME_PARAMETERS = MappingProxyType({p.name: p for p in (
    FrameParameter('world_frame', WORLD_FRAME_ID, 'frame id of the NED world frame'),
    FrameParameter('body_frame', BODY_FRAME_ID, 'frame id of the FRD body frame'),
)})


def declare_frame_parameters(node) -> dict[str, str]:
    """Declare ``world_frame`` and ``body_frame`` (read-only strings) on ``node``; return their values.

    A node started with an empty frame id is refused with a ``ValueError`` naming the parameter.
    """
    from rcl_interfaces.msg import ParameterDescriptor, ParameterType

    values = {}
    for p in FRAME_PARAMETERS.values():
        descriptor = ParameterDescriptor(description=p.description, type=ParameterType.PARAMETER_STRING,
                                         read_only=True)
        value = node.declare_parameter(p.name, p.default, descriptor).value
        if not isinstance(value, str) or not value:
            raise ValueError(f'parameter {p.name}: expected a non-empty frame id, got {excerpt(value)}')
        values[p.name] = value
    return values
