"""recorder_node and attach_recorder: contract QoS, discovery, sim-time stamps, clean stop, SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import yaml
from test_bag_io import odometry, wrench

from auv_msgs_py import topics
from auv_msgs_py.bag import bag_info, read_bag
from auv_msgs_py.bag_types import BagError
from auv_msgs_py.recorder import attach_recorder, contract_topics

# Own namespace (and /clock) for this module: another test's node still alive in this process's
# ROS domain cannot publish into what we record.
NS = f'/bag_rec_{os.getpid()}'
NODE_KW = {'namespace': NS, 'cli_args': ['--ros-args', '-r', f'/clock:={NS}/clock'], 'use_global_arguments': False}
WRENCH_T = f'{NS}/{topics.WRENCH.name}'
ODOM_T = f'{NS}/{topics.ODOM.name}'
EXTRA_T = f'{NS}/extra'


class _Ros:
    """An rclpy context, a node and a spinning executor thread for the test process."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('bag_test_pub', context=self.context, **NODE_KW)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop:
            try:
                self.executor.spin_once(timeout_sec=0.02)
            except Exception:  # noqa: BLE001 - shutting down
                return

    def close(self):
        self._stop = True
        self._thread.join(5)
        self.node.destroy_node()
        self.context.try_shutdown()


def _wait(cond, timeout=15.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return False


PROBE_NS = 999_000_000_000


def _recorded(out, topic):
    try:
        return [m for t, _, m in read_bag(out, [topic], recover=True)]
    except BagError:
        return []


def _publish_mission(ros, out, n=40, extra=None):
    """Publish n wrench and n odometry messages (both reliable); return what was sent.

    First probes (stamped 999 s) until they show up in the recorder's bag: a publisher may see
    the subscription before the recorder's side of the match is complete, and a volatile sample
    sent in between is lost.
    """
    pw = ros.node.create_publisher(topics.WRENCH.type, topics.WRENCH.name, topics.WRENCH.qos)
    po = ros.node.create_publisher(topics.ODOM.type, topics.ODOM.name, topics.ODOM.qos)
    pubs = [pw, po]
    if extra is not None:
        from std_msgs.msg import String
        pe = ros.node.create_publisher(String, extra, 10)
        pubs.append(pe)
    assert _wait(lambda: all(p.get_subscription_count() > 0 for p in pubs)), 'recorder never subscribed'
    probe_w, probe_o = wrench(PROBE_NS, np.zeros(6)), odometry(PROBE_NS, 0)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        pw.publish(probe_w)
        po.publish(probe_o)
        if extra is not None:
            from std_msgs.msg import String
            pe.publish(String(data='probe'))
        time.sleep(0.1)
        if _recorded(out, WRENCH_T) and _recorded(out, ODOM_T) and (extra is None or _recorded(out, EXTRA_T)):
            break
    else:
        raise AssertionError('the recorder never wrote the probes')
    sent_w, sent_o = [], []
    for k in range(n):
        w = wrench(k, np.arange(6) + k)
        o = odometry(k, k)
        pw.publish(w)
        po.publish(o)
        sent_w.append(w)
        sent_o.append(o)
        if extra is not None and k % 10 == 0:
            from std_msgs.msg import String
            pe.publish(String(data=f'extra {k}'))
        time.sleep(0.005)
    return sent_w, sent_o


def _start_recorder(out, storage='mcap', flush=0.2, topic_list=None):
    topic_list = topic_list or ['odom', 'controller/wrench']
    cmd = ['timeout', '-k', '5', '60', sys.executable, '-m', 'auv_msgs_py.recorder', '--ros-args',
           '-r', f'__ns:={NS}', '-r', f'/clock:={NS}/clock',
           '-p', f'output:={out}', '-p', f'storage:={storage}', '-p', f'flush_period:={flush}',
           '-p', 'topics:=[' + ', '.join(topic_list) + ']']
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ),
                            start_new_session=True)


def _signal_recorder(proc, sig):
    # `timeout` is the session leader; the recorder is its child: signal the python process.
    out = subprocess.run(['pgrep', '-P', str(proc.pid)], capture_output=True, text=True).stdout.split()
    assert out, 'recorder process not found'
    os.kill(int(out[0]), sig)
    return proc.communicate(timeout=30)


def _is_probe(m):
    return hasattr(m, 'header') and m.header.stamp.sec == PROBE_NS // 1_000_000_000 or getattr(m, 'data', '') == 'probe'


def _check_topics(path, sent_w, sent_o, recover=False):
    got = [g for g in read_bag(path, recover=recover) if not _is_probe(g[2])]
    w = [m for t, _, m in got if t == WRENCH_T]
    o = [m for t, _, m in got if t == ODOM_T]
    assert w == sent_w  # reliable: every message, in order, intact
    assert o == sent_o  # odom is reliable too (CONVENTIONS.md)
    times = [t for _, t, _ in got]
    assert times == sorted(times) and times[0] > 1_500_000_000_000_000_000  # receive time (wall clock, ns)
    return got


@pytest.mark.parametrize('sig,storage', [(signal.SIGINT, 'mcap'), (signal.SIGTERM, 'sqlite3')])
def test_recorder_node_records_with_contract_qos_and_closes_cleanly(tmp_path, sig, storage):
    out = tmp_path / 'bag'
    proc = _start_recorder(out, storage, topic_list=['odom', 'controller/wrench', 'extra'])
    ros = _Ros()
    try:
        sent_w, sent_o = _publish_mission(ros, out, extra='extra')
        time.sleep(0.5)
        _, err = _signal_recorder(proc, sig)
    finally:
        ros.close()
    assert proc.returncode == 0, err
    info = bag_info(out)
    assert info.complete and info.storage == storage
    _check_topics(out, sent_w, sent_o)
    extra = [m.data for t, _, m in read_bag(out, [EXTRA_T]) if m.data != 'probe']
    assert extra == [f'extra {k}' for k in range(0, 40, 10)]  # discovered type std_msgs/msg/String
    meta = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    qos = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles'][0]
           for t in meta['topics_with_message_count']}
    assert qos[ODOM_T]['reliability'] == 'reliable'
    assert qos[WRENCH_T]['reliability'] == 'reliable'


def test_recorder_node_survives_a_volley_of_signals_and_closes_the_bag_once(tmp_path):
    # issue 21, item 1: a second signal used to land in the bag writer's close (KeyboardInterrupt, exit -2, no
    # MCAP footer, an empty metadata.yaml.tmp); now every one only sets the stop flag
    out = tmp_path / 'bag'
    proc = _start_recorder(out, 'mcap')
    ros = _Ros()
    try:
        sent_w, sent_o = _publish_mission(ros, out, n=30)
        time.sleep(0.5)
        pid = int(subprocess.run(['pgrep', '-P', str(proc.pid)], capture_output=True, text=True).stdout.split()[0])
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGINT, signal.SIGTERM, signal.SIGINT, signal.SIGINT):
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                break                                 # already gone: the rest would hit nothing
            time.sleep(0.02)
        _, err = proc.communicate(timeout=30)
    finally:
        ros.close()
    assert proc.returncode == 0, err
    assert 'Traceback' not in err and 'KeyboardInterrupt' not in err and 'recorder_node: stopped by SIGINT' in err
    from mcap.reader import make_reader
    (mcap_file,) = out.glob('*.mcap')
    with open(mcap_file, 'rb') as f:
        assert make_reader(f).get_summary() is not None          # the independent reader: summary and footer
    assert not list(out.glob('*.tmp')) and bag_info(out).complete
    _check_topics(out, sent_w, sent_o)


def test_sigkill_keeps_data_written_before_the_last_flush(tmp_path):
    out = tmp_path / 'bag'
    proc = _start_recorder(out, 'mcap', flush=0.1)
    ros = _Ros()
    try:
        sent_w, sent_o = _publish_mission(ros, out, n=60)
        time.sleep(1.0)  # ten flush periods: everything received is on disk
        _signal_recorder(proc, signal.SIGKILL)
    finally:
        ros.close()
        subprocess.run([os.path.join(os.path.dirname(sys.executable), 'fastdds'), 'shm', 'clean'],
                       capture_output=True, timeout=30)
    assert proc.returncode != 0
    with pytest.raises(BagError, match='incomplete or truncated'):
        bag_info(out)
    info = bag_info(out, recover=True)
    assert not info.complete
    _check_topics(out, sent_w, sent_o, recover=True)


def test_recorder_node_rejects_bad_parameters(tmp_path):
    r = subprocess.run(['timeout', '-k', '5', '60', sys.executable, '-m', 'auv_msgs_py.recorder', '--ros-args',
                        '-p', f'output:={tmp_path / "b"}', '-p', 'storage:=rosbag1'],
                       capture_output=True, text=True, timeout=70)
    assert r.returncode == 2 and 'storage' in r.stderr and 'Traceback' not in r.stderr, r.stderr
    assert not (tmp_path / 'b').exists()
    for topic_list, message in (('[odom, "bad name!"]', 'not a valid topic name'),
                                ('[x=nav_msgs/msg/Nope]', 'not installed')):
        r = subprocess.run(['timeout', '-k', '5', '60', sys.executable, '-m', 'auv_msgs_py.recorder', '--ros-args',
                            '-p', f'output:={tmp_path / "c"}', '-p', f'topics:={topic_list}'],
                           capture_output=True, text=True, timeout=70)
        assert r.returncode == 2 and message in r.stderr and 'Traceback' not in r.stderr, r.stderr
        assert not (tmp_path / 'c').exists()  # a start that failed leaves no empty bag behind


def test_explicit_type_for_a_topic_without_publishers(tmp_path):
    ros = _Ros()
    try:
        session = attach_recorder(ros.node, tmp_path / 'bag', ['typed=std_msgs/msg/String', 'untyped'])
        assert session.topics == [f'{NS}/typed'] and session.pending == [f'{NS}/untyped']
        session.close()
    finally:
        ros.close()
    assert bag_info(tmp_path / 'bag').topics[f'{NS}/typed'].msgtype == 'std_msgs/msg/String'


def test_attach_recorder_to_executor_stamps_with_sim_time(tmp_path):
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock

    ros = _Ros()
    try:
        session = attach_recorder(ros.executor, tmp_path / 'bag', ['controller/wrench'], use_sim_time=True,
                                  flush_period_s=0.1, node_kwargs=NODE_KW)
        pc = ros.node.create_publisher(Clock, '/clock', QoSProfile(depth=10))
        pw = ros.node.create_publisher(topics.WRENCH.type, topics.WRENCH.name, topics.WRENCH.qos)
        assert _wait(lambda: pw.get_subscription_count() > 0 and pc.get_subscription_count() > 0)
        time.sleep(0.3)
        sent = []
        for k in range(10):
            t_ns = 7_000_000_000 + k * 100_000_000
            c = Clock()
            c.clock.sec, c.clock.nanosec = divmod(t_ns, 1_000_000_000)
            pc.publish(c)
            # the node's clock must have taken the new time before the message arrives
            assert _wait(lambda t=t_ns: session.node.get_clock().now().nanoseconds == t, 5)
            w = wrench(t_ns, np.full(6, float(k)))
            pw.publish(w)
            sent.append((t_ns, w))
            assert _wait(lambda n=k + 1: session.recorder.counts[WRENCH_T] == n, 5)
        session.close()
    finally:
        ros.close()
    got = [(t, m) for _, t, m in read_bag(tmp_path / 'bag')]
    assert got == sent


def test_attach_recorder_to_node_default_topics_are_the_contract(tmp_path):
    ros = _Ros()
    try:
        session = attach_recorder(ros.node, tmp_path / 'bag', custom_data={'scenario': 'paper'})
        expected = {ros.node.resolve_topic_name(n) for n in contract_topics()}
        assert set(session.topics) == expected and f'{NS}/clock' in expected
        assert session.node is ros.node
        session.close()
        session.close()  # idempotent
    finally:
        ros.close()
    info = bag_info(tmp_path / 'bag')
    assert set(info.topics) == expected and info.message_count == 0
    assert info.custom_data['scenario'] == 'paper'
    with pytest.raises(BagError, match='expected an rclpy Node or Executor'):
        attach_recorder(object(), tmp_path / 'bag2')
    assert not (tmp_path / 'bag2').exists() or bag_info(tmp_path / 'bag2').message_count == 0
