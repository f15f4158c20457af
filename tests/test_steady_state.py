"""auv_sim.steady_state (issue 19): the steady states of the underactuated REMUS under a body-fixed
disturbance, checked against hand-computed balances, against the plant (a steady state held with its
constant inputs stays one) and against the numbers of the issue's independent analysis."""

import math

import numpy as np
import pytest

from auv_msgs_py import se3
from auv_sim.actuators import ActuatorLimits
from auv_sim.disturbances import DisturbanceConfig, Disturbances
from auv_sim.plant import Plant
from auv_sim.remus100 import Remus100, Remus100Params
from auv_sim.steady_state import (
    as_input_limits,
    best_hold,
    hold_options,
    static_hover,
    steady_rows,
    tilt_bound,
    unsupported_model,
)

D_PAPER = np.array([1.0, 1.0, 5.0, 0.0, 0.0, 0.0])     # the paper's constant disturbance [N]


@pytest.fixture(scope='module')
def remus():
    p = Remus100Params.from_yaml()
    return Remus100(p), ActuatorLimits.for_mode('underactuated', p)


def _check_steady(model, limits, d, sol, tol=1e-7):
    """``sol`` is a steady state, evaluated with the model's public N (not the optimiser's rows): the
    unactuated rows balance, the depth holds, the inputs balance the actuated rows within the limits,
    the angular velocity is Omega k and the radius is the speed over Omega."""
    k = np.array(sol.down)
    R = se3.rpy_to_rotmat(np.array([sol.roll, sol.pitch, 0.0]))
    np.testing.assert_allclose(R[2], k, atol=1e-12)
    nu = np.array(sol.nu)
    np.testing.assert_allclose(nu[3:], sol.yaw_rate * k, atol=1e-12)
    f = model.N(nu, R) + np.asarray(d) + np.array(sol.tau)
    np.testing.assert_allclose(f, 0.0, atol=tol)
    assert abs(k @ nu[:3]) < 1e-9                                   # no vertical speed
    tm = limits.tau_max
    assert abs(sol.tau[0]) <= tm[0] + 1e-9 and abs(sol.tau[4]) <= tm[4] + 1e-9 and abs(sol.tau[5]) <= tm[5] + 1e-9
    assert sol.tau[1] == sol.tau[2] == sol.tau[3] == 0.0
    speed = float(np.linalg.norm(nu[:3]))
    assert sol.speed == pytest.approx(speed, abs=1e-12)
    if sol.yaw_rate:
        assert sol.error_m == pytest.approx(speed / abs(sol.yaw_rate), rel=1e-12)
        assert float(np.linalg.norm(sol.offset_b)) == pytest.approx(sol.error_m, rel=1e-9)


def test_static_hover_band_is_the_moment_budget(remus):
    # At rest, no spin: (W - B) cos(theta) + d_Z = 0, X = (W - B) sin(theta) - d_X, M = W z_G sin(theta):
    # the hover exists while W z_G sin(theta) <= M_max, i.e. d_Z >= 7 cos(asin(4.8302 / 5.8604)) = 3.964 N,
    # and up to the net buoyancy, 7 N (the issue's band [3.96, 7.00] N, scale 0.79-1.40 of the paper's 5 N).
    model, limits = remus
    p = model.params
    edge = (p.B - p.W) * math.cos(math.asin(limits.tau_max[4] / (p.W * p.z_G)))
    assert edge == pytest.approx(3.964, abs=5e-4)
    for d_z, exists in ((3.95, False), (edge + 1e-6, True), (5.0, True), (6.99, True), (7.0, True), (7.01, False)):
        h = static_hover(model, limits, [0.0, 0.0, d_z, 0.0, 0.0, 0.0])
        assert h['exists'] is exists, (d_z, h)
    h = static_hover(model, limits, D_PAPER)
    theta = -math.acos(5.0 / 7.0)                                   # -44.4 deg, nose down
    assert h['pitch'] == pytest.approx(theta, abs=1e-12)
    assert h['X'] == pytest.approx(7.0 * math.sin(-theta) - 1.0, abs=1e-9)       # 3.9 N
    assert h['M'] == pytest.approx(-p.W * p.z_G * math.sin(-theta), abs=1e-9)    # -4.1 N m
    assert static_hover(model, limits, [0.0, 0.0, 8.0, 0.0, 0.0, 0.0])['reason'].startswith('the heave force')


def test_calm_water_best_circle_is_the_issues(remus):
    # Issue 19: no hover in calm water (W z_G = 5.86 N m > 4.83); the best steady upright circle is 0.483 m
    # at 0.38 rad/s, 0.184 m/s, -52.8 deg, with M and N at their limits.
    model, limits = remus
    opts = hold_options(model, limits, np.zeros(6))
    assert opts['hover'].mode == 'none' and math.isinf(opts['hover'].error_m)
    c = best_hold(model, limits, np.zeros(6))
    assert c.mode == 'circle'
    _check_steady(model, limits, np.zeros(6), c)
    assert c.error_m == pytest.approx(0.483, abs=0.001)
    assert abs(c.yaw_rate) == pytest.approx(0.381, abs=0.002) and c.speed == pytest.approx(0.184, abs=0.001)
    assert math.degrees(c.pitch) == pytest.approx(-52.8, abs=0.1)
    assert abs(c.tau[4]) == pytest.approx(limits.tau_max[4], abs=1e-6)
    assert abs(c.tau[5]) == pytest.approx(limits.tau_max[5], abs=1e-6)


# The issue's independent analysis (best steady error by disturbance scale) as upper bounds: the
# optimiser must find a steady state at least as good, and not implausibly better.
ISSUE_BEST = {0.55: 0.35, 0.65: 0.28, 0.8: 0.10, 1.0: 0.09, 1.3: 0.13, 1.42: 0.45, 2.0: 0.62}
MEASURED = {0.55: 0.309, 0.65: 0.251, 0.8: 0.092, 1.0: 0.082, 1.3: 0.121, 1.42: 0.414, 2.0: 0.553}


@pytest.mark.parametrize('scale', sorted(ISSUE_BEST))
def test_best_error_by_disturbance_scale(remus, scale):
    model, limits = remus
    d = scale * D_PAPER
    sol = best_hold(model, limits, d)
    _check_steady(model, limits, d, sol)
    assert sol.error_m <= ISSUE_BEST[scale] + 1e-9
    assert sol.error_m == pytest.approx(MEASURED[scale], abs=0.002)
    assert sol.mode == ('hover' if 0.79 <= scale <= 1.40 else 'circle')


def test_a_steady_state_held_with_its_inputs_stays_one(remus):
    # The plant (RKMK4) started on a steady state with its constant inputs and disturbance: for 30 s the
    # twist stays nu* and the circle's centre r - R rho_b stays where it was (the body-fixed offset).
    model, limits = remus
    big = ActuatorLimits(tau_max=np.array([8.0, 0.0, 0.0, 0.0, 6.0, 6.0]), actuated=limits.actuated)
    for scale in (0.0, 1.0):
        d = scale * D_PAPER
        sol = best_hold(model, limits, d)
        R = se3.rpy_to_rotmat(np.array([sol.roll, sol.pitch, 0.3]))
        g0 = se3.make_pose(R, np.array([1.0, -2.0, 5.0]))
        dist = Disturbances(DisturbanceConfig.from_dict({'constant': {'value': d.tolist()}}), seed=0, dt=0.01)
        plant = Plant(model, big, dist, dt=0.01, g0=g0, nu0=np.array(sol.nu))
        c0 = g0[:3, 3] - R @ np.array(sol.offset_b)
        dist_to_c = []
        for k in range(3000):
            plant.step(list(sol.tau))
            g = plant.g
            if k % 100 == 99:
                c = g[:3, 3] - g[:3, :3] @ np.array(sol.offset_b)
                assert np.linalg.norm(c - c0) < 1e-6, (scale, k)
                dist_to_c.append(float(np.linalg.norm((g[:3, 3] - c0)[:2])))
        np.testing.assert_allclose(plant.nu, sol.nu, atol=1e-8)
        np.testing.assert_allclose(dist_to_c, sol.error_m, rtol=1e-6)
        assert abs(plant.g[2, 3] - 5.0) < 1e-6                       # the depth held


def test_the_paper_vehicle_hovers_statically_heeled_into_the_sway():
    # z_G = 0: no righting moment, so the heel k_y = 1/7 balances the 1 N sway and no spin is needed.
    from auv_msgs_py.paths import config_file
    p = Remus100Params.from_yaml(config_file('auv_sim', 'remus100_paper.yaml'))
    model, limits = Remus100(p), ActuatorLimits.for_mode('underactuated', p)
    sol = best_hold(model, limits, D_PAPER)
    assert sol.mode == 'hover' and sol.error_m == 0.0 and sol.yaw_rate == 0.0
    assert sol.down[1] == pytest.approx(1.0 / 7.0) and sol.down[2] == pytest.approx(5.0 / 7.0)
    _check_steady(model, limits, D_PAPER, sol)


def test_the_spin_direction_is_a_budget_choice(remus):
    # Issue 19: the spin's own heave and pitch terms depend on its direction (the drift's sign); each
    # direction has its own best hover, the better one is chosen, and a restriction is honoured.
    model, limits = remus
    both = best_hold(model, limits, D_PAPER)
    up = best_hold(model, limits, D_PAPER, spin=1.0)
    down = best_hold(model, limits, D_PAPER, spin=-1.0)
    assert up.yaw_rate > 0.0 and down.yaw_rate < 0.0
    assert both.error_m == pytest.approx(min(up.error_m, down.error_m), abs=1e-12)
    assert up.pitch != pytest.approx(down.pitch, abs=0.01)
    nose_down = best_hold(model, limits, 1.3 * D_PAPER, nose='down')
    assert nose_down.pitch < 0.0
    _check_steady(model, limits, 1.3 * D_PAPER, nose_down)


def test_margins_shrink_the_limits_and_cost_radius(remus):
    model, limits = remus
    d = 0.65 * D_PAPER
    free = best_hold(model, limits, d)
    tight = best_hold(model, limits, d, margins=(0.5, 0.2, 0.2))
    assert tight.error_m > free.error_m
    assert abs(tight.tau[4]) <= limits.tau_max[4] - 0.2 + 1e-9 and abs(tight.tau[5]) <= limits.tau_max[5] - 0.2 + 1e-9
    assert as_input_limits(limits, (0.5, 0.2, 0.3)) == pytest.approx((6.5, 4.6302, 4.5302))
    assert best_hold(model, limits, d, margins=(7.0, 4.83, 4.83)).mode == 'none'


def test_tilt_bound_is_where_the_pitch_moment_reaches_the_limit(remus):
    model, limits = remus
    sol = best_hold(model, limits, D_PAPER, margins=(0.5, 0.5, 0.2), nose='down')
    M_lim = limits.tau_max[4] - 0.1
    th = tilt_bound(model, sol, D_PAPER, M_lim)
    assert th > abs(sol.pitch)
    u, v, w = sol.nu[:3]
    assert abs(steady_rows(model, D_PAPER, u, v, w, -th, sol.roll, sol.yaw_rate)[5]) == pytest.approx(M_lim, abs=1e-6)


def test_bad_input_is_one_clear_error(remus):
    model, limits = remus
    with pytest.raises(ValueError, match='d_body must be 6 finite numbers'):
        best_hold(model, limits, [0.0, float('nan'), 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match='d_body'):
        best_hold(model, limits, [1.0, 2.0])
    with pytest.raises(ValueError, match='nose'):
        best_hold(model, limits, D_PAPER, nose='sideways')
    with pytest.raises(ValueError, match='limits and margins'):
        best_hold(model, limits, D_PAPER, margins=(-1.0, 0.0, 0.0))
    assert unsupported_model(model) is None and 'Prestero' in unsupported_model(object())
