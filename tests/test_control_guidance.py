"""Guidance on SE(3): the pose-feedback laws drive the pose error the way their docstrings say."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_controller.guidance import FullPoseFeedback, PaperLiteral, UnderactuatedLOS
from auv_msgs_py import se3
from auv_sim.remus100 import Remus100

twist = st.lists(st.floats(-0.8, 0.8), min_size=6, max_size=6).map(np.array)


@settings(max_examples=8, deadline=None)
@given(twist, twist)
def test_full_pose_feedback_error_decays_exactly_as_exp_minus_kp_t(err0, V_const):
    # Kinematics only: the vehicle follows V_ref exactly (g' = g hat(V_ref)); then log(E)' = -k_p log(E).
    k_p, h, T = 0.7, 0.005, 2.0
    law = FullPoseFeedback(k_p=k_p)
    g_star = np.eye(4)
    g = se3.exp(err0)
    xi0 = se3.log(se3.inverse(g_star) @ g)
    for _ in range(int(T / h)):
        V_ref, _ = law.reference(g, None, g_star, V_const, np.zeros(6))
        # RK2 on the group for both (V_ref re-evaluated at the midpoint).
        g_mid = g @ se3.exp(0.5 * h * V_ref)
        gs_mid = g_star @ se3.exp(0.5 * h * V_const)
        V_mid, _ = law.reference(g_mid, None, gs_mid, V_const, np.zeros(6))
        g = g @ se3.exp(h * V_mid)
        g_star = g_star @ se3.exp(h * V_const)
    xi = se3.log(se3.inverse(g_star) @ g)
    assert np.allclose(xi, xi0 * np.exp(-k_p * T), atol=2e-5)


def test_paper_literal_passes_the_plan_through():
    V, Vd = np.arange(6.0), -np.arange(6.0)
    out = PaperLiteral().reference(np.eye(4), np.zeros(6), np.eye(4), V, Vd)
    assert np.array_equal(out[0], V) and np.array_equal(out[1], Vd)


def _pose(xyz, rpy_deg=(0, 0, 0)):
    return se3.make_pose(se3.rpy_to_rotmat(np.radians(rpy_deg)), np.asarray(xyz, float))


@pytest.mark.parametrize('crab', ['none', 'measured', 'observer'])
def test_los_turns_and_pitches_back_towards_the_path(crab):
    law = UnderactuatedLOS(crab=crab)
    model = Remus100()
    V = np.array([1.0, 0, 0, 0, 0, 0])
    nu = V.copy()
    # Vehicle 1 m to starboard (y > 0) of a reference heading north: yaw left (r < 0).
    V_ref, _ = law.reference(_pose([0, 1.0, 0]), nu, np.eye(4), V, np.zeros(6), np.zeros(6), model)
    assert V_ref[5] < -0.05 and abs(V_ref[0] - 1.0) < 1e-12
    # Vehicle 1 m below the path (z > 0 in NED): nose up (q > 0) once the buoyancy is balanced.
    law.reset()
    V_ref, _ = law.reference(_pose([0, 0, 1.0]), nu, np.eye(4), V, np.zeros(6),
                             -np.array(model.N(nu, np.eye(3))) * [0, 1, 1, 0, 0, 0], model)
    assert V_ref[4] > 0.05
    # Vehicle ahead of the reference: slow down; behind: speed up (saturated at du_max).
    law.reset()
    ahead, _ = law.reference(_pose([2.0, 0, 0]), nu, np.eye(4), V, np.zeros(6), None, model)
    behind, _ = law.reference(_pose([-9.0, 0, 0]), nu, np.eye(4), V, np.zeros(6), None, model)
    assert ahead[0] < 1.0 < behind[0] and behind[0] == pytest.approx(1.0 + law.du_max)


def test_los_sign_follows_a_backwards_plan():
    law = UnderactuatedLOS(crab='none')
    V = np.array([-1.0, 0, 0, 0, 0, 0])
    V_ref, _ = law.reference(_pose([0, 1.0, 0]), V, np.eye(4), V, np.zeros(6))
    assert V_ref[5] > 0.05              # reversing: yaw right to bring the stern back to the path


def test_observer_crab_solves_the_sway_balance():
    # A steady 20 N sway force at u = 1 m/s: the crab velocity is where N_Y(nu) + d_Y = 0.
    model = Remus100()
    law = UnderactuatedLOS(crab='observer', crab_time_constant=0.0)
    V = np.array([1.0, 0, 0, 0, 0, 0])
    d_hat = np.array([0.0, 20.0, 0.0, 0, 0, 0])
    for _ in range(60):                 # one chord-Newton step per call, warm started
        law.reference(np.eye(4), V, np.eye(4), V, np.zeros(6), d_hat, model)
    v = law.last['v_crab']
    assert abs(model.N(np.array([1.0, v, law.last['w_crab'], 0, 0, 0]), np.eye(3))[1] + 20.0) < 1e-6
    assert law.last['dpsi'] == pytest.approx(-np.arctan(v / 1.0), abs=1e-9)
    # Low-passed (time constant 1 s at dt = 0.05 s): the same balance, reached ~exp(-t / 1 s).
    slow = UnderactuatedLOS(crab='observer', crab_time_constant=1.0, dt=0.05)
    for _ in range(20):
        slow.reference(np.eye(4), V, np.eye(4), V, np.zeros(6), d_hat, model)
    assert 0.3 * v < slow.last['v_crab'] < 0.8 * v
    for _ in range(400):
        slow.reference(np.eye(4), V, np.eye(4), V, np.zeros(6), d_hat, model)
    assert slow.last['v_crab'] == pytest.approx(v, rel=1e-6)


def test_hold_shuttles_along_the_goal_axis():
    law = UnderactuatedLOS(hold_mode='shuttle', u_hold=0.3, hold_band=0.5)
    z = np.zeros(6)
    out = [law.reference(_pose([x, 0, 0]), z, np.eye(4), z, z)[0][0] for x in (0.0, 0.6, 0.2, -0.6, 0.0)]
    assert out == pytest.approx([0.3, -0.3, -0.3, 0.3, 0.3])


def test_hold_loiters_round_the_goal():
    law = UnderactuatedLOS()                    # default hold_mode: loiter
    z = np.zeros(6)
    # Vehicle 3 m north of the goal heading east: it is going round clockwise (seen from above, NED).
    V_ref, _ = law.reference(_pose([3.0, 0, 0], [0, 0, 90]), np.array([0.2, 0, 0, 0, 0, 0]), np.eye(4), z, z)
    assert V_ref[0] == pytest.approx(law.loiter_speed)
    assert law.last['holding'] and law._loiter_dir == 1.0
    assert V_ref[5] > 0.0                       # outside the circle: turn in (towards the goal)
    with pytest.raises(ValueError, match='hold_mode'):
        UnderactuatedLOS(hold_mode='hover')


def test_pitch_trim_balances_the_heave_row():
    # At rest the trim is the hover tilt (W - B) cos(theta) + d_Z = 0 (the paper: -44.4 deg); at
    # cruise a small angle of attack where hull lift and cross-flow drag carry the 7 N net buoyancy.
    model = Remus100()
    law = UnderactuatedLOS(hold_mode='none', crab_time_constant=0.0)
    d_hat = np.array([0.0, 0.0, 5.0, 0, 0, 0])
    for _ in range(100):                # one damped Newton step per call, warm started
        law.reference(np.eye(4), np.zeros(6), np.eye(4), np.zeros(6), np.zeros(6), d_hat, model)
    assert law.last['dtheta'] == pytest.approx(-np.arccos(5.0 / 7.0), abs=1e-9)
    # Calm, at rest: no balance within the moment budget, so the trim stops at the bound.
    law.reset()
    for _ in range(100):
        law.reference(np.eye(4), np.zeros(6), np.eye(4), np.zeros(6), np.zeros(6), np.zeros(6), model)
    p = model.params
    bound = np.arcsin((p.M_max - law.trim_moment_margin) / (p.W * p.z_G))
    assert law.last['dtheta'] == pytest.approx(-bound, abs=1e-12)
    # Cruise at 1 m/s, calm: Z(nu_b, k) = 0 at the trim, a few degrees nose down.
    law.reset()
    V = np.array([1.0, 0, 0, 0, 0, 0])
    for _ in range(100):
        law.reference(np.eye(4), V, np.eye(4), V, np.zeros(6), np.zeros(6), model)
    dl = law.last['dtheta']
    assert -np.radians(15.0) < dl < 0.0
    c, s = np.cos(dl), np.sin(dl)
    nu_b = np.array([c, 0.0, s, 0.0, 0.0, 0.0])
    R = se3.rpy_to_rotmat(np.array([0.0, dl, 0.0]))
    assert abs(model.N(nu_b, R)[2]) < 1e-6
    # The crab form (the law before the trim) is still available.
    old = UnderactuatedLOS(hold_mode='none', trim='crab')
    old.reference(np.eye(4), V, np.eye(4), V, np.zeros(6), np.zeros(6), model)
    with pytest.raises(ValueError, match='trim'):
        UnderactuatedLOS(trim='lift')
