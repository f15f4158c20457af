"""The figures of a long run: memory flat in its duration, the curves drawn honestly (issue 21, item 6).

``save_figures`` reads the series a piece of rows at a time (from ``series.npz`` through ``NpzColumns``) and
draws a curve of more than ``MAX_POINTS`` samples as its min/max envelope: every bin's smallest and largest
sample, so no extremum is dropped and the line covers the same pixels.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from auv_bringup import figures
from auv_bringup.figures import FIGURE_NAMES, MAX_POINTS, PIECE, envelope, save_figures
from auv_msgs_py import se3
from auv_msgs_py.history import NpzColumns
from auv_planner.reference import SampledReference


def _spiky(n, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.05
    y = np.sin(0.01 * t) + 0.05 * rng.standard_normal(n)
    spikes = rng.choice(n, 25, replace=False)
    y[spikes] += rng.choice([-1.0, 1.0], 25) * rng.uniform(2.0, 5.0, 25)     # single-sample peaks
    return t, y, spikes


def test_a_short_curve_is_drawn_sample_by_sample():
    t, y, _ = _spiky(MAX_POINTS)
    te, ye = envelope(t, y)
    assert np.array_equal(te, t) and np.array_equal(ye, y)


def test_a_curve_of_max_points_samples_is_drawn_whole_even_where_it_is_flat():
    """Up to ``MAX_POINTS`` samples inclusive, every sample is drawn.  (Bins of two samples would keep both of a
    pair that differ, but a flat stretch, an unactuated axis's zero or a saturated one, gives a tie whose
    min and max are the same sample: the other is lost and the curve ends a sample early.)"""
    t, y, _ = _spiky(MAX_POINTS)
    y[1000:1500] = 0.0
    y[-2:] = 7.0
    te, ye = envelope(t, y)
    assert np.array_equal(te, t) and np.array_equal(ye, y)


@pytest.mark.parametrize('n', [MAX_POINTS + 1, 36_000, 100_003])
def test_the_envelope_keeps_every_bins_extremes_in_time_order(n):
    t, y, spikes = _spiky(n)
    te, ye = envelope(t, y)
    assert len(te) <= MAX_POINTS
    assert np.all(np.diff(te) >= 0)                                   # in time order
    idx = np.round(te / 0.05).astype(int)
    assert np.array_equal(y[idx], ye)                                 # the points are samples of the curve
    assert set(spikes.tolist()) <= set(idx.tolist())                  # no single-sample peak dropped
    w = -(-2 * n // MAX_POINTS)
    for b in range(0, n, w):                                          # each bin's min and max are drawn
        inside = (idx >= b) & (idx < b + w)
        assert ye[inside].max() == y[b:b + w].max() and ye[inside].min() == y[b:b + w].min()


def _pixels(t, y, path):
    plt = figures._plt()
    fig, ax = plt.subplots(figsize=(5.0, 2.5))
    ax.plot(t, y, 'C0', lw=0.8)
    ax.set_xlim(t[0], t[-1])
    ax.set_ylim(-6.0, 6.0)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    import matplotlib.image
    return matplotlib.image.imread(path)


def test_the_envelope_looks_like_the_whole_curve_where_a_stride_would_not(tmp_path):
    t, y, _ = _spiky(36_000)
    whole = _pixels(t, y, tmp_path / 'whole.png')
    te, ye = envelope(t, y)
    k = -(-len(t) // MAX_POINTS)
    strided = _pixels(t[::k], y[::k], tmp_path / 'stride.png')        # as many points, extremes dropped

    def differ(img):
        return float(np.mean(np.abs(img - whole).max(axis=-1) > 0.25))
    drawn = differ(_pixels(te, ye, tmp_path / 'env.png'))
    assert drawn < 0.002, drawn
    assert differ(strided) > 5 * max(drawn, 0.002), (differ(strided), drawn)     # the check can fail


def _series(n, seed=1):
    """A synthetic series of ``n`` control samples with the columns ``series.npz`` has."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.05
    rv = np.column_stack([0.1 * np.sin(0.01 * t), 0.2 * np.cos(0.013 * t), 0.3 * np.sin(0.007 * t)])
    g_star = se3.make_pose(se3.so3_exp(rv), np.column_stack([np.minimum(t, 20.0), 0 * t, 0 * t]))
    g = g_star.copy()
    g[:, :3, 3] += 0.1 * rng.standard_normal((n, 3))
    def six(s=1.0):                                             # smooth, a little noise (quick to draw)
        return s * (np.sin(0.02 * t[:, None] * rng.uniform(0.5, 2.0, 6) + rng.uniform(0, 6, 6))
                    + 0.02 * rng.standard_normal((n, 6)))
    return {'t': t, 'g': g, 'nu': six(), 'g_star': g_star, 'V_star': six(0.1), 'V_star_dot': six(0.01),
            'V_ref': six(), 'd_hat': six(), 'tau': np.clip(six(5.0), -7, 7), 'tau_demand': six(5.0),
            'saturated': rng.random((n, 6)) < 0.01, 'd': six(), 'd_smooth': six(0.5)}


def _result(series, trajectory):
    sc = SimpleNamespace(name='synthetic', seed=0, g0=np.eye(4), gd=se3.make_pose(np.eye(3), np.array([20.0, 0, 0])))
    metrics = {'T_f': 40.0, 'observer_rms_error_smooth_ratio': 0.5, 'rms_velocity_error': 0.1,
               'max_velocity_error': 0.2, 'max_position_error_m': 0.3, 'final_position_error_m': 0.4,
               'saturation_time_s': [1.0] * 6}
    return SimpleNamespace(scenario=sc, variant='full', series=series, metrics=metrics, trajectory=trajectory)


def test_the_figures_read_series_npz_a_piece_at_a_time_and_equal_those_of_the_arrays(tmp_path, monkeypatch):
    n = 3 * PIECE + 17                                               # several pieces and a short last bin
    S = _series(n)
    np.savez(tmp_path / 'series.npz', **S)
    plan = SampledReference(np.round(S['t'][:802] * 1e9).astype(np.int64), S['g_star'][:802], S['V_star'][:802],
                            S['V_star_dot'][:802])
    from auv_sim.actuators import ActuatorLimits
    limits = ActuatorLimits(tau_max=np.array([7.0, 0, 0, 0, 5.0, 5.0]), actuated=np.array([1, 0, 0, 0, 1, 1], bool),
                            mode='underactuated')
    read = []
    rows = NpzColumns.rows

    def counted(self, key, start, stop):
        read.append(stop - start)
        return rows(self, key, start, stop)
    monkeypatch.setattr(NpzColumns, 'rows', counted)
    save_figures(_result(NpzColumns(tmp_path / 'series.npz'), plan), tmp_path / 'file', limits=limits)
    w = -(-2 * n // MAX_POINTS)
    assert read and max(read) <= w * -(-PIECE // w)                  # never a whole array
    save_figures(_result(S, plan), tmp_path / 'arrays', limits=limits)
    for name in FIGURE_NAMES:
        assert (tmp_path / 'file' / name).read_bytes() == (tmp_path / 'arrays' / name).read_bytes(), name


def test_a_saturated_sample_shades_its_bin():
    n = 36_000
    t = np.arange(n) * 0.05
    sat = np.zeros((n, 6), dtype=bool)
    sat[12_345, 4] = True                                            # one sample
    S = dict(_series(n), saturated=sat)
    w = -(-2 * n // MAX_POINTS)
    *_, sat_t, mask = figures._reduce(figures._Series(S), w)
    shaded = sat_t[mask[:, 4]]
    assert len(shaded) == 2 and shaded[0] <= t[12_345] <= shaded[1] and shaded[1] - shaded[0] < w * 0.05
    assert not mask[:, [0, 1, 2, 3, 5]].any()


def test_mission_figures_read_the_plan_up_to_T_f_only(tmp_path, monkeypatch):
    """``mission_outputs.save_run_figures`` gives the figure the series' reference up to the first sample past
    ``T_f``: on ``[0, T_f]`` it samples the same plan as the whole reference."""
    S = _series(2000)
    whole = SampledReference(np.round(S['t'] * 1e9).astype(np.int64), S['g_star'], S['V_star'], S['V_star_dot'])
    np.savez(tmp_path / 'series.npz', **S)
    seen = {}

    def fake_save(result, out, limits=None, files=None):
        seen['plan'] = result.trajectory
        return []
    from auv_bringup import mission_outputs
    monkeypatch.setattr(figures, 'save_figures', fake_save)
    mission_outputs.save_run_figures(SimpleNamespace(control_dt=0.05), NpzColumns(tmp_path / 'series.npz'),
                                     {'T_f': 40.0}, None, Path(tmp_path))
    plan_t = np.linspace(0.0, 40.0, 200)
    for a, b in zip(seen['plan'].sample_many(plan_t), whole.sample_many(plan_t)):
        assert np.array_equal(a, b)
    assert len(seen['plan'].t_ns) == 802
