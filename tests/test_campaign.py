"""Campaigns (issue 14): the schema, the rows, a row = ``auv-mission --batch``, failures as rows,
the Parquet table, resume after a real SIGKILL, and a real Dask scheduler and worker as processes.

The runs are short (a few seconds of simulated time) so that the whole file stays within ~30 s.
"""

from __future__ import annotations

import json
import math
import os
import shlex
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from auv_bringup import cli as mission_cli
from auv_bringup.campaign import CampaignError, campaign_from_dict, load_campaign
from auv_bringup.campaign_results import run_row
from auv_bringup.campaign_store import ResultStore, read_table
from auv_bringup.metrics import SUMMARY_KEYS
from auv_bringup.scenario_fields import ScenarioError

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
_ENV = dict(os.environ, MPLBACKEND='Agg')


def write_campaign(folder: Path, body: dict, name: str = 'c.yaml') -> Path:
    path = folder / name
    path.write_text(yaml.safe_dump({'campaign': body}, sort_keys=False))
    return path


SMALL = {'name': 'small', 'scenario': 'paper', 'duration': 3.0, 'samples': 2,
         'grid': {'variant': ['full', 'no-observer']},
         'sample': {'disturbance_scale': {'uniform': [0.5, 2.0]}}}


def _local(out, campaign, **kw):
    from auv_bringup.campaign_run import run_campaign
    kw.setdefault('processes', False)
    kw.setdefault('workers', 1)
    kw.setdefault('progress', False)
    kw.setdefault('figures', False)
    kw.setdefault('engine', 'scalar')
    return run_campaign(campaign, out, **kw)


# -- the schema ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize('change,needle', [
    ({'scenario': 'no-such-scenario'}, "scenario: unknown scenario 'no-such-scenario'"),
    ({'samples': 0}, 'samples must be an integer >= 1, got 0'),
    ({'grid': {'variant': ['full', 'fast']}}, "grid.variant[1]: unknown variant 'fast'"),
    ({'grid': {'seed': [1, -3]}}, 'grid.seed[1]: seed must be an integer >= 0, got -3'),
    ({'grid': {'seed': {'range': [0, 5, 0]}}}, 'range must be [start, stop] or [start, stop, step]'),
    ({'grid': {'wind': [1, 2]}}, "grid: unknown axis 'wind'"),
    ({'sample': {'disturbance_scale': {'uniform': [2.0, 0.5]}}}, 'uniform needs [lo, hi] numbers with lo <= hi'),
    ({'sample': {'disturbance_scale': {'gauss': [1, 2]}}}, 'a sampled axis is one of'),
    ({'sample': {'model_scale': {'uniform': [0.0, 1.2]}}}, 'model_scale must be a number > 0, got 0.0'),
    ({'sample': {'goal.xyz': {'uniform': [[0, 1], [0, 1]]}}}, 'uniform box must be three [lo, hi] pairs'),
    ({'grid': {'controller.K0': [5.0, -1.0]}}, 'grid.controller.K0: value -1.0: '),
    ({'grid': {'controller.los.lookahead': [0.0]}}, 'grid.controller.los.lookahead: value 0.0'),
    ({'grid': {'controller.no_such_gain': [1.0]}}, "unknown controller setting 'no_such_gain'"),
    ({'grid': {'controller.dt': [0.1]}}, "controller.dt is the scenario's control_dt"),
    ({'duration': -1}, 'duration must be a positive number of seconds, got -1'),
    ({'colour': 'red'}, "unknown campaign key 'colour'"),
    ({'grid': {'seed': [1, 2]}, 'sample': {}, 'samples': 3}, 'repeats every run 3 times'),
    ({'grid': {'disturbance_scale': [1.0]}, 'sample': {'disturbance_scale': {'uniform': [1, 2]}}},
     "axis 'disturbance_scale' is both in grid and in sample"),
])
def test_schema_errors_name_the_field_and_the_value(change, needle):
    body = dict(SMALL, **change)
    with pytest.raises(CampaignError) as e:
        campaign_from_dict(body, source='c.yaml')
    assert needle in str(e.value) and str(e.value).startswith('c.yaml')
    assert '\n' not in str(e.value)


@pytest.mark.parametrize('grid,needle', [
    ({'seed': {'range': [0, 10 ** 11]}}, 'grid.seed: range [0, 100000000000] has 100000000000 values, more than'),
    ({'disturbance_scale': {'linspace': [0.5, 2.0, 10 ** 11]}}, 'grid.disturbance_scale: linspace [0.5, 2.0, '
                                                                 '100000000000] has 100000000000 values'),
])
def test_a_huge_grid_axis_is_refused_before_it_is_made(grid, needle):
    with pytest.raises(CampaignError) as e:           # was a MemoryError (745 GiB for the linspace)
        campaign_from_dict(dict(SMALL, grid=grid, sample={}, samples=1), source='c.yaml')
    assert needle in str(e.value)


def test_a_long_seed_grid_is_validated_by_its_extremes(monkeypatch):
    """Every seed is checked as an integer >= 0, but the scenario and controller checks (ms each) run
    for the extremes only: 20,000 seeds cost what two cost."""
    import auv_controller.settings as settings
    calls = []
    real = settings.settings_from_config
    monkeypatch.setattr(settings, 'settings_from_config', lambda *a, **k: calls.append(1) or real(*a, **k))
    campaign_from_dict({'name': 's', 'scenario': 'paper', 'grid': {'seed': {'range': [0, 2]}}})
    two = len(calls)
    calls.clear()
    c = campaign_from_dict({'name': 's', 'scenario': 'paper', 'grid': {'seed': {'range': [0, 20000]}}})
    assert c.n_rows == 20000 and 0 < len(calls) == two
    with pytest.raises(CampaignError, match=r'grid.seed\[3\]: seed must be an integer >= 0, got -1'):
        campaign_from_dict({'name': 's', 'scenario': 'paper', 'grid': {'seed': [0, 1, 2, -1, 4]}})


def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    from auv_bringup.campaign_cli import main
    path = write_campaign(tmp_path, dict(SMALL, grid={'seed': [0, 'x']}))
    assert main([str(path), '--out', str(tmp_path / 'o')]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and "grid.seed[1]: seed must be an integer >= 0, got 'x'" in err
    (tmp_path / 'bad.yaml').write_text('campaign: [1, 2\n')
    assert main([str(tmp_path / 'bad.yaml'), '--out', str(tmp_path / 'o')]) == 2
    assert 'not valid YAML' in capsys.readouterr().err
    assert main([str(write_campaign(tmp_path, SMALL)), '--out', str(tmp_path / 'o'), '--scheduler', 'localhost']) == 2
    assert '--scheduler must be an address like tcp://HOST:PORT' in capsys.readouterr().err
    assert not (tmp_path / 'o').exists()


def test_cli_a_malformed_scheduler_or_an_out_under_a_file_is_one_line_and_exit_2(tmp_path, capsys):
    from auv_bringup.campaign_cli import main
    path = write_campaign(tmp_path, SMALL)
    for addr in ('tcp://nohost:abc', 'tcp://127.0.0.1', 'tcp://:8786', 'tcp://127.0.0.1:70000'):
        assert main([str(path), '--out', str(tmp_path / 'o'), '--scheduler', addr]) == 2, addr
        err = capsys.readouterr().err
        assert err.count('\n') == 1 and err.startswith('auv-campaign: error: --scheduler ') and repr(addr) in err
    assert not (tmp_path / 'o').exists()
    # the library path says the same for what distributed refuses (its bare ValueError)
    with pytest.raises(CampaignError, match='--scheduler tcp://nohost:abc: '):
        _local(tmp_path / 'lib', campaign_from_dict(SMALL), scheduler='tcp://nohost:abc')
    (tmp_path / 'afile').write_text('x')
    out = tmp_path / 'afile' / 'sub'
    assert main([str(path), '--out', str(out), '--no-progress', '--no-figures']) == 2
    err = capsys.readouterr().err
    assert err == f'auv-campaign: error: --out {out}: cannot create the folder (Not a directory)\n'


# -- rows ------------------------------------------------------------------------------------------------

ROBUST = {'name': 'r', 'scenario': 'paper', 'duration': 3.0, 'samples': 5, 'seed': 7,
          'grid': {'variant': ['full', 'no-observer'], 'controller.K0': [3.0, 5.0]},
          'sample': {'disturbance_scale': {'uniform': [0.5, 2.0]}, 'model_scale': {'uniform': [0.8, 1.2]},
                     'goal.xyz': {'uniform': [[-20, 20], [-20, 20], [0, 5]]}}}


def test_rows_are_deterministic_complete_and_computable_alone():
    a = campaign_from_dict(ROBUST)
    b = campaign_from_dict(json.loads(json.dumps(ROBUST)))
    rows = list(a.rows())
    assert len(rows) == a.n_rows == 5 * 2 * 2 and rows == list(b.rows()) and a.fingerprint == b.fingerprint
    assert [a.row(i) for i in (13, 2, 19)] == [rows[13], rows[2], rows[19]]
    for r in rows:
        # every input is on the row, the seed included
        assert set(r) == {'run', 'scenario', 'variant', 'seed', 'actuation', 'duration', 'disturbance_scale',
                          'model_scale', 'model_seed', 'goal_xyz', 'goal_rpy_deg', 'controller'}
        j = r['run'] // 4
        assert r['seed'] == j and 0.5 <= r['disturbance_scale'] <= 2.0 and 0.8 <= r['model_scale'] <= 1.2
        assert -20 <= r['goal_xyz'][0] <= 20 and 0 <= r['goal_xyz'][2] <= 5
        # a draw is shared by its grid: the variants and gains meet the same conditions
        assert r['disturbance_scale'] == rows[4 * j]['disturbance_scale'] and r['goal_xyz'] == rows[4 * j]['goal_xyz']
    assert [r['variant'] for r in rows[:4]] == ['full', 'full', 'no-observer', 'no-observer']
    assert [r['controller']['K0'] for r in rows[:4]] == [3.0, 5.0, 3.0, 5.0]
    assert len({r['disturbance_scale'] for r in rows}) == 5
    # another generator seed: other draws; one more axis: the others' draws unchanged
    other = campaign_from_dict(dict(ROBUST, seed=8))
    assert other.row(0)['disturbance_scale'] != rows[0]['disturbance_scale'] and other.fingerprint != a.fingerprint
    more = campaign_from_dict(dict(ROBUST, sample=dict(ROBUST['sample'], model_seed={'integers': [0, 100]})))
    assert [more.row(i)['goal_xyz'] for i in range(0, 20, 4)] == [rows[i]['goal_xyz'] for i in range(0, 20, 4)]
    # plans: one per distinct goal (and variant planner settings), here one per draw
    assert len({a.plan_key(r) for r in rows}) == 5


def test_a_row_applied_to_the_scenario():
    c = campaign_from_dict(ROBUST)
    r = c.row(3)
    sc = c.scenario_of(r)
    assert sc.seed == r['seed'] and sc.duration == 3.0 and sc.model_scale == r['model_scale']
    assert list(sc.goal.xyz) == r['goal_xyz'] and sc.controller['K0'] == r['controller']['K0']
    s = r['disturbance_scale']
    assert sc.disturbances['random']['amplitude'] == [8.0 * s, 8.0 * s, 8.0 * s, 0.0, 0.0, 0.0]
    assert sc.disturbances['constant']['value'][2] == 5.0 * s
    assert sc.disturbances['sinusoid']['amplitude'][0] == 6.0 * s
    assert sc.disturbances['sinusoid']['frequency_hz'] == 0.13      # amplitudes only
    # scenario_of is memoised up to the seed: every row's scenario is the one validated from scratch, with
    # mappings of its own; a bad seed is still refused
    rows = list(c.rows()) + [dict(c.row(0), seed=12345)]
    for row in rows:
        sc = c.scenario_of(row)
        assert sc == c._validated_scenario(row) and sc.seed == row['seed']
    sc.controller['K0'] = -1.0
    assert c.scenario_of(rows[-1]).controller['K0'] == rows[-1]['controller']['K0']
    with pytest.raises(ScenarioError, match='seed must be an integer >= 0, got -1'):
        c.scenario_of(dict(r, seed=-1))


# -- a row is auv-mission --batch ----------------------------------------------------------------------------

def _mission_json(cmd: str, capsys) -> dict:
    argv = shlex.split(cmd)
    assert argv[0] == 'auv-mission'
    capsys.readouterr()
    assert mission_cli.main(argv[1:]) == 0
    return json.loads(capsys.readouterr().out)


def test_each_row_equals_auv_mission_batch_bit_for_bit_and_the_table_has_every_metric(tmp_path, capsys):
    body = {'name': 'repro', 'scenario': 'paper', 'duration': 4.0, 'samples': 1,
            'grid': {'variant': ['full', 'paper-literal'], 'seed': [3]}, 'worst': 4}
    body2 = dict(ROBUST, samples=1, grid={'variant': ['no-observer'], 'controller.K0': [4.0]}, worst=1)
    cases = [(body, 'scalar', tmp_path / 'a'), (body2, 'scalar', tmp_path / 'b'), (body, 'vectorised', tmp_path / 'c'),
             (body2, 'vectorised', tmp_path / 'd')]
    for b, engine, out in cases:
        c = campaign_from_dict(b, source=str(tmp_path / 'c.yaml'))
        summary = _local(out, c, engine=engine, batch_size=4)
        table = read_table(out)
        recs = {r['run']: r for r in table.to_pylist()}
        assert len(summary['worst']) == c.n_rows and set(recs) == set(range(c.n_rows))
        for w in summary['worst']:
            rec = recs[w['run']]
            assert rec['status'] == 'ok' and rec['engine'] == engine
            if c.varies_only_by_seed(c.row(w['run'])):
                assert w['command'].startswith('auv-mission --batch --scenario paper --variant ')
            else:
                assert '--scenario ' + str(out / 'worst') in w['command']
            ref = _mission_json(w['command'], capsys)
            for key in SUMMARY_KEYS:
                if key in ('realtime_factor', 'scenario'):
                    continue
                if engine == 'scalar' or ref[key] is None:
                    assert ref[key] == rec[key], (w['run'], key)      # bit for bit: the same loop
                elif isinstance(ref[key], list):
                    assert ref[key] == pytest.approx(rec[key], rel=1e-9, abs=1e-12), (w['run'], key)
                elif key.endswith('_m'):
                    assert abs(ref[key] - rec[key]) <= 1e-9, (w['run'], key)    # the vectorised path's contract
                else:
                    assert ref[key] == pytest.approx(rec[key], rel=1e-9), (w['run'], key)
            assert ref['scenario'] == rec['scenario'] == 'paper'
    # the schema: inputs, status, every key of the batch summary and of the run's metrics
    cols = set(table.column_names)
    assert {'run', 'seed', 'variant', 'scenario', 'disturbance_scale', 'model_scale', 'goal_x',
            'controller.K0', 'status', 'reason'} <= cols
    assert set(SUMMARY_KEYS) <= cols
    from auv_bringup.batch import run_scenario
    m = run_scenario('paper', duration=1.0).metrics
    assert set(m) - {'variant', 'seed'} <= cols
    import pyarrow as pa
    assert table.schema.field('saturation_time_s').type == pa.list_(pa.float64())
    assert table.schema.field('final_position_error_m').type == pa.float64()


# -- failures are rows -----------------------------------------------------------------------------------------

def test_a_diverging_run_and_a_failed_plan_are_rows(tmp_path):
    base = yaml.safe_load((REPO / 'src/auv_bringup/config/scenarios/paper.yaml').read_text())
    # 64 RKMK4 steps: a goal symmetric about body x has no discrete solution (fails in about a second)
    base['scenario']['planner'].update(steps=64, integrator='rkmk4')
    base['scenario']['goal'] = {'xyz': [0.0, 0.0, 0.0], 'rpy_deg': [0.0, 0.0, 0.0]}
    (tmp_path / 'base.yaml').write_text(yaml.safe_dump(base))
    body = {'name': 'fail', 'scenario': 'base.yaml', 'duration': 2.0,
            'grid': {'goal.rpy_deg': [[0.0, 0.0, 0.0], [30.0, 0.0, 0.0]], 'disturbance_scale': [1.0, 1e6]}}
    c = load_campaign(write_campaign(tmp_path, body))
    import io
    progress = io.StringIO()
    summary = _local(tmp_path / 'out', c, figures=True, progress=True, stream=progress)
    recs = sorted(read_table(tmp_path / 'out').to_pylist(), key=lambda r: r['run'])
    assert [r['status'] for r in recs] == ['ok', 'diverged', 'plan_failed', 'plan_failed']
    assert progress.getvalue().splitlines()[-1].startswith('auv-campaign: 4/4 runs, 3 failed,')   # the failures counted
    assert 'symmetric about body x' in recs[2]['reason'] and recs[2]['reason'] == recs[3]['reason']
    assert 'finite' in recs[1]['reason']
    for r in recs[1:]:
        assert r['final_position_error_m'] is None and r['T_f'] is None
    assert recs[0]['final_position_error_m'] is not None
    assert summary['status'] == {'ok': 1, 'plan_failed': 2, 'diverged': 1, 'error': 0}
    # the throughput counts the simulated vehicle-seconds: the one finished run's, not the failed plans'
    assert summary['session']['vehicle_seconds'] == 2.0
    # the worst runs: the failures first, each with its command
    assert [w['status'] for w in summary['worst'][:3]] == ['diverged', 'plan_failed', 'plan_failed']
    assert all(w['command'].startswith('auv-mission --batch --scenario ') for w in summary['worst'])
    assert (tmp_path / 'out' / 'final_error_cdf.png').stat().st_size > 1000
    assert (tmp_path / 'out' / 'manoeuvre_error_cdf.png').stat().st_size > 1000
    assert (tmp_path / 'out' / 'success_vs_disturbance.png').exists()


_PLANNED: list = []


def _counting_plan_for(campaign, row):
    from auv_bringup.campaign_results import plan_for
    _PLANNED.append(campaign.plan_key(row))
    return plan_for(campaign, row)


@pytest.mark.parametrize('engine', ['scalar', 'vectorised'])
def test_the_runner_plans_once_per_distinct_goal(tmp_path, monkeypatch, engine):
    """20 rows, 5 goal draws (the two variants share their planner settings): 5 plan tasks, one per key,
    in this process (threads); every row ran with its goal's plan."""
    import auv_bringup.campaign_run as cr
    monkeypatch.setattr(cr, 'plan_for', _counting_plan_for)
    _PLANNED.clear()
    c = campaign_from_dict(dict(ROBUST, duration=1.0))
    s = _local(tmp_path / 'out', c, engine=engine, batch_size=8)
    assert s['done'] == 20 and len(_PLANNED) == 5 and len(set(_PLANNED)) == 5
    recs = read_table(tmp_path / 'out').to_pylist()
    assert all(r['status'] == 'ok' for r in recs)
    by_goal = {}
    for r in recs:
        by_goal.setdefault(tuple(c.row(r['run'])['goal_xyz']), set()).add(r['T_f'])
    assert len(by_goal) == 5 and all(len(v) == 1 for v in by_goal.values())


def _failing_unit(campaign, rows, plans, engine):
    raise RuntimeError('the task itself failed')


def test_a_task_that_raises_gives_error_rows_with_its_reason(tmp_path, monkeypatch):
    """The task's own exception (not a lost scheduler): every row of it is an ``error`` row naming it."""
    import auv_bringup.campaign_run as cr
    monkeypatch.setattr(cr, 'run_unit', _failing_unit)
    s = _local(tmp_path / 'out', campaign_from_dict(SMALL))
    assert s['status'] == {'ok': 0, 'plan_failed': 0, 'diverged': 0, 'error': 4} and s['session']['runs'] == 4
    recs = read_table(tmp_path / 'out').to_pylist()
    assert {r['reason'] for r in recs} == {'RuntimeError: the task itself failed'}


def test_run_row_without_a_plan_plans_and_a_bad_row_is_an_error_row():
    c = campaign_from_dict(SMALL)
    rec = run_row(c, c.row(0))
    assert rec['status'] == 'ok' and rec['final_position_error_m'] > 0
    bad = dict(c.row(1), controller={'K0': 'fast'})
    rec = run_row(c, bad)
    assert rec['status'] == 'error' and 'K0' in rec['reason']


# -- the results folder: resume, refusal, the journal -------------------------------------------------------

def test_resume_skips_finished_rows_and_another_campaign_is_refused(tmp_path):
    c = campaign_from_dict(SMALL)
    out = tmp_path / 'out'
    s1 = _local(out, c, max_runs=2)
    assert s1['done'] == 2 and s1['session']['runs'] == 2
    first = {r['run']: r for r in read_table(out).to_pylist()}
    s2 = _local(out, c)
    assert s2['done'] == 4 and s2['session']['runs'] == 2
    rows = read_table(out).to_pylist()
    assert sorted(r['run'] for r in rows) == [0, 1, 2, 3]
    for r in rows:
        if r['run'] in first:
            assert r == first[r['run']]
    s3 = _local(out, c)
    assert s3['session']['runs'] == 0 and s3['done'] == 4
    other = campaign_from_dict(dict(SMALL, seed=99))
    with pytest.raises(CampaignError, match='holds the results of campaign .small. .* use another folder or'):
        ResultStore(out, other)
    assert _local(out, other, overwrite=True, max_runs=1)['done'] == 1


def test_a_torn_journal_line_is_dropped(tmp_path):
    c = campaign_from_dict(SMALL)
    out = tmp_path / 'out'
    _local(out, c, max_runs=3)
    j = out / 'runs.jsonl'
    lines = j.read_bytes().splitlines(keepends=True)
    j.write_bytes(b''.join(lines[:2]) + lines[2][:40])       # killed mid-write
    (out / 'runs.parquet').unlink()
    with ResultStore(out, c) as st:
        assert st.n_done == 2
    assert read_table(out).num_rows == 2 and j.read_bytes() == b''.join(lines[:2])


def _live_group_members(pgid: int) -> list[int]:
    """Processes of process group ``pgid`` that are not zombies (from /proc)."""
    out = []
    for d in Path('/proc').iterdir():
        if d.name.isdigit():
            try:
                stat = (d / 'stat').read_text()
            except OSError:
                continue
            fields = stat[stat.rindex(')') + 2:].split()
            if int(fields[2]) == pgid and fields[0] != 'Z':
                out.append(int(d.name))
    return out


@pytest.mark.slow
def test_a_campaign_killed_with_sigkill_resumes_without_lost_or_duplicate_rows(tmp_path):
    """A real kill: the command and its worker processes (one process group) get SIGKILL mid-campaign;
    the same command again completes; every run is in the table exactly once, the rows finished before
    the kill unchanged."""
    body = {'name': 'kill', 'scenario': 'paper', 'duration': 6.0, 'samples': 24}
    path = write_campaign(tmp_path, body)
    out = tmp_path / 'out'
    cmd = [str(BIN / 'auv-campaign'), str(path), '--out', str(out), '--workers', '1', '--engine', 'scalar',
           '--no-figures']
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True, env=_ENV)
    journal = out / 'runs.jsonl'
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and p.poll() is None:
        if journal.exists() and journal.read_bytes().count(b'\n') >= 3:
            break
        time.sleep(0.05)
    assert p.poll() is None, p.stderr.read().decode()
    os.killpg(p.pid, signal.SIGKILL)
    p.wait(timeout=10)
    deadline = time.monotonic() + 10
    while _live_group_members(p.pid) and time.monotonic() < deadline:     # the workers die with the group
        time.sleep(0.1)
    assert _live_group_members(p.pid) == []
    before = [json.loads(x) for x in journal.read_text().splitlines() if x.strip()]
    assert 3 <= len(before) < 24 and not (out / 'runs.parquet').exists()
    r = subprocess.run(cmd + ['--no-progress'], capture_output=True, text=True, timeout=120, env=_ENV)
    assert r.returncode == 0, r.stderr
    rows = read_table(out).to_pylist()
    assert sorted(x['run'] for x in rows) == list(range(24))
    by_run = {x['run']: x for x in rows}
    for rec in before:
        assert by_run[rec['run']]['final_position_error_m'] == rec['final_position_error_m']
    assert json.loads((out / 'summary.json').read_text())['done'] == 24


# -- progress ---------------------------------------------------------------------------------------------

def test_progress_lines_without_a_terminal():
    import io

    from auv_bringup.campaign_run import Progress
    s = io.StringIO()
    p = Progress(10, 2, 1, stream=s, period=0.0)
    p.update(ok=3)
    p.update(failed=1)
    p.close()
    lines = s.getvalue().splitlines()
    assert lines[-1].startswith('auv-campaign: 6/10 runs, 2 failed,') and 'ETA' in lines[-1]

    class Tty(io.StringIO):
        def isatty(self):
            return True
    t = Tty()
    p = Progress(4, 0, 0, stream=t)
    p.update(ok=1, force=True)
    p.update(ok=2, failed=1, force=True)
    p.close()
    out = t.getvalue()
    assert out.count('\r[') >= 2 and '4/4 runs, 1 failed' in out and out.endswith('\n')
    assert '[##############################]' in out and 'done' in out


# -- a real Dask scheduler and worker, as processes ----------------------------------------------------------

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=10)


def test_a_batch_plan_does_not_depend_on_when_the_planner_kernels_were_loaded(monkeypatch):
    """A fresh process (a Dask worker, ``auv-mission --batch``) whose compiled kernels take longer to load
    than the planner waits for them (1 s, under load) planned on the numpy path, which agrees only to
    round-off: a remote campaign row differed from the local one by 4e-29 in ``tau_unactuated_peak``.
    ``batch.make_plan`` waits for the kernels, so the plan is the same bits wherever it is made."""
    import threading

    from auv_bringup.batch import make_plan
    from auv_bringup.scenarios import load_scenario
    from auv_planner import kernels
    if not kernels.AVAILABLE:
        pytest.skip('numba not installed: every plan takes the numpy path')
    assert kernels.ready(wait=600)
    sc = load_scenario('paper')
    ref = make_plan(sc)
    real_warm_up = kernels.warm_up
    monkeypatch.setattr(kernels, '_READY', threading.Event())      # as in a process that has just started
    monkeypatch.setattr(kernels, '_THREAD', None)
    monkeypatch.setattr(kernels, 'warm_up', lambda: (time.sleep(2.0), real_warm_up()))
    p = make_plan(sc)
    assert np.array_equal(p.costate0, ref.costate0)
    assert p.trajectory.tau_unactuated_peak.tolist() == ref.trajectory.tau_unactuated_peak.tolist()
    assert kernels.ready()


@pytest.mark.slow
def test_a_campaign_on_an_existing_dask_cluster_gives_the_local_results(tmp_path):
    """The remote rows are the local ones bit for bit (wall times aside): every run is a pure function of
    its row, on the same machine, and its plan is made by the compiled kernels in every process (the
    test above)."""
    port = _free_port()
    addr = f'tcp://127.0.0.1:{port}'
    sched = subprocess.Popen([str(BIN / 'dask'), 'scheduler', '--host', '127.0.0.1', '--port', str(port),
                              '--no-dashboard'], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=_ENV)
    worker = None
    try:
        worker = subprocess.Popen([str(BIN / 'dask'), 'worker', addr, '--nworkers', '1', '--nthreads', '1',
                                   '--no-dashboard', '--name', 'campaign-test-worker'],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=_ENV)
        from distributed import Client
        with Client(addr, timeout='30s') as client:
            client.wait_for_workers(1, timeout=30)
            (pid,) = client.run(os.getpid).values()
            (w,) = client.scheduler_info()['workers'].values()
            assert w['name'] == 'campaign-test-worker' and pid != os.getpid()
        c = campaign_from_dict(SMALL)
        remote = _local(tmp_path / 'remote', c, scheduler=addr)
        assert remote['session']['scheduler'] == addr and remote['done'] == 4
        _local(tmp_path / 'local', c)
        t_remote = {r['run']: r for r in read_table(tmp_path / 'remote').to_pylist()}
        t_local = {r['run']: r for r in read_table(tmp_path / 'local').to_pylist()}
        assert set(t_remote) == set(t_local) == {0, 1, 2, 3}
        for run, a in t_local.items():
            b = t_remote[run]
            for k, v in a.items():
                if k not in ('wall_time_s', 'realtime_factor'):
                    assert b[k] == v or (isinstance(v, float) and math.isnan(v) and math.isnan(b[k])), (run, k)
        # and through the command line (the default engine: vectorised), with its progress lines
        path = write_campaign(tmp_path, SMALL)
        r = subprocess.run([str(BIN / 'auv-campaign'), str(path), '--out', str(tmp_path / 'cli'), '--scheduler', addr,
                            '--json', '--no-figures'], capture_output=True, text=True, timeout=120, env=_ENV)
        assert r.returncode == 0, r.stderr
        assert json.loads(r.stdout)['session']['scheduler'] == addr
        assert json.loads(r.stdout)['session']['engine'] == 'vectorised'
        assert 'auv-campaign: 4/4 runs, 0 failed' in r.stderr
        t_cli = {x['run']: x['final_position_error_m'] for x in read_table(tmp_path / 'cli').to_pylist()}
        assert set(t_cli) == set(t_local)
        for run, v in t_cli.items():
            assert abs(v - t_local[run]['final_position_error_m']) <= 1e-9
    finally:
        if worker is not None:
            _stop(worker)
        _stop(sched)
    assert sched.returncode is not None and worker.returncode is not None


@pytest.mark.slow
def test_a_campaign_whose_scheduler_dies_stops_with_one_line_and_keeps_its_rows(tmp_path):
    """The scheduler gets SIGKILL mid-campaign: the command stops with exit 1 and one line (it used to
    wait forever or end in a traceback); the finished runs are in the table and the runs in flight are not
    recorded as failures (a resume runs them)."""
    port = _free_port()
    addr = f'tcp://127.0.0.1:{port}'
    sched = subprocess.Popen([str(BIN / 'dask'), 'scheduler', '--host', '127.0.0.1', '--port', str(port),
                              '--no-dashboard'], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_ENV)
    worker = subprocess.Popen([str(BIN / 'dask'), 'worker', addr, '--nworkers', '1', '--nthreads', '1',
                               '--no-dashboard'], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=_ENV)
    p = None
    try:
        path = write_campaign(tmp_path, {'name': 'lost', 'scenario': 'paper', 'duration': 3.0, 'samples': 400})
        out = tmp_path / 'out'
        p = subprocess.Popen([str(BIN / 'auv-campaign'), str(path), '--out', str(out), '--scheduler', addr,
                              '--engine', 'scalar', '--no-figures', '--no-progress'], stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True, env=_ENV)
        journal = out / 'runs.jsonl'
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and p.poll() is None:
            if journal.exists() and journal.read_bytes().count(b'\n') >= 3:
                break
            time.sleep(0.05)
        assert p.poll() is None, p.stderr.read()
        sched.kill()
        sched.wait(timeout=10)
        err = p.communicate(timeout=90)[1]
        assert p.returncode == 1, err
        # the last line (above it, distributed's client logs its reconnection attempts)
        assert err.splitlines()[-1] == (f'auv-campaign: ConnectionError: lost the Dask scheduler at {addr}; the '
                                        f'finished runs are kept: run the same command to resume'), err
        done = [json.loads(x)['run'] for x in journal.read_text().splitlines()]
        assert 3 <= len(done) < 400
        rows = read_table(out).to_pylist()
        assert sorted(r['run'] for r in rows) == sorted(done) and {r['status'] for r in rows} == {'ok'}
    finally:
        if p is not None and p.poll() is None:
            p.kill()
            p.wait(timeout=10)
        _stop(worker)
        _stop(sched)


def test_dry_run_and_scenario_of(tmp_path, capsys):
    from auv_bringup.campaign_cli import main
    from auv_bringup.scenarios import load_scenario
    path = write_campaign(tmp_path, ROBUST)
    assert main([str(path), '--dry-run', '--json']) == 0
    info = json.loads(capsys.readouterr().out)
    assert info['runs'] == 20 and info['plans'] == 5 and info['vehicle_seconds'] == 60.0
    assert main([str(path), '--scenario-of', '7']) == 0
    cap = capsys.readouterr()
    (tmp_path / 'run7.yaml').write_text(cap.out)
    c = load_campaign(path)
    sc = load_scenario(tmp_path / 'run7.yaml')
    assert sc.to_dict() | {'description': ''} == c.scenario_of(c.row(7)).to_dict() | {'description': ''}
    assert cap.err.startswith('auv-mission --batch --scenario') and '--variant no-observer' in cap.err
    assert main([str(path), '--scenario-of', '20']) == 2
    assert np.isfinite(c.row(19)['disturbance_scale'])


@pytest.mark.slow
def test_a_campaign_is_bit_for_bit_the_same_run_to_run_whatever_the_kernel_cache_and_the_workers(tmp_path):
    """Issue 22, item 14: the same campaign twice from clean differed in 300-356 of 400 rows (``tau_unactuated_peak``
    in every row).  The source: a plan made while the planner's compiled kernels were still loading ran the numpy
    path (``kernels.ready`` waits 1 s), which agrees with the kernels to round-off, not bit for bit.  Every runner
    now waits for them (``kernels.settled``): a run on two workers that must compile the kernels from a cold cache
    and one on one worker with small batches and a warm cache give the same table to the last bit (timing columns
    aside)."""
    body = {'name': 'bits', 'scenario': 'paper', 'duration': 8.0, 'samples': 6,
            'grid': {'variant': ['full', 'no-observer']},
            'sample': {'disturbance_scale': {'uniform': [0.5, 2.0]},
                       'goal.xyz': {'uniform': [[5, 20], [-5, 5], [-2, 2]]}}}
    path = write_campaign(tmp_path, body)
    runs = {'warm-1': ['--workers', '1', '--batch-size', '2'], 'cold-2': ['--workers', '2']}
    for name, flags in runs.items():
        env = dict(_ENV, NUMBA_CACHE_DIR=str(tmp_path / 'cold-cache')) if name.startswith('cold') else _ENV
        r = subprocess.run([str(BIN / 'auv-campaign'), str(path), '--out', str(tmp_path / name), '--no-figures',
                            '--no-progress', *flags], capture_output=True, text=True, timeout=600, env=env)
        assert r.returncode == 0, (name, r.stderr)
    assert any((tmp_path / 'cold-cache').rglob('*.nbi'))          # that run did compile the kernels itself
    timing = {'wall_time_s', 'realtime_factor'}
    tables = {name: {row['run']: {k: v for k, v in row.items() if k not in timing}
                     for row in read_table(tmp_path / name).to_pylist()} for name in runs}
    assert len(tables['warm-1']) == 12
    differ = [run for run, row in tables['warm-1'].items() if tables['cold-2'][run] != row]
    assert differ == [], differ


# -- the summary: success judged on the mean hold error, against what is achievable (issue 19) -------------

def test_summary_scores_the_hold_against_what_physics_allows():
    """A synthetic table of eight runs: success counts the mean hold error over the last 60 s (the
    one-sample final error has its own rate), an unfinished run (T_f > duration) is not scored, a failed
    run is not a success, and the rates split by whether a steady state within the threshold exists."""
    import pyarrow as pa

    from auv_bringup.campaign_report import summarise
    from auv_bringup.campaign_store import arrow_schema
    c = campaign_from_dict({'name': 's', 'scenario': 'paper', 'duration': 160.0, 'samples': 8,
                            'sample': {'disturbance_scale': {'uniform': [0.5, 2.0]}}})
    # (status, mean last 60 s, final, achievable, unfinished, scale)
    runs = [('ok', 0.20, 0.40, 0.08, False, 1.0),     # success; not by the final sample
            ('ok', 0.25, 0.10, 0.09, False, 1.1),     # success both ways
            ('ok', 0.35, 0.20, 0.25, False, 0.6),     # a miss where physics allows: counts against
            ('ok', 0.50, 0.50, 0.45, False, 1.6),     # physics does not allow 0.3 m
            ('ok', 0.28, 0.28, 0.40, False, 1.7),     # a success where the steady analysis says no
            ('ok', None, 19.0, 0.08, True, 1.0),      # unfinished: not scored
            ('diverged', None, None, 0.09, False, 1.2),
            ('ok', 0.10, 0.10, None, False, 1.3)]     # no achievable (e.g. a current): "not achievable"
    schema = arrow_schema(c)
    recs = []
    for i, (status, held, final, ach, unf, scale) in enumerate(runs):
        rec = {n: None for n in schema.names}
        rec.update(c.row(i), run=i, variant='full', status=status, reason='', engine='scalar', disturbance_scale=scale,
                   hold_mean_position_error_last_60s_m=held, final_position_error_m=final,
                   achievable_hold_error_m=ach, unfinished=unf if status == 'ok' else None,
                   hold_error_ratio=None if held is None or ach is None else held / ach)
        rec['goal_x'], rec['goal_y'], rec['goal_z'] = rec.pop('goal_xyz')
        rec['goal_roll_deg'], rec['goal_pitch_deg'], rec['goal_yaw_deg'] = rec.pop('goal_rpy_deg')
        rec.pop('controller')
        recs.append(rec)
    table = pa.Table.from_pylist(recs, schema=schema)
    s = summarise(c, table)
    v = s['variants']['full']
    assert s['unfinished'] == v['unfinished'] == 1
    assert v['success_rate'] == pytest.approx(4 / 7) and s['success_rate'] == pytest.approx(4 / 7)
    assert v['success_rate_final'] == pytest.approx(4 / 7)        # runs 1, 2 (0.20), 4 (0.28), 7
    assert v['achievable']['runs'] == 4 and v['achievable']['success_rate'] == pytest.approx(2 / 4)
    assert v['not_achievable']['runs'] == 3 and v['not_achievable']['success_rate'] == pytest.approx(2 / 3)
    assert v['hold_error_ratio']['median'] == pytest.approx(np.median([0.20 / 0.08, 0.25 / 0.09, 0.35 / 0.25,
                                                                       0.50 / 0.45, 0.28 / 0.40]))
    assert 'hold_mean_position_error_last_60s_m' in s['success_criterion']
    curve = s['success_vs_disturbance_scale']['variants']['full']
    assert sum(curve['runs']) == 7 and len(curve['achievable_rate']) == len(curve['runs'])


# -- the sampling streams (issue 23) ---------------------------------------------------------------------------

STREAMS = {'name': 'streams', 'scenario': 'paper', 'duration': 3.0, 'samples': 400, 'seed': 11,
           'sample': {'disturbance_scale': {'uniform': [0.5, 2.0]}, 'model_scale': {'loguniform': [0.8, 1.25]},
                      'model_seed': {'integers': [0, 1000]}, 'variant': {'choice': ['full', 'no-observer']},
                      'goal.xyz': {'uniform': [[-20, 20], [-10, 10], [0, 5]]}}}


def _documented_stream(seed: int, axis: str, j: int) -> np.random.Generator:
    """The module docstring's generator of draw ``j`` of ``axis``: ``SeedSequence([seed, crc32(axis), j])``
    (numpy's default bit generator, PCG64)."""
    import zlib
    return np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(axis.encode()), j]))


def test_each_sampled_axis_is_drawn_from_its_documented_stream():
    c = campaign_from_dict(STREAMS)
    for j in (0, 1, 7, 399):
        row = c.row(j)
        assert row['disturbance_scale'] == _documented_stream(11, 'disturbance_scale', j).uniform(0.5, 2.0)
        u = _documented_stream(11, 'model_scale', j).uniform(math.log(0.8), math.log(1.25))
        assert row['model_scale'] == math.exp(u)
        assert row['model_seed'] == _documented_stream(11, 'model_seed', j).integers(0, 1000)
        assert row['variant'] == ['full', 'no-observer'][_documented_stream(11, 'variant', j).integers(2)]
        rng = _documented_stream(11, 'goal.xyz', j)           # the box: x, y, z from one stream, in order
        assert row['goal_xyz'] == [rng.uniform(-20, 20), rng.uniform(-10, 10), rng.uniform(0, 5)]
        assert row['seed'] == j                             # no seed axis: draw j has seed j


def test_sampled_axes_are_independent_and_uniform():
    """One stream per axis (and per draw): two sampled axes are uncorrelated, each is uniform on its
    range, and consecutive draws of one axis are uncorrelated too.  (All axes from one stream gave
    correlation 1 and passed every other test.)  The numbers are fixed by the seed; the bounds are
    about 4 standard deviations of a correlation over 400 independent draws (1/sqrt(400) = 0.05)."""
    from scipy import stats
    c = campaign_from_dict(STREAMS)
    rows = [c.row(j) for j in range(c.n_rows)]
    d = np.array([r['disturbance_scale'] for r in rows])
    m = np.log([r['model_scale'] for r in rows])
    xyz = np.array([r['goal_xyz'] for r in rows])
    s = np.array([r['model_seed'] for r in rows], dtype=float)
    cols = {'disturbance_scale': d, 'log model_scale': m, 'goal x': xyz[:, 0], 'goal y': xyz[:, 1],
            'goal z': xyz[:, 2], 'model_seed': s}
    names = list(cols)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            r = np.corrcoef(cols[a], cols[b])[0, 1]
            assert abs(r) < 0.2, (a, b, r)
        assert abs(np.corrcoef(cols[a][:-1], cols[a][1:])[0, 1]) < 0.2, a
    for x, lo, hi in ((d, 0.5, 2.0), (m, math.log(0.8), math.log(1.25)), (xyz[:, 0], -20, 20), (xyz[:, 2], 0, 5)):
        assert lo <= x.min() and x.max() <= hi
        assert stats.kstest((x - lo) / (hi - lo), 'uniform').pvalue > 1e-3
    # choice: both values drawn, in about equal numbers (binomial 400 x 1/2: sd 10)
    assert abs(sum(r['variant'] == 'full' for r in rows) - 200) < 40


# -- resume, summary and bins (issue 21's survivors) -----------------------------------------------------------

def _journal_records(out: Path) -> list[dict]:
    return [json.loads(x) for x in (out / 'runs.jsonl').read_text().splitlines() if x.strip()]


def test_a_repeated_run_in_the_journal_is_counted_and_tabled_once(tmp_path):
    """A journal that holds a run twice (e.g. two sessions resumed into one folder at once) keeps the
    run's first row: counted once, one row in the table."""
    c = campaign_from_dict(SMALL)
    out = tmp_path / 'out'
    _local(out, c)
    recs = _journal_records(out)
    twice = dict(recs[1], final_position_error_m=123.0, status='error')
    with open(out / 'runs.jsonl', 'a') as f:
        f.write(json.dumps(twice) + '\n')
    (out / 'runs.parquet').unlink()
    with ResultStore(out, c) as st:
        assert st.n_done == 4 and st.n_failed == 0
        assert not st.add(twice)
    rows = read_table(out).to_pylist()
    assert sorted(r['run'] for r in rows) == [0, 1, 2, 3]
    (row1,) = [r for r in rows if r['run'] == recs[1]['run']]
    assert row1['final_position_error_m'] == recs[1]['final_position_error_m'] and row1['status'] == 'ok'


def test_resume_runs_the_missing_rows_not_the_rows_after_the_first_n_done(tmp_path):
    """Runs finish out of order (parallel workers): a killed campaign can hold runs 1 and 3 but not 0
    and 2.  The resume runs exactly 0 and 2."""
    c = campaign_from_dict(SMALL)
    full = tmp_path / 'full'
    _local(full, c)
    whole = {r['run']: r for r in read_table(full).to_pylist()}
    out = tmp_path / 'out'
    _local(out, c, max_runs=1)                       # claims the folder (campaign.json) with run 0
    kept = [r for r in _journal_records(full) if r['run'] in (1, 3)]
    (out / 'runs.jsonl').write_text(''.join(json.dumps(r) + '\n' for r in kept))
    (out / 'runs.parquet').unlink()
    s = _local(out, c)
    assert s['session']['runs'] == 2 and s['done'] == 4
    rows = read_table(out).to_pylist()
    assert sorted(r['run'] for r in rows) == [0, 1, 2, 3]
    for r in rows:
        for k in ('final_position_error_m', 'max_position_error_m', 'disturbance_scale', 'variant', 'status'):
            assert r[k] == whole[r['run']][k], (r['run'], k)


def _table(c, recs):
    """A results table of ``c`` holding ``recs`` (the given columns; the others null)."""
    import pyarrow as pa

    from auv_bringup.campaign_store import arrow_schema
    schema = arrow_schema(c)
    return pa.Table.from_pylist([{k: r.get(k) for k in schema.names} for r in recs], schema=schema)


def test_success_is_judged_on_the_mean_hold_error_and_a_failed_run_is_no_success():
    """Success is the mean hold error over the last 60 s within the threshold (issue 19; the bound itself
    counts); the one-sample final error has its own rate, the manoeuvre's max error decides nothing."""
    from auv_bringup.campaign_report import summarise
    c = campaign_from_dict(dict(SMALL, success_threshold_m=0.3))
    held = 'hold_mean_position_error_last_60s_m'
    recs = [  # the mean hold error decides; the final error has its own rate; the max error does not count
        {'run': 0, 'variant': 'full', 'status': 'ok', held: 0.1, 'final_position_error_m': 0.5,
         'max_position_error_m': 2.0},
        {'run': 1, 'variant': 'full', 'status': 'ok', held: 0.3, 'final_position_error_m': 0.6,
         'max_position_error_m': 0.9},
        {'run': 2, 'variant': 'full', 'status': 'ok', held: 0.5, 'final_position_error_m': 0.1,
         'max_position_error_m': 0.1},
        {'run': 3, 'variant': 'no-observer', 'status': 'diverged', held: None, 'final_position_error_m': None,
         'max_position_error_m': None},
    ]
    for r in recs:
        r['disturbance_scale'] = 1.0
    s = summarise(c, _table(c, recs))
    assert s['variants']['full']['success_rate'] == 2 / 3 and s['success_rate'] == 2 / 4
    assert s['variants']['full']['success_rate_final'] == 1 / 3 and s['success_rate_final'] == 1 / 4
    assert s['variants']['no-observer']['success_rate'] == 0.0 and s['status']['diverged'] == 1
    assert s['variants']['no-observer']['success_rate_final'] == 0.0
    assert s['variants']['full']['final_position_error_m']['max'] == 0.6


def test_summary_distribution_of_the_final_error():
    """Quantiles by linear interpolation between order statistics (numpy's default): for 1..5 m the p10 is
    1.4, the quartiles 2 and 4, the p90 4.6; a failed run is not in the distribution."""
    from auv_bringup.campaign_report import summarise
    c = campaign_from_dict(SMALL)
    recs = [{'run': i, 'variant': 'full', 'status': 'ok', 'final_position_error_m': float(i + 1),
             'disturbance_scale': 1.0} for i in range(5)]
    recs.append({'run': 5, 'variant': 'full', 'status': 'error', 'final_position_error_m': None,
                 'disturbance_scale': 1.0})
    summary = summarise(c, _table(c, recs))
    assert summary['success_vs_disturbance_scale'] is None          # one scale: no curve against it
    stats = summary['variants']['full']['final_position_error_m']
    assert stats == {'p10': 1.4, 'p25': 2.0, 'median': 3.0, 'p75': 4.0, 'p90': 4.6, 'mean': 3.0, 'min': 1.0,
                     'max': 5.0, 'n': 5}


def test_success_against_disturbance_bins_count_every_run_the_largest_scale_included():
    """More than 12 distinct scales: 6 equal-width bins, the last one closed (the largest scale is in
    it), every run in exactly one bin."""
    from auv_bringup.campaign_report import disturbance_bins, summarise
    c = campaign_from_dict(SMALL)
    scales = np.linspace(0.5, 2.0, 25)
    recs = [{'run': i, 'variant': 'full', 'status': 'ok', 'disturbance_scale': float(x),
             'hold_mean_position_error_last_60s_m': 0.1 if x >= 1.9 else 1.0,      # what success is judged on
             'final_position_error_m': 0.1 if x >= 1.8 else 1.0} for i, x in enumerate(scales)]
    bins = disturbance_bins(scales)
    assert len(bins) == 6 and bins[0][0] == 0.5 and bins[-1][1] == 2.0
    curve = summarise(c, _table(c, recs))['success_vs_disturbance_scale']
    runs = curve['variants']['full']['runs']
    assert sum(runs) == 25 and runs[-1] == 5        # 1.75, 1.8125, 1.875, 1.9375, 2.0
    assert curve['variants']['full']['success_rate'][-1] == 2 / 5     # 1.9375 and 2.0
    assert curve['variants']['full']['success_rate_final'][-1] == 4 / 5     # and 1.8125, 1.875 by the final error
    # a few distinct values: one bin each
    few = [dict(r, disturbance_scale=[0.5, 1.0, 2.0][i % 3]) for i, r in enumerate(recs)]
    curve = summarise(c, _table(c, few))['success_vs_disturbance_scale']
    assert curve['bins'] == [[0.5, 0.5], [1.0, 1.0], [2.0, 2.0]] and sum(curve['variants']['full']['runs']) == 25


def test_samples_without_sampled_axes_are_seeds_0_to_n_minus_1():
    """``samples: N`` alone repeats the base scenario over disturbance seeds 0..N-1 (module docstring), crossed
    with the grid; a single sample keeps the scenario's own seed."""
    grid = {'variant': ['full', 'no-observer']}
    c = campaign_from_dict({'name': 's', 'scenario': 'paper', 'samples': 3, 'grid': grid})
    assert [(r['seed'], r['variant']) for r in c.rows()] == [(0, 'full'), (0, 'no-observer'), (1, 'full'),
                                                             (1, 'no-observer'), (2, 'full'), (2, 'no-observer')]
    base = campaign_from_dict({'name': 's', 'scenario': 'paper'}).base.seed
    one = campaign_from_dict({'name': 's', 'scenario': 'paper', 'grid': grid})
    assert [r['seed'] for r in one.rows()] == [base, base]


@pytest.mark.parametrize('k,n', [(8, 10), (0, 10), (10, 10), (1, 3), (57, 400)])
def test_wilson_interval_against_scipy(k, n):
    """The 95 % Wilson score interval (Wilson 1927) against scipy's ``binomtest(k, n).proportion_ci(method=
    'wilson')`` (its z = 1.959964 against our 1.96: agreement to 1e-4)."""
    from scipy.stats import binomtest

    from auv_bringup.campaign_report import wilson_interval
    ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method='wilson')
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(ref.low, abs=1e-4) and hi == pytest.approx(ref.high, abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_disturbance_bins_one_per_value_up_to_twelve_values():
    from auv_bringup.campaign_report import disturbance_bins
    twelve = np.linspace(0.5, 2.0, 12)
    assert disturbance_bins(np.concatenate([twelve, twelve, [np.nan]])) == [(float(v), float(v)) for v in twelve]
    bins = disturbance_bins(np.linspace(0.5, 2.0, 13))
    assert len(bins) == 6 and bins[0] == (0.5, 0.75) and bins[-1] == (1.75, 2.0)


def test_the_worst_runs_are_the_failures_then_the_largest_mean_hold_errors(tmp_path):
    """Failures first, then the largest mean hold error over the last 60 s (what success is judged on, issue
    19), not the one-sample final error (here in the other order)."""
    import pyarrow.parquet as pq

    from auv_bringup.campaign_report import write_report
    c = campaign_from_dict(dict(SMALL, worst=3))
    errors = {0: (0.2, 0.95), 1: (0.9, 0.1), 2: (None, None), 3: (0.5, 0.4)}     # run: (mean hold, final)
    recs = [{'run': i, 'variant': c.row(i)['variant'], 'status': 'ok' if e is not None else 'diverged',
             'reason': '' if e is not None else 'FloatingPointError: x', 'hold_mean_position_error_last_60s_m': e,
             'final_position_error_m': f, 'disturbance_scale': c.row(i)['disturbance_scale']}
            for i, (e, f) in errors.items()]
    pq.write_table(_table(c, recs), tmp_path / 'runs.parquet')
    worst = write_report(c, tmp_path, figures=False)['worst']
    assert [(w['run'], w['status'], w['hold_mean_position_error_last_60s_m'], w['final_position_error_m'])
            for w in worst] == [(2, 'diverged', None, None), (1, 'ok', 0.9, 0.1), (3, 'ok', 0.5, 0.4)]
    assert all((tmp_path / 'worst' / f'run-{w["run"]:06d}.yaml').is_file() for w in worst)


def test_grid_and_sample_values_at_their_edges():
    """A scale of 0 is no disturbance force at all (valid); linspace gives exactly n values, ends included;
    integers [lo, hi) needs hi > lo, and [lo, lo + 1) always draws lo."""
    c = campaign_from_dict(dict(SMALL, grid={'disturbance_scale': {'linspace': [0.0, 1.5, 4]}}, sample={}, samples=1))
    assert [r['disturbance_scale'] for r in c.rows()] == [0.0, 0.5, 1.0, 1.5]
    d = c.scenario_of(c.row(0)).disturbances
    assert d['constant']['value'] == [0.0] * 6 and d['random']['amplitude'] == [0.0] * 6
    assert not any(d['sinusoid']['amplitude'])
    one = campaign_from_dict(dict(SMALL, sample={'model_seed': {'integers': [3, 4]}}, samples=5))
    assert {r['model_seed'] for r in one.rows()} == {3}
    with pytest.raises(CampaignError, match=r'integers needs \[lo, hi\] integers with lo < hi \(hi excluded\), '
                                            r'got \[3, 3\]'):
        campaign_from_dict(dict(SMALL, sample={'model_seed': {'integers': [3, 3]}}))
    with pytest.raises(CampaignError, match='disturbance_scale must be a number >= 0, got -0.5'):
        campaign_from_dict(dict(SMALL, grid={'disturbance_scale': [1.0, -0.5]}, sample={}))


def test_a_degenerate_uniform_is_its_one_value():
    c = campaign_from_dict(dict(SMALL, sample={'disturbance_scale': {'uniform': [1.2, 1.2]}}, samples=3))
    assert {r['disturbance_scale'] for r in c.rows()} == {1.2}


def test_a_loguniform_from_zero_is_refused():
    """``loguniform`` needs lo > 0 (log 0 is not a number): lo = 0 is a one-line CampaignError when the
    campaign is read, not a math domain error at the first draw."""
    for lo in (0, 0.0, -1.0):
        with pytest.raises(CampaignError, match=r'loguniform needs lo > 0'):
            campaign_from_dict(dict(SMALL, sample={'disturbance_scale': {'loguniform': [lo, 2.0]}}))
    c = campaign_from_dict(dict(SMALL, sample={'disturbance_scale': {'loguniform': [1e-3, 2.0]}}, samples=3))
    assert all(1e-3 <= r['disturbance_scale'] <= 2.0 for r in c.rows())

def test_plans_are_per_actuation_and_commands_reproduce_controller_settings(tmp_path):
    """One plan per goal *and* actuation (a fully actuated run must not fly the underactuated plan); a row
    with a controller setting is not the base scenario up to its seed, so its command needs its own
    scenario file."""
    c = campaign_from_dict({'name': 'a', 'scenario': 'paper', 'grid': {'actuation': ['underactuated', 'full']}})
    rows = list(c.rows())
    assert [r['actuation'] for r in rows] == ['underactuated', 'full'] and len({c.plan_key(r) for r in rows}) == 2
    k = campaign_from_dict({'name': 'k', 'scenario': 'paper', 'grid': {'controller.K0': [3.0]}})
    row = k.row(0)
    assert not k.varies_only_by_seed(row)
    with pytest.raises(ValueError, match='changes more than the seed'):
        k.command_of(row)
    assert k.varies_only_by_seed(dict(row, controller={}))


def test_overwrite_claims_the_folder_for_the_new_campaign(tmp_path):
    """After ``overwrite`` the folder is the new campaign's: resumed without ``overwrite`` it continues, and a
    folder that holds no campaign but other files takes a campaign with ``overwrite`` only (the other files
    are left)."""
    c, other = campaign_from_dict(SMALL), campaign_from_dict(dict(SMALL, seed=99))
    out = tmp_path / 'out'
    _local(out, c, max_runs=1)
    assert _local(out, other, overwrite=True, max_runs=1)['done'] == 1
    assert json.loads((out / 'campaign.json').read_text())['fingerprint'] == other.fingerprint
    assert _local(out, other, max_runs=1)['done'] == 2
    mine = tmp_path / 'mine'
    mine.mkdir()
    (mine / 'notes.txt').write_text('a user file')
    with pytest.raises(CampaignError, match='is not empty and holds no campaign'):
        ResultStore(mine, c)
    with ResultStore(mine, c, overwrite=True) as st:
        assert st.n_done == 0
    assert (mine / 'notes.txt').read_text() == 'a user file' and (mine / 'campaign.json').is_file()


def test_a_seed_grid_with_sampled_axes_and_no_worst_list(tmp_path):
    """samples x a seed grid is refused only without sampled axes (then it repeats runs): with one, every
    draw meets each seed.  ``worst: 0`` lists no run (and writes no scenario file)."""
    c = campaign_from_dict(dict(SMALL, grid={'seed': [4, 5]}, samples=2, worst=0))
    rows = list(c.rows())
    assert [r['seed'] for r in rows] == [4, 5, 4, 5] and rows[0]['disturbance_scale'] == rows[1]['disturbance_scale']
    assert rows[0]['disturbance_scale'] != rows[2]['disturbance_scale']
    import pyarrow.parquet as pq

    from auv_bringup.campaign_report import write_report
    recs = [{'run': r['run'], 'variant': 'full', 'status': 'ok', 'final_position_error_m': 1.0,
             'disturbance_scale': r['disturbance_scale']} for r in rows]
    pq.write_table(_table(c, recs), tmp_path / 'runs.parquet')
    assert write_report(c, tmp_path, figures=False)['worst'] == [] and not (tmp_path / 'worst').exists()


def test_threshold_zero_is_refused():
    with pytest.raises(CampaignError, match='success_threshold_m must be a number > 0, got 0'):
        campaign_from_dict(dict(SMALL, success_threshold_m=0), source='c.yaml')


def test_rows_keep_the_base_scenarios_actuation_and_controller_settings(tmp_path):
    """A fully actuated base stays fully actuated; a controller axis of a guidance law joins the base's
    settings of that law (the base's look-ahead is kept beside the swept k_x); the table's goal columns are
    the row's roll, pitch and yaw."""
    from auv_bringup.campaign_results import failure_record
    c = campaign_from_dict({'name': 'f', 'scenario': 'paper-full'})
    assert c.row(0)['actuation'] == 'full' and c.scenario_of(c.row(0)).actuation == 'full'
    base = yaml.safe_load((REPO / 'src/auv_bringup/config/scenarios/paper.yaml').read_text())
    base['scenario']['controller'] = {'los.lookahead': 2.5}
    (tmp_path / 'base.yaml').write_text(yaml.safe_dump(base))
    body = {'name': 'm', 'scenario': 'base.yaml', 'grid': {'controller.los.k_x': [0.7]},
            'sample': {'goal.rpy_deg': {'uniform': [[10, 10], [20, 20], [30, 30]]}}}
    c = load_campaign(write_campaign(tmp_path, body))
    los = c.scenario_of(c.row(0)).controller['guidance_params']['los']
    assert los['lookahead'] == 2.5 and los['k_x'] == 0.7
    rec = failure_record(c.row(0), 'error', 'x', 'scalar')
    assert (rec['goal_roll_deg'], rec['goal_pitch_deg'], rec['goal_yaw_deg']) == (10.0, 20.0, 30.0)
