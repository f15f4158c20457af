"""Many vehicles at once: the REMUS 100 model, disturbances and plant along a run axis.

For campaigns on one machine (``auv_bringup.fleet``): ``N`` independent runs stepped together, each
entry of an ``(N,)`` array one vehicle.  The RKMK4 step is the compiled per-run kernel of
:mod:`auv_sim.run_kernels` (:func:`~auv_sim.run_kernels.advance_runs`), the one the scalar
:class:`~auv_sim.plant.Plant` runs as a fleet of one; without numba, numpy operations on (N,) arrays
(:meth:`PlantStack._advance_numpy`: :func:`auv_sim.rkmk.rkmk4_increment` on arrays).  :class:`ModelStack`
holds the runs' coefficients (``Remus100``'s own ``_N0_prestero`` and fused ``nu'`` on arrays without
numba); :class:`DisturbanceStack` is ``Disturbances.force_tuple`` per entry (the same counter-based random
blocks).  Each run's result is the scalar plant's, bit for bit (``tests/test_fleet.py``).  The pose update
``g exp(theta)`` is the single path's ``@`` (BLAS): in the compiled loop where
``se3_kernels.matmul_matches_numpy()`` (checked on this machine), else numpy's stacked matmul.

Supported: REMUS-type vehicles in Prestero's form with a decoupled ``M`` (the shipped vehicle files),
disturbance forces (sinusoid, constant, random) with one random hold time for the batch; not the
ocean current (:func:`unsupported_disturbances` says why a config cannot go in).
"""

from __future__ import annotations

import math

import numpy as np

from auv_msgs_py import se3_kernels, se3_many
from auv_msgs_py.inputs import excerpt

from .disturbances import _BLOCK, _STREAM_RANDOM, Disturbances, _block_uniform
from .remus100 import Remus100
from .rkmk import rkmk4_increment
from .run_kernels import N0_runs, advance_runs, forces_runs, saturate_runs

__all__ = ['ModelStack', 'DisturbanceStack', 'PlantStack', 'unsupported_model', 'unsupported_disturbances']


def _column(values, n: int | None = None):
    """One coefficient over the runs as an (N,) array (``n`` entries of the one value when one is given):
    numpy multiplies two arrays faster than an array by a Python float."""
    if n is not None and len(values) == 1:
        return np.full(n, float(values[0]))
    return np.array(values, dtype=float)


def unsupported_model(model) -> str | None:
    """Why ``model`` cannot be stacked (None when it can)."""
    if type(model) is not Remus100 or model._nu_dot_fast is None:
        return 'the vehicle is not in Prestero form with a decoupled M (x_G = y_G = 0, origin at the CB)'
    return None


class ModelStack:
    """``N`` vehicle models (the same vehicle with per-run parameters, e.g. a model mismatch each).

    ``N0(u, v, w, p, q, r, k1, k2, k3)`` is ``Remus100._N0_prestero`` on (N,) arrays (``N_single`` of each
    run); ``nu_dot(u .. r, k1 .. k3, f0 .. f5)`` the plant's fused ``nu' = M^-1 (f + N0)``; ``M`` (N, 6, 6);
    ``params``: the runs' :class:`~auv_sim.remus100.Remus100Params`.  ``n``: with one model, the number of
    runs it is broadcast to (the plant: one vehicle).
    """

    def __init__(self, models: list, n: int | None = None):
        for m in models:
            why = unsupported_model(m)
            if why:
                raise ValueError(why)
        if n is not None and len(models) != 1:
            raise ValueError('n broadcasts one model')
        self.n = len(models) if n is None else n
        self.models = list(models)
        self.params = [m.params for m in models]
        self._prestero = tuple(_column([m._prestero[i] for m in models], n) for i in range(len(models[0]._prestero)))
        self._Mi = tuple(_column([m._Mi[i] for m in models], n) for i in range(36))
        self.M = np.stack([np.asarray(m.M) for m in models] * (1 if n is None else n))
        self.nu_dot = Remus100._make_nu_dot_fast(self)
        # run-major for the compiled kernels (a run's coefficients in one cache line run, not 35 rows N apart)
        self.P = np.ascontiguousarray(np.stack(self._prestero, axis=1))        # (N, 35)
        self.Mi = np.ascontiguousarray(np.stack(self._Mi, axis=1))             # (N, 36), M^-1 row-major

    def N0(self, u, v, w, p, q, r, k1, k2, k3):
        """``Remus100._N0_prestero`` of every run: nine (N,) arrays -> six (N,) arrays (compiled with numba)."""
        if not se3_kernels.AVAILABLE:
            return Remus100._N0_prestero(self, u, v, w, p, q, r, k1, k2, k3)
        x = np.empty((self.n, 9))
        for i, a in enumerate((u, v, w, p, q, r, k1, k2, k3)):
            x[:, i] = a
        out = np.empty((6, self.n))
        N0_runs(self.P, x, out)
        return tuple(out)


def unsupported_disturbances(dist: Disturbances) -> str | None:
    """Why a run's disturbances cannot be stacked (None when they can)."""
    if dist.has_current:
        return 'ocean currents are not in the vectorised plant'
    return None


class DisturbanceStack:
    """The disturbance forces of ``N`` runs (``Disturbances`` objects, one per run, same plant step).

    ``force_and_smooth(t)``: six (N,) arrays each, every run's ``force_tuple(t)`` and ``smooth_tuple(t)``;
    ``forces_into`` the same as (N, 6) arrays (the compiled path).
    """

    def __init__(self, dists: list[Disturbances]):
        for d in dists:
            why = unsupported_disturbances(d)
            if why:
                raise ValueError(why)
        holds = {d.random_hold_time for d in dists if d._random_on}
        if len(holds) > 1:
            raise ValueError(f'random hold times differ across the runs ({sorted(holds)})')
        self.n = len(dists)
        self.hold = holds.pop() if holds else None
        self.const = [_column([d._const[i] for d in dists]) for i in range(6)]
        self.omega = _column([d._omega for d in dists])
        self._zero = np.zeros(self.n)
        amp = np.zeros((6, self.n))
        phase = np.zeros((6, self.n))
        for j, d in enumerate(dists):
            for i, a, ph in d._sin:
                amp[i, j], phase[i, j] = a, ph
        # the axes any run has a sinusoid on: const + a sin(omega t + ph), a = 0 elsewhere (const + 0 exactly)
        self._sin_axes = [(i, _column(amp[i].tolist()), _column(phase[i].tolist())) for i in range(6) if amp[i].any()]
        self.random_on = np.array([d._random_on for d in dists])
        self._all_random = bool(self.random_on.all())
        self._seeds = [d.seed for d in dists]
        self._amp = np.stack([d._amp for d in dists])          # (N, 6)
        self._block_index = -1
        self._block = None
        # run-major copies for the compiled forces (:func:`forces_runs`)
        self._const_rm = np.ascontiguousarray(np.stack(self.const, axis=1))
        self._sin_rm = np.ascontiguousarray(amp.T), np.ascontiguousarray(phase.T)
        self._sin_on = np.array([bool(amp[i].any()) for i in range(6)])
        self._no_row = np.zeros((self.n, 6))

    def forces_into(self, t: float, applied, d_out, s_out, f_out) -> None:
        """``force_and_smooth(t)`` as (N, 6) arrays in ``d_out``, ``s_out``, and ``f_out = applied + d``
        (compiled: the same operations per entry)."""
        if self.hold is None:
            row, use_random = self._no_row, False
        else:
            if not t >= 0.0:
                raise ValueError(f'disturbance time t must be >= 0, got {excerpt(t)}')
            b, j = divmod(int(math.floor(t / self.hold + 1e-9)), _BLOCK)
            row, use_random = self._random_block(b)[:, j, :], True
        forces_runs(t, applied, self._const_rm, self._sin_rm[0], self._sin_rm[1], self._sin_on, self.omega, row,
                self.random_on, use_random, d_out, s_out, f_out)

    def smooth(self, t: float) -> list:
        """The sinusoid + constant part (``smooth_tuple``) of every run at ``t``."""
        out = list(self.const)
        for i, a, ph in self._sin_axes:
            out[i] = out[i] + a * np.sin(self.omega * t + ph)
        return out

    def _random_block(self, b: int) -> np.ndarray:
        if b != self._block_index:
            blk = np.zeros((self.n, _BLOCK, 6))
            for j, seed in enumerate(self._seeds):
                if self.random_on[j]:
                    blk[j] = _block_uniform(seed, _STREAM_RANDOM, b, 6) * self._amp[j]
            self._block_index, self._block = b, blk
        return self._block

    def force_and_smooth(self, t: float) -> tuple[list, list]:
        """``(force(t), smooth(t))``, the smooth part computed once."""
        s = self.smooth(t)
        if self.hold is None:
            return s, s
        if not t >= 0.0:
            raise ValueError(f'disturbance time t must be >= 0, got {excerpt(t)}')
        b, j = divmod(int(math.floor(t / self.hold + 1e-9)), _BLOCK)
        row = self._random_block(b)[:, j, :]
        if self._all_random:
            return [s[i] + row[:, i] for i in range(6)], s
        return [np.where(self.random_on, s[i] + row[:, i], s[i]) for i in range(6)], s


class PlantStack:
    """``N`` REMUS 100 plants stepped together at ``dt`` (``Plant`` without the current, per run).

    ``model``: a :class:`ModelStack` (usually one model broadcast over the runs); ``tau_max`` (N, 6) and
    ``actuated`` (N, 6) bool the runs' limits; ``disturbances``: a :class:`DisturbanceStack` or None;
    ``g0`` (N, 4, 4).  State: ``g`` (N, 4, 4), ``nu`` six (N,) arrays, ``steps``; ``t = t0 + steps dt``.
    :meth:`step` returns ``(applied, d)`` (six (N,) arrays each) of the step.
    """

    def __init__(self, model: ModelStack, tau_max, actuated, disturbances: DisturbanceStack | None, dt: float,
                 g0, t0: float = 0.0):
        self.model = model
        self.tau_max = np.ascontiguousarray(tau_max, dtype=float)
        self.actuated = np.ascontiguousarray(actuated, dtype=bool)
        self.disturbances = disturbances
        self.dt = float(dt)
        self.t0 = float(t0)
        self.g = np.array(g0, dtype=float)
        self.n = self.g.shape[0]
        self.nu_array = np.zeros((self.n, 6))          # (N, 6); ``nu``: its six columns
        self.steps = 0
        self._lim = [self.tau_max[:, i] for i in range(6)]
        self._act = [self.actuated[:, i] for i in range(6)]
        self._zero = np.zeros(self.n)
        self._h = (np.full(self.n, self.dt), np.full(self.n, 0.5 * self.dt), np.full(self.n, self.dt / 6.0))
        self._two = np.full(self.n, 2.0)

    @property
    def t(self) -> float:
        return self.t0 + self.steps * self.dt

    @property
    def nu(self) -> list:
        """The twists as six (N,) arrays (``nu_array``'s columns)."""
        return [self.nu_array[:, i] for i in range(6)]

    @nu.setter
    def nu(self, cols) -> None:
        self.nu_array = np.stack(cols, axis=1)

    def step_array(self, applied: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`step` with the saturated command ``applied`` (N, 6), held over the step; returns the
        disturbance ``d`` and its smooth part (N, 6) each.  Compiled when numba is there (the campaigns'
        inner loop), else :meth:`step`."""
        if not se3_kernels.AVAILABLE:
            _, d, s = self.step(None, [applied[:, i] for i in range(6)])
            return np.stack(d, axis=1), np.stack(s, axis=1)
        d, s, f = np.empty((self.n, 6)), np.empty((self.n, 6)), np.empty((self.n, 6))
        t = self.t0 + self.steps * self.dt
        if self.disturbances is not None:
            self.disturbances.forces_into(t, applied, d, s, f)
        else:
            d[:], s[:], f[:] = 0.0, 0.0, applied + 0.0
        self._advance_array(f)
        return d, s

    def saturate(self, tau) -> tuple[list, list]:
        """``ActuatorLimits.saturate_single`` per run: ``(applied, saturated)``, six (N,) arrays each."""
        applied, sat = [], []
        for i in range(6):
            x, c, act = tau[i], self._lim[i], self._act[i]
            clipped = np.where(x > c, c, np.where(x < -c, -c, x))
            applied.append(np.where(act, clipped, 0.0))
            sat.append(act & ((x > c) | (x < -c)))
        return applied, sat

    def saturate_array(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`saturate` on (N, 6) arrays (compiled when numba is there)."""
        if not se3_kernels.AVAILABLE:
            applied, sat = self.saturate([tau[:, i] for i in range(6)])
            return np.stack(applied, axis=1), np.stack(sat, axis=1)
        applied, sat = np.empty((self.n, 6)), np.empty((self.n, 6), dtype=np.bool_)
        saturate_runs(np.ascontiguousarray(tau, dtype=float), self.tau_max, self.actuated, applied, sat)
        return applied, sat

    def step(self, tau, applied=None) -> tuple[list, list, list]:
        """Advance every run by ``dt`` under its command ``tau`` (six (N,) arrays), held over the step;
        ``applied``: ``saturate(tau)[0]`` when the caller has it already (a command held over several
        steps is saturated to the same values each time).  Returns ``(applied, d, smooth)`` of the step."""
        if applied is None:
            applied, _ = self.saturate(tau)
        t = self.t0 + self.steps * self.dt
        if self.disturbances is not None:
            d, s = self.disturbances.force_and_smooth(t)
        else:
            d = s = [self._zero] * 6
        f = [a + b for a, b in zip(applied, d)]
        if se3_kernels.AVAILABLE:
            self._advance_array(np.stack(f, axis=1))
        else:
            self._advance_numpy(f)
        return applied, d, s

    def _advance_array(self, f: np.ndarray) -> None:
        """``Plant._advance_fast`` for every run under the forces ``f`` (N, 6): the compiled loop."""
        nu = np.empty((self.n, 6))
        E = np.empty((self.n, 4, 4))
        fused = se3_kernels.matmul_matches_numpy()
        g_new = np.empty((self.n, 4, 4)) if fused else E
        advance_runs(self.nu_array, self.g, f, self.model.P, self.model.Mi, self.dt, 0.5, nu, E, g_new, fused)
        self.nu_array = nu
        self.g = g_new if fused else np.matmul(self.g, E)
        self.steps += 1

    def _advance_numpy(self, f) -> None:
        """``Plant._advance_fast`` on arrays: the same RKMK4 stages, operations and order."""
        h, h2, h6 = self._h            # the scalar's dt, 0.5 dt, dt / 6.0 as arrays (the same values)
        g = self.g
        theta, nu = rkmk4_increment(self.model.nu_dot, se3_many.so3_rotate_many, self.nu,
                                     (g[:, 2, 0], g[:, 2, 1], g[:, 2, 2]), f, h, h2, h6, self._two)
        self.nu = list(nu)
        self.g = np.matmul(g, se3_many.exp_many(theta))
        self.steps += 1


def warm_up() -> None:
    """Compile (or load from numba's on-disk cache) the fleet kernels on a two-run problem: a cold
    compile takes ~4 s, a warm load ~0.5 s (``python -m auv_sim.fleet``, run by ``make venv``)."""
    if not se3_kernels.AVAILABLE:
        return
    from .vehicle import load_vehicle
    veh = load_vehicle(None, 'underactuated')
    stack = PlantStack(ModelStack([veh.model], 2), np.tile(veh.limits.tau_max, (2, 1)),
                       np.tile(veh.limits.actuated, (2, 1)), None, 0.01, np.tile(np.eye(4), (2, 1, 1)))
    stack.step([np.zeros(2)] * 6)
    stack.model.N0(*[np.zeros(2)] * 9)
    se3_kernels.log(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.5)
    se3_kernels.matmul_matches_numpy()


if __name__ == '__main__':      # python -m auv_sim.fleet: compile and cache the kernels (e.g. after install)
    import time as _time
    _t0 = _time.perf_counter()
    warm_up()
    print(f'auv_sim.fleet kernels: numba {"available" if se3_kernels.AVAILABLE else "not available"}, '
          f'{_time.perf_counter() - _t0:.2f} s')
