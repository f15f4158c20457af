"""Jacobians against central differences, iteration-count bounds, compiled kernels = numpy path.

Every Jacobian of the planner (issue: a solver can still converge with a wrong one, only slower):

* single shooting (``shooting._evaluate``: ``dr/dmu0`` by forward differences in the batch);
* multiple shooting (``multiple_shooting._evaluate`` and the compiled ``shooting_kernels.ms_evaluate``: the
  ``dr_j/dmu_j`` blocks by forward differences, the pose couplings ``dr_j/dm``, ``dr_j/dg_j``,
  ``dr_j/dg_{j+1}`` in closed form, with ``Jr^-1`` to third order);

each checked against central differences of its own residual (step 1e-6), at the starts and near a
solution.  There are no separate variational equations: the segment sensitivities are forward
differences of the discrete flow, checked here the same way.  The iteration bounds are the measured
counts with some head room; the last tests show that a 5 % error in a Jacobian block breaks them.
"""

import numpy as np
import pytest

from auv_msgs_py import se3
from auv_planner import kernels, numba_config
from auv_planner import multiple_shooting as MS
from auv_planner import shooting as SS
from auv_planner.extremals import closed_form_full, inverse_weights
from auv_planner.flow_kernels import INTEGRATOR_IDS, flow
from auv_planner.starts import initial_guesses, joint_times, stiffness

GD_TURN = se3.make_pose(se3.rpy_to_rotmat(np.radians([0.0, 10.0, 150.0])), np.array([5.0, 15.0, 2.0]))
CINV_U = inverse_weights(np.ones(6), 'underactuated')
K = 8


def _system(D=GD_TURN, K=K):
    lam = stiffness(D, np.ones(6), 'underactuated')
    s_j = joint_times(K, lam)
    names, m0, G0 = initial_guesses(D, np.ones(6), 'underactuated', s_j)
    return s_j, names, m0, G0


def _residual(evaluate, m, G, s_j, n):
    r, _, _ = evaluate(m[None], G[None], CINV_U, n, 'rkmk4', np.diff(s_j) / n)
    return r[0].reshape(-1)


def _stacked_jacobian(blocks, K):
    """Dense ``dr/dx`` with ``x = (m, d_1 .. d_{K-1})`` from the blocks of one start."""
    dm, dgj, dgn = (B[0] for B in blocks)
    J = np.zeros((6 * K, 6 * K))
    for j in range(K):
        J[6 * j:6 * j + 6, :6] = dm[j]
        if j >= 1:
            J[6 * j:6 * j + 6, 6 * j:6 * j + 6] = dgj[j]
        if j + 1 <= K - 1:
            J[6 * j:6 * j + 6, 6 * (j + 1):6 * (j + 1) + 6] = dgn[j]
    return J


def _central_jacobian(evaluate, m, G, s_j, n, eps=1e-6):
    Kk = G.shape[0] - 1
    J = np.zeros((6 * Kk, 6 * Kk))
    for i in range(6):
        d = np.zeros(6)
        d[i] = eps
        J[:, i] = (_residual(evaluate, m + d, G, s_j, n) - _residual(evaluate, m - d, G, s_j, n)) / (2 * eps)
    for j in range(1, Kk):
        for i in range(6):
            d = np.zeros(6)
            d[i] = eps
            Gp, Gm = G.copy(), G.copy()
            Gp[j] = G[j] @ se3.exp(d)
            Gm[j] = G[j] @ se3.exp(-d)
            J[:, 6 * j + i] = (_residual(evaluate, m, Gp, s_j, n) - _residual(evaluate, m, Gm, s_j, n)) / (2 * eps)
    return J


EVALUATORS = [pytest.param(MS._evaluate, id='numpy')]
if kernels.AVAILABLE:
    EVALUATORS.append(pytest.param(MS._evaluate_compiled, id='compiled'))


@pytest.fixture(scope='module', autouse=True)
def _kernels_ready():
    kernels.ready(wait=600)


def _near_solution():
    s_j, _, m0, G0 = _system()
    res = MS.solve_multiple(m0[:1], G0[:1], CINV_U, 4, 'rkmk4', s_j, tol=1e-12, max_iter=60)
    assert res.converged[0]
    rng = np.random.default_rng(1)
    G = res.joints[0].copy()
    for j in range(1, K):
        G[j] = G[j] @ se3.exp(1e-3 * rng.normal(size=6))
    return s_j, res.m[0] + 1e-3 * rng.normal(size=6), G


@pytest.mark.parametrize('evaluate', EVALUATORS)
def test_multiple_shooting_jacobian_near_a_solution_matches_central_differences(evaluate):
    s_j, m, G = _near_solution()
    r, blocks, _ = evaluate(m[None], G[None], CINV_U, 4, 'rkmk4', np.diff(s_j) / 4)
    J = _stacked_jacobian(blocks, K)
    Jc = _central_jacobian(evaluate, m, G, s_j, 4)
    # forward differences (1e-7) and the third-order Jr^-1 (|r| ~ 1e-3 here): ~1e-7 relative
    assert np.max(np.abs(J - Jc)) <= 2e-6 * np.max(np.abs(Jc))
    # every block, not only the largest entries
    for j in range(K):
        rows = slice(6 * j, 6 * j + 6)
        assert np.linalg.norm(J[rows] - Jc[rows]) <= 2e-6 * np.linalg.norm(Jc[rows]) + 1e-9


@pytest.mark.parametrize('evaluate', EVALUATORS)
def test_multiple_shooting_jacobian_at_the_starts(evaluate):
    """Far from a solution the pose couplings' Jr^-1 is exact only to O(|r_j|^3): bounded by it."""
    s_j, names, m0, G0 = _system()
    for k in range(len(names)):
        r, blocks, _ = evaluate(m0[k:k + 1], G0[k:k + 1], CINV_U, 4, 'rkmk4', np.diff(s_j) / 4)
        J = _stacked_jacobian(blocks, K)
        Jc = _central_jacobian(evaluate, m0[k], G0[k], s_j, 4)
        rmax = float(np.max(np.linalg.norm(r[0], axis=1)))
        assert np.max(np.abs(J - Jc)) <= (2e-6 + 0.5 * rmax ** 3) * np.max(np.abs(Jc)), names[k]


def test_single_shooting_jacobian_matches_central_differences():
    cinv = inverse_weights(np.ones(6), 'full')
    gd = se3.make_pose(se3.rpy_to_rotmat([0.2, -0.3, 0.9]), [8.0, -5.0, 3.0])
    mu = closed_form_full(np.eye(4), gd)[0] * 1.1 + 0.2
    D_inv = se3.inverse(gd)
    _, jac, _ = SS._evaluate(mu[None], cinv, D_inv, 64, 'rkmk4')
    Jc = np.zeros((6, 6))
    for i in range(6):
        d = np.zeros(6)
        d[i] = 1e-6
        rp = SS._evaluate((mu + d)[None], cinv, D_inv, 64, 'rkmk4')[0][0]
        rm = SS._evaluate((mu - d)[None], cinv, D_inv, 64, 'rkmk4')[0][0]
        Jc[:, i] = (rp - rm) / 2e-6
    assert np.max(np.abs(jac[0] - Jc)) <= 1e-6 * np.max(np.abs(Jc))


def test_compiled_kernels_equal_the_numpy_path():
    if not kernels.AVAILABLE:
        pytest.skip('numba not installed')
    s_j, names, m0, G0 = _system(K=32)
    for integ in ('paper', 'rkmk4'):
        h = np.diff(s_j) / 4
        r1, b1, c1 = MS._evaluate(m0, G0, CINV_U, 4, integ, h)
        r2, b2, c2 = MS._evaluate_compiled(m0, G0, CINV_U, 4, integ, h)
        assert np.max(np.abs(r1 - r2)) <= 1e-12 * (1 + np.max(np.abs(r1)))
        assert np.allclose(c1, c2, rtol=1e-13)
        for x, y in zip(b1, b2):        # forward differences amplify the round-off: 1e-6 relative
            assert np.max(np.abs(x - y)) <= 1e-6 * np.max(np.abs(x))
        lam = np.full(len(names), 1e-3)
        dy, dm = MS._solve_arrow(*MS._normal_blocks(r1, b1), lam)
        dy2, dm2, ok = MS._solve_compiled(r1, b1, lam)
        assert ok.all()
        assert np.allclose(dy, dy2, rtol=1e-9, atol=1e-12 * np.max(np.abs(dy)))
        assert np.allclose(dm, dm2, rtol=1e-9, atol=1e-12 * np.max(np.abs(dm)))


# ---- iteration-count bounds (measured + head room) -------------------------------------------------

def test_multiple_shooting_iterations_on_the_turning_goal_are_bounded():
    """README turning goal, 32 segments x 4 steps, the three starts: measured 5, 5 and 12 iterations."""
    s_j, names, m0, G0 = _system(K=32)
    res = MS.solve_multiple(m0, G0, CINV_U, 4, 'rkmk4', s_j, tol=1e-10, max_iter=120, patience=None)
    assert res.converged.all()
    assert res.iterations.max() <= 16 and res.iterations.min() <= 7, res.iterations


def test_single_shooting_iterations_are_bounded():
    """A well-conditioned single-shooting goal converges in 4 iterations (issue: 37 with a wrong Jacobian)."""
    cinv = inverse_weights(np.ones(6), 'full')
    gd = se3.make_pose(se3.rpy_to_rotmat([0.2, -0.3, 0.9]), [8.0, -5.0, 3.0])
    mu_cf = closed_form_full(np.eye(4), gd)[0]
    res = SS.solve((mu_cf * 1.2 + 0.5)[None], cinv, gd, 256, 'rkmk4', tol=1e-11)
    assert res.converged[0] and res.iterations[0] <= 6, res.iterations


def test_chord_refinement_from_the_closed_form_needs_few_iterations():
    cinv = inverse_weights(np.ones(6), 'full')
    s_j = joint_times(4, 1.0)
    _, m0, G0 = initial_guesses(GD_TURN, np.ones(6), 'full', s_j)
    res = MS.refine_chord(m0, G0, cinv, 32, 'rkmk4', s_j, jac_steps=8, tol=1e-10)
    assert res.converged[0] and res.iterations[0] <= 3, res.iterations


def test_a_wrong_multiple_shooting_jacobian_breaks_the_bound(monkeypatch):
    """The bound above catches a 5 % error in the dr_j/dg_j blocks: LM still converges, but slower."""
    s_j, names, m0, G0 = _system(K=32)
    ev = MS._evaluate_compiled if kernels.AVAILABLE else MS._evaluate

    def wrong(*a, **kw):
        r, (dm, dgj, dgn), cost = ev(*a, **kw)
        return r, (dm, dgj * 1.05, dgn), cost

    monkeypatch.setattr(MS, '_evaluate_compiled', wrong)
    monkeypatch.setattr(MS, '_evaluate', wrong)
    res = MS.solve_multiple(m0, G0, CINV_U, 4, 'rkmk4', s_j, tol=1e-10, max_iter=120, patience=None)
    assert not (res.converged.all() and res.iterations.max() <= 16 and res.iterations.min() <= 7), res.iterations


def test_a_wrong_single_shooting_jacobian_breaks_the_bound(monkeypatch):
    cinv = inverse_weights(np.ones(6), 'full')
    gd = se3.make_pose(se3.rpy_to_rotmat([0.2, -0.3, 0.9]), [8.0, -5.0, 3.0])
    mu_cf = closed_form_full(np.eye(4), gd)[0]
    ev = SS._evaluate

    def wrong(*a, **kw):
        r, jac, cost = ev(*a, **kw)
        return r, jac * np.array([1.0, 1.0, 1.0, 1.2, 1.0, 1.0])[None, :, None], cost

    monkeypatch.setattr(SS, '_evaluate', wrong)
    res = SS.solve((mu_cf * 1.2 + 0.5)[None], cinv, gd, 256, 'rkmk4', tol=1e-11)
    assert not (res.converged[0] and res.iterations[0] <= 6), res.iterations


# ---- the compiled-code cache ----------------------------------------------------------------------

def test_cache_directory_falls_back_when_the_package_is_read_only(monkeypatch, tmp_path):
    """Non-editable install in a read-only site-packages: the cache goes to a per-user directory."""
    monkeypatch.delenv('NUMBA_CACHE_DIR', raising=False)
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    os = numba_config.os
    here = os.path.join(os.path.dirname(os.path.abspath(numba_config.__file__)), '__pycache__')
    real = numba_config._writable
    monkeypatch.setattr(numba_config, '_writable', lambda p: False if p == here else real(p))
    d = numba_config._choose_cache_dir()
    assert d is not None and d.startswith(str(tmp_path)) and os.path.isdir(d)
    monkeypatch.setenv('NUMBA_CACHE_DIR', str(tmp_path / 'given'))
    assert numba_config._choose_cache_dir() == str(tmp_path / 'given')


def test_numpy_path_without_numba_gives_the_same_plan():
    import subprocess
    import sys
    code = ('import numpy as np\nfrom auv_msgs_py import se3\nfrom auv_planner.planner import plan\n'
            'from auv_planner import kernels\nassert not kernels.AVAILABLE\n'
            'gd = se3.make_pose(se3.rpy_to_rotmat(np.radians([0, 10, 150])), np.array([5.0, 15, 2]))\n'
            'print(repr(plan(None, gd, time_law=None).cost))\n')
    env = dict(numba_config.os.environ, AUV_PLANNER_NUMBA='0')
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    from auv_planner.planner import plan
    assert float(out.stdout.strip()) == pytest.approx(plan(None, GD_TURN, time_law=None).cost, rel=1e-10)


# ---- the Lie-Poisson splitting 'split4' -------------------------------------------------------------

def test_split4_conserves_the_roll_costate_and_is_order_four():
    """``c_q = c_r``: mu_p is constant along exact extremals; RKMK4 drifts O(h^4) (measured 8e-7 at
    128 steps on this extremal), split4 keeps it to round-off, and its end pose converges at order 4."""
    from auv_planner import integrators as I
    mu0 = np.array([12.0, 0.3, -0.2, 1.5, -2.0, 3.0])
    ref = I.integrate(np.eye(4), mu0, CINV_U, 4096, 'rkmk4')
    errs = []
    for N in (32, 64, 128):
        ex = I.integrate(np.eye(4), mu0, CINV_U, N, 'split4')
        assert np.max(np.abs(ex.mu[:, 3] - ex.mu[0, 3])) <= 1e-13
        assert ex.diagnostics()['momentum_drift'] <= 1e-13 and ex.diagnostics()['casimir_drift'] <= 1e-13
        errs.append(np.linalg.norm(se3.log(se3.inverse(ref.g[-1]) @ ex.g[-1])))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.7), orders
    rk = I.integrate(np.eye(4), mu0, CINV_U, 128, 'rkmk4')
    assert np.max(np.abs(rk.mu[:, 3] - rk.mu[0, 3])) > 1e-8


def test_split4_kernel_equals_numpy_and_is_refused_where_it_does_not_apply():
    from auv_planner import integrators as I
    from auv_planner.planner import PlanInputError, plan
    if kernels.AVAILABLE:
        mu0 = np.array([12.0, 0.3, -0.2, 1.5, -2.0, 3.0])
        R, p, mu = np.empty((3, 3)), np.empty(3), np.empty(6)
        J = flow(mu0, CINV_U, 1 / 64, 64, INTEGRATOR_IDS['split4'], R, p, mu)
        Rn, pn, mun, Jn = I.propagate(mu0[None], CINV_U, 64, 'split4')
        assert np.allclose(R, Rn[0], atol=1e-13) and np.allclose(p, pn[0], atol=1e-12)
        assert np.allclose(mu, mun[0], atol=1e-12) and J == pytest.approx(Jn[0], rel=1e-13)
    with pytest.raises(PlanInputError, match='split4'):
        plan(None, GD_TURN, integrator='split4', actuation='full', time_law=None)
    with pytest.raises(PlanInputError, match='split4'):
        plan(None, GD_TURN, integrator='split4', weights=(1, 1, 1, 1, 1, 2), time_law=None)
    p = plan(None, GD_TURN, integrator='split4', time_law=None, steps=256)
    assert p.integrator == 'split4' and p.cost == pytest.approx(304.7575518, rel=1e-5)


@pytest.mark.skipif(not kernels.AVAILABLE, reason='the residual-only trial evaluation is the compiled path')
def test_trial_steps_evaluate_the_jacobian_only_where_they_are_taken(monkeypatch):
    """Levenberg-Marquardt evaluates a trial step's residual alone and the Jacobian only at accepted
    steps: the same iterates, bit for bit, as evaluating both at every trial, with fewer Jacobians
    (one per accepted step, plus the start's) on a goal whose damping rejects steps."""
    D = se3.make_pose(se3.rpy_to_rotmat(np.radians([30.0, -40.0, 120.0])), np.array([-12.0, 20.0, 9.0]))
    c = np.array([2.0, 1.0, 1.0, 1.0, 0.1, 2.0])           # anisotropic turning weights: LM rejects steps
    cinv = inverse_weights(c, 'underactuated')
    lam = stiffness(D, c, 'underactuated')
    s_j = joint_times(32, lam)
    _, m0, G0 = initial_guesses(D, c, 'underactuated', s_j)
    calls = {'jacobians': 0, 'residuals': 0}
    ev, res_only = MS._evaluate_compiled, MS._residual_compiled

    def counting_ev(m, *a, **kw):
        calls['jacobians'] += m.shape[0] if kw.get('jac', True) else 0
        return ev(m, *a, **kw)

    def counting_res(m, *a):
        calls['residuals'] += m.shape[0]
        return res_only(m, *a)

    def eager_res(m, joints, cinv, n, integrator, seg_h):
        r, _, cost = ev(m, joints, cinv, n, integrator, seg_h)
        return r, cost

    monkeypatch.setattr(MS, '_evaluate_compiled', counting_ev)
    monkeypatch.setattr(MS, '_residual_compiled', counting_res)
    lazy = MS.solve_multiple(m0, G0, cinv, 2, 'rkmk4', s_j, tol=1e-7, max_iter=80, patience=None)
    counted = dict(calls)
    monkeypatch.setattr(MS, '_residual_compiled', eager_res)
    eager = MS.solve_multiple(m0, G0, cinv, 2, 'rkmk4', s_j, tol=1e-7, max_iter=80, patience=None)
    for f in ('m', 'joints', 'residual_norm', 'cost', 'iterations', 'converged'):
        assert np.array_equal(getattr(lazy, f), getattr(eager, f)), f
    assert counted['residuals'] == lazy.iterations.sum()    # one trial per iteration (all factorisations succeed)
    assert counted['jacobians'] < len(m0) + 0.8 * counted['residuals'], counted
