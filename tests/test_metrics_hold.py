"""Issue 19's run scores (auv_bringup.metrics): the mean hold error over the last 60 s, unfinished runs,
the achievable steady error and the achieved / achievable ratio."""

import numpy as np
import pytest

from auv_bringup.metrics import SUMMARY_KEYS, achievable_hold, compute_metrics
from auv_sim.actuators import ActuatorLimits
from auv_sim.remus100 import Remus100


def _series(err_of_t, K=200, dt=1.0):
    t = np.arange(K) * dt
    g = np.broadcast_to(np.eye(4), (K, 4, 4)).copy()
    g[:, 0, 3] = [err_of_t(x) for x in t]
    z = np.zeros((K, 6))
    return {'t': t, 'g': g, 'g_star': np.broadcast_to(np.eye(4), (K, 4, 4)).copy(), 'nu': z, 'V_star': z,
            'V_ref': z, 'V_star_dot': z, 'd_hat': z, 'd': z, 'd_smooth': z, 'tau': z,
            'saturated': np.zeros((K, 6), bool)}


def test_the_hold_is_scored_over_its_last_60_s():
    # the error is 1 m until t = 140 s, then 0.1 m: the last 60 s (t >= 139 s of a 200-sample run) see 0.1 m
    # but for one sample; the one-sample final error is 0.1 m, the settled-hold mean counts from T_f + 20 s
    S = _series(lambda t: 1.0 if t < 140.0 else 0.1)
    m = compute_metrics(S, np.eye(4), T_f=50.0, control_dt=1.0, duration=200.0)
    last = np.arange(200) >= 199 - 60
    assert m['hold_mean_position_error_last_60s_m'] == pytest.approx(np.where(np.arange(200) < 140, 1.0, 0.1)[last]
                                                                     .mean())
    assert m['final_position_error_m'] == pytest.approx(0.1) and m['unfinished'] is False
    assert m['achievable_hold_error_m'] is None and m['hold_error_ratio'] is None
    # T_f within the last 60 s: the window starts at T_f; T_f beyond the run: unfinished, no hold score
    m = compute_metrics(S, np.eye(4), T_f=170.0, control_dt=1.0, duration=200.0)
    assert m['hold_mean_position_error_last_60s_m'] == pytest.approx(0.1)
    m = compute_metrics(S, np.eye(4), T_f=250.0, control_dt=1.0, duration=200.0)
    assert m['unfinished'] is True and m['hold_mean_position_error_last_60s_m'] is None
    assert {'hold_mean_position_error_last_60s_m', 'achievable_hold_error_m', 'hold_error_ratio',
            'unfinished'} <= set(SUMMARY_KEYS)


def test_the_achievable_error_and_the_ratio():
    model = Remus100()
    limits = ActuatorLimits.for_mode('underactuated', model.params)
    sol = achievable_hold(model, limits, (1.0, 1.0, 5.0, 0.0, 0.0, 0.0))
    assert achievable_hold(model, limits, (1.0, 1.0, 5.0, 0.0, 0.0, 0.0)) is sol          # memoised
    assert sol.mode == 'hover' and sol.error_m == pytest.approx(0.082, abs=0.002)
    S = _series(lambda t: 0.2)
    m = compute_metrics(S, np.eye(4), T_f=50.0, control_dt=1.0, duration=200.0, achievable=sol)
    assert m['achievable_hold_error_m'] == sol.error_m and m['achievable_hold_mode'] == 'hover'
    assert m['hold_error_ratio'] == pytest.approx(0.2 / sol.error_m)


def test_a_runs_achievable_error_is_the_plant_under_the_mean_disturbance():
    from auv_bringup.batch import achievable, make_models
    from auv_bringup.campaign import campaign_from_dict
    c = campaign_from_dict({'name': 'a', 'scenario': 'paper', 'samples': 1, 'grid': {'disturbance_scale': [0.65],
                                                                                        'model_scale': [1.2]}})
    sc = c.scenario_of(c.row(0))
    plant, ctl, limits = make_models(sc)
    assert sc.disturbance_config().mean_force == pytest.approx((0.65, 0.65, 3.25, 0.0, 0.0, 0.0))
    sol = achievable(sc, plant, limits)
    assert sol.mode == 'circle' and sol.error_m == pytest.approx(0.251, abs=0.002)     # the true model's
    assert achievable(sc.with_changes(actuation='full'), plant, limits) is None
