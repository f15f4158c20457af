"""The dynamic stage planned for the steady disturbance (issue 18): what a vehicle trimmed at the start knows.

The paper's constant disturbances (1 N surge, 1 N sway, 5 N heave, body frame) take five sevenths of the
7 N of buoyancy a calm-water plan spends to climb and fights nose down where it is slow; planned for them,
the unactuated rows balance with ``d0`` instead of zero (``auv_planner.dynamic``, docs/DYNAMIC_STAGE.md).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from auv_msgs_py import se3
from auv_planner import dynamic
from auv_planner.dynamic_trajectory import DynamicTrajectory, feasibility_residual
from auv_planner.planner import PlanInputError, default_limits, default_model, plan
from auv_sim.disturbances import DisturbanceConfig, Disturbances
from auv_sim.plant import Plant

pytestmark = pytest.mark.slow          # each dynamic plan is an IPOPT solve of 1-15 s

PAPER_D0 = [1.0, 1.0, 5.0, 0.0, 0.0, 0.0]


def _goal(xyz, rpy_deg=(0.0, 0.0, 0.0)):
    return se3.make_pose(se3.rpy_to_rotmat(np.radians(rpy_deg)), np.asarray(xyz, dtype=float))


@pytest.fixture(scope='module')
def climb_plans():
    # a climbing goal: the calm plan spends the buoyancy the paper's 5 N of heave disturbance takes away
    gd = _goal([2.0, 17.2, -17.2])
    return (plan(gd=gd, time_law='rest-to-rest', margin=0.45, stage='dynamic', steady_disturbance=PAPER_D0),
            plan(gd=gd, time_law='rest-to-rest', margin=0.45, stage='dynamic'))


def _constant_only(d0):
    return DisturbanceConfig.from_dict({'constant': {'enabled': True, 'value': list(d0)}}, name='constant')


def test_the_plan_balances_its_unactuated_rows_with_the_steady_disturbance(climb_plans):
    p, calm = climb_plans
    tr = p.trajectory
    assert p.answer == 'planned' and p.changes == [] and tr.steady_disturbance.tolist() == PAPER_D0
    tau = tr.tau_star(np.linspace(0.0, tr.T_f, 2001))
    assert np.all(tau[:, [1, 2, 3]] == 0.0)                     # still no Y, Z, K from the actuators
    # measured against tau* + d0 between the collocation points: 1.24 N here (the calm plan's 0.35 N; the 2.5 s mesh)
    assert p.feasibility_residual < 1.5
    # the same motion read as a calm-water plan needs the 5 N of heave (and the 1 N of sway) from nowhere
    as_calm = DynamicTrajectory(tr.model, tr.limits, tr.margin, tr.T_f, tr._tau,
                                np.vstack([tr._pts[:, 0], tr._end[None]]), tr._pts[:, 1:])
    assert feasibility_residual(as_calm)['max_unactuated'] > 4.0
    # V*' is the model's acceleration under tau* + d0: the feed-forward M V*' - N - d0 is tau*
    g, V, Vd = tr.sample_many(np.linspace(1.0, tr.T_f - 1.0, 50))
    req = tr.model.tau_required(V, Vd, g[:, :3, :3])
    assert np.abs(req - tr.tau_star(np.linspace(1.0, tr.T_f - 1.0, 50)) - np.asarray(PAPER_D0)).max() < 1e-9
    assert p.to_dict()['steady_disturbance'] == PAPER_D0 and calm.to_dict()['steady_disturbance'] == [0.0] * 6


def test_the_plant_under_that_disturbance_flies_the_plan_open_loop_and_not_the_calm_one(climb_plans):
    """No feedback: tau*(t) alone, the plant under the constant 1, 1, 5 N.  Measured 0.42 m at most over the
    plan's 99 s; the calm-water plan under the same force 36 m."""
    limits, model = default_limits('underactuated'), default_model()
    worst = {}
    for name, p in zip(('steady', 'calm'), climb_plans):
        tr = p.trajectory
        plant = Plant(model=model, limits=limits, disturbances=Disturbances(_constant_only(PAPER_D0), seed=0, dt=0.01),
                      dt=0.01)
        err = 0.0
        for k in range(int(round(tr.T_f / 0.01))):
            t = k * 0.01
            plant.step(tr.tau_star(t + 0.005))
            err = max(err, float(np.linalg.norm(plant.g[:3, 3] - tr.sample(t + 0.01)[0][:3, 3])))
        worst[name] = err
    assert worst['steady'] < 1.0 and worst['calm'] > 5.0, worst


def test_a_steady_disturbance_no_plan_answers_falls_back_to_calm_water_and_says_so():
    gd = _goal([4.606, -12.92, 4.123])
    p = plan(gd=gd, time_law='rest-to-rest', margin=0.45, stage='dynamic', steady_disturbance=[2, 2, 10, 0, 0, 0],
             terminal_pitch='hold')
    assert p.answer == 'adjusted' and p.stage == 'dynamic'
    assert len(p.changes) == 1
    assert p.changes[0].startswith('steady disturbance: none of [2.0, 2.0, 10.0, 0.0, 0.0, 0.0]')
    # the calm-water plan, which the stage as first shipped found for every goal: the cheapest arrival pitch
    assert p.changes[0].endswith('planned for calm water, with the cheapest arrival pitch')
    assert not p.trajectory.steady_disturbance.any() and p.to_dict()['terminal_pitch_deg'] is None
    huge = plan(gd=gd, time_law='rest-to-rest', margin=0.45, stage='dynamic', steady_disturbance=[1e6, 0, 0, 0, 0, 0])
    assert huge.answer == 'adjusted' and 'ten times the largest actuator limit' in huge.changes[0]


@pytest.mark.parametrize('value, match', [
    ([1.0, 2.0], r'steady_disturbance: must be 6 finite numbers .* got \[1.0, 2.0\]'),
    ([1.0, 1.0, math.nan, 0.0, 0.0, 0.0], r'steady_disturbance: must be 6 finite numbers .* got \[1.0, 1.0, nan'),
    ('paper', r"steady_disturbance: must be 6 numbers \(X, Y, Z, K, M, N\) \[N, N m\], got 'paper'"),
    ([True, 0, 0, 0, 0, 0], r'steady_disturbance: must be 6 numbers'),
])
def test_bad_steady_disturbance_is_one_line_naming_it(value, match):
    with pytest.raises(PlanInputError, match=match):
        plan(gd=_goal([20.0, 0.0, 0.0]), stage='dynamic', steady_disturbance=value)


def test_auv_plan_takes_and_reports_the_steady_disturbance():
    cmd = [sys.executable, '-m', 'auv_planner.cli', '--goal-xyz', '20', '0', '0', '--goal-rpy-deg', '0', '0', '0']
    out = subprocess.run(cmd + ['--steady-disturbance', '1', '1', '5', '0', '0', '0', '--json'],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout.strip().splitlines()[-1])
    assert d['steady_disturbance'] == PAPER_D0 and d['answer'] == 'planned' and d['feasibility_residual'] < 1.0
    bad = subprocess.run(cmd + ['--steady-disturbance', '1', '1', '5', '0', '0', 'inf'],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and bad.stderr.strip().splitlines() == [
        'auv-plan: bad input: --steady-disturbance: must be finite, got [1.0, 1.0, 5.0, 0.0, 0.0, inf]']


def test_a_scenario_resolves_its_steady_disturbance_and_refuses_a_bad_one(tmp_path):
    from auv_bringup.scenario_fields import ScenarioError
    from auv_bringup.scenarios import load_scenario
    paper = load_scenario('paper')
    assert paper.planner['steady_disturbance'] == 'expected'                 # the default
    assert paper.planned_disturbance().tolist() == PAPER_D0                   # the constant parts of the paper's
    assert not load_scenario('calm').planned_disturbance().any()              # no disturbances: zeros
    d = paper.to_dict()
    for value, want in (('none', None), ([0.0, 0.0, 4.0, 0.0, 0.0, 0.0], [0.0, 0.0, 4.0, 0.0, 0.0, 0.0])):
        d['planner'] = dict(d['planner'], steady_disturbance=value)
        sc = paper.with_changes(planner=d['planner'])
        got = sc.planned_disturbance()
        assert (got is None) if want is None else got.tolist() == want
    import yaml
    for value, match in (('mean', r"planner.steady_disturbance must be 'expected', 'none' or 6 numbers"),
                         ([1, 2, 3], r'planner.steady_disturbance')):
        d['planner'] = dict(d['planner'], steady_disturbance=value)
        path = tmp_path / 'bad.yaml'
        path.write_text(yaml.safe_dump({'scenario': d}))
        with pytest.raises(ScenarioError, match=match):
            load_scenario(str(path))


def test_a_campaign_plans_once_per_goal_and_steady_disturbance():
    """``expected`` follows a row's disturbance scale: the dynamic stage's plan is one per (goal, scale);
    the kinematic plan, which does not use it, stays one per goal."""
    from auv_bringup.campaign import campaign_from_dict
    c = campaign_from_dict({'name': 'k', 'scenario': 'paper', 'duration': 1.0, 'samples': 1,
                            'grid': {'variant': ['dynamic-plan', 'kinematic-plan', 'dynamic-calm-plan'],
                                     'disturbance_scale': [1.0, 2.0]}})
    keys = {}
    for r in c.rows():
        keys.setdefault(r['variant'], set()).add(c.plan_key(r))
    assert len(keys['dynamic-plan']) == 2 and len(keys['kinematic-plan']) == 1 and len(keys['dynamic-calm-plan']) == 1
    r2 = next(r for r in c.rows() if r['variant'] == 'dynamic-plan' and r['disturbance_scale'] == 2.0)
    assert c.scenario_of(r2).planned_disturbance().tolist() == [2.0, 2.0, 10.0, 0.0, 0.0, 0.0]


def test_arriving_for_the_hold_ends_at_the_keepers_tilt_within_the_plans_share():
    from auv_sim.steady_state import best_hold
    model, limits = default_model(), default_limits('underactuated')
    p = plan(gd=_goal([20.0, 0.0, 0.0]), time_law='rest-to-rest', margin=0.45, stage='dynamic',
             steady_disturbance=PAPER_D0, terminal_pitch='hold')
    assert p.answer == 'planned' and p.changes == []
    g1 = p.trajectory.sample(p.trajectory.T_f)[0]
    pitch = math.asin(-g1[2, 0])
    # the keeper's hover under the paper's constant parts: -48.06 deg, nose down (hand check: cos(theta) =
    # d_Z / (B - W) = 5 / 7 gives 44.4 deg; the 1 N of surge and sway move it); the plan's share holds 33.7 deg
    sol = best_hold(model, limits, np.asarray(PAPER_D0), nose='down')
    assert sol.mode == 'hover' and math.degrees(sol.pitch) == pytest.approx(-48.06, abs=0.05)
    bound = dynamic.hold_pitch_bound(model, limits, 0.9 * dynamic.DEFAULTS['force_share'])
    assert pitch == pytest.approx(-(bound - 1e-3), abs=1e-6) and math.degrees(bound) == pytest.approx(33.8, abs=0.1)
    assert p.to_dict()['terminal_pitch_deg'] == pytest.approx(math.degrees(pitch), abs=1e-6)
    with pytest.raises(PlanInputError, match=r"terminal_pitch: must be None, 'hold' or a number of radians"):
        plan(gd=_goal([20.0, 0.0, 0.0]), stage='dynamic', terminal_pitch='down')
    both = subprocess.run([sys.executable, '-m', 'auv_planner.cli', '--goal-xyz', '20', '0', '0', '--goal-rpy-deg',
                           '0', '0', '0', '--terminal-pitch', 'hold', '--terminal-pitch-deg', '-20'],
                          capture_output=True, text=True, timeout=300)
    assert both.returncode == 2 and both.stderr.strip().splitlines() == [
        'auv-plan: bad input: --terminal-pitch hold and --terminal-pitch-deg -20: give one of them']


def test_a_scenario_arrives_for_the_hold_by_default_and_refuses_a_bad_terminal_pitch(tmp_path):
    import yaml

    from auv_bringup.scenario_fields import ScenarioError
    from auv_bringup.scenarios import load_scenario
    d = load_scenario('paper').to_dict()
    assert d['planner']['terminal_pitch'] == 'hold'
    d['planner'] = dict(d['planner'], terminal_pitch='up')
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump({'scenario': d}))
    with pytest.raises(ScenarioError, match=r"planner.terminal_pitch must be 'hold' or 'free', got 'up'"):
        load_scenario(str(path))
