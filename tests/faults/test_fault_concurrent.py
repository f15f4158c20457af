"""Issue 22, item 1: concurrent writers to one output folder.

Two ``auv-campaign ... --out D`` at once both ran all 400 runs and both failed with unrelated errors, leaving an
unreadable ``runs.parquet`` and a journal with every row twice.  The one guard: the output folder's lock
(``auv_msgs_py.atomic.OutputLock``, ``flock`` on the folder), held by ``auv-campaign`` and a ROS
``auv-mission`` for their whole run and by ``auv-mission --batch``, ``auv-simulate`` and ``auv-plan`` while they
write (they wait up to ``WRITE_WAIT_S`` for it).  The second writer is refused in one line naming the first.
"""

from __future__ import annotations

import json
import os
import subprocess
import time

import yaml
from fault_helpers import BIN, one_line, run, wait_for

ENV = dict(os.environ, MPLBACKEND='Agg')


def test_a_second_campaign_into_the_same_folder_is_refused_and_the_first_completes(tmp_path):
    path = tmp_path / 'c.yaml'
    path.write_text(yaml.safe_dump({'campaign': {'name': 'twice', 'scenario': 'paper', 'duration': 10.0,
                                                 'samples': 16}}))
    out = tmp_path / 'out'
    cmd = [f'{BIN}/auv-campaign', str(path), '--out', str(out), '--workers', '1', '--no-figures', '--no-progress']
    first = subprocess.Popen(['timeout', '-k', '5', '240', *cmd], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, env=ENV)
    try:
        assert wait_for(lambda: (out / 'campaign.json').exists(), 60), 'the first campaign never started'
        t0 = time.monotonic()
        second = run(cmd, 60, env=ENV)
        assert second.returncode == 2, second.stderr
        assert time.monotonic() - t0 < 30, 'the second campaign was not refused at once'
        lines = one_line(second.stderr)
        assert len(lines) == 1 and 'is writing into this folder' in lines[0], second.stderr
        assert 'auv-campaign (process ' in lines[0], lines[0]
        assert first.poll() is None or first.returncode == 0
        _, err = first.communicate(timeout=240)
        assert first.returncode == 0, err
    finally:
        if first.poll() is None:
            first.kill()
    from auv_bringup.campaign_store import read_table
    runs = [r['run'] for r in read_table(out).to_pylist()]
    assert sorted(runs) == list(range(16))                                 # every run once
    journal = [json.loads(x) for x in (out / 'runs.jsonl').read_text().splitlines() if x.strip()]
    assert len(journal) == 16 and json.loads((out / 'summary.json').read_text())['done'] == 16


def test_the_one_file_writers_wait_for_the_folder_lock_then_refuse_in_one_line(tmp_path):
    from auv_msgs_py.atomic import WRITE_WAIT_S, OutputLock
    tau = tmp_path / 'tau.csv'
    tau.write_text('t,X,Y,Z,K,M,N\n0,1,0,0,0,0,0\n')
    folder = tmp_path / 'shared'
    folder.mkdir()
    cmds = {'auv-simulate': [f'{BIN}/auv-simulate', '--tau', str(tau), '--duration', '1',
                             '--out', str(folder / 's.csv')],
            'auv-plan': [f'{BIN}/auv-plan', '--goal-xyz', '5', '0', '0', '--goal-rpy-deg', '0', '0', '0',
                         '--out', str(folder / 'p.npz')],
            'auv-mission': [f'{BIN}/auv-mission', '--batch', '--scenario', 'calm', '--duration', '2',
                            '--no-figures', '--out', str(folder)]}
    # (all three at once: the waits overlap)
    with OutputLock(folder, 'test'):                  # another writer holds the folder throughout: refused
        procs = {k: subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
                 for k, c in cmds.items()}
        results = {k: (p.communicate(timeout=WRITE_WAIT_S + 90), p.returncode) for k, p in procs.items()}
    for name, ((_, err), code) in results.items():
        assert code == 2, (name, err)
        lines = one_line(err)
        assert len(lines) == 1 and 'is writing into this folder' in lines[0], (name, err)
    assert sorted(os.listdir(folder)) == []                                # nothing of theirs written
    # held for a moment only (another one-file writer): they wait for it, then write
    lock = OutputLock(folder, 'test').acquire()
    procs = {k: subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
             for k, c in cmds.items()}
    time.sleep(2.0)
    lock.release()
    for name, p in procs.items():
        _, err = p.communicate(timeout=WRITE_WAIT_S + 90)
        assert p.returncode == 0, (name, err)
    assert {'s.csv', 'p.npz', 'summary.json'} <= set(os.listdir(folder))


def test_a_ros_mission_holds_its_folder_for_the_whole_run(tmp_path):
    from auv_bringup.mission_outputs import RUN_ENTRIES, open_run_folder
    from auv_msgs_py.atomic import OutputBusyError, OutputLock
    out = tmp_path / 'm'
    folder = open_run_folder(out, overwrite=False)
    try:
        r = run([f'{BIN}/auv-mission', '--scenario', 'calm', '--duration', '1', '--no-progress', '--overwrite',
                 '--out', str(out)], 60)
        assert r.returncode == 2 and 'is writing into this folder' in r.stderr, r.stderr
        try:
            OutputLock(out).acquire()
            raise AssertionError('the lock was not held')
        except OutputBusyError:
            pass
    finally:
        folder.complete()
    assert not set(os.listdir(out)) & set(RUN_ENTRIES)
    OutputLock(out).acquire().release()                  # released with the run
