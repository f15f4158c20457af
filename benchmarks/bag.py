"""Bag record and read throughput: odometry at 100 Hz over a 100 s mission (10 000 messages).

Prints one JSON object.  For each storage (mcap, sqlite3), medians over ``--repeats`` rounds
(each round runs every variant once, round-robin, so machine load hits all of them alike) of:

* ``record``: :class:`auv_msgs_py.bag_write.BagRecorder` writing rclpy ``Odometry`` messages
  (rclpy serialisation included, periodic flushes at the default 1 s) and writing the CDR bytes
  a ``raw=True`` subscription delivers; baseline: rosbags' plain ``Writer`` with the same bytes.
* ``read``: :func:`auv_msgs_py.bag.read_bag` (decoded rclpy messages) and ``read_bag_raw``
  (bytes); baselines: rosbags' plain ``Reader`` yielding bytes, and the same plus rosbags'
  own ``deserialize_cdr``.

Rates are messages/s and MB/s of CDR payload (1 MB = 1e6 bytes); ``ratio_vs_rosbags`` is our
rate divided by the baseline's, measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

RATE_HZ, DURATION_S = 100.0, 100.0


def make_odometry(n):
    from nav_msgs.msg import Odometry

    rng = np.random.default_rng(0)
    msgs, dt_ns, t0 = [], int(1e9 / RATE_HZ), 1_000_000_000
    for k in range(n):
        m = Odometry()
        t = t0 + k * dt_ns
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(t, 1_000_000_000)
        m.header.frame_id, m.child_frame_id = 'map_ned', 'base_link_frd'
        p = m.pose.pose.position
        p.x, p.y, p.z = (float(v) for v in rng.normal(size=3))
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        o = m.pose.pose.orientation
        o.x, o.y, o.z, o.w = (float(v) for v in q)
        tw = m.twist.twist
        tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.x, tw.angular.y, tw.angular.z = \
            (float(v) for v in rng.normal(size=6))
        msgs.append((t, m))
    return msgs


def timed_interleaved(fns, repeats):
    """Medians of each function's time, run round-robin so that machine load hits all alike."""
    times = [[] for _ in fns]
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            times[i].append(time.perf_counter() - t0)
    return [statistics.median(t) for t in times]


def rates(seconds, n, nbytes):
    return {'median_s': seconds, 'messages_per_s': n / seconds, 'MB_per_s': nbytes / seconds / 1e6}


def bench_storage(storage, msgs, raw, nbytes, fresh, repeats):
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from auv_msgs_py import topics
    from auv_msgs_py.bag import _CACHE, read_bag, read_bag_raw
    from auv_msgs_py.bag_types import message_definition, qos_to_rosbags, type_hash
    from auv_msgs_py.bag_write import BagRecorder

    typestore = get_typestore(Stores.ROS2_JAZZY)
    n = len(msgs)
    topic, msgtype = '/odom', 'nav_msgs/msg/Odometry'
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3

    def ours_msgs():
        with BagRecorder(fresh(), storage) as rec:
            rec.add_topic(topic, msgtype, topics.ODOM.qos)
            for t, m in msgs:
                rec.write(topic, m, t)

    def ours_raw():
        with BagRecorder(fresh(), storage) as rec:
            rec.add_topic(topic, msgtype, topics.ODOM.qos)
            for t, d in raw:
                rec.write(topic, d, t)

    def rosbags_write():
        with Writer(fresh(), version=9, storage_plugin=plugin) as w:
            conn = w.add_connection(topic, msgtype, msgdef=message_definition(msgtype), rihs01=type_hash(msgtype),
                                    offered_qos_profiles=[qos_to_rosbags(topics.ODOM.qos)])
            for t, d in raw:
                w.write(conn, t, d)

    rec_msgs, rec_raw, rec_base = timed_interleaved([ours_msgs, ours_raw, rosbags_write], repeats)

    bag = fresh()
    with BagRecorder(bag, storage) as rec:
        rec.add_topic(topic, msgtype, topics.ODOM.qos)
        for t, m in msgs:
            rec.write(topic, m, t)
    size = sum(p.stat().st_size for p in bag.iterdir())

    def read_ours():
        _CACHE.clear()  # a cold open every time, as a user's first read
        k = sum(1 for _ in read_bag(bag))
        assert k == n

    def read_ours_raw():
        _CACHE.clear()
        k = sum(1 for _ in read_bag_raw(bag))
        assert k == n

    def read_rosbags():
        with Reader(bag) as r:
            k = sum(1 for _ in r.messages())
        assert k == n

    def read_rosbags_decoded():
        with Reader(bag) as r:
            k = sum(1 for c, _, d in r.messages() if typestore.deserialize_cdr(d, c.msgtype) is not None)
        assert k == n

    rd, rd_raw, rd_base, rd_base_dec = timed_interleaved([read_ours, read_ours_raw, read_rosbags,
                                                          read_rosbags_decoded], repeats)
    return {
        'bag_bytes': size,
        'record': {
            'ours_rclpy_messages': rates(rec_msgs, n, nbytes),
            'ours_cdr_bytes': rates(rec_raw, n, nbytes),
            'rosbags_writer_baseline': rates(rec_base, n, nbytes),
            'ratio_vs_rosbags': {'rclpy_messages': rec_base / rec_msgs, 'cdr_bytes': rec_base / rec_raw},
        },
        'read': {
            'ours_decoded_rclpy': rates(rd, n, nbytes),
            'ours_cdr_bytes': rates(rd_raw, n, nbytes),
            'rosbags_reader_baseline': rates(rd_base, n, nbytes),
            'rosbags_reader_deserialize_cdr': rates(rd_base_dec, n, nbytes),
            'ratio_vs_rosbags': {'cdr_bytes': rd_base / rd_raw,
                                 'decoded_vs_rosbags_decoded': rd_base_dec / rd},
        },
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--repeats', type=int, default=7)
    args = ap.parse_args(argv)

    from rclpy.serialization import serialize_message

    n = int(RATE_HZ * DURATION_S)
    msgs = make_odometry(n)
    raw = [(t, serialize_message(m)) for t, m in msgs]
    nbytes = sum(len(d) for _, d in raw)
    tmp = Path(tempfile.mkdtemp(prefix='bag_bench_'))
    out = {'benchmark': 'bag', 'messages': n, 'rate_hz': RATE_HZ, 'duration_s': DURATION_S,
           'payload_bytes_per_message': nbytes / n, 'repeats': args.repeats, 'python': sys.version.split()[0]}
    counter = iter(range(10**9))

    def fresh():
        return tmp / f'b{next(counter)}'

    try:
        for storage in ('mcap', 'sqlite3'):
            out[storage] = bench_storage(storage, msgs, raw, nbytes, fresh, args.repeats)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(json.dumps(out, indent=2))


if __name__ == '__main__':
    main()
