"""Goals symmetric and nearly symmetric about body x (``auv_planner.symmetric``), the flip start,
the orbit tangent, refine_valley, the dense LU kernels and the isotropic fully actuated path.

Reference costs: the planner's own converged extremals (residual <= 1e-10), checked against
CasADi/IPOPT (``benchmarks/plan_ipopt.py``, N = 200) started from several of the planner's start
paths (the IPOPT costs are their transcription error, ~1e-4 relative, above ours): 20 m + 179 deg roll
576.108 from six starts, ours 575.993; 10 m + 30 deg roll with 0.05 deg of pitch 122.14, ours
122.1358; 12 m / 4 m / -3 m with 40 deg roll and 20 deg yaw 204.0085, ours 204.0009."""

import numpy as np
import pytest

from auv_msgs_py import se3
from auv_planner import kernels
from auv_planner import multiple_shooting as MS
from auv_planner.extremals import inverse_weights
from auv_planner.linalg_kernels import lu_factor, lu_solve, orthonormalize
from auv_planner.planner import plan
from auv_planner.starts import fit_momentum, flip_path, joint_times, stiffness, symmetric_starts
from auv_planner.symmetric import orbit_seeds, rotate_about_x, solve_symmetric, symmetric_part

CINV = inverse_weights(np.ones(6), 'underactuated')
MASK = np.array([1, 0, 0, 0, 1, 1], dtype=bool)


def _pose(xyz, rpy_deg):
    return se3.make_pose(se3.rpy_to_rotmat(np.radians(rpy_deg)), np.asarray(xyz, dtype=float))


@pytest.mark.parametrize('phi', [179.0, 90.0, 30.0, -120.0])
def test_flip_path_reaches_the_goal_by_two_half_turns(phi):
    D = _pose([20, 0, 0], [phi, 0, 0])
    s = np.linspace(0.0, 1.0, 201)
    for second in (1.0, -1.0):
        G = flip_path(D, s, second=second)
        # continuous: consecutive samples close, the end sample is the goal, the middle runs backwards
        steps = np.linalg.norm(se3.log(se3.inverse(G[:-1]) @ G[1:]), axis=1)
        assert steps.max() < 0.2 and np.abs(G[-1] - D).max() < 1e-12
        mid = G[100][:3, :3]
        assert mid[0, 0] < -0.99                      # nose turned round between the half-turns
        # Rz(pi) R_n(pi) = Rx(phi): the flip before the last run is exact
        assert np.abs(G[-2][:3, :3] - D[:3, :3]).max() < 1e-12


def test_symmetric_part_and_rotations_about_x():
    D0, delta, eps = symmetric_part(_pose([10, 0, 0], [30, 0, 0]))
    assert eps < 1e-14 and np.abs(D0 - _pose([10, 0, 0], [30, 0, 0])).max() < 1e-14
    D = _pose([10, 0.01, 0], [30, 0.05, 0])
    D0, delta, eps = symmetric_part(D)
    assert np.allclose(D0 @ se3.exp(delta), D, atol=1e-14) and 1e-4 < eps < 2e-3
    Rx = np.eye(4)
    Rx[:3, :3] = se3.rpy_to_rotmat([0.7, 0.0, 0.0])
    assert np.abs(Rx @ D0 - D0 @ Rx).max() < 1e-14            # D0 commutes with rotations about x


def test_orbit_tangent_is_the_derivative_of_the_rotation_about_x():
    D = _pose([20, 0, 0], [179, 0, 0])
    s_j = joint_times(8, stiffness(D, np.ones(6), 'underactuated'), graded=False)
    G = flip_path(D, s_j)
    m = fit_momentum(G, s_j, np.ones(6), MASK)
    a = 1e-6
    m2, G2 = rotate_about_x(m, G, a)
    # the same displacement in the unknowns of multiple_shooting._apply (m, then right perturbations)
    d = np.concatenate([m2 - m] + [se3.log(se3.inverse(G[j]) @ G2[j]) for j in range(1, 8)]) / a
    assert np.abs(d - MS.orbit_tangent(m, G)).max() < 1e-5 * np.abs(d).max()


def test_residual_is_invariant_along_the_orbit_of_a_symmetric_goal():
    """split4 is equivariant under rotations about x: |r| does not change along the orbit (so no step
    along it can lower it; refine_valley keeps it fixed)."""
    D = _pose([20, 0, 0], [179, 0, 0])
    s_j = joint_times(16, 20.0, graded=False)
    G = flip_path(D, s_j)
    m = fit_momentum(G, s_j, np.ones(6), MASK)
    h = np.diff(s_j) / 4
    ev = MS._evaluate_compiled if kernels.ready() else MS._evaluate
    r0 = np.linalg.norm(ev(m[None], G[None], CINV, 4, 'split4', h)[0])
    for a in (0.01, 0.5, 2.0):
        m2, G2 = rotate_about_x(m, G, a)
        assert np.linalg.norm(ev(m2[None], G2[None], CINV, 4, 'split4', h)[0]) == pytest.approx(r0, rel=1e-10)


def test_refine_valley_finishes_what_levenberg_marquardt_creeps_on():
    """20 m + 179 deg roll from a two-half-turn start: Levenberg-Marquardt stalls at ~1e-5 (the flip's
    position along the run is a direction with singular value ~4e-8); refine_valley converges."""
    D = _pose([20, 0, 0], [179, 0, 0])
    s_j = joint_times(32, 20.0, graded=False)
    G = flip_path(D, s_j, second=-1.0)
    m = fit_momentum(G, s_j, np.ones(6), MASK)
    coarse = MS.solve_multiple(m[None], G[None], CINV, 2, 'split4', s_j, tol=1e-7, max_iter=200)
    lm = MS.solve_multiple(coarse.m, coarse.joints, CINV, 8, 'split4', s_j, tol=1e-10, max_iter=30)
    assert not lm.converged[0] and lm.residual_norm[0] > 1e-7
    v = MS.refine_valley(lm.m[0], lm.joints[0], CINV, 8, 'split4', s_j, tol=1e-10, symmetric_x=True)
    assert v.converged[0] and v.residual_norm[0] <= 1e-10
    assert v.cost[0] == pytest.approx(575.9931, abs=2e-3)


def test_symmetric_starts_and_the_symmetric_solve():
    D = _pose([10, 0, 0], [90, 0, 0])
    s_j = joint_times(32, 10.0, graded=False)
    names, m0, G0 = symmetric_starts(D, np.ones(6), s_j)
    assert {'flip+', 'flip-', 'loop-0', 'forward-loop-roll'} <= set(names) and 'full' not in names
    assert np.abs(G0[:, 0] - np.eye(4)).max() == 0.0 and np.abs(G0[:, -1] - D).max() == 0.0
    sols = solve_symmetric(D, np.ones(6), CINV, 32, 8, False, 1e-10)
    assert sols and sols[0].residual <= 1e-10
    assert sols[0].cost == pytest.approx(164.5923, abs=1e-3)        # IPOPT from six starts: 164.6049


def test_orbit_seeds_predict_the_cost_to_first_order():
    """The symmetric extremal rotated to the stationary points of 2 <mu_a(1), delta>: predicted costs
    within O(|delta|^2) of the converged ones, which converge in a few iterations."""
    D0 = _pose([10, 0, 0], [30, 0, 0])
    sols = solve_symmetric(D0, np.ones(6), CINV, 32, 8, False, 1e-10)
    x = sols[0]
    D = _pose([10, 0, 0], [30, 1.0, 0])
    names, ms, Gs = orbit_seeds(x, D0, D)
    r = MS.solve_multiple(ms, Gs, CINV, 8, 'split4', x.s_j, tol=1e-10, max_iter=40)
    assert r.converged.all() and r.iterations.max() <= 20
    assert r.cost[0] < x.cost < r.cost[1]                          # min and max of the first-order change
    assert abs(r.cost[0] - 122.1039) < 2e-3 and abs(r.cost[1] - 122.1727) < 2e-3


def test_nearly_symmetric_goals_reach_the_symmetric_family():
    """Issue 13: 10 m + 30 deg roll with 0.05 deg of pitch ended at J = 152.0 after 16 s (IPOPT 122.14)
    and with 1 cm of sway at 337.6; now both from the symmetric goal's extremal (122.1375)."""
    for xyz, rpy, J in (([10, 0, 0], [30, 0.05, 0], 122.1358), ([10, 0.01, 0], [30, 0, 0], 122.1347)):
        p = plan(None, _pose(xyz, rpy), time_law=None)
        assert p.residual_norm <= 1e-9 and p.endpoint_error <= 1e-9
        assert p.cost == pytest.approx(J, abs=2e-3) and p.cost <= 122.14 and 'orbit' in p.start


def test_twenty_metres_with_179_deg_roll_takes_the_two_half_turn_family():
    """Issue 13: no plan after ~50 s originally, then 785.43 (the end-turn family) after ~7 s; the
    loop-then-run bound is 646.8 and IPOPT from six starts reaches 576.108."""
    p = plan(None, _pose([20, 0, 0], [179, 0, 0]), time_law=None)
    assert p.residual_norm <= 1e-9 and p.endpoint_error <= 1e-9 and p.integrator == 'split4'
    assert p.cost == pytest.approx(575.993, abs=5e-3)


def test_large_chord_roll_goal_reaches_the_cheapest_family():
    """roll40_offset of the benchmark: 204.0007 on the 64-segment fallback before (0.37 s); IPOPT 204.0085."""
    p = plan(None, _pose([12, 4, -3], [40, 0, 20]), time_law=None)
    assert p.residual_norm <= 1e-9 and p.cost <= 204.0010


@pytest.mark.skipif(not kernels.AVAILABLE, reason='numba not installed')
def test_dense_lu_kernels_match_numpy():
    kernels.ready(wait=600)
    rng = np.random.default_rng(0)
    A = rng.standard_normal((40, 40))
    B = rng.standard_normal((40, 3))
    LU, piv = A.copy(), np.empty(40, dtype=np.int64)
    assert lu_factor(LU, piv)
    for trans in (0, 1):
        X = B.copy()
        lu_solve(LU, piv, X, trans)
        assert np.abs(X - np.linalg.solve(A.T if trans else A, B)).max() < 1e-10
    Q = rng.standard_normal((40, 4))
    orthonormalize(Q)
    assert np.abs(Q.T @ Q - np.eye(4)).max() < 1e-13


def test_central_difference_blocks_agree_with_forward_ones_and_the_numpy_path():
    D = _pose([5, 15, 2], [0, 10, 150])
    s_j = joint_times(8, stiffness(D, np.ones(6), 'underactuated'))
    from auv_planner.starts import initial_guesses
    _, m0, G0 = initial_guesses(D, np.ones(6), 'underactuated', s_j)
    h = np.diff(s_j) / 4
    _, bf, _ = MS._evaluate(m0, G0, CINV, 4, 'rkmk4', h, jac=1)
    _, bc, _ = MS._evaluate(m0, G0, CINV, 4, 'rkmk4', h, jac=2)
    for f, c in zip(bf, bc):
        assert np.abs(f - c).max() <= 1e-6 * (1.0 + np.abs(c).max())
    if kernels.ready(wait=600):
        _, bk, _ = MS._evaluate_compiled(m0, G0, CINV, 4, 'rkmk4', h, jac=2)
        for c, k in zip(bc, bk):
            assert np.abs(c - k).max() <= 1e-9 * (1.0 + np.abs(c).max())


def test_isotropic_fully_actuated_single_shooting_equals_the_multiple_shooting_solve():
    """The fast path (one segment, continuous Jacobian) solves the same discrete problem as 4 segments."""
    rng = np.random.default_rng(11)
    for _ in range(4):
        gd = _pose(rng.uniform(-30, 30, 3), [rng.uniform(-45, 45), rng.uniform(-60, 60), rng.uniform(-180, 180)])
        p1 = plan(None, gd, actuation='full', time_law=None)
        p4 = plan(None, gd, actuation='full', time_law=None, segments=4)
        assert p1.segments == 1 and p4.segments == 4 and p1.iterations <= 3
        assert p1.residual_norm <= 1e-10 and p1.endpoint_error <= 1e-10
        assert p1.cost == pytest.approx(p4.cost, rel=1e-12)


def test_nearly_symmetric_goal_with_the_integrator_and_steps_given():
    """planner_node passes integrator 'rkmk4' and 128 steps: the symmetric goal is solved with
    'split4' and the nearly symmetric one with RKMK4 from its rotated extremal."""
    p = plan(None, _pose([10, 0, 0], [30, 0.05, 0]), integrator='rkmk4', steps=128, time_law=None)
    assert p.integrator == 'rkmk4' and p.steps == 128 and p.residual_norm <= 1e-9
    assert p.cost == pytest.approx(122.1358, abs=2e-3) and 'orbit' in p.start


def test_exactly_symmetric_goal_with_rkmk4_given_says_why():
    """RKMK4's roll-costate drift leaves a symmetric goal's discrete system without a solution below
    the tolerance; an in-place roll (no run to roll before) fails with the reason, not a crash."""
    from auv_planner.planner import PlanningError
    with pytest.raises(PlanningError, match='symmetric about body x'):
        plan(None, _pose([0, 0, 0], [90, 0, 0]), integrator='rkmk4', steps=128, time_law=None)


def test_orbit_seeds_are_the_closed_form_stationary_points_of_the_first_order_change():
    """dJ(a) = 2 <mu_a(1), delta> = c0 + A cos a + B sin a over the rotations a about x: the two seeds sit
    at its minimum and maximum, checked against a dense grid of a, for a delta whose x parts (surge and
    roll, unchanged by the rotation) make the mean c0 large."""
    from auv_planner.symmetric import Solution
    rng = np.random.default_rng(3)
    D0 = _pose([10, 0, 0], [30, 0, 0])
    K = 4
    joints = np.array([_pose(rng.normal(size=3), rng.normal(size=3) * 20) for _ in range(K + 1)])
    grid = np.linspace(0.0, 2 * np.pi, 20001)
    for _ in range(5):
        m = rng.normal(size=6) * np.array([5.0, 1.0, 1.0, 5.0, 1.0, 1.0])
        delta = rng.normal(size=6) * 0.01
        delta[[0, 3]] *= 50.0
        D = D0 @ se3.exp(delta)
        sol = Solution('s', m, joints, 100.0, 0.0, True, np.linspace(0, 1, K + 1), 8, 'split4', 1)
        names, ms, Gs = orbit_seeds(sol, D0, D)
        assert names == ['s-orbit-min', 's-orbit-max'] and ms.shape == (2, 6) and Gs.shape == (2, K + 1, 4, 4)
        assert np.array_equal(Gs[:, 0], np.tile(np.eye(4), (2, 1, 1))) and np.array_equal(Gs[:, -1], [D, D])
        mu1 = se3.Ad(D0).T @ m                    # the terminal costate; rotated about x over the grid
        c, s = np.cos(grid), np.sin(grid)
        v = np.stack([np.full_like(grid, mu1[0]), c * mu1[1] - s * mu1[2], s * mu1[1] + c * mu1[2]])
        w = np.stack([np.full_like(grid, mu1[3]), c * mu1[4] - s * mu1[5], s * mu1[4] + c * mu1[5]])
        f = 2.0 * (delta[:3] @ v + delta[3:] @ w)
        assert abs(f.mean()) > 0.5 * (f.max() - f.min())           # c0 is not negligible here
        seeds = [2.0 * float((se3.Ad(D0).T @ x) @ delta) for x in ms]
        tol = 1e-6 * (f.max() - f.min())
        assert abs(seeds[0] - f.min()) <= tol and abs(seeds[1] - f.max()) <= tol
        # the seeds are the extremal rotated about x: the orbit invariants are kept
        for x in ms:
            assert abs(np.hypot(x[1], x[2]) - np.hypot(m[1], m[2])) < 1e-12 and x[0] == m[0] and x[3] == m[3]


def test_orbit_invariants_are_unchanged_by_rotations_about_x():
    """The family test of solve_symmetric compares extremals up to a rotation about x: the functions it
    compares must not change under rotate_about_x (and must tell different extremals apart)."""
    from auv_planner import symmetric
    rng = np.random.default_rng(8)
    joints = np.tile(np.eye(4), (3, 1, 1))
    for _ in range(20):
        m = rng.normal(size=6)
        f = symmetric._orbit_invariants(m)
        for a in rng.uniform(-np.pi, np.pi, 5):
            assert np.allclose(symmetric._orbit_invariants(rotate_about_x(m, joints, a)[0]), f, rtol=0, atol=1e-12)
        other = m.copy()
        other[5] = -other[5]                              # a mirror image, no rotation about x
        assert not np.allclose(symmetric._orbit_invariants(other), f)
