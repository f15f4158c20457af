"""Issue 11, items 4, 5, 7 and the process faults of the suite: kill -9, SIGSTOP/SIGCONT, SIGTERM.

Real ``auv-mission --processes`` runs (three node processes over DDS, the recorder in the runner):

* a paced run with a bag: the sim is SIGSTOPped for 4 s (every waiting party says what it waits for,
  the runner on stderr, the controller in its log), then the controller (the sim times the steps out,
  with the count on /diagnostics), then the mission gets SIGTERM: exit 130, the summary says
  interrupted, the bag covers the run from its first step (item 7: the sim waits for the recorder) and
  the controller replays on it bit for bit;
* kill -9 of the runner: its three nodes stop by themselves (item 4) and write their logs; the folder
  stays labelled INCOMPLETE and the bag readable up to its last flush;
* kill -9 of one node: the runner ends with exit 1 and one line naming the node and its log, stops the
  others, and the bag says the run failed.

(kill -9 of each node run on its own, as a launch file does: ``test_fault_nodes.py``.)
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import numpy as np
import pytest
from fault_helpers import (
    PY,
    alive,
    child_pids,
    kill_tree,
    python_of,
    shm_clean,
    start,
    text,
    wait_for,
    wait_gone,
)

from auv_msgs_py.bag import bag_info, read_bag

MISSION = [PY, '-m', 'auv_bringup.mission', '--processes', '--scenario', 'paper', '--no-figures']


def _progress(log, percent):
    return lambda: f'mission: {percent}%' in text(log)


def _nodes_of(runner_pid):
    kids = child_pids(runner_pid)
    return {name: pid for pid in kids for name in ('planner_node', 'controller_node', 'sim_node')
            if f'auv_{name.split("_")[0]}' in text(f'/proc/{pid}/cmdline').replace('\0', ' ')}


_STARTED: list[int] = []      # node pids seen by a test: killed at its end whatever happened (no orphans)


def _wait_nodes(runner_pid, timeout=60):
    assert wait_for(lambda: len(_nodes_of(runner_pid)) == 3, timeout), 'the three node processes never started'
    nodes = _nodes_of(runner_pid)
    _STARTED.extend(nodes.values())
    return nodes


@pytest.fixture(autouse=True)
def _clean_up():
    yield
    for pid in _STARTED:
        if alive(pid):
            os.kill(pid, signal.SIGKILL)
    _STARTED.clear()
    shm_clean()


def test_sigstop_of_sim_and_controller_then_sigterm_keeps_a_whole_labelled_run(tmp_path):
    out, log = tmp_path / 'run', tmp_path / 'mission.log'
    proc = start([*MISSION, '--duration', '14', '--real-time-factor', '2', '--out', str(out)], log, 150)
    try:
        runner = python_of(proc)
        nodes = _wait_nodes(runner)
        assert wait_for(_progress(log, 10), 60), text(log)
        os.kill(nodes['sim_node'], signal.SIGSTOP)
        time.sleep(4.0)
        os.kill(nodes['sim_node'], signal.SIGCONT)
        assert wait_for(_progress(log, 40), 60), text(log)
        os.kill(nodes['controller_node'], signal.SIGSTOP)
        # lockstep_timeout is 1 s: the sim steps on with the held command.  4 s: a 2.5 s stop once logged no
        # timeout on a loaded machine (the sim discounts time it was itself descheduled for)
        time.sleep(4.0)
        os.kill(nodes['controller_node'], signal.SIGCONT)
        assert wait_for(_progress(log, 60), 60), text(log)
        os.kill(runner, signal.SIGTERM)
        assert proc.wait(timeout=60) == 130, text(log)
    finally:
        kill_tree(proc)
    err = text(log)
    assert 'Traceback' not in err
    # every waiting party said what it waited for (at most every few seconds)
    stalls = [ln for ln in err.splitlines() if ln.startswith('mission: waiting') and 'sim time has stood' in ln]
    assert 1 <= len(stalls) <= 2 and 'sim_node' in stalls[0], err          # 4 s stopped: every 3 s at most
    ctl_log = text(out / 'logs' / 'controller_node.log')
    assert 'waiting for odom' in ctl_log, ctl_log
    sim_log = text(out / 'logs' / 'sim_node.log')
    assert 'started: paused' in sim_log and 'released at' in sim_log and 'no wrench for' in sim_log, sim_log
    # the sim's own stop is not its controller's delay: the first timeout is the controller's SIGSTOP (40 %)
    first_timeout = float(sim_log.split('no wrench for t = ')[1].split(' s')[0])
    assert first_timeout > 0.35 * 14, sim_log
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['interrupted'] is True and summary['ros']['lockstep_timeouts'] >= 1
    assert not (out / 'INCOMPLETE').exists()
    # the lockstep timeouts are on /diagnostics, with the timeout itself
    reported = []
    for _, _, msg in read_bag(out / 'bag', ['/diagnostics']):
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            if 'simulator' in st.name:
                reported.append((int(values['lockstep_timeouts']), float(values['lockstep_timeout_s'])))
    assert max(reported)[0] >= 1 and reported[-1][1] == 1.0, reported
    # item 7: the bag covers the run from its first step, says how it ended, and replays bit for bit
    info = bag_info(out / 'bag')
    assert info.complete, info.note
    assert info.custom_data['run_status'] == 'interrupted'
    first = next(iter(read_bag(out / 'bag', ['/odom'])))[2]
    assert first.header.stamp.sec == 1 and first.header.stamp.nanosec == 0
    cov = summary['ros']['bag_coverage']
    assert cov['complete'] and cov['start_s'] <= 1.0 + 1e-9
    # (no bit-for-bit replay here: the starved controller lost odometry from its keep-last-10 queue while
    # the sim resent and timed steps out, so the live core took steps the replay does not; the next test has it)


def test_kill_9_of_the_runner_stops_its_nodes_which_write_their_logs(tmp_path):
    out, log = tmp_path / 'run', tmp_path / 'mission.log'
    proc = start([*MISSION, '--duration', '30', '--real-time-factor', '2', '--out', str(out)], log, 150)
    try:
        runner = python_of(proc)
        nodes = _wait_nodes(runner)
        assert wait_for(_progress(log, 10), 60), text(log)
        os.kill(runner, signal.SIGKILL)
        left = wait_gone(nodes.values(), 10.0)
        assert not left, f'nodes still running after the runner was killed: {left}'
    finally:
        kill_tree(proc)
    assert (out / 'INCOMPLETE').is_file() and not (out / 'summary.json').exists()
    for name in ('sim_log.npz', 'controller_log.npz'):             # the nodes stopped cleanly: data kept
        data = np.load(out / name)
        assert len(data['t'] if 't' in data else data['t_ns']) > 10, name
    for name in ('sim_node', 'controller_node'):
        assert 'is gone: stopping' in text(out / 'logs' / f'{name}.log')
    info = bag_info(out / 'bag', recover=True)
    assert not info.complete and info.topics['/odom'].count > 10
    assert 'did not finish' in info.note


def test_kill_9_of_a_node_ends_the_run_with_one_line_and_stops_the_others(tmp_path):
    out, log = tmp_path / 'run', tmp_path / 'mission.log'
    proc = start([*MISSION, '--duration', '30', '--real-time-factor', '2', '--out', str(out)], log, 150)
    try:
        runner = python_of(proc)
        nodes = _wait_nodes(runner)
        assert wait_for(_progress(log, 10), 60), text(log)             # the loop runs (3 s of sim time)
        os.kill(nodes['controller_node'], signal.SIGKILL)
        assert proc.wait(timeout=60) == 1, text(log)
        assert not wait_gone([runner, nodes['sim_node'], nodes['planner_node']], 10.0)
    finally:
        kill_tree(proc)
    lines = [ln for ln in text(log).splitlines()                     # (the domain line is progress, not an error)
             if ln.startswith('auv-mission:') and not ln.startswith('auv-mission: ROS domain')]
    assert len(lines) == 1 and 'controller_node exited with status -9' in lines[0], text(log)
    assert 'controller_node.log' in lines[0] and 'Traceback' not in text(log)
    assert (out / 'INCOMPLETE').is_file() and not (out / 'summary.json').exists()
    info = bag_info(out / 'bag')                                    # closed, but labelled: the run failed
    assert not info.complete and 'failed' in info.note, info.note
    # item 7: a paced --processes bag holds the run from its first step; the controller replays on it bit for bit
    first = next(iter(read_bag(out / 'bag', ['/odom'])))[2]
    assert (first.header.stamp.sec, first.header.stamp.nanosec) == (1, 0)
    from auv_bringup.bag_cli import replay_controller
    rep = replay_controller(out / 'bag')
    assert rep['steps'] > 10 and rep['bit_identical_tau'] and rep['bit_identical_d_hat'], rep


@pytest.mark.parametrize('victim,sig', [('sim_node', signal.SIGTERM), ('controller_node', signal.SIGINT),
                                        ('planner_node', signal.SIGTERM)])
def test_a_node_stopped_by_a_signal_is_an_interrupted_run_naming_it(victim, sig, tmp_path):
    # issue 21, item 7: it was labelled complete (interrupted: false, a "final" error of 18.6 m, exit 0)
    out, log = tmp_path / 'run', tmp_path / 'mission.log'
    proc = start([PY, '-m', 'auv_bringup.mission', '--processes', '--scenario', 'calm', '--no-figures',
                  '--duration', '60', '--out', str(out)], log, 200)
    try:
        runner = python_of(proc)
        nodes = _wait_nodes(runner)
        assert wait_for(_progress(log, 10), 120), text(log)
        os.kill(nodes[victim], sig)
        assert proc.wait(timeout=90) == 130, text(log)
    finally:
        kill_tree(proc)
    name = signal.Signals(sig).name
    err = text(log)
    assert 'Traceback' not in err and f'interrupted by {victim} ({name})' in err, err
    summary = json.loads((out / 'summary.json').read_text())
    by = summary['interrupted_by']
    assert summary['interrupted'] is True and summary['diverged'] is False
    assert (by['node'], by['signal'], by['duration_s']) == (victim, name, 60.0), by
    assert 5.0 < by['sim_time_s'] < 60.0 and summary['ros']['sim_time_s'] == by['sim_time_s'], by
    assert summary['duration'] < 60.0                             # the metrics of the part that ran
    info = bag_info(out / 'bag')
    assert info.custom_data['run_status'] == 'interrupted'
    assert info.custom_data['interrupted_by'] == f'{victim} ({name})'
    assert not (out / 'INCOMPLETE').exists()                      # a whole folder, of a run labelled cut short


if __name__ == '__main__':
    raise SystemExit(subprocess.call([PY, '-m', 'pytest', __file__]))
