"""Actuation as generalised forces with per-axis limits (paper section 3), saturation reported.

Two modes (``docs/MATH.md``):

* ``'underactuated'`` - the paper's vehicle: only surge thrust ``X``, pitch moment ``M`` and yaw
  moment ``N`` act; ``Y, Z, K`` are applied as 0.
* ``'full'`` - all six axes act (a hypothetical fully actuated vehicle, for comparison).

Limits come from the vehicle file (``config/remus100.yaml``): ``X_max = 7 N`` (the paper's
maximum thrust); ``M_max = N_max = |Muu_ds| u_ref^2 fin_max = 6.15 * 1.5^2 * 20 deg = 4.83 N m``,
the stern-plane/rudder moment at the cruising speed and the fin saturation angle (the paper states
no moment limit); in full mode ``Y_max = Z_max = 14 N`` and ``K_max = 11.7 N m`` (twice the largest
hydrostatic load of the axis; choices stated in the
YAML).  A command beyond a limit is clipped and flagged per axis; :class:`SaturationMonitor`
accumulates which axis saturated and for how long, so that it is never silent.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from auv_msgs_py.inputs import excerpt

from .remus100 import Remus100Params

__all__ = ['AXES', 'MODES', 'ActuatorLimits', 'SaturationMonitor']

AXES = ('X', 'Y', 'Z', 'K', 'M', 'N')
MODES = ('underactuated', 'full')
_INF = float('inf')
_ACTUATED = {'underactuated': (True, False, False, False, True, True), 'full': (True,) * 6}


@dataclass(frozen=True)
class ActuatorLimits:
    """Per-axis generalised-force limits.

    ``tau_max`` (6,): bound on ``|tau_i|`` in N and N m (0 on unactuated axes);
    ``actuated`` (6,) bool; ``mode``: ``'underactuated'``, ``'full'`` or ``'custom'``.
    """

    tau_max: np.ndarray
    actuated: np.ndarray
    mode: str = 'custom'
    _single: tuple = field(default=(), repr=False, compare=False)

    def __post_init__(self):
        tau_max = np.asarray(self.tau_max, dtype=float).copy()
        actuated = np.asarray(self.actuated, dtype=bool).copy()
        if tau_max.shape != (6,) or actuated.shape != (6,):
            raise ValueError(f'tau_max and actuated must have shape (6,), got {tau_max.shape} and {actuated.shape}')
        for i, name in enumerate(AXES):
            if not np.isfinite(tau_max[i]) or tau_max[i] < 0.0:
                raise ValueError(f'tau_max[{name}] must be a finite number >= 0, got {excerpt(tau_max[i])}')
        tau_max = np.where(actuated, tau_max, 0.0)
        tau_max.setflags(write=False)
        actuated.setflags(write=False)
        object.__setattr__(self, 'tau_max', tau_max)
        object.__setattr__(self, 'actuated', actuated)
        object.__setattr__(self, '_single', (tuple(float(x) for x in tau_max), tuple(bool(a) for a in actuated)))

    @classmethod
    def for_mode(cls, mode: str = 'underactuated', params: Remus100Params | None = None) -> ActuatorLimits:
        """Limits of ``mode`` (``'underactuated'`` or ``'full'``) from the vehicle parameters."""
        if mode not in _ACTUATED:
            raise ValueError(f'actuation mode must be one of {MODES}, got {excerpt(mode)}')
        if params is None:
            params = Remus100Params.from_yaml()
        p = params
        tau_max = np.array([p.X_max, p.Y_max, p.Z_max, p.K_max, p.M_max, p.N_max])
        return cls(tau_max=tau_max, actuated=np.array(_ACTUATED[mode]), mode=mode)

    def saturate(self, tau) -> tuple[np.ndarray, np.ndarray]:
        """Clip a command to the limits: ``(..., 6) -> (tau_applied (..., 6), saturated (..., 6) bool)``.

        ``saturated[i]`` is True where an actuated axis was clipped; unactuated axes are applied
        as 0 (see :meth:`unactuated` for the commands that are dropped there).
        """
        tau = np.asarray(tau, dtype=float)
        if tau.shape[-1:] != (6,):
            raise ValueError(f'tau must have shape (..., 6), got {tau.shape}')
        bad = ~np.isfinite(tau)
        if np.any(bad):
            axis = AXES[int(np.argwhere(bad)[0][-1])]
            raise ValueError(f'tau[{axis}] is not finite: {excerpt(tau)}')
        applied = np.clip(tau, -self.tau_max, self.tau_max)
        saturated = self.actuated & (np.abs(tau) > self.tau_max)
        return applied, saturated

    def unactuated(self, tau) -> np.ndarray:
        """Mask of nonzero commands on unactuated axes (applied as 0); (..., 6) -> (..., 6) bool."""
        return ~self.actuated & (np.asarray(tau, dtype=float) != 0.0)

    def saturate_single(self, tau) -> tuple[list, tuple, tuple]:
        """Python-float version of :meth:`saturate` for one command (the plant's inner loop).

        Returns ``(applied (6 floats), saturated (6 bools), dropped (6 bools))``; raises on NaN.
        """
        lim, act = self._single
        applied, sat, dropped = [0.0] * 6, [False] * 6, [False] * 6
        for i in range(6):
            x = float(tau[i])
            if not -_INF < x < _INF:
                raise ValueError(f'tau[{AXES[i]}] is not finite: {excerpt(x)}')
            if act[i]:
                c = lim[i]
                if x > c:
                    applied[i], sat[i] = c, True
                elif x < -c:
                    applied[i], sat[i] = -c, True
                else:
                    applied[i] = x
            elif x != 0.0:
                dropped[i] = True
        return applied, tuple(sat), tuple(dropped)


class SaturationMonitor:
    """Which axis saturated, for how long: cumulative times over a run.

    ``time`` (6,): seconds with the axis clipped; ``count`` (6,): steps clipped; ``dropped_time``
    (6,): seconds with a nonzero command on an unactuated axis (applied as 0); ``peak_excess``
    (6,): the largest ``|tau_cmd| - tau_max`` seen.
    """

    def __init__(self, limits: ActuatorLimits):
        self.limits = limits
        self.time = np.zeros(6)
        self.count = np.zeros(6, dtype=int)
        self.dropped_time = np.zeros(6)
        self.peak_excess = np.zeros(6)
        self.total_time = 0.0

    def record(self, tau_cmd, saturated, dropped, dt: float) -> None:
        self.total_time += dt
        if not (any(saturated) or any(dropped)):
            return
        for i in range(6):
            if saturated[i]:
                self.time[i] += dt
                self.count[i] += 1
                ex = abs(float(tau_cmd[i])) - self.limits._single[0][i]
                if ex > self.peak_excess[i]:
                    self.peak_excess[i] = ex
            if dropped[i]:
                self.dropped_time[i] += dt

    def as_dict(self) -> dict:
        return {'total_time_s': self.total_time,
                'saturated_time_s': dict(zip(AXES, self.time.tolist())),
                'saturated_steps': dict(zip(AXES, self.count.tolist())),
                'peak_excess': dict(zip(AXES, self.peak_excess.tolist())),
                'unactuated_command_time_s': dict(zip(AXES, self.dropped_time.tolist()))}

    def report(self) -> str:
        """One line, e.g. ``saturation over 100.00 s: X 12.34 s (peak +3.2), N 0.50 s (peak +0.8)``."""
        parts = [f'{a} {t:.2f} s (peak +{e:.3g})' for a, t, e in zip(AXES, self.time, self.peak_excess) if t > 0]
        dropped = [f'{a} {t:.2f} s' for a, t in zip(AXES, self.dropped_time) if t > 0]
        line = f'saturation over {self.total_time:.2f} s: ' + (', '.join(parts) if parts else 'none')
        if dropped:
            line += '; commands on unactuated axes dropped: ' + ', '.join(dropped)
        return line
