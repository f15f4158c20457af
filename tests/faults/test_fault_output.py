"""Issue 11, items 6 and 8: nothing lost or mislabelled on disk.

* Item 6: a second mission into the same ``--out`` used to crash on "bag already exists" after
  overwriting ``params/*.yaml`` (and, with ``--processes``, the first run's logs).  Now it is refused
  before anything is touched, or with ``--overwrite`` the new run replaces the old one whole when it
  completes (the old one is put back if the new one fails).  ``make mission`` passes ``--overwrite``.
* Item 8: a full disk (``RLIMIT_FSIZE`` in the child: writes beyond the limit fail with EFBIG, which
  needs no privileges; a real 1 MB tmpfs where it can be mounted; an injected ``OSError(ENOSPC)``)
  or a read-only folder: one line, the documented exit status, the previous files untouched and no
  partial file under a final name.
"""

from __future__ import annotations

import errno
import json
import os
import resource
import signal
import subprocess
import sys

import numpy as np
import pytest
import yaml
from fault_helpers import BIN, PY, one_line, run

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
QUICK = ['--scenario', 'calm', '--duration', '2', '--no-progress', '--no-figures']


def _snapshot(folder):
    """Every file under ``folder`` with its bytes (what must stay untouched)."""
    out = {}
    for root, _dirs, files in os.walk(folder):
        for f in files:
            p = os.path.join(root, f)
            with open(p, 'rb') as fh:
                out[os.path.relpath(p, folder)] = fh.read()
    return out


def _hidden(folder):
    return sorted(p for p in os.listdir(folder) if p.startswith('.'))


def test_a_second_mission_into_a_run_folder_is_refused_before_anything_is_touched(tmp_path, capsys):
    from auv_bringup.mission import main_ros
    out = tmp_path / 'm'
    assert main_ros([*QUICK, '--seed', '1', '--out', str(out)]) == 0
    before = _snapshot(out)
    for mode in ([], ['--processes']):                  # the second run: exit 2 before anything is touched
        capsys.readouterr()
        assert main_ros([*QUICK, *mode, '--seed', '2', '--out', str(out)]) == 2
        lines = one_line(capsys.readouterr().err)
        assert len(lines) == 1 and 'already holds a run' in lines[0] and '--overwrite' in lines[0], lines
        assert _snapshot(out) == before


def test_overwrite_replaces_the_run_whole_and_a_failed_overwrite_puts_the_old_one_back(tmp_path, monkeypatch, capsys):
    from auv_bringup.mission import main_ros
    from auv_msgs_py.bag import bag_info
    out = tmp_path / 'm'
    assert main_ros([*QUICK, '--seed', '1', '--out', str(out)]) == 0
    assert main_ros([*QUICK, '--seed', '2', '--out', str(out), '--overwrite']) == 0
    capsys.readouterr()
    summary = json.loads((out / 'summary.json').read_text())
    sim_params = yaml.safe_load((out / 'params' / 'sim_node.yaml').read_text())['sim_node']['ros__parameters']
    bag = bag_info(out / 'bag')
    assert summary['seed'] == 2 and sim_params['seed'] == 2 and bag.complete      # one run, not a mix
    assert 'seed: 2' in bag.custom_data['params/sim_node']
    assert not (out / 'INCOMPLETE').exists() and _hidden(out) == []
    good = _snapshot(out)
    # an overwrite that fails (no plan): the previous run is back, the failed one kept aside and named
    import auv_planner.node as planner_node
    from auv_planner.planner import PlanningError

    def failing(*args, **kwargs):
        raise PlanningError('injected: no start converged')
    monkeypatch.setattr(planner_node, 'plan', failing)
    assert main_ros([*QUICK, '--seed', '3', '--out', str(out), '--overwrite']) == 3
    err = one_line(capsys.readouterr().err)
    assert len(err) == 1 and 'previous run is back' in err[0], err
    now = {k: v for k, v in _snapshot(out).items() if not k.startswith('.failed-run')}
    assert now == good
    failed = [p for p in _hidden(out) if p.startswith('.failed-run-')]
    assert len(failed) == 1 and (out / failed[0] / 'params' / 'sim_node.yaml').is_file()
    assert 'seed: 3' in (out / failed[0] / 'params' / 'sim_node.yaml').read_text()


def test_make_mission_passes_overwrite_so_it_works_twice():
    r = subprocess.run(['make', '-n', '-C', REPO, 'mission'], capture_output=True, text=True, timeout=60)
    line = [ln for ln in r.stdout.splitlines() if 'auv-mission' in ln]
    assert line and '--overwrite' in line[-1], r.stdout


def _limited(max_bytes: int):
    """preexec_fn: files of the child cannot grow beyond ``max_bytes`` (a write past it fails: EFBIG)."""
    def apply():
        resource.setrlimit(resource.RLIMIT_FSIZE, (max_bytes, max_bytes))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)          # kept across exec: EFBIG instead of a kill
    return apply


def _run_limited(cmd, max_bytes, timeout=180):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=dict(os.environ),
                          preexec_fn=_limited(max_bytes))


def _tau(tmp_path):
    tau = tmp_path / 'tau.csv'
    tau.write_text('t,X,Y,Z,K,M,N\n0,3,0,0,0,0,0\n')
    return tau


def test_simulate_on_a_full_disk_keeps_the_previous_file(tmp_path):
    tau = _tau(tmp_path)
    out = tmp_path / 'states.csv'
    r = run([f'{BIN}/auv-simulate', '--tau', str(tau), '--duration', '5', '--out', str(out)], 60)
    assert r.returncode == 0, r.stderr
    before = out.read_bytes()
    assert len(before) > 64 * 1024
    r = _run_limited([f'{BIN}/auv-simulate', '--tau', str(tau), '--duration', '6', '--out', str(out)],
                     max_bytes=32 * 1024)
    assert r.returncode == 2, r.stderr
    lines = one_line(r.stderr)
    assert len(lines) == 1 and 'cannot write' in lines[0] and 'Traceback' not in r.stderr, r.stderr
    assert out.read_bytes() == before and _hidden(tmp_path) == []


def test_simulate_on_a_real_full_filesystem(tmp_path):
    """A 1 MB tmpfs (root only; skipped where it cannot be mounted): ENOSPC itself."""
    mnt = tmp_path / 'small'
    mnt.mkdir()
    if subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=1m', 'tmpfs', str(mnt)], capture_output=True).returncode:
        pytest.skip('cannot mount a tmpfs here (not root, or no CAP_SYS_ADMIN)')
    try:
        tau = _tau(tmp_path)
        out = mnt / 'states.csv'
        out.write_text('a previous run\n')
        r = run([f'{BIN}/auv-simulate', '--tau', str(tau), '--duration', '60', '--out', str(out)], 60)
        assert r.returncode == 2 and 'No space left on device' in r.stderr and len(one_line(r.stderr)) == 1, r.stderr
        assert out.read_text() == 'a previous run\n' and sorted(os.listdir(mnt)) == ['states.csv']
    finally:
        subprocess.run(['umount', str(mnt)], capture_output=True)


def test_batch_output_on_a_full_disk_writes_nothing_of_the_run(tmp_path):
    from auv_bringup.cli import main
    out = tmp_path / 'b'
    assert main(['--batch', '--scenario', 'calm', '--duration', '3', '--seed', '1', '--no-figures',
                 '--out', str(out)]) == 0
    before = _snapshot(out)
    assert set(before) == {'summary.json', 'series.npz'}
    r = _run_limited([f'{BIN}/auv-mission', '--batch', '--scenario', 'calm', '--duration', '3', '--seed', '2',
                      '--no-figures', '--out', str(out)], max_bytes=4 * 1024)
    assert r.returncode == 1, r.stderr
    lines = one_line(r.stderr)
    assert len(lines) == 1 and 'cannot write' in lines[0] and 'Traceback' not in r.stderr, r.stderr
    assert _snapshot(out) == before and _hidden(out) == []      # the previous run, whole; no temporary file


def test_batch_output_with_an_injected_enospc_or_erofs(tmp_path, monkeypatch, capsys):
    from auv_bringup.cli import main
    for code in (errno.ENOSPC, errno.EROFS):
        def broken(path, *a, code=code, **k):
            raise OSError(code, os.strerror(code), str(path))
        monkeypatch.setattr(np, 'savez_compressed', broken)
        out = tmp_path / f'e{code}'
        assert main(['--batch', '--scenario', 'calm', '--duration', '2', '--no-figures', '--out', str(out)]) == 1
        lines = one_line(capsys.readouterr().err)
        assert len(lines) == 1 and os.strerror(code) in lines[0] and 'series.npz' in lines[0], lines
        assert not out.exists() or os.listdir(out) == []


def test_ros_mission_on_a_full_disk_is_one_line_and_labelled_incomplete(tmp_path):
    out = tmp_path / 'm'
    r = _run_limited([PY, '-m', 'auv_bringup.mission', '--scenario', 'calm', '--duration', '30', '--no-progress',
                      '--out', str(out)], max_bytes=256 * 1024)
    assert r.returncode == 1, r.stderr
    lines = [ln for ln in one_line(r.stderr) if not ln.startswith('[')]       # node log lines have [LEVEL]
    assert len(lines) == 1 and 'File too large' in lines[0], r.stderr
    assert 'Traceback' not in r.stderr
    assert not (out / 'summary.json').exists() and (out / 'INCOMPLETE').is_file()


def test_recover_on_a_full_disk_leaves_no_half_bag(tmp_path):
    from test_bag_io import _abandon
    dead, _ = _abandon(tmp_path / 'k', 'mcap', 3000, 7)
    dst = tmp_path / 'fixed'
    r = _run_limited([PY, '-m', 'auv_bringup.bag_cli', 'recover', str(dead), '--out', str(dst)], max_bytes=16 * 1024)
    assert r.returncode == 2, r.stderr
    assert len(one_line(r.stderr)) == 1 and 'Traceback' not in r.stderr, r.stderr
    assert not dst.exists() and [p for p in os.listdir(tmp_path) if p.startswith('.')] == []


if __name__ == '__main__':
    sys.exit(pytest.main([__file__]))
