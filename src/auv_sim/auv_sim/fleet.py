"""Many vehicles at once: the REMUS 100 model, disturbances and plant along a run axis.

For campaigns on one machine (``auv_bringup.fleet``): ``N`` independent runs stepped together, each
entry of an ``(N,)`` array one vehicle, every step one call of the compiled per-run kernels of
:mod:`auv_sim.run_kernels`, the ones the scalar :class:`~auv_sim.plant.Plant` runs as a fleet of one.
:class:`ModelStack` holds the runs' coefficients, :class:`DisturbanceStack` the runs' disturbance parameters
and random blocks (``Disturbances.force_tuple`` per entry: the same counter-based blocks), :class:`PlantStack`
the runs' states.  Each run's result is the scalar plant's, bit for bit (``tests/test_fleet.py``).  The
pose update ``g exp(theta)`` is the single path's ``@`` (BLAS): in the compiled loop where
``se3_kernels.matmul_matches_numpy()`` (checked on this machine), else numpy's stacked matmul.

numba is required here (a runtime dependency): without it :func:`unsupported_model` says so and a campaign
runs its rows one by one on the scalar path (issue 20: no third, numpy, implementation).

Supported: REMUS-type vehicles in Prestero's form with a decoupled ``M`` (the shipped vehicle files),
disturbance forces (sinusoid, constant, random) with one random hold time for the batch; not the
ocean current (:func:`unsupported_disturbances` says why a config cannot go in).
"""

from __future__ import annotations

import math

import numpy as np

from auv_msgs_py import se3_kernels
from auv_msgs_py.inputs import excerpt

from .disturbances import _BLOCK, _STREAM_RANDOM, Disturbances, _block_uniform
from .remus100 import Remus100
from .run_kernels import N0_runs, advance_runs, forces_runs, model_rows, saturate_runs

__all__ = ['ModelStack', 'DisturbanceStack', 'PlantStack', 'unsupported_model', 'unsupported_disturbances']


def _column(values, n: int | None = None):
    """One coefficient over the runs as an (N,) array (``n`` entries of the one value when one is given):
    numpy multiplies two arrays faster than an array by a Python float."""
    if n is not None and len(values) == 1:
        return np.full(n, float(values[0]))
    return np.array(values, dtype=float)


def unsupported_model(model) -> str | None:
    """Why ``model`` cannot be stacked (None when it can)."""
    if not se3_kernels.AVAILABLE:
        return 'the vectorised loop needs numba, which is not available here (AUV_FLEET_NUMBA=0 or not installed)'
    if type(model) is not Remus100 or model._nu_dot_fast is None:
        return 'the vehicle is not in Prestero form with a decoupled M (x_G = y_G = 0, origin at the CB)'
    return None


class ModelStack:
    """``N`` vehicle models (the same vehicle with per-run parameters, e.g. a model mismatch each).

    ``N0(u, v, w, p, q, r, k1, k2, k3)`` is ``Remus100._N0_prestero`` on (N,) arrays (``N_single`` of each
    run, compiled); ``P`` (N, 35) and ``Mi`` (N, 36) the kernels' coefficient rows; ``M`` (N, 6, 6);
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
        reps = 1 if n is None else n
        self.M = np.stack([np.asarray(m.M) for m in models] * reps)
        rows = [model_rows(m) for m in models] * reps
        # run-major (a run's coefficients in one cache line run, not 35 rows N apart)
        self.P = np.ascontiguousarray(np.stack([r[0] for r in rows]))          # (N, 35)
        self.Mi = np.ascontiguousarray(np.stack([r[1] for r in rows]))         # (N, 36), M^-1 row-major

    def N0(self, u, v, w, p, q, r, k1, k2, k3):
        """``Remus100._N0_prestero`` of every run: nine (N,) arrays -> six (N,) arrays (compiled)."""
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

    :meth:`forces_into`: every run's ``force_tuple(t)`` and ``smooth_tuple(t)`` as (N, 6) arrays (compiled).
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
        amp = np.zeros((6, self.n))
        phase = np.zeros((6, self.n))
        for j, d in enumerate(dists):
            for i, a, ph in d._sin:
                amp[i, j], phase[i, j] = a, ph
        self.random_on = np.array([d._random_on for d in dists])
        self._seeds = [d.seed for d in dists]
        self._amp = np.stack([d._amp for d in dists])          # (N, 6)
        self._block_index = -1
        self._block = None
        # run-major for the compiled forces (:func:`forces_runs`); the sinusoid only on the axes any run has one
        # on (const + a sin(omega t + ph), a = 0 on the others' runs)
        self._const_rm = np.ascontiguousarray(np.stack(self.const, axis=1))
        self._sin_rm = np.ascontiguousarray(amp.T), np.ascontiguousarray(phase.T)
        self._sin_on = np.array([bool(amp[i].any()) for i in range(6)])
        self._no_row = np.zeros((self.n, 6))

    def forces_into(self, t: float, applied, d_out, s_out, f_out) -> None:
        """Every run's ``force_tuple(t)`` in ``d_out`` and ``smooth_tuple(t)`` in ``s_out`` (N, 6), and
        ``f_out = applied + d`` (compiled: the scalar operations per entry)."""
        if self.hold is None:
            row, use_random = self._no_row, False
        else:
            if not t >= 0.0:
                raise ValueError(f'disturbance time t must be >= 0, got {excerpt(t)}')
            b, j = divmod(int(math.floor(t / self.hold + 1e-9)), _BLOCK)
            row, use_random = self._random_block(b)[:, j, :], True
        forces_runs(t, applied, self._const_rm, self._sin_rm[0], self._sin_rm[1], self._sin_on, self.omega, row,
                self.random_on, use_random, d_out, s_out, f_out)

    def _random_block(self, b: int) -> np.ndarray:
        if b != self._block_index:
            blk = np.zeros((self.n, _BLOCK, 6))
            for j, seed in enumerate(self._seeds):
                if self.random_on[j]:
                    blk[j] = _block_uniform(seed, _STREAM_RANDOM, b, 6) * self._amp[j]
            self._block_index, self._block = b, blk
        return self._block


class PlantStack:
    """``N`` REMUS 100 plants stepped together at ``dt`` (``Plant`` without the current, per run).

    ``model``: a :class:`ModelStack` (usually one model broadcast over the runs); ``tau_max`` (N, 6) and
    ``actuated`` (N, 6) bool the runs' limits; ``disturbances``: a :class:`DisturbanceStack` or None;
    ``g0`` (N, 4, 4).  State: ``g`` (N, 4, 4), ``nu_array`` (N, 6), ``steps``; ``t = t0 + steps dt``.
    :meth:`saturate_array` and :meth:`step_array` are the plant's step, compiled.
    """

    def __init__(self, model: ModelStack, tau_max, actuated, disturbances: DisturbanceStack | None, dt: float,
                 g0, t0: float = 0.0):
        if not se3_kernels.AVAILABLE:
            raise ValueError(unsupported_model(None))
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

    def saturate_array(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``ActuatorLimits.saturate_single`` per run on (N, 6): ``(applied, saturated)``."""
        applied, sat = np.empty((self.n, 6)), np.empty((self.n, 6), dtype=np.bool_)
        saturate_runs(np.ascontiguousarray(tau, dtype=float), self.tau_max, self.actuated, applied, sat)
        return applied, sat

    def step_array(self, applied: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance every run by ``dt`` under its saturated command ``applied`` (N, 6), held over the step;
        returns the disturbance ``d`` and its smooth part (N, 6) each."""
        d, s, f = np.empty((self.n, 6)), np.empty((self.n, 6)), np.empty((self.n, 6))
        t = self.t0 + self.steps * self.dt
        if self.disturbances is not None:
            self.disturbances.forces_into(t, applied, d, s, f)
        else:
            d[:], s[:], f[:] = 0.0, 0.0, applied + 0.0
        nu = np.empty((self.n, 6))
        E = np.empty((self.n, 4, 4))
        fused = se3_kernels.matmul_matches_numpy()
        g_new = np.empty((self.n, 4, 4)) if fused else E
        advance_runs(self.nu_array, self.g, f, self.model.P, self.model.Mi, self.dt, 0.5, nu, E, g_new, fused)
        self.nu_array = nu
        self.g = g_new if fused else np.matmul(self.g, E)
        self.steps += 1
        return d, s


def warm_up() -> None:
    """Compile (or load from numba's on-disk cache) the fleet kernels on a two-run problem: a cold
    compile takes ~4 s, a warm load ~0.5 s (``python -m auv_sim.fleet``, run by ``make venv``)."""
    if not se3_kernels.AVAILABLE:
        return
    from .vehicle import load_vehicle
    veh = load_vehicle(None, 'underactuated')
    stack = PlantStack(ModelStack([veh.model], 2), np.tile(veh.limits.tau_max, (2, 1)),
                       np.tile(veh.limits.actuated, (2, 1)), None, 0.01, np.tile(np.eye(4), (2, 1, 1)))
    stack.step_array(stack.saturate_array(np.zeros((2, 6)))[0])
    stack.model.N0(*[np.zeros(2)] * 9)
    se3_kernels.log(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.5)
    se3_kernels.matmul_matches_numpy()


if __name__ == '__main__':      # python -m auv_sim.fleet: compile and cache the kernels (e.g. after install)
    import time as _time
    _t0 = _time.perf_counter()
    warm_up()
    print(f'auv_sim.fleet kernels: numba {"available" if se3_kernels.AVAILABLE else "not available"}, '
          f'{_time.perf_counter() - _t0:.2f} s')
