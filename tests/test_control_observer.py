"""Disturbance observer (16)-(17): convergence at the rate K0 predicts (first-order filter).

A toy plant with known M and N (linear damping plus a quadratic term) is integrated with RK4 at
a sub-step of the control step, so the observer sees a plant it did not discretise itself.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_controller.observer import DisturbanceObserver, as_gain_matrix

M_TOY = np.diag([31.4, 66.0, 66.0, 0.25, 8.3, 8.3])
M_TOY[1, 5] = M_TOY[5, 1] = 1.9      # a coupling, as in REMUS (Yrdot = Nvdot)
D_LIN = np.diag([2.0, 5.0, 5.0, 0.1, 1.0, 1.0])


def n_toy(nu, R):
    del R
    return -D_LIN @ nu - 0.5 * nu * np.abs(nu)


def simulate(d_of_t, K0, T=20.0, h=0.01, sub=10, tau_of_t=None, hold='foh', return_nu=False):
    """Closed-form-free plant M nu' = tau + N + d, RK4 with `sub` sub-steps per control step."""
    obs = DisturbanceObserver(M_TOY, n_toy, K0, h, hold=hold)
    Minv = np.linalg.inv(M_TOY)
    R = np.eye(3)
    nu = np.zeros(6)
    tau = np.zeros(6)
    ts, dh, dtrue, nus = [], [], [], []
    n = int(round(T / h))
    for k in range(n + 1):
        t = k * h
        dh.append(obs.update(nu, R, tau))
        ts.append(t)
        dtrue.append(d_of_t(t))
        nus.append(nu)
        tau = np.zeros(6) if tau_of_t is None else tau_of_t(t)

        def f(s, x, tau=tau):
            return Minv @ (tau + n_toy(x, R) + d_of_t(s))
        hs = h / sub
        for j in range(sub):
            s = t + j * hs
            k1 = f(s, nu)
            k2 = f(s + hs / 2, nu + hs / 2 * k1)
            k3 = f(s + hs / 2, nu + hs / 2 * k2)
            k4 = f(s + hs, nu + hs * k3)
            nu = nu + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    if return_nu:
        return np.array(ts), np.array(dh), np.array(dtrue), np.array(nus)
    return np.array(ts), np.array(dh), np.array(dtrue)


def test_constant_disturbance_converges_at_rate_k0():
    d = np.array([1.0, -2.0, 5.0, 0.1, -0.5, 0.3])
    k0 = np.array([1.0, 2.0, 3.0, 4.0, 2.5, 1.5])
    ts, dh, _ = simulate(lambda t: d, k0, T=6.0)
    # First-order filter from zero: d_hat_i(t) = d_i (1 - exp(-k_i t)), sampled one step late at most.
    expected = d * (1.0 - np.exp(-np.outer(ts, k0)))
    err = np.abs(dh - expected).max(axis=0) / np.abs(d)
    assert np.all(err < 0.01), err
    # The time constant is 1/k_i: the estimate crosses 63.2 % of d_i within one control step of it.
    for i in range(6):
        t63 = ts[np.argmax(dh[:, i] / d[i] >= 1.0 - np.exp(-1.0))]
        assert abs(t63 - 1.0 / k0[i]) <= 0.011


def test_zoh_variant_bias_is_the_predicted_fraction_of_the_momentum_rate():
    # Module docstring: the literal ZOH form errs by (K0 h (I - Phi)^-1 - I) M nu'; the FOH form does not.
    d = np.array([1.0, -2.0, 5.0, 0.1, -0.5, 0.3])
    k0, h = 8.0, 0.02
    ts, dh, _, nu = simulate(lambda t: d, k0, T=4.0, h=h, hold='zoh', return_nu=True)
    gain = k0 * h / (1.0 - np.exp(-k0 * h))
    mom_rate = M_TOY @ (nu[-1] - nu[-2]) / h
    assert np.linalg.norm(mom_rate) > 1.0                 # the plant is still accelerating
    assert np.allclose(dh[-1] - d, (gain - 1.0) * mom_rate, atol=2e-3 * np.abs(mom_rate).max())
    _, dh_foh, _ = simulate(lambda t: d, k0, T=4.0, h=h, hold='foh')
    assert np.allclose(dh_foh[-1], d, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize('k0', [0.5, 2.0, 8.0])
def test_sinusoid_gain_and_lag_match_the_filter(k0):
    # Paper (section 3): 0.13 Hz sinusoids; the observer should see |H| = k/sqrt(w^2+k^2), lag atan(w/k).
    w = 2 * np.pi * 0.13
    amp = np.array([6.0, 6.0, 0.0, 0.0, 0.0, 0.0])
    T = 20.0 + 10.0 / k0
    ts, dh, _ = simulate(lambda t: amp * np.sin(w * t), k0, T=T,
                         tau_of_t=lambda t: np.array([3.0 * np.cos(0.3 * t), 0, 0, 0, 0.5, 0]))
    keep = ts > T - 2 * (2 * np.pi / w)          # two periods after the transient
    t = ts[keep]
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    for i in (0, 1):
        a, b, _ = np.linalg.lstsq(basis, dh[keep, i], rcond=None)[0]
        gain = np.hypot(a, b) / amp[i]
        lag = -np.arctan2(b, a)
        H = k0 / (1j * w + k0)
        assert gain == pytest.approx(abs(H), rel=5e-3)
        assert lag == pytest.approx(-np.angle(H), abs=5e-3)
    obs = DisturbanceObserver(M_TOY, n_toy, k0, 0.01)
    assert obs.frequency_response(w)[0, 0] == pytest.approx(k0 / (1j * w + k0))


def test_full_matrix_gain_cross_coupled():
    # A non-diagonal K0: d_hat' = K0 (d - d_hat) in the eigenbasis of K0.
    rng = np.random.default_rng(3)
    Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    lam = np.array([0.8, 1.5, 2.0, 3.0, 4.0, 5.0])
    K0 = Q @ np.diag(lam) @ Q.T
    d = rng.normal(size=6)
    ts, dh, _ = simulate(lambda t: d, K0, T=3.0)
    from scipy.linalg import expm
    for k in (50, 150, 300):
        expected = (np.eye(6) - expm(-K0 * ts[k])) @ d
        assert np.allclose(dh[k], expected, atol=5e-3 * np.abs(d).max())


@settings(max_examples=25, deadline=None)
@given(st.floats(0.2, 20.0), st.floats(1e-3, 0.2))
def test_transition_matrix_is_the_exact_exponential(k0, h):
    obs = DisturbanceObserver(M_TOY, n_toy, k0, h)
    assert np.allclose(obs.Phi, np.exp(-k0 * h) * np.eye(6), rtol=1e-12, atol=1e-300)
    # d_hat = q + K0 M nu (16) holds at every sample.
    nu = np.linspace(-1, 1, 6)
    obs.update(np.zeros(6), np.eye(3))
    dh = obs.update(nu, np.eye(3), np.ones(6))
    assert np.allclose(dh, obs.q + k0 * M_TOY @ nu)


@pytest.mark.parametrize('bad, field', [(0.0, 'K0'), (-1.0, 'K0'), ([1, 2, 3], 'K0'), (np.nan, 'K0'),
                                        ([[1, 2, 0, 0, 0, 0]] + [[0] * 6] * 5, 'K0')])
def test_bad_gain_is_named(bad, field):
    with pytest.raises(ValueError, match=field):
        DisturbanceObserver(M_TOY, n_toy, bad, 0.01)


def test_bad_step_and_hold_are_named():
    with pytest.raises(ValueError, match='dt'):
        DisturbanceObserver(M_TOY, n_toy, 1.0, 0.0)
    with pytest.raises(ValueError, match='hold'):
        DisturbanceObserver(M_TOY, n_toy, 1.0, 0.01, hold='linear')
    with pytest.raises(ValueError, match='k3'):
        as_gain_matrix(0.4, 'k3', lower=0.5)
