"""Time law and inverse dynamics (paper Step 4, (14), (15)) with the REMUS 100 model."""

import numpy as np
import pytest

from auv_msgs_py import se3
from auv_planner.planner import plan
from auv_planner.time_law import TimeLawError, Trajectory, check_time_law, smooth_profile
from auv_sim.actuators import ActuatorLimits
from auv_sim.remus100 import Remus100

MODEL = Remus100()
GOALS = {
    'paper24': se3.make_pose(np.eye(3), [20.0, 0.0, 0.0]),
    'turn': se3.make_pose(se3.rpy_to_rotmat(np.radians([10.0, 15.0, 120.0])), [6.0, 8.0, 3.0]),
    'lateral': se3.make_pose(np.eye(3), [0.0, 15.0, -5.0]),
}


@pytest.fixture(scope='module')
def plans():
    return {name: plan(None, gd, time_law=None) for name, gd in GOALS.items()}


def _peaks(tr, n=6001):
    tau = tr.tau_star(np.linspace(0.0, tr.T_f, n))
    return np.max(np.abs(tau), axis=0)


@pytest.mark.parametrize('law', ['uniform', 'rest-to-rest'])
@pytest.mark.parametrize('name', list(GOALS))
@pytest.mark.parametrize('margin', [1.0, 0.6])
def test_peaks_never_exceed_and_touch_a_limit(plans, law, name, margin):
    limits = ActuatorLimits.for_mode('underactuated')
    tr = Trajectory(plans[name].extremal, MODEL, limits, time_law=law, margin=margin)
    assert tr.feasible
    act = limits.actuated
    ratio = _peaks(tr)[act] / (margin * limits.tau_max[act])
    assert np.all(ratio <= 1.0 + 1e-6), ratio
    assert ratio.max() >= 0.99, ratio
    assert np.allclose(tr.tau_limit[act], margin * limits.tau_max[act])


def test_paper_goal_uniform_T_f_closed_form(plans):
    # Straight at constant u = 20 / T_f: only the axial drag -Xuu u|u| loads X (NED level path).
    tr = Trajectory(plans['paper24'].extremal, MODEL, ActuatorLimits.for_mode('underactuated'))
    p = MODEL.params
    assert tr.T_f == pytest.approx(20.0 * np.sqrt(abs(p.Xuu) / p.X_max), rel=1e-9)
    # the unactuated part: the net buoyancy held in heave (Z = W - B ... sign per the model)
    assert tr.tau_unactuated_peak[2] == pytest.approx(abs(p.B - p.W), rel=1e-9)


def test_force_is_quadratic_in_the_time_law(plans):
    """tau* = a s'' + b s'^2 + c with a = M xi, as the closed form for T_f assumes."""
    tr = Trajectory(plans['turn'].extremal, MODEL, ActuatorLimits.for_mode('underactuated'), 'rest-to-rest')
    t = np.linspace(0.0, tr.T_f, 37)
    s, sd, sdd = tr.s_of_t(t)
    a, b, c = tr._abc(s)
    assert np.allclose(tr.tau_star(t), a * sdd[:, None] + b * (sd * sd)[:, None] + c, atol=1e-10)


def test_rest_to_rest_starts_and_ends_at_rest(plans):
    ex = plans['turn'].extremal
    tr = Trajectory(ex, MODEL, ActuatorLimits.for_mode('underactuated'), 'rest-to-rest')
    for t in (0.0, tr.T_f):
        g, V, Vd = tr.sample(t)
        assert np.max(np.abs(V)) < 1e-12 and np.max(np.abs(Vd)) < 1e-9
    assert np.allclose(tr.tau_star(0.0), MODEL.tau_required(np.zeros(6), np.zeros(6), np.eye(3)), atol=1e-9)
    assert 0.05 <= tr.rho <= 0.5


def test_sampling_outside_and_batched(plans):
    gd = GOALS['turn']
    tr = Trajectory(plans['turn'].extremal, MODEL, ActuatorLimits.for_mode('underactuated'), 'uniform')
    g, V, Vd = tr.sample(-3.0)
    assert np.allclose(g, np.eye(4)) and not V.any() and not Vd.any()
    g, V, Vd = tr.sample(tr.T_f + 10.0)
    assert np.max(np.abs(g - gd)) < 1e-9 and not V.any() and not Vd.any()
    t = np.linspace(-1.0, tr.T_f + 1.0, 23)
    G, Vs, Vds = tr.sample_many(t)
    for k, tk in enumerate(t):
        g, V, Vd = tr.sample(tk)
        assert np.allclose(G[k], g) and np.allclose(Vs[k], V) and np.allclose(Vds[k], Vd)
    with pytest.raises(ValueError, match='t'):
        tr.sample_many([0.0, np.nan])


@pytest.mark.parametrize('law', ['uniform', 'rest-to-rest'])
def test_twist_and_acceleration_consistent_with_pose(plans, law):
    tr = Trajectory(plans['lateral'].extremal, MODEL, ActuatorLimits.for_mode('underactuated'), law)
    t = np.linspace(0.05, 0.95, 9) * tr.T_f
    dt = 1e-4 * tr.T_f
    g0, V0, Vd0 = tr.sample_many(t)
    g1, V1, _ = tr.sample_many(t + dt)
    gm, Vm, _ = tr.sample_many(t - dt)
    V_fd = se3.log(se3.inverse(gm) @ g1) / (2 * dt)
    scale = np.abs(V0).max()
    assert np.max(np.abs(V_fd - V0)) < 1e-4 * scale
    assert np.max(np.abs((V1 - Vm) / (2 * dt) - Vd0)) < 1e-3 * np.abs(Vd0).max()


def test_steep_pitch_hydrostatics_flagged_infeasible():
    # z_G W sin(60 deg) = 5.07 N m > M_max = 4.83 N m: no T_f can hold that pitch.
    gd = se3.make_pose(se3.rpy_to_rotmat(np.radians([0.0, 60.0, 0.0])), [10.0, 0.0, 0.0])
    p = plan(None, gd, time_law='uniform', stage='kinematic')
    assert not p.trajectory.feasible
    assert p.trajectory.hydrostatic_peak[4] > MODEL.params.M_max


def test_smooth_profile_shape():
    x = np.linspace(0, 1, 2001)
    for rho in (0.05, 0.2, 0.5):
        sig, d1, d2 = smooth_profile(x, rho)
        assert sig[0] == 0.0 and sig[-1] == pytest.approx(1.0, abs=1e-15)
        assert d1[0] == 0.0 and d1[-1] == 0.0 and d2[0] == 0.0 and abs(d2[-1]) < 1e-12
        assert np.all(np.diff(sig) >= 0.0)
        # integrals instead of finite differences (no truncation error to tune)
        cum1 = np.concatenate([[0.0], np.cumsum(0.5 * (d1[1:] + d1[:-1]) * np.diff(x))])
        cum2 = np.concatenate([[0.0], np.cumsum(0.5 * (d2[1:] + d2[:-1]) * np.diff(x))])
        assert np.max(np.abs(cum1 - sig)) < 1e-5 / rho
        assert np.max(np.abs(cum2 - d1)) < 1e-4 / rho ** 2


def test_bad_time_law_inputs():
    with pytest.raises(TimeLawError, match='time_law'):
        check_time_law('bang-bang', 1.0)
    for m in (0.0, -1.0, 1.5, np.nan, 'x'):
        with pytest.raises(TimeLawError, match='margin'):
            check_time_law('uniform', m)
