"""Figures of a closed-loop run as PNG (matplotlib, Agg backend): the paper's Figs. 1-3 and more.

* ``manoeuvre_3d.png`` -- the planned manoeuvre in 3-D with the driven path (paper Fig. 1);
  NED axes drawn with depth increasing downwards, body x axes as arrows along the plan.
* ``disturbances.png`` -- applied vs estimated disturbance per axis (paper Fig. 2), with the
  smooth part (sinusoid + constant) that the observer can follow.
* ``velocity_error.png`` -- ``nu - V*`` per axis (paper Fig. 3).
* ``position_error.png`` -- position and attitude error against the reference, ``T_f`` marked.
* ``actuators.png`` -- commanded vs applied force on each axis with its limit, saturated spans shaded.

:func:`save_figures` writes them into a folder and returns the paths; each file is written under a
temporary name and renamed when complete (``auv_msgs_py.atomic``), or, given a ``FileSet``, staged in
it so the caller renames them together with the rest of its output.

Memory does not grow with the run: the series is read :data:`PIECE` rows at a time (a mapping of arrays,
the batch runner's, or ``auv_msgs_py.history.NpzColumns`` of ``series.npz``, read from the file), and a
curve of more than :data:`MAX_POINTS` samples is drawn as its min/max envelope: the samples are cut into
bins of ``w`` consecutive ones (``2 ceil(n / w) <= MAX_POINTS``) and each bin is drawn by its smallest and
its largest sample, in time order, so no extremum is dropped and at a few bins per pixel column the line
covers the same pixels; the 3-D path keeps each bin's extreme samples of x, y and z; a saturated span is
shaded over the bins it touches.  A run of at most ``MAX_POINTS`` control samples (200 s at 20 Hz) is drawn
sample by sample, as before (``tests/test_figures.py``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from auv_msgs_py import se3

__all__ = ['save_figures', 'FIGURE_NAMES', 'MAX_POINTS', 'envelope']

FIGURE_NAMES = ('manoeuvre_3d.png', 'disturbances.png', 'velocity_error.png', 'position_error.png', 'actuators.png')
_AXES = ('X', 'Y', 'Z', 'K', 'M', 'N')
_NU = ('u [m/s]', 'v [m/s]', 'w [m/s]', 'p [rad/s]', 'q [rad/s]', 'r [rad/s]')
_UNITS = ('N', 'N', 'N', 'N m', 'N m', 'N m')
MAX_POINTS = 4000       # points per drawn curve at most: 2 per bin, 2-4 bins per pixel column of an axis at 110 dpi
PIECE = 8192            # rows of the series read at a time (rounded up to whole bins)


def _plt():
    import matplotlib
    matplotlib.use('Agg', force=True)
    import matplotlib.pyplot as plt
    return plt


def _mark_tf(ax, T_f):
    ax.axvline(T_f, color='0.5', lw=0.8, ls='--')


class _Reducer:
    """Curves ``(n, c)`` fed a piece of rows at a time, kept whole (``w == 1``) or as their min/max envelope over
    bins of ``w`` samples (each bin's smallest and largest sample of each curve, in time order)."""

    def __init__(self, w: int):
        self.w = w
        self.t: list[np.ndarray] = []
        self.y: list[np.ndarray] = []

    def add(self, t: np.ndarray, y: np.ndarray) -> None:
        """``t`` (m,), ``y`` (m, c) of consecutive samples starting on a bin boundary."""
        y = np.asarray(y, dtype=float).reshape(len(t), -1)
        if self.w == 1:
            self.t.append(np.repeat(np.asarray(t, dtype=float)[:, None], y.shape[1], axis=1))
            self.y.append(y)
            return
        tb, yb = _bin_rows(np.asarray(t, dtype=float), y, self.w)
        self.t.append(tb)
        self.y.append(yb)

    def curves(self) -> tuple[np.ndarray, np.ndarray]:
        """``(t, y)``, each (points, c): column ``j`` is curve ``j``'s points."""
        if not self.t:
            return np.zeros((0, 0)), np.zeros((0, 0))
        return np.concatenate(self.t), np.concatenate(self.y)


def _bin_rows(t: np.ndarray, y: np.ndarray, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Each bin of ``w`` rows (the last one may be short) by its rows of least and largest ``y``, per column, in
    time order: ``t``, ``y`` (2 bins, c)."""
    m, c = y.shape
    nb = -(-m // w)
    pad = nb * w - m
    if pad:                                  # the short last bin: repeat its last row (changes neither extremum)
        y = np.concatenate([y, np.repeat(y[-1:], pad, axis=0)])
        t = np.concatenate([t, np.repeat(t[-1:], pad)])
    Y = y.reshape(nb, w, c)
    lo, hi = np.argmin(Y, axis=1), np.argmax(Y, axis=1)          # (nb, c)
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    base = (np.arange(nb) * w)[:, None]
    idx = np.stack([base + first, base + second], axis=1).reshape(2 * nb, c)
    return t[idx], np.take_along_axis(y, idx, axis=0)


def envelope(t, y, max_points: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """The points :func:`save_figures` draws for the curve ``y`` (n,) over ``t`` (n,): all of them for ``n <=
    max_points``, else each bin's smallest and largest sample in time order (bins of ``ceil(2 n /
    max_points)`` samples)."""
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    red = _Reducer(_bin_width(len(t), max_points))
    red.add(t, y[:, None])
    tt, yy = red.curves()
    return tt[:, 0], yy[:, 0]


def _bin_width(n: int, max_points: int = MAX_POINTS) -> int:
    return 1 if n <= max_points else -(-2 * n // max_points)


class _Series:
    """The run's series a piece of rows at a time: a mapping of arrays (the batch runner's ``result.series``) or
    anything with ``rows(key, start, stop)`` and ``shape(key)`` (``auv_msgs_py.history.NpzColumns`` of
    ``series.npz``: read from the file, never whole)."""

    def __init__(self, series):
        self._s = series
        self._file = callable(getattr(series, 'rows', None))
        self.n = int(series.shape('t')[0]) if self._file else len(series['t'])

    def rows(self, key: str, start: int, stop: int) -> np.ndarray:
        if self._file:
            return self._s.rows(key, start, stop)
        return np.asarray(self._s[key][start:stop])

    def pieces(self, w: int):
        step = w * max(1, -(-PIECE // w))
        for a in range(0, self.n, step):
            yield a, min(self.n, a + step)


def _reduce(S: _Series, w: int):
    """One pass over the series: every curve the figures draw, reduced (:class:`_Reducer`), the 3-D path's kept
    rows and the bins with a saturated axis."""
    curves = {k: _Reducer(w) for k in ('d', 'd_smooth', 'd_hat', 'nu_err', 'dr', 'att', 'tau_demand', 'tau')}
    path: list[np.ndarray] = []
    sat_t: list[np.ndarray] = []
    sat: list[np.ndarray] = []
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for a, b in S.pieces(w):
        t = S.rows('t', a, b)
        for key in ('d', 'd_smooth', 'd_hat', 'tau_demand', 'tau'):
            curves[key].add(t, S.rows(key, a, b))
        curves['nu_err'].add(t, S.rows('nu', a, b) - S.rows('V_star', a, b))
        g, gs = S.rows('g', a, b), S.rows('g_star', a, b)
        dr = g[:, :3, 3] - gs[:, :3, 3]
        curves['dr'].add(t, np.column_stack([dr, np.linalg.norm(dr, axis=1)]))
        curves['att'].add(t, np.degrees(se3.so3_log(np.swapaxes(gs[:, :3, :3], -1, -2) @ g[:, :3, :3])))
        A = g[:, :3, 3]
        lo, hi = np.minimum(lo, A.min(axis=0)), np.maximum(hi, A.max(axis=0))
        s_ = S.rows('saturated', a, b).astype(bool)
        if w == 1:
            path.append(A)
            sat_t.append(t)
            sat.append(s_)
        else:
            keep = np.zeros(len(t), dtype=bool)
            nb = -(-len(t) // w)
            for j in range(nb):
                blk = A[j * w:(j + 1) * w]
                keep[j * w + np.concatenate([np.argmin(blk, axis=0), np.argmax(blk, axis=0)])] = True
            path.append(A[keep])
            # a bin is shaded from its first to its last sample when any of its samples is saturated
            starts = np.arange(nb) * w
            ends = np.minimum(starts + w, len(t)) - 1
            any_sat = np.logical_or.reduceat(s_, starts, axis=0)
            sat_t.append(np.column_stack([t[starts], t[ends]]).ravel())
            sat.append(np.repeat(any_sat, 2, axis=0))
    return (curves, np.concatenate(path), (lo, hi), np.concatenate(sat_t), np.concatenate(sat))


def save_figures(result, out_dir: str | Path, limits=None, files=None) -> list[Path]:
    """Write the five PNGs of a :class:`~auv_bringup.batch.MissionResult` into ``out_dir`` (or stage them in
    ``files``, an ``auv_msgs_py.atomic.FileSet`` of that folder: renamed at its commit); return the final paths.
    ``result.series``: a mapping of arrays or an ``NpzColumns`` of ``series.npz`` (read a piece at a time)."""
    from auv_msgs_py.atomic import atomic_path
    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    def save(fig, name):
        final = out / name
        if files is not None:
            fig.savefig(files.path(name), dpi=110)
        else:
            with atomic_path(final) as tmp:
                fig.savefig(tmp, dpi=110)
        paths.append(final)
    m = result.metrics
    S = _Series(result.series)
    w = _bin_width(S.n)
    curves, A, (A_lo, A_hi), sat_t, sat_mask = _reduce(S, w)
    T_f = m['T_f']
    title = f'{result.scenario.name} ({result.variant}, seed {result.scenario.seed})'
    paths = []

    # 1. Planned manoeuvre in 3-D (paper Fig. 1).
    fig = plt.figure(figsize=(7.5, 6))
    ax = fig.add_subplot(projection='3d')
    plan_t = np.linspace(0.0, T_f, 200)
    gp = result.trajectory.sample_many(plan_t)[0]
    P = gp[:, :3, 3]
    ax.plot(P[:, 0], P[:, 1], P[:, 2], 'C0', lw=2, label='plan g*(t)')
    ax.plot(A[:, 0], A[:, 1], A[:, 2], 'C3', lw=1, label='vehicle (closed loop)')
    idx = np.linspace(0, len(gp) - 1, 12).astype(int)
    lo = np.minimum(P.min(axis=0), A_lo)
    hi = np.maximum(P.max(axis=0), A_hi)
    span = max((hi - lo).max(), 1.0)
    ax.quiver(P[idx, 0], P[idx, 1], P[idx, 2], gp[idx, 0, 0], gp[idx, 1, 0], gp[idx, 2, 0],
              length=0.06 * span, color='C0', lw=1)
    ax.scatter(*result.scenario.g0[:3, 3], color='k', s=20, label='start')
    ax.scatter(*result.scenario.gd[:3, 3], color='C2', s=30, marker='*', label='goal')
    c = 0.5 * (lo + hi)
    half = 0.5 * span * 1.05
    ax.set_xlim(c[0] - half, c[0] + half)
    ax.set_ylim(c[1] - half, c[1] + half)
    ax.set_zlim(c[2] + half, c[2] - half)          # NED: depth down
    ax.set_xlabel('x north [m]')
    ax.set_ylabel('y east [m]')
    ax.set_zlabel('z down [m]')
    ax.set_title(f'Planned manoeuvre, T_f = {T_f:.1f} s\n{title}')
    ax.legend(loc='upper left', fontsize=8)
    save(fig, FIGURE_NAMES[0])
    plt.close(fig)

    # 2. Applied vs estimated disturbances (paper Fig. 2).
    fig, axs = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    (td, d), (ts, ds), (th, dh) = (curves[k].curves() for k in ('d', 'd_smooth', 'd_hat'))
    for i, ax in enumerate(axs.T.ravel()):
        ax.plot(td[:, i], d[:, i], color='0.75', lw=0.4, label='applied d (mean over each control step)')
        ax.plot(ts[:, i], ds[:, i], 'C0', lw=1.2, label='smooth part of d')
        ax.plot(th[:, i], dh[:, i], 'C3', lw=1.0, label='estimate d_hat')
        ax.set_ylabel(f'{_AXES[i]} [{_UNITS[i]}]')
        _mark_tf(ax, T_f)
    axs[0, 0].legend(fontsize=8, loc='upper right')
    for ax in axs[-1]:
        ax.set_xlabel('t [s]')
    ratio = m.get('observer_rms_error_smooth_ratio')
    fig.suptitle(f'Disturbances, applied vs estimated (observer smooth-part error ratio '
                 f'{ratio if ratio is None else round(ratio, 3)})\n{title}')
    fig.tight_layout()
    save(fig, FIGURE_NAMES[1])
    plt.close(fig)
    del td, d, ts, ds, th, dh

    # 3. Velocity error (paper Fig. 3).
    fig, axs = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    te, err = curves['nu_err'].curves()
    for i, ax in enumerate(axs.T.ravel()):
        ax.plot(te[:, i], err[:, i], 'C0', lw=0.8)
        ax.axhline(0.0, color='k', lw=0.5)
        ax.set_ylabel(_NU[i])
        _mark_tf(ax, T_f)
    for ax in axs[-1]:
        ax.set_xlabel('t [s]')
    fig.suptitle(f'Velocity error nu - V* (RMS |.| = {m["rms_velocity_error"]:.3f}, max {m["max_velocity_error"]:.3f})'
                 f'\n{title}')
    fig.tight_layout()
    save(fig, FIGURE_NAMES[2])
    plt.close(fig)
    del te, err

    # 4. Position and attitude error.
    fig, axs = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    tr, dr = curves['dr'].curves()
    for j, lab in enumerate(('x', 'y', 'z')):
        axs[0].plot(tr[:, j], dr[:, j], lw=0.9, label=f'{lab} - {lab}*')
    axs[0].plot(tr[:, 3], dr[:, 3], 'k', lw=1.2, label='|r - r*|')
    axs[0].set_ylabel('position error [m]')
    axs[0].legend(fontsize=8, ncol=4)
    ta, att = curves['att'].curves()
    for j, lab in enumerate(('roll', 'pitch', 'yaw')):
        axs[1].plot(ta[:, j], att[:, j], lw=0.9, label=f'{lab} (rotation vector of R*^T R)')
    axs[1].set_ylabel('attitude error [deg]')
    axs[1].set_xlabel('t [s]')
    axs[1].legend(fontsize=8)
    for ax in axs:
        _mark_tf(ax, T_f)
        ax.axhline(0.0, color='k', lw=0.5)
    mp = m['max_position_error_m']
    fig.suptitle(f'Tracking error (max {mp if mp is None else round(mp, 3)} m in [5 s, T_f], final '
                 f'{m["final_position_error_m"]:.3f} m vs goal; dashed: T_f)\n{title}')
    fig.tight_layout()
    save(fig, FIGURE_NAMES[3])
    plt.close(fig)
    del tr, dr, ta, att

    # 5. Actuator use.
    fig, axs = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    lim = None if limits is None else np.asarray(limits.tau_max, dtype=float)
    act = None if limits is None else np.asarray(limits.actuated, dtype=bool)
    (tdm, dem), (tt, tau) = curves['tau_demand'].curves(), curves['tau'].curves()
    for i, ax in enumerate(axs.T.ravel()):
        ax.plot(tdm[:, i], dem[:, i], color='0.6', lw=0.5, label='demand (22)')
        ax.plot(tt[:, i], tau[:, i], 'C0', lw=0.9, label='applied')
        if lim is not None and act[i]:
            ax.axhline(lim[i], color='C3', lw=0.8, ls=':')
            ax.axhline(-lim[i], color='C3', lw=0.8, ls=':')
        sat = sat_mask[:, i]
        if np.any(sat):
            ax.fill_between(sat_t, 0, 1, where=sat, color='C3', alpha=0.12, transform=ax.get_xaxis_transform(),
                            lw=0)
        name = _AXES[i] if act is None or act[i] else f'{_AXES[i]} (unactuated)'
        ax.set_ylabel(f'{name} [{_UNITS[i]}]')
        _mark_tf(ax, T_f)
        if lim is not None and act[i]:
            ax.set_ylim(-1.6 * lim[i], 1.6 * lim[i])
    axs[0, 0].legend(fontsize=8, loc='upper right')
    for ax in axs[-1]:
        ax.set_xlabel('t [s]')
    sat_s = ', '.join(f'{a} {s:.1f}' for a, s in zip(_AXES, m['saturation_time_s']))
    fig.suptitle(f'Actuator use (limits dotted, saturated spans shaded; saturated s: {sat_s})\n{title}')
    fig.tight_layout()
    save(fig, FIGURE_NAMES[4])
    plt.close(fig)
    return paths
