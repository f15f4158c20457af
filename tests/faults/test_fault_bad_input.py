"""Issue 11, items 11 and 12: bad input that used to be accepted.

* ``auv-simulate --dt 1e-300`` (a traceback) and ``--dt 1e6`` (exit 0, velocities ~1e82): the step is
  bounded (``auv_sim.plant.DT_MIN``/``DT_MAX``, the same as ``sim_node``'s ``dt``), and a run that
  diverges is exit 1 naming the step, with nothing written (a previous ``--out`` stays as it was);
* a scenario without ``goal:`` flew silently to the start; ``plant_dt: 5``, ``model.scale: 1000``,
  ``planner.steps: 1`` were accepted by ``--batch`` but refused by the ROS nodes, whose failed start
  then left an empty bag: one validation (the nodes' own parameter specs) for every mode, before
  anything is written.
"""

from __future__ import annotations

import pytest
import yaml
from fault_helpers import BIN, one_line, run

from auv_bringup.scenarios import load_scenario

TAU = 't,X,Y,Z,K,M,N\n0,0,0,0,0,0,0\n'


@pytest.mark.parametrize('dt', ['1e-300', '1e6', '0', '-1', 'nan'])
def test_simulate_refuses_a_step_out_of_bounds_in_one_line(tmp_path, dt):
    (tmp_path / 'tau.csv').write_text(TAU)
    r = run([f'{BIN}/auv-simulate', '--tau', str(tmp_path / 'tau.csv'), '--duration', '1', '--dt', dt,
             '--out', str(tmp_path / 'o.csv')], 60)
    assert r.returncode == 2, r.stderr
    lines = one_line(r.stderr)
    assert len(lines) == 1 and '--dt' in lines[0] and 'Traceback' not in r.stderr, r.stderr
    assert not (tmp_path / 'o.csv').exists()


def test_simulate_divergence_is_exit_1_naming_the_step_and_keeps_the_previous_output(tmp_path):
    (tmp_path / 'tau.csv').write_text(TAU)
    out = tmp_path / 'o.csv'
    out.write_text('a previous run\n')
    # dt = 1 s is inside the bounds; a fast roll then blows the RK4 stages up within a few steps
    r = run([f'{BIN}/auv-simulate', '--tau', str(tmp_path / 'tau.csv'), '--duration', '20', '--dt', '1.0',
             '--init-nu', '0', '0', '0', '5', '0', '0', '--out', str(out)], 60)
    assert r.returncode == 1, r.stderr
    lines = one_line(r.stderr)
    assert len(lines) == 1 and 'diverged at step' in lines[0] and 'Traceback' not in r.stderr, r.stderr
    assert 'Warning' not in r.stderr
    assert out.read_text() == 'a previous run\n'
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith('.')] == []


def _scenario_file(tmp_path, change: dict, drop: str | None = None):
    doc = load_scenario('calm').to_dict()
    doc.update(change)
    doc.setdefault('duration', 2.0)
    doc['duration'] = max(doc['duration'], 2.0) if 'plant_dt' not in change else 20.0
    if drop:
        doc.pop(drop)
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump({'scenario': doc}))
    return path


BAD = [
    ({}, 'goal', 'goal is required'),
    ({'plant_dt': 5.0, 'control_dt': 5.0}, None, 'plant_dt'),
    ({'model': {'scale': 1000.0, 'seed': None}}, None, 'model.scale'),
    ({'seed': 2 ** 40}, None, 'seed'),
    ({'planner': {'weights': [1.0] * 6, 'steps': 1, 'integrator': None, 'time_law': 'rest-to-rest',
                  'limit_fraction': 0.5}}, None, 'planner.steps'),
    ({'goal': {'xyz': [2e6, 0.0, 0.0], 'rpy_deg': [0.0, 0.0, 0.0]}}, None, 'goal.xyz'),
]


@pytest.mark.parametrize('change,drop,needle', BAD)
def test_a_bad_scenario_is_refused_alike_by_every_mode_before_anything_is_written(tmp_path, capsys, change,
                                                                                   drop, needle):
    from auv_bringup.cli import main
    path = _scenario_file(tmp_path, change, drop)
    outs = {}
    for mode in (['--batch'], [], ['--processes']):
        out = tmp_path / ('out' + '-'.join(mode))
        outs[tuple(mode)] = out
        code = main([*mode, '--scenario', str(path), '--out', str(out), '--no-figures']
                    + ([] if mode == ['--batch'] else ['--no-progress']))
        err = capsys.readouterr().err
        assert code == 2, (mode, err)
        lines = one_line(err)
        assert len(lines) == 1 and needle in lines[0] and str(path) in lines[0], (mode, err)
        assert not out.exists(), f'{mode}: {out} was created for a refused scenario'


def test_a_bad_scenario_in_the_ros_mode_console_script(tmp_path):
    path = _scenario_file(tmp_path, {'plant_dt': 5.0, 'control_dt': 5.0})
    r = run([f'{BIN}/auv-mission', '--scenario', str(path), '--out', str(tmp_path / 'out'), '--no-progress'], 90)
    assert r.returncode == 2 and len(one_line(r.stderr)) == 1 and 'plant_dt' in r.stderr, r.stderr
    assert not (tmp_path / 'out').exists()
