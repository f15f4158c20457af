"""Issue 22, items 4, 6, 9 and 12: signals of every kind to every long-running process.

The one guard: ``auv_msgs_py.cli_support.STOP_SIGNALS`` (Ctrl-C, SIGTERM, SIGHUP) are "stop, keep what ran"
for the mission, its nodes, a campaign and ``auv-bag play`` alike (``StopSignals``, the mission's
``mission_support.Interrupt``, ``nodes.run_node``); a node that is stopped (SIGSTOP) and never continued is named by
the runner, and the bag is labelled as the folder is.

* item 4: ``auv-campaign --workers 1000`` ran 1000 workers on 2 cores (nothing finished in 300 s) and ignored
  SIGTERM for 5 s: workers are bounded by the cores; SIGTERM or SIGHUP stop it within seconds, one line;
* item 6: SIGHUP (a closed terminal) killed ``auv-mission`` with 129, no summary, the bag ``running``;
* item 9: ``auv-bag play --rate 1e-9`` or ``--delay 1000`` ignored SIGTERM;
* item 12: a controller SIGSTOPped and never continued ended the run with "a node did not leave its log"
  while the bag said ``complete``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import pytest
import yaml
from fault_helpers import (
    BIN,
    PY,
    alive,
    child_pids,
    kill_tree,
    one_line,
    python_of,
    run,
    shm_clean,
    start,
    text,
    wait_for,
)

from auv_msgs_py.bag import bag_info

ENV = dict(os.environ, MPLBACKEND='Agg')


@pytest.fixture(autouse=True)
def _clean_shm():
    yield
    shm_clean()


def _campaign(tmp_path, samples=200):
    path = tmp_path / 'c.yaml'
    path.write_text(yaml.safe_dump({'campaign': {'name': 'sig', 'scenario': 'paper', 'duration': 20.0,
                                                 'samples': samples}}))
    return path


def test_campaign_workers_are_bounded_by_the_cores(tmp_path):
    r = run([f'{BIN}/auv-campaign', str(_campaign(tmp_path)), '--out', str(tmp_path / 'o'), '--workers', '1000'], 60)
    assert r.returncode == 2, r.stderr
    lines = one_line(r.stderr)
    assert len(lines) == 1 and '--workers 1000: more than the' in lines[0] and 'cores' in lines[0], r.stderr
    assert not (tmp_path / 'o').exists()


@pytest.mark.parametrize('when', ['starting', 'running'])   # (SIGINT, SIGHUP: the same handler, test_cli_support.py)
def test_a_campaign_stops_within_seconds_of_sigterm(tmp_path, when):
    """SIGTERM while the local cluster starts (it was cut in half: a traceback at exit) or while runs come
    back: exit 130 within seconds, one line, the finished runs kept."""
    path, out = _campaign(tmp_path), tmp_path / 'out'
    cmd = [f'{BIN}/auv-campaign', str(path), '--out', str(out), '--workers', '2', '--no-figures', '--no-progress']
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                         start_new_session=True)
    try:
        journal = out / 'runs.jsonl'
        if when == 'starting':           # the folder is claimed just before the cluster starts
            assert wait_for(lambda: (out / 'campaign.json').exists(), 90), 'the campaign never started'
            time.sleep(0.3)
        else:
            assert wait_for(lambda: journal.exists() and journal.read_bytes().count(b'\n') >= 3, 90), 'no run'
        t0 = time.monotonic()
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=30)
        stopped = time.monotonic() - t0
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err
    assert stopped < 15, f'{stopped:.1f} s to stop'
    assert 'Traceback' not in err and 'ERROR' not in err, err[-3000:]
    lines = one_line(err)
    assert len(lines) == 1 and 'interrupted' in lines[0], err
    time.sleep(1.0)
    assert [c for c in child_pids(p.pid) if alive(c)] == []
    done = [json.loads(x)['run'] for x in (out / 'runs.jsonl').read_text().splitlines() if x.strip()] \
        if (out / 'runs.jsonl').exists() else []
    assert len(done) == len(set(done)) and len(done) < 200
    if when == 'running':
        assert (out / 'runs.parquet').exists() and len(done) >= 3


def _wait_for_run(log, proc, what='mission: 10%', timeout=90):
    assert wait_for(lambda: what in text(log) or proc.poll() is not None, timeout), text(log)
    assert proc.poll() is None, text(log)


@pytest.mark.parametrize('processes', [False, True], ids=['in-process', 'processes'])
def test_sighup_of_the_mission_is_taken_as_sigterm(tmp_path, processes):
    """SIGHUP to the runner's whole process group, as a closed terminal sends it: the mission and (with
    ``--processes``) its nodes stop cleanly; exit 130, the summary says interrupted, so does the bag."""
    out, log = tmp_path / 'run', tmp_path / 'mission.log'
    cmd = [PY, '-m', 'auv_bringup.mission', '--scenario', 'calm', '--duration', '30', '--real-time-factor', '2',
           '--no-figures', '--out', str(out)] + (['--processes'] if processes else [])
    handle = open(log, 'w')
    proc = subprocess.Popen(cmd, stdout=handle, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=ENV,
                            start_new_session=True)
    handle.close()
    try:
        _wait_for_run(log, proc)
        os.killpg(proc.pid, signal.SIGHUP)
        assert proc.wait(timeout=60) == 130, text(log)
    finally:
        kill_tree(proc)
    assert 'Traceback' not in text(log)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['interrupted'] is True and not (out / 'INCOMPLETE').exists()
    info = bag_info(out / 'bag')
    assert info.custom_data['run_status'] == 'interrupted' and info.complete, info.note
    # the runner got it first (the sim's own "stopped by SIGHUP" on sim/end comes later and names no one else)
    assert (summary['interrupted_by']['node'], summary['interrupted_by']['signal']) == ('auv-mission', 'SIGHUP')
    if processes:
        for name in ('sim_node', 'controller_node'):
            assert 'Traceback' not in text(out / 'logs' / f'{name}.log')


@pytest.mark.parametrize('flags', [['--rate', '1e-9'], ['--delay', '1000']])
def test_bag_play_stops_at_once_on_sigterm(tmp_path, flags):
    from test_bag_io import WRENCH, wrench

    from auv_msgs_py.bag_write import BagRecorder
    with BagRecorder(tmp_path / 'b') as rec:
        rec.add_topic(*WRENCH)
        for i in range(3):
            t = 1_000_000_000 * (i + 1)
            rec.write(WRENCH[0], wrench(t, [i, 0, 0, 0, 0, 0]), t)
    log = tmp_path / 'play.log'
    proc = start([PY, '-m', 'auv_bringup.bag_cli', 'play', str(tmp_path / 'b'), *flags], log, 60)
    try:
        player = python_of(proc)
        assert wait_for(lambda: 'rclpy' in text(f'/proc/{player}/maps'), 30)    # past the imports
        time.sleep(2.0)
        t0 = time.monotonic()
        os.kill(player, signal.SIGTERM)
        code = proc.wait(timeout=30)
        stopped = time.monotonic() - t0
    finally:
        kill_tree(proc)
    assert code == 130 and stopped < 5, (code, stopped, text(log))
    assert 'Traceback' not in text(log)


def test_a_controller_stopped_and_never_continued_is_named_and_the_bag_says_failed(tmp_path):
    """SIGSTOP of the controller, never SIGCONT: the sim times every step out (lockstep) to the end; the
    runner then names the stopped node (exit 1, one line) and the bag is labelled failed, as the folder is."""
    scen = tmp_path / 's.yaml'
    doc = yaml.safe_load(open(os.path.join(os.path.dirname(__file__), '..', '..', 'src', 'auv_bringup', 'config',
                                           'scenarios', 'calm.yaml')))
    doc['scenario'].update(duration=6.0, control_dt=0.5, plant_dt=0.01)
    scen.write_text(yaml.safe_dump(doc))
    out, log = tmp_path / 'run', tmp_path / 'mission.log'
    proc = start([PY, '-m', 'auv_bringup.mission', '--processes', '--scenario', str(scen), '--no-figures',
                  '--real-time-factor', '2', '--out', str(out)], log, 150)
    controller = None
    try:
        runner = python_of(proc)
        assert wait_for(lambda: any('auv_controller' in text(f'/proc/{c}/cmdline') for c in child_pids(runner)), 60)
        controller = next(c for c in child_pids(runner) if 'auv_controller' in text(f'/proc/{c}/cmdline'))
        _wait_for_run(log, proc, 'mission: 20%', 90)
        os.kill(controller, signal.SIGSTOP)
        assert proc.wait(timeout=120) == 1, text(log)
    finally:
        if controller is not None and alive(controller):
            os.kill(controller, signal.SIGKILL)
        kill_tree(proc)
    lines = [ln for ln in text(log).splitlines() if ln.startswith('auv-mission:') and 'ROS domain' not in ln]
    assert len(lines) == 1 and 'controller_node' in lines[0] and 'stopped (SIGSTOP)' in lines[0], text(log)
    assert 'did not leave its log' not in text(log) and 'Traceback' not in text(log)
    assert (out / 'INCOMPLETE').is_file() and not (out / 'summary.json').exists()
    info = bag_info(out / 'bag')
    assert not info.complete and info.custom_data['run_status'].startswith('failed'), info.custom_data
    assert 'controller_node' in info.custom_data['run_status']
