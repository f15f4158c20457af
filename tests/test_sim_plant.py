"""The plant: REMUS100.md's sanity figures, the integrator's order, SE(3), seeds, saturation, current."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_msgs_py import se3
from auv_sim.actuators import ActuatorLimits
from auv_sim.disturbances import DisturbanceConfig, Disturbances
from auv_sim.plant import Plant
from auv_sim.remus100 import Remus100, Remus100Params

P = Remus100Params.from_yaml()
MODEL = Remus100(P)
FULL = ActuatorLimits.for_mode('full', P)
UNDER = ActuatorLimits.for_mode('underactuated', P)


def _pitch_roll_deg(out):
    rpy = se3.rotmat_to_rpy(out['g'][:, :3, :3])
    return np.degrees(rpy[:, 1]), np.degrees(rpy[:, 0])


def _envelope(x, dt, window=10.0):
    n = int(round(window / dt))
    return np.array([np.max(np.abs(x[i:i + n])) for i in range(0, len(x) - 1, n)])


# -- sanity figures (REMUS100.md, "Sanity figures to test against") --------------------------------

def test_neutral_surge_under_prestero_thrust_and_pitch_instability():
    model = Remus100(P.replace(B=P.W))
    plant = Plant(model, ActuatorLimits.for_mode('underactuated', model.params), dt=0.01)
    out = plant.run([3.86, 0, 0, 0, 0, 0], 6000)
    u = out['nu'][:, 0]
    assert u[1000] == pytest.approx(1.02, abs=0.01)      # 10 s
    assert u[3000] == pytest.approx(1.50, abs=0.01)      # 30 s
    assert u.max() < math.sqrt(3.86 / 1.62)              # tends to 1.54 m/s from below
    pitch, roll = _pitch_roll_deg(out)
    env = _envelope(pitch, 0.01)                          # |pitch| per 10 s window
    # A slowly growing pitch oscillation (open-loop unstable: Munk moment beats the restoring
    # moment), not hidden: grows by > 3x from the first to the third window, ends near 18 deg.
    assert env[2] > 3.0 * env[0] and env[1] > 2.0 * env[0]
    assert 12.0 < env[5] < 20.0
    late = pitch[4000:]
    assert np.sum(np.diff(np.sign(late - late.mean())) != 0) >= 2   # it oscillates
    assert np.max(np.abs(roll)) < 1e-9                                # longitudinal only


def test_buoyant_rise_at_rest():
    plant = Plant(MODEL, UNDER, dt=0.01)
    out = plant.run(np.zeros(6), 6000)
    w = out['nu'][:, 2]
    assert w[-1] == pytest.approx(-0.234, abs=0.002)        # ~ -sqrt(7 / 131)
    assert np.all(np.abs(w[3000:] - w[-1]) < 0.002)           # steady
    pitch, roll = _pitch_roll_deg(out)
    assert np.max(np.abs(roll)) < 1e-9
    # The heave-pitch coupling of M (Zqdot = Mwdot) and Mww tip the nose by up to ~2 deg while
    # the rise starts (REMUS100.md quotes 0.5 deg); it settles within 0.5 deg after 30 s.
    assert np.max(np.abs(pitch)) < 2.5
    assert np.max(np.abs(pitch[3000:])) < 0.5
    assert out['g'][-1, 2, 3] < -13.0                          # it rose ~14 m in 60 s


def test_coast_down():
    plant = Plant(MODEL, UNDER, dt=0.01, nu0=[1.5, 0, 0, 0, 0, 0])
    out = plant.run(np.zeros(6), 1000)
    u = out['nu'][:, 0]
    assert u[250] == pytest.approx(1.17, abs=0.01)
    assert u[1000] == pytest.approx(0.27, abs=0.01)
    assert np.all(np.diff(u) < 0)                              # monotonic decay
    pitch, _ = _pitch_roll_deg(out)
    # Nose down (after a brief < 0.5 deg nose-up as the deceleration acts through m z_G).
    assert np.all(pitch[100:] < 0) and pitch.min() < -10.0 and pitch.max() < 0.5
    assert np.all(out['nu'][1:, 2] < 0)                        # rising (body heave upward)


# -- the integrator ------------------------------------------------------------------------------

def _final(model, limits, dt, T, nu0, tau, g0):
    plant = Plant(model, limits, dt=dt, g0=g0, nu0=nu0)
    plant.run(tau, int(round(T / dt)), record=False)
    return plant.g, plant.nu


def _errors(model, dts, T, nu0, tau):
    g0 = se3.make_pose(se3.rpy_to_rotmat(np.array([0.2, -0.3, 0.5])), np.array([1.0, 2.0, 3.0]))
    g_ref, nu_ref = _final(model, FULL, 0.001, T, nu0, tau, g0)
    errs = []
    for dt in dts:
        g, nu = _final(model, FULL, dt, T, nu0, tau, g0)
        errs.append(max(np.max(np.abs(se3.log(se3.inverse(g_ref) @ g))), np.max(np.abs(nu - nu_ref))))
    return np.array(errs)


def test_rkmk4_converges_at_order_4_on_a_smooth_model():
    # The integrator's order on a smooth right-hand side: the |x| x drag terms (whose second
    # derivative jumps where a velocity changes sign) are switched off; everything else is kept.
    smooth = Remus100(P.replace(Xuu=0.0, Yvv=0.0, Zww=0.0, Kpp=0.0, Mww=0.0, Mqq=0.0, Nvv=0.0, Nrr=0.0,
                                Yrr=0.0, Zqq=0.0))
    dts = np.array([0.1, 0.05, 0.025, 0.0125])
    errs = _errors(smooth, dts, 3.0, [1.2, 0.3, -0.2, 0.4, 0.3, -0.5], [5.0, 1.0, -1.0, 0.2, 1.0, -1.0])
    slopes = np.log2(errs[:-1] / errs[1:])
    order = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert 3.8 < order < 4.3, (errs, slopes)
    assert np.all(slopes > 3.6), slopes


def test_convergence_on_the_full_model():
    # With the |x| x terms the measured order stays >= 3.5 down to dt = 0.0125 s.
    dts = np.array([0.1, 0.05, 0.025, 0.0125])
    errs = _errors(MODEL, dts, 3.0, [1.5, 0.2, 0.2, 0.3, 0.3, 0.4], [7.0, 2.0, 3.0, 0.5, 2.0, 2.0])
    order = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert order > 3.5, errs
    assert errs[-1] < 1e-6


def test_pose_stays_on_se3_without_reorthonormalisation():
    dist = Disturbances(DisturbanceConfig.preset('paper'), seed=1, dt=0.01)
    plant = Plant(MODEL, FULL, dist, dt=0.01, nu0=[1.0, 0.2, 0.1, 0.5, 0.3, 0.4])
    plant.run([3.0, 1.0, 0.5, 0.2, 1.0, 2.0], 10000, record=False)
    R = plant.g[:3, :3]
    assert np.max(np.abs(R.T @ R - np.eye(3))) < 1e-13
    assert plant.g[3].tolist() == [0.0, 0.0, 0.0, 1.0]
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-13)


def test_neutral_vehicle_at_rest_stays_at_rest():
    plant = Plant(Remus100(P.replace(B=P.W)), UNDER, dt=0.01)
    plant.run(np.zeros(6), 500, record=False)
    assert np.all(plant.nu == 0.0) and np.array_equal(plant.g, np.eye(4))


def test_drifts_with_a_constant_current():
    """At rest relative to a uniform current (B = W): no relative motion, carried by the water."""
    cfg = DisturbanceConfig.from_dict({'current_constant': {'velocity_ned': [0.3, -0.2, 0.05]}})
    dist = Disturbances(cfg, seed=0, dt=0.01)
    R0 = se3.rpy_to_rotmat(np.array([0.0, 0.0, 0.7]))
    nu0 = np.r_[R0.T @ np.array([0.3, -0.2, 0.05]), 0, 0, 0]
    model = Remus100(P.replace(B=P.W, z_G=0.0))
    plant = Plant(model, UNDER, dist, dt=0.01, g0=se3.make_pose(R0, np.zeros(3)), nu0=nu0)
    res = plant.run(np.zeros(6), 1000)
    assert np.allclose(res['nu'], nu0, atol=1e-12)
    assert np.allclose(plant.position, [3.0, -2.0, 0.5], atol=1e-10)
    # And a vehicle at rest in the water column starts to move with the current.
    plant = Plant(model, UNDER, dist, dt=0.01, g0=se3.make_pose(R0, np.zeros(3)))
    plant.run(np.zeros(6), 3000, record=False)
    assert np.allclose(plant.R @ plant.nu[:3], [0.3, -0.2, 0.05], atol=0.05)


# -- disturbances, seeds, saturation -------------------------------------------------------------

def _paper_run(seed, steps=2000, lockstep=False):
    dist = Disturbances(DisturbanceConfig.preset('paper'), seed=seed, dt=0.01)
    plant = Plant(MODEL, UNDER, dist, dt=0.01)
    tau = [5.0, 0.0, 0.0, 0.0, 0.3, -0.2]
    if not lockstep:
        return plant.run(tau, steps)
    # The ROS lockstep loop: one step per command, disturbance looked up by the step's time.
    ds, nus = [], [plant.nu]
    for _ in range(steps):
        r = plant.step(tau)
        assert np.array_equal(r.d, dist.force(r.t))
        ds.append(r.d)
        nus.append(plant.nu)
    return {'d': np.array(ds), 'nu': np.array(nus), 'g': plant.g}


def test_run_is_bit_identical_for_a_seed_and_differs_for_another():
    a, b, c = _paper_run(11), _paper_run(11), _paper_run(12)
    assert np.array_equal(a['nu'], b['nu']) and np.array_equal(a['g'], b['g']) and np.array_equal(a['d'], b['d'])
    assert not np.allclose(a['nu'], c['nu'])
    lock = _paper_run(11, lockstep=True)
    assert np.array_equal(lock['nu'], a['nu']) and np.array_equal(lock['g'], a['g'][-1])


def test_step_applies_saturated_force_plus_disturbance():
    dist = Disturbances(DisturbanceConfig.preset('paper'), seed=4, dt=0.01)
    plant = Plant(MODEL, UNDER, dist, dt=0.01)
    r = plant.step([10.0, 2.0, 0.0, 0.0, -6.0, 1.0])
    assert r.t == 0.0 and plant.t == pytest.approx(0.01)
    assert r.tau_applied.tolist() == [7.0, 0.0, 0.0, 0.0, -P.M_max, 1.0]
    assert r.saturated.tolist() == [True, False, False, False, True, False]
    assert r.dropped.tolist() == [False, True, False, False, False, False]
    assert np.array_equal(r.d, dist.force(0.0))
    # Same step without saturation equals a step with the clipped command (the limits are applied).
    p2 = Plant(MODEL, UNDER, Disturbances(DisturbanceConfig.preset('paper'), seed=4, dt=0.01), dt=0.01)
    p2.step([7.0, 0.0, 0.0, 0.0, -P.M_max, 1.0])
    assert np.array_equal(p2.nu, plant.nu)


def test_saturation_time_is_reported_per_axis():
    plant = Plant(MODEL, UNDER, dt=0.01)
    plant.run(lambda t, p: [10.0 if t < 2.0 else 1.0, 0.5, 0, 0, 0, -9.0 if t < 0.5 else 0.0], 500,
              record=False)
    sat = plant.saturation
    assert sat.time[0] == pytest.approx(2.0) and sat.time[5] == pytest.approx(0.5)
    assert sat.time[[1, 2, 3, 4]].tolist() == [0.0] * 4
    assert sat.dropped_time[1] == pytest.approx(5.0)
    rep = plant.saturation_report()
    assert 'X 2.00 s' in rep and 'N 0.50 s' in rep and 'Y 5.00 s' in rep


def test_bad_plant_inputs():
    with pytest.raises(ValueError, match='dt'):
        Plant(MODEL, UNDER, dt=0.0)
    with pytest.raises(ValueError, match='g0'):
        Plant(MODEL, UNDER, g0=np.ones((4, 4)))
    with pytest.raises(ValueError, match='nu0'):
        Plant(MODEL, UNDER, nu0=[0, 0, np.nan, 0, 0, 0])
    with pytest.raises(ValueError, match='disturbances were built for dt = 0.01'):
        Plant(MODEL, UNDER, Disturbances(DisturbanceConfig.preset('paper'), dt=0.01), dt=0.02)
    held = DisturbanceConfig.from_dict({'random': {'amplitude': [8, 8, 8, 0, 0, 0], 'hold_time': 0.1}})
    Plant(MODEL, UNDER, Disturbances(held, dt=0.01), dt=0.02)      # explicit hold time: fine
    plant = Plant(MODEL, UNDER)
    with pytest.raises(ValueError, match='tau_command'):
        plant.step([1, 2, 3])
    with pytest.raises(ValueError, match=r'tau\[X\]'):
        plant.step([np.nan, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match='tau must have shape'):
        plant.run(np.zeros((3, 6)), 5)
