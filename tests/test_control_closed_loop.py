"""The paper's closed loop without ROS (batch runner): issue 5's "Done when" list.

Runs are kept short (20-45 s of simulated time) and plans are made once per module.
"""

import numpy as np
import pytest

from auv_bringup.batch import make_plan, run_scenario
from auv_bringup.run_config import VARIANTS
from auv_bringup.scenarios import load_scenario
from auv_sim.actuators import ActuatorLimits
from auv_sim.remus100 import Remus100

# Unlimited actuators: the control law's own properties, free of the REMUS thruster sizing.
BIG = ActuatorLimits(tau_max=np.full(6, 1e4), actuated=np.ones(6, dtype=bool), mode='full')


@pytest.fixture(scope='module')
def plans():
    out = {}
    for name in ('calm', 'paper', 'paper-full'):
        sc = load_scenario(name)
        out[name] = (sc, make_plan(sc, {'stage': 'kinematic'}))     # the paper's plan (issue 5's list)
    return out


def _pos_err(S):
    return np.linalg.norm(S['g'][:, :3, 3] - S['g_star'][:, :3, 3], axis=1)


def test_fully_actuated_perfect_model_tracks_to_numerical_noise(plans):
    # The only error left is the zero-order hold of the command over a control step; with the
    # step-average feed-forward it is second order in the step (measured ratio ~25 for 5x the step).
    sc, plan = plans['calm']
    errs = {}
    for control_dt in (0.01, 0.05):
        run = sc.with_changes(actuation='full', duration=45.0, control_dt=control_dt)
        for guidance in ('pose-full', 'paper'):
            S = run_scenario(run, plan_result=plan, limits=BIG, controller={'guidance': guidance}).series
            errs[control_dt, guidance] = (_pos_err(S).max(), np.linalg.norm(S['nu'] - S['V_star'], axis=1).max())
            assert np.abs(S['d_hat']).max() < 1e-5     # the observer sees no disturbance
    for guidance in ('pose-full', 'paper'):
        pos, vel = errs[0.01, guidance]
        assert pos < 2e-6 and vel < 1e-6           # metres and m/s, over a 20 m manoeuvre and the hold
        pos5, _ = errs[0.05, guidance]
        assert pos5 < 3e-5 and 10.0 < pos5 / pos < 40.0


def test_underactuated_perfect_model_stays_within_the_unactuated_bound(plans):
    # The plan needs 7 N of heave (the net buoyancy) that X, M, N cannot give.  Bound: the distance
    # the vehicle drifts while the unactuated tau* acts uncompensated at its drag-limited speed,
    # B = int |(sqrt(|tau*_Y| / |Yvv|), sqrt(|tau*_Z| / |Zww|))| dt.
    sc, plan = plans['calm']
    tr = plan.trajectory
    sc = sc.with_changes(duration=float(np.ceil(tr.T_f)))
    p = Remus100().params
    t = np.linspace(0.0, tr.T_f, 2001)
    tau = tr.tau_star(t)
    assert tr.tau_unactuated_peak[2] > 1.0
    B = np.trapezoid(np.hypot(np.sqrt(np.abs(tau[:, 1]) / abs(p.Yvv)), np.sqrt(np.abs(tau[:, 2]) / abs(p.Zww))), t)
    literal = _pos_err(run_scenario(sc, plan_result=plan, controller={'guidance': 'paper'}).series).max()
    guided = _pos_err(run_scenario(sc, plan_result=plan).series).max()
    assert 0.5 * B < literal <= B              # without pose feedback the drift nearly reaches the bound
    assert guided <= 0.2 * B                   # the guidance layer holds the error well inside it


def test_paper_disturbances_fully_actuated_velocity_error_obeys_the_lyapunov_bound(plans):
    # M e' = -k3 e + (d - d_hat) (paper (22)-(23)).  With k3 >= kappa M the M-norm of e is ultimately
    # below max |d - d_hat|_{M^-1} / kappa, whatever the disturbance's shape.
    sc, plan = plans['paper-full']
    sc = sc.with_changes(duration=40.0)
    r = run_scenario(sc, plan_result=plan, limits=BIG, controller={'guidance': 'paper'})
    S, cfg = r.series, r.config
    M = Remus100().M
    k3 = np.diag(np.broadcast_to(np.asarray(cfg.k3, dtype=float), (6,)))
    L = np.linalg.cholesky(M)
    Li = np.linalg.inv(L)
    kappa = np.linalg.eigvalsh(Li @ k3 @ Li.T).min()
    e = S['nu'] - S['V_star']
    e_M = np.sqrt(np.einsum('ki,ij,kj->k', e, M, e))
    # d_hat at sample k acts over the interval that d at sample k + 1 describes.
    dt = S['d_hat'][:-1] - S['d'][1:]
    dt_Minv = np.sqrt(np.einsum('ki,ij,kj->k', dt, np.linalg.inv(M), dt))
    after = S['t'] >= 5.0
    assert e_M[after].max() <= dt_Minv.max() / kappa
    assert np.linalg.norm(e, axis=1)[after].max() < 0.2          # and bounded in plain terms


def test_ablation_without_observer_errors_are_clearly_larger(plans):
    sc, plan = plans['paper-full']
    sc = sc.with_changes(duration=40.0)
    on = run_scenario(sc, plan_result=plan).metrics
    off = run_scenario(sc, plan_result=plan, variant='no-observer').metrics
    assert off['rms_velocity_error'] > 1.8 * on['rms_velocity_error']
    assert off['rms_reference_tracking_error'] > 2.5 * on['rms_reference_tracking_error']
    assert off['max_position_error_m'] > 1.2 * on['max_position_error_m']
    sc_u, plan_u = plans['paper']
    sc_u = sc_u.with_changes(duration=40.0)
    on_u = run_scenario(sc_u, plan_result=plan_u).metrics
    lit_u = run_scenario(sc_u, plan_result=plan_u, variant='no-pose-feedback').metrics
    assert lit_u['max_position_error_m'] > 3.0 * on_u['max_position_error_m']


@pytest.mark.parametrize('model_seed', [None, 3])
def test_twenty_percent_model_mismatch_observer_still_holds_the_error(plans, model_seed):
    sc, plan = plans['paper-full']
    sc = sc.with_changes(duration=40.0)
    nominal = run_scenario(sc, plan_result=plan).metrics
    bad = sc.with_changes(model_scale=1.2, model_seed=model_seed)
    with_obs = run_scenario(bad, plan_result=plan).metrics
    without = run_scenario(bad, plan_result=plan, variant='no-observer').metrics
    assert with_obs['rms_velocity_error'] < 1.3 * nominal['rms_velocity_error']
    assert with_obs['rms_velocity_error'] < 0.6 * without['rms_velocity_error']
    assert with_obs['max_position_error_m'] < 1.3 * nominal['max_position_error_m']


def test_saturation_never_exceeds_a_limit_and_is_counted(plans):
    sc, plan = plans['paper']
    r = run_scenario(sc.with_changes(duration=30.0), plan_result=plan)
    S = r.series
    lim = ActuatorLimits.for_mode('underactuated')
    assert np.all(np.abs(S['tau']) <= lim.tau_max)
    assert np.all(S['tau'][:, ~lim.actuated] == 0.0)
    over = np.abs(S['tau_demand']) > lim.tau_max
    assert np.array_equal(S['saturated'], over & lim.actuated)
    assert r.metrics['saturation_time_s'] == pytest.approx((S['saturated'].sum(axis=0) * sc.control_dt).tolist())
    assert r.metrics['saturation_time_s'][0] > 0.0     # the paper's surge disturbance does saturate X


def test_same_seed_is_bit_identical_and_another_seed_differs(plans):
    sc, plan = plans['paper']
    sc = sc.with_changes(duration=8.0)
    a = run_scenario(sc, plan_result=plan).series
    b = run_scenario(sc, plan_result=plan).series
    c = run_scenario(sc, plan_result=plan, seed=1).series
    for key in ('g', 'nu', 'd_hat', 'tau', 'd'):
        assert np.array_equal(a[key], b[key]), key
    assert not np.array_equal(a['d'], c['d']) and not np.array_equal(a['nu'], c['nu'])


def test_control_slower_than_the_plant_and_variants(plans):
    sc, plan = plans['paper']
    r = run_scenario(sc.with_changes(duration=10.0, control_dt=0.05), plan_result=plan)
    assert r.series['t'].shape == (200,) and r.series['t'][1] == pytest.approx(0.05)
    assert r.config.dt == 0.05 and r.metrics['max_position_error_m'] < 1.0
    assert set(VARIANTS) == {'full', 'no-observer', 'no-pose-feedback', 'paper-literal', 'dynamic-plan',
                             'dynamic-calm-plan', 'kinematic-plan'}
    with pytest.raises(ValueError, match='variant'):
        run_scenario(sc, variant='magic', plan_result=plan)
