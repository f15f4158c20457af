"""``auv-bag play --lockstep`` against a stand-in controller (fast; the real controller: test_bag_live_replay).

A synthetic bag holds what a mission's bag holds for the controller (``/planner/reference`` latched, ``/odom``,
the recorded ``/controller/wrench``), with each odometry logged 1 ms before its stamp.  The stand-in (its own
context, spun in a thread) answers each odometry with a wrench of the same stamp and records the ``/clock``
and the reference it got.  Checked: the recorded controller outputs are never played beside the live ones
(the answers are the stand-in's), ``/clock`` is the odometry's stamp (never the earlier log time), the plan is
there before the first odometry, and a node that only publishes wrenches is no controller (one line).
"""

from __future__ import annotations

import threading

import numpy as np
import pytest
import rclpy
from control_helpers import straight_reference
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions

from auv_msgs_py import conversions, topics
from auv_msgs_py.bag_cli import play_bag
from auv_msgs_py.bag_types import BagError
from auv_msgs_py.bag_write import BagRecorder

BODY, WORLD = 'base_link_frd', 'map_ned'
STAMPS = [10**9 + k * 50_000_000 for k in range(6)]
RECORDED = 99.0


def _bag(path):
    rec = BagRecorder(path, 'mcap')
    for t in (topics.REFERENCE, topics.ODOM, topics.WRENCH):
        rec.add_topic('/' + t.name, t.type, t.qos)
    t, g, V, V_dot = straight_reference(T=5.0)
    rec.write('/planner/reference', serialize_message(conversions.reference_to_msg(
        t, g, V, V_dot, conversions.time_from_ns(STAMPS[0]), WORLD, BODY)), STAMPS[0] - 2_000_000)
    for s in STAMPS:
        stamp = conversions.time_from_ns(s)
        rec.write('/odom', serialize_message(conversions.odometry_from_state(np.eye(4), np.zeros(6), stamp)),
                  s - 1_000_000)
        rec.write('/controller/wrench', serialize_message(conversions.wrench_stamped(
            np.full(6, RECORDED), stamp, BODY)), s + 1_000_000)
    rec.close()


class StandIn(Node):
    def __init__(self, context, answer=True):
        super().__init__('controller_node', context=context)
        self.clocks, self.events = [], []
        self.pub = topics.create_publisher(self, topics.WRENCH)
        if answer:
            topics.create_subscription(self, topics.ODOM, self.on_odom)
            topics.create_subscription(self, topics.REFERENCE, lambda m: self.events.append('reference'))
            topics.create_subscription(self, topics.CLOCK, self.on_clock)

    def on_clock(self, msg):
        self.clocks.append(msg.clock.sec * 10**9 + msg.clock.nanosec)

    def on_odom(self, msg):
        s = conversions.stamp_to_ns(msg.header.stamp)
        self.events.append(s)
        self.pub.publish(conversions.wrench_stamped(np.full(6, float(STAMPS.index(s))), msg.header.stamp, BODY))


@pytest.fixture
def stand_in(request):
    ctx = rclpy.Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    node = StandIn(ctx, answer=getattr(request, 'param', True))
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.02)
    th = threading.Thread(target=spin, daemon=True)
    th.start()
    yield node
    stop.set()
    th.join(5)
    ex.shutdown()
    node.destroy_node()
    ctx.try_shutdown()


def test_lockstep_play_of_every_topic_answers_from_the_live_controller_with_clock_at_each_stamp(ctx, tmp_path,
                                                                                               stand_in):
    _bag(tmp_path / 'b')
    player = Node('bag_player', context=ctx)
    answers = {}
    try:
        counts = play_bag(tmp_path / 'b', clock=True, lockstep=True, node=player, answers=answers,
                          lockstep_timeout_s=20.0, linger_s=0.2)
    finally:
        player.destroy_node()
    assert counts == {'/odom': len(STAMPS), '/planner/reference': 1}          # no recorded controller output
    assert sorted(answers) == STAMPS
    assert all(conversions.wrench_to_array(answers[s])[0] == STAMPS.index(s) for s in STAMPS)   # the live ones
    assert sorted(set(stand_in.clocks)) == STAMPS                              # /clock at the stamps
    assert stand_in.events[0] == 'reference' and stand_in.events[1:] == STAMPS     # the plan first, in order


@pytest.mark.parametrize('stand_in', [False], indirect=True)
def test_a_node_that_only_publishes_wrenches_is_no_controller(ctx, tmp_path, stand_in):
    import time
    _bag(tmp_path / 'b')
    player = Node('bag_player', context=ctx)
    deadline = time.monotonic() + 20.0                           # discovered: the gate's 2 s are all its own
    while not player.count_publishers('/controller/wrench') and time.monotonic() < deadline:
        time.sleep(0.05)
    try:
        with pytest.raises(BagError, match='nothing matched /odom, /planner/reference within 2 s'):
            play_bag(tmp_path / 'b', topics=['/odom', '/planner/reference'], lockstep=True, node=player,
                     lockstep_timeout_s=2.0, linger_s=0.0)
    finally:
        player.destroy_node()


def test_the_plan_is_acknowledged_by_the_controller_before_the_first_odometry_goes(ctx, tmp_path, stand_in,
                                                                                   monkeypatch):
    """Across two topics DDS keeps no order (a plan of many fragments may land after the first odometry): the
    player waits until the controller acknowledged the plan before it sends any odometry."""
    from rclpy.publisher import Publisher
    _bag(tmp_path / 'b')
    seen = []
    publish, acked = Publisher.publish, Publisher.wait_for_all_acked

    def spy_publish(self, msg):
        seen.append(('publish', self.topic_name))
        return publish(self, msg)

    def spy_acked(self, *args, **kwargs):
        ok = acked(self, *args, **kwargs)
        seen.append(('acked' if ok else 'not acked', self.topic_name))
        return ok
    monkeypatch.setattr(Publisher, 'publish', spy_publish)
    monkeypatch.setattr(Publisher, 'wait_for_all_acked', spy_acked)
    player = Node('bag_player', context=ctx)
    try:
        play_bag(tmp_path / 'b', topics=['/odom', '/planner/reference'], lockstep=True, node=player,
                 lockstep_timeout_s=20.0, linger_s=0.0)
    finally:
        player.destroy_node()
    mine = [e for e in seen if e[1] in ('/odom', '/planner/reference')]
    first_odom = mine.index(('publish', '/odom'))
    assert mine[:first_odom] == [('publish', '/planner/reference'), ('acked', '/planner/reference')], mine[:4]
