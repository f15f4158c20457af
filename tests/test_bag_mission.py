"""The mission's own bag (``run_mission(record_bag=True)``): complete, readable by others, and
``auv-bag plot`` / ``replay-controller`` reproduce the live run's data from it."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import yaml

from auv_bringup.bag_cli import bag_series
from auv_msgs_py import topics
from auv_msgs_py.bag import bag_info, read_bag_raw

DURATION = 3.0


@pytest.fixture(scope='module')
def mission(tmp_path_factory):
    from auv_bringup.mission import run_mission

    out = tmp_path_factory.mktemp('mission') / 'out'
    summary = run_mission('paper', out, duration=DURATION, progress=False, figures=False, timeout_s=300)
    return out, summary


def test_mission_bag_is_complete_with_contract_topics_and_qos(mission):
    out, summary = mission
    assert summary['ros']['bag'] == str(out / 'bag')
    info = bag_info(out / 'bag')
    assert info.complete and info.storage == 'mcap'
    for t in (topics.ODOM, topics.WRENCH, topics.DISTURBANCE_ESTIMATE, topics.REFERENCE, topics.PATH,
              topics.SIM_DISTURBANCE, topics.CLOCK):
        name = '/' + t.name.lstrip('/')
        assert name in info.topics and info.topics[name].msgtype == t.type_name, name
        assert info.topics[name].count > 0, name
    steps = summary['ros']['control_samples']
    assert steps >= 10
    assert info.topics['/odom'].count >= steps and info.topics['/controller/wrench'].count >= steps
    meta = yaml.safe_load((out / 'bag' / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    qos = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles'][0]
           for t in meta['topics_with_message_count']}
    assert qos['/odom']['reliability'] == 'reliable'
    assert qos['/planner/reference']['durability'] == 'transient_local'
    # sim time stamps: the recorder ran on the sim's clock, which starts at 1 s (what came before
    # the first /clock is written at 1 s, not 0)
    assert info.start_ns == 1_000_000_000 and info.end_ns <= int((1.0 + DURATION + 1.0) * 1e9)


def test_mission_bag_decodes_with_mcap_ros2(mission):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out, _ = mission
    info = bag_info(out / 'bag')
    n = 0
    with open(out / 'bag' / 'bag.mcap', 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, _, decoded in reader.iter_decoded_messages():
            assert decoded is not None
            n += 1
    assert n == info.message_count == sum(1 for _ in read_bag_raw(out / 'bag'))


def test_bag_series_equal_the_missions_series(mission):
    out, _ = mission
    data = bag_series(out / 'bag')
    assert data['replay']['bit_identical_tau'] and data['replay']['bit_identical_d_hat']
    live = dict(np.load(out / 'series.npz'))
    S = data['series']
    assert set(live) <= set(S)
    for key, value in live.items():
        assert S[key].shape == value.shape, key
        if key == 'g':  # the attitude travels as a quaternion: equal to rounding
            assert np.max(np.abs(S[key] - value)) < 1e-14
            assert np.array_equal(S[key][:, :3, 3], value[:, :3, 3])
        else:
            assert np.array_equal(S[key], value), key


def test_plot_and_replay_cli_on_the_mission_bag(mission, tmp_path):
    from auv_bringup.figures import FIGURE_NAMES

    out, _ = mission
    cli = ['timeout', '-k', '5', '300', sys.executable, '-m', 'auv_bringup.bag_cli']
    r = subprocess.run([*cli, 'plot', str(out / 'bag'), '--out', str(tmp_path / 'fig')], capture_output=True,
                       text=True, timeout=310, env=dict(os.environ))
    assert r.returncode == 0, r.stderr
    assert all((tmp_path / 'fig' / n).stat().st_size > 10_000 for n in FIGURE_NAMES)
    r = subprocess.run([*cli, 'replay-controller', str(out / 'bag'), '--check'], capture_output=True, text=True,
                       timeout=310, env=dict(os.environ))
    assert r.returncode == 0, r.stderr


def _start_mission(out):
    code = 'import sys; from auv_bringup.mission import main_ros; sys.exit(main_ros(sys.argv[1:]))'
    cmd = ['timeout', '-k', '5', '120', sys.executable, '-c', code, '--out', str(out), '--real-time-factor', '1',
           '--no-figures', '--no-progress', '--duration', '30']
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ),
                            start_new_session=True)


def _wait_for_bag_seconds(bag, seconds, timeout=60.0):
    import time

    from auv_msgs_py.bag_types import BagError
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            info = bag_info(bag, recover=True)
            if info.topics.get('/odom') and info.duration_s >= seconds:
                return info
        except BagError:
            pass
        time.sleep(0.2)
    raise AssertionError(f'the mission bag never reached {seconds} s')


def _python_child(proc):
    out = subprocess.run(['pgrep', '-P', str(proc.pid)], capture_output=True, text=True).stdout.split()
    assert out, 'mission process not found'
    return int(out[0])


def test_sigkilled_mission_bag_reads_up_to_its_last_flush(tmp_path):
    import signal

    from auv_bringup.bag_cli import replay_controller
    from auv_msgs_py.bag_types import BagError

    out = tmp_path / 'm'
    proc = _start_mission(out)
    try:
        seen = _wait_for_bag_seconds(out / 'bag', 2.0)
        os.kill(_python_child(proc), signal.SIGKILL)
        proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        subprocess.run([os.path.join(os.path.dirname(sys.executable), 'fastdds'), 'shm', 'clean'],
                       capture_output=True, timeout=30)
    with pytest.raises(BagError, match='incomplete'):
        bag_info(out / 'bag')
    info = bag_info(out / 'bag', recover=True)
    assert not info.complete and info.duration_s >= seen.duration_s  # nothing flushed before was lost
    assert info.topics['/odom'].count >= seen.topics['/odom'].count
    # The recovered part is a valid run: the controller replays bit for bit on it.
    res = replay_controller(out / 'bag', recover=True)
    assert res['steps'] >= 10 and res['bit_identical_tau'] and res['bit_identical_d_hat']


def test_interrupted_mission_closes_its_bag(tmp_path):
    import signal

    out = tmp_path / 'm'
    proc = _start_mission(out)
    try:
        _wait_for_bag_seconds(out / 'bag', 1.0)
        os.kill(_python_child(proc), signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    info = bag_info(out / 'bag')
    assert info.complete and info.topics['/odom'].count > 0
