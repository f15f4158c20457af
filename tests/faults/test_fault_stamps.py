"""Issue 11, item 2: one message stamped far in the future must not stall a loop for good.

A well-formed ``odom`` stamped 1000 s ahead of the clock used to be accepted; every later message was
then "going backwards", the watchdog's silence was negative and diagnostics said "tracking".  Now a
stamp further ahead of the node clock than ``max_stamp_lead`` is dropped and counted, the loop goes
on with the next good message, and the watchdog's silence cannot go negative.  The same for the sim's
commands (free-running mode, where a stamp ahead of the simulation used to be taken) and the
planner's odometry (the start of a replan).
"""

from __future__ import annotations

import numpy as np
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from ros_helpers import spin_until
from test_ros_controller import BODY, DT, T0, WORLD, FakeWorld

from auv_controller.node import ControllerNode
from auv_msgs_py import conversions, topics
from auv_msgs_py.diagnostics import ERROR, WARN

FUTURE_NS = 1000 * 1_000_000_000


def _controller(ctx, **params):
    ctl = ControllerNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    world = FakeWorld(ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(ctl)
    ex.add_node(world)
    assert spin_until(ex, lambda: world.odom.get_subscription_count() > 0 and world.ref.get_subscription_count() > 0)
    world.publish_reference()
    assert spin_until(ex, lambda: ctl._reference is not None)
    return ctl, world, ex


def test_future_odometry_is_dropped_and_the_loop_goes_on(ctx):
    ctl, world, ex = _controller(ctx, watchdog_timeout=0.3)
    try:
        for k in range(10):
            world.tick(T0 + k * DT)
            assert spin_until(ex, lambda k=k: world.answers(T0 + k * DT), 5.0)
        # one well-formed odometry 1000 s ahead of the clock (the clock stays at step 9)
        stamp = conversions.time_from_ns(T0 + 9 * DT + FUTURE_NS)
        world.odom.publish(conversions.odometry_from_state(np.eye(4), np.zeros(6), stamp, WORLD, BODY))
        assert spin_until(ex, lambda: ctl.drops.total == 1, 5.0)
        assert not world.answers(T0 + 9 * DT + FUTURE_NS)
        # the next good messages are answered: the loop did not stall
        for k in range(10, 20):
            world.tick(T0 + k * DT)
            assert spin_until(ex, lambda k=k: world.answers(T0 + k * DT), 5.0), f'step {k} never answered'
        assert ctl.state == 'ok' and ctl.drops.total == 1
        ctl._publish_diagnostics()
        assert spin_until(ex, lambda: (s := world.controller_status()) is not None and s.level == WARN, 5.0)
        values = {kv.key: kv.value for kv in world.controller_status().values}
        assert any('ahead of the clock' in k for k in values), values
        # odometry stops, the clock goes on: the watchdog fires (its silence is never negative)
        for j in range(1, 61):
            world.clock.publish(conversions.clock_msg(conversions.time_from_ns(T0 + (19 + j) * DT)))
            spin_until(ex, lambda: False, 0.003)
        assert spin_until(ex, lambda: ctl.state == 'no_odometry', 5.0)
        ctl._publish_diagnostics()
        assert spin_until(ex, lambda: world.controller_status().level == ERROR, 5.0)
    finally:
        ex.shutdown()
        ctl.destroy_node()
        world.destroy_node()


def test_the_controllers_stamp_lead_is_in_seconds_at_the_boundary(ctx):
    """With ``max_stamp_lead`` 1 s, odometry 1.1 s ahead of the node clock is dropped, 0.9 s and exactly
    1 s ahead are answered (the limit in milliseconds for seconds dropped them too, and a mission still
    reached its goal)."""
    ctl, world, ex = _controller(ctx, watchdog_timeout=5.0, max_stamp_lead=1.0)
    try:
        for k in range(5):
            world.tick(T0 + k * DT)
            assert spin_until(ex, lambda k=k: world.answers(T0 + k * DT), 5.0)
        now = T0 + 4 * DT                               # the node clock: /clock stays here
        assert ctl.get_clock().now().nanoseconds == now and ctl.drops.total == 0
        for lead_s, taken in ((1.1, False), (0.9, True), (1.0, True)):
            stamp = now + int(round(lead_s * 1e9))
            world.odom.publish(conversions.odometry_from_state(np.eye(4), np.zeros(6),
                                                               conversions.time_from_ns(stamp), WORLD, BODY))
            if taken:
                assert spin_until(ex, lambda s=stamp: world.answers(s), 5.0), f'{lead_s} s ahead was not answered'
            else:
                assert spin_until(ex, lambda: ctl.drops.total == 1, 5.0), f'{lead_s} s ahead was not dropped'
                spin_until(ex, lambda: False, 0.1)
                assert not world.answers(stamp)
        assert ctl.drops.total == 1
    finally:
        ex.shutdown()
        ctl.destroy_node()
        world.destroy_node()


def test_future_odometry_before_the_first_clock_does_not_stall_the_loop(ctx):
    """Before any /clock the lead cannot be judged; once the clock runs, a stamp that was taken from the
    future is forgotten and the next good odometry is answered."""
    ctl, world, ex = _controller(ctx, watchdog_timeout=0.3)
    try:
        world.tick(T0 + FUTURE_NS, clock=False)          # no clock yet: taken (cannot be judged)
        spin_until(ex, lambda: False, 0.3)
        for k in range(5):
            world.tick(T0 + k * DT)
            assert spin_until(ex, lambda k=k: world.answers(T0 + k * DT), 5.0), f'step {k} never answered'
        assert ctl.drops.total >= 1
    finally:
        ex.shutdown()
        ctl.destroy_node()
        world.destroy_node()


def test_free_running_sim_drops_a_command_stamped_ahead_of_it(ctx):
    from auv_sim.node import SimNode
    sim = SimNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in {
        'lockstep': False, 'real_time_factor': 1.0, 'disturbances': 'none', 'steps_per_command': 1}.items()])
    from rclpy.node import Node
    pub_node = Node('commander', context=ctx)
    pub = topics.create_publisher(pub_node, topics.WRENCH)
    ex = EventsExecutor(context=ctx)
    ex.add_node(sim)
    ex.add_node(pub_node)
    try:
        assert spin_until(ex, lambda: pub.get_subscription_count() > 0 and sim.k > 5, 10.0)
        ahead = conversions.time_from_ns(sim.stamp_ns() + FUTURE_NS)
        pub.publish(conversions.wrench_stamped(np.array([5.0, 0, 0, 0, 0, 0]), ahead, BODY))
        assert spin_until(ex, lambda: sim.drops.total == 1, 5.0)
        assert not sim._cmd.any()
        now = conversions.time_from_ns(sim.stamp_ns())
        pub.publish(conversions.wrench_stamped(np.array([3.0, 0, 0, 0, 0, 0]), now, BODY))
        assert spin_until(ex, lambda: sim._cmd[0] == 3.0, 5.0), 'a good command after the future one was refused'
    finally:
        ex.shutdown()
        sim.destroy_node()
        pub_node.destroy_node()


def test_planner_replans_from_the_latest_good_odometry_not_a_future_one(ctx):
    from auv_planner.node import PlannerNode
    planner = PlannerNode(context=ctx, parameter_overrides=[Parameter('plan_on_start', value=False),
                                                            Parameter('use_sim_time', value=True)])
    world = FakeWorld(ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(planner)
    ex.add_node(world)
    try:
        world.clock.publish(conversions.clock_msg(conversions.time_from_ns(T0)))
        assert spin_until(ex, lambda: planner.get_clock().now().nanoseconds > 0, 5.0)
        g1 = np.eye(4)
        g1[0, 3] = 1.0

        def feed(g, stamp_ns):
            msg = conversions.odometry_from_state(g, np.zeros(6), conversions.time_from_ns(stamp_ns), WORLD, BODY)
            planner._on_odom(serialize_message(msg))
            return planner._latest_odometry()

        assert feed(g1, T0)[1] == T0
        far = np.eye(4)
        far[0, 3] = 99.0
        latest = feed(far, T0 + FUTURE_NS)
        assert latest[1] == T0 and planner.drops.total == 1     # dropped: still the good one
        g2 = np.eye(4)
        g2[0, 3] = 2.0
        latest = feed(g2, T0 + DT)
        assert latest[1] == T0 + DT and latest[0][0, 3] == 2.0
        # the boundary of the default max_stamp_lead, 1 s: 1.1 s ahead dropped, 0.9 s ahead taken
        assert planner.p['max_stamp_lead'] == 1.0
        assert feed(far, T0 + 1_100_000_000)[1] == T0 + DT and planner.drops.total == 2
        assert feed(g1, T0 + 900_000_000)[1] == T0 + 900_000_000 and planner.drops.total == 2
    finally:
        ex.shutdown()
        planner.destroy_node()
        world.destroy_node()
