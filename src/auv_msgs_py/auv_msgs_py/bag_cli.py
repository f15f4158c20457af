"""The generic part of ``auv-bag``: look into, replay and repair rosbag2 bags without the ROS command line.

    auv-bag info BAG [--json] [--check] [--recover]
    auv-bag play BAG [--rate R] [--topics T ...] [--clock] [--delay S] [--wait-for-subscribers S] [--lockstep]
    auv-bag recover BAG [--out NEW] [--storage mcap|sqlite3]

The subcommands that need the controller or the simulator (``replay-controller``, ``plot``) are
registered on top of these by ``auv_bringup.bag_cli`` (layer 5), whose ``main`` is the ``auv-bag``
console script: :func:`build_parser` and :func:`run` take ``extensions``, callables that add
subcommands to the subparsers (each sets ``func``).  ``python -m auv_msgs_py.bag_cli`` is the
generic command alone.

``play`` publishes the recorded CDR bytes unchanged with the recorded QoS, spaced as recorded
(divided by ``--rate``; ``--rate 0`` = as fast as possible); ``--clock`` publishes
``/clock`` from the bag's time before each message (and leaves out a recorded ``/clock``).
``--lockstep`` replays into a live controller as the mission's sim drives it (:func:`play_bag`), so the
controller reproduces the recorded wrenches exactly.

A bag that is not a bag, or is truncated or corrupt, gives a one-line error and exit status 2;
``--recover`` reads what is intact (up to the last flush of a killed recorder; past a corrupt chunk,
whose lost messages are counted and placed).  ``recover`` writes the intact messages as a closed bag and
says what was lost; a bag rebuilt from a damaged one is never labelled complete (``lost_messages``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from auv_msgs_py.bag import bag_info, read_bag_raw, recover_bag
from auv_msgs_py.bag import select_topics as _select
from auv_msgs_py.bag_types import BagError, BagInfo, message_class, qos_from_rosbags
from auv_msgs_py.cli_support import ArgumentParser, StopSignals, cli_main, output_path
from auv_msgs_py.inputs import excerpt

__all__ = ['main', 'run', 'build_parser', 'play_bag', 'format_info']

_PLAY_DEPTH = 100


def _qos_text(qos_list) -> str:
    if not qos_list:
        return 'qos unknown'
    q = qos_list[0]
    hist = f'keep_last({q.depth})' if q.history.name == 'KEEP_LAST' else q.history.name.lower()
    return f'{q.reliability.name.lower()} {hist} {q.durability.name.lower()}'


def format_info(info: BagInfo) -> str:
    """Human-readable summary: storage, duration, counts per topic with type and QoS."""
    state = 'complete' if info.complete else f'INCOMPLETE: {info.note}'
    lines = [f'bag:       {info.path}', f'storage:   {info.storage} ({state})',
             f'duration:  {info.duration_s:.3f} s',
             f'start:     {info.start_ns * 1e-9:.9f} s', f'end:       {info.end_ns * 1e-9:.9f} s',
             f'messages:  {info.message_count}', 'topics:']
    width = max([len(n) for n in info.topics] + [5])
    twidth = max([len(t.msgtype) for t in info.topics.values()] + [4])
    for name in sorted(info.topics):
        t = info.topics[name]
        lines.append(f'  {name:<{width}}  {t.msgtype:<{twidth}}  {t.count:>8} msgs  {_qos_text(t.qos)}')
    if info.custom_data:
        lines.append('custom data: ' + ', '.join(sorted(info.custom_data)))
    return '\n'.join(lines)


def _info_dict(info: BagInfo) -> dict:
    return {'path': str(info.path), 'storage': info.storage, 'complete': info.complete, 'note': info.note,
            'message_count': info.message_count, 'start_ns': info.start_ns, 'end_ns': info.end_ns,
            'duration_s': info.duration_s, 'custom_data_keys': sorted(info.custom_data),
            'topics': {n: {'type': t.msgtype, 'count': t.count, 'type_description_hash': t.type_hash,
                           'qos': _qos_text(t.qos)} for n, t in sorted(info.topics.items())}}


def play_bag(path, *, rate: float = 1.0, topics=None, clock: bool = False, delay_s: float = 0.5,
             wait_for_subscribers: float = 0.0, recover: bool = False, node=None, linger_s: float = 0.5,
             log=None, clock_topic: str = '/clock', lockstep: bool = False, lockstep_timeout_s: float = 10.0,
             answers: dict | None = None) -> dict[str, int]:
    """Publish a bag's messages; return the number published per topic.

    ``rate``: time scale (1 = as recorded, 2 = twice as fast, 0 = as fast as possible).
    ``clock``: publish ``rosgraph_msgs/Clock`` with each new bag time (a recorded ``/clock`` is
    then not replayed).  ``wait_for_subscribers``: wait up to that many seconds until every
    publisher has a subscriber.  ``node``: publish from this node (else a node ``bag_player``
    is created in the default context, which must be initialised).

    ``lockstep``: drive a live controller as the mission's sim does (its lockstep): first wait until every
    played topic has a subscriber and ``controller/wrench`` a publisher (up to ``lockstep_timeout_s``), send
    the first message of each latched topic (the plan) and wait until it is acknowledged, then send each
    recorded ``odom`` once per stamp (a recorded resend is left out), with ``/clock`` at its stamp when
    ``clock``, and wait for the controller's answer stamped the same (resent every 0.5 s, at most
    ``lockstep_timeout_s``: else :class:`BagError`) before the next; the other topics go in bag order in
    between, ``rate`` does not apply, and the recorded outputs of the controller (``controller/wrench``,
    ``controller/disturbance_estimate``) are left out: the live one answers.  The answers go into ``answers``
    (odometry stamp [ns] -> ``WrenchStamped``) if given.  ``node`` must then not be
    spun by anyone else (the player spins it).
    """
    from rclpy.duration import Duration
    from rclpy.node import Node

    if not (isinstance(rate, (int, float)) and rate >= 0 and rate < float('inf')):
        raise BagError(f'rate: must be a finite number >= 0, got {excerpt(rate)}')
    info = bag_info(path, recover=recover)
    selected = _select(info, topics) if topics is not None else set(info.topics)
    if clock:
        selected.discard(clock_topic)  # the bag's time drives the clock instead
    if lockstep:
        return _play_lockstep(path, info, selected, clock=clock, recover=recover, node=node, log=log,
                              clock_topic=clock_topic, timeout_s=lockstep_timeout_s, linger_s=linger_s,
                              answers=answers)
    messages = read_bag_raw(path, sorted(selected), recover=recover) if selected else iter(())
    own = node is None
    node = node or Node('bag_player')
    try:
        pubs, ack_every = {}, {}
        for name in sorted(selected):
            qos = qos_from_rosbags(info.topics[name].qos)
            # Depth is not part of QoS matching: a deeper writer history keeps a burst (rate 0)
            # from overwriting samples a reliable reader has not acknowledged yet.  Not for
            # transient local topics, where the depth is how many old samples a late reader gets.
            if qos.durability.name != 'TRANSIENT_LOCAL':
                qos.depth = max(qos.depth, _PLAY_DEPTH)
            pubs[name] = node.create_publisher(message_class(info.topics[name].msgtype), name, qos)
            if qos.reliability.name == 'RELIABLE':
                ack_every[name] = max(1, qos.depth // 2)
        clock_pub = None
        if clock:
            from rosgraph_msgs.msg import Clock
            clock_pub = node.create_publisher(Clock, clock_topic, 10)
        deadline = time.monotonic() + wait_for_subscribers
        while wait_for_subscribers and time.monotonic() < deadline:
            if all(p.get_subscription_count() > 0 for p in pubs.values()):
                break
            time.sleep(0.01)
        if delay_s > 0:
            time.sleep(delay_s)
        counts = dict.fromkeys(pubs, 0)
        wall0 = time.monotonic()
        t0 = None
        last_clock = -1
        for topic, t_ns, data in messages:
            pub = pubs.get(topic)
            if pub is None:
                continue
            if t0 is None:
                t0 = t_ns
            if rate > 0:
                wait = wall0 + (t_ns - t0) * 1e-9 / rate - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            if clock_pub is not None and t_ns > last_clock:
                c = Clock()
                c.clock.sec, c.clock.nanosec = divmod(t_ns, 1_000_000_000)
                clock_pub.publish(c)
                last_clock = t_ns
            pub.publish(data)
            counts[topic] += 1
            if rate == 0 and topic in ack_every and counts[topic] % ack_every[topic] == 0:
                pub.wait_for_all_acked(Duration(seconds=2.0))  # as fast as the readers take it
        if linger_s > 0:
            time.sleep(linger_s)  # let reliable samples reach late readers before the writers go
        if log:
            log(f'published {sum(counts.values())} messages on {len(counts)} topics in '
                f'{time.monotonic() - wall0:.3f} s')
        return counts
    finally:
        if own:
            node.destroy_node()


_RESEND_S = 0.5          # lockstep play: wall s between resends of an odometry not answered yet


def _play_lockstep(path, info: BagInfo, selected: set, *, clock: bool, recover: bool, node, log, clock_topic: str,
                   timeout_s: float, linger_s: float, answers: dict | None) -> dict[str, int]:
    """:func:`play_bag` with ``lockstep`` (its docstring)."""
    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock

    from auv_msgs_py import conversions
    from auv_msgs_py import topics as contract

    own = node is None
    node = node or Node('bag_player')
    odom = node.resolve_topic_name(contract.ODOM.name)
    answer = node.resolve_topic_name(contract.WRENCH.name)
    controller_out = {node.resolve_topic_name(t.name) for t in contract.TOPICS.values() if t.publisher == 'controller'}
    if odom not in selected:
        raise BagError(f'--lockstep: the played topics hold no {odom} (the bag has: {", ".join(sorted(info.topics))})')
    selected = selected - controller_out
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    got: dict[int, object] = {}

    def on_answer(msg):
        got[conversions.stamp_to_ns(msg.header.stamp)] = msg

    def spin_until(cond, seconds: float) -> bool:
        end = time.monotonic() + seconds
        while not cond():
            if time.monotonic() > end:
                return False
            executor.spin_once(timeout_sec=0.01)
        return True

    try:
        sub = contract.create_subscription(node, contract.WRENCH, on_answer)
        pubs, latched = {}, set()
        for name in sorted(selected):
            qos = qos_from_rosbags(info.topics[name].qos)
            pubs[name] = node.create_publisher(message_class(info.topics[name].msgtype), name, qos)
            if qos.durability.name == 'TRANSIENT_LOCAL':
                latched.add(name)
        clock_pub = node.create_publisher(Clock, clock_topic, 10) if clock else None
        # the gate: the controller's subscriptions and its answer publisher matched
        if not spin_until(lambda: sub.get_publisher_count() > 0 and all(p.get_subscription_count() > 0
                                                                        for p in pubs.values()), timeout_s):
            missing = [n for n, p in sorted(pubs.items()) if not p.get_subscription_count()]
            missing += [f'a publisher of {answer}'] if not sub.get_publisher_count() else []
            raise BagError(f'--lockstep: nothing matched {", ".join(missing)} within {timeout_s:g} s (is the '
                           'controller running, on this ROS domain?)')
        counts = dict.fromkeys(pubs, 0)
        wall0 = time.monotonic()
        last_stamp = None

        def send(topic, data):
            pubs[topic].publish(data)
            counts[topic] += 1

        # The plan first: the first message of each latched topic (the recorder may have taken the first
        # odometry before it), acknowledged by the controller before any odometry goes.
        first_latched = {}
        if latched:
            for topic, _, data in read_bag_raw(path, sorted(latched), recover=recover):
                first_latched.setdefault(topic, data)
                if len(first_latched) == len(latched):
                    break
        for topic, data in first_latched.items():
            send(topic, data)
        for topic in first_latched:
            pubs[topic].wait_for_all_acked(Duration(seconds=timeout_s))
        skip = set(first_latched)
        for topic, t_ns, data in read_bag_raw(path, sorted(selected), recover=recover):
            if topic in skip:
                skip.discard(topic)                       # sent first
                continue
            if topic != odom:
                send(topic, data)
                continue
            stamp = conversions.stamp_to_ns(deserialize_message(data, contract.ODOM.type).header.stamp)
            if stamp == last_stamp:
                continue                                  # a resend in the recording: answered already
            last_stamp = stamp
            if clock_pub is not None:
                c = Clock()
                c.clock.sec, c.clock.nanosec = divmod(max(t_ns, stamp), 1_000_000_000)
                clock_pub.publish(c)
            send(topic, data)
            deadline = time.monotonic() + timeout_s
            while not spin_until(lambda stamp=stamp: stamp in got, _RESEND_S):
                if time.monotonic() > deadline:
                    raise BagError(f'--lockstep: no answer on {answer} to {odom} stamped {stamp * 1e-9:.3f} s within '
                                   f'{timeout_s:g} s')
                pubs[topic].publish(data)                 # the controller answers a resend from its cache
        if linger_s > 0:
            spin_until(lambda: False, linger_s)
        if answers is not None:
            answers.update(got)
        if log:
            log(f'published {sum(counts.values())} messages on {len(counts)} topics in lockstep, '
                f'{len(got)} answers on {answer}, in {time.monotonic() - wall0:.3f} s')
        return counts
    finally:
        executor.remove_node(node)
        executor.shutdown()
        if own:
            node.destroy_node()


def _cmd_info(args) -> int:
    info = bag_info(args.bag, recover=args.recover)
    if args.check:  # read and decode every message: chunk CRCs, CDR payloads
        from auv_msgs_py.bag import read_bag
        n = sum(1 for _ in read_bag(args.bag, recover=args.recover))
        if n != info.message_count:
            raise BagError(f'{args.bag}: the summary counts {info.message_count} messages but {n} were read')
    print(json.dumps(_info_dict(info), indent=2) if args.json else format_info(info))
    return 0


def _cmd_play(args) -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from auv_msgs_py.topics import topic_name_problem
    problem = topic_name_problem(args.clock_topic)
    if problem:
        raise BagError(f'--clock-topic {excerpt(args.clock_topic)}: {problem}')
    # rclpy's own handlers only flag a shutdown, which a long sleep (--rate 1e-9, --delay 1000) never looks at:
    # ours raise KeyboardInterrupt, which ends any wait at once (Ctrl-C, SIGTERM and SIGHUP alike)
    with StopSignals():
        try:
            rclpy.init(args=None, signal_handler_options=SignalHandlerOptions.NO)
            try:
                counts = play_bag(args.bag, rate=args.rate, topics=args.topics, clock=args.clock, delay_s=args.delay,
                                  wait_for_subscribers=args.wait_for_subscribers, recover=args.recover,
                                  log=lambda s: print(s, file=sys.stderr), clock_topic=args.clock_topic,
                                  lockstep=args.lockstep, lockstep_timeout_s=args.lockstep_timeout)
            finally:
                rclpy.try_shutdown()
        except KeyboardInterrupt:
            print('auv-bag: play interrupted', file=sys.stderr)
            return 130
    if args.json:
        print(json.dumps(counts))
    return 0


def _cmd_recover(args) -> int:
    src = Path(args.bag)
    out = Path(args.out) if args.out else src.with_name(src.name + '_recovered')
    info = recover_bag(src, out, args.storage)
    print(f'wrote {out}: {info.message_count} messages, {info.duration_s:.3f} s, {len(info.topics)} topics')
    src_note = bag_info(src, recover=True).note
    if src_note == 'recovered':          # no finer note: an unfinished bag read up to its last flush
        src_note = 'whatever came after its last flush (the bag was never closed)'
    if info.lost_messages or src_note:
        print(f'what was not recovered: {src_note or "nothing"}')
    return 0


def build_parser(extensions: Sequence[Callable] = ()) -> argparse.ArgumentParser:
    """The ``auv-bag`` parser: ``info``, ``play``, ``recover``, then each of ``extensions(subparsers)``."""
    p = ArgumentParser(prog='auv-bag', description='Inspect, replay, repair and analyse rosbag2 bags of auv-se3.')
    sub = p.add_subparsers(dest='command', required=True, parser_class=ArgumentParser)

    s = sub.add_parser('info', help='topics, types, counts, duration')
    s.add_argument('bag')
    s.add_argument('--json', action='store_true', help='machine-readable output')
    s.add_argument('--recover', action='store_true', help='read an unfinished or truncated bag up to its last flush')
    s.add_argument('--check', action='store_true', help='also read and decode every message (CRCs, payloads)')
    s.set_defaults(func=_cmd_info)

    s = sub.add_parser('play', help='publish the recorded messages with their timing')
    s.add_argument('bag')
    s.add_argument('--rate', type=float, default=1.0, help='time scale; 0 = as fast as possible (default 1)')
    s.add_argument('--topics', nargs='+', default=None, help='only these topics')
    s.add_argument('--clock', action='store_true', help='publish /clock from the bag time')
    s.add_argument('--clock-topic', default='/clock', help='topic for --clock (default /clock)')
    s.add_argument('--delay', type=float, default=0.5, help='wall seconds to wait before the first message')
    s.add_argument('--wait-for-subscribers', type=float, default=0.0, metavar='S',
                   help='wait up to S seconds until every topic has a subscriber')
    s.add_argument('--lockstep', action='store_true',
                   help="into a live controller as the mission's sim drives it: the plan first, then each /odom "
                        "once its predecessor is answered on controller/wrench (with --clock: /clock at its stamp); "
                        "--rate does not apply, the recorded controller outputs are left out")
    s.add_argument('--lockstep-timeout', type=float, default=10.0, metavar='S',
                   help='--lockstep: wall seconds to wait for the controller (matching, each answer; default 10)')
    s.add_argument('--recover', action='store_true')
    s.add_argument('--json', action='store_true', help='print the counts published per topic as JSON')
    s.set_defaults(func=_cmd_play)

    s = sub.add_parser('recover', help='rewrite the intact part of an unfinished or damaged bag as a closed bag')
    s.add_argument('bag')
    s.add_argument('--out', type=output_path, default=None, help='new bag folder (default BAG_recovered)')
    s.add_argument('--storage', choices=['mcap', 'sqlite3'], default=None)
    s.set_defaults(func=_cmd_recover)

    for add in extensions:
        add(sub)
    return p


def run(argv=None, extensions: Sequence[Callable] = ()) -> int:
    """Parse ``argv`` with :func:`build_parser` (``extensions`` included) and run the subcommand.

    Exit status: 0 success; 2 bad input (a bag that is not one, a bad parameter, an output that cannot
    be written: one line on stderr); what the subcommand returns otherwise.
    """
    from auv_msgs_py.params import ParameterError

    args = build_parser(extensions).parse_args(argv)
    for flag in ('rate', 'delay', 'wait_for_subscribers', 'lockstep_timeout'):     # play's numbers: finite, >= 0
        value = getattr(args, flag, 0.0)
        if not (math.isfinite(value) and value >= 0):
            print(f"auv-bag: --{flag.replace('_', '-')} must be a finite number >= 0, got {value}", file=sys.stderr)
            return 2
    try:
        return args.func(args)
    except (BagError, ParameterError) as exc:
        print(f'auv-bag: {exc}', file=sys.stderr)
        return 2
    except BrokenPipeError:  # `auv-bag info | head`
        return 0
    except OSError as exc:  # an output that cannot be written (--out, --metrics): bad input, one line
        print(f'auv-bag: {exc.filename}: {exc.strerror or exc}' if exc.filename else f'auv-bag: {exc}',
              file=sys.stderr)
        return 2


@cli_main
def main(argv=None) -> int:
    """``python -m auv_msgs_py.bag_cli``: the generic subcommands only (``auv-bag`` is ``auv_bringup.bag_cli``)."""
    return run(argv)


if __name__ == '__main__':
    raise SystemExit(main())
