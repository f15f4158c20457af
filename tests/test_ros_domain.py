"""Two missions on one machine never mix: auv-mission's private ROS domain, --domain-id, the allocator.

Before: both missions joined the environment's domain, each controller answered the other's odometry,
and the first ended metres off and hung.  Now each run claims its own domain id (lock file, localhost
discovery); a given --domain-id is claimed too, so a second mission on it is refused at once, and a
mission stops with an error when a foreign node of its names shows up in its domain.
"""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from auv_msgs_py.domain import DomainInUse, claim_domain_id, isolation_environment

MISSION = [sys.executable, '-m', 'auv_bringup.mission', '--scenario', 'calm', '--no-bag', '--no-figures']


def test_claims_are_exclusive_and_name_the_holder():
    a = claim_domain_id(holder='test A')
    b = claim_domain_id(holder='test B')
    assert a.domain_id != b.domain_id and 1 <= a.domain_id <= 101
    with pytest.raises(DomainInUse, match=rf'ROS domain {a.domain_id} is in use by test A \(pid {os.getpid()}\)'):
        claim_domain_id(a.domain_id)
    a.release()
    with claim_domain_id(a.domain_id, holder='test C') as c:       # free again
        assert c.domain_id == a.domain_id and c.held
    assert not c.held
    b.release()
    for bad in (-1, 233, 1.5, True):
        with pytest.raises(ValueError, match='domain id'):
            claim_domain_id(bad)
    assert isolation_environment(7) == {'ROS_DOMAIN_ID': '7', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    assert isolation_environment(7, localhost=False) == {'ROS_DOMAIN_ID': '7'}


@pytest.mark.parametrize('domain', [0, 232])
def test_the_ends_of_the_ros_domain_range_can_be_claimed(domain):
    """0 and 232 are valid ROS domain ids (MAX_DOMAIN_ID): a claim of either is not refused as out of
    range (another process of this machine may hold it: then it is in use, which is no range error)."""
    try:
        with claim_domain_id(domain, holder='test ends') as c:
            assert c.domain_id == domain and c.held
    except DomainInUse:
        pass


@pytest.mark.parametrize('pid', [0, 1, 2])
def test_a_free_id_is_searched_within_the_range_only(monkeypatch, pid):
    """Claims from a small range (ids no test process uses) until none is left: each id distinct and inside
    it, whatever the starting point (pid % span, here each of the three) and however far the search wraps;
    then a one-line refusal."""
    import auv_msgs_py.domain as domain
    monkeypatch.setattr(domain.os, 'getpid', lambda: pid)
    claims = []
    try:
        for _ in range(4):
            try:
                claims.append(claim_domain_id(first=150, last=152, holder='test range'))
            except RuntimeError as exc:
                assert str(exc) == 'every ROS domain id in [150, 152] is claimed by another process'
                break
        ids = [c.domain_id for c in claims]
        assert ids and len(set(ids)) == len(ids) and all(150 <= i <= 152 for i in ids), ids
        assert len(ids) <= 3
    finally:
        for c in claims:
            c.release()


def _start(out, *extra, duration=6.0, rtf=2.0):
    return subprocess.Popen([*MISSION, '--out', str(out), '--duration', str(duration), '--real-time-factor', str(rtf),
                             '--json', *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc, timeout=120):
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f'auv-mission hung: {err[-2000:]}')
    return proc.returncode, out, err


def test_two_concurrent_missions_each_run_alone_on_a_private_domain(tmp_path):
    """Both in the same environment (the same ROS_DOMAIN_ID, as two users' shells would have): both end as a
    lone run does (the batch runner's result to 1e-6 m), neither hangs."""
    from auv_bringup.batch import run_scenario
    procs = [_start(tmp_path / f'm{i}', '--no-progress') for i in range(2)]
    results = [_finish(p) for p in procs]
    batch = run_scenario('calm', duration=6.0).series['g'][-1, :3, 3]
    domains = []
    for i, (code, out, err) in enumerate(results):
        assert code == 0, err
        ros = json.loads(out)['ros']
        assert ros['domain'] == 'private' and ros['unanswered_steps'] == 0 and ros['lockstep_timeouts'] == 0
        domains.append(ros['domain_id'])
        final = np.load(tmp_path / f'm{i}' / 'series.npz')['g'][-1, :3, 3]
        assert np.abs(final - batch).max() < 1e-6, (final, batch)
    assert domains[0] != domains[1] and str(os.environ['ROS_DOMAIN_ID']) not in map(str, domains)


def test_the_same_domain_id_twice_is_refused_and_a_foreign_node_stops_the_mission(tmp_path):
    """--domain-id N given to two missions: the second is refused at once with a one-line error (exit 1),
    the first runs on.  A node named like the mission's that joins N during the run (here: a ``sim_node``
    in this test process) stops the mission with an error instead of mixing silently."""
    import rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    with claim_domain_id() as free:
        n = free.domain_id
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=n, signal_handler_options=SignalHandlerOptions.NO)
    first = None
    try:
        watcher = Node('watcher', context=context)
        first = _start(tmp_path / 'first', '--domain-id', str(n), duration=30.0, rtf=2.0)
        t0 = time.monotonic()              # the first mission's nodes are up (past its start-up check)
        while 'sim_node' not in watcher.get_node_names() and time.monotonic() - t0 < 60:
            time.sleep(0.1)
        second = subprocess.run([*MISSION, '--out', str(tmp_path / 'second'), '--domain-id', str(n),
                                 '--no-progress'], capture_output=True, text=True, timeout=60)
        assert second.returncode == 1, second.stderr
        lines = second.stderr.strip().splitlines()
        assert len(lines) == 1 and f'--domain-id {n}' in lines[0] and 'in use by auv-mission' in lines[0], lines
        assert first.poll() is None                              # the first one was not disturbed
        intruder = Node('sim_node', context=context)
        code, out, err = _finish(first)
        intruder.destroy_node()
        watcher.destroy_node()
    finally:
        if first is not None and first.poll() is None:
            first.kill()
        context.try_shutdown()
    assert code == 1, err
    assert f'another sim_node joined ROS domain {n}' in err.strip().splitlines()[-1], err[-1500:]
    assert f'auv-mission: ROS domain {n} (--domain-id' in err
