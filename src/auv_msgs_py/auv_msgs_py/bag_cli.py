"""The generic part of ``auv-bag``: look into, replay and repair rosbag2 bags without the ROS command line.

    auv-bag info BAG [--json] [--check] [--recover]
    auv-bag play BAG [--rate R] [--topics T ...] [--clock] [--delay S] [--wait-for-subscribers S]
    auv-bag recover BAG [--out NEW] [--storage mcap|sqlite3]

The subcommands that need the controller or the simulator (``replay-controller``, ``plot``) are
registered on top of these by ``auv_bringup.bag_cli`` (layer 5), whose ``main`` is the ``auv-bag``
console script: :func:`build_parser` and :func:`run` take ``extensions``, callables that add
subcommands to the subparsers (each sets ``func``).  ``python -m auv_msgs_py.bag_cli`` is the
generic command alone.

``play`` publishes the recorded CDR bytes unchanged with the recorded QoS, spaced as recorded
(divided by ``--rate``; ``--rate 0`` = as fast as possible); ``--clock`` publishes
``/clock`` from the bag's time before each message (and leaves out a recorded ``/clock``).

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

from auv_msgs_py.bag import BagError, BagInfo, bag_info, message_class, qos_from_rosbags, read_bag_raw, recover_bag
from auv_msgs_py.bag import select_topics as _select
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
             log=None, clock_topic: str = '/clock') -> dict[str, int]:
    """Publish a bag's messages; return the number published per topic.

    ``rate``: time scale (1 = as recorded, 2 = twice as fast, 0 = as fast as possible).
    ``clock``: publish ``rosgraph_msgs/Clock`` with each new bag time (a recorded ``/clock`` is
    then not replayed).  ``wait_for_subscribers``: wait up to that many seconds until every
    publisher has a subscriber.  ``node``: publish from this node (else a node ``bag_player``
    is created in the default context, which must be initialised).
    """
    from rclpy.duration import Duration
    from rclpy.node import Node

    if not (isinstance(rate, (int, float)) and rate >= 0 and rate < float('inf')):
        raise BagError(f'rate: must be a finite number >= 0, got {excerpt(rate)}')
    info = bag_info(path, recover=recover)
    selected = _select(info, topics) if topics is not None else set(info.topics)
    if clock:
        selected.discard(clock_topic)  # the bag's time drives the clock instead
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
                                  log=lambda s: print(s, file=sys.stderr), clock_topic=args.clock_topic)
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
    for flag in ('rate', 'delay', 'wait_for_subscribers'):     # play's numbers: finite and >= 0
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
