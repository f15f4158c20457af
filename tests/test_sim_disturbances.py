"""The paper's disturbances: amplitude, frequency, mean of each part in a 100 s run; seeding."""

from __future__ import annotations

import numpy as np
import pytest

from auv_sim.disturbances import DisturbanceConfig, DisturbanceConfigError, Disturbances

DT = 0.01
T = np.arange(10000) * DT          # a 100 s run at dt = 0.01 s
PAPER = DisturbanceConfig.preset('paper')


def _series(dist, fn):
    return np.array([getattr(dist, fn)(t) for t in T])


def test_paper_preset_values():
    c = PAPER
    assert c.sinusoid_enabled and c.sinusoid_amplitude == (6.0, 6.0, 0.0, 0.0, 0.0, 0.0)
    assert c.sinusoid_frequency_hz == 0.13
    assert c.constant_value == (1.0, 1.0, 5.0, 0.0, 0.0, 0.0)
    assert c.random_amplitude == (8.0, 8.0, 8.0, 0.0, 0.0, 0.0) and c.random_hold_time is None
    assert not c.has_current


def test_sinusoid_amplitude_frequency_and_constant_mean():
    d = Disturbances(PAPER, seed=0, dt=DT)
    smooth = _series(d, 'smooth')
    const = np.array([1.0, 1.0, 5.0, 0, 0, 0])
    sin = smooth - const
    assert np.allclose(sin[:, 2:], 0.0)
    for axis in (0, 1):
        assert np.max(sin[:, axis]) == pytest.approx(6.0, abs=2e-3)
        assert np.min(sin[:, axis]) == pytest.approx(-6.0, abs=2e-3)
        spec = np.abs(np.fft.rfft(sin[:, axis]))
        freqs = np.fft.rfftfreq(len(T), DT)
        assert freqs[np.argmax(spec)] == pytest.approx(0.13, abs=0.005)
    # 100 s = 13 full periods: the mean of the smooth part is exactly the constant.
    assert np.allclose(smooth.mean(axis=0), const, atol=1e-9)


def test_random_part_is_uniform_on_minus_8_to_8_zero_mean_white():
    d = Disturbances(PAPER, seed=3, dt=DT)
    rnd = _series(d, 'random')
    assert np.all(rnd[:, 3:] == 0.0)
    x = rnd[:, :3]
    assert np.all(np.abs(x) <= 8.0) and np.all(np.abs(x).max(axis=0) > 7.99)
    assert np.all(np.abs(x.mean(axis=0)) < 0.25)               # 5 sigma of the mean: 8/sqrt(3)/100*5
    assert np.allclose(x.var(axis=0), 64.0 / 3.0, rtol=0.05)   # uniform on [-8, 8]
    hist, _ = np.histogram(x[:, 0], bins=8, range=(-8, 8))
    assert np.all(np.abs(hist - 1250) < 5 * np.sqrt(1250))      # flat
    assert abs(np.corrcoef(x[:-1, 0], x[1:, 0])[0, 1]) < 0.05   # held for one step only: white
    assert abs(np.corrcoef(x[:, 0], x[:, 1])[0, 1]) < 0.05      # axes independent
    total = _series(d, 'force')
    assert np.allclose(total, rnd + _series(d, 'smooth'))
    assert np.allclose(total.mean(axis=0)[:3], [1.0, 1.0, 5.0], atol=0.25)


def test_hold_time_keeps_the_signal_meaning_across_dt():
    cfg = DisturbanceConfig.from_dict({'random': {'amplitude': [8, 8, 8, 0, 0, 0], 'hold_time': 0.1}})
    fine = Disturbances(cfg, seed=5, dt=0.01)
    coarse = Disturbances(cfg, seed=5, dt=0.05)
    t = np.arange(2000) * 0.05
    a = np.array([fine.force(x) for x in t])
    b = np.array([coarse.force(x) for x in t])
    assert np.array_equal(a, b)                     # same held value at the same time, any dt
    held = np.array([fine.force(x) for x in np.arange(1000) * 0.01])
    assert np.all(held[0:10] == held[0]) and not np.array_equal(held[10], held[9])


def test_seed_determinism_and_order_independence():
    a = Disturbances(PAPER, seed=7, dt=DT)
    b = Disturbances(PAPER, seed=7, dt=DT)
    c = Disturbances(PAPER, seed=8, dt=DT)
    times = T[:3000]
    fa = np.array([a.force(t) for t in times])
    fb = np.array([b.force(t) for t in times[::-1]])[::-1]   # evaluated backwards
    fc = np.array([c.force(t) for t in times])
    assert np.array_equal(fa, fb)
    assert not np.allclose(fa, fc)


def test_switching_parts_off(tmp_path):
    f = tmp_path / 'scenario.yaml'
    f.write_text('name: x\ndisturbances:\n  sinusoid: {enabled: false, amplitude: [6, 6, 0, 0, 0, 0], '
                 'frequency_hz: 0.13}\n  constant: {value: [0, 0, 5, 0, 0, 0]}\n')
    cfg = DisturbanceConfig.from_yaml(f)
    d = Disturbances(cfg, seed=0)
    assert d.force(1.0).tolist() == [0, 0, 5.0, 0, 0, 0]
    assert np.all(Disturbances(DisturbanceConfig.preset('none')).force(3.0) == 0.0)


def test_config_errors_name_the_key(tmp_path):
    with pytest.raises(DisturbanceConfigError, match='unknown section'):
        DisturbanceConfig.from_dict({'sinus': {}})
    with pytest.raises(DisturbanceConfigError, match=r'random\.amplitude\[2\]'):
        DisturbanceConfig.from_dict({'random': {'amplitude': [8, 8, 'x', 0, 0, 0]}})
    with pytest.raises(DisturbanceConfigError, match='sinusoid.amplitude must be a list of 6'):
        DisturbanceConfig.from_dict({'sinusoid': {'amplitude': [6, 6]}})
    with pytest.raises(DisturbanceConfigError, match=r'unknown key constant\.values'):
        DisturbanceConfig.from_dict({'constant': {'values': [1] * 6}})
    with pytest.raises(DisturbanceConfigError, match='hold_time must be > 0'):
        DisturbanceConfig.from_dict({'random': {'hold_time': 0}})
    with pytest.raises(DisturbanceConfigError, match='min <= mean <= max'):
        DisturbanceConfig.from_dict({'current_gauss_markov': {'speed': {'mean': 1, 'max': 0.5}}})
    with pytest.raises(DisturbanceConfigError, match="'paper' or 'none'"):
        DisturbanceConfig.preset('storm')
    f = tmp_path / 'bad.yaml'
    f.write_text('disturbances: {random: {enabled: yes please}}\n')
    with pytest.raises(DisturbanceConfigError, match='random.enabled'):
        DisturbanceConfig.from_yaml(f)
    with pytest.raises(ValueError, match='t must be >= 0'):
        Disturbances(PAPER).force(-1.0)
    with pytest.raises(ValueError, match='seed'):
        Disturbances(PAPER, seed=-1)


def test_constant_and_gauss_markov_current():
    cfg = DisturbanceConfig.from_dict({
        'current_constant': {'velocity_ned': [0.2, 0.0, 0.0]},
        'current_gauss_markov': {'hold_time': 0.1, 'speed': {'mean': 0.1, 'min': 0.0, 'max': 0.3, 'mu': 0.05,
                                                             'noise': 0.02},
                                 'horizontal_angle': {'mean': 1.0, 'min': 0.5, 'max': 1.5, 'mu': 0.05,
                                                      'noise': 0.02}}})
    d = Disturbances(cfg, seed=2, dt=DT)
    assert d.gauss_markov_state(0.0) == (0.1, 1.0, 0.0)          # starts at the means
    states = np.array([d.gauss_markov_state(t) for t in T])
    assert np.all((states[:, 0] >= 0.0) & (states[:, 0] <= 0.3))
    assert np.all((states[:, 1] >= 0.5) & (states[:, 1] <= 1.5))
    assert np.all(states[:, 2] == 0.0)
    assert np.ptp(states[:, 0]) > 0.02                           # it does wander
    assert np.all(states[0:10] == states[0])                     # held for 0.1 s
    v = d.current_ned(42.0)
    s, ha, _ = d.gauss_markov_state(42.0)
    assert np.allclose(v, [0.2 + s * np.cos(ha), s * np.sin(ha), 0.0])
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])   # heading east
    assert np.allclose(d.current(42.0, R), np.r_[R.T @ v, 0, 0, 0])
    again = Disturbances(cfg, seed=2, dt=DT)
    assert again.gauss_markov_state(99.9) == d.gauss_markov_state(99.9)
    assert Disturbances(cfg, seed=3, dt=DT).gauss_markov_state(99.9) != d.gauss_markov_state(99.9)


def test_mean_reversion_of_gauss_markov():
    # Strong reversion (mu = 1/s) and small noise: the long-run mean is the configured mean.
    cfg = DisturbanceConfig.from_dict({'current_gauss_markov': {
        'hold_time': 0.1, 'speed': {'mean': 0.5, 'min': 0.0, 'max': 1.0, 'mu': 1.0, 'noise': 0.05}}})
    d = Disturbances(cfg, seed=0)
    s = np.array([d.gauss_markov_state(t)[0] for t in np.arange(5000) * 0.1])
    assert s.mean() == pytest.approx(0.5, abs=0.01)
