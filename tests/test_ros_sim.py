"""sim_node (auv_sim.node.SimNode): parameters, the lockstep protocol, bad commands.

Real nodes and an EventsExecutor in this process; DDS is isolated per pytest process by
tests/conftest.py (unique ROS_DOMAIN_ID, localhost discovery).
"""

import math
import time

import numpy as np
import pytest
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import spin_until

from auv_msgs_py import conversions, topics
from auv_msgs_py.diagnostics import OK, WARN
from auv_msgs_py.params import ParameterError
from auv_sim.node import SimNode

BODY = 'base_link_frd'


class Echo(Node):
    """A stand-in controller: answers each odometry with a wrench of the same stamp (optionally late)."""

    def __init__(self, context, tau=(2.0, 0.0, 0.0, 0.0, 0.0, 0.0), answer=True):
        super().__init__('echo', context=context, parameter_overrides=[Parameter('use_sim_time', value=True)])
        self.tau = np.array(tau)
        self.answer = answer
        self.stamps = []
        self.pub = topics.create_publisher(self, topics.WRENCH)
        topics.create_subscription(self, topics.ODOM, self.on_odom)

    def on_odom(self, msg):
        self.stamps.append(conversions.stamp_to_ns(msg.header.stamp))
        if self.answer:
            self.pub.publish(conversions.wrench_stamped(self.tau, msg.header.stamp, BODY))


def make(ctx, **params):
    params = {'steps_per_command': 1, 'keep_history': True, **params}    # one odometry per 10 ms plant step
    return SimNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


@pytest.mark.parametrize('name,value,needle', [
    ('dt', 0.0, 'dt'), ('disturbances', 'storm', 'disturbances'), ('actuation', 'sideways', 'sideways'),
    ('initial_nu', [0.0, 0.0], 'initial_nu'), ('real_time_factor', -1.0, 'real_time_factor'),
    ('lockstep', False, 'real_time_factor'), ('world_frame', '', 'world_frame'),
    ('vehicle_file', '/nonexistent/remus.yaml', 'vehicle_file'),
])
def test_rejects_invalid_parameters_at_start(ctx, name, value, needle):
    with pytest.raises(ParameterError, match=needle):
        make(ctx, **{name: value})
    # the failed node left nothing behind: a valid one starts under the same name
    make(ctx).destroy_node()


def test_rejects_invalid_parameters_on_set_and_keeps_running(ctx):
    sim = make(ctx, duration=0.5)
    for name, value in [('real_time_factor', -2.0), ('lockstep', False), ('lockstep_timeout', math.nan),
                        ('duration', -1.0)]:
        result = sim.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and name.split('_')[0] in result.reason
    assert sim.p['real_time_factor'] == 0.0 and sim.p['lockstep'] is True
    # read-only parameters cannot change at all
    assert not sim.set_parameters([Parameter('dt', value=0.02)])[0].successful
    # a valid change is taken
    assert sim.set_parameters([Parameter('lockstep_timeout', value=2.0)])[0].successful
    assert sim.p['lockstep_timeout'] == 2.0
    sim.destroy_node()


def test_lockstep_advances_only_on_the_stamped_command(ctx):
    sim = make(ctx, duration=0.5, disturbances='none')
    echo = Echo(ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(sim)
    ex.add_node(echo)
    assert spin_until(ex, lambda: sim.finished, 20.0)
    assert sim.k == 50
    # every step's odometry was answered once: stamps t0 + k dt, in order (resends repeat a stamp)
    unique = sorted(set(echo.stamps))
    assert unique[:50] == [1_000_000_000 + k * 10_000_000 for k in range(50)]
    h = sim.history()
    assert h['tau_command'].shape == (50, 6) and np.allclose(h['tau_command'][:, 0], 2.0)
    assert sim.plant.nu[0] > 0.0 and len(sim.latencies) == 50
    ex.shutdown()
    sim.destroy_node()
    echo.destroy_node()


def test_waits_and_resends_without_an_answer_then_times_out(ctx):
    sim = make(ctx, duration=1.0, disturbances='none', resend_period=0.02, lockstep_timeout=0.2,
               startup_timeout=0.3)
    echo = Echo(ctx, answer=False)
    ex = EventsExecutor(context=ctx)
    ex.add_node(sim)
    ex.add_node(echo)
    t0 = time.monotonic()
    spin_until(ex, lambda: time.monotonic() - t0 > 0.2, 1.0)
    assert sim.k == 0                                   # no command: the sim stands still ...
    assert sim.stats['resends'] >= 3 and len(echo.stamps) >= 3   # ... and re-sends the step's odometry
    assert spin_until(ex, lambda: sim.k >= 2, 5.0)          # startup_timeout, then lockstep_timeout
    assert sim.stats['lockstep_timeouts'] >= 2
    ex.shutdown()
    sim.destroy_node()
    echo.destroy_node()


def test_bad_commands_are_dropped_and_counted(ctx):
    sim = make(ctx, duration=0.0, disturbances='none', lockstep_timeout=0.0)
    test = Node('bad_commander', context=ctx)
    pub = topics.create_publisher(test, topics.WRENCH)
    diag = []
    test.create_subscription(topics.DIAGNOSTICS.type, topics.DIAGNOSTICS.name, diag.append, topics.DIAGNOSTICS.qos)
    ex = EventsExecutor(context=ctx)
    ex.add_node(sim)
    ex.add_node(test)
    spin_until(ex, lambda: pub.get_subscription_count() > 0, 5.0)
    stamp = conversions.time_from_ns(sim.stamp_ns())
    good = conversions.wrench_stamped(np.ones(6), stamp, BODY)
    nan = conversions.wrench_stamped(np.ones(6), stamp, BODY)
    nan.wrench.force.y = math.nan
    inf = conversions.wrench_stamped(np.ones(6), stamp, BODY)
    inf.wrench.torque.z = math.inf
    wrong_frame = conversions.wrench_stamped(np.ones(6), stamp, 'base_link')
    future = conversions.wrench_stamped(np.ones(6), conversions.time_from_ns(sim.stamp_ns() + 10**9), BODY)
    for msg in (nan, inf, wrong_frame, future):
        pub.publish(msg)
    assert spin_until(ex, lambda: sim.drops.total >= 4, 5.0)
    assert sim.k == 0 and np.all(np.isfinite(sim.plant.nu))
    pub.publish(good)                                   # the good one advances a step
    assert spin_until(ex, lambda: sim.k == 1, 5.0)
    back = conversions.wrench_stamped(np.ones(6), conversions.time_from_ns(sim.stamp_ns() - 2 * 10_000_000), BODY)
    pub.publish(back)                                   # stamps going backwards
    assert spin_until(ex, lambda: sim.drops.total >= 5, 5.0)
    keys = ' '.join(sim.drops.counts)
    assert 'wrench.force.y' in keys and 'wrench.torque.z' in keys and 'frame_id' in keys and 'backwards' in keys
    sim._publish_diagnostics()
    assert spin_until(ex, lambda: any('dropped_messages' in [kv.key for kv in s.values]
                                      for a in diag for s in a.status if 'simulator' in s.name), 5.0)
    ex.shutdown()
    sim.destroy_node()
    test.destroy_node()


def test_paced_real_time(ctx):
    sim = make(ctx, duration=0.3, disturbances='none', real_time_factor=1.0)
    echo = Echo(ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(sim)
    ex.add_node(echo)
    assert spin_until(ex, lambda: sim.k >= 1, 5.0)
    t0, k0 = time.monotonic(), sim.k
    assert spin_until(ex, lambda: sim.finished, 10.0)
    wall = time.monotonic() - t0
    assert wall >= 0.8 * (sim.k - k0) * 0.01          # not faster than real time
    ex.shutdown()
    sim.destroy_node()
    echo.destroy_node()


def test_rotmat_to_quat_single_matches_the_batched_form():
    from auv_msgs_py import se3, se3_single
    rng = np.random.default_rng(3)
    R = se3.so3_exp(np.concatenate([rng.normal(size=(500, 3)) * 1.5, np.diag([math.pi] * 3), np.zeros((1, 3))]))
    q = np.array([se3_single.rotmat_to_quat_single(r) for r in R])
    assert np.abs(q - se3.rotmat_to_quat(R)).max() < 1e-15
    assert np.all(q[:, 3] >= 0.0)
    g = se3.make_pose(R[0], np.ones(3))
    assert se3_single.rotmat_to_quat_single(g) == se3_single.rotmat_to_quat_single(R[0])     # a pose's rotation block


def test_a_failing_plant_step_stops_the_run_without_a_crash_or_a_nan(ctx, monkeypatch):
    sim = make(ctx, duration=1.0, disturbances='none')
    echo = Echo(ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(sim)
    ex.add_node(echo)
    assert spin_until(ex, lambda: sim.k >= 3, 10.0)

    def broken(tau):
        raise FloatingPointError('integration blew up')

    monkeypatch.setattr(sim.plant, 'step', broken)
    assert spin_until(ex, lambda: sim.finished, 10.0)
    assert sim.diverged and sim.k < 100 and np.all(np.isfinite(sim.plant.nu))
    ex.shutdown()
    sim.destroy_node()
    echo.destroy_node()


def _end_watcher(ctx):
    node = Node('end_watcher', context=ctx)
    ends = []
    topics.create_subscription(node, topics.SIM_END, ends.append)
    return node, ends


def _values(msg):
    return {kv.key: kv.value for kv in msg.values}


@pytest.mark.parametrize('duration,level,needle',
                         [(0.0, OK, 'stopped by SIGTERM'), (60.0, WARN, 'interrupted by SIGTERM')],
                         ids=['without-duration', 'with-duration'])
def test_a_signal_announces_the_end_once_interrupted_only_for_a_run_with_a_duration(ctx, duration, level, needle):
    """sim/end on a stop signal (``stopping``, as ``run_node`` calls it): once, with the signal as its reason; a
    run with a duration is cut short (WARN, "interrupted by"), one without ends as it should (OK)."""
    sim = make(ctx, duration=duration, disturbances='none')
    echo = Echo(ctx)
    watcher, ends = _end_watcher(ctx)
    ex = EventsExecutor(context=ctx)
    for n in (sim, echo, watcher):
        ex.add_node(n)
    assert spin_until(ex, lambda: sim.k >= 20, 10.0)
    assert not ends and sim.exit_status() is None                # running: nothing announced, no exit
    sim.stopping('SIGTERM', ex)
    sim.stopping('SIGINT', ex)                                    # a second signal: no second announcement
    spin_until(ex, lambda: len(ends) > 1, 1.0)
    assert len(ends) == 1, [e.message for e in ends]
    assert ends[0].level == level, (ends[0].level, ends[0].message)
    assert needle in ends[0].message and _values(ends[0])['reason'] == 'SIGTERM', ends[0].message
    ex.shutdown()
    for n in (sim, echo, watcher):
        n.destroy_node()


@pytest.mark.parametrize('case,code', [('duration', 0), ('diverged', 1)])
def test_a_diverged_run_exits_1_and_a_run_at_its_duration_0_announcing_it_once(ctx, monkeypatch, case, code):
    """``exit_status`` (``exit_at_end``): 0 once the duration is reached, 1 once the plant diverged; each end
    said once on sim/end, and a signal after the end adds nothing."""
    sim = make(ctx, duration=0.2, disturbances='none', exit_at_end=True)
    echo = Echo(ctx)
    watcher, ends = _end_watcher(ctx)
    ex = EventsExecutor(context=ctx)
    for n in (sim, echo, watcher):
        ex.add_node(n)
    if case == 'diverged':
        assert spin_until(ex, lambda: sim.k >= 3, 10.0)

        def broken(tau):
            raise FloatingPointError('integration blew up')
        monkeypatch.setattr(sim.plant, 'step', broken)
    assert spin_until(ex, lambda: sim.finished and ends, 10.0)
    assert sim.exit_status() == code
    sim.stopping('SIGINT', ex)
    spin_until(ex, lambda: len(ends) > 1, 0.5)
    assert [_values(e)['reason'] for e in ends] == [case]
    ex.shutdown()
    for n in (sim, echo, watcher):
        n.destroy_node()
