"""controller_node (auv_controller.node.ControllerNode): parameters, the reference sampler, the
watchdog, bad messages, lockstep resends.  A test node plays the sim and the planner."""

import math

import numpy as np
import pytest
from control_helpers import straight_reference
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import spin_until

from auv_controller.node import ControllerNode
from auv_msgs_py import conversions, se3, topics
from auv_msgs_py.diagnostics import ERROR, OK
from auv_msgs_py.params import ParameterError

WORLD, BODY = 'map_ned', 'base_link_frd'
T0 = 1_000_000_000
DT = 10_000_000


class FakeWorld(Node):
    """Publishes /clock, odometry and the latched reference; records wrenches, estimates, diagnostics."""

    def __init__(self, context):
        super().__init__('fake_world', context=context)
        self.clock = topics.create_publisher(self, topics.CLOCK)
        self.odom = topics.create_publisher(self, topics.ODOM)
        self.ref = topics.create_publisher(self, topics.REFERENCE)
        self.wrenches, self.estimates, self.diags = [], [], []
        topics.create_subscription(self, topics.WRENCH, self.wrenches.append)
        topics.create_subscription(self, topics.DISTURBANCE_ESTIMATE, self.estimates.append)
        topics.create_subscription(self, topics.DIAGNOSTICS, self.diags.append)

    def publish_reference(self):
        t, g, V, V_dot = straight_reference(T=20.0)
        self.ref.publish(conversions.reference_to_msg(t, g, V, V_dot, conversions.time_from_ns(T0), WORLD, BODY))

    def tick(self, stamp_ns, g=None, nu=None, clock=True):
        stamp = conversions.time_from_ns(stamp_ns)
        if clock:
            self.clock.publish(conversions.clock_msg(stamp))
        g = np.eye(4) if g is None else g
        nu = np.zeros(6) if nu is None else nu
        msg = conversions.odometry_from_state(g, nu, stamp, WORLD, BODY)
        self.odom.publish(msg)
        return msg

    def answers(self, stamp_ns):
        return [w for w in self.wrenches if conversions.stamp_to_ns(w.header.stamp) == stamp_ns]

    def controller_status(self):
        out = [s for a in self.diags for s in a.status if 'controller' in s.name]
        return out[-1] if out else None


def make(ctx, **params):
    return ControllerNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def setup(ctx, **params):
    ctl = make(ctx, **params)
    world = FakeWorld(ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(ctl)
    ex.add_node(world)
    assert spin_until(ex, lambda: world.odom.get_subscription_count() > 0 and world.ref.get_subscription_count() > 0)
    return ctl, world, ex


def teardown(ex, *nodes):
    ex.shutdown()
    for n in nodes:
        n.destroy_node()


# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize('name,value,needle', [
    ('k3', [0.1] * 6, 'k3'), ('k3', [1.0, 2.0], 'k3'), ('K0', [5.0, 5.0, 5.0, 5.0, 5.0, 0.0], r'K0\[5\]'),
    ('guidance', 'pure-pursuit', 'pure-pursuit'), ('los.psi_max', 2.0, 'los.psi_max'),
    ('los.hold_mode', 'hover', 'hover'), ('pose_full.k_p', 0.0, 'pose_full.k_p'), ('actuation', 'sideways', 'sideways'),
    ('watchdog_timeout', 0.0, 'watchdog_timeout'), ('reference_source', 'psychic', 'psychic'),
    ('model_scale', -1.0, 'model_scale'), ('body_frame', '', 'body_frame'),
])
def test_rejects_invalid_parameters_at_start(ctx, name, value, needle):
    with pytest.raises(ParameterError, match=needle):
        make(ctx, **{name: value})
    make(ctx).destroy_node()


def test_rejects_invalid_parameters_on_set_and_keeps_running(ctx):
    ctl = make(ctx)
    for name, value, needle in [('K0', [-1.0] * 6, 'K0'), ('watchdog_timeout', -1.0, 'watchdog'),
                                ('reference_source', 'x', 'x'), ('los.lookahead', -1.0, 'lookahead')]:
        result = ctl.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and needle in result.reason
    from auv_controller.settings import default_config
    assert np.allclose(ctl.config.K0, default_config().K0)        # unchanged
    assert ctl.set_parameters([Parameter('k3', value=[25.0] * 6)])[0].successful
    assert ctl.config.k3 == [25.0] * 6
    assert ctl.set_parameters([Parameter('los.hold_mode', value='shuttle')])[0].successful
    assert ctl.config.guidance_params['los']['hold_mode'] == 'shuttle'
    assert not ctl.set_parameters([Parameter('dt', value=0.01)])[0].successful          # read-only
    assert not ctl.set_parameters([Parameter('actuation', value='full')])[0].successful    # read-only
    ctl.destroy_node()


def test_answers_each_odometry_with_its_stamp_and_resends_from_cache(ctx):
    ctl, world, ex = setup(ctx)
    world.publish_reference()
    assert spin_until(ex, lambda: ctl._reference is not None)
    for k in range(5):
        world.tick(T0 + k * DT)
        assert spin_until(ex, lambda k=k: world.answers(T0 + k * DT), 5.0)
    steps = ctl.stats['steps']
    world.tick(T0 + 4 * DT)                                     # a lockstep resend of the last step
    assert spin_until(ex, lambda: len(world.answers(T0 + 4 * DT)) == 2, 5.0)
    assert ctl.stats['steps'] == steps and ctl.stats['resends'] == 1   # the core did not run twice
    a, b = world.answers(T0 + 4 * DT)
    assert conversions.wrench_to_array(a, BODY).tolist() == conversions.wrench_to_array(b, BODY).tolist()
    # surge reference accelerating: the command pushes forward
    assert conversions.wrench_to_array(a, BODY)[0] > 0.0
    teardown(ex, ctl, world)


def test_waits_for_a_reference_at_start_then_answers(ctx):
    ctl, world, ex = setup(ctx)
    world.tick(T0)
    spin_until(ex, lambda: False, 0.3)
    assert world.answers(T0) == [] and ctl.state == 'waiting'   # lockstep start-up: no answer yet
    world.publish_reference()
    assert spin_until(ex, lambda: ctl._reference is not None)
    world.tick(T0)                                              # the sim's resend
    assert spin_until(ex, lambda: world.answers(T0), 5.0) and ctl.state == 'ok'
    teardown(ex, ctl, world)


def test_watchdog_fires_when_odometry_stops_and_recovers(ctx):
    ctl, world, ex = setup(ctx, watchdog_timeout=0.3)
    world.publish_reference()
    assert spin_until(ex, lambda: ctl._reference is not None)
    k = 0
    for k in range(20):                                         # 0.2 s of normal operation
        world.tick(T0 + k * DT)
        assert spin_until(ex, lambda k=k: world.answers(T0 + k * DT), 5.0)
    assert ctl.state == 'ok'
    n_before = len(world.wrenches)
    # odometry stops; the clock goes on (100 Hz of sim time) for 0.6 s
    for j in range(1, 61):
        world.clock.publish(conversions.clock_msg(conversions.time_from_ns(T0 + (k + j) * DT)))
        spin_until(ex, lambda: False, 0.003)
    assert spin_until(ex, lambda: ctl.state == 'no_odometry', 5.0)
    zeros = world.wrenches[n_before:]
    assert zeros and all(not conversions.wrench_to_array(w, BODY).any() for w in zeros)
    ctl._publish_diagnostics()
    assert spin_until(ex, lambda: (s := world.controller_status()) is not None and s.level == ERROR, 5.0)
    assert 'watchdog' in world.controller_status().message
    # odometry resumes: control resumes (observer restarted), status back to OK
    k2 = k + 61
    world.tick(T0 + k2 * DT)
    assert spin_until(ex, lambda: world.answers(T0 + k2 * DT), 5.0)
    assert ctl.state == 'ok' and ctl.stats['outages'] == 1
    ctl._publish_diagnostics()
    assert spin_until(ex, lambda: world.controller_status().level == OK, 5.0)
    teardown(ex, ctl, world)


def test_no_reference_gives_zero_wrench_and_error_after_the_timeout(ctx):
    ctl, world, ex = setup(ctx, watchdog_timeout=0.2)
    for k in range(40):                                         # 0.4 s of odometry, no plan ever
        world.tick(T0 + k * DT)
        spin_until(ex, lambda: False, 0.003)
    assert spin_until(ex, lambda: ctl.state == 'no_reference', 5.0)
    assert world.wrenches and all(not conversions.wrench_to_array(w, BODY).any() for w in world.wrenches)
    teardown(ex, ctl, world)


def test_bad_odometry_is_dropped_counted_and_never_reaches_the_outputs(ctx):
    ctl, world, ex = setup(ctx)
    world.publish_reference()
    assert spin_until(ex, lambda: ctl._reference is not None)
    world.tick(T0 + 5 * DT)
    assert spin_until(ex, lambda: world.answers(T0 + 5 * DT), 5.0)
    bad = []
    m = conversions.odometry_from_state(np.eye(4), np.zeros(6), conversions.time_from_ns(T0 + 6 * DT), WORLD, BODY)
    m.twist.twist.linear.x = math.nan
    bad.append(m)
    m = conversions.odometry_from_state(np.eye(4), np.zeros(6), conversions.time_from_ns(T0 + 6 * DT), WORLD, BODY)
    m.pose.pose.position.y = math.inf
    bad.append(m)
    m = conversions.odometry_from_state(np.eye(4), np.zeros(6), conversions.time_from_ns(T0 + 6 * DT), WORLD, BODY)
    m.pose.pose.orientation.w = 0.5                            # not a unit quaternion
    bad.append(m)
    m = conversions.odometry_from_state(np.eye(4), np.zeros(6), conversions.time_from_ns(T0 + 6 * DT), 'map', BODY)
    bad.append(m)                                               # wrong frame id
    m = conversions.odometry_from_state(np.eye(4), np.zeros(6), conversions.time_from_ns(T0 + 2 * DT), WORLD, BODY)
    bad.append(m)                                               # stamp going backwards
    n = len(world.wrenches)
    for m in bad:
        world.odom.publish(m)
    assert spin_until(ex, lambda: ctl.drops.total >= 5, 5.0)
    assert len(world.wrenches) == n                             # nothing answered
    keys = ' '.join(ctl.drops.counts)
    assert 'twist.twist.linear.x' in keys and 'orientation' in keys and 'frame_id' in keys and 'backwards' in keys
    world.tick(T0 + 6 * DT)
    assert spin_until(ex, lambda: world.answers(T0 + 6 * DT), 5.0)
    for msg in world.wrenches + world.estimates:
        assert np.all(np.isfinite(conversions.wrench_to_array(msg, BODY)))
    teardown(ex, ctl, world)


def test_uses_the_streamed_reference_when_asked(ctx):
    ctl, world, ex = setup(ctx, reference_source='stream')
    pose = topics.create_publisher(world, topics.POSE_REF)
    twist = topics.create_publisher(world, topics.TWIST_REF)
    accel = topics.create_publisher(world, topics.ACCEL_REF)
    assert spin_until(ex, lambda: accel.get_subscription_count() > 0)
    stamp = conversions.time_from_ns(T0)
    g = se3.make_pose(np.eye(3), np.array([1.0, 0.0, 0.0]))
    pose.publish(conversions.pose_stamped(g, stamp, WORLD))
    twist.publish(conversions.twist_stamped([1.0, 0, 0, 0, 0, 0], stamp, BODY))
    accel.publish(conversions.accel_stamped(np.zeros(6), stamp, BODY))
    assert spin_until(ex, lambda: ctl._stream.complete())
    world.tick(T0)
    assert spin_until(ex, lambda: world.answers(T0), 5.0)
    assert ctl._last_source == 'stream'
    # auto: the streams are subscribed only until a trajectory arrives; stream: always
    assert len(ctl._stream_subs) == 3
    assert ctl.set_parameters([Parameter('reference_source', value='trajectory')])[0].successful
    assert ctl._stream_subs == []
    assert ctl.set_parameters([Parameter('reference_source', value='auto')])[0].successful
    assert len(ctl._stream_subs) == 3
    world.publish_reference()
    assert spin_until(ex, lambda: ctl._reference is not None) and ctl._stream_subs == []
    assert conversions.wrench_to_array(world.answers(T0)[0], BODY)[0] > 0.0   # behind the reference: push
    teardown(ex, ctl, world)


def test_bad_references_are_dropped_and_the_diagnostics_report_the_loop(ctx):
    ctl, world, ex = setup(ctx)
    t, g, V, V_dot = straight_reference(T=2.0)
    bad = conversions.reference_to_msg(t, g, V, V_dot, conversions.time_from_ns(T0), WORLD, BODY)
    bad.points[3].velocities[0].linear.x = math.nan
    wrong = conversions.reference_to_msg(t, g, V, V_dot, conversions.time_from_ns(T0), 'map', BODY)
    world.ref.publish(bad)                                      # (depth 1, latched: one at a time)
    assert spin_until(ex, lambda: ctl.drops.total >= 1, 10.0)
    world.ref.publish(wrong)
    assert spin_until(ex, lambda: ctl.drops.total >= 2, 10.0)
    assert ctl._reference is None
    world.publish_reference()
    assert spin_until(ex, lambda: ctl._reference is not None)
    for k in range(10):
        world.tick(T0 + k * DT)
        assert spin_until(ex, lambda k=k: world.answers(T0 + k * DT), 5.0)
    ctl._publish_diagnostics()
    assert spin_until(ex, lambda: (s := world.controller_status()) is not None and s.values, 5.0)
    values = {kv.key: kv.value for kv in world.controller_status().values}
    for key in ('state', 'saturated_fraction[X]', 'saturated_fraction[M]', 'd_hat', 'reference_source',
                'reference_age_s', 'dropped_messages', 'plan_duration_s'):
        assert key in values, key
    assert values['state'] == 'ok' and values['dropped_messages'] == '2' and values['reference_source'] == 'trajectory'
    teardown(ex, ctl, world)


def test_every_controller_setting_is_described_and_a_live_change_rebuilds_the_core(ctx):
    """``ros2 param describe`` shows each setting (auv_controller.settings) with its range; a live set
    of a gain while tracking builds a new core with it, a refused one leaves the core as it was."""
    from auv_controller.settings import SETTINGS
    ctl, world, ex = setup(ctx)
    for spec in SETTINGS:
        d = ctl.describe_parameter(spec.name)
        assert d.description == spec.description and d.read_only == spec.read_only, spec.name
    world.publish_reference()
    assert spin_until(ex, lambda: ctl._reference is not None)
    world.tick(T0)
    assert spin_until(ex, lambda: world.answers(T0), 5.0)
    world.tick(T0 + DT)
    assert spin_until(ex, lambda: world.answers(T0 + DT), 5.0)
    core = ctl.core
    assert core is not None and core.observer._nu_prev is not None
    assert ctl.set_parameters([Parameter('k3', value=[30.0, 40.0, 40.0, 2.0, 20.0, 20.0])])[0].successful
    assert ctl.core is not core and np.allclose(np.diag(ctl.core.outer.k3), [30.0, 40.0, 40.0, 2.0, 20.0, 20.0])
    # bumpless (issue 21, item 5): the new core goes on from the old one's estimate and held command
    assert np.array_equal(ctl.core.observer.d_hat, core.observer.d_hat)
    assert np.array_equal(ctl.core.observer._nu_prev, core.observer._nu_prev)
    assert np.array_equal(ctl.core._tau_prev, core._tau_prev) and ctl.core.t_prev == core.t_prev
    assert ctl.core.transfer_from is not None      # the old settings' demand fades out over transfer_time
    core = ctl.core
    assert not ctl.set_parameters([Parameter('los.theta_max', value=1.6)])[0].successful
    assert ctl.core is core and ctl.config.guidance_params['los']['theta_max'] < 1.6
    teardown(ex, ctl, world)


def test_after_sim_end_the_controller_is_quiet_until_odometry_stamped_later(ctx, monkeypatch):
    """After the sim's sim/end (its last step stamped ``end_time_s``) the silence of odometry is no outage: no
    watchdog (no zero wrenches), no 'waiting for' lines; a resend of the last step's odometry (the sim lingering
    for its acks) keeps the run ended; odometry stamped after the end (a longer duration set) resumes it."""
    from auv_msgs_py.diagnostics import make_status
    ctl, world, ex = setup(ctx, watchdog_timeout=0.3, wait_log_period=0.2)
    lines = []
    real = ctl.get_logger()

    class Spy:
        def __getattr__(self, name):
            return getattr(real, name)

        def warning(self, msg, **kw):
            lines.append(msg)
            return real.warning(msg, **kw)
    monkeypatch.setattr(ctl, 'get_logger', lambda: Spy())
    world.publish_reference()
    assert spin_until(ex, lambda: ctl._reference is not None)
    k = 0
    for k in range(20):
        world.tick(T0 + k * DT)
        assert spin_until(ex, lambda k=k: world.answers(T0 + k * DT), 5.0)
    end_ns = T0 + k * DT
    end = topics.create_publisher(world, topics.SIM_END)
    end.publish(make_status('sim_node: run', OK, 'the run reached its duration',
                            {'reason': 'duration', 'end_time_s': f'{end_ns * 1e-9:.9f}'}))
    assert spin_until(ex, lambda: ctl.run_end is not None, 5.0)
    lines.clear()                                                # (the waits before the run)
    n_answers = len(world.answers(end_ns))
    world.tick(end_ns, clock=False)                              # the last step's odometry again
    assert spin_until(ex, lambda: len(world.answers(end_ns)) > n_answers, 5.0)
    assert ctl.run_end == ('duration', end_ns)
    n_before = len(world.wrenches)
    for j in range(1, 61):                                        # 0.6 s of sim time without odometry
        world.clock.publish(conversions.clock_msg(conversions.time_from_ns(end_ns + j * DT)))
        spin_until(ex, lambda: False, 0.01)
    spin_until(ex, lambda: False, 0.5)                            # > wait_log_period of wall time, too
    assert ctl.state == 'ok' and len(world.wrenches) == n_before and ctl.stats['outages'] == 0
    assert not [m for m in lines if 'waiting for' in m or 'watchdog' in m], lines
    world.tick(end_ns + 61 * DT)                                  # the run goes on
    assert spin_until(ex, lambda: world.answers(end_ns + 61 * DT), 5.0)
    assert ctl.run_end is None
    teardown(ex, ctl, world)
