"""The vectorised closed loop (issue 14): every kernel against its scalar reference, and whole runs.

* ``auv_msgs_py.se3``'s ``*_many`` kernels and ``auv_msgs_py.se3_kernels`` (numba) = the single-twist
  paths, bit for bit (small and large angles, near pi);
* ``auv_sim.fleet.PlantStack`` = ``Plant`` per run, bit for bit, compiled and numpy (random commands,
  the paper's disturbances per seed and scale);
* ``auv_bringup.fleet.run_fleet`` = ``campaign_results.run_row`` (``batch.run_scenario``) per run, for the four
  variants in one stack, disturbance scales, model mismatch, gains and goals, through the hold phase
  (hover and loiter) and fully actuated: within 1e-9 m (the contract), and in fact bit for bit;
* failures: a diverging run and a failed plan are rows, the other runs of the stack unaffected.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from auv_bringup.campaign import campaign_from_dict
from auv_bringup.campaign_results import plan_for, run_row
from auv_bringup.fleet import run_fleet, unsupported
from auv_msgs_py import se3_single


def _plans(c, rows):
    cache, out = {}, []
    for r in rows:
        k = c.plan_key(r)
        if k not in cache:
            cache[k] = plan_for(c, r)
        out.append(cache[k])
    return out


@pytest.mark.parametrize('scale', [1e-3, 0.05, 0.3, 1.0, 3.0])
def test_se3_numba_kernels_equal_the_single_paths_bit_for_bit(scale):
    from auv_msgs_py import se3_kernels as K
    if not K.AVAILABLE:
        pytest.skip('numba not available')
    rng = np.random.default_rng(int(scale * 1000) + 1)
    out = np.empty((1, 4, 4))
    for x in rng.normal(size=(300, 6)) * scale:
        K.exp_into(*x, 0.5, out, 0)
        assert np.array_equal(out[0], se3_single.exp_single(x))
        assert K.so3_rotate(*x[3:], *x[:3], 0.5) == se3_single.so3_rotate_single(x[3:], x[:3])
        T = se3_single.exp_single(x)
        assert K.log(*T[:3].ravel(), 0.5) == se3_single.log_single(T)
    w = rng.normal(size=(300, 3))
    w = w / np.linalg.norm(w, axis=1)[:, None] * (np.pi - rng.uniform(0.0, 1e-3, (300, 1)))
    for x in w:                          # the log's branch near pi
        R = np.reshape(se3_single.so3_exp_single(x), (3, 3))
        assert K.so3_log(*R.ravel(), 0.5) == se3_single.so3_log_single(R)


def test_the_compiled_pose_product_is_numpys_matmul_bit_for_bit_where_used():
    from auv_msgs_py import se3_kernels as K
    if not K.matmul_matches_numpy():
        pytest.skip('this BLAS forms 4x4 products otherwise: the plant keeps np.matmul')
    rng = np.random.default_rng(11)
    A, B = rng.normal(size=(2, 3000, 4, 4)) * rng.uniform(0.0, 5.0, size=(2, 3000, 1, 1))
    A[::3, 1] = 0.0
    B[1::3, :, 2] = -0.0
    out = np.empty_like(A)
    for j in range(len(A)):
        K.matmul4_into(A, B, out, j)
    assert np.array_equal(out.view(np.int64), np.matmul(A, B).view(np.int64))


@pytest.mark.parametrize('compiled', ['numba', 'numba-np-matmul'])
def test_plant_stack_equals_the_scalar_plant_bit_for_bit(compiled, monkeypatch):
    from auv_msgs_py import se3_kernels
    from auv_sim.disturbances import DisturbanceConfig, Disturbances
    from auv_sim.fleet import DisturbanceStack, ModelStack, PlantStack
    from auv_sim.plant import Plant
    from auv_sim.vehicle import load_vehicle
    if not se3_kernels.AVAILABLE:
        pytest.skip('numba not available')
    if compiled == 'numba-np-matmul':
        monkeypatch.setattr(se3_kernels, '_MATMUL_OK', False)
    veh = load_vehicle(None, 'underactuated')
    base = DisturbanceConfig.preset('paper')
    from dataclasses import replace
    cfgs = [replace(base, random_amplitude=tuple(a * s for a in base.random_amplitude),
                    constant_value=tuple(a * s for a in base.constant_value)) for s in (0.5, 1.0, 2.0, 1.0, 0.0)]
    n = len(cfgs)
    plants = [Plant(veh.model, veh.limits, Disturbances(c, seed=s, dt=0.01), dt=0.01) for s, c in enumerate(cfgs)]
    stack = PlantStack(ModelStack([veh.model], n), np.tile(veh.limits.tau_max, (n, 1)),
                       np.tile(veh.limits.actuated, (n, 1)),
                       DisturbanceStack([Disturbances(c, seed=s, dt=0.01) for s, c in enumerate(cfgs)]), 0.01,
                       np.tile(np.eye(4), (n, 1, 1)))
    rng = np.random.default_rng(0)
    for _ in range(1100):               # 11 s, across a random block boundary (1024 steps)
        tau = rng.normal(size=(n, 6)) * 6.0
        for j, p in enumerate(plants):
            p.step(tau[j].tolist())
        stack.step_array(stack.saturate_array(tau)[0])
    assert np.array_equal(stack.g, np.array([p.g for p in plants]))
    assert np.array_equal(np.array(stack.nu).T, np.array([p.nu for p in plants]))
    # the model's N0 on both paths: each run's N_single
    nu, k = rng.normal(size=(n, 6)), rng.normal(size=(n, 3))
    N0 = np.array(stack.model.N0(*nu.T, *k.T)).T
    assert np.array_equal(N0, np.array([veh.model.N_single(a.tolist(), b.tolist()) for a, b in zip(nu, k)]))


def _compare(c, rows, vec, sca):
    worst = 0.0
    for r, a, b in zip(rows, vec, sca):
        assert a['status'] == b['status'] == 'ok', (r, a['reason'], b['reason'])
        assert a['engine'] == 'vectorised' and b['engine'] == 'scalar'
        for key in ('final_position_error_m', 'max_position_error_m', 'hold_max_position_error_m',
                    'hold_mean_position_error_m', 'rms_position_error_m'):
            if b[key] is None:
                assert a[key] is None
                continue
            worst = max(worst, abs(a[key] - b[key]))
            assert abs(a[key] - b[key]) <= 1e-9, (r['run'], key, a[key], b[key])
        for key, v in b.items():
            if key in ('engine', 'wall_time_s', 'realtime_factor'):
                continue
            if isinstance(v, float):
                assert a[key] == pytest.approx(v, rel=1e-9, abs=1e-12), (r['run'], key)
            else:
                assert a[key] == v, (r['run'], key)
        assert a['hold_mode'] == b['hold_mode']
    return worst


@pytest.mark.slow
def test_vectorised_runs_equal_the_scalar_loop_variants_mismatch_goals_and_the_hold():
    """Four variants in one stack, two draws of disturbance scale, model mismatch, K0 and goal, 46 s:
    the manoeuvre (T_f 30-40 s), the blend and the station keeper's hold (the hover at scale 1.3, the slow
    circle at 0.4, where no tilt balances the heave at rest)."""
    body = {'name': 'eq', 'scenario': 'paper', 'duration': 46.0, 'samples': 2, 'seed': 3,
            'grid': {'variant': ['full', 'no-observer', 'no-pose-feedback', 'paper-literal']},
            'sample': {'disturbance_scale': {'choice': [0.4, 1.3]}, 'model_scale': {'uniform': [0.8, 1.2]},
                       'controller.K0': {'uniform': [3.0, 7.0]}, 'goal.xyz': {'uniform': [[12, 20], [-4, 4], [0, 2]]}}}
    c = campaign_from_dict(body)
    assert unsupported(c) is None
    rows = list(c.rows())
    plans = _plans(c, rows)
    vec = run_fleet(c, rows, plans)
    sca = [run_row(c, r, p) for r, p in zip(rows, plans)]
    worst = _compare(c, rows, vec, sca)
    assert worst == 0.0                       # bit for bit, in fact
    modes = {a['hold_mode'] for a in vec}
    assert {'hover', 'circle'} <= modes and None in modes     # both holds, and the variants without station


@pytest.mark.slow
def test_vectorised_station_keeper_equals_the_scalar_one_through_its_decisions():
    """Issue 19's keeper, 90 s: the slow circle (scale 0.65), the hover (1.0), the loiter (1.8) and the edge
    between hover and loiter (1.38, 1.41), each re-deciding every 2 s on any change of the estimate (targets
    switch and blend about 20 times a run, and at the edge the mode switches between the steady-state law and
    the loiter and blends back), with model mismatch: every run the scalar loop's, bit for bit."""
    scales = (0.65, 1.0, 1.8, 1.38, 1.41)
    body = {'name': 'sk', 'scenario': 'paper', 'duration': 90.0, 'samples': len(scales), 'seed': 5,
            'grid': {'controller.station.decision_period': [2.0], 'controller.station.decision_tolerance': [0.0],
                     'controller.station.switch_margin': [0.0], 'controller.station.blend_time': [3.0]},
            'sample': {'disturbance_scale': {'choice': list(scales)}, 'model_scale': {'uniform': [0.9, 1.1]}}}
    c = campaign_from_dict(body)
    rows = [dict(r, disturbance_scale=s) for r, s in zip(c.rows(), scales)]
    plans = _plans(c, rows)
    vec = run_fleet(c, rows, plans)
    sca = [run_row(c, r, p) for r, p in zip(rows, plans)]
    assert _compare(c, rows, vec, sca) == 0.0
    assert [a['hold_mode'] for a in vec][:3] == ['circle', 'hover', 'loiter']


def test_vectorised_fully_actuated_and_short_runs_equal_the_scalar_loop():
    body = {'name': 'full', 'scenario': 'paper-full', 'duration': 6.0, 'samples': 3,
            'grid': {'variant': ['full', 'no-observer']}, 'sample': {'disturbance_scale': {'uniform': [0.5, 2.0]}}}
    c = campaign_from_dict(body)
    rows = list(c.rows())
    plans = _plans(c, rows)
    t0 = time.perf_counter()
    vec = run_fleet(c, rows, plans)
    elapsed = time.perf_counter() - t0
    assert _compare(c, rows, vec, [run_row(c, r, p) for r, p in zip(rows, plans)]) <= 1e-9
    # one stack: each run is charged its share of the stack's loop, so the shares add up to less than the call
    wall = [r['wall_time_s'] for r in vec]
    assert len(set(wall)) == 1 and 0.0 < sum(wall) <= elapsed
    assert all(r['realtime_factor'] == 6.0 / r['wall_time_s'] for r in vec)


def test_without_numba_a_campaign_runs_its_rows_on_the_scalar_path(monkeypatch):
    """No numpy twin of the compiled loop (issue 20): without numba the vectorised loop says why it cannot run
    and the campaign's engine falls back to the scalar path; the plant stack refuses to be built."""
    from auv_bringup.campaign_cli import _engine
    from auv_bringup.fleet import unsupported
    from auv_msgs_py import se3_kernels
    from auv_sim.fleet import ModelStack, PlantStack
    from auv_sim.vehicle import load_vehicle
    c = campaign_from_dict({'name': 'np', 'scenario': 'paper', 'duration': 2.0, 'samples': 2, 'seed': 5})
    monkeypatch.setattr(se3_kernels, 'AVAILABLE', False)
    assert 'needs numba' in unsupported(c)
    assert _engine(c, 'auto') == 'scalar'
    with pytest.raises(ValueError, match='--engine vectorised: the vectorised loop needs numba'):
        _engine(c, 'vectorised')
    veh = load_vehicle(None, 'underactuated')
    with pytest.raises(ValueError, match='needs numba'):
        ModelStack([veh.model])
    with pytest.raises(ValueError, match='needs numba'):
        PlantStack(None, np.zeros((1, 6)), np.ones((1, 6), bool), None, 0.01, np.eye(4)[None])


def test_a_diverging_run_and_a_plan_failure_in_a_stack_leave_the_others_alone():
    from auv_bringup.campaign_results import PlanFailure
    body = {'name': 'div', 'scenario': 'paper', 'duration': 3.0, 'grid': {'disturbance_scale': [1.0, 1e6, 0.5]}}
    c = campaign_from_dict(body)
    rows = list(c.rows())
    plans = _plans(c, rows)
    vec = run_fleet(c, rows, plans)
    sca = [run_row(c, r, p) for r, p in zip(rows, plans)]
    assert [r['status'] for r in vec] == [r['status'] for r in sca] == ['ok', 'diverged', 'ok']
    assert 'finite' in vec[1]['reason'] and vec[1].get('final_position_error_m') is None
    # labelled by the check that caught it first, the state at the first control step after the blow-up (as
    # the scalar loop's core refuses it); the later checks of the diverged lane do not relabel it
    first = 'ValueError: controller step needs a finite pose (4, 4) and twist (6,)'
    assert sca[1]['reason'].startswith(first) and vec[1]['reason'] == first + ' (non-finite state at t = 0.05 s)'
    for j in (0, 2):
        assert vec[j]['final_position_error_m'] == sca[j]['final_position_error_m']
    failed = run_fleet(c, rows[:1], [PlanFailure('PlanningError: no start converged')])
    assert failed[0]['status'] == 'plan_failed' and 'no start converged' in failed[0]['reason']


def test_unsupported_campaigns_say_why():
    body = {'name': 'u', 'scenario': 'paper', 'duration': 2.0, 'grid': {'controller.los.hold_mode': ['shuttle']},
            'sample': {}}
    c = campaign_from_dict(dict(body, grid={'controller.hold': ['guidance'], 'controller.los.hold_mode': ['shuttle']}))
    assert 'shuttle' in unsupported(c)
    assert unsupported(campaign_from_dict({'name': 'ok', 'scenario': 'paper', 'duration': 2.0})) is None


def _hold_stack(vehicle, d0s, pitch=-0.8, **station):
    """A stack of cores holding the goal (hover, no blend), each observer starting at its ``d0`` (so the
    first step's estimate is ``d0``), the vehicle at the goal at rest, pitched nose down by ``pitch``."""
    from auv_controller.core import ControllerCore
    from auv_controller.fleet import ControllerStack
    from auv_controller.settings import default_config
    from auv_sim.fleet import ModelStack
    from auv_sim.vehicle import load_vehicle
    veh = load_vehicle(vehicle, 'underactuated')
    cfg = default_config().merged({'station_params': dict({'mode': 'hover', 'blend_time': 0.0},
                                                                      **station)})
    hold = type('Hold', (), {'T_f': 0.0, 'sample': lambda self, t: (np.eye(4), np.zeros(6), np.zeros(6))})()
    cores = [ControllerCore(hold, veh.model, veh.limits, cfg) for _ in d0s]
    for core, d0 in zip(cores, d0s):
        core.observer.reset(d0=np.asarray(d0, dtype=float))
    stack = ControllerStack(cores, ModelStack([veh.model] * len(cores)))
    n = len(cores)
    g = np.tile(np.eye(4), (n, 1, 1))
    c, s = np.cos(pitch), np.sin(pitch)
    g[:, :3, :3] = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
    g[:, :3, 3] = (20.0, 0.0, 0.0)
    z = np.zeros((n, 6))
    tau, _, _, d_hat, V_ref = stack.step(0.0, g, z, g.copy(), z, z, z)
    assert np.array_equal(d_hat, np.asarray(d0s, dtype=float))
    return cores[0].station, g, V_ref


def test_vectorised_hover_of_a_roll_neutral_vehicle_balances_sway_with_the_heel():
    """The paper's vehicle (z_G = 0) has no righting moment: the hover asks for the heel whose buoyancy
    balances the sway estimate, k_y,d = -d_Y / (W - B) (1/7 for the paper's 1 N; the other way for -1 N),
    and k_z,d = -d_Z / (W - B) = 5/7 for the heave; the tilt loop turns the down vector k = (k_x, k_y, k_z)
    towards k_d (k_x,d > 0, nose down): issue 19's law on the tilt angle, q_ref = k_R (atan2(k_x, k_z) -
    atan2(k_x,d, k_z,d)), and r_ref = -k_R (k_y,d - k_y) / k_x (no spin).  Hand computed at rest at the goal,
    where the position loop and the hydrodynamic forces ask for nothing."""
    d0s = [[1.0, 1.0, 5.0, 0.0, 0.0, 0.0], [1.0, -1.0, 5.0, 0.0, 0.0, 0.0], [0.0, 0.0, 5.0, 0.0, 0.0, 0.0]]
    from auv_msgs_py.paths import config_file
    st, g, V_ref = _hold_stack(config_file('auv_sim', 'remus100_paper.yaml'), d0s)
    assert st.roll_neutral and st.delta == -7.0
    kx, ky, kz = g[0, 2, :3]
    for d0, V in zip(d0s, V_ref):
        ky_d, kz_d = -d0[1] / st.delta, -d0[2] / st.delta
        kx_d = math.sqrt(1.0 - ky_d ** 2 - kz_d ** 2)
        assert V[0] == 0.0 and V[1:4].tolist() == [0.0, 0.0, 0.0]
        assert V[4] == pytest.approx(st.k_R * (math.atan2(kx, kz) - math.atan2(kx_d, kz_d)), rel=1e-12, abs=1e-15)
        assert V[5] == pytest.approx(-st.k_R * (ky_d - ky) / kx, rel=1e-12, abs=1e-15)
    assert V_ref[0, 5] < 0.0 < V_ref[1, 5] and V_ref[2, 5] == 0.0
    assert V_ref[0, 4] > V_ref[2, 4]          # the heel takes a share of k: the nose comes up further (k_x,d less)


def test_vectorised_hover_of_a_roll_stable_vehicle_spins_instead():
    """Prestero's REMUS (z_G > 0): the righting moment keeps the heel, so the sway estimate asks for no
    heel; the heading turns at yaw_rate about the vertical, omega = yaw_rate k (q_ref = yaw_rate k_y + k_R
    (atan2(k_x, k_z) - atan2(k_x,d, 5/7)), r_ref = yaw_rate k_z)."""
    d0s = [[1.0, 1.0, 5.0, 0.0, 0.0, 0.0], [1.0, -1.0, 5.0, 0.0, 0.0, 0.0]]
    st, g, V_ref = _hold_stack(None, d0s, yaw_rate=0.25)
    assert not st.roll_neutral
    kx, ky, kz = g[0, 2, :3]
    kz_d = 5.0 / 7.0
    kx_d = math.sqrt(1.0 - ky ** 2 - kz_d ** 2)            # k_y,d = k_y: the heel is the vehicle's own
    for V in V_ref:
        assert V[4] == pytest.approx(0.25 * ky + st.k_R * (math.atan2(kx, kz) - math.atan2(kx_d, kz_d)), rel=1e-12)
        assert V[5] == pytest.approx(0.25 * kz, rel=1e-12)


class _Paused:
    """A plan's reference that stops at ``t1`` (the goal of the moment held at rest) and goes on at ``t2``."""

    def __init__(self, traj, t1, t2):
        self.traj, self.t1, self.t2 = traj, t1, t2
        self.T_f = traj.T_f + (t2 - t1)

    def sample(self, t):
        if t < self.t1:
            return self.traj.sample(t)
        if t < self.t2:
            return self.traj.sample(self.t1)[0], np.zeros(6), np.zeros(6)
        return self.traj.sample(t - (self.t2 - self.t1))


def test_a_run_that_rests_then_moves_on_resumes_as_the_scalar_core_does():
    """Run 0's reference pauses long enough for the station keeper to rest (the tracking law not stepped),
    then moves on; run 1 never stops.  While a run rests, no state of its tracking law moves (the crab
    warm start, advanced for every run instead of the stepped ones, survived every campaign test: a
    campaign's plan never moves again after T_f); on resuming, each run is the scalar core's."""
    from auv_bringup.run_config import controller_config
    from auv_bringup.scenarios import load_scenario
    from auv_controller.core import ControllerCore
    from auv_controller.fleet import ControllerStack
    from auv_sim.disturbances import DisturbanceConfig, Disturbances
    from auv_sim.fleet import ModelStack
    from auv_sim.plant import Plant
    from auv_sim.vehicle import load_vehicle
    sc = load_scenario('paper')
    c = campaign_from_dict({'name': 'p', 'scenario': 'paper', 'duration': 1.0})
    from auv_planner.reference import PrecomputedTrajectory
    traj = PrecomputedTrajectory(plan_for(c, c.row(0)).trajectory, sc.control_dt, int(round(15.0 / sc.control_dt)))
    cfg = controller_config(sc, 'full').merged({'station_params': {'blend_time': 2.0}})     # rests 2 s after
    veh = load_vehicle(None, 'underactuated')
    dt, ratio = sc.control_dt, sc.control_ratio
    refs = [_Paused(traj, 5.0, 10.0), _Paused(traj, 1e9, 1e9)]
    cores = [ControllerCore(r, veh.model, veh.limits, cfg) for r in refs]
    stack = ControllerStack([ControllerCore(r, veh.model, veh.limits, cfg) for r in refs],
                            ModelStack([veh.model] * 2))
    plants = [Plant(veh.model, veh.limits, Disturbances(DisturbanceConfig.preset('paper'), seed=s, dt=sc.plant_dt),
                    dt=sc.plant_dt) for s in (0, 1)]
    resting, worst = [], 0.0
    for k in range(int(round(14.0 / dt))):
        t = k * dt
        g = np.array([p.g for p in plants])
        nu = np.array([p.nu for p in plants])
        samples = [r.sample(t) for r in refs]
        G_s, V_s, Vd_s = (np.array([s[i] for s in samples]) for i in range(3))
        V_next = np.array([r.sample(t + dt)[1] for r in refs])
        crab_before = (stack.los.v.copy(), stack.los.w.copy())
        tau, _, _, _, V_ref = stack.step(t, g, nu, G_s, V_s, Vd_s, V_next)
        rest0 = bool(stack.station.active[0] and stack.station.blend(t)[0] >= 1.0) and not V_s[0].any()
        if rest0:
            resting.append(t)
            assert stack.los.v[0] == crab_before[0][0] and stack.los.w[0] == crab_before[1][0], t
        for j, (core, plant) in enumerate(zip(cores, plants)):
            out = core.step(t, g[j], nu[j])
            worst = max(worst, float(np.abs(out.V_ref - V_ref[j]).max()), float(np.abs(out.tau - tau[j]).max()))
            assert np.allclose(out.V_ref, V_ref[j], rtol=1e-12, atol=1e-12), (j, t)
            assert np.allclose(out.tau, tau[j], rtol=1e-12, atol=1e-12), (j, t)
            for _ in range(ratio):
                plant.step(out.tau)
    assert resting and resting[0] < 8.0 and resting[-1] > 9.0          # run 0 rested, then moved on
    assert worst <= 1e-12


def test_a_duration_off_the_float_grid_gets_its_rounded_number_of_control_steps(monkeypatch):
    """2.3 s / 0.05 s is 45.99999999999999 in floating point: the run has 46 control steps (the scalar loop's
    round(duration / dt)), not 45."""
    import auv_bringup.metrics as metrics
    from auv_bringup.campaign_results import metric_columns_cached
    metric_columns_cached()                  # its own synthetic compute_metrics call, before the spy
    seen = []
    real = metrics.compute_metrics
    monkeypatch.setattr(metrics, 'compute_metrics', lambda S, *a, **k: seen.append(S['t'].copy()) or real(S, *a, **k))
    c = campaign_from_dict({'name': 'grid', 'scenario': 'paper', 'duration': 2.3})
    assert 2.3 / 0.05 < 46
    (rec,) = run_fleet(c, [c.row(0)], _plans(c, [c.row(0)]))
    assert rec['status'] == 'ok' and len(seen) == 1
    assert len(seen[0]) == 46 and seen[0][-1] == 45 * 0.05


def test_vectorised_hold_hovers_only_where_a_tilt_balances_the_heave():
    """The auto decision against its physics: the tilted buoyancy (B - W) cos(theta) = 7 cos(theta) N balances
    the heave at rest only within the tilt the pitch moment allows and up to the whole buoyancy
    (station_keeping's docstring: a heave of [3.96, 7] N, a disturbance scale of 0.79-1.4 of the paper's 5 N,
    less the margins).  Scale 1.0 hovers; 0.4 (2 N, too little heave for the tilt) flies issue 19's slow circle
    (the hull's lift makes up the heave); 1.6 (8 N, more than the whole buoyancy) has no steady state within
    u_steady_max and loiters.  The run lasts until the estimate is ready (1 s + decision_time = 21 s, after
    T_f: the hold hovers provisionally, then decides).  The paper's plan (kinematic-plan): 3 m ahead it arrives in
    14 s, the dynamic stage's loop in 41 s."""
    body = {'name': 'dec', 'scenario': 'paper', 'duration': 26.0,
            'grid': {'disturbance_scale': [0.4, 1.0, 1.6], 'goal.xyz': [[3.0, 0.0, 0.0]],
                     'variant': ['kinematic-plan']}}
    c = campaign_from_dict(body)
    rows = list(c.rows())
    plans = _plans(c, rows)
    decision_t = 1.0 + c.base.controller.get('station.decision_time', 20.0) if hasattr(c.base, 'controller') else 21.0
    assert plans[0].trajectory.T_f < decision_t < c.duration - 2.0     # a late decision, made within the run
    assert [r['hold_mode'] for r in run_fleet(c, rows, plans)] == ['circle', 'hover', 'loiter']


def test_vectorised_runs_with_different_model_seeds_get_different_models():
    """model_seed draws each coefficient of the controller's model on its own (model_scale 1.2: within
    +-20 %): two seeds are two models, in one stack as in the scalar loop (the set-up memo must not hand the
    first seed's model to the second)."""
    body = {'name': 'ms', 'scenario': 'paper', 'duration': 6.0, 'grid': {'model_seed': [1, 2, 1]},
            'sample': {'model_scale': {'choice': [1.2]}}}
    c = campaign_from_dict(body)
    rows = list(c.rows())
    plans = _plans(c, rows)
    vec = run_fleet(c, rows, plans)
    a, b, a2 = (r['final_position_error_m'] for r in vec)
    assert a != b and a == a2
    _compare(c, rows, vec, [run_row(c, r, p) for r, p in zip(rows, plans)])


def _stack(variants, scenario='paper', **station):
    """A ControllerStack of the scenario's cores for ``variants`` (their structures share one stack) and the cores."""
    from auv_bringup.run_config import controller_config
    from auv_bringup.scenarios import load_scenario
    from auv_controller.core import ControllerCore
    from auv_controller.fleet import ControllerStack
    from auv_sim.fleet import ModelStack
    from auv_sim.vehicle import load_vehicle
    sc = load_scenario(scenario)
    veh = load_vehicle(None, sc.actuation)
    hold = type('Hold', (), {'T_f': 0.0, 'sample': lambda self, t: (np.eye(4), np.zeros(6), np.zeros(6))})()
    cores = [ControllerCore(hold, veh.model, veh.limits,
                            controller_config(sc, v).merged({'station_params': station} if station else None))
             for v in variants]
    return ControllerStack(cores, ModelStack([veh.model] * len(cores))), cores


def test_stacked_observer_relaxes_to_a_constant_disturbance_in_closed_form():
    """(16)-(17) discretised exactly: with nu, N and tau constant (steady motion, nu != 0) the implied
    disturbance is d* = -(N + tau), and from d_hat = 0 both holds give d_hat_k = d* (I - Phi^k), Phi =
    exp(-K0 h) per axis (K0 diagonal): the first sample sets q so that d_hat = d0 whatever nu."""
    stack, cores = _stack(['full', 'paper-literal'])            # observer holds foh and zoh
    assert [c.observer.hold for c in cores] == ['foh', 'zoh']
    n, h = 2, cores[0].config.dt
    K0 = np.array([np.diag(c.observer.K0) for c in cores])
    rng = np.random.default_rng(4)
    nu = np.tile(rng.normal(size=6), (n, 1))
    N = np.tile(rng.normal(size=6) * 3.0, (n, 1))
    tau = np.tile(rng.normal(size=6) * 2.0, (n, 1))
    d_star = -(N + tau)
    for k in range(40):
        d_hat = stack.observer.update(nu, N, tau)
        assert np.allclose(d_hat, d_star * (1.0 - np.exp(-K0 * h * k)), rtol=1e-12, atol=1e-12), k


def test_stacked_hold_decision_estimate_and_its_timing():
    """The auto decision's estimate (issue 19's keeper: all six components of d_hat, not d_Z alone) averaged
    from the end of the observer's first second (its start-up, left out), a running mean while it is
    shorter than decision_time; a hold that starts at once hovers provisionally and has decided on a mature
    estimate when it has decision_time behind it, at 1 s + 20 s (the default decision_time)."""
    stack, cores = _stack(['full'])
    st, dt = stack.station, cores[0].config.dt
    assert cores[0].station.decision_time == 20.0
    warm = int(round(1.0 / dt))
    ramp = np.linspace(0.0, 3.0, 50)
    samples = np.r_[np.full((warm, 6), 100.0), np.outer(ramp, [1.0, -2.0, 1.0, 0.5, 0.0, 3.0])]
    for x in samples:
        st.observe(x[None])
    np.testing.assert_allclose(st.d_slow[0], samples[warm:].mean(axis=0), rtol=1e-12, atol=1e-15)
    # the timing, through the stack: the reference holds the goal from t = 0
    stack, _ = _stack(['full'])
    g, z = np.eye(4)[None], np.zeros((1, 6))
    decided = None
    for k in range(int(round(22.0 / dt))):
        stack.step(k * dt, g, z, g, z, z, z)
        if decided is None and stack.station.decided[0]:
            decided = k * dt
    assert decided == pytest.approx(21.0 - dt, abs=1e-9)        # the 420th sample


@pytest.mark.slow
def test_vectorised_runs_equal_the_scalar_loop_on_dynamic_plans():
    """The dynamic stage's plans (sideslip and heave in V*: the crab balance with the plan's acceleration, the
    course offset relative to v*, the pitch trim about the plan's own heave balance) and kinematic ones in
    one stack, calm and disturbed, through the arrival and into the hold: bit for bit."""
    body = {'name': 'eqdyn', 'scenario': 'calm', 'duration': 90.0, 'samples': 2, 'seed': 5,
            'grid': {'variant': ['dynamic-plan', 'kinematic-plan']},
            'sample': {'disturbance_scale': {'choice': [0.0, 1.0]},
                       'goal.xyz': {'uniform': [[-15, 15], [-15, 15], [-10, 10]]}}}
    c = campaign_from_dict(body)
    assert unsupported(c) is None
    rows = list(c.rows())
    plans = _plans(c, rows)
    assert {type(p.trajectory).__name__ for p in plans} == {'DynamicTrajectory', 'Trajectory'}
    vec = run_fleet(c, rows, plans)
    sca = [run_row(c, r, p) for r, p in zip(rows, plans)]
    assert _compare(c, rows, vec, sca) == 0.0


def test_vectorised_hover_of_a_roll_neutral_vehicle_off_the_goal_and_moving_equals_the_scalar_keeper():
    """The heel that balances sway, k_y,d = (f_y - N_Y - d_Y) / (W - B), with both forces at work: off the
    goal in y and moving (the demanded sway force f_y = -m22 (omega^2 y_b + 2 zeta omega v) and the
    hydrodynamic sway force N_Y of the twist are nonzero; at rest at the goal, as in the hand computation
    above, both vanish and their signs go unseen).  The stack's V_ref equals each scalar core's."""
    from auv_controller.core import ControllerCore
    from auv_controller.fleet import ControllerStack
    from auv_controller.settings import default_config
    from auv_msgs_py.paths import config_file
    from auv_sim.fleet import ModelStack
    from auv_sim.vehicle import load_vehicle
    veh = load_vehicle(config_file('auv_sim', 'remus100_paper.yaml'), 'underactuated')
    cfg = default_config().merged({'station_params': {'mode': 'hover', 'blend_time': 0.0}})
    hold = type('Hold', (), {'T_f': 0.0, 'sample': lambda self, t: (np.eye(4), np.zeros(6), np.zeros(6))})()
    d0s = [[0.5, 0.3, 5.0, 0.0, 0.0, 0.0], [0.5, -0.3, 5.0, 0.0, 0.0, 0.0]]
    nus = np.array([[0.05, 0.02, -0.01, 0.005, -0.01, 0.01], [0.05, -0.015, 0.01, -0.005, 0.01, -0.01]])
    ys = [0.1, -0.08]

    def cores():
        out = [ControllerCore(hold, veh.model, veh.limits, cfg) for _ in d0s]
        for core, d0 in zip(out, d0s):
            core.observer.reset(d0=np.asarray(d0, dtype=float))
        return out
    n = len(d0s)
    g = np.tile(np.eye(4), (n, 1, 1))
    c, s = np.cos(-0.8), np.sin(-0.8)
    g[:, :3, :3] = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
    for j, y in enumerate(ys):
        g[j, :3, 3] = (0.2, y, 0.1)
    scalar = [core.step(0.0, g[j], nus[j]).V_ref for j, core in enumerate(cores())]
    stacked = cores()
    stack = ControllerStack(stacked, ModelStack([veh.model] * n))
    assert stacked[0].station.roll_neutral
    z = np.zeros((n, 6))
    V_ref = stack.step(0.0, g, nus, np.tile(np.eye(4), (n, 1, 1)), z, z, z)[4]
    np.testing.assert_allclose(V_ref, np.array(scalar), rtol=1e-9, atol=1e-12)
    assert np.all(np.abs(V_ref[:, 5]) > 1e-3)          # the heel loop acts: the balance is in r_ref
