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
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from auv_msgs_py import se3

__all__ = ['save_figures', 'FIGURE_NAMES']

FIGURE_NAMES = ('manoeuvre_3d.png', 'disturbances.png', 'velocity_error.png', 'position_error.png', 'actuators.png')
_AXES = ('X', 'Y', 'Z', 'K', 'M', 'N')
_NU = ('u [m/s]', 'v [m/s]', 'w [m/s]', 'p [rad/s]', 'q [rad/s]', 'r [rad/s]')
_UNITS = ('N', 'N', 'N', 'N m', 'N m', 'N m')


def _plt():
    import matplotlib
    matplotlib.use('Agg', force=True)
    import matplotlib.pyplot as plt
    return plt


def _mark_tf(ax, T_f):
    ax.axvline(T_f, color='0.5', lw=0.8, ls='--')


def save_figures(result, out_dir: str | Path, limits=None, files=None) -> list[Path]:
    """Write the five PNGs of a :class:`~auv_bringup.batch.MissionResult` into ``out_dir`` (or stage them in
    ``files``, an ``auv_msgs_py.atomic.FileSet`` of that folder: renamed at its commit); return the final paths."""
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
    S, m = result.series, result.metrics
    t = S['t']
    T_f = m['T_f']
    title = f'{result.scenario.name} ({result.variant}, seed {result.scenario.seed})'
    paths = []

    # 1. Planned manoeuvre in 3-D (paper Fig. 1).
    fig = plt.figure(figsize=(7.5, 6))
    ax = fig.add_subplot(projection='3d')
    plan_t = np.linspace(0.0, T_f, 200)
    gp = result.trajectory.sample_many(plan_t)[0]
    P, A = gp[:, :3, 3], S['g'][:, :3, 3]
    ax.plot(P[:, 0], P[:, 1], P[:, 2], 'C0', lw=2, label='plan g*(t)')
    ax.plot(A[:, 0], A[:, 1], A[:, 2], 'C3', lw=1, label='vehicle (closed loop)')
    idx = np.linspace(0, len(gp) - 1, 12).astype(int)
    span = max(np.ptp(np.vstack([P, A]), axis=0).max(), 1.0)
    ax.quiver(P[idx, 0], P[idx, 1], P[idx, 2], gp[idx, 0, 0], gp[idx, 1, 0], gp[idx, 2, 0],
              length=0.06 * span, color='C0', lw=1)
    ax.scatter(*result.scenario.g0[:3, 3], color='k', s=20, label='start')
    ax.scatter(*result.scenario.gd[:3, 3], color='C2', s=30, marker='*', label='goal')
    lo = np.vstack([P, A]).min(axis=0)
    hi = np.vstack([P, A]).max(axis=0)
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
    for i, ax in enumerate(axs.T.ravel()):
        ax.plot(t, S['d'][:, i], color='0.75', lw=0.4, label='applied d (mean over each control step)')
        ax.plot(t, S['d_smooth'][:, i], 'C0', lw=1.2, label='smooth part of d')
        ax.plot(t, S['d_hat'][:, i], 'C3', lw=1.0, label='estimate d_hat')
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

    # 3. Velocity error (paper Fig. 3).
    fig, axs = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    err = S['nu'] - S['V_star']
    for i, ax in enumerate(axs.T.ravel()):
        ax.plot(t, err[:, i], 'C0', lw=0.8)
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

    # 4. Position and attitude error.
    fig, axs = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    g, gs = S['g'], S['g_star']
    dr = g[:, :3, 3] - gs[:, :3, 3]
    for j, lab in enumerate(('x', 'y', 'z')):
        axs[0].plot(t, dr[:, j], lw=0.9, label=f'{lab} - {lab}*')
    axs[0].plot(t, np.linalg.norm(dr, axis=1), 'k', lw=1.2, label='|r - r*|')
    axs[0].set_ylabel('position error [m]')
    axs[0].legend(fontsize=8, ncol=4)
    att = se3.so3_log(np.swapaxes(gs[:, :3, :3], -1, -2) @ g[:, :3, :3])
    for j, lab in enumerate(('roll', 'pitch', 'yaw')):
        axs[1].plot(t, np.degrees(att[:, j]), lw=0.9, label=f'{lab} (rotation vector of R*^T R)')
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

    # 5. Actuator use.
    fig, axs = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    lim = None if limits is None else np.asarray(limits.tau_max, dtype=float)
    act = None if limits is None else np.asarray(limits.actuated, dtype=bool)
    for i, ax in enumerate(axs.T.ravel()):
        ax.plot(t, S['tau_demand'][:, i], color='0.6', lw=0.5, label='demand (22)')
        ax.plot(t, S['tau'][:, i], 'C0', lw=0.9, label='applied')
        if lim is not None and act[i]:
            ax.axhline(lim[i], color='C3', lw=0.8, ls=':')
            ax.axhline(-lim[i], color='C3', lw=0.8, ls=':')
        sat = S['saturated'][:, i]
        if np.any(sat):
            ax.fill_between(t, 0, 1, where=sat, color='C3', alpha=0.12, transform=ax.get_xaxis_transform(), lw=0)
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
