"""Station keeping after T_f (issue 12): the hover balance, the auto decision, the smooth switch,
a closed-loop regression guard, and the paper's vehicle file."""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from auv_bringup.batch import make_plan, run_scenario
from auv_bringup.scenarios import load_scenario
from auv_controller.core import ConfigError, ControllerConfig, ControllerCore
from auv_controller.station_keeping import StationKeeping, smoothstep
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


def test_auto_decision_hover_or_loiter(remus):
    model, limits = remus
    for d_z, expected in ((5.0, 'hover'), (0.0, 'loiter')):
        sk = StationKeeping(model, limits, mode='auto', dt=0.05)
        d = np.array([0.0, 0.0, d_z, 0.0, 0.0, 0.0])
        for _ in range(int(round(12.0 / 0.05))):                       # past warm-up + decision_time
            sk.observe(d)
        g = _pose()
        sk.reference(12.0, g, np.zeros(6), g, d)
        assert sk.state.mode == expected and sk.state.decided
    # A hold that starts before the estimate matured hovers provisionally and decides later, blending.
    sk = StationKeeping(model, limits, mode='auto', dt=0.05, blend_time=4.0)
    d = np.zeros(6)
    g = _pose()
    for k in range(int(round(20.0 / 0.05))):
        sk.observe(d)
        V, _ = sk.reference(k * 0.05, g, np.zeros(6), g, d)
        if k == 0:
            assert sk.state.mode == 'hover' and not sk.state.decided
    assert sk.state.mode == 'loiter' and sk.state.prev_mode is None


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
    sc = load_scenario('paper')
    return sc, make_plan(sc)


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
