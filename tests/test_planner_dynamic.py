"""The dynamic stage (auv_planner/dynamic.py, issue 18): plans of the vehicle's own dynamics.

Reference behaviour, measured with this code (``python -m pytest tests/test_planner_dynamic.py``):
the paper's goal flown open loop on tau* alone by the plant ends 0.8 cm off the plan; the dive to
(-11, -8, 15) 0.6 m after 96 s.
"""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from auv_msgs_py import se3
from auv_planner import dynamic
from auv_planner.collocation import ACTUATED, cached_nlp, guess_vector, mesh_intervals
from auv_planner.dynamic_guesses import forward_sampler, rollout
from auv_planner.dynamic_trajectory import DynamicTrajectory, feasibility_residual
from auv_planner.planner import PlanInputError, PlanRefused, default_limits, default_model, plan
from auv_sim.plant import Plant

pytestmark = pytest.mark.slow          # each dynamic plan is an IPOPT solve of 1-10 s


def _goal(xyz, rpy_deg=(0.0, 0.0, 0.0)):
    return se3.make_pose(se3.rpy_to_rotmat(np.radians(rpy_deg)), np.asarray(xyz, dtype=float))


@pytest.fixture(scope='module')
def paper_plan():
    return plan(gd=_goal([20.0, 0.0, 0.0]), stage='dynamic')


@pytest.fixture(scope='module')
def dive_plan():
    # a goal behind, below and to the side: the kinematic plan reverses and pitches beyond what M holds
    return plan(gd=_goal([-11.0, -8.0, 15.0]), stage='dynamic')


def test_the_plan_asks_for_no_unactuated_force_and_stays_within_the_share_of_the_limits(paper_plan, dive_plan):
    limits = default_limits('underactuated')
    for p in (paper_plan, dive_plan):
        assert p.stage == 'dynamic' and p.answer == 'planned' and p.changes == []
        tr = p.trajectory
        tau = tr.tau_star(np.linspace(0.0, tr.T_f, 2001))
        assert np.all(tau[:, [1, 2, 3]] == 0.0)             # Y = Z = K = 0 exactly: the feed-forward is tau*
        share = dynamic.DEFAULTS['force_share'] * np.asarray(limits.tau_max)
        assert np.all(np.abs(tau[:, [0, 4, 5]]) <= share[[0, 4, 5]] + 1e-6)
        # between the collocation points the motion needs at most this much Y, Z or K (the 2.5 s mesh)
        assert p.feasibility_residual < 1.0
        assert p.to_dict()['feasibility_residual'] == p.feasibility_residual


def test_from_rest_at_the_start_to_rest_at_the_goal_position_and_heading(dive_plan):
    tr = dive_plan.trajectory
    g0, V0, _ = tr.sample(0.0)
    g1, V1, _ = tr.sample(tr.T_f)
    assert np.allclose(g0, np.eye(4), atol=1e-8) and np.allclose(V0, 0.0, atol=1e-8)
    assert np.linalg.norm(g1[:3, 3] - [-11.0, -8.0, 15.0]) < 1e-6
    assert abs(math.atan2(g1[1, 0], g1[0, 0])) < 1e-6          # heading north, nose forward
    assert np.allclose(V1[[0, 1, 3, 4, 5]], 0.0, atol=1e-6)     # heave free (positively buoyant, no Z force)
    # after T_f the reference rests at the end pose (the hold's business)
    g2, V2, Vd2 = tr.sample(tr.T_f + 5.0)
    assert np.allclose(g2, g1) and not V2.any() and not Vd2.any()


def test_the_kinematic_plan_stays_the_first_stage(dive_plan):
    """The paper's extremal is still solved and checked as it is; its trajectory is kept."""
    kin = plan(gd=_goal([-11.0, -8.0, 15.0]), stage='kinematic')
    assert dive_plan.cost == kin.cost and np.array_equal(dive_plan.costate0, kin.costate0)
    assert dive_plan.kinematic_trajectory.T_f == kin.trajectory.T_f
    assert kin.answer == 'unchecked' and kin.stage == 'kinematic'
    # the kinematic plan needs Y, Z, K the vehicle does not have; the dynamic plan does not
    assert kin.feasibility_residual > 10.0 * dive_plan.feasibility_residual


@pytest.mark.parametrize('which, bound_m', [('paper', 0.05), ('dive', 1.0)])
def test_the_plant_flies_the_plan_open_loop_on_tau_star_alone(which, bound_m, paper_plan, dive_plan):
    """No feedback at all: the plant (its own RK integrator at 0.01 s) under tau*(t) follows the plan.
    Measured: 0.010 m max over the paper's 21.6 s, 0.65 m over the dive's 96.5 s."""
    p = paper_plan if which == 'paper' else dive_plan
    tr = p.trajectory
    plant = Plant(model=default_model(), limits=default_limits('underactuated'), dt=0.01)
    worst = 0.0
    for k in range(int(round(tr.T_f / 0.01))):
        t = k * 0.01
        res = plant.step(tr.tau_star(t + 0.005))
        assert not res.saturated.any()
        g, _, _ = tr.sample(t + 0.01)
        worst = max(worst, float(np.linalg.norm(plant.g[:3, 3] - g[:3, 3])))
    assert worst < bound_m


def test_the_feasibility_residual_measures_the_unactuated_force():
    """A kinematic-plan-like motion (the rollout's states with the force knocked off by 1 N in sway's
    place) shows up in the residual; the solved plan's is far below it."""
    p = plan(gd=_goal([20.0, 0.0, 0.0]), stage='dynamic')
    tr = p.trajectory
    pts = tr._pts.copy()
    # a constant sway velocity offset needs sway force the plan does not apply
    pts[:, :, 8] += 0.1
    bad = DynamicTrajectory(tr.model, tr.limits, tr.margin, tr.T_f, tr._tau,
                            np.vstack([pts[:, 0], tr._end[None]]), pts[:, 1:])
    assert feasibility_residual(bad)['max_unactuated'] > 5.0 * p.feasibility_residual


def test_a_goal_roll_the_vehicle_cannot_hold_is_adjusted_and_says_so():
    p = plan(gd=_goal([15.0, 5.0, 2.0], (30.0, 0.0, 0.0)), stage='dynamic')
    assert p.answer == 'adjusted'
    assert len(p.changes) == 1 and p.changes[0].startswith("roll: the goal's 30 deg is not held")
    d = p.to_dict()
    assert d['answer'] == 'adjusted' and d['changes'] == p.changes


def test_a_terminal_pitch_beyond_the_moment_budget_is_capped():
    model, limits = default_model(), default_limits('underactuated')
    bound = dynamic.hold_pitch_bound(model, limits, 0.9 * dynamic.DEFAULTS['force_share'])
    p = plan(gd=_goal([20.0, 0.0, 0.0]), stage='dynamic', terminal_pitch=math.radians(60.0))
    assert p.answer == 'adjusted' and p.changes[0].startswith('pitch: 60 deg capped at')
    g1, _, _ = p.trajectory.sample(p.trajectory.T_f)
    assert abs(math.asin(-g1[2, 0]) - bound) < 1e-5


def test_no_feasible_plan_is_a_refusal_naming_the_goal_and_what_was_tried():
    limits = default_limits('underactuated')
    weak = type(limits)(tau_max=np.asarray(limits.tau_max) * 0.02, actuated=limits.actuated)
    with pytest.raises(PlanRefused) as info:
        plan(gd=_goal([20.0, 0.0, 8.0]), stage='dynamic', limits=weak,
             dynamic_options={'max_iter': 15, 'retries': 0})
    msg = str(info.value)
    assert msg.startswith('dynamic stage: no feasible plan to [20.0, 0.0, 8.0]') and 'T=' in msg
    assert info.value.plan.answer == 'refused' and info.value.plan.converged


@pytest.mark.parametrize('ahead_m', [1.0, 3.0])
def test_a_goal_a_few_metres_ahead_is_planned_with_a_loop_first(ahead_m):
    # From rest the 7 N of buoyancy lifts the vehicle at once and only speed brings it back down: 0.5-3 m
    # straight ahead every direct horizon is infeasible (IPOPT: Infeasible_Problem_Detected, six attempts,
    # measured before the loop guess), a full turn first gives the room to build it.
    p = plan(gd=_goal([ahead_m, 0.0, 0.0]), stage='dynamic', time_law='rest-to-rest', margin=0.5)
    assert p.answer == 'planned' and p.dynamic.guess == 'loop'
    assert p.feasibility_residual < 1.0
    g, _, _ = p.trajectory.sample(p.trajectory.T_f)
    assert np.linalg.norm(g[:3, 3] - [ahead_m, 0.0, 0.0]) < 1e-6


def test_a_goal_beyond_the_horizon_limit_is_refused_at_once_naming_it():
    # 2 km: the kinematic plan's 1459 s (0.5 of the limits, rest to rest) is beyond max_horizon_s; before the
    # limit the guess's rollout and a 9 s mesh took 40 s and ignored max_time
    with pytest.raises(PlanRefused) as info:
        plan(gd=_goal([2000.0, 0.0, 0.0]), stage='dynamic', time_law='rest-to-rest', margin=0.5)
    assert 'kinematic T=1458.8 s: beyond max_horizon_s=1200 s' in str(info.value)
    assert 'T=' in str(info.value) and 'Solve' not in str(info.value)      # no NLP was solved


def test_the_deadline_stops_an_ipopt_solve_in_progress():
    # max_time inside an attempt: the NLP's iteration callback stops IPOPT once perf_counter() passes the
    # deadline it holds (User_Requested_Stop, reported as 'stopped at the deadline'), and never without one
    import time
    model, limits = default_model(), default_limits('underactuated')
    tmax = 0.75 * np.asarray(limits.tau_max)[list(ACTUATED)]
    opts, gd = dict(dynamic.DEFAULTS), _goal([20.0, 0.0, 0.0])
    sample, T = forward_sampler(model, tmax, np.eye(4), gd, opts)
    n = mesh_intervals(T, opts['interval_s'])
    nlp = cached_nlp(model, tmax, n, opts, False)
    x0 = guess_vector(nlp, rollout(model, tmax, np.eye(4), sample, T), T)
    p = np.concatenate([np.zeros(3), [0.0, 0.0, 0.0, 1.0], [20.0, 0.0, 0.0], [1.0, 0.0, 0.0, T / n], np.zeros(6)])
    call = {'x0': x0, 'p': p, 'lbx': nlp.lbx, 'ubx': nlp.ubx, 'lbg': nlp.lbg, 'ubg': nlp.ubg}
    with nlp.lock:
        nlp.stop.deadline = time.perf_counter() - 1.0
        nlp.solver(**call)
        stopped = nlp.solver.stats()
        nlp.stop.deadline = None
        nlp.solver(**call)
        free = nlp.solver.stats()
    assert stopped['return_status'] == 'User_Requested_Stop' and stopped['iter_count'] == 0
    assert free['return_status'] != 'User_Requested_Stop' and free['iter_count'] > 0


def test_bad_stage_input_is_one_line():
    with pytest.raises(PlanInputError, match=r"^stage: unknown name 'warp'"):
        plan(gd=_goal([20.0, 0.0, 0.0]), stage='warp')
    with pytest.raises(PlanInputError, match=r"^terminal_pitch: must be None, 'hold' or a number"):
        plan(gd=_goal([20.0, 0.0, 0.0]), stage='dynamic', terminal_pitch=float('nan'))


def test_the_fully_actuated_vehicle_keeps_its_kinematic_plan():
    p = plan(gd=_goal([20.0, 0.0, 0.0]), actuation='full', stage='dynamic')
    assert p.stage == 'kinematic' and p.answer == 'planned' and p.dynamic is None


def test_auv_plan_reports_the_answer_the_residual_and_the_solve_time():
    out = subprocess.run([sys.executable, '-m', 'auv_planner.cli', '--goal-xyz', '20', '0', '0', '--goal-rpy-deg',
                          '30', '0', '0', '--stage', 'dynamic', '--json'], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout.strip().splitlines()[-1])
    assert d['stage'] == 'dynamic' and d['answer'] == 'adjusted' and d['changes'][0].startswith('roll:')
    for key in ('feasibility_residual', 'T_f', 'kinematic_T_f', 'energy', 'dynamic_solve_time_s'):
        assert isinstance(d[key], float) and math.isfinite(d[key]) and d[key] > 0.0, key
    assert d['feasibility_residual'] < 1.0
    bad = subprocess.run([sys.executable, '-m', 'auv_planner.cli', '--goal-xyz', '20', '0', '0', '--goal-rpy-deg',
                          '0', '0', '0', '--terminal-pitch-deg', 'inf'], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and bad.stderr.strip().splitlines() == [
        'auv-plan: bad input: --terminal-pitch-deg: must be finite, got [inf]']


def test_a_scenario_names_its_stage_and_a_bad_one_is_refused_in_one_line(tmp_path):
    from auv_bringup.scenario_fields import ScenarioError
    from auv_bringup.scenarios import load_scenario
    base = (load_scenario('calm').source)
    text = open(base).read().replace('    limit_fraction: 0.5', '    limit_fraction: 0.5\n    stage: kinematic')
    good = tmp_path / 'good.yaml'
    good.write_text(text)
    assert load_scenario(str(good)).planner['stage'] == 'kinematic'
    assert load_scenario('calm').planner['stage'] == 'dynamic'          # the default
    bad = tmp_path / 'bad.yaml'
    bad.write_text(text.replace('stage: kinematic', 'stage: warp'))
    with pytest.raises(ScenarioError, match=r"planner.stage must be 'kinematic' or 'dynamic', got 'warp'"):
        load_scenario(str(bad))


def test_a_cancel_stops_ipopt_mid_solve_and_no_further_attempt_starts(dive_plan):
    """A node that is stopping (or a newer goal) must not be left inside IPOPT: the iteration callback reads the
    cancel too (a launched planner_node stopped while planning aborted in its worker thread without it)."""
    import threading
    import time
    kin = plan(gd=_goal([-11.0, -8.0, 15.0]), stage='kinematic')      # dive_plan: its NLP is built already
    model, limits = default_model(), default_limits('underactuated')
    ev = threading.Event()
    threading.Timer(0.3, ev.set).start()
    t0 = time.perf_counter()
    with pytest.raises(dynamic.DynamicStageError) as err:
        dynamic.solve_dynamic(np.eye(4), _goal([-11.0, -8.0, 15.0]), model, limits, 1.0, kinematic=kin.trajectory,
                              cancel=ev.is_set)
    assert time.perf_counter() - t0 < 0.3 + 1.0                  # one IPOPT iteration after the cancel, not a solve
    assert 'cancelled' in err.value.tried and err.value.tried.count(':') == 1      # the one attempt, stopped
