"""``sim_node``: the REMUS 100 plant as a ROS 2 node, owner of simulated time.

A thin shell around :class:`auv_sim.plant.Plant` (CONVENTIONS.md, "Time"):

* publishes ``/clock`` (starting at ``clock_start`` = 1 s: time 0 means "no clock yet" to rclpy),
  ``odom`` (pose of ``body_frame`` in ``world_frame``, twist = nu in the body frame) and
  ``sim/disturbance`` (the true disturbance d applied over the step, body frame);
* applies the latest ``controller/wrench`` (saturated by the plant's actuator limits);
* **lockstep** (default): step ``k -> k+1`` runs only once the wrench stamped ``t_k`` (the stamp of
  the odometry of step ``k``) has arrived.  While waiting, the step's odometry and clock are
  re-sent every ``resend_period`` wall seconds (a best-effort sample may be lost, a subscriber may
  join late); after the first command, if the command for a step does not come within
  ``lockstep_timeout`` wall seconds the sim steps with the held command (real-time use).  A run is
  then deterministic for a given seed and as fast as the CPU allows;
* ``real_time_factor`` > 0 paces the steps against the wall clock (1 = real time); without
  lockstep the sim free-runs at that pace and applies whatever command is latest;
* ``paused`` holds the sim at its step (state still resent) until it is set false: the mission runners
  start it paused and release it once their recorder has matched every publisher;
* waiting never looks like a hang: one line at start says what the sim waits for, and while it waits
  (a first command, a step's wrench, a release) it logs that at most every ``wait_log_period`` wall
  seconds and publishes ``/diagnostics`` then too (``waiting_for``, ``waiting_s``, ``lockstep_timeout_s``,
  ``lockstep_timeouts``; WARN), since its diagnostics timer runs on the sim time that stands still.

How the run ended goes out once on ``sim/end`` (latched: ``reason`` ``duration``, ``diverged`` or the signal
that stopped the node early, with the end time); with ``exit_at_end`` the process then exits by itself
(``run_node``: :meth:`SimNode.exit_status`), which ends a ``ros2 launch`` of the mission.

Stamps are exact integers: ``t_k = clock_start + k dt`` in nanoseconds, so the controller can
answer with the same stamp and the sim can match it without rounding.

Bad wrench messages (non-finite fields, wrong frame id, stamps going backwards, stamps after the
current step, which no controller can have answered yet) are dropped with a throttled warning and
counted on ``/diagnostics``; the plant never sees them.

The node keeps the run's history (:meth:`SimNode.history`) in bounded memory: with ``log_file`` set it
streams to disk in chunks and is written as ``.npz`` when the run reaches ``duration`` or the node is
destroyed; without, the last ``history_length`` simulated seconds stay in memory.
"""

from __future__ import annotations

# First: a Ctrl-C or SIGTERM while the imports below load (a second or more) stops the node cleanly.
from auv_msgs_py.stop_signals import catch_early  # isort: skip

catch_early(__name__, 'sim_node')

import math
import time
from collections import deque

import numpy as np
from rclpy.clock import Clock, ClockType

from auv_msgs_py import conversions, se3, se3_single, topics
from auv_msgs_py.diagnostics import ERROR, OK, WARN, DropCounter, make_array, make_status
from auv_msgs_py.inputs import excerpt
from auv_msgs_py.nodes import HistoryNode, run_node
from auv_msgs_py.params import ParameterError, ParamSpec
from auv_sim.disturbances import DisturbanceConfig, Disturbances
from auv_sim.plant import DT_MAX, DT_MIN, Plant, divergence
from auv_sim.vehicle import VehicleError, load_vehicle

__all__ = ['SimNode', 'PARAMS', 'main']

NODE_NAME = 'sim_node'


def _nonempty(s: str) -> str | None:
    return None if s.strip() else 'must not be empty'


#: The slowest pace [simulated s per wall s]: 1e-300 was accepted and froze the sim (a step every 1e298 s).
MIN_REAL_TIME_FACTOR = 1e-3


def _pace_problem(value: float) -> str | None:
    if 0.0 < value < MIN_REAL_TIME_FACTOR:
        return f'must be 0 (as fast as possible) or at least {MIN_REAL_TIME_FACTOR:g}, got {value:g}'
    return None


PARAMS = [
    ParamSpec('dt', 'double', 'plant integration step = odometry period [s]', low=DT_MIN, high=DT_MAX,
              read_only=True),
    ParamSpec('steps_per_command', 'int', 'plant steps per odometry message and command (control_dt / dt)',
              low=1, high=10000, read_only=True),
    ParamSpec('clock_start', 'double', 'simulated time of the first step [s] (> 0: time 0 means "no clock")',
              low=1e-3, high=1e9, read_only=True),
    ParamSpec('duration', 'double', 'simulated run length [s] after clock_start; 0 runs until stopped',
              low=0.0, high=1e7),
    ParamSpec('lockstep', 'bool', 'advance a step only when the wrench stamped for it has arrived'),
    ParamSpec('lockstep_timeout', 'double', 'wall seconds to wait for the wrench of a step before stepping '
              'with the held command (0 waits forever); not applied before the first command', low=0.0, high=3600.0),
    ParamSpec('startup_timeout', 'double', 'wall seconds to wait for the first command before stepping '
              'anyway (0 waits forever)', low=0.0, high=3600.0),
    ParamSpec('resend_period', 'double', 'while waiting for a command, re-send the odometry and clock of the '
              'current step every this many wall seconds', low=1e-3, high=10.0),
    ParamSpec('real_time_factor', 'double', 'simulated seconds per wall second (0: as fast as possible; '
              f'required > 0 without lockstep; else at least {MIN_REAL_TIME_FACTOR:g})', low=0.0, high=1000.0,
              check=_pace_problem),
    ParamSpec('vehicle_file', 'string', "vehicle description YAML ('' = auv_sim config/remus100.yaml)",
              read_only=True),
    ParamSpec('actuation', 'string', 'which generalised forces the vehicle can apply', read_only=True,
              choices=('underactuated', 'full')),
    ParamSpec('disturbances', 'string', "disturbance preset ('paper', 'none') or a YAML file path",
              read_only=True, check=_nonempty),
    ParamSpec('seed', 'int', 'random seed of the disturbance noise', low=0, high=2**31 - 1, read_only=True),
    ParamSpec('initial_position', 'double_array', 'initial position of the body origin in NED [m]',
              length=3, low=-1e6, high=1e6, read_only=True),
    ParamSpec('initial_rpy', 'double_array', 'initial roll, pitch, yaw (Fossen zyx) [rad]', length=3,
              low=-2 * math.pi, high=2 * math.pi, read_only=True),
    ParamSpec('initial_nu', 'double_array', 'initial body twist nu = [u v w p q r] [m/s, rad/s]', length=6,
              low=-100.0, high=100.0, read_only=True),
    ParamSpec('world_frame', 'string', 'frame id of the NED world frame', read_only=True, check=_nonempty),
    ParamSpec('body_frame', 'string', 'frame id of the FRD body frame', read_only=True, check=_nonempty),
    ParamSpec('publish_clock', 'bool', 'publish /clock (the sim owns time); false when another source does'),
    ParamSpec('clock_period', 'double', 'simulated seconds between /clock messages (0: with every odometry); '
              'the other nodes only need the clock for timers (streamed references, diagnostics, watchdog)',
              low=0.0, high=10.0),
    ParamSpec('diagnostics_period', 'double', 'period of /diagnostics on the node clock [s]', low=0.01,
              high=3600.0, read_only=True),
    ParamSpec('wait_log_period', 'double', 'while waiting (for the first command, a step\'s wrench, being unpaused), '
              'log what is awaited at most this often [wall s]', low=0.0, high=3600.0, low_open=True),
    ParamSpec('paused', 'bool', 'hold the simulation at its current step (odometry and /clock are still resent); '
              'the mission runners start the sim paused and release it once the recorder has matched every '
              'publisher, so the bag holds the run from its first step'),
    ParamSpec('keep_history', 'bool', 'keep the run history (the main job reads it): with log_file it streams to '
              'disk in chunks, else the last history_length seconds stay in memory; implied by log_file',
              read_only=True),
    ParamSpec('history_length', 'double', 'without log_file: simulated seconds of history kept in memory (the '
              'oldest are dropped beyond; about 340 bytes a plant step)', low=0.0, high=1e7, low_open=True,
              read_only=True),
    ParamSpec('log_file', 'string', "write the run history (.npz) here at the end ('' = off); the history "
              'streams to <log_file>.parts/ meanwhile', read_only=True),
    ParamSpec('exit_at_end', 'bool', 'the sim_node process exits (status 0; 1 if the plant diverged) once a run '
              'with a duration has ended and sim/end says so: ros2 launch then stops the mission; false: it stays '
              'up (idle) after the end', read_only=True),
]




class SimNode(HistoryNode):
    """The simulator node; ``kwargs`` go to :class:`rclpy.node.Node` (e.g. ``parameter_overrides``).

    Raises :class:`auv_msgs_py.params.ParameterError` when a parameter is invalid at start.
    """

    def __init__(self, node_name: str = NODE_NAME, **kwargs):
        super().__init__(node_name, **kwargs)

    def _setup(self) -> None:
        self.p = self.declare_from_config('auv_sim', NODE_NAME, PARAMS, on_change=self._on_params)
        self._check_combination(self.p)

        p = self.p
        try:
            vehicle = load_vehicle(p['vehicle_file'], p['actuation'])
        except VehicleError as exc:
            raise ParameterError(f'vehicle_file: {exc}') from None
        model = vehicle.model
        self.limits = vehicle.limits
        dist_name = p['disturbances']
        try:
            if dist_name.endswith(('.yaml', '.yml')):
                dist_cfg = DisturbanceConfig.from_yaml(dist_name)
            else:
                dist_cfg = DisturbanceConfig.preset(dist_name)
        except (OSError, ValueError, KeyError) as exc:
            raise ParameterError(f'disturbances: {exc}') from None
        self.dt = p['dt']
        disturbances = Disturbances(dist_cfg, seed=p['seed'], dt=self.dt)
        g0 = se3.make_pose(se3.rpy_to_rotmat(np.array(p['initial_rpy'])), np.array(p['initial_position']))
        self.plant = Plant(model, self.limits, disturbances, dt=self.dt, g0=g0, nu0=np.array(p['initial_nu']))
        self.plant.load_kernels()      # numba's start-up cost here, before the node answers anyone

        self.world_frame, self.body_frame = p['world_frame'], p['body_frame']
        self._t0_ns = int(round(p['clock_start'] * 1e9))
        self._dt_ns = int(round(self.dt * 1e9))
        self._clock_period_ns = int(round(p['clock_period'] * 1e9))
        self._clock_sent_ns = -10**18
        self.k = 0                                  # current step: the plant is at t_k
        self.finished = False
        self.diverged = False
        self._wall_first_step: float | None = None  # perf_counter at the first step
        self.stepping_wall_s: float | None = None   # wall time from the first step to the end of the run
        self._cmd = np.zeros(6)                     # held command (body wrench)
        self._cmd_stamp_ns = -1                     # stamp of the latest accepted command
        self._have_first_cmd = False
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._waiting_since = time.monotonic()
        self._last_wait_log = time.monotonic()
        self._last_send = 0.0
        self._pace_origin: tuple[float, int] | None = None   # (wall, k) when pacing started
        self.stats = {'steps': 0, 'lockstep_timeouts': 0, 'resends': 0, 'cpu_s': 0.0}
        self._keep = p['keep_history'] or bool(p['log_file'])
        # One row per plant step k: the state at t_k and what acted on [t_k, t_k+1] (bounded: HistoryNode).
        self._steps = self.make_history({'t': ((), float), 'g': ((4, 4), float), 'nu': ((6,), float),
                                         'tau_command': ((6,), float), 'tau_applied': ((6,), float),
                                         'd': ((6,), float), 'saturated': ((6,), bool)},
                                        rows_per_second=1.0 / self.dt) if self._keep else None
        # wall s from odometry sent to its wrench received: every one with the history, the latest 2000 always
        self._latencies = self.make_history({'latency': ((), float)},
                                            rows_per_second=1.0 / (self.dt * p['steps_per_command'])) \
            if self._keep else None
        self.recent_latencies: deque[float] = deque(maxlen=2000)
        self._log_written = False

        self.drops = DropCounter(self)
        self.pub_odom = self.create_publisher(topics.ODOM.type, topics.ODOM.name, topics.ODOM.qos)
        self.pub_dist = self.create_publisher(topics.SIM_DISTURBANCE.type, topics.SIM_DISTURBANCE.name,
                                              topics.SIM_DISTURBANCE.qos)
        self.pub_clock = self.create_publisher(topics.CLOCK.type, topics.CLOCK.name, topics.CLOCK.qos)
        self.pub_diag = self.create_publisher(topics.DIAGNOSTICS.type, topics.DIAGNOSTICS.name,
                                              topics.DIAGNOSTICS.qos)
        self.pub_end = self.create_publisher(topics.SIM_END.type, topics.SIM_END.name, topics.SIM_END.qos)
        self.end_reason: str | None = None          # how the run ended (sim/end): duration, diverged, a signal
        self.sub_wrench = self.create_subscription(topics.WRENCH.type, topics.WRENCH.name, self._on_wrench,
                                                   topics.WRENCH.qos)
        self._step_timer = None
        self._make_step_timer()
        self.create_timer(p['diagnostics_period'], self._publish_diagnostics)
        self._send_state()
        self.get_logger().info(f'started: {self.waiting_for() or "free-running"}')

    # ---------------------------------------------------------------- parameters
    @staticmethod
    def _check_combination(p: dict) -> None:
        if not p['lockstep'] and p['real_time_factor'] <= 0.0:
            raise ParameterError('real_time_factor: must be > 0 when lockstep is false '
                                 f"(got {excerpt(p['real_time_factor'])}): a free-running sim needs a pace")

    def _on_params(self, changed: dict) -> None:
        # Called inside the one on-set wrapper (auv_msgs_py.params): raising refuses the change with the
        # reason, an unexpected exception too; so the combination is checked here, before anything moves.
        self._check_combination({**self.p, **changed})
        self.p.update(changed)
        if {'real_time_factor', 'lockstep'} & set(changed):
            self._make_step_timer()
        if 'clock_period' in changed:
            self._clock_period_ns = int(round(changed['clock_period'] * 1e9))
        if 'duration' in changed and not self._at_end() and not self.diverged:
            self.finished = False
            self.end_reason = None
        if changed.get('paused') is False:
            self._waiting_since = time.monotonic()
            self.get_logger().info(f'released at t = {self.stamp_ns() * 1e-9:.3f} s')
            if self.p['lockstep'] and self.p['real_time_factor'] <= 0.0 and self._have_cmd_for_step():
                self._advance()

    def _make_step_timer(self) -> None:
        """A wall-clock (steady) timer: pacing, resends and lockstep timeouts."""
        if self._step_timer is not None:
            self.destroy_timer(self._step_timer)
        rtf = self.p['real_time_factor']
        period = self.p['resend_period']
        if rtf > 0.0:
            period = min(period, max(self.dt / rtf, 1e-3))
        self._pace_origin = None
        self._step_timer_period = period
        self._last_tick = time.monotonic()
        self._step_timer = self.create_timer(period, self._on_step_timer, clock=self._wall)

    # ---------------------------------------------------------------- time and state
    def stamp_ns(self, k: int | None = None) -> int:
        """Stamp of step ``k`` (default: the current step) in nanoseconds."""
        return self._t0_ns + (self.k if k is None else k) * self._dt_ns

    @property
    def sim_time(self) -> float:
        """Current simulated time [s] since ``clock_start``."""
        return self.k * self._dt_ns * 1e-9

    def _at_end(self) -> bool:
        duration = self.p['duration']
        return duration > 0.0 and self.stamp_ns() >= self._t0_ns + int(round(duration * 1e9))

    @property
    def latencies(self) -> np.ndarray:
        """Wall seconds from each step's odometry sent to its wrench received (all kept by the history, else
        the latest 2000)."""
        if self._latencies is not None:
            return self._latencies.column('latency')
        return np.array(self.recent_latencies)

    @property
    def history_first_step(self) -> int:
        """Index of the first plant step still in :meth:`history` (> 0 once a bounded history dropped some)."""
        return 0 if self._steps is None else self._steps.dropped_rows

    def _current_state(self) -> dict[str, np.ndarray]:
        return {'t': np.array([self.sim_time]), 'g': self.plant.g[None].copy(), 'nu': self.plant.nu[None]}

    def history(self) -> dict[str, np.ndarray]:
        """The run so far: ``t`` (K+1,), ``g`` (K+1,4,4), ``nu`` (K+1,6) at the steps, and the per-step
        ``tau_command``, ``tau_applied``, ``d`` (K,6), ``saturated`` (K,6) (step k acts on [t_k, t_k+1]).
        A bounded history (no ``log_file``) starts at step :attr:`history_first_step`."""
        now = self._current_state()
        if self._steps is None:
            return {**now, **{k: np.zeros((0, 6), dtype=bool if k == 'saturated' else float)
                              for k in ('tau_command', 'tau_applied', 'd', 'saturated')}}
        out = self._steps.arrays()
        for key, value in now.items():
            out[key] = np.concatenate([out[key], value])
        return out

    def _log_content(self) -> tuple[dict, dict]:
        """What :meth:`write_log` stores: :meth:`history` (streamed from the chunks) plus the run's timing,
        latencies and outcome."""
        now = self._current_state()
        extra = dict(clock_start=self.p['clock_start'], dt=self.dt, cpu_s=self.stats['cpu_s'],
                     stepping_wall_s=np.nan if self.stepping_wall_s is None else self.stepping_wall_s,
                     diverged=self.diverged, history_first_step=self.history_first_step,
                     lockstep_timeouts=self.stats['lockstep_timeouts'])
        if self._steps is None:
            extra.update(self.history())
            extra['latencies'] = self.latencies
            return {}, extra
        streamed = {k: (self._steps, k, now[k]) if k in now else (self._steps, k) for k in self._steps.columns}
        streamed['latencies'] = (self._latencies, 'latency')
        return streamed, extra

    # ---------------------------------------------------------------- messages out
    def _send_state(self, force_clock: bool = False) -> None:
        """Publish /clock (every ``clock_period``, and with every resend) and the current step's odometry."""
        now_ns = self.stamp_ns()
        stamp = conversions.time_from_ns(now_ns)
        if self.p['publish_clock'] and (force_clock or now_ns - self._clock_sent_ns >= self._clock_period_ns):
            self.pub_clock.publish(conversions.clock_msg(stamp))
            self._clock_sent_ns = now_ns
        self.pub_odom.publish(self._odometry(stamp))
        self._last_send = time.monotonic()

    def _odometry(self, stamp):
        """``nav_msgs/Odometry`` of the plant state (what ``conversions.odometry_from_state`` builds, from its
        validated parts, with the one-pose quaternion fast path: this runs every step)."""
        g = self.plant.g
        msg = topics.ODOM.type(header=conversions.header_msg(stamp, self.world_frame),
                               child_frame_id=self.body_frame)
        msg.pose.pose = conversions.pose_msg_from_pq(g[:3, 3], se3_single.rotmat_to_quat_single(g), 'pose.pose')
        msg.twist.twist = conversions.twist_msg(self.plant.nu)
        return msg

    # ---------------------------------------------------------------- commands in
    def _on_wrench(self, msg) -> None:
        try:
            stamp_ns = conversions.stamp_to_ns(msg.header.stamp)
            tau = conversions.wrench_to_array(msg, frame_id=self.body_frame)
        except conversions.ConversionError as exc:
            self.drops.drop(topics.WRENCH.name, str(exc))
            return
        if stamp_ns > self.stamp_ns():
            # a command answers odometry the sim has published: none can be stamped after the current step
            # (taken, a far-future stamp would make every later command look old: issue 11, item 2)
            self.drops.drop(topics.WRENCH.name, f'stamp ahead of the simulation: {stamp_ns} ns > '
                            f'{self.stamp_ns()} ns')
            return
        if stamp_ns < self._cmd_stamp_ns:
            self.drops.drop(topics.WRENCH.name, f'stamp going backwards: {stamp_ns} ns after {self._cmd_stamp_ns} ns')
            return
        if stamp_ns == self._cmd_stamp_ns:
            return                                   # the answer to a resent odometry: already have it
        if self.p['lockstep'] and stamp_ns != self.stamp_ns():
            return                                   # a late answer to an earlier step: ignore
        if stamp_ns == self.stamp_ns():
            latency = time.monotonic() - self._last_send
            self.recent_latencies.append(latency)
            if self._latencies is not None:
                self._latencies.append(latency=latency)
        self._cmd = tau
        self._cmd_stamp_ns = stamp_ns
        self._have_first_cmd = True
        if self.p['lockstep'] and self.p['real_time_factor'] <= 0.0 and not self.p['paused']:
            self._advance()

    def waiting_for(self) -> str:
        """What the sim waits for before its next step ('' when it is not waiting)."""
        if self.finished:
            return ''
        if self.p['paused']:
            return f'paused at t = {self.stamp_ns() * 1e-9:.3f} s: waiting to be released (parameter paused)'
        if not self.p['lockstep'] or self._have_cmd_for_step():
            return ''
        what = 'the first controller/wrench' if not self._have_first_cmd else 'controller/wrench'
        timeout = self.p['lockstep_timeout'] if self._have_first_cmd else self.p['startup_timeout']
        limit = f'{timeout:g} s, then it steps with the held command' if timeout > 0 else 'no timeout'
        return f'waiting for {what} stamped t = {self.stamp_ns() * 1e-9:.3f} s (lockstep; {limit})'

    def _log_waiting(self, now: float) -> None:
        """A waiting sim never looks hung: what it waits for, at most every ``wait_log_period`` wall seconds."""
        period = self.p['wait_log_period']
        if now - self._waiting_since < period or now - self._last_wait_log < period:
            return
        self._last_wait_log = now
        subs = self.pub_odom.get_subscription_count()
        self.get_logger().warning(f'still {self.waiting_for()}: {now - self._waiting_since:.1f} s so far; '
                                  f'{subs} subscriber(s) on odom, odometry resent {self.stats["resends"]} times')
        self._publish_diagnostics()          # its timer runs on sim time, which stands still while waiting

    def _stop_stepping(self, reason: str) -> None:
        if self._wall_first_step is not None:
            self.stepping_wall_s = time.perf_counter() - self._wall_first_step
        if self.p['log_file']:
            self.write_log()
        self._announce_end(reason)

    def _announce_end(self, reason: str) -> None:
        """Say on ``sim/end`` (latched) how the run ended: ``duration`` (reached), ``diverged``, or the signal
        that stopped the node (``SIGINT``, ``SIGTERM``, ``parent``: its runner died)."""
        self.end_reason = reason
        t, duration = self.stamp_ns() * 1e-9, self.p['duration']
        if reason == 'duration':
            level, message = OK, f'the run reached its duration ({duration:g} s) at t = {t:.3f} s'
        elif reason == 'diverged':
            level, message = ERROR, f'stopped: the plant diverged at t = {t:.3f} s'
        elif duration > 0.0:
            level, message = WARN, (f'interrupted by {reason} at t = {t:.3f} s, {self.sim_time:.3f} s into a run of '
                                    f'{duration:g} s')
        else:
            level, message = OK, f'stopped by {reason} at t = {t:.3f} s (a run without a duration)'
        values = {'reason': reason, 'end_time_s': f'{t:.9f}', 'sim_time_s': f'{self.sim_time:.9f}',
                  'duration_s': f'{duration:g}', 'steps': self.stats['steps']}
        self.pub_end.publish(make_status(f'{self.get_name()}: run', level, message, values))

    def _linger(self, timeout_s: float = 1.0) -> None:
        """Before the process goes: let the matched subscribers acknowledge the last odometry and sim/end."""
        from rclpy.duration import Duration
        for pub in (self.pub_odom, self.pub_end):
            pub.wait_for_all_acked(Duration(seconds=timeout_s))

    def exit_status(self) -> int | None:
        """For ``run_node``: with ``exit_at_end``, once a run with a duration (or a diverged one) has ended and
        said so on sim/end: 0 (1 if diverged); else None (keep spinning)."""
        if not (self.finished and self.p['exit_at_end'] and (self.p['duration'] > 0.0 or self.diverged)):
            return None
        self._linger()
        return 1 if self.diverged else 0

    def stopping(self, reason: str, executor) -> None:
        """Stopped by a signal (``run_node``): a run not ended yet is announced as cut short, with the reason."""
        if not self.finished:
            self.finished = True
            self._stop_stepping(reason)
        self._linger()

    def _have_cmd_for_step(self) -> bool:
        return self._cmd_stamp_ns == self.stamp_ns()

    def _on_step_timer(self) -> None:
        if self.finished:
            return
        now = time.monotonic()
        p = self.p
        gap = now - self._last_tick
        self._last_tick = now
        if gap > max(20 * self._step_timer_period, 0.5):
            # this process did not run for a while (SIGSTOP, a starved machine): that time is not the
            # controller's; the command for the step may be waiting in the queue, so do not time it out
            self._waiting_since += gap
            self._last_send = now
        if p['paused']:
            self._pace_origin = None
            self._log_waiting(now)
            if now - self._last_send >= p['resend_period']:
                self._send_state(force_clock=True)
            return
        rtf = p['real_time_factor']
        if rtf > 0.0:
            if self._pace_origin is None:
                self._pace_origin = (now, self.k)
            wall0, k0 = self._pace_origin
            due = wall0 + (self.k - k0) * self.dt / rtf
            if now + 1e-4 < due:
                return
            if not p['lockstep'] or self._have_cmd_for_step():
                self._advance()
                return
        waited = now - self._waiting_since
        timeout = p['lockstep_timeout'] if self._have_first_cmd else p['startup_timeout']
        if timeout > 0.0 and waited > timeout:
            self.stats['lockstep_timeouts'] += 1
            self.get_logger().warning(
                f'no wrench for t = {self.stamp_ns() * 1e-9:.3f} s within {timeout} s: stepping with the held '
                f'command ({self.stats["lockstep_timeouts"]} timeouts so far)', throttle_duration_sec=2.0)
            self._advance()
        else:
            self._log_waiting(now)
            if now - self._last_send >= p['resend_period']:
                self.stats['resends'] += 1
                self._send_state(force_clock=True)

    def _advance(self) -> None:
        """``steps_per_command`` plant steps with the held command, then publish the new state."""
        if self.finished:
            return
        cpu0 = time.perf_counter()
        if self._wall_first_step is None:
            self._wall_first_step = cpu0
        hist = self._steps
        for _ in range(self.p['steps_per_command']):
            k_stamp = conversions.time_from_ns(self.stamp_ns())
            t_k, g_k, nu_k = self.sim_time, self.plant.g, self.plant.nu      # plant.step replaces plant.g
            try:
                result = self.plant.step(self._cmd)
            except (ValueError, FloatingPointError) as exc:
                self.finished = self.diverged = True
                self.get_logger().error(f'the plant step failed at t = {self.sim_time:.3f} s: {exc}: stopping')
                self._publish_diagnostics()
                self._stop_stepping('diverged')
                return
            if hist is not None:
                hist.append(t=t_k, g=g_k, nu=nu_k, tau_command=self._cmd, tau_applied=result.tau_applied,
                            d=result.d, saturated=result.saturated)
            self.pub_dist.publish(conversions.wrench_stamped(result.d, k_stamp, self.body_frame))
            self.k += 1
            self.stats['steps'] += 1
            why = divergence(self.plant.g, self.plant.nu)
            if why:
                # Never publish a NaN or a blown-up state: stop the run and say so (diagnostics ERROR), no crash.
                self.finished = self.diverged = True
                self.get_logger().error(f'the plant diverged ({why}) at step {self.k}, t = {self.sim_time:.3f} s '
                                        f'(command {self._cmd.tolist()}): stopping the simulation')
                self._publish_diagnostics()
                self._stop_stepping('diverged')
                return
            if self._at_end():
                break
        self._waiting_since = self._last_wait_log = time.monotonic()
        self._send_state(force_clock=self._at_end())
        if self._at_end():
            self.finished = True
            self.get_logger().info(f'reached the end of the run at t = {self.stamp_ns() * 1e-9:.3f} s')
            self._stop_stepping('duration')
        self.stats['cpu_s'] += time.perf_counter() - cpu0

    # ---------------------------------------------------------------- diagnostics
    def _publish_diagnostics(self) -> None:
        if self.drops.total or self.stats['lockstep_timeouts']:
            level, message = WARN, 'running; dropped commands or lockstep timeouts'
        else:
            level, message = OK, 'finished' if self.finished else 'running'
        if self.diverged:
            level, message = ERROR, 'stopped: the plant diverged (non-finite or blown-up state)'
        waiting = self.waiting_for()
        waited = time.monotonic() - self._waiting_since if waiting else 0.0
        if waiting and waited >= self.p['wait_log_period'] and level == OK:
            level, message = WARN, f'{waiting} for {waited:.1f} s'
        values = {'sim_time': f'{self.stamp_ns() * 1e-9:.6f}', 'steps': self.stats['steps'],
                  'waiting_for': waiting or 'nothing', 'waiting_s': f'{waited:.3f}',
                  'lockstep_timeout_s': self.p['lockstep_timeout'], 'startup_timeout_s': self.p['startup_timeout'],
                  'lockstep': self.p['lockstep'], 'lockstep_timeouts': self.stats['lockstep_timeouts'],
                  'resends': self.stats['resends'], 'real_time_factor': self.p['real_time_factor'],
                  'finished': self.finished, 'end_reason': self.end_reason or 'none',
                  'command': np.array2string(self._cmd, precision=4)}
        if self.recent_latencies:
            recent = np.array(self.recent_latencies) * 1e3
            values['odom_to_wrench_ms_median'] = f'{np.median(recent):.3f}'
            values['odom_to_wrench_ms_p99'] = f'{np.percentile(recent, 99):.3f}'
        values.update(self.drops.as_values())
        status = make_status(f'{self.get_name()}: simulator', level, message, values)
        self.pub_diag.publish(make_array(conversions.time_from_ns(self.stamp_ns()), [status]))



def main(args=None) -> int:
    """Console script ``sim_node``: ``sim_node [--ros-args -p name:=value --params-file F]``."""
    return run_node(SimNode, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
