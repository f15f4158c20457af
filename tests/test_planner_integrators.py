"""Extremals and Lie group integrators (paper Theorem 1; MATH.md): kernels, sign, order, conservation."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from auv_msgs_py import se3, se3_cm
from auv_planner import extremals as X
from auv_planner import integrators as I

CINV_U = X.inverse_weights([1.0, 1, 1, 1, 2.0, 0.5], 'underactuated')
CINV_F = X.inverse_weights([1.0, 2, 3, 0.5, 1, 1.5], 'full')
MU0 = np.array([4.0, 0.5, -0.3, 0.2, 0.8, -1.0])

twists = st.lists(st.floats(-4.0, 4.0), min_size=6, max_size=6).map(np.array)


@settings(max_examples=60, deadline=None)
@given(twists, st.sampled_from([1e-9, 1e-5, 1e-3, 0.1, 1.0]))
def test_fused_exp_and_coadjoint_equal_se3(xi, scale):
    xi = xi.copy()
    xi[3:] *= scale
    E, t = se3_cm.exp_parts(xi[None])
    T = se3.exp(xi)
    assert np.max(np.abs(E[0] - T[:3, :3])) < 1e-14
    assert np.max(np.abs(t[0] - T[:3, 3])) < 1e-13 * (1 + np.abs(xi).max())
    mu = np.arange(1.0, 7.0)
    ref = se3.coadjoint(se3.inverse(T), mu)            # Ad_F^T mu
    assert np.allclose(se3_cm.coadjoint_parts(E, t, mu[None])[0], ref, atol=1e-12 * (1 + np.abs(ref).max()))


def test_lie_poisson_is_ad_transpose_and_control_law():
    mu = np.array([1.0, -2.0, 0.5, 0.7, -1.1, 2.2])
    xi = X.control(mu, CINV_F)
    assert np.allclose(xi, mu * CINV_F)
    assert np.allclose(X.lie_poisson(mu, CINV_F), se3.ad(xi).T @ mu, atol=1e-14)
    # underactuated: sway, heave and roll controls are zero
    assert np.all(X.control(mu, CINV_U)[[1, 2, 3]] == 0.0)
    assert X.hamiltonian(mu, CINV_U) == pytest.approx(0.5 * (mu[0] ** 2 + mu[4] ** 2 / 2.0 + mu[5] ** 2 / 0.5))


def _reference(mu0, cinv, sign=1.0):
    """The continuous extremal (g, mu) by solve_ivp on the plain ODE (independent of the schemes)."""
    def f(_, y):
        g = y[:16].reshape(4, 4)
        mu = y[16:]
        xi = mu * cinv
        return np.concatenate([(g @ se3.hat(xi)).ravel(), sign * se3.ad(xi).T @ mu])
    sol = solve_ivp(f, (0.0, 1.0), np.concatenate([np.eye(4).ravel(), mu0]), method='DOP853',
                    rtol=1e-12, atol=1e-12, dense_output=True)
    return sol


def test_momentum_conserved_by_continuous_flow_and_wrong_sign_breaks_it():
    for sign, expect_conserved in ((1.0, True), (-1.0, False)):
        sol = _reference(MU0, CINV_U, sign)
        s = np.linspace(0, 1, 11)
        Y = sol.sol(s).T
        m = X.spatial_momentum(Y[:, :16].reshape(-1, 4, 4), Y[:, 16:])
        drift = np.max(np.abs(m - m[0]))
        cas = X.casimirs(Y[:, 16:])
        H = X.hamiltonian(Y[:, 16:], CINV_U)
        # H and both Casimirs are conserved with either sign ...
        assert np.max(np.abs(cas - cas[0])) < 1e-8 and np.max(np.abs(H - H[0])) < 1e-8
        # ... only m tells the sign (MATH.md)
        assert (drift < 1e-8) == expect_conserved, drift


@pytest.mark.parametrize('integrator,order', [('paper', 1), ('rkmk4', 4)])
def test_order_of_convergence(integrator, order):
    ref = _reference(MU0, CINV_U).sol(1.0)
    g_ref = ref[:16].reshape(4, 4)
    errs = []
    Ns = [64, 128, 256]
    for N in Ns:
        R, p, _, _ = I.propagate(MU0[None], CINV_U, N, integrator)
        errs.append(np.linalg.norm(se3.log(se3.inverse(g_ref) @ se3.make_pose(R[0], p[0]))))
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(rates - order) < 0.5), (errs, rates)


@pytest.mark.parametrize('integrator', ['paper', 'rkmk4'])
@pytest.mark.parametrize('cinv', [CINV_U, CINV_F])
def test_group_casimirs_and_momentum_to_roundoff(integrator, cinv):
    ex = I.integrate(np.eye(4), MU0, cinv, 50, integrator)
    R = ex.g[:, :3, :3]
    assert np.max(np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3))) < 1e-13
    d = ex.diagnostics()
    assert d['casimir_drift'] < 1e-13 and d['momentum_drift'] < 1e-13, d


def test_energy_drift_first_order_for_paper_fourth_order_for_rkmk4():
    drift = {(sch, N): I.integrate(np.eye(4), MU0, CINV_U, N, sch).diagnostics()['energy_drift']
             for sch in ('paper', 'rkmk4') for N in (100, 200)}
    assert 1.6 < drift['paper', 100] / drift['paper', 200] < 2.5
    assert drift['rkmk4', 100] / drift['rkmk4', 200] > 10.0
    assert drift['rkmk4', 100] < 1e-2 * drift['paper', 100]


def test_cost_is_consistent_with_each_scheme():
    N = 40
    ex = I.integrate(np.eye(4), MU0, CINV_U, N, 'paper')
    # the paper's scheme applies the piecewise-constant control xi_k on each step: exact cost
    assert ex.cost == pytest.approx(np.sum(ex.running_cost()[:-1]) / N, rel=1e-13)
    # rkmk4 integrates the running cost with the same tableau: converges to J = 2 H(mu0) (H constant)
    J4 = I.integrate(np.eye(4), MU0, CINV_U, 400, 'rkmk4').cost
    assert J4 == pytest.approx(2 * X.hamiltonian(MU0, CINV_U), rel=1e-9)


def test_evaluate_continuous_at_nodes_and_matches_nodes():
    ex = I.integrate(np.eye(4), MU0, CINV_U, 20, 'rkmk4')
    g, mu, xi, xip = ex.evaluate(ex.s)
    assert np.max(np.abs(g - ex.g)) < 1e-12 and np.max(np.abs(mu - ex.mu)) < 1e-12
    eps = 1e-9
    for s in (0.3, 0.05 + 1e-10):
        gl, *_ = ex.evaluate([s - eps])
        gr, *_ = ex.evaluate([s + eps])
        assert np.max(np.abs(gl - gr)) < 1e-6
    assert np.allclose(xip, X.xi_prime(mu, CINV_U))


def test_bad_integrator_inputs():
    with pytest.raises(I.IntegratorInputError, match='integrator'):
        I.check_integrator('euler', 10)
    for bad in (0, -3, 2.5, 'x', None):
        with pytest.raises(I.IntegratorInputError, match='steps'):
            I.check_integrator('paper', bad)
    for w in ([1, 1, 1, 1, 0, 1], [1, 1, 1, 1, 1, np.nan], [1, 1, 1], [1, 1, 1, 1, 1, np.inf]):
        with pytest.raises(X.ExtremalInputError, match='weights'):
            X.check_weights(w)
    with pytest.raises(X.ExtremalInputError, match='actuation'):
        X.actuated_mask('over')
