"""``controller_node``: disturbance observer (16)-(17) + guidance + outer loop (22) as a ROS 2 node.

A thin shell around the controller core that the batch runner uses too (so a lockstep ROS run
reproduces a batch run): on each ``odom`` message it samples the reference at the odometry's
stamp, runs the core, and answers with ``controller/wrench`` stamped with the *same* stamp (the
sim's lockstep waits for exactly that stamp), plus ``controller/disturbance_estimate``.

Where the reference comes from (parameter ``reference_source``):

* ``trajectory`` -- ``planner/reference``: the whole planned trajectory (latched, transient local),
  sampled at the odometry stamp: exactly at a point when the stamps fall on the plan's grid
  (``reference_dt`` = sim ``dt``), else interpolated (:class:`SampledReference`).  This is what
  makes a lockstep run reproduce the batch runner.
* ``stream`` -- the latest ``planner/pose_ref``, ``twist_ref``, ``accel_ref`` at or before the
  odometry stamp (for planners that only stream); its age is the reference age.
* ``auto`` (default) -- the trajectory when one has been received, else the stream.

Controller settings (``auv_controller.settings.SETTINGS``): every gain and switch is its own typed
parameter (``k3`` and ``K0`` per axis, ``observer``, ``guidance``, ``los.lookahead``, ``los.hold_mode``,
..., ``pose_full.k_p``), described and validated; a change on a running node rebuilds the core, which
goes on from the old one's state (``ControllerCore.continue_from``: the observer's estimate, the hold,
the guidance's warm starts; only what the change makes invalid starts afresh) and fades the old
settings' wrench demand into the new one's over ``transfer_time``, so a live gain change does not kick
the vehicle; a change the core refuses is refused with its reason.  ``dt`` is
read-only (the sim's command period fixes it).

Waiting is never silent: with no odometry or no reference for ``wait_log_period`` wall seconds, the
node logs what it waits for (at most that often) and publishes ``/diagnostics`` (its timers run on the
node clock, which stands still when the sim that publishes ``/clock`` is stopped).

Watchdog (``watchdog_timeout``, default 0.5 s of node time): with no odometry for longer than
that, or no usable reference (none yet, or a streamed one older than that), the node commands
a zero wrench and reports ERROR on ``/diagnostics`` until data returns; the observer restarts from
the first odometry after an outage.

Bad ``odom`` and reference messages (non-finite fields, non-unit quaternions, wrong frame ids,
stamps going backwards, odometry stamped more than ``max_stamp_lead`` ahead of the node clock) are
dropped with a throttled warning and counted on ``/diagnostics``.  Odometry taken before the first
``/clock`` (when no lead can be judged) that turns out to lie in the future once the clock runs is
forgotten, so it cannot make later odometry look old; the watchdog's silence is measured from the
reception time when the stamp is ahead of it, so it never goes negative.
After the sim's ``sim/end`` (the run ended) the node is idle and quiet (no watchdog, no waiting lines) until
odometry stamped after the end arrives.
An odometry message with the stamp just answered (a lockstep resend) gets the same answer again
without running the core twice.  No non-finite number is ever published.
"""

from __future__ import annotations

# First: a Ctrl-C or SIGTERM while the imports below load (a second or more) stops the node cleanly.
from auv_msgs_py.stop_signals import catch_early  # isort: skip

catch_early(__name__, 'controller_node')

import time

import numpy as np
from rclpy.clock import Clock, ClockType

from auv_controller.core import ConfigError, ControllerCore
from auv_controller.settings import SETTING_NAMES, SETTINGS, config_from_settings
from auv_msgs_py import conversions, topics
from auv_msgs_py.diagnostics import ERROR, OK, WARN, DropCounter, make_array, make_status
from auv_msgs_py.inputs import excerpt
from auv_msgs_py.nodes import HistoryNode, run_node
from auv_msgs_py.params import ParameterError, ParamSpec
from auv_planner.reference import LatestSample, SampledReference
from auv_sim.vehicle import VehicleError, load_vehicle

__all__ = ['ControllerNode', 'PARAMS', 'controller_vehicle', 'main']

NODE_NAME = 'controller_node'


def _nonempty(s: str) -> str | None:
    return None if s.strip() else 'must not be empty'


def controller_vehicle(p: dict):
    """The controller's own vehicle (``auv_sim.vehicle.Vehicle``) from its parameters ``vehicle_file``,
    ``actuation``, ``model_scale`` and ``model_seed`` (-1: uniform scaling): what the node and a replay use."""
    return load_vehicle(p['vehicle_file'], p['actuation'], scale=p['model_scale'],
                        seed=None if p['model_seed'] < 0 else p['model_seed'])


PARAMS = [
    ParamSpec('actuation', 'string', 'which generalised forces the vehicle can apply', read_only=True,
              choices=('underactuated', 'full')),
    ParamSpec('vehicle_file', 'string', "the controller's vehicle model YAML ('' = auv_sim default)",
              read_only=True),
    ParamSpec('model_scale', 'double', "scale of the controller model's inertia and hydrodynamic terms "
              '(model mismatch; 1 = the vehicle file)', low=0.1, high=10.0, read_only=True),
    ParamSpec('model_seed', 'int', 'seed of a random per-coefficient mismatch of model_scale (-1: uniform '
              'scaling)', low=-1, high=2**31 - 1, read_only=True),
    ParamSpec('watchdog_timeout', 'double', 'no odometry or no reference for longer than this [s, node clock]: '
              'zero wrench and ERROR', low=0.01, high=3600.0),
    ParamSpec('max_stamp_lead', 'double', 'odometry stamped further ahead of the node clock than this [s] is '
              'dropped and counted (it would make every later message look old); must exceed the sim\'s '
              'clock_period', low=0.0, high=3600.0, low_open=True),
    ParamSpec('wait_log_period', 'double', 'with no odometry or no reference for this long [wall s], log what is '
              'awaited (at most this often) and publish /diagnostics: the node clock of a stopped sim stands still',
              low=0.0, high=3600.0, low_open=True),
    ParamSpec('reference_source', 'string', 'trajectory (planner/reference), stream (pose/twist/accel_ref) or '
              'auto (trajectory when received)', choices=('auto', 'trajectory', 'stream')),
    ParamSpec('world_frame', 'string', 'frame id of the NED world frame', read_only=True, check=_nonempty),
    ParamSpec('body_frame', 'string', 'frame id of the FRD body frame', read_only=True, check=_nonempty),
    ParamSpec('diagnostics_period', 'double', 'period of /diagnostics on the node clock [s]', low=0.01,
              high=3600.0, read_only=True),
    ParamSpec('keep_history', 'bool', 'keep the control history (the main job reads it): with log_file it '
              'streams to disk in chunks, else the last history_length seconds stay in memory; implied by '
              'log_file', read_only=True),
    ParamSpec('history_length', 'double', 'without log_file: seconds of control history kept in memory (the '
              'oldest are dropped beyond; about 450 bytes a control step)', low=0.0, high=1e7, low_open=True,
              read_only=True),
    ParamSpec('log_file', 'string', "write the control history (.npz) here when the node stops ('' = off); "
              'the history streams to <log_file>.parts/ meanwhile', read_only=True),
    *SETTINGS,          # the controller settings: gains, switches, guidance (auv_controller.settings)
]




class ControllerNode(HistoryNode):
    """The controller node; ``kwargs`` go to :class:`rclpy.node.Node` (e.g. ``parameter_overrides``).

    Raises :class:`auv_msgs_py.params.ParameterError` when a parameter is invalid at start.
    ``core`` is the :class:`auv_controller.core.ControllerCore` (built when the first reference arrives).
    """

    def __init__(self, node_name: str = NODE_NAME, **kwargs):
        super().__init__(node_name, **kwargs)

    def _setup(self) -> None:
        self.p = self.declare_from_config('auv_controller', NODE_NAME, PARAMS, on_change=self._on_params)
        self.config = self._make_config(self.p)
        p = self.p
        self.model, self.limits = self._make_model(p)
        self.world_frame, self.body_frame = p['world_frame'], p['body_frame']

        self.core = None
        self._epoch_ns: int | None = None          # core time 0 (the first odometry answered)
        self._reference: SampledReference | None = None
        self._reference_stamp_ns = -1
        self._stream = LatestSample()
        self._odom_stamp_ns = -1
        # Silence is measured on the odometry's own stamps against the node clock (the same sim time),
        # never from the node clock at reception: that reads 0 until the first /clock arrives.
        self._last_odom_stamp_ns: int | None = None
        self._first_odom_stamp_ns: int | None = None
        self._answer = None                        # (stamp_ns, wrench msg, estimate msg): resends
        self.state = 'waiting'                     # waiting | ok | no_odometry | no_reference
        self._state_reason = 'no odometry or reference yet'
        self.stats = {'steps': 0, 'zero_commands': 0, 'outages': 0, 'resends': 0, 'core_errors': 0,
                      'cpu_s': 0.0}
        self._sat_count = np.zeros(6, dtype=np.int64)
        self._last_step = None
        self._log_written = False
        self._keep = p['keep_history'] or bool(p['log_file'])
        v6 = ((6,), float)
        self._hist = self.make_history({'t_ns': ((), np.int64), 'tau': v6, 'tau_demand': v6, 'saturated': ((6,), bool),
                                        'd_hat': v6, 'g_star': ((4, 4), float), 'V_star': v6, 'V_star_dot': v6,
                                        'V_ref': v6}, rows_per_second=1.0 / p['dt']) if self._keep else None
        self.drops = DropCounter(self)

        self.pub_wrench = self.create_publisher(topics.WRENCH.type, topics.WRENCH.name, topics.WRENCH.qos)
        self.pub_estimate = self.create_publisher(topics.DISTURBANCE_ESTIMATE.type, topics.DISTURBANCE_ESTIMATE.name,
                                                  topics.DISTURBANCE_ESTIMATE.qos)
        self.pub_diag = self.create_publisher(topics.DIAGNOSTICS.type, topics.DIAGNOSTICS.name,
                                              topics.DIAGNOSTICS.qos)
        self.create_subscription(topics.ODOM.type, topics.ODOM.name, self._on_odom, topics.ODOM.qos)
        self.create_subscription(topics.REFERENCE.type, topics.REFERENCE.name, self._on_reference,
                                 topics.REFERENCE.qos)
        # The sim's end of the run: the silence of odometry after it is no outage (quiet, no zero commands).
        self.run_end: tuple[str, int] | None = None     # (reason, stamp of the last step) from sim/end
        self.create_subscription(topics.SIM_END.type, topics.SIM_END.name, self._on_sim_end, topics.SIM_END.qos)
        self._stream_subs: list = []
        self._update_stream_subscriptions()
        self._watchdog_timer = self.create_timer(p['watchdog_timeout'] / 4.0, self._watchdog)
        self.create_timer(p['diagnostics_period'], self._publish_diagnostics)
        self._odom_wall: float | None = None       # time.monotonic() of the latest odometry received
        self._ref_wall: float | None = None
        self._start_wall = time.monotonic()
        self._last_wait_log = self._start_wall
        self._wait_timer = self.create_timer(min(p['wait_log_period'] / 4.0, 1.0), self._log_waiting,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))

    # ---------------------------------------------------------------- configuration
    @staticmethod
    def _make_config(p: dict):
        """The :class:`ControllerConfig` of the parameters ``p`` (``auv_controller.settings``)."""
        try:
            return config_from_settings(p)
        except ConfigError as exc:
            raise ParameterError(str(exc)) from None

    def _make_model(self, p: dict):
        try:
            vehicle = controller_vehicle(p)
        except VehicleError as exc:
            raise ParameterError(f'vehicle_file: {exc}') from None
        return vehicle.model, vehicle.limits

    def _on_params(self, changed: dict) -> None:
        """Apply accepted parameter changes.  Raising refuses the whole change (auv_msgs_py.params), so
        everything that can fail is built before anything is replaced."""
        settings = sorted(set(changed) & set(SETTING_NAMES))
        if settings:
            config = self._make_config({**self.p, **changed})
            core, restarted = None, []
            if self.core is not None:
                # bumpless: the new core goes on from the old one's estimate, hold and warm starts
                core = self._new_core(self.core.trajectory, config)
                restarted = core.continue_from(self.core)
            self.p.update(changed)
            self.config, self.core = config, core
            kept = '' if core is None else ('; started afresh: ' + ', '.join(restarted) if restarted else
                                            '; observer estimate, hold and guidance state kept')
            if core is not None and core.transfer_from is not None:
                kept += f'; the wrench goes over within {config.transfer_time:g} s'
            self.get_logger().info('controller settings changed: '
                                   + ', '.join(f'{n} = {excerpt(changed[n])}' for n in settings) + kept)
        self.p.update(changed)
        if 'reference_source' in changed:
            self._update_stream_subscriptions()
        if 'wait_log_period' in changed:
            self.destroy_timer(self._wait_timer)
            self._wait_timer = self.create_timer(min(changed['wait_log_period'] / 4.0, 1.0), self._log_waiting,
                                                 clock=Clock(clock_type=ClockType.STEADY_TIME))
        if 'watchdog_timeout' in changed:
            self.destroy_timer(self._watchdog_timer)
            self._watchdog_timer = self.create_timer(changed['watchdog_timeout'] / 4.0, self._watchdog)

    def _new_core(self, trajectory, config=None):
        try:
            return ControllerCore(trajectory, self.model, self.limits, config or self.config,
                                  actuation=self.p['actuation'])
        except ConfigError as exc:
            raise ParameterError(str(exc)) from None

    def _update_stream_subscriptions(self) -> None:
        """Subscribe the streamed references only while they can be used: ``stream``, or ``auto`` before
        the first trajectory (three callbacks at the planner's rate that a trajectory run never reads)."""
        source = self.p['reference_source']
        wanted = source == 'stream' or (source == 'auto' and self._reference is None)
        if wanted and not self._stream_subs:
            self._stream_subs = [
                self.create_subscription(topics.POSE_REF.type, topics.POSE_REF.name, self._on_pose_ref,
                                         topics.POSE_REF.qos),
                self.create_subscription(topics.TWIST_REF.type, topics.TWIST_REF.name, self._on_twist_ref,
                                         topics.TWIST_REF.qos),
                self.create_subscription(topics.ACCEL_REF.type, topics.ACCEL_REF.name, self._on_accel_ref,
                                         topics.ACCEL_REF.qos)]
        elif not wanted and self._stream_subs:
            for sub in self._stream_subs:
                self.destroy_subscription(sub)
            self._stream_subs = []

    # ---------------------------------------------------------------- references in
    def _on_reference(self, msg) -> None:
        try:
            stamp_ns = conversions.stamp_to_ns(msg.header.stamp)
            data = conversions.reference_to_arrays(msg, frame_id=self.world_frame, joint_name=self.body_frame)
            reference = SampledReference(data.t_ns, data.poses, data.V, data.V_dot)
        except (conversions.ConversionError, ValueError) as exc:
            self.drops.drop(topics.REFERENCE.name, str(exc))
            return
        if stamp_ns < self._reference_stamp_ns:
            self.drops.drop(topics.REFERENCE.name, f'stamp going backwards: plan starting {stamp_ns} ns after one '
                            f'starting {self._reference_stamp_ns} ns')
            return
        self._reference = reference
        self._reference_stamp_ns = stamp_ns
        self._plan_adapter = None
        self._update_stream_subscriptions()
        self.get_logger().info(f'new reference: {len(reference.t_ns)} samples, {reference.T_end:.2f} s, '
                               f'starting at t = {stamp_ns * 1e-9:.3f} s')

    def _on_stream(self, msg, key: str, topic: str, convert) -> None:
        try:
            stamp_ns = conversions.stamp_to_ns(msg.header.stamp)
            value = convert(msg)
        except conversions.ConversionError as exc:
            self.drops.drop(topic, str(exc))
            return
        refused = self._stream.update(key, value, stamp_ns)
        if refused:
            self.drops.drop(topic, refused)

    def _on_pose_ref(self, msg) -> None:
        self._on_stream(msg, 'pose', topics.POSE_REF.name,
                        lambda m: conversions.pose_stamped_to_pose(m, frame_id=self.world_frame))

    def _on_twist_ref(self, msg) -> None:
        self._on_stream(msg, 'twist', topics.TWIST_REF.name,
                        lambda m: conversions.twist_to_array(m, frame_id=self.body_frame))

    def _on_accel_ref(self, msg) -> None:
        self._on_stream(msg, 'accel', topics.ACCEL_REF.name,
                        lambda m: conversions.accel_to_array(m, frame_id=self.body_frame))

    def _select_reference(self, stamp_ns: int):
        """``(trajectory for the core, age [s], source)`` or ``(None, reason, None)``."""
        source = self.p['reference_source']
        if source != 'stream' and self._reference is not None:
            if getattr(self, '_plan_adapter', None) is None:
                self._plan_adapter = self._reference.on_clock(self._reference_stamp_ns - self._epoch_ns)
            return self._plan_adapter, 0.0, 'trajectory'
        if source != 'trajectory':
            if self._stream.complete():
                age = (stamp_ns - self._stream.oldest_ns()) * 1e-9
                if age <= self.p['watchdog_timeout']:
                    return self._stream, age, 'stream'
                return None, f'streamed reference is {age:.3f} s old', None
            if source == 'stream':
                return None, 'no streamed reference yet', None
        return None, 'no reference yet', None

    def _on_sim_end(self, msg) -> None:
        values = {kv.key: kv.value for kv in msg.values}
        try:
            end_ns = int(round(float(values['end_time_s']) * 1e9))
        except (KeyError, ValueError):
            self.drops.drop(topics.SIM_END.name, f'no end_time_s in {sorted(values)}')
            return
        self.run_end = (values.get('reason', 'unknown'), end_ns)
        self.get_logger().info(f'the run ended ({msg.message}): idle until odometry stamped after '
                               f't = {end_ns * 1e-9:.3f} s arrives')

    # ---------------------------------------------------------------- odometry: the control step
    def _log_waiting(self) -> None:
        """Wall-clock check (a steady timer): what the node waits for, if it has waited ``wait_log_period``."""
        if self.run_end is not None:
            return                                   # the sim said the run ended: nothing to wait for
        now = time.monotonic()
        period = self.p['wait_log_period']
        if now - self._last_wait_log < period:
            return
        waits = []
        if self._odom_wall is None or now - self._odom_wall >= period:
            since = now - (self._odom_wall or self._start_wall)
            clock = self.get_clock().now().nanoseconds * 1e-9
            waits.append(f'odom: none for {since:.1f} s of wall time ({self.count_publishers(topics.ODOM.name)} '
                         f'publisher(s); node clock at {clock:.3f} s)')
        if self._reference is None and not self._stream.complete():
            waits.append(f'a reference on {topics.REFERENCE.name} (none yet after {now - self._start_wall:.1f} s)')
        if waits:
            self._last_wait_log = now
            self.get_logger().warning('waiting for ' + '; '.join(waits))
            self._publish_diagnostics()          # its timer runs on the node clock, which a stopped sim stops

    def _on_odom(self, msg) -> None:
        self._odom_wall = time.monotonic()
        cpu0 = time.perf_counter()
        try:
            self._control(msg)
        finally:
            self.stats['cpu_s'] += time.perf_counter() - cpu0

    def _control(self, msg) -> None:
        try:
            stamp_ns = conversions.stamp_to_ns(msg.header.stamp)
            g, nu = conversions.odometry_to_state(msg, world_frame=self.world_frame, body_frame=self.body_frame)
        except conversions.ConversionError as exc:
            self.drops.drop(topics.ODOM.name, str(exc))
            return
        now_ns = self.get_clock().now().nanoseconds
        lead_ns = int(round(self.p['max_stamp_lead'] * 1e9))
        refused = conversions.stamp_lead_refusal(stamp_ns, now_ns, lead_ns)
        if refused:
            self.drops.drop(topics.ODOM.name, refused)
            return
        if stamp_ns < self._odom_stamp_ns:
            if conversions.stamp_lead_refusal(self._odom_stamp_ns, now_ns, lead_ns):
                self._forget_future_odometry(now_ns)
            else:
                self.drops.drop(topics.ODOM.name,
                                f'stamp going backwards: {stamp_ns} ns after {self._odom_stamp_ns} ns')
                return
        if self.run_end is not None and stamp_ns > self.run_end[1]:
            self.run_end = None                      # the run goes on (a longer duration was set)
        if self._answer is not None and self._answer[0] == stamp_ns:
            self.stats['resends'] += 1                # a lockstep resend: same answer, core not run twice
            self.pub_wrench.publish(self._answer[1])
            self.pub_estimate.publish(self._answer[2])
            return
        self._odom_stamp_ns = stamp_ns
        # the watchdog's reference point: the stamp, or the reception time if the stamp is ahead of it
        self._last_odom_stamp_ns = stamp_ns if now_ns <= 0 else min(stamp_ns, now_ns)
        if self._first_odom_stamp_ns is None:
            self._first_odom_stamp_ns = stamp_ns
        if self._epoch_ns is None:
            self._epoch_ns = stamp_ns
        trajectory, age, source = self._select_reference(stamp_ns)
        if trajectory is None:
            waited = (stamp_ns - self._first_odom_stamp_ns) * 1e-9   # lockstep start-up: stays 0
            if self._reference is None and not self._stream.complete() and waited <= self.p['watchdog_timeout'] \
                    and self.state == 'waiting':
                return                                # start-up: the sim waits for our first answer
            self._outage('no_reference', age)
            self._publish_zero(stamp_ns)
            return
        if self.core is None:
            self.core = self._new_core(trajectory)
        elif self.core.trajectory is not trajectory:
            self.core.set_trajectory(trajectory)
        if self.state != 'ok':
            if self.state != 'waiting':
                self.get_logger().info(f'odometry and reference back ({self._state_reason} before): control resumed')
            self.state, self._state_reason = 'ok', ''
        try:
            step = self.core.step((stamp_ns - self._epoch_ns) * 1e-9, g, nu)
            if not (np.all(np.isfinite(step.tau)) and np.all(np.isfinite(step.d_hat))):
                raise FloatingPointError(f'non-finite command {excerpt(step.tau)}')
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
            self.stats['core_errors'] += 1
            self.get_logger().error(f'controller core failed, commanding zero: {exc}', throttle_duration_sec=2.0)
            self.core.reset()
            self._publish_zero(stamp_ns)
            return
        stamp = conversions.time_from_ns(stamp_ns)
        wrench = conversions.wrench_stamped(step.tau, stamp, self.body_frame)
        estimate = conversions.wrench_stamped(step.d_hat, stamp, self.body_frame)
        self.pub_wrench.publish(wrench)
        self.pub_estimate.publish(estimate)
        self._answer = (stamp_ns, wrench, estimate)
        self._last_step, self._last_source, self._last_age = step, source, age
        self.stats['steps'] += 1
        self._sat_count += step.saturated
        if self._hist is not None:
            self._hist.append(t_ns=stamp_ns, tau=step.tau, tau_demand=step.tau_demand, saturated=step.saturated,
                              d_hat=step.d_hat, g_star=step.g_star, V_star=step.V_star, V_star_dot=step.V_star_dot,
                              V_ref=step.V_ref)

    def _publish_zero(self, stamp_ns: int) -> None:
        wrench = conversions.wrench_stamped(np.zeros(6), conversions.time_from_ns(stamp_ns), self.body_frame)
        self.pub_wrench.publish(wrench)
        self.stats['zero_commands'] += 1

    def _outage(self, state: str, reason: str) -> None:
        if self.state != state:
            self.stats['outages'] += 1
            self.get_logger().error(f'watchdog: {reason}: commanding zero wrench until data returns')
            self.state, self._state_reason = state, reason
            if self.core is not None:
                self.core.reset()                   # the observer restarts when data returns
            self._answer = None
            self._publish_diagnostics()

    def _forget_future_odometry(self, now_ns: int) -> None:
        """Odometry taken before the clock ran lies in the future of the clock now: forget it (and the
        epoch and the observer history built on it), so the next good odometry starts the loop again."""
        self.drops.drop(topics.ODOM.name, f'stamp ahead of the clock: forgot the odometry of {self._odom_stamp_ns} ns '
                        f'taken before the clock ran ({now_ns} ns now)')
        self._odom_stamp_ns = -1
        self._last_odom_stamp_ns = None
        self._first_odom_stamp_ns = None
        self._epoch_ns = None
        self._plan_adapter = None
        self._answer = None
        if self.core is not None:
            self.core.reset()

    def _watchdog(self) -> None:
        now_ns = self.get_clock().now().nanoseconds
        if now_ns == 0 or self._last_odom_stamp_ns is None or self.run_end is not None:
            return
        if conversions.stamp_lead_refusal(self._odom_stamp_ns, now_ns, int(round(self.p['max_stamp_lead'] * 1e9))):
            self._forget_future_odometry(now_ns)
            return
        silent = max(0.0, (now_ns - self._last_odom_stamp_ns) * 1e-9)
        if silent > self.p['watchdog_timeout']:
            self._outage('no_odometry', f'no odometry for {silent:.3f} s')
            self._publish_zero(now_ns)

    # ---------------------------------------------------------------- diagnostics and history
    def _publish_diagnostics(self) -> None:
        names = ('X', 'Y', 'Z', 'K', 'M', 'N')
        if self.run_end is not None:
            level, message = OK, f'the run ended at t = {self.run_end[1] * 1e-9:.3f} s ({self.run_end[0]}): idle'
        elif self.state in ('no_odometry', 'no_reference'):
            level, message = ERROR, f'watchdog: {self._state_reason}; commanding zero wrench'
        elif self.state == 'waiting':
            level, message = WARN, 'waiting for odometry and a reference'
        elif self.stats['core_errors'] or self.drops.total:
            level, message = WARN, 'tracking; dropped bad messages or core errors'
        else:
            level, message = OK, 'tracking'
        values = {'state': self.state, 'steps': self.stats['steps'], 'zero_commands': self.stats['zero_commands'],
                  'outages': self.stats['outages'], 'core_errors': self.stats['core_errors'],
                  'resends_answered': self.stats['resends'], 'cpu_s': f'{self.stats["cpu_s"]:.3f}'}
        steps = max(self.stats['steps'], 1)
        values.update({f'saturated_fraction[{n}]': f'{c / steps:.4f}' for n, c in zip(names, self._sat_count)})
        step = self._last_step
        if step is not None:
            values.update({'saturated_now': ','.join(n for n, s in zip(names, step.saturated) if s) or 'none',
                           'd_hat': np.array2string(step.d_hat, precision=4),
                           'tau': np.array2string(step.tau, precision=4),
                           'reference_source': self._last_source,
                           'reference_age_s': f'{self._last_age:.4f}'})
        if self._reference is not None:
            values['plan_start_s'] = f'{self._reference_stamp_ns * 1e-9:.6f}'
            values['plan_duration_s'] = f'{self._reference.T_end:.6f}'
        values.update(self.drops.as_values())
        status = make_status(f'{self.get_name()}: controller', level, message, values)
        self.pub_diag.publish(make_array(self.get_clock().now().to_msg(), [status]))

    def history(self) -> dict[str, np.ndarray]:
        """The answered control steps: ``t_ns`` (K,) odometry stamps, ``tau``, ``tau_demand``, ``d_hat``,
        ``V_star``, ``V_star_dot``, ``V_ref`` (K, 6), ``saturated`` (K, 6) bool, ``g_star`` (K, 4, 4) (a bounded
        history, without ``log_file``, keeps the last ``history_length`` seconds)."""
        if self._hist is None:
            return {k: np.zeros((0, 4, 4) if k == 'g_star' else (0,) if k == 't_ns' else (0, 6))
                    for k in ('t_ns', 'tau', 'tau_demand', 'saturated', 'd_hat', 'g_star', 'V_star', 'V_star_dot',
                              'V_ref')}
        return self._hist.arrays()

    def _log_content(self) -> tuple[dict, dict]:
        """What :meth:`write_log` stores: :meth:`history` (streamed from the chunks), the reference epoch and
        the callback CPU time."""
        extra = dict(epoch_ns=-1 if self._epoch_ns is None else self._epoch_ns, cpu_s=self.stats['cpu_s'])
        if self._hist is None:
            return {}, dict(self.history(), **extra)
        return {k: (self._hist, k) for k in self._hist.columns}, extra


def main(args=None) -> int:
    """Console script ``controller_node``: ``controller_node [--ros-args -p name:=value --params-file F]``."""
    return run_node(ControllerNode, NODE_NAME, args)


if __name__ == '__main__':
    raise SystemExit(main())
