"""Station keeping after T_f (issue 12): the hover balance, the auto decision, the smooth switch,
a closed-loop regression guard, and the paper's vehicle file."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from auv_bringup.batch import make_models, make_plan, run_scenario
from auv_bringup.run_config import controller_config
from auv_bringup.scenarios import load_scenario
from auv_controller.core import ConfigError, ControllerConfig, ControllerCore
from auv_controller.station_keeping import StationKeeping, choose_target, smoothstep
from auv_controller.tracking import OuterLoop
from auv_msgs_py import se3
from auv_sim.actuators import ActuatorLimits
from auv_sim.remus100 import Remus100, Remus100Params

CONFIG = Path(__file__).resolve().parents[1] / 'src' / 'auv_sim' / 'config'
D_PAPER = np.array([1.0, 1.0, 5.0, 0.0, 0.0, 0.0])        # the paper's constant disturbance [N]


def _pose(roll=0.0, pitch=0.0, yaw=0.0, xyz=(0.0, 0.0, 0.0)):
    return se3.make_pose(se3.rpy_to_rotmat(np.array([roll, pitch, yaw])), np.array(xyz, dtype=float))


@pytest.fixture(scope='module')
def remus():
    p = Remus100Params.from_yaml()
    return Remus100(p), ActuatorLimits.for_mode('underactuated', p)


def test_hover_balance_of_the_issue(remus):
    # Issue 12: with the paper's +5 N heave the X, Z and pitch rows balance near theta = -44 deg
    # with X = 3.9 N and M = -4.1 N m, within the limits (7 N, 4.83 N m).
    model, limits = remus
    theta = -math.acos(5.0 / 7.0)
    assert math.degrees(theta) == pytest.approx(-44.4, abs=0.05)
    g = _pose(pitch=theta)
    N = model.N(np.zeros(6), g[:3, :3])
    assert N[2] + D_PAPER[2] == pytest.approx(0.0, abs=1e-12)         # heave row balanced, unactuated
    tau = -(N + D_PAPER)                                               # what X and M must supply
    assert tau[0] == pytest.approx(3.9, abs=0.01) and tau[4] == pytest.approx(-4.1, abs=0.01)
    assert abs(tau[0]) < limits.tau_max[0] and abs(tau[4]) < limits.tau_max[4]
    assert N[1] + D_PAPER[1] == pytest.approx(1.0)                     # the sway row is not balanced


def test_hover_law_holds_still_at_the_equilibrium(remus):
    # At the balance, at the goal, at rest: the law asks for no tilt change, no surge, only the spin,
    # and the outer loop's command is the trim above.
    model, limits = remus
    sk = StationKeeping(model, limits, mode='hover', yaw_rate=0.25)
    theta = -math.acos(5.0 / 7.0)
    g = _pose(pitch=theta, xyz=(3.0, -2.0, 10.0))
    V, V_dot = sk.reference(0.0, g, np.zeros(6), g, D_PAPER)
    k = g[2, :3]                                                       # R^T e3
    assert sk.last['kz_d'] == pytest.approx(5.0 / 7.0, abs=1e-12)
    np.testing.assert_allclose(V, [0.0, 0.0, 0.0, 0.0, 0.25 * k[1], 0.25 * k[2]], atol=1e-12)
    assert not V_dot.any()
    out = OuterLoop(model, 20.0, limits).command(np.zeros(6), g[:3, :3], np.zeros(6), np.zeros(6), D_PAPER)
    assert out.tau[0] == pytest.approx(3.9, abs=0.01) and out.tau[4] == pytest.approx(-4.1, abs=0.01)


def test_hover_law_feedback_directions(remus):
    model, limits = remus
    theta = -math.acos(5.0 / 7.0)
    goal = _pose(pitch=theta)
    R = goal[:3, :3]

    def ref(offset_body):
        sk = StationKeeping(model, limits, mode='hover', yaw_rate=0.0, k_i=0.0)
        g = goal.copy()
        g[:3, 3] = R @ np.asarray(offset_body, dtype=float)
        V, _ = sk.reference(0.0, g, np.zeros(6), goal, D_PAPER)
        return V, sk.last

    V, _ = ref((0.3, 0.0, 0.0))                # ahead along the nose: back off
    assert V[0] < 0.0
    V, last = ref((0.0, 0.0, -0.3))            # off along body -z: more body-z force, so less tilt
    assert last['f_z'] > 0.0 and last['kz_d'] < 5.0 / 7.0 and V[4] < 0.0   # k_z' = k_x q: nose further down
    V, last = ref((0.0, 0.0, 0.3))
    assert last['f_z'] < 0.0 and last['kz_d'] > 5.0 / 7.0 and V[4] > 0.0


def test_tilt_is_bounded_by_the_moment_budget(remus):
    model, limits = remus
    sk = StationKeeping(model, limits, mode='hover', moment_margin=0.5)
    p = model.params
    assert p.W * p.z_G * math.sin(sk.theta_max) == pytest.approx(limits.tau_max[4] - 0.5, rel=1e-12)
    g = _pose(pitch=-0.5)
    sk.reference(0.0, g, np.zeros(6), g, np.zeros(6))                 # calm: needs 90 deg, gets the bound
    assert sk.last['kz_d'] == pytest.approx(math.cos(sk.theta_max), rel=1e-12)


def test_roll_neutral_vehicle_balances_sway_with_the_heel():
    # The paper's vehicle (z_G = 0) has no righting moment: the heel is free, and k_y = 1/7 balances
    # the 1 N sway with the 7 N buoyancy, so the law neither spins nor drifts.
    p = Remus100Params.from_yaml(CONFIG / 'remus100_paper.yaml')
    model, limits = Remus100(p), ActuatorLimits.for_mode('underactuated', p)
    sk = StationKeeping(model, limits, mode='hover')
    assert sk.roll_neutral and sk.spin == 0.0
    g = _pose(pitch=-0.8)
    sk.reference(0.0, g, np.zeros(6), g, D_PAPER)
    assert sk.last['ky_d'] == pytest.approx(1.0 / 7.0, rel=1e-12)
    assert sk.last['kz_d'] == pytest.approx(5.0 / 7.0, rel=1e-12)


def test_auto_decision_hover_circle_or_loiter(remus):
    # The estimate decides: the paper's heave -> the hover; 0.65 of it -> the slow circle; calm -> the circle
    # needs 0.11 m/s of surge (lift), beyond u_steady_max: the LOS loiter.
    model, limits = remus
    for d_z, expected in ((5.0, 'hover'), (3.25, 'circle'), (0.0, 'loiter')):
        sk = StationKeeping(model, limits, mode='auto', dt=0.05)
        d = np.array([0.0, 0.0, d_z, 0.0, 0.0, 0.0])
        for _ in range(int(round(22.0 / 0.05))):                       # past warm-up + decision_time
            sk.observe(d)
        g = _pose()
        sk.reference(22.0, g, np.zeros(6), g, d)
        assert sk.hold_kind == expected and sk.state.decided, d_z
        assert sk.state.mode == ('loiter' if expected == 'loiter' else 'steady')
    # A hold that starts before the estimate matured hovers provisionally (the fixed spin) and decides
    # once it has, blending into the loiter.
    sk = StationKeeping(model, limits, mode='auto', dt=0.05, blend_time=4.0)
    d = np.zeros(6)
    g = _pose()
    for k in range(int(round(30.0 / 0.05))):
        sk.observe(d)
        V, _ = sk.reference(k * 0.05, g, np.zeros(6), g, d)
        if k == 0:
            assert sk.hold_kind == 'hover' and not sk.state.decided and sk.state.target == sk.fixed_target
    assert sk.state.mode == 'loiter' and sk.state.prev_mode is None


def test_a_provisional_hold_is_not_re_decided_before_the_estimate_is_ready(remus):
    # A hold entered at 5 s hovers provisionally; the periodic re-decision (decision_period 10 s) must not
    # act on the immature estimate at 15 s: the first decision is the one taken once it is ready (it was at
    # 15.00 s with decided False before the fix, against _reconsider's own docstring).
    model, limits = remus
    sk = StationKeeping(model, limits, mode='auto', dt=0.05)
    d = np.array([0.65, 0.65, 3.25, 0.0, 0.0, 0.0])
    g = _pose()
    changes = []
    prev = None
    for k in range(int(round(40.0 / 0.05))):
        t = k * 0.05
        sk.observe(d)
        if t >= 5.0:
            sk.reference(t, g, np.zeros(6), g, d)
            key = (sk.hold_kind, sk.state.decided)
            if key != prev:
                changes.append((round(t, 2), sk.hold_kind, sk.state.decided, sk._mature()))
                prev = key
    assert changes[0] == (5.0, 'hover', False, False)
    first_decision = changes[1]
    assert first_decision[2] and first_decision[3], changes      # decided, on a ready estimate
    assert first_decision[0] > 15.0 + 1e-9, changes
    assert all(decided or kind == 'hover' for _, kind, decided, _ in changes), changes


def test_the_chosen_steady_state_is_held_still_at_its_balance(remus):
    # On the steady state the keeper chose (the paper's d, the keeper's margins: the hover that leaves
    # hover_pitch_margin of M_max): the vehicle at its place on the circle with the state's attitude and twist
    # gets V_ref = nu* on the actuated axes (no correction), and the outer loop then commands the state's X, M, N.
    from auv_sim.steady_state import hold_options
    model, limits = remus
    sk = StationKeeping(model, limits, mode='auto', dt=0.05)
    for _ in range(int(round(22.0 / 0.05))):
        sk.observe(D_PAPER)
    sol = hold_options(model, limits, D_PAPER, margins=(sk.margins[0], sk.hover_pitch_margin, sk.margins[2]),
                       nose='down')['hover']
    R = se3.rpy_to_rotmat(np.array([sol.roll, sol.pitch, 0.7]))
    goal = _pose(xyz=(3.0, -2.0, 10.0))
    g = se3.make_pose(R, goal[:3, 3] + R @ np.array(sol.offset_b))
    nu = np.array(sol.nu)
    V, _ = sk.reference(22.0, g, nu, goal, D_PAPER)
    assert sk.hold_kind == sol.mode == 'hover'
    assert abs(sk.last['x_b']) < 1e-9 and abs(sk.last['z_b']) < 1e-9
    np.testing.assert_allclose(V[[0, 4, 5]], nu[[0, 4, 5]], atol=1e-9)
    out = OuterLoop(model, 20.0, limits).command(nu, R, V, np.zeros(6), D_PAPER)
    np.testing.assert_allclose(out.tau[[0, 4, 5]], np.array(sol.tau)[[0, 4, 5]], atol=1e-9)
    # the hand-computed balance of the paper's vehicle: no spin, heel k_y = 1/7, k_z = 5/7, X = (B - W) k_x - d_X
    from auv_msgs_py.paths import config_file
    p = Remus100Params.from_yaml(config_file('auv_sim', 'remus100_paper.yaml'))
    pm, pl = Remus100(p), ActuatorLimits.for_mode('underactuated', p)
    sk = StationKeeping(pm, pl, mode='auto', dt=0.05)
    for _ in range(int(round(22.0 / 0.05))):
        sk.observe(D_PAPER)
    k_y, k_z = 1.0 / 7.0, 5.0 / 7.0
    k_x = math.sqrt(1.0 - k_y ** 2 - k_z ** 2)
    R = se3.rpy_to_rotmat(np.array([math.atan2(k_y, k_z), -math.asin(k_x), 0.0]))
    g = se3.make_pose(R, goal[:3, 3])
    V, _ = sk.reference(22.0, g, np.zeros(6), goal, D_PAPER)
    assert sk.state.target.yaw_rate == 0.0 and sk.last['ky_d'] == pytest.approx(k_y, abs=1e-12)
    np.testing.assert_allclose(V, 0.0, atol=1e-9)
    out = OuterLoop(pm, 20.0, pl).command(np.zeros(6), R, V, np.zeros(6), D_PAPER)
    assert out.tau[0] == pytest.approx(7.0 * k_x - 1.0, abs=1e-9) and abs(out.tau[4]) < 1e-9


def test_a_new_decision_keeps_the_turning_direction_unless_the_other_is_clearly_better(remus):
    # On the paper's d the best hover turns at +0.31 rad/s (0.090 m), the other way at -0.29 rad/s (0.095 m):
    # a hold turning the other way keeps turning so while the gain is below switch_margin (a reversal
    # passes through no spin, where the drift runs away), and turns round when it is not (the least-radius
    # choice: hover_pitch_margin 0 leaves out the preference for the hover with moment room).
    model, limits = remus
    d = tuple(D_PAPER)
    for margin, keep in ((0.05, True), (0.001, False)):
        sk = StationKeeping(model, limits, switch_margin=margin, hover_pitch_margin=0.0)
        for _ in range(int(round(22.0 / 0.05))):
            sk.observe(D_PAPER)
        best = choose_target(model, limits, d, sk.margins, sk.hover_slack, sk.tilt_margin, sk.u_steady_max)[1]
        other = choose_target(model, limits, d, sk.margins, sk.hover_slack, sk.tilt_margin, sk.u_steady_max,
                              spin=-1.0)[1]
        assert best.yaw_rate > 0.0 > other.yaw_rate and 0.001 < other.error_m - best.error_m < 0.05
        s = sk.state
        s.t0, s.mode, s.target = 0.0, 'steady', other            # holding, turning the other way
        mode, kind, target = sk._choice(D_PAPER, d)
        assert mode == 'steady' and target == (other if keep else best), margin


def test_the_choice_prefers_the_hover_with_moment_room(remus):
    # On the paper's d the least-radius hover (+0.31 rad/s, 0.090 m) holds its tilt with M = -4.73 N m, 0.1 N m
    # of M_max left (paper, seeds 0-19: 0.20 m mean hold error, 0.17 m rms along the nose); the other way round
    # (-0.29 rad/s, 0.095 m, within hover_slack) needs -4.04 N m (0.16 m, 0.10 m rms).  The keeper flies the
    # roomy one; a circle (0.65 of d) has no hover to prefer and stays.
    from auv_sim.steady_state import best_hold, hold_options
    model, limits = remus
    sk = StationKeeping(model, limits)
    d = tuple(D_PAPER)
    M_max = float(limits.tau_max[4])
    args = (model, limits, d, sk.margins, sk.hover_slack, sk.tilt_margin, sk.u_steady_max)
    least = best_hold(model, limits, d, margins=sk.margins, hover_slack=sk.hover_slack, nose='down')
    assert least.mode == 'hover' and abs(least.tau[4]) > M_max - sk.hover_pitch_margin
    roomy = hold_options(model, limits, d, margins=(sk.margins[0], sk.hover_pitch_margin, sk.margins[2]),
                         nose='down')['hover']
    assert roomy.mode == 'hover' and abs(roomy.tau[4]) <= M_max - sk.hover_pitch_margin + 1e-9
    kind, T = choose_target(*args, hover_margin=sk.hover_pitch_margin)
    assert kind == 'hover' and T.yaw_rate == roomy.yaw_rate < 0.0 < least.yaw_rate
    assert least.error_m < T.error_m <= least.error_m + sk.hover_slack
    assert choose_target(*args)[1].yaw_rate == least.yaw_rate           # without the preference
    for keeper, want in ((sk, roomy), (StationKeeping(model, limits, hover_pitch_margin=0.0), least)):
        for _ in range(int(round(22.0 / 0.05))):
            keeper.observe(D_PAPER)
        assert keeper._choice(D_PAPER, d)[2].yaw_rate == want.yaw_rate
    d65 = tuple(0.65 * D_PAPER)
    circle = choose_target(model, limits, d65, sk.margins, sk.hover_slack, sk.tilt_margin, sk.u_steady_max)
    assert circle[0] == 'circle'
    assert choose_target(model, limits, d65, sk.margins, sk.hover_slack, sk.tilt_margin, sk.u_steady_max,
                         hover_margin=sk.hover_pitch_margin) == circle


def test_the_sway_trim_integrates_the_body_y_error_into_the_surge(remus):
    # A spinning hover has no loop on y_b: x_b' = u - u* + Omega k_z y_b makes its mean -(mean u - u*) / (Omega
    # k_z), and the saturated half of the surge sinusoid leaves a mean backward u (0.1 m of y_b on the paper's
    # roomy hover).  The trim adds k_y Omega k_z int(y_b) to u_ref once the hold has settled (blend_time): held
    # 0.1 m off along body y, u_ref stays 0 for 8 s and then grows at k_y Omega k_z 0.1 per second; k_y = 0
    # leaves it at 0; a new hold starts the integral anew.
    model, limits = remus
    goal = _pose(xyz=(3.0, -2.0, 10.0))
    R = se3.rpy_to_rotmat(np.array([0.0, -0.7, 0.3]))
    g = se3.make_pose(R, goal[:3, 3] + R @ np.array([0.0, 0.1, 0.0]))
    for k_y in (0.05, 0.0):
        sk = StationKeeping(model, limits, mode='hover', yaw_rate=0.25, k_y=k_y, dt=0.05)
        u = {}
        for k in range(241):
            t = k * 0.05
            V, _ = sk.reference(t, g, np.zeros(6), goal, D_PAPER)
            u[k] = V[0]
        assert abs(sk.last['x_b']) < 1e-12 and sk.last['y_b'] == pytest.approx(0.1, abs=1e-12)
        assert abs(u[0]) < 1e-12 and all(u[k] == u[0] for k in range(158))     # t < 7.9 s: not settled yet
        slope = (u[240] - u[220]) / 1.0
        assert slope == pytest.approx(k_y * 0.25 * math.cos(0.7) * 0.1, rel=1e-9, abs=1e-15)
        if k_y:
            assert u[240] > 0.0
            sk.leave()
            V, _ = sk.reference(20.0, g, np.zeros(6), goal, D_PAPER)
            assert sk.state.i_y == 0.0 and abs(V[0]) < 1e-12


def test_the_depth_trim_is_bounded_in_newtons(remus):
    # The trim force integrates -k_i m33 omega_z^2 e_z and never leaves [-f_i_max, f_i_max] N: 60 s 1 m too
    # deep (it would integrate to -236 N) end at -f_i_max exactly, and it enters the heave force as such.
    model, limits = remus
    for f_max in (7.0, 2.5):
        sk = StationKeeping(model, limits, mode='hover', yaw_rate=0.0, f_i_max=f_max, dt=0.05)
        goal = _pose(pitch=-0.7)
        g = _pose(pitch=-0.7, xyz=(0.0, 0.0, 1.0))
        trims = []
        for k in range(int(round(60.0 / 0.05))):
            sk.reference(k * 0.05, g, np.zeros(6), goal, D_PAPER)
            trims.append(sk.state.f_i)
        assert min(trims) == -f_max and max(trims) <= 0.0
        assert all(abs(x) <= f_max for x in trims)
        stiff = sk.m33 * sk.omega_z ** 2
        assert trims[9] == pytest.approx(-10 * sk.k_i * stiff * 1.0 * 0.05, rel=1e-12)   # before it saturates
    # with the integral off the trim stays 0
    sk = StationKeeping(model, limits, mode='hover', k_i=0.0)
    sk.reference(0.0, g, np.zeros(6), goal, D_PAPER)
    sk.reference(0.05, g, np.zeros(6), goal, D_PAPER)
    assert sk.state.f_i == 0.0


def test_the_blend_into_the_hold_is_continuous_every_step(remus):
    # A vehicle frozen at the goal through T_f, the paper's law as the tracking one (V_track = V* = 0 after
    # T_f): V_ref = beta(t) V_hold, so tau changes by k3 (beta(t_k+1) - beta(t_k)) V_hold per step.  The
    # quintic's slope is at most 15/8, hence the bound |d tau| <= k3 (15/8) (dt / T_blend) |V_hold| on every
    # step of the window (a skipped step of the blend jumps by up to k3 |V_hold| / 2 at once), and summed
    # over the window the change is k3 V_hold.
    from auv_controller.station_keeping import SMOOTHSTEP_MAX_SLOPE
    model, limits = remus
    dt, blend, T_f = 0.05, 4.0, 1.0
    cfg = ControllerConfig(dt=dt, guidance='paper', hold='station', k3=40.0, observer=False,
                           station_params={'mode': 'hover', 'yaw_rate': 0.3, 'blend_time': blend})
    core = ControllerCore(_Until(T_f), model, limits, cfg)
    g = _pose(pitch=-0.6)                     # tilted off the balance: the hold asks for a pitch rate and a spin
    taus, Vs = [], []
    for k in range(int(round((T_f + blend + 1.0) / dt))):
        step = core.step(k * dt, g, np.zeros(6))
        taus.append(step.tau_demand)
        Vs.append(step.V_ref)
    taus, Vs = np.array(taus), np.array(Vs)
    k0 = int(round(T_f / dt))
    V_hold = Vs[-1]
    assert np.abs(V_hold[[4, 5]]).min() > 0.1
    d = np.abs(np.diff(taus, axis=0))[k0 - 1:k0 + int(blend / dt) + 1]
    bound = 40.0 * SMOOTHSTEP_MAX_SLOPE * dt / blend * np.abs(V_hold) + 1e-9
    assert np.all(d <= bound), (d.max(axis=0), bound)
    np.testing.assert_allclose(taus[k0 + int(blend / dt)] - taus[k0 - 1], 40.0 * V_hold, atol=1e-9)
    assert d[:, 5].max() > 0.5 * bound[5]       # the bound is tight: the blend moves at its top speed once


def test_the_tilt_bound_leaves_tilt_margin_of_the_pitch_moment(remus):
    # The depth loop may tilt past the chosen state until the pitch moment that holds the tilt (the state's
    # heel, speeds and spin kept: steady_rows' M) leaves tilt_margin of M_max: at kz_min's tilt |M| is
    # M_max - tilt_margin; a margin larger than the state's own leaves no room beyond the state's tilt.
    from auv_sim.steady_state import best_hold, steady_rows
    model, limits = remus
    sk = StationKeeping(model, limits)
    M_max = float(limits.tau_max[4])
    for d, kind in (((1.0, 1.0, 5.0, 0.0, 0.0, 0.0), 'hover'), ((0.65, 0.65, 3.25, 0.0, 0.0, 0.0), 'circle')):
        sol = best_hold(model, limits, d, margins=sk.margins, hover_slack=sk.hover_slack, nose='down')
        for margin in (0.02, 0.05):
            got, T = choose_target(model, limits, d, sk.margins, sk.hover_slack, margin, sk.u_steady_max)
            assert got == kind and T.kz_min < sol.down[2]                   # room to tilt beyond the state
            theta = math.acos(T.kz_min / math.cos(sol.roll))
            M = steady_rows(model, d, sol.nu[0], sol.nu[1], sol.nu[2], -theta, sol.roll, sol.yaw_rate)[5]
            assert abs(M) == pytest.approx(M_max - margin, abs=1e-6), (kind, margin, M)
        # the state's own moment is within M_max - pitch_margin: a margin beyond it leaves the state's tilt
        _, T = choose_target(model, limits, d, sk.margins, sk.hover_slack, 1.0, sk.u_steady_max)
        assert T.kz_min == pytest.approx(sol.down[2], abs=1e-12)


def test_a_re_decision_uses_the_mean_since_the_hold_settled(remus):
    # The estimate drops from the paper's d to 0.65 of it when the hold starts.  The first re-decisions use
    # the slow low-pass (time constant decision_time = 20 s, so it still remembers the old d); once the hold
    # has settled (blend_time) and averaged for decision_time, the decision is made for that mean: exactly
    # the new d at t0 + 30 s (the low-pass is then still 0.22 of the step away), which is a circle.
    model, limits = remus
    dt = 0.05
    sk = StationKeeping(model, limits, mode='auto', dt=dt)
    d1 = D_PAPER
    d2 = 0.65 * D_PAPER
    g = _pose()
    for _ in range(int(round(22.0 / dt))):
        sk.observe(d1)
    decisions = []
    for k in range(int(round(35.0 / dt))):
        sk.observe(d2)
        sk.reference(22.0 + k * dt, g, np.zeros(6), g, d2)
        if not decisions or decisions[-1][1] != sk.state.d_dec:
            decisions.append((round(k * dt, 2), sk.state.d_dec, sk.hold_kind))
    assert [t for t, _, _ in decisions] == [0.0, 10.0, 30.0], decisions
    assert decisions[0][2] == 'hover' and decisions[1][1][2] == pytest.approx(3.25 + 1.75 * math.exp(-0.5),
                                                                         abs=0.01)
    t, d_dec, kind = decisions[2]
    np.testing.assert_allclose(d_dec, d2, atol=1e-12)
    assert kind == 'circle'


def test_a_new_target_during_a_blend_is_blended_into_from_where_the_blend_was(remus):
    # blend_time longer than decision_period: a second decision comes while the first blend is on.  The
    # reference target must not jump at it: the new blend starts from the target flown at that instant
    # (the partial blend A -> B), not from B.
    from auv_controller.station_keeping import SteadyTarget
    model, limits = remus
    sk = StationKeeping(model, limits, mode='auto', dt=0.05, blend_time=8.0, decision_period=2.0)
    A = SteadyTarget(0.0, 0.0, 0.3, (0.0, 0.05, 0.0), 0.70, 1.0, 0.09)
    B = SteadyTarget(0.05, 0.01, -0.2, (0.1, 0.0, 0.0), 0.66, 1.0, 0.25)
    C = SteadyTarget(0.02, 0.0, 0.1, (0.0, -0.1, 0.0), 0.68, 1.0, 0.15)
    s = sk.state
    s.t0, s.mode, s.target = 0.0, 'steady', A
    sk._switch(0.0, 'steady', 'circle', B)
    before = sk._current_target(2.0)
    assert before == A.blend(B, smoothstep(2.0 / 8.0)) and before != B
    sk._switch(2.0, 'steady', 'hover', C)
    assert sk._current_target(2.0) == before                   # continuous at the second switch
    assert sk._current_target(6.0) == before.blend(C, smoothstep(0.5)) and sk._current_target(10.0) == C


class _Until:
    """A reference at rest that moves until T_f (a creep of 1e-12 m/s) and holds after it."""

    def __init__(self, T_f):
        self.T_f = T_f

    def sample(self, t):
        V = np.zeros(6)
        if t < self.T_f:
            V[0] = 1e-12
        return np.eye(4), V, np.zeros(6)


def test_hold_settings_are_validated(remus):
    model, limits = remus
    with pytest.raises(ValueError, match='yaw_rate'):
        StationKeeping(model, limits, yaw_rate=float('nan'))
    with pytest.raises(ValueError, match='mode'):
        StationKeeping(model, limits, mode='hovering')
    with pytest.raises(ConfigError, match='hold'):
        ControllerConfig(hold='hover').validate()
    with pytest.raises(ConfigError, match='station_params'):
        ControllerCore(_Rest(), model, limits, ControllerConfig(station_params={'k_z': 1.0}))
    with pytest.raises(ConfigError, match='omega_z'):
        ControllerCore(_Rest(), model, limits, ControllerConfig(station_params={'omega_z': -1.0}))


class _Rest:
    T_f = 0.0

    def sample(self, t):
        return np.eye(4), np.zeros(6), np.zeros(6)


def test_smoothstep_ends():
    assert smoothstep(0.0) == 0.0 and smoothstep(1.0) == 1.0 and smoothstep(0.5) == 0.5
    h = 1e-6
    assert smoothstep(h) < 1e-16 and 0.0 <= smoothstep(1.0) - smoothstep(1.0 - h) < 1e-14
    xs = np.linspace(0.0, 1.0, 10001)
    ys = [smoothstep(x) for x in xs]
    assert min(ys) == 0.0 and max(ys) == 1.0 and np.all(np.diff(ys) >= 0.0)


# -- closed loop ----------------------------------------------------------------------------------------
DETERMINISTIC = {'sinusoid': {'amplitude': [6.0, 6.0, 0.0, 0.0, 0.0, 0.0], 'frequency_hz': 0.13},
                 'constant': {'value': [1.0, 1.0, 5.0, 0.0, 0.0, 0.0]}}


@pytest.fixture(scope='module')
def paper_plan():
    # The paper's plan, which ends at rest: the hand-over and the settled hold measured without the dynamic
    # stage's arrival (rising at its terminal heave rate, which steps M by ~2.5 N m at T_f, docs/DYNAMIC_STAGE.md)
    sc = load_scenario('paper')
    return sc, make_plan(sc, {'stage': 'kinematic'})


def _tau_steps(sc, plan, controller):
    res = run_scenario(sc, plan_result=plan, controller=controller)
    S, T_f = res.series, res.metrics['T_f']
    t = S['t']
    d = np.abs(np.diff(S['tau'], axis=0))          # d[k] = |tau[k+1] - tau[k]|
    k = int(np.argmax(t >= T_f))                   # first hold sample: d[k - 1] is the switch
    around = (t[1:] > T_f - 10.0) & (t[1:] < T_f + 10.0)
    around[k - 1] = False
    return d[k - 1], np.percentile(d[around], 99, axis=0)


def test_switch_to_the_hold_has_no_step_in_tau(paper_plan):
    # The paper's disturbances without the white part (so the per-step change is not noise): at T_f
    # the change of tau is within the 99th percentile of the per-step changes around it, on X, M, N.
    sc, plan = paper_plan
    sc = sc.with_changes(disturbances=DETERMINISTIC, duration=float(np.ceil(plan.trajectory.T_f)) + 10.0)
    step, typical = _tau_steps(sc, plan, None)
    for i in (0, 4, 5):
        assert step[i] <= max(typical[i], 1e-3), (i, step[i], typical[i])
    # The test can fail: switching at once (no blend) steps the yaw moment by several N m.
    step0, typical0 = _tau_steps(sc, plan, {'station_params': {'blend_time': 0.0}})
    assert step0[5] > 5.0 * typical0[5] and step0[5] > 1.0


def test_the_closed_loop_settles_on_the_chosen_circle_and_the_loiter_radius(paper_plan):
    # Constant disturbances only (no sinusoid, no noise): after T_f the vehicle settles on the steady state
    # the keeper chose, a circle about the goal of the radius it promised, at the goal's depth: the hover
    # (0.09 m) on the paper's constant part, the slow circle (0.28 m) on 0.65 of it; and the LOS loiter
    # (mode loiter) on its commanded 1 m circle in calm water.
    sc, plan = paper_plan
    T_f = plan.trajectory.T_f
    cases = ((1.0, None, 'hover'), (0.65, None, 'circle'),
             (0.0, {'station_params': {'mode': 'loiter', 'loiter_radius': 1.0, 'loiter_speed': 0.2}}, 'loiter'))
    for scale, ctl, kind in cases:
        s2 = sc.with_changes(disturbances={'constant': {'value': [scale, scale, 5.0 * scale, 0.0, 0.0, 0.0]}},
                             duration=float(np.ceil(T_f)) + 80.0)
        res = run_scenario(s2, plan_result=plan, controller=ctl)
        assert res.hold_mode == kind
        e = res.series['g'][:, :3, 3] - s2.gd[:3, 3]
        late = res.series['t'] >= res.series['t'][-1] - 20.0
        radius = np.linalg.norm(e[late][:, :2], axis=1)
        if kind == 'loiter':
            want = 1.0
        else:
            # the keeper's own choice for the constant (the observer's estimate of it is exact)
            _, ctl_model, limits = make_models(s2)
            st = ControllerCore(plan.trajectory, ctl_model, limits, controller_config(s2)).station
            want = choose_target(ctl_model, limits, (scale, scale, 5.0 * scale, 0.0, 0.0, 0.0), st.margins,
                                 st.hover_slack, st.tilt_margin, st.u_steady_max,
                                 hover_margin=st.hover_pitch_margin)[1].error_m
            assert want == pytest.approx({'hover': 0.09, 'circle': 0.28}[kind], abs=0.01)
        assert radius.mean() == pytest.approx(want, rel=0.03), (kind, radius.mean(), want)
        assert radius.max() - radius.min() < 0.02 * want + 0.005
        assert abs(e[late][:, 2].mean()) < 0.1


def test_hold_regression_guard(paper_plan):
    # A shortened paper mission (T_f + 40 s), three seeds: the hold keeps the vehicle near the goal
    # (today's hover: 0.1-0.3 m; the loiter it replaced: 1.2 m).  Not a tuning target: a guard.
    sc, plan = paper_plan
    sc = sc.with_changes(duration=float(np.ceil(plan.trajectory.T_f)) + 40.0)
    for seed in (0, 1, 2):
        res = run_scenario(sc, plan_result=plan, seed=seed)
        S, T_f = res.series, res.metrics['T_f']
        e = np.linalg.norm(S['g'][:, :3, 3] - sc.gd[:3, 3], axis=1)
        late = S['t'] >= T_f + 20.0
        assert e[late].mean() < 0.45 and e[-1] < 0.6, (seed, e[late].mean(), e[-1])


# -- the paper's vehicle file ---------------------------------------------------------------------------
def test_paper_vehicle_file_is_the_paper_values():
    # remus100_paper.yaml: every entry with a numeric `paper:` value in remus100.yaml takes it, every
    # other entry is remus100.yaml's (W stays 299 N: the printed 320 kg is a typo).
    ref = yaml.safe_load((CONFIG / 'remus100.yaml').read_text())['parameters']
    pap = yaml.safe_load((CONFIG / 'remus100_paper.yaml').read_text())['parameters']
    assert set(ref) == set(pap)
    changed = []
    for name, entry in ref.items():
        want = entry.get('paper', entry['value'])
        assert isinstance(want, (int, float)) and not isinstance(want, bool), name
        assert pap[name]['value'] == want, name
        if want != entry['value']:
            changed.append(name)
    assert sorted(changed) == ['Nvdot', 'Yrdot', 'z_G']
    assert pap['W']['value'] == 299.0 and 'typo' in ref['W']['paper_note']
    p = Remus100Params.from_yaml(CONFIG / 'remus100_paper.yaml')
    assert p.B - p.W == 7.0 and p.z_G == 0.0
    M = Remus100(p).M
    assert np.allclose(M, M.T) and np.linalg.eigvalsh(M).min() > 0.0


def test_observer_ablation_direction(paper_plan):
    # Issue 12 section 4 (benchmarks/mission.py observer_ablation has the numbers over 20 seeds): the
    # observer lowers the manoeuvre's velocity error on paper and paper-full, and does not make the
    # hold worse (two seeds, the paper mission cut at T_f + 40 s).
    sc, plan = paper_plan
    sc = sc.with_changes(duration=float(np.ceil(plan.trajectory.T_f)) + 40.0)
    full = load_scenario('paper-full')
    full = full.with_changes(duration=45.0)
    full_plan = make_plan(full)
    for seed in (0, 1):
        on = run_scenario(sc, plan_result=plan, seed=seed).metrics
        off = run_scenario(sc, plan_result=plan, seed=seed, variant='no-observer').metrics
        assert off['manoeuvre_rms_velocity_error'] > 1.15 * on['manoeuvre_rms_velocity_error'], seed
        assert on['hold_mean_position_error_m'] < off['hold_mean_position_error_m'], seed
        on_f = run_scenario(full, plan_result=full_plan, seed=seed).metrics
        off_f = run_scenario(full, plan_result=full_plan, seed=seed, variant='no-observer').metrics
        assert off_f['manoeuvre_rms_velocity_error'] > 2.5 * on_f['manoeuvre_rms_velocity_error'], seed


def test_the_step_average_feed_forward_at_a_dynamic_plans_last_step_is_the_plans_acceleration():
    # A dynamic plan ends moving (rising at its terminal heave rate, decelerating); after T_f the reference
    # is rest.  The step-average feed-forward (V*(t + h) - V*(t)) / h over the step that contains T_f would
    # be that jump (4.4 m/s^2 of heave on the paper's goal, the pitch moment driven to its limit for one
    # step): there the core uses the plan's own V*'(t), as the instant feed-forward does (the two differ
    # only by where N is evaluated: ~0.01 N, N m; the jump differed by newtons).
    sc = load_scenario('paper')
    plan = make_plan(sc, {'stage': 'dynamic'})
    tr = plan.trajectory
    dt = sc.control_dt
    k_last = int(np.ceil(tr.T_f / dt)) - 1            # the grid step whose interval contains T_f
    _, ctl_model, limits = make_models(sc)

    def tau_at(t, feedforward):
        cfg = replace(controller_config(sc), feedforward=feedforward, observer=False)
        core = ControllerCore(tr, ctl_model, limits, cfg)
        g, V, _ = tr.sample(t)
        return core.step(t, g, V).tau_demand

    t_last = k_last * dt
    assert t_last < tr.T_f <= t_last + dt and np.any(tr.sample(t_last)[1])
    assert np.abs(tau_at(t_last, 'step-average') - tau_at(t_last, 'instant')).max() < 0.05
