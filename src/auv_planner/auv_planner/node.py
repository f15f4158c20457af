"""``planner_node``: energy-optimal trajectories on SE(3) (paper Steps 1-4) as a ROS 2 node.

A thin shell around :func:`auv_planner.planner.plan`:

* plans from its parameters (start, goal, weights, actuation, steps, integrator, time law) at
  start, and again on every goal: a ``goal_pose`` message (what RViz's "2D Goal Pose" tool sends; subscribed
  volatile and latched, ``topics.GOAL_POSE_LATCHED``, so a one-shot ``ros2 topic pub --once --qos-durability
  transient_local`` that published before the planner matched it still arrives, once), a
  change of the ``goal_position`` / ``goal_rpy`` parameters, or a call of the ``~/replan`` service
  (``std_srvs/Trigger``: the current goal again).  A replan starts from the latest ``odom`` pose (a
  goal before any odometry plans from the ``start_*`` parameters); a goal in ``world_frame`` (NED) is
  used as is, one in its REP-105 twin (``map``, ENU/FLU) is converted once.  A typed goal quaternion
  within 1e-3 of unit norm is normalised (``conversions.GOAL_QUATERNION_TOLERANCE``), one beyond is
  refused with the field and the value;
* plans in a worker thread, never on the executor's, with a deadline (``max_planning_time``: the
  planner's ``max_time``, :class:`~auv_planner.plan_result.PlanningTimeout` beyond it): parameters,
  ``/diagnostics``, the streamed references, ``~/replan`` and SIGTERM keep answering while a hard goal
  is solved.  A newer goal supersedes the one being planned (it is cancelled: the planner checks once
  per iteration, and its result is dropped).  A replan to the goal in force starts from the current
  plan's extremal (``warm_start``).  The finished plan is handed to the
  executor thread (a 10 ms steady timer) and published there;
* publishes, once per plan, ``planner/reference`` (the whole trajectory ``g*, V*, V_dot*`` sampled
  every ``reference_dt`` seconds, stamped with the simulated time at which the plan's ``t = 0``
  falls) and ``planner/path`` (its poses), both transient local so late joiners get them;
* streams ``planner/pose_ref``, ``planner/twist_ref``, ``planner/accel_ref`` at ``reference_rate``
  on the node clock (sim time), sampled from the current plan at the clock's time;
* publishes ``planner/markers`` (``visualization_msgs/MarkerArray`` in ``world_frame``: vehicle,
  goal, planned path, the true and the estimated disturbance as world-frame arrows;
  ``auv_msgs_py.markers``) at ``markers.rate`` on the node clock while anyone subscribes to it (RViz,
  the recorder); the path and goal with each new plan and every 5 s.

Plan stamps: the initial plan starts at ``start_time`` (default 1 s, the sim's first stamp); a
replan starts at the stamp of the odometry it starts from.

A failed plan (``PlanningError``, non-convergence) keeps the previous plan (still published and
streamed), logs one line naming the goal and the reason and reports it (ERROR until the next
successful plan) on ``/diagnostics``.  Bad ``goal_pose`` and ``odom`` messages (non-finite fields,
non-unit quaternions, wrong frame ids, stamps going backwards or more than ``max_stamp_lead`` ahead
of the node clock) are dropped with a throttled warning and counted.
"""

from __future__ import annotations

# First: a Ctrl-C or SIGTERM while the imports below load (a second or more) stops the node cleanly.
from auv_msgs_py.stop_signals import catch_early  # isort: skip

catch_early(__name__, 'planner_node')

import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from auv_msgs_py import conversions, frames, se3, se3_single, topics
from auv_msgs_py.diagnostics import ERROR, OK, WARN, DropCounter, make_array, make_status
from auv_msgs_py.inputs import excerpt
from auv_msgs_py.markers import mission_markers
from auv_msgs_py.nodes import ConfiguredNode, run_node
from auv_msgs_py.params import ParameterError, ParamSpec
from auv_planner import kernels
from auv_planner.plan_inputs import STEADY_DISTURBANCE_MAX
from auv_planner.plan_result import PlanningError, PlanningTimeout
from auv_planner.planner import plan
from auv_planner.reference import SampledReference
from auv_sim.vehicle import VehicleError, load_vehicle

__all__ = ['PlannerNode', 'PARAMS', 'main', 'reference_times', 'REPLAN_SERVICE']

NODE_NAME = 'planner_node'
REPLAN_SERVICE = '~/replan'
HANDOFF_PERIOD_S = 0.01     # wall seconds between checks for a finished plan
MAX_REFERENCE_POINTS = 2e7    # points of one planner/reference (2 GB of poses): beyond, the plan is refused
LOG_THROTTLE_S = 1.0        # wall seconds between two "planning goal" (or "dropped the plan") lines
DUPLICATE_GOAL_S = 2.0      # wall s: the same goal message again within this is the second subscription's copy
PATH_MARKER_PERIOD_NS = 5_000_000_000    # node time between repeats of the path and goal markers
OUTPUT_SLICE = 2000         # points per slice of the plan's messages (deadline and cancel checked between)
_ANGLE = 2 * math.pi


def _nonempty(s: str) -> str | None:
    return None if s.strip() else 'must not be empty'


def _steps_problem(n: int) -> str | None:
    return 'must be 0 (the planner chooses) or at least 2' if n == 1 else None


PARAMS = [
    ParamSpec('start_position', 'double_array', 'start position in NED for the initial plan [m]', length=3,
              low=-1e6, high=1e6),
    ParamSpec('start_rpy', 'double_array', 'start roll, pitch, yaw for the initial plan [rad]', length=3,
              low=-_ANGLE, high=_ANGLE),
    ParamSpec('goal_position', 'double_array', 'goal position in NED [m]; setting it (or goal_rpy) replans from '
              'the latest odometry', length=3, low=-1e6, high=1e6),
    ParamSpec('goal_rpy', 'double_array', 'goal roll, pitch, yaw (Fossen zyx) [rad]; setting it replans', length=3,
              low=-_ANGLE, high=_ANGLE),
    ParamSpec('weights', 'double_array', 'cost weights c_i of J = int sum c_i u_i^2 (paper (9)), order u v w p q r',
              length=6, low=1e-9, high=1e9),
    ParamSpec('actuation', 'string', 'admissible twist directions', choices=('underactuated', 'full')),
    ParamSpec('steps', 'int', "integrator steps N on virtual time [0, 1] (paper (13)); 0: the planner's own choice "
              '(as auv-plan and the batch runner without --steps)', low=0, high=1_000_000, check=_steps_problem),
    ParamSpec('integrator', 'string', "Lie group integrator of the extremals ('paper': (13), order 1; 'split4': "
              "order 4, conserves the roll costate, underactuated with c_q = c_r only; 'auto': the planner's own "
              'choice)', choices=('paper', 'rkmk4', 'split4', 'auto')),
    ParamSpec('time_law', 'string', 'time law s(t) (paper Step 4)', choices=('uniform', 'rest-to-rest')),
    ParamSpec('stage', 'string', "'dynamic': the underactuated plan is a trajectory of the vehicle's own dynamics "
              "(auv_planner.dynamic: X, M, N within limits, Y = Z = K = 0); 'kinematic': the paper's plan alone",
              choices=('kinematic', 'dynamic')),
    ParamSpec('terminal_pitch', 'string', "the dynamic plan's arrival pitch: 'hold' (the station keeper's tilt for "
              "steady_disturbance, within the plan's pitch-moment share) or 'free' (the cheapest)",
              choices=('free', 'hold')),
    ParamSpec('steady_disturbance', 'double_array', 'the steady body-frame disturbance (X, Y, Z, K, M, N) '
              '[N, N m] the dynamic stage plans for (the constant part of d in paper (6), e.g. what the observer '
              'estimates at rest; zeros: calm water)', length=6, low=-STEADY_DISTURBANCE_MAX,
              high=STEADY_DISTURBANCE_MAX),
    ParamSpec('limit_fraction', 'double', 'fraction of the actuator limits the time law may use (the rest is '
              "the controller's authority)", low=1e-3, high=1.0),
    ParamSpec('vehicle_file', 'string', "vehicle description YAML for the inverse dynamics ('' = auv_sim default)",
              read_only=True),
    ParamSpec('max_planning_time', 'double', 'deadline of one plan [wall s]: a goal not solved by then fails '
              '(one log line naming it, ERROR on /diagnostics) and the previous plan stays', low=0.0, high=3600.0,
              low_open=True),
    ParamSpec('reference_dt', 'double', 'spacing of the points of planner/reference [s] (= the sim step for an '
              'exact lockstep reproduction)', low=1e-4, high=10.0),
    ParamSpec('path_dt', 'double', 'spacing of the poses of planner/path [s]', low=1e-3, high=100.0),
    ParamSpec('reference_rate', 'double', 'rate of pose_ref / twist_ref / accel_ref on the node clock [Hz] '
              '(0 = off)', low=0.0, high=1000.0, read_only=True),
    ParamSpec('start_time', 'double', "stamp of the initial plan's t = 0 [s] (0 = the node clock when planned)",
              low=0.0, high=1e9),
    ParamSpec('plan_on_start', 'bool', 'plan from the start/goal parameters when the node starts', read_only=True),
    ParamSpec('world_frame', 'string', 'frame id of the NED world frame', read_only=True, check=_nonempty),
    ParamSpec('body_frame', 'string', 'frame id of the FRD body frame', read_only=True, check=_nonempty),
    ParamSpec('diagnostics_period', 'double', 'period of /diagnostics on the node clock [s]', low=0.01,
              high=3600.0, read_only=True),
    ParamSpec('markers.rate', 'double', 'rate of planner/markers on the node clock [Hz] (0 = off)', low=0.0,
              high=100.0, read_only=True),
    ParamSpec('markers.force_scale', 'double', 'length of the disturbance arrows in planner/markers [m/N]',
              low=0.0, high=100.0, low_open=True),
    ParamSpec('log_file', 'string', "write each successful plan's summary (JSON) here ('' = off)", read_only=True),
    ParamSpec('max_stamp_lead', 'double', 'odometry stamped further ahead of the node clock than this [s] is '
              'dropped and counted (a replan starts from the latest good one)', low=0.0, high=3600.0,
              low_open=True),
]


@dataclass
class _PlanJob:
    """One planning request: inputs snapshotted on the executor thread, outcome filled by the worker."""

    seq: int
    g0: np.ndarray
    gd: np.ndarray
    start_ns: int
    reason: str
    params: dict
    previous: object = None                # the plan in force at the request (warm start to the same goal)
    cancel: threading.Event = field(default_factory=threading.Event)
    result: object = None                  # the Plan on success
    outputs: tuple = ()                    # (reference msg, path msg, sampled reference, path positions)
    error: str = ''                        # the one-line reason on failure
    wall_s: float = 0.0
    started: float = 0.0


def _position_text(g: np.ndarray) -> str:
    return f'[{", ".join(f"{x + 0.0:.6g}" for x in g[:3, 3])}] m'


def _goal_text(g: np.ndarray) -> str:
    rpy = se3.rotmat_to_rpy(g[:3, :3])
    return f'{_position_text(g)}, rpy [{", ".join(f"{math.degrees(x) + 0.0:.4g}" for x in rpy)}] deg'



def reference_times(T_f: float, dt: float) -> np.ndarray:
    """Sample times ``j dt``, ``j = 0 .. ceil(T_f / dt)`` [s]: the last one at or after ``T_f``, where the
    trajectory holds the goal at rest.  Computed from integer nanoseconds so the times match the
    sim's stamps exactly."""
    dt_ns = int(round(dt * 1e9))
    n = int(math.ceil(T_f * 1e9 / dt_ns - 1e-9))
    return np.arange(n + 1, dtype=np.int64) * dt_ns * 1e-9


class PlannerNode(ConfiguredNode):
    """The planner node; ``kwargs`` go to :class:`rclpy.node.Node` (e.g. ``parameter_overrides``).

    Raises :class:`auv_msgs_py.params.ParameterError` when a parameter is invalid at start.
    Attributes after a plan: ``plan`` (the latest successful ``Plan``), ``plan_stamp_ns``, ``goal`` (the
    4x4 goal of the latest request).  :meth:`wait_for_plan` blocks until the requested plan is done (for
    an embedding that does not spin yet, e.g. the mission runner before the sim starts).
    """

    def __init__(self, node_name: str = NODE_NAME, **kwargs):
        super().__init__(node_name, **kwargs)

    def _setup(self) -> None:
        from std_srvs.srv import Trigger

        self.p = self.declare_from_config('auv_planner', NODE_NAME, PARAMS, on_change=self._on_params)
        try:
            self._vehicle = load_vehicle(self.p['vehicle_file'], self.p['actuation'])
        except VehicleError as exc:
            raise ParameterError(f'vehicle_file: {exc}') from None
        self.model = self._vehicle.model
        self.world_frame, self.body_frame = self.p['world_frame'], self.p['body_frame']
        try:
            self._enu_world_frame = frames.ned_to_enu_frame_id(self.world_frame)   # 'map' for 'map_ned'
        except frames.FrameConversionError:
            self._enu_world_frame = None

        self.plan = None
        self.plan_stamp_ns: int | None = None
        self.sampled: SampledReference | None = None     # the published reference samples
        self._path_xyz: np.ndarray | None = None         # positions of planner/path (markers)
        self._path_marker_ns: int | None = None          # node time the path marker was last sent
        self.goal = self._goal_from_params(self.p)
        self.stats = {'plans': 0, 'failures': 0, 'superseded': 0, 'last_error': '', 'last_plan_wall_s': 0.0}
        self._odom_pose: np.ndarray | None = None
        self._odom_stamp_ns = -1
        self._odom_raw: bytes | None = None
        self._dist_raw: dict[str, bytes | None] = {}
        self.drops = DropCounter(self)

        # The worker: one daemon thread, the latest request wins (a newer one cancels the running one).
        self._lock = threading.Condition()
        self._seq = 0
        self._pending: _PlanJob | None = None
        self._running: _PlanJob | None = None
        self._done: deque[_PlanJob] = deque()
        self._closing = False
        # Finished plans reach the executor thread through a steady (wall) timer: rclpy's EventsExecutor has
        # no guard conditions, and sim time may stand still while a plan is made (lockstep start-up).
        # It runs only while a request is in flight (cancelled when idle: a 100 Hz callback costs a fast run).
        from rclpy.clock import Clock, ClockType
        self._handoff = self.create_timer(HANDOFF_PERIOD_S, self._collect,
                                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._handoff.cancel()
        self._worker = threading.Thread(target=self._work, name='planner_node worker', daemon=True)
        self._worker.start()

        self.pub_path = self.create_publisher(topics.PATH.type, topics.PATH.name, topics.PATH.qos)
        self.pub_ref = self.create_publisher(topics.REFERENCE.type, topics.REFERENCE.name, topics.REFERENCE.qos)
        self.pub_pose = self.create_publisher(topics.POSE_REF.type, topics.POSE_REF.name, topics.POSE_REF.qos)
        self.pub_twist = self.create_publisher(topics.TWIST_REF.type, topics.TWIST_REF.name, topics.TWIST_REF.qos)
        self.pub_accel = self.create_publisher(topics.ACCEL_REF.type, topics.ACCEL_REF.name, topics.ACCEL_REF.qos)
        self.pub_diag = self.create_publisher(topics.DIAGNOSTICS.type, topics.DIAGNOSTICS.name,
                                              topics.DIAGNOSTICS.qos)
        # Raw (serialised) odometry: only the latest is decoded, when a goal arrives (it runs every step).
        self.create_subscription(topics.ODOM.type, topics.ODOM.name, self._on_odom, topics.ODOM.qos, raw=True)
        # goal_pose with the contract's QoS (RViz, a plain `ros2 topic pub`) and latched (a transient-local one-shot
        # publisher that published before this subscription matched it): topics.GOAL_POSE_LATCHED
        self._last_goal: tuple | None = None       # (what identifies the latest goal message, wall time)
        from rclpy.event_handler import SubscriptionEventCallbacks
        self.create_subscription(topics.GOAL_POSE.type, topics.GOAL_POSE.name, self._on_goal, topics.GOAL_POSE.qos)
        # a volatile publisher (RViz) cannot serve the latched subscription; the one above takes it: no warning
        self.create_subscription(topics.GOAL_POSE.type, topics.GOAL_POSE.name, self._on_goal,
                                 topics.GOAL_POSE_LATCHED.profile,
                                 event_callbacks=SubscriptionEventCallbacks(incompatible_qos=lambda event: None))
        self.create_service(Trigger, REPLAN_SERVICE, self._on_replan)
        if self.p['reference_rate'] > 0.0:
            self.create_timer(1.0 / self.p['reference_rate'], self._stream_reference)
        self._dist_subs: list = []
        if self.p['markers.rate'] > 0.0:
            self.pub_markers = self.create_publisher(topics.MARKERS.type, topics.MARKERS.name, topics.MARKERS.qos)
            self.create_timer(1.0 / self.p['markers.rate'], self._publish_markers)
        self.create_timer(self.p['diagnostics_period'], self._publish_diagnostics)
        # Before the first plan the node clock may stand still (the sim holds its first step for the plan): a
        # failure must still reach a late subscriber (a runner in another process), so it is repeated on wall time.
        self.create_timer(self.p['diagnostics_period'], self._diagnose_without_plan,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

        if not self.p['plan_on_start']:
            goal_topic = self.resolve_topic_name(topics.GOAL_POSE.name)
            self.get_logger().info(f'no plan yet: waiting for a goal on {goal_topic}')
        else:
            g0 = se3.make_pose(se3.rpy_to_rotmat(np.array(self.p['start_rpy'])), np.array(self.p['start_position']))
            start_ns = int(round(self.p['start_time'] * 1e9)) or self.get_clock().now().nanoseconds
            self.request_plan(self.goal, 'plan_on_start', g0=g0, start_ns=start_ns)

    # ---------------------------------------------------------------- parameters
    @staticmethod
    def _goal_from_params(p: dict) -> np.ndarray:
        return se3.make_pose(se3.rpy_to_rotmat(np.array(p['goal_rpy'])), np.array(p['goal_position']))

    def _on_params(self, changed: dict) -> None:
        self.p.update(changed)
        if {'goal_position', 'goal_rpy'} & set(changed):
            names = ', '.join(f'{n} = {changed[n]}' for n in ('goal_position', 'goal_rpy') if n in changed)
            self.request_plan(self._goal_from_params(self.p), f'parameters ({names})')

    # ---------------------------------------------------------------- planning (requests: executor thread)
    def request_plan(self, gd: np.ndarray, reason: str, g0: np.ndarray | None = None,
                     start_ns: int | None = None) -> _PlanJob:
        """Plan to ``gd`` in the worker thread (non-blocking); from ``g0`` at ``start_ns`` (default: the
        latest odometry, else the start parameters now).  A plan still running is cancelled where the
        planner allows it, and its result dropped: the latest request wins."""
        if g0 is None:
            latest = self._latest_odometry()
            if latest is not None:
                g0, start_ns = latest
            else:
                self.get_logger().warning('a goal before any odometry: planning from the start parameters',
                                          throttle_duration_sec=LOG_THROTTLE_S)
                g0 = se3.make_pose(se3.rpy_to_rotmat(np.array(self.p['start_rpy'])),
                                   np.array(self.p['start_position']))
                start_ns = self.get_clock().now().nanoseconds
        self.goal = np.array(gd, dtype=float)
        with self._lock:
            self._seq += 1
            job = _PlanJob(self._seq, np.array(g0, dtype=float), self.goal.copy(), int(start_ns), reason, dict(self.p),
                           previous=self.plan)
            for old in (self._pending, self._running):
                if old is not None:
                    old.cancel.set()
            self._pending = job
            self._lock.notify_all()
        self._handoff.reset()
        # at most one line a wall second (a 1 kHz goal flood wrote 14 000 in a minute); the request number counts
        self.get_logger().info(f'planning goal {_goal_text(job.gd)} from {_position_text(job.g0)} ({reason}; '
                               f'request {job.seq})', throttle_duration_sec=LOG_THROTTLE_S)
        return job

    @property
    def planning(self) -> bool:
        """A request is pending or being planned."""
        with self._lock:
            return self._pending is not None or self._running is not None

    def wait_for_plan(self, timeout: float | None = None, stop=None) -> bool:
        """Wait until no request is pending or running (or ``timeout`` s, or ``stop()`` returns True), then
        apply the outcome on this thread.  Returns True if the latest request produced the current plan.
        Call it from the thread that spins the node (or before spinning starts)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._lock:
            while self._pending is not None or self._running is not None:
                if (deadline is not None and time.monotonic() > deadline) or (stop is not None and stop()):
                    break
                self._lock.wait(0.05)
        self._collect()
        return not self.planning and self.plan is not None and self._applied_seq == self._seq

    _applied_seq = 0

    def replan(self, g0: np.ndarray, gd: np.ndarray, start_ns: int) -> bool:
        """Plan from ``g0`` to ``gd`` (4x4 poses), the trajectory's ``t = 0`` at ``start_ns``, and wait for
        it (:meth:`request_plan` + :meth:`wait_for_plan`).  Returns ``True`` on success; on failure the
        previous plan stays, and the reason is logged and reported on ``/diagnostics``."""
        self.request_plan(gd, 'replan()', g0=g0, start_ns=start_ns)
        return self.wait_for_plan()

    # ---------------------------------------------------------------- the worker thread
    def _work(self) -> None:
        while True:
            with self._lock:
                while self._pending is None and not self._closing:
                    self._lock.wait()
                if self._closing:
                    return
                job, self._pending = self._pending, None
                self._running = job
            job.started = time.perf_counter()
            try:
                result = self._solve(job)
                job.wall_s = time.perf_counter() - job.started
                job.outputs = self._outputs(result, job)     # building the messages takes ~0.4 s: here too
                job.result = result
            except Exception as exc:  # noqa: BLE001 - the worker never dies: any failure is a failed plan
                text = str(exc).splitlines()[0] if str(exc) else ''
                job.error = text if isinstance(exc, PlanningError) else f'{type(exc).__name__}: {text}'
                job.wall_s = time.perf_counter() - job.started
            with self._lock:
                self._running = None
                self._done.append(job)
                self._lock.notify_all()

    def _solve(self, job: _PlanJob):
        p = job.params
        limits = self._vehicle.limits_for(p['actuation'])      # actuation can change between plans
        prev = job.previous
        # Replanning to the goal in force (~/replan, the same goal_pose again) continues its extremal's family.
        warm = prev if prev is not None and np.array_equal(prev.gd, job.gd) else None
        kernels.settled()       # the compiled kernels or none, never a mix: the batch runner's bits (kernels.settled)
        # steps 0 / integrator 'auto': the planner's own choice, exactly as auv-plan and the batch runner call it
        # (a scenario's null; they disagreed on 20 m ahead with yaw 180 deg, issue 22 item 13)
        result = plan(job.g0, job.gd, weights=tuple(p['weights']), actuation=p['actuation'],
                      steps=p['steps'] or None, integrator=None if p['integrator'] == 'auto' else p['integrator'],
                      time_law=p['time_law'], model=self.model, limits=limits,
                      margin=p['limit_fraction'], max_time=p['max_planning_time'], cancel=job.cancel,
                      warm_start=warm, stage=p['stage'], steady_disturbance=list(p['steady_disturbance']),
                      terminal_pitch='hold' if p['terminal_pitch'] == 'hold' else None)
        if not result.converged:
            raise PlanningError(f'shooting did not converge (residual {result.residual_norm:.3g})')
        traj = result.trajectory
        # T_f = 0 is a plan (a goal at the start pose: hold it), as auv-plan and the batch runner take it
        if not (math.isfinite(traj.T_f) and traj.T_f >= 0.0):
            raise PlanningError(f'the time law gave T_f = {excerpt(traj.T_f)}')
        return result

    def _outputs(self, result, job: _PlanJob) -> tuple:
        """The messages of a plan (planner/reference, planner/path), the streamed samples and the path's
        positions, from the trajectory sampled on the ``reference_dt`` / ``path_dt`` grids.

        Built in slices under the same deadline and cancel as the solve: a far goal's plan is quick to
        solve but long (T_f = 10 h is 700 000 points at 0.05 s, minutes and gigabytes of messages)."""
        p, traj = job.params, result.trajectory
        deadline = job.started + p['max_planning_time']

        def check(what: str, done: int, total: int) -> None:
            now = time.perf_counter()
            if job.cancel.is_set():
                raise PlanningTimeout(f'cancelled while building {what}', now - job.started, result.residual_norm)
            if now > deadline:
                raise PlanningTimeout(f'no plan within max_planning_time={p["max_planning_time"]:g} s: converged '
                                      f'(T_f = {traj.T_f:.6g} s), but only {done} of the {total} points of {what} '
                                      'were built by then', now - job.started, result.residual_norm)

        stamp = conversions.time_from_ns(job.start_ns)
        n_points = traj.T_f / p['reference_dt']
        if n_points > MAX_REFERENCE_POINTS:       # before any allocation (a near-zero thrust limit: 91 TiB)
            raise PlanningError(f'the plan lasts T_f = {traj.T_f:.6g} s: {n_points:.3g} points of planner/reference at '
                                f'reference_dt = {p["reference_dt"]:g} s, more than {MAX_REFERENCE_POINTS:g}')
        t = reference_times(traj.T_f, p['reference_dt'])
        g, V, V_dot = np.empty((len(t), 4, 4)), np.empty((len(t), 6)), np.empty((len(t), 6))
        points = []
        ref_msg = None
        for i in range(0, len(t), OUTPUT_SLICE):
            check('planner/reference', i, len(t))
            j = slice(i, i + OUTPUT_SLICE)
            g[j], V[j], V_dot[j] = traj.sample_many(t[j])
            part = conversions.reference_to_msg(t[j], g[j], V[j], V_dot[j], stamp, self.world_frame, self.body_frame)
            ref_msg = ref_msg or part
            points.extend(part.points)
        ref_msg.points = points
        # The streamed references are looked up in the same samples (one extremal evaluation per plan).
        sampled = SampledReference(np.arange(len(t), dtype=np.int64) * int(round(p['reference_dt'] * 1e9)), g, V, V_dot)
        t_path = reference_times(traj.T_f, p['path_dt'])
        g_path = np.empty((len(t_path), 4, 4))
        poses = []
        path_msg = None
        for i in range(0, len(t_path), OUTPUT_SLICE):
            check('planner/path', i, len(t_path))
            j = slice(i, i + OUTPUT_SLICE)
            g_path[j] = traj.sample_many(t_path[j])[0]
            part = conversions.path_to_msg(g_path[j], stamp, self.world_frame,
                                           stamps_ns=job.start_ns + np.round(t_path[j] * 1e9))
            path_msg = path_msg or part
            poses.extend(part.poses)
        path_msg.poses = poses
        return ref_msg, path_msg, sampled, g_path[:, :3, 3].copy()

    # ---------------------------------------------------------------- outcomes (executor thread)
    def _collect(self) -> None:
        """Apply the finished jobs (the hand-off timer's callback, or :meth:`wait_for_plan`)."""
        if not self._done:
            return
        while True:
            with self._lock:
                if not self._done:
                    if self._pending is None and self._running is None:
                        self._handoff.cancel()
                    return
                job = self._done.popleft()
                latest = job.seq == self._seq
            if not latest:
                self.stats['superseded'] += 1
                self.get_logger().info(f'dropped the plan for goal {_goal_text(job.gd)}: a newer goal came '
                                       f'({self.stats["superseded"]} so far)', throttle_duration_sec=LOG_THROTTLE_S)
                continue
            self._applied_seq = job.seq
            if job.result is None:
                self.stats['failures'] += 1
                self.stats['last_error'] = f'goal {_goal_text(job.gd)}: {job.error}'
                self.get_logger().error(f'planning failed for goal {_goal_text(job.gd)} after {job.wall_s:.2f} s: '
                                        f'{job.error}; keeping the previous plan')
                self._publish_diagnostics()
                continue
            self._apply(job)

    def _apply(self, job: _PlanJob) -> None:
        result = job.result
        self.stats['last_plan_wall_s'] = job.wall_s
        self.stats['plans'] += 1
        self.stats['last_error'] = ''
        self.plan = result
        self.plan_stamp_ns = job.start_ns
        ref_msg, path_msg, self.sampled, self._path_xyz = job.outputs
        self._path_marker_ns = None                       # the next markers carry the new path
        self.pub_ref.publish(ref_msg)
        self.pub_path.publish(path_msg)
        if job.params['log_file']:
            self._write_log(job.params['log_file'])
        self.get_logger().info(f'plan {self.stats["plans"]}: T_f = {result.trajectory.T_f:.3f} s, cost '
                               f'{result.cost:.6g}, residual {result.residual_norm:.2e}, {job.wall_s:.2f} s to plan')
        self._publish_diagnostics()

    def _write_log(self, log_file: str) -> None:
        import json
        from pathlib import Path
        path = Path(log_file)
        doc = dict(self.plan.to_dict(), plan_start_ns=self.plan_stamp_ns, plans=self.stats['plans'],
                   failures=self.stats['failures'])
        from auv_msgs_py.atomic import atomic_write
        try:
            atomic_write(path, json.dumps(doc, indent=1))
        except OSError as exc:
            self.get_logger().error(f'cannot write {path}: {exc}')

    # ---------------------------------------------------------------- inputs
    def _on_odom(self, data: bytes) -> None:
        self._odom_raw = data

    def _latest_odometry(self):
        """``(g, stamp_ns)`` of the latest odometry, or ``None`` (none yet, or the latest is bad: counted)."""
        from rclpy.serialization import deserialize_message
        data, self._odom_raw = self._odom_raw, None
        if data is not None:
            try:
                msg = deserialize_message(data, topics.ODOM.type)
                stamp_ns = conversions.stamp_to_ns(msg.header.stamp)
                g, _nu = conversions.odometry_to_state(msg, world_frame=self.world_frame,
                                                       body_frame=self.body_frame)
                refused = conversions.stamp_lead_refusal(stamp_ns, self.get_clock().now().nanoseconds,
                                                         int(round(self.p['max_stamp_lead'] * 1e9)))
                if refused:
                    raise conversions.ConversionError(refused)
                if stamp_ns < self._odom_stamp_ns:
                    raise conversions.ConversionError(f'stamp going backwards: {stamp_ns} ns after '
                                                      f'{self._odom_stamp_ns} ns')
            except conversions.ConversionError as exc:
                self.drops.drop(topics.ODOM.name, str(exc))
            else:
                self._odom_pose, self._odom_stamp_ns = g, stamp_ns
        return None if self._odom_pose is None else (self._odom_pose, self._odom_stamp_ns)

    def _on_goal(self, msg) -> None:
        # A transient-local publisher reaches both goal subscriptions: its message comes twice, at once.
        key = (msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec,
               tuple(getattr(msg.pose.position, a) for a in 'xyz'),
               tuple(getattr(msg.pose.orientation, a) for a in 'xyzw'))
        now = time.monotonic()
        if self._last_goal is not None and self._last_goal[0] == key and now - self._last_goal[1] < DUPLICATE_GOAL_S:
            return
        self._last_goal = (key, now)
        tol = conversions.GOAL_QUATERNION_TOLERANCE
        try:
            if msg.header.frame_id == self._enu_world_frame:
                # A REP-105 goal (RViz's "2D Goal Pose" in ``map``, ENU/FLU): converted once, here.
                gd = frames.enu_to_ned_pose(conversions.pose_stamped_to_pose(msg, frame_id=self._enu_world_frame,
                                                                             quaternion_tolerance=tol))
            else:
                gd = conversions.pose_stamped_to_pose(msg, frame_id=self.world_frame, quaternion_tolerance=tol)
        except (conversions.ConversionError, frames.FrameConversionError) as exc:
            self.drops.drop(topics.GOAL_POSE.name, str(exc))
            return
        self.request_plan(gd, 'goal_pose')

    def _on_replan(self, request, response):
        job = self.request_plan(self.goal, 'replan service')
        response.success = True
        response.message = (f'planning goal {_goal_text(job.gd)} from {_position_text(job.g0)} (request {job.seq}); '
                            'the plan comes on planner/path, the outcome on /diagnostics')
        return response

    # ---------------------------------------------------------------- outputs
    def _stream_reference(self) -> None:
        now_ns = self.get_clock().now().nanoseconds
        if self.plan is None or now_ns == 0:
            return
        g, V, V_dot = self.sampled.sample_ns(now_ns - self.plan_stamp_ns)
        stamp = conversions.time_from_ns(now_ns)
        pose = topics.POSE_REF.type(header=conversions.header_msg(stamp, self.world_frame))
        pose.pose = conversions.pose_msg_from_pq(g[:3, 3], se3_single.rotmat_to_quat_single(g))   # per-tick fast path
        self.pub_pose.publish(pose)
        self.pub_twist.publish(conversions.twist_stamped(V, stamp, self.body_frame))
        self.pub_accel.publish(conversions.accel_stamped(V_dot, stamp, self.body_frame))

    def _latest_force(self, key: str, R: np.ndarray):
        """The world-frame force ``R [X, Y, Z]`` of the latest wrench on ``key``'s topic, or None."""
        from rclpy.serialization import deserialize_message
        data = self._dist_raw.get(key)
        if data is None:
            return None
        topic = topics.get(key)
        try:
            tau = conversions.wrench_to_array(deserialize_message(data, topic.type), frame_id=self.body_frame)
        except conversions.ConversionError as exc:
            self._dist_raw[key] = None
            self.drops.drop(topic.name, str(exc))
            return None
        return R @ tau[:3]

    def _watch_disturbances(self, on: bool) -> None:
        """Subscribe the disturbance topics (raw: decoded only when drawn) while someone watches the markers:
        sim/disturbance comes every plant step, and its callbacks cost a fast lockstep run ~15 % of its CPU."""
        if on and not self._dist_subs:
            for t in (topics.SIM_DISTURBANCE, topics.DISTURBANCE_ESTIMATE):
                self._dist_raw[t.key] = None
                self._dist_subs.append(self.create_subscription(
                    t.type, t.name, lambda data, key=t.key: self._dist_raw.__setitem__(key, data), t.qos, raw=True))
        elif not on and self._dist_subs:
            for sub in self._dist_subs:
                self.destroy_subscription(sub)
            self._dist_subs, self._dist_raw = [], {}

    def _publish_markers(self) -> None:
        now_ns = self.get_clock().now().nanoseconds
        if now_ns == 0:
            return
        watched = self.pub_markers.get_subscription_count() > 0
        self._watch_disturbances(watched)
        if not watched:
            self._path_marker_ns = None                # a new watcher gets the path at once
            return
        latest = self._latest_odometry()
        vehicle = None if latest is None else latest[0]
        forces = {}
        if vehicle is not None:
            for key in self._dist_raw:
                forces[key] = self._latest_force(key, vehicle[:3, :3])
        # The path and goal (persistent markers, hundreds of points) go with a new plan and every few seconds
        # for late joiners; the vehicle and the disturbance arrows at every tick.
        resend = self._path_marker_ns is None or now_ns - self._path_marker_ns >= PATH_MARKER_PERIOD_NS
        if resend:
            self._path_marker_ns = now_ns
        self.pub_markers.publish(mission_markers(
            conversions.time_from_ns(now_ns), self.world_frame, vehicle=vehicle, goal=self.goal if resend else None,
            path=self._path_xyz if resend else None,
            disturbance=forces.get('sim_disturbance'), disturbance_estimate=forces.get('disturbance_estimate'),
            force_scale=self.p['markers.force_scale'], hull=(self.model.params.L, self.model.params.d)))

    def _diagnose_without_plan(self) -> None:
        if self.plan is None and self.stats['failures']:
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        s = self.stats
        with self._lock:
            busy = self._running or self._pending
        if self.plan is None:
            if busy is not None:
                level, message = WARN, 'planning the first plan'
            else:
                level = ERROR
                message = f'no plan: {s["last_error"]}' if s['last_error'] else 'no plan yet'
        elif s['last_error']:
            level, message = ERROR, f'last plan failed, keeping the previous one: {s["last_error"]}'
        elif self.drops.total:
            level, message = WARN, 'planned; dropped bad messages'
        else:
            level, message = OK, 'planned'
        values = {'plans': s['plans'], 'failures': s['failures'], 'superseded': s['superseded'],
                  'last_error': s['last_error'], 'last_plan_wall_s': f'{s["last_plan_wall_s"]:.3f}',
                  'goal': _goal_text(self.goal)}
        if busy is not None:
            since = time.perf_counter() - busy.started if busy.started else 0.0
            values['planning'] = f'goal {_goal_text(busy.gd)} ({busy.reason}), {since:.1f} s so far'
            if self.plan is not None:
                message += f'; planning goal {_goal_text(busy.gd)}'
        if self.plan is not None:
            values.update({'T_f': f'{self.plan.trajectory.T_f:.6f}', 'cost': f'{self.plan.cost:.9g}',
                           'residual_norm': f'{self.plan.residual_norm:.3e}',
                           'plan_start': f'{self.plan_stamp_ns * 1e-9:.6f}'})
        values.update(self.drops.as_values())
        status = make_status(f'{self.get_name()}: planner', level, message, values)
        self.pub_diag.publish(make_array(self.get_clock().now().to_msg(), [status]))

    def destroy_node(self):
        """Stop the worker (cancel a running plan where the planner allows it; the thread is a daemon, so
        a plan that cannot be stopped does not keep the process alive) and destroy the node."""
        with self._lock:
            self._closing = True
            for job in (self._pending, self._running):
                if job is not None:
                    job.cancel.set()
            self._pending = None
            self._lock.notify_all()
        self._worker.join(timeout=1.0)
        return super().destroy_node()


def main(args=None) -> int:
    """Console script ``planner_node``: ``planner_node [--ros-args -p name:=value --params-file F]``."""
    return run_node(PlannerNode, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
