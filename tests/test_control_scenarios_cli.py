"""Scenario files (names, validation, search order) and the auv-mission command."""

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from auv_bringup.cli import main
from auv_bringup.metrics import SUMMARY_KEYS
from auv_bringup.scenario_fields import ScenarioError
from auv_bringup.scenarios import list_scenarios, load_scenario, scenario_dirs, scenario_from_dict
from auv_msgs_py import se3


def test_the_named_scenarios_exist_and_round_trip():
    names = list_scenarios()
    for n in ('paper', 'paper-full', 'calm', 'turn-dive', 'reversal', 'paper-uniform'):
        assert n in names
        sc = load_scenario(n)
        again = scenario_from_dict(sc.to_dict())
        assert np.allclose(again.g0, sc.g0) and np.allclose(again.gd, sc.gd, atol=1e-12)
        assert again.planner == sc.planner and again.duration == sc.duration == 100.0
    paper = load_scenario('paper')
    assert np.allclose(paper.gd[:3, 3], [20, 0, 0]) and np.allclose(paper.gd[:3, :3], np.eye(3))   # goal (24)
    assert paper.disturbances == 'paper' and paper.actuation == 'underactuated'
    assert load_scenario('paper-full').actuation == 'full' and load_scenario('calm').disturbances == 'none'
    td = load_scenario('turn-dive')
    assert np.allclose(td.gd[:3, 3], [20, 10, 5])
    assert np.allclose(se3.rotmat_to_rpy(td.gd[:3, :3]), [0, 0, np.pi / 2])
    rv = load_scenario('reversal')
    assert abs(abs(se3.rotmat_to_rpy(rv.gd[:3, :3])[2]) - np.pi) < 1e-9 and rv.gd[2, 3] != 0.0


def test_search_order_and_files_by_path(tmp_path):
    dirs = scenario_dirs()
    assert dirs and dirs[-1].name == 'scenarios'
    doc = {'scenario': dict(load_scenario('calm').to_dict(), name='mine', duration=12.5)}
    path = tmp_path / 'mine.yaml'
    path.write_text(yaml.safe_dump(doc))
    sc = load_scenario(str(path))
    assert sc.name == 'mine' and sc.duration == 12.5


@pytest.mark.parametrize('change, field', [
    ({'actuation': 'half'}, 'actuation'), ({'seed': -1}, 'seed'), ({'duration': 0}, 'duration'),
    ({'control_dt': 0.015}, 'control_dt'), ({'planner': {'limit_fraction': 1.5}}, 'limit_fraction'),
    ({'planner': {'weights': [1, 1, 1, 1, 1, 0]}}, 'weights'), ({'goal': {'xyz': [1, 2]}}, 'goal.xyz'),
    ({'disturbances': 'storm'}, 'disturbances'), ({'wind': 3}, 'wind'), ({'planner': {'time_law': 'fast'}}, 'time_law'),
    ({'disturbances': {'sinusoid': {'amplitude': [1, 2]}}}, 'amplitude'), ({'model': {'scale': -1}}, 'model.scale'),
    ({'duration': 0.01}, 'duration'),   # shorter than one control step (0.05 s): nothing would run
])
def test_bad_scenarios_name_the_field(change, field):
    d = dict(load_scenario('paper').to_dict(), **change)
    with pytest.raises(ScenarioError, match=field):
        scenario_from_dict(d, origin='test.yaml')


def test_binary_scenario_file_is_named(tmp_path):
    f = tmp_path / 'bin.yaml'
    f.write_bytes(b'scenario: \xff\xfe\n')
    with pytest.raises(ScenarioError, match='bin.yaml: not a text file'):
        load_scenario(str(f))


def test_unknown_scenario_lists_the_known_ones():
    with pytest.raises(ScenarioError, match='paper'):
        load_scenario('no-such-scenario')


def test_cli_json_has_exactly_the_issue_keys(tmp_path, capsys):
    rc = main(['--batch', '--scenario', 'paper', '--duration', '6', '--json', '--out', str(tmp_path)])
    assert rc == 0
    obj = json.loads(capsys.readouterr().out)
    assert tuple(obj) == SUMMARY_KEYS
    assert obj['scenario'] == 'paper' and obj['duration'] == 6.0 and len(obj['saturation_time_s']) == 6
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert {k: summary[k] for k in SUMMARY_KEYS} == obj
    for name in ('manoeuvre_3d.png', 'disturbances.png', 'velocity_error.png', 'position_error.png',
                 'actuators.png', 'series.npz'):
        assert (tmp_path / name).stat().st_size > 1000


def test_cli_without_batch_runs_the_ros_node_suite(tmp_path):
    argv = ['--scenario', 'calm', '--duration', '2', '--json', '--no-progress', '--no-figures', '--no-bag',
            '--out', str(tmp_path)]
    proc = subprocess.run([sys.executable, '-m', 'auv_bringup.cli', *argv], capture_output=True, text=True,
                          timeout=240)
    assert proc.returncode == 0, proc.stderr
    obj = json.loads(proc.stdout)
    assert obj['ros']['mode'] == 'in-process' and obj['scenario'] == 'calm'
    assert set(SUMMARY_KEYS) <= set(obj)
    assert json.loads((tmp_path / 'summary.json').read_text())['scenario'] == 'calm'


def test_cli_without_batch_out_is_a_file_exits_2(tmp_path):
    target = tmp_path / 'a_file'
    target.write_text('x')
    proc = subprocess.run([sys.executable, '-m', 'auv_bringup.cli', '--duration', '1', '--no-progress',
                           '--no-bag', '--no-figures', '--out', str(target)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and '--out' in proc.stderr and str(target) in proc.stderr


@pytest.mark.parametrize('argv', [['--batch', '--scenario', 'nope'], ['--batch', '--seed', '-3'],
                                  ['--batch', '--duration', 'nan'], ['--batch', '--variant', 'x'],
                                  ['--batch', '--duration', '1e-9'], ['--batch', '--duration', '1e12']])
def test_cli_bad_input_exits_2_with_one_line(argv):
    proc = subprocess.run([sys.executable, '-m', 'auv_bringup.cli', *argv], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and 'error' in proc.stderr
