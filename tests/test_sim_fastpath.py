"""The plant's fused fast paths give the same bits as the general code they replace.

``Remus100._nu_dot_fast`` (N0 and the block M^-1 product in one closure), ``Plant._advance_fast``
(RKMK4 on scalars) and ``Disturbances.force_tuple`` (smooth + random inlined, one sin per phase)
are speed-ups only: the batch closed loop, the ROS lockstep mission and the bag replay are pinned
bit for bit, so these must not change a single bit.  References: the general paths of the same
modules (``_N0`` + the list-based ``nu_dot_single`` branch, ``Plant._advance`` with the model's
fast kernel switched off) and the per-axis formula ``const + a sin(omega t + phase) + random``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_sim.actuators import ActuatorLimits
from auv_sim.disturbances import DisturbanceConfig, Disturbances
from auv_sim.plant import Plant
from auv_sim.remus100 import Remus100

MODEL = Remus100()


def _general_nu_dot(model, nu, k, f):
    """The list-based decoupled branch of ``nu_dot_single`` (the code the fused kernel inlines)."""
    n0 = model._N0(*nu, *k)
    a0, a1, a2, a3, a4, a5 = [f[i] + n0[i] for i in range(6)]
    (m00, _, m02, _, m04, _, _, m11, _, m13, _, m15, m20, _, m22, _, m24, _,
     _, m31, _, m33, _, m35, m40, _, m42, _, m44, _, _, m51, _, m53, _, m55) = model._Mi
    return [m00 * a0 + m02 * a2 + m04 * a4, m11 * a1 + m13 * a3 + m15 * a5, m20 * a0 + m22 * a2 + m24 * a4,
            m31 * a1 + m33 * a3 + m35 * a5, m40 * a0 + m42 * a2 + m44 * a4, m51 * a1 + m53 * a3 + m55 * a5]


def test_fused_nu_dot_is_bit_identical_to_the_general_path():
    assert MODEL._nu_dot_fast is not None          # REMUS: Prestero's form, decoupled M
    rng = np.random.default_rng(5)
    for scale in (1e-3, 0.3, 2.0):
        for _ in range(300):
            nu = rng.normal(scale=scale, size=6).tolist()
            k = rng.normal(size=3).tolist()
            f = rng.normal(scale=5.0, size=6).tolist()
            ref = _general_nu_dot(MODEL, nu, k, f)
            assert MODEL._nu_dot_fast(*nu, *k, *f) == ref
            assert MODEL.nu_dot_single(nu, k, f) == ref
    # Signed zeros at rest (abs() keeps +0.0 either way).
    zero = [0.0, -0.0, 0.0, -0.0, 0.0, -0.0]
    got = MODEL._nu_dot_fast(*zero, 0.0, 0.0, 1.0, *zero)
    assert [math.copysign(1.0, x) for x in got] == [math.copysign(1.0, x) for x in
                                                      _general_nu_dot(MODEL, zero, [0.0, 0.0, 1.0], zero)]


def test_mismatched_model_keeps_its_own_coefficients_in_the_kernel():
    other = Remus100(MODEL.params.scaled(1.2, rng=np.random.default_rng(3)))
    nu, k, f = [1.2, 0.1, -0.05, 0.02, 0.03, -0.1], [0.05, -0.02, 0.998], [3.0, 1.0, 5.0, 0.0, 0.5, -0.4]
    assert other._nu_dot_fast(*nu, *k, *f) == _general_nu_dot(other, nu, k, f)
    assert other._nu_dot_fast(*nu, *k, *f) != MODEL._nu_dot_fast(*nu, *k, *f)


@pytest.mark.parametrize('actuation', ['underactuated', 'full'])
def test_scalar_rkmk4_step_is_bit_identical_to_the_general_step(actuation):
    fast_model = Remus100(MODEL.params)
    slow_model = Remus100(MODEL.params)
    slow_model._nu_dot_fast = None                 # general _advance and the list-based nu_dot_single
    lim = ActuatorLimits.for_mode(actuation, MODEL.params)
    g0 = np.eye(4)
    g0[:3, 3] = (1.0, -2.0, 3.0)
    plants = [Plant(m, lim, Disturbances(DisturbanceConfig.preset('paper'), seed=7, dt=0.01), dt=0.01, g0=g0,
                    nu0=[0.5, 0.0, 0.1, 0.0, 0.02, -0.05]) for m in (fast_model, slow_model)]
    rng = np.random.default_rng(11)
    taus = rng.uniform(-8.0, 8.0, (1500, 6)).tolist()
    for tau in taus:
        r_fast = plants[0].step(tau)
        r_slow = plants[1].step(tau)
        assert r_fast.d.tolist() == r_slow.d.tolist()
    assert np.array_equal(plants[0].g, plants[1].g)
    assert np.array_equal(plants[0].nu, plants[1].nu)
    assert abs(plants[0].nu).max() > 0.1               # the run went somewhere


def test_force_tuple_is_smooth_plus_random_per_axis_bit_for_bit():
    cfg = DisturbanceConfig.from_dict({
        'sinusoid': {'amplitude': [6.0, 6.0, 2.0, 0.0, 0.5, 0.0], 'frequency_hz': 0.13,
                     'phase_rad': [0.0, 0.0, 1.0, 0.0, 1.0, 0.0]},
        'constant': {'value': [1.0, 1.0, 5.0, 0.0, 0.0, -0.2]},
        'random': {'amplitude': [8.0, 8.0, 8.0, 0.0, 0.0, 0.0]}})
    dist = Disturbances(cfg, seed=3, dt=0.01)
    omega = 2.0 * math.pi * 0.13
    for j in range(0, 30000, 7):
        t = j * 0.01
        smooth = list(cfg.constant_value)
        for i in range(6):
            if cfg.sinusoid_amplitude[i] != 0.0:
                smooth[i] += cfg.sinusoid_amplitude[i] * math.sin(omega * t + cfg.sinusoid_phase_rad[i])
        assert dist.smooth_tuple(t) == smooth
        rnd = dist.random_tuple(t)
        assert dist.force_tuple(t) == [smooth[i] + rnd[i] for i in range(6)]
    assert Disturbances(DisturbanceConfig.preset('none')).force_tuple(1.0) == [0.0] * 6
    with pytest.raises(ValueError, match='>= 0'):
        dist.force_tuple(-1.0)


def test_overridden_dynamics_are_not_bypassed_by_the_fast_path():
    class Heavier(Remus100):
        def nu_dot_single(self, nu, k, f, v_c=None):
            return [0.5 * a for a in super().nu_dot_single(nu, k, f, v_c)]

    assert Heavier(MODEL.params)._nu_dot_fast is None        # a subclass takes the general path
    tau = [5.0, 0.0, 0.0, 0.0, 0.3, -0.2]
    ref = Plant(Remus100(MODEL.params), dt=0.01)
    sub = Plant(Heavier(MODEL.params), dt=0.01)
    patched_model = Remus100(MODEL.params)
    calls = []

    def counting(nu, k, f, v_c=None):
        calls.append(1)
        return Remus100.nu_dot_single(patched_model, nu, k, f, v_c)

    patched_model.nu_dot_single = counting                    # an instance override is honoured too
    patched = Plant(patched_model, dt=0.01)
    for _ in range(50):
        ref.step(tau)
        sub.step(tau)
        patched.step(tau)
    assert len(calls) == 4 * 50
    assert np.array_equal(patched.nu, ref.nu) and np.array_equal(patched.g, ref.g)
    assert sub.nu[0] < ref.nu[0]                               # the subclass's own dynamics were used
