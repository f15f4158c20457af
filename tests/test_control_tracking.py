"""Outer loop (22): the law, gain validation, saturation reporting (never beyond a limit)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_controller.core import ConfigError, ControllerConfig
from auv_controller.guidance import make_guidance, model_N
from auv_controller.settings import default_config
from auv_controller.tracking import OuterLoop
from auv_msgs_py import se3
from auv_sim.actuators import ActuatorLimits
from auv_sim.remus100 import Remus100

MODEL = Remus100()
UNDER = ActuatorLimits.for_mode('underactuated', MODEL.params)
FULL = ActuatorLimits.for_mode('full', MODEL.params)
vec6 = st.lists(st.floats(-3, 3), min_size=6, max_size=6).map(np.array)


@settings(max_examples=60, deadline=None)
@given(vec6, vec6, vec6, vec6, st.floats(0.51, 50.0))
def test_law_is_paper_22_and_closes_the_velocity_error(nu, V, Vd, d_hat, k3):
    R = se3.so3_exp(nu[3:] * 0.3)
    out = OuterLoop(MODEL, k3).command(nu, R, V, Vd, d_hat)
    expected = -k3 * (nu - V) + MODEL.M @ Vd - MODEL.N(nu, R) - d_hat
    assert np.allclose(out.tau, expected, rtol=1e-12, atol=1e-9)
    # With the plant M nu' = tau + N + d and d_hat = d: M e' = -k3 e (the Lyapunov derivation of (23)).
    e_dot = MODEL.nu_dot(nu, R, out.tau, d=d_hat) - Vd
    assert np.allclose(MODEL.M @ e_dot, -k3 * (nu - V), atol=1e-8)


@settings(max_examples=100, deadline=None)
@given(vec6.map(lambda x: 10 * x), vec6, st.sampled_from([UNDER, FULL]))
def test_saturation_never_exceeds_a_limit_and_is_reported(nu, V, limits):
    R = np.eye(3)
    out = OuterLoop(MODEL, 40.0, limits).command(nu, R, V, np.zeros(6), np.zeros(6))
    assert np.all(np.abs(out.tau) <= limits.tau_max + 0.0)
    assert np.all(out.tau[~limits.actuated] == 0.0)
    over = limits.actuated & (np.abs(out.tau_demand) > limits.tau_max)
    assert np.array_equal(out.saturated, over)
    inside = limits.actuated & ~over
    assert np.array_equal(out.tau[inside], out.tau_demand[inside])


@pytest.mark.parametrize('k3', [0.5, 0.2, -1.0, [1, 1, 1, 1, 1, 0.4], float('nan')])
def test_k3_must_exceed_one_half(k3):
    with pytest.raises(ValueError, match='k3'):
        OuterLoop(MODEL, k3)
    with pytest.raises(ConfigError, match='k3'):
        ControllerConfig.from_dict({'k3': k3})


def test_matrix_gain_and_no_observer():
    K = np.diag([30.0, 40, 40, 2, 20, 20])
    K[4, 5] = K[5, 4] = 1.0
    nu, V = np.linspace(-1, 1, 6), np.zeros(6)
    out = OuterLoop(MODEL, K).command(nu, np.eye(3), V, np.zeros(6), None)
    assert np.allclose(out.tau, -K @ nu - MODEL.N(nu, np.eye(3)))


def test_model_N_fast_path_is_bit_identical():
    rng = np.random.default_rng(4)
    for _ in range(20):
        nu = rng.normal(size=6)
        R = se3.so3_exp(rng.normal(size=3))
        assert np.array_equal(np.array(model_N(MODEL, nu, R)), MODEL.N(nu, R))


def test_bad_settings_are_named():
    with pytest.raises(ConfigError, match='guidance'):
        ControllerConfig.from_dict({'guidance': 'magic'})
    with pytest.raises(ConfigError, match='unknown controller setting'):
        ControllerConfig.from_dict({'kp': 1.0})
    with pytest.raises(ConfigError, match='feedforward'):
        ControllerConfig.from_dict({'feedforward': 'later'})
    with pytest.raises(ValueError, match='lookahead'):
        make_guidance('los', lookahead=-1.0)
    with pytest.raises(ValueError, match='unknown parameter'):
        make_guidance('los', look_ahead=2.0)
    with pytest.raises(ValueError, match='unknown guidance'):
        make_guidance('pure-pursuit')


def test_shipped_controller_defaults_load():
    cfg = default_config()
    assert cfg.guidance_law('underactuated') == 'los' and cfg.guidance_law('full') == 'pose-full'
    assert np.all(np.asarray(cfg.k3) > 0.5)


def test_malformed_controller_file_is_one_named_error(tmp_path):
    bad = tmp_path / 'controller.yaml'
    bad.write_text('controller: {k3: [1, 2\n')
    with pytest.raises(ConfigError, match='controller.yaml: not valid YAML') as info:
        default_config(bad)
    assert len(str(info.value).splitlines()) == 1
    bad.write_bytes(b'controller: \xff\xfe\n')
    with pytest.raises(ConfigError, match='controller.yaml: not a text file'):
        default_config(bad)
