"""The auv-plan command: JSON keys, exit statuses, one-line errors naming the input, --out."""

import json
import subprocess
import sys

import numpy as np
import pytest

from auv_planner import cli
from auv_planner.planner import PlanningError

KEYS = ('converged', 'cost', 'residual_norm', 'euler_error', 'costate0', 'iterations', 'local_optima_seen',
        'solve_time_s', 'T_f', 'time_law', 'tau_peak', 'tau_limit', 'tau_unactuated_peak', 'casimir_drift',
        'energy_drift')


def test_json_on_paper_goal(capsys):
    assert cli.main(['--goal-xyz', '20', '0', '0', '--goal-rpy-deg', '0', '0', '0', '--stage', 'kinematic',
                     '--json']) == 0
    d = json.loads(capsys.readouterr().out)
    for k in KEYS:
        assert k in d, k
    assert d['converged'] is True and d['cost'] == pytest.approx(400.0, rel=1e-12)
    assert len(d['costate0']) == 6 and len(d['tau_peak']) == 6 and len(d['tau_limit']) == 6
    assert d['residual_norm'] <= 1e-9 and d['time_law'] == 'uniform'


def test_turning_goal_rest_to_rest_and_out(tmp_path, capsys):
    out = tmp_path / 'plan.npz'
    rc = cli.main(['--goal-xyz', '5', '10', '2', '--goal-rpy-deg', '0', '10', '90', '--time-law', 'rest-to-rest',
                   '--integrator', 'paper', '--steps', '96', '--stage', 'kinematic', '--json', '--out', str(out)])
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert d['time_law'] == 'rest-to-rest' and d['integrator'] == 'paper' and d['steps'] == 96
    z = np.load(out)
    assert z['g_star'].shape == (501, 4, 4) and z['V_star'].shape == (501, 6)
    assert np.allclose(z['V_star'][0], 0.0) and np.allclose(z['V_star'][-1], 0.0)
    assert json.loads(str(z['summary_json']))['cost'] == pytest.approx(d['cost'])


def test_human_output(capsys):
    assert cli.main(['--goal-xyz', '10', '0', '0', '--goal-rpy-deg', '0', '0', '30', '--actuation', 'full']) == 0
    out = capsys.readouterr().out
    assert 'cost J' in out and 'T_f' in out


@pytest.mark.parametrize('args,name', [
    (['--goal-xyz', '1', 'nan', '0', '--goal-rpy-deg', '0', '0', '0'], '--goal-xyz'),
    (['--goal-xyz', '1', '0', '0', '--goal-rpy-deg', '0', 'inf', '0'], '--goal-rpy-deg'),
    (['--goal-xyz', '1', '0', '0', '--goal-rpy-deg', '0', '0', '0', '--weights', '1', '1', '1', '1', '1', '0'],
     'weights'),
    (['--goal-xyz', '1', '0', '0', '--goal-rpy-deg', '0', '0', '0', '--steps', '0'], 'steps'),
    (['--goal-xyz', '1', '0', '0', '--goal-rpy-deg', '0', '0', '0', '--integrator', 'euler'], 'integrator'),
    (['--goal-xyz', '1', '0', '0', '--goal-rpy-deg', '0', '0', '0', '--time-law', 'fast'], 'time_law'),
    (['--goal-xyz', '1', '0', '0', '--goal-rpy-deg', '0', '0', '0', '--actuation', 'hover'], 'actuation'),
    (['--goal-xyz', '1', '0', '--goal-rpy-deg', '0', '0', '0'], '--goal-xyz'),
    (['--goal-rpy-deg', '0', '0', '0'], '--goal-xyz'),
    (['--goal-xyz', '1', '0', '0', '--goal-rpy-deg', '0', '0', '0', '--steps', 'ten'], '--steps'),
])
def test_bad_input_exit_2_one_line(args, name, capsys):
    with pytest.raises(SystemExit) as e:
        raise SystemExit(cli.main(args))
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and name in err, err


def test_no_plan_exit_3(monkeypatch, capsys):
    def fail(*a, **k):
        raise PlanningError('no start converged for goal xyz=[1.0, 0.0, 0.0]: best residual 1.0e-01 > tol 1.0e-10')
    monkeypatch.setattr(cli, 'plan', fail)
    assert cli.main(['--goal-xyz', '1', '0', '0', '--goal-rpy-deg', '0', '0', '0']) == 3
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'goal xyz' in err


def test_console_script_runs():
    r = subprocess.run([sys.executable, '-m', 'auv_planner.cli', '--goal-xyz', '0', '0', '0', '--goal-rpy-deg',
                        '0', '0', 'nan'], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and '--goal-rpy-deg' in r.stderr


def test_goal_equal_to_start_is_the_rest_plan(capsys):
    """Goal = start: converged, cost 0, costate0 0, T_f = 0, tau_peak = the hydrostatic force (was a
    TimeLawError traceback)."""
    from auv_sim.remus100 import Remus100
    assert cli.main(['--goal-xyz', '0', '0', '0', '--goal-rpy-deg', '0', '0', '0', '--json']) == 0
    d = json.loads(capsys.readouterr().out)
    assert d['converged'] is True and d['cost'] == 0.0 and d['costate0'] == [0.0] * 6 and d['T_f'] == 0.0
    hyd = np.abs(Remus100().tau_required(np.zeros((1, 6)), np.zeros((1, 6)), np.eye(3)[None])[0])
    assert np.allclose(d['tau_peak'], hyd, rtol=0, atol=1e-12) and d['tau_peak'][2] > 1.0


def test_rest_plan_holds_the_goal_for_every_t():
    from auv_msgs_py import se3
    from auv_planner.planner import plan
    g = se3.make_pose(se3.rpy_to_rotmat(np.radians([10.0, 20.0, 30.0])), np.array([3.0, 2.0, 1.0]))
    for law in ('uniform', 'rest-to-rest'):
        p = plan(g, g.copy(), time_law=law)
        assert p.cost == 0.0 and p.trajectory.T_f == 0.0 and p.residual_norm <= 1e-12
        for t in (-1.0, 0.0, 1e-9, 5.0):
            gs, V, Vd = p.trajectory.sample(t)
            assert np.allclose(gs, g, atol=1e-15) and not np.any(V) and not np.any(Vd)


@pytest.mark.parametrize('exc', [RuntimeError('boom\nsecond line'), FloatingPointError('x'), KeyError('k')])
def test_any_failure_is_one_line_exit_3(exc, monkeypatch, capsys):
    def fail(*a, **k):
        raise exc
    monkeypatch.setattr(cli, 'plan', fail)
    assert cli.main(['--goal-xyz', '1', '0', '0', '--goal-rpy-deg', '0', '0', '0']) == 3
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'goal xyz' in err and type(exc).__name__ in err


def test_time_law_error_becomes_planning_error(monkeypatch):
    from auv_planner import planner
    from auv_planner.time_law import TimeLawError

    class Boom:
        def __init__(self, *a, **k):
            raise TimeLawError('time law: no finite T_f keeps the forces within the limits')
    monkeypatch.setattr(planner, 'Trajectory', Boom)
    with pytest.raises(PlanningError, match='no finite T_f'):
        planner.plan(None, np.diag([1.0, 1.0, 1.0, 1.0]) + np.pad(np.ones((1, 1)), ((0, 3), (3, 0))))


@pytest.mark.parametrize('args,name', [
    (['--steps', '100000000'], 'steps'),
    (['--segments', '100000'], 'segments'),
    (['--start-xyz', '1e200', '0', '0'], 'g0'),
])
def test_out_of_range_sizes_exit_2(args, name, capsys):
    assert cli.main(['--goal-xyz', '1', '0', '0', '--goal-rpy-deg', '0', '0', '0'] + args) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and name in err, err


def test_closed_stdout_pipe_is_not_a_traceback():
    r = subprocess.run(f'{sys.executable} -m auv_planner.cli --goal-xyz 5 0 0 --goal-rpy-deg 0 0 0 | true',
                       shell=True, capture_output=True, text=True, timeout=120)
    assert 'Traceback' not in r.stderr, r.stderr
