"""The REMUS 100 model: the C/D/g split against Prestero's summed equations, M, the YAML file."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_msgs_py import se3
from auv_msgs_py.paths import config_file
from auv_sim.remus100 import ParameterError, Remus100, Remus100Params

MODEL = Remus100()
P = MODEL.params

# Realistic REMUS 100 envelope: |u| <= 3 m/s, |v|, |w| <= 1.5 m/s, rates <= 2 rad/s.
_lin = st.floats(-1.5, 1.5)
_ang = st.floats(-2.0, 2.0)
states = st.tuples(st.floats(-3.0, 3.0), _lin, _lin, _ang, _ang, _ang)
angles = st.tuples(st.floats(-math.pi, math.pi), st.floats(-1.5, 1.5), st.floats(-math.pi, math.pi))


def prestero_sum(c: Remus100Params, nu, rpy):
    """REMUS100.md's force equations, written out literally (x_G = y_G = 0, origin at the CB)."""
    u, v, w, p, q, r = nu
    phi, th, _ = rpy
    m, zg, W, B = c.m, c.z_G, c.W, c.B
    s, co = math.sin, math.cos
    X = (-(W - B) * s(th) + c.Xuu * u * abs(u) + (c.Xwq - m) * w * q + c.Xqq * q * q + (c.Xvr + m) * v * r
         + c.Xrr * r * r - m * zg * p * r)
    Y = ((W - B) * co(th) * s(phi) + c.Yvv * v * abs(v) + c.Yrr * r * abs(r) + c.Yuv * u * v + (c.Ywp + m) * w * p
         + (c.Yur - m) * u * r - m * zg * q * r + c.Ypq * p * q)
    Z = ((W - B) * co(th) * co(phi) + c.Zww * w * abs(w) + c.Zqq * q * abs(q) + c.Zuw * u * w + (c.Zuq + m) * u * q
         + (c.Zvp - m) * v * p + m * zg * (p * p + q * q) + c.Zrp * r * p)
    K = (-zg * W * co(th) * s(phi) + c.Kpp * p * abs(p) - (c.Izz - c.Iyy) * q * r - m * zg * w * p
         + m * zg * u * r)
    M = (-zg * W * s(th) + c.Mww * w * abs(w) + c.Mqq * q * abs(q) + (c.Mrp - (c.Ixx - c.Izz)) * r * p
         + m * zg * (v * r - w * q) + c.Muq * u * q + c.Muw * u * w + c.Mvp * v * p)
    N = (c.Nvv * v * abs(v) + c.Nrr * r * abs(r) + c.Nuv * u * v + (c.Npq - (c.Iyy - c.Ixx)) * p * q
         + c.Nwp * w * p + c.Nur * u * r)
    return np.array([X, Y, Z, K, M, N])


def _tol(ref):
    # 1e-12 relative to the largest term (Yvv v|v| reaches ~3000 N in this envelope).
    return 1e-12 * max(1.0, float(np.max(np.abs(ref))))


@settings(max_examples=300, deadline=None)
@given(states, angles)
def test_split_reproduces_prestero_sum(nu, rpy):
    nu = np.array(nu)
    R = se3.rpy_to_rotmat(np.array(rpy))
    ref = prestero_sum(P, nu, rpy)
    split = -MODEL.C(nu) @ nu - MODEL.D(nu) @ nu - MODEL.g(R)
    assert np.max(np.abs(split - ref)) <= _tol(ref)
    assert np.max(np.abs(MODEL.N(nu, R) - ref)) <= _tol(ref)


@settings(max_examples=100, deadline=None)
@given(states, angles)
def test_split_with_neutral_and_paper_variants(nu, rpy):
    # The identity must not depend on the parameter values (paper sign of Yrdot = Nvdot, B = W).
    c = P.replace(Yrdot=-1.93, Nvdot=-1.93, B=P.W, Mqq=-9.4)
    model = Remus100(c)
    nu = np.array(nu)
    R = se3.rpy_to_rotmat(np.array(rpy))
    ref = prestero_sum(c, nu, rpy)
    split = -model.C(nu) @ nu - model.D(nu) @ nu - model.g(R)
    assert np.max(np.abs(split - ref)) <= _tol(ref)


@settings(max_examples=100, deadline=None)
@given(states, angles)
def test_general_form_with_cg_and_cb_offsets(nu, rpy):
    # x_G, y_G != 0 and a CB off the origin take the general rigid-body/restoring path; the split
    # identity must still hold, and with zero offsets both paths agree.
    model = Remus100(P.replace(x_G=0.012, y_G=-0.004, x_B=0.003, z_B=-0.002))
    assert model._N0 == model._N0_general and MODEL._N0 == MODEL._N0_prestero
    nu = np.array(nu)
    R = se3.rpy_to_rotmat(np.array(rpy))
    split = -model.C(nu) @ nu - model.D(nu) @ nu - model.g(R)
    assert np.max(np.abs(split - model.N(nu, R))) <= _tol(split)
    k = R[2]
    a = np.array(MODEL._N0_general(*nu, *k))
    b = np.array(MODEL._N0_prestero(*nu, *k))
    assert np.max(np.abs(a - b)) <= _tol(a)
    acc = model.nu_dot(nu, R, np.ones(6))
    assert np.allclose(model.nu_dot_single(tuple(nu), tuple(k), (1.0,) * 6), acc, rtol=1e-13, atol=1e-12)


def test_split_batched_matches_single():
    rng = np.random.default_rng(3)
    nu = rng.uniform(-1, 1, (4, 5, 6))
    R = se3.so3_exp(rng.normal(size=(4, 5, 3)))
    N = MODEL.N(nu, R)
    assert N.shape == (4, 5, 6)
    for i in range(4):
        for j in range(5):
            assert np.allclose(N[i, j], MODEL.N(nu[i, j], R[i, j]), rtol=0, atol=1e-12)
    lhs = -np.einsum('...ij,...j', MODEL.C(nu), nu) - np.einsum('...ij,...j', MODEL.D(nu), nu) - MODEL.g(R)
    assert np.allclose(lhs, N, rtol=0, atol=1e-11)


@pytest.mark.parametrize('variant', [{}, {'Yrdot': -1.93, 'Nvdot': -1.93}])
def test_mass_matrix_symmetric_positive_definite(variant):
    M = Remus100(P.replace(**variant)).M
    assert np.array_equal(M, M.T)
    assert np.linalg.eigvalsh(M)[0] > 0.1
    # Prestero's entries, including the m z_G coupling and the sign of the added-mass cross terms.
    assert M[0, 0] == pytest.approx(30.48 + 0.93)
    assert M[0, 4] == pytest.approx(30.48 * 0.0196)
    assert M[1, 3] == pytest.approx(-30.48 * 0.0196)
    assert M[2, 4] == pytest.approx(1.93)
    assert M[1, 5] == M[5, 1] == pytest.approx(-variant.get('Yrdot', 1.93))
    assert np.allclose(MODEL.M @ MODEL.M_inv, np.eye(6), atol=1e-13)


def test_mass_matrix_not_positive_definite_is_an_error():
    with pytest.raises(ParameterError, match='positive definite'):
        Remus100(P.replace(Xudot=40.0))


@settings(max_examples=100, deadline=None)
@given(states)
def test_coriolis_is_skew_symmetric(nu):
    nu = np.array(nu)
    for C in (MODEL.C_RB(nu), MODEL.C_A(nu)):
        assert np.allclose(C, -C.T, rtol=0, atol=1e-13)
        assert abs(nu @ C @ nu) < 1e-11


def test_restoring_force_from_rotation_matrix():
    rpy = np.array([0.3, -0.4, 1.1])
    g = MODEL.g(se3.rpy_to_rotmat(rpy))
    phi, th = rpy[0], rpy[1]
    WmB = P.W - P.B
    ref = -np.array([-WmB * math.sin(th), WmB * math.cos(th) * math.sin(phi), WmB * math.cos(th) * math.cos(phi),
                     -P.z_G * P.W * math.cos(th) * math.sin(phi), -P.z_G * P.W * math.sin(th), 0.0])
    assert np.allclose(g, ref, atol=1e-12)
    # At rest and level only the net buoyancy acts (upward, -z in NED): 7 N.
    assert np.allclose(MODEL.N(np.zeros(6), np.eye(3)), [0, 0, -7.0, 0, 0, 0], atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(states, angles, st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-0.5, 0.5)))
def test_current_forms_agree(nu, rpy, vc_ned):
    """N0(nu_r) + M nu_c' equals Fossen's (10.1): rigid body on nu, added mass and damping on nu_r."""
    nu = np.array(nu)
    R = se3.rpy_to_rotmat(np.array(rpy))
    v_c = R.T @ np.array(vc_ned)
    nu_c = np.r_[v_c, 0.0, 0.0, 0.0]
    nu_r = nu - nu_c
    nu_c_dot = np.r_[-np.cross(nu[3:], v_c), 0.0, 0.0, 0.0]
    rhs = (-MODEL.C_RB(nu) @ nu - MODEL.C_A(nu_r) @ nu_r - MODEL.D(nu_r) @ nu_r - MODEL.g(R)
           + MODEL.M_A @ nu_c_dot)
    N = MODEL.N(nu, R, nu_c)
    assert np.max(np.abs(N - rhs)) <= 1e-11 * max(1.0, float(np.max(np.abs(rhs))))
    assert np.array_equal(MODEL.N(nu, R, np.zeros(6)), MODEL.N(nu, R))


def test_current_must_be_irrotational():
    with pytest.raises(ValueError, match='nu_c'):
        MODEL.N(np.zeros(6), np.eye(3), np.array([0.1, 0, 0, 0.1, 0, 0]))


@settings(max_examples=100, deadline=None)
@given(states, angles, st.tuples(*[st.floats(-10, 10)] * 6), st.tuples(st.floats(-1, 1), st.floats(-1, 1),
                                                                        st.floats(-1, 1)))
def test_single_state_path_and_inverse_dynamics(nu, rpy, tau, vc):
    nu, tau = np.array(nu), np.array(tau)
    R = se3.rpy_to_rotmat(np.array(rpy))
    acc = MODEL.nu_dot(nu, R, tau)
    fast = np.array(MODEL.nu_dot_single(tuple(nu), tuple(R[2]), tuple(tau)))
    assert np.allclose(fast, acc, rtol=1e-13, atol=1e-12)
    nu_c = np.r_[vc, 0, 0, 0]
    acc_c = MODEL.nu_dot(nu, R, tau, nu_c=nu_c)
    fast_c = np.array(MODEL.nu_dot_single(tuple(nu), tuple(R[2]), tuple(tau), tuple(vc)))
    assert np.allclose(fast_c, acc_c, rtol=1e-13, atol=1e-12)
    assert np.allclose(MODEL.tau_required(nu, acc, R), tau, rtol=0, atol=1e-10)
    assert np.array_equal(np.array(MODEL.N_single(tuple(nu), tuple(R[2]))), MODEL.N(nu, R))
    assert np.allclose(MODEL.N_single(tuple(nu), tuple(R[2]), tuple(vc)), MODEL.N(nu, R, nu_c), rtol=1e-13,
                       atol=1e-11)
    assert np.allclose(MODEL.nu_dot(nu, R, tau - 1.0, d=np.ones(6)), acc, atol=1e-12)


def test_bad_inputs_name_the_argument():
    with pytest.raises(ValueError, match='nu must have shape'):
        MODEL.N(np.zeros(5), np.eye(3))
    with pytest.raises(ValueError, match='R contains a non-finite'):
        MODEL.g(np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match='tau'):
        MODEL.nu_dot(np.zeros(6), np.eye(3), [1, 2, 3])


# -- the parameter file ------------------------------------------------------------------------------

def _doc():
    return yaml.safe_load(config_file('auv_sim', 'remus100.yaml').read_text())


def test_every_yaml_entry_has_value_unit_and_source():
    params = _doc()['parameters']
    assert set(params) == set(Remus100Params.field_names())
    for name, entry in params.items():
        assert isinstance(entry['value'], (int, float)), name
        assert entry.get('unit'), name
        assert len(str(entry.get('source', ''))) > 5, name


def test_reference_values():
    # REMUS100.md defaults (the first value of each cell).
    assert (P.W, P.B, P.m, P.z_G) == (299.0, 306.0, 30.48, 0.0196)
    assert (P.Yrdot, P.Nvdot, P.Zqdot, P.Mwdot) == (1.93, 1.93, -1.93, -1.93)
    assert (P.Yvv, P.Zww, P.Mqq, P.Nrr) == (-1310.0, -131.0, -188.0, -94.0)
    assert P.X_max == 7.0


def test_moment_limits_follow_from_the_fins():
    fins = MODEL.fin_limits()
    assert P.M_max == pytest.approx(fins['M'], rel=1e-4)
    assert P.N_max == pytest.approx(fins['N'], rel=1e-4)
    assert P.fin_max == pytest.approx(math.radians(20.0))


def test_missing_and_invalid_entries_name_the_key(tmp_path):
    doc = _doc()
    del doc['parameters']['Muw']
    f = tmp_path / 'a.yaml'
    f.write_text(yaml.safe_dump(doc))
    with pytest.raises(ParameterError, match="missing parameter 'Muw'"):
        Remus100Params.from_yaml(f)
    doc = _doc()
    doc['parameters']['Xuu']['value'] = 'fast'
    f.write_text(yaml.safe_dump(doc))
    with pytest.raises(ParameterError, match="'Xuu' must be a number"):
        Remus100Params.from_yaml(f)
    doc = _doc()
    doc['parameters']['m']['value'] = -1.0
    f.write_text(yaml.safe_dump(doc))
    with pytest.raises(ParameterError, match="'m' must be > 0"):
        Remus100Params.from_yaml(f)
    doc = _doc()
    doc['parameters']['Xuuu'] = {'value': 1.0}
    f.write_text(yaml.safe_dump(doc))
    with pytest.raises(ParameterError, match="unknown parameter 'Xuuu'"):
        Remus100Params.from_yaml(f)
    f.write_text('vehicle: x\n')
    with pytest.raises(ParameterError, match='parameters'):
        Remus100Params.from_yaml(f)
    with pytest.raises(ParameterError, match='cannot read'):
        Remus100Params.from_yaml(tmp_path / 'nope.yaml')
    with pytest.raises(ParameterError, match="'B' must be finite"):
        P.replace(B=float('nan'))
    with pytest.raises(ParameterError, match="unknown vehicle parameter 'Bx'"):
        P.replace(Bx=1.0)


def test_scaled_copy():
    s = P.scaled(1.1)
    assert s.Muw == pytest.approx(1.1 * P.Muw) and s.m == pytest.approx(1.1 * P.m)
    assert (s.W, s.B, s.z_G, s.X_max) == (P.W, P.B, P.z_G, P.X_max)
    r1 = P.scaled(1.2, rng=np.random.default_rng(0))
    r2 = P.scaled(1.2, rng=np.random.default_rng(0))
    assert r1 == r2 and r1 != P
    ratios = np.array([getattr(r1, k) / getattr(P, k) for k in ('Xuu', 'Muw', 'Mqdot', 'Yvv')])
    assert np.all(np.abs(ratios - 1.0) <= 0.2) and np.ptp(ratios) > 0
    assert (r1.Yrdot, r1.Zqdot) == (r1.Nvdot, r1.Mwdot)  # M stays symmetric
    Remus100(r1)  # still a valid model
    with pytest.raises(ParameterError):
        P.scaled(-1.0)
