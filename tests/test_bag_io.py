"""auv_msgs_py.bag: rosbag2 v9 bags written with rosbags, read back intact, by us and by others.

The synthetic streams below stand in for a mission (odometry at 100 Hz, the controller's wrench
and disturbance estimate, the planner's path and reference, diagnostics, /clock); the other
bag tests import them.
"""

from __future__ import annotations

import math
import shutil
import sqlite3
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_msgs_py import bag, bag_types
from auv_msgs_py.bag import bag_info, read_bag, recover_bag
from auv_msgs_py.bag_types import BagError
from auv_msgs_py.bag_write import BagRecorder

ODOM = ('/odom', 'nav_msgs/msg/Odometry')
WRENCH = ('/controller/wrench', 'geometry_msgs/msg/WrenchStamped')
DHAT = ('/controller/disturbance_estimate', 'geometry_msgs/msg/WrenchStamped')
PATH = ('/planner/path', 'nav_msgs/msg/Path')
REF = ('/planner/reference', 'trajectory_msgs/msg/MultiDOFJointTrajectory')
DIAG = ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray')
CLOCK = ('/clock', 'rosgraph_msgs/msg/Clock')


def _stamp(msg_stamp, t_ns):
    msg_stamp.sec, msg_stamp.nanosec = divmod(int(t_ns), 1_000_000_000)


def qos_for(topic):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    if topic in (PATH[0], REF[0]):
        return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    return QoSProfile(depth=10)


def odometry(t_ns, k, rng=None):
    """A non-trivial Odometry at sample k (unit quaternion, covariances, frame ids)."""
    from nav_msgs.msg import Odometry

    rng = rng or np.random.default_rng(k)
    m = Odometry()
    _stamp(m.header.stamp, t_ns)
    m.header.frame_id = 'map_ned'
    m.child_frame_id = 'base_link_frd'
    p = m.pose.pose.position
    p.x, p.y, p.z = 1.5 * k * 0.01, math.sin(k * 0.01), 0.1 * k * 0.01
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    o = m.pose.pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in q)
    nu = rng.normal(size=6)
    lt, an = m.twist.twist.linear, m.twist.twist.angular
    lt.x, lt.y, lt.z, an.x, an.y, an.z = (float(v) for v in nu)
    m.pose.covariance = rng.normal(size=36)
    m.twist.covariance = rng.normal(size=36)
    return m


def wrench(t_ns, tau):
    from geometry_msgs.msg import WrenchStamped

    m = WrenchStamped()
    _stamp(m.header.stamp, t_ns)
    m.header.frame_id = 'base_link_frd'
    f, n = m.wrench.force, m.wrench.torque
    f.x, f.y, f.z, n.x, n.y, n.z = (float(v) for v in tau)
    return m


def path_msg(t_ns, n=50):
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg

    m = PathMsg()
    _stamp(m.header.stamp, t_ns)
    m.header.frame_id = 'map_ned'
    for i in range(n):
        ps = PoseStamped()
        ps.header.frame_id = 'map_ned'
        _stamp(ps.header.stamp, t_ns + i * 10_000_000)
        ps.pose.position.x = float(i)
        ps.pose.orientation.w = 1.0
        m.poses.append(ps)
    return m


def reference_msg(t_ns, n=20):
    from geometry_msgs.msg import Transform, Twist
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    m = MultiDOFJointTrajectory()
    _stamp(m.header.stamp, t_ns)
    m.header.frame_id = 'map_ned'
    m.joint_names = ['base_link_frd']
    for i in range(n):
        pt = MultiDOFJointTrajectoryPoint()
        tr = Transform()
        tr.translation.x = 0.5 * i
        tr.rotation.w = 1.0
        tw = Twist()
        tw.linear.x = 1.5
        ac = Twist()
        ac.angular.z = 0.01 * i
        pt.transforms, pt.velocities, pt.accelerations = [tr], [tw], [ac]
        pt.time_from_start.sec = i
        m.points.append(pt)
    return m


def diagnostics_msg(t_ns, k):
    from builtin_interfaces.msg import Time

    from auv_msgs_py.diagnostics import OK, make_array, make_status

    stamp = Time()
    _stamp(stamp, t_ns)
    return make_array(stamp, [make_status('controller', OK, 'ok', {'dropped_messages': k})])


def clock_msg(t_ns):
    from rosgraph_msgs.msg import Clock

    m = Clock()
    _stamp(m.clock, t_ns)
    return m


def mission_stream(seconds=2.0, rate_hz=100.0, t0_ns=1_000_000_000):
    """Synthetic mission: [(topic, msgtype, t_ns, msg)] in time order."""
    rng = np.random.default_rng(7)
    dt = int(round(1e9 / rate_hz))
    out = [(PATH[0], PATH[1], t0_ns, path_msg(t0_ns)), (REF[0], REF[1], t0_ns, reference_msg(t0_ns))]
    for k in range(int(round(seconds * rate_hz))):
        t = t0_ns + k * dt
        out.append((CLOCK[0], CLOCK[1], t, clock_msg(t)))
        out.append((ODOM[0], ODOM[1], t, odometry(t, k, rng)))
        out.append((WRENCH[0], WRENCH[1], t + 1000, wrench(t, rng.normal(size=6) * 10)))
        out.append((DHAT[0], DHAT[1], t + 2000, wrench(t, rng.normal(size=6))))
        if k % 100 == 0:
            out.append((DIAG[0], DIAG[1], t + 3000, diagnostics_msg(t, k)))
    return out


def write_stream(path, stream, storage='mcap', **kw):
    with BagRecorder(path, storage, **kw) as rec:
        for topic, msgtype, _, _ in stream:
            rec.add_topic(topic, msgtype, qos_for(topic))
        for topic, _, t, msg in stream:
            rec.write(topic, msg, t)
    return rec


def _sorted(stream):
    return sorted(((s[0], s[2], s[3]) for s in stream), key=lambda x: x[1])


@pytest.fixture(scope='module')
def stream():
    return mission_stream()


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_round_trip_every_message_intact(tmp_path, stream, storage):
    write_stream(tmp_path / 'b', stream, storage)
    got = list(read_bag(tmp_path / 'b'))
    want = _sorted(stream)
    assert len(got) == len(want)
    # Same (topic, time) multiset, and each decoded message equals what was written.
    by_key = {(t, ts): m for t, ts, m in want}
    assert len(by_key) == len(want)
    for topic, t_ns, msg in got:
        assert msg == by_key[(topic, t_ns)], (topic, t_ns)
    assert [g[1] for g in got] == sorted(g[1] for g in got)
    info = bag_info(tmp_path / 'b')
    assert info.complete and info.storage == storage
    assert info.message_count == len(want)
    assert info.topics[ODOM[0]].count == 200
    assert info.start_ns == want[0][1] and info.end_ns == want[-1][1]


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_metadata_is_rosbag2_v9_with_contract_qos_and_hashes(tmp_path, stream, storage):
    write_stream(tmp_path / 'b', stream, storage)
    meta = yaml.safe_load((tmp_path / 'b' / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9
    assert meta['storage_identifier'] == storage
    suffix = '.mcap' if storage == 'mcap' else '.db3'
    assert meta['relative_file_paths'] == ['b' + suffix]
    assert meta['message_count'] == len(stream)
    topics = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    assert set(topics) == {s[0] for s in stream}
    for entry in topics.values():
        tm = entry['topic_metadata']
        assert tm['serialization_format'] == 'cdr'
        # The hash the installed interface package advertises (share/<pkg>/msg/<Name>.json),
        # which equals rosbags' own computation for these types.
        assert tm['type_description_hash'] == bag_types._wheel_type_hash(tm['type'])
        assert tm['type_description_hash'] == bag_types._typestore().hash_rihs01(tm['type'])
        assert tm['type_description_hash'].startswith('RIHS01_')
    odom_qos = topics['/odom']['topic_metadata']['offered_qos_profiles'][0]
    assert odom_qos['reliability'] == 'reliable' and odom_qos['depth'] == 10
    assert odom_qos['history'] == 'keep_last' and odom_qos['durability'] == 'volatile'
    path_qos = topics['/planner/path']['topic_metadata']['offered_qos_profiles'][0]
    assert path_qos['reliability'] == 'reliable' and path_qos['durability'] == 'transient_local'


def _same_fields(rclpy_msg, other, where=''):
    """Compare an rclpy message with an independently decoded object field by field."""
    for name in rclpy_msg.get_fields_and_field_types():
        a, b = getattr(rclpy_msg, name), getattr(other, name)
        if hasattr(a, 'get_fields_and_field_types'):
            _same_fields(a, b, f'{where}.{name}')
        elif isinstance(a, (list, tuple)) and a and hasattr(a[0], 'get_fields_and_field_types'):
            assert len(a) == len(b), f'{where}.{name}'
            for i, (x, y) in enumerate(zip(a, b)):
                _same_fields(x, y, f'{where}.{name}[{i}]')
        elif isinstance(a, bytes) and len(a) == 1 and isinstance(b, int):  # rclpy 'byte' vs an int
            assert a[0] == b, f'{where}.{name}'
        elif isinstance(a, (np.ndarray, list, tuple, bytes, bytearray)):
            assert list(np.asarray(a).tolist()) == list(np.asarray(b).tolist()), f'{where}.{name}'
        else:
            assert a == b, f'{where}.{name}: {a!r} != {b!r}'


def test_independent_mcap_reader_decodes(tmp_path, stream):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    write_stream(tmp_path / 'b', stream, 'mcap')
    want = {(t, ts): m for t, ts, m in _sorted(stream)}
    n = 0
    with open(tmp_path / 'b' / 'b.mcap', 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(stream)
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
            _same_fields(want[(channel.topic, message.log_time)], decoded, channel.topic)
            n += 1
    assert n == len(stream)


def test_independent_sqlite3_reader_decodes(tmp_path, stream):
    from rclpy.serialization import deserialize_message

    write_stream(tmp_path / 'b', stream, 'sqlite3')
    want = {(t, ts): m for t, ts, m in _sorted(stream)}
    con = sqlite3.connect(tmp_path / 'b' / 'b.db3')
    topics = {tid: (name, typ) for tid, name, typ in con.execute('SELECT id, name, type FROM topics')}
    rows = con.execute('SELECT topic_id, timestamp, data FROM messages').fetchall()
    con.close()
    assert len(rows) == len(stream)
    for tid, t_ns, data in rows:
        name, typ = topics[tid]
        pkg, _, cls = typ.split('/')
        msg_cls = getattr(__import__(f'{pkg}.msg', fromlist=[cls]), cls)
        assert deserialize_message(data, msg_cls) == want[(name, t_ns)]


def test_payload_is_rclpy_cdr(tmp_path):
    """Bytes written from an rclpy message are exactly rclpy.serialization's bytes."""
    from rclpy.serialization import serialize_message

    m = odometry(5, 3)
    with BagRecorder(tmp_path / 'b') as rec:
        rec.add_topic(*ODOM, qos_for(ODOM[0]))
        rec.write(ODOM[0], m, 5)
    ((topic, t_ns, data),) = list(bag.read_bag_raw(tmp_path / 'b'))
    assert (topic, t_ns, data) == (ODOM[0], 5, serialize_message(m))


@settings(max_examples=15, deadline=None)
@given(xs=st.lists(st.floats(allow_nan=False, allow_infinity=True, width=64), min_size=1, max_size=40),
       storage=st.sampled_from(['mcap', 'sqlite3']),
       frame=st.text(st.characters(codec='utf-8', exclude_characters='\x00'), max_size=12))
def test_round_trip_property(xs, storage, frame):
    from geometry_msgs.msg import WrenchStamped

    with tempfile.TemporaryDirectory() as tmp:
        msgs = []
        with BagRecorder(Path(tmp) / 'b', storage) as rec:
            rec.add_topic('w', 'geometry_msgs/WrenchStamped')
            for i, x in enumerate(xs):
                m = WrenchStamped()
                m.header.frame_id = frame
                m.wrench.force.x, m.wrench.torque.z = x, -x
                rec.write('w', m, 10 * i)
                msgs.append(m)
        got = list(read_bag(Path(tmp) / 'b', topics=['w']))
        assert [g[2] for g in got] == msgs
        assert [g[1] for g in got] == [10 * i for i in range(len(xs))]


def test_topic_filter_and_unknown_topic(tmp_path, stream):
    write_stream(tmp_path / 'b', stream)
    got = list(read_bag(tmp_path / 'b', topics=['odom', '/controller/wrench']))
    assert {g[0] for g in got} == {'/odom', '/controller/wrench'} and len(got) == 400
    with pytest.raises(BagError, match="no topic 'nope'"):
        read_bag(tmp_path / 'b', topics=['nope'])


def test_writer_rejects_bad_input(tmp_path):
    with pytest.raises(BagError, match='storage'):
        BagRecorder(tmp_path / 'x', 'rosbag1')
    with BagRecorder(tmp_path / 'b') as rec:
        with pytest.raises(BagError, match='pkg/msg/Name'):
            rec.add_topic('a', 'Odometry')
        with pytest.raises(BagError, match='not installed'):
            rec.add_topic('a', 'nav_msgs/msg/NoSuchType')
        rec.add_topic(*ODOM)
        with pytest.raises(BagError, match='already added with type'):
            rec.add_topic(ODOM[0], 'geometry_msgs/msg/WrenchStamped')
        with pytest.raises(BagError, match="topic '/nope' was not added"):
            rec.write('/nope', b'', 0)
        with pytest.raises(BagError, match='expected a nav_msgs/msg/Odometry'):
            rec.write(ODOM[0], wrench(0, np.zeros(6)), 0)
        with pytest.raises(BagError, match='t_ns'):
            rec.write(ODOM[0], odometry(0, 0), -1)
    with pytest.raises(BagError, match='already exists'):
        BagRecorder(tmp_path / 'b')
    with pytest.raises(BagError, match='closed'):
        rec.write(ODOM[0], odometry(0, 0), 0)


# -- data safety -------------------------------------------------------------------------------


def _abandon(path, storage, n_flushed, n_unflushed):
    """Write, flush, write more, and copy the bag as a SIGKILL would leave it (never closed)."""
    rec = BagRecorder(path, storage, flush_period_s=1e6)
    rec.add_topic(*WRENCH)
    msgs = [wrench(i, [i, 0, 0, 0, 0, -i]) for i in range(n_flushed + n_unflushed)]
    for i in range(n_flushed):
        rec.write(WRENCH[0], msgs[i], i)
    rec.flush()
    for i in range(n_flushed, n_flushed + n_unflushed):
        rec.write(WRENCH[0], msgs[i], i)
    if storage == 'mcap':
        rec._writer.storage.bio.flush()  # even the partial chunk's neighbours reach the file
    dead = Path(str(path) + '_killed')
    shutil.copytree(path, dead)
    rec.close()
    return dead, msgs


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_unfinished_bag_reads_up_to_last_flush(tmp_path, storage):
    dead, msgs = _abandon(tmp_path / 'b', storage, 300, 40)
    with pytest.raises(BagError, match='incomplete or truncated.*recover'):
        read_bag(dead)
    got = list(read_bag(dead, recover=True))
    assert [g[2] for g in got] == msgs[:300]
    info = bag_info(dead, recover=True)
    assert not info.complete and info.message_count == 300 and info.note
    # metadata.yaml was rewritten at the flush: ros2 tools see the topics and the flushed count.
    meta = yaml.safe_load((dead / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == 300
    fixed = recover_bag(dead, tmp_path / 'fixed')
    assert fixed.complete and fixed.message_count == 300
    assert [g[2] for g in read_bag(tmp_path / 'fixed')] == msgs[:300]
    assert fixed.topics[WRENCH[0]].qos == info.topics[WRENCH[0]].qos


def test_truncated_mcap_inside_a_chunk_keeps_earlier_chunks(tmp_path):
    rec = BagRecorder(tmp_path / 'b', flush_period_s=1e6)
    rec.add_topic(*WRENCH)
    for i in range(200):
        rec.write(WRENCH[0], wrench(i, np.full(6, i)), i)
        if i % 50 == 49:
            rec.flush()
    rec.close()
    file = tmp_path / 'b' / 'b.mcap'
    data = file.read_bytes()
    # Cut in the middle of the third chunk: the first two (100 messages) are intact.
    from mcap.reader import make_reader

    with open(file, 'rb') as f:
        chunks = sorted(c.chunk_start_offset for c in make_reader(f).get_summary().chunk_indexes)
    file.write_bytes(data[:chunks[2] + 100])
    with pytest.raises(BagError, match='incomplete or truncated'):
        bag_info(tmp_path / 'b')
    got = list(read_bag(tmp_path / 'b', recover=True))
    assert [g[1] for g in got] == list(range(100))


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_corrupt_bag_clear_error(tmp_path, stream, storage):
    write_stream(tmp_path / 'b', stream, storage)
    file = next(p for p in (tmp_path / 'b').iterdir() if p.suffix in ('.mcap', '.db3'))
    data = bytearray(file.read_bytes())
    # MCAP: a flipped region inside a chunk fails its CRC-32.  sqlite3 has no checksums, so a
    # flip inside a BLOB is undetectable by design; damage its b-tree structure instead.
    mid = len(data) // 2 if storage == 'mcap' else 100
    data[mid:mid + 64] = b'\xa5' * 64
    file.write_bytes(bytes(data))
    with pytest.raises(BagError, match=r'corrupt|malformed') as err:
        list(read_bag(tmp_path / 'b'))
    assert '\n' not in str(err.value)


def test_not_a_bag_errors(tmp_path):
    with pytest.raises(BagError, match='no such bag'):
        bag_info(tmp_path / 'missing')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match='not a bag'):
        bag_info(tmp_path / 'empty')
    (tmp_path / 'junk').mkdir()
    (tmp_path / 'junk' / 'junk.mcap').write_bytes(b'hello world, not mcap')
    with pytest.raises(BagError, match='not an MCAP file'):
        bag_info(tmp_path / 'junk')
    (tmp_path / 'junk2').mkdir()
    (tmp_path / 'junk2' / 'junk2.db3').write_bytes(b'x' * 4096)
    with pytest.raises(BagError, match='corrupt sqlite3'):
        bag_info(tmp_path / 'junk2')
    (tmp_path / 'meta').mkdir()
    (tmp_path / 'meta' / 'metadata.yaml').write_text('{not: [valid')
    with pytest.raises(BagError, match='metadata'):
        bag_info(tmp_path / 'meta')


def test_custom_data_round_trip_also_when_unfinished(tmp_path):
    rec = BagRecorder(tmp_path / 'b', flush_period_s=1e6)
    rec.add_topic(*WRENCH)
    rec.set_custom_data('params/controller_node', 'controller_node:\n  ros__parameters: {k: 1}\n')
    rec.write(WRENCH[0], wrench(1, np.zeros(6)), 1)
    rec.flush()
    shutil.copytree(tmp_path / 'b', tmp_path / 'dead')
    rec.close()
    recover_bag(tmp_path / 'dead', tmp_path / 'fixed')
    for path, recover in ((tmp_path / 'b', False), (tmp_path / 'dead', True), (tmp_path / 'fixed', False)):
        custom = bag_info(path, recover=recover).custom_data
        assert custom['params/controller_node'] == 'controller_node:\n  ros__parameters: {k: 1}\n'
        assert custom['writer'] == 'auv_msgs_py.bag'
    with pytest.raises(BagError, match='string'):
        BagRecorder(tmp_path / 'c').set_custom_data('k', 1)


def test_split_and_compressed_bags_as_ros2_bag_writes_them(tmp_path):
    """Bags from a real `ros2 bag record`: split into several files, or zstd-compressed."""
    from rclpy.serialization import serialize_message
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    msgs = [wrench(i, np.full(6, float(i))) for i in range(20)]
    for part, rng in (('a', range(0, 10)), ('b', range(10, 20))):
        with BagRecorder(tmp_path / part) as rec:
            rec.add_topic(*WRENCH)
            for i in rng:
                rec.write(WRENCH[0], msgs[i], i)
    (tmp_path / 'b' / 'b.mcap').rename(tmp_path / 'a' / 'a_1.mcap')
    meta_path = tmp_path / 'a' / 'metadata.yaml'
    doc = yaml.safe_load(meta_path.read_text())
    info = doc['rosbag2_bagfile_information']
    info['relative_file_paths'] = ['a.mcap', 'a_1.mcap']
    info['message_count'] = 20
    info['topics_with_message_count'][0]['message_count'] = 20
    info['duration'] = {'nanoseconds': 19}
    info['files'] = [dict(info['files'][0]), dict(info['files'][0], path='a_1.mcap')]
    meta_path.write_text(yaml.safe_dump(doc))
    assert [m for _, _, m in read_bag(tmp_path / 'a')] == msgs
    assert bag_info(tmp_path / 'a').message_count == 20

    w = Writer(tmp_path / 'z', version=9, storage_plugin=StoragePlugin.MCAP)
    w.set_compression(CompressionMode.FILE, CompressionFormat.ZSTD)
    w.open()
    conn = w.add_connection(WRENCH[0], WRENCH[1], typestore=bag_types._typestore())
    for i, m in enumerate(msgs):
        w.write(conn, i, serialize_message(m))
    w.close()
    assert [m for _, _, m in read_bag(tmp_path / 'z')] == msgs
