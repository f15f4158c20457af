"""Time law and inverse dynamics (paper Step 4, (14), (15)).

The extremal gives ``g(s), xi(s), xi'(s)`` on virtual time ``s in [0, 1]``.  With a time law
``s(t)``, ``t in [0, T_f]``: ``V* = xi(s) s'``, ``V*' = xi'(s) s'^2 + xi(s) s''`` and the required force
is ``tau* = M V*' + C(V*) V* + D(V*) V* + g(eta*)`` (``Remus100.tau_required``).  Every REMUS
hydrodynamic term is quadratic in ``nu`` (``|x| x`` terms included, since ``s' >= 0``), so

    ``tau*(t) = a(s) s'' + b(s) s'^2 + c(s)``,
    ``a = M xi``, ``b = tau_required(xi, xi', R) - c``, ``c = tau_required(0, 0, R)`` (hydrostatics).

Both laws are ``s = sigma(t / T_f)`` for a fixed shape ``sigma``, so ``tau* = beta / T_f^2 + c`` with
``beta = a sigma'' + b sigma'^2``, and the smallest ``T_f`` keeping every actuated
``|tau*_i| <= margin tau_max_i`` is closed form: ``1/T_f^2 = min over samples, axes of
(L - c)/beta (beta > 0) or (L + c)/(-beta) (beta < 0)``.  The minimising sample is then refined on
a finer local grid so the limit is touched (peak/limit = 1 at the binding point) and never exceeded.

* ``'uniform'``: the paper's law (14), ``sigma(x) = x``.
* ``'rest-to-rest'``: ``s'(0) = s'(T_f) = 0``.  A smooth trapezoidal speed profile: ramp up over a
  fraction ``rho`` of the time with the quintic smoothstep ``6x^5 - 15x^4 + 10x^3`` (so ``s''`` is
  continuous and zero at both ends, and ``tau*(0) = c(0)``: the vehicle starts from rest), cruise,
  ramp down.  ``T_f`` is closed form for each ``rho``; ``rho`` is chosen to minimise ``T_f`` (grid
  then golden section).  Why not bang-bang time-optimal parametrisation: its ``s''`` jumps, so the
  feed-forward ``M V*'`` jumps by the full actuator range, which a tracking loop under model
  mismatch cannot follow without saturating; the smooth family keeps ``V*'`` continuous and
  costs little time (the ratio to the uniform law's ``T_f`` is reported by the benchmark).

If the hydrostatic part ``c`` alone exceeds a limit somewhere (e.g. the pitch moment
``z_G W sin(theta)`` at steep pitch), no ``T_f`` is feasible: the law is then computed against
``1.1 max |c_i|`` on that axis and the trajectory is flagged ``feasible = False``.
"""

from __future__ import annotations

import numpy as np

from auv_msgs_py import se3
from auv_msgs_py.inputs import excerpt

__all__ = ['TIME_LAWS', 'Trajectory', 'TimeLawError', 'check_time_law', 'smooth_profile']

TIME_LAWS = ('uniform', 'rest-to-rest')
_GRID = 2001          # samples of the time-law shape used for the closed form
_REFINE = 64          # local refinement samples on each side of the binding sample


class TimeLawError(ValueError):
    """Unknown time-law name or bad margin."""


def check_time_law(name: str, margin) -> tuple[str, float]:
    if name not in TIME_LAWS:
        raise TimeLawError(f'time_law: unknown name {excerpt(name)} (expected one of {list(TIME_LAWS)})')
    try:
        mg = float(margin)
    except (TypeError, ValueError):
        raise TimeLawError(f'margin: not a number: {excerpt(margin)}') from None
    if not np.isfinite(mg) or not 0.0 < mg <= 1.0:
        raise TimeLawError(f'margin: must be in (0, 1], got {excerpt(margin)}')
    return name, mg


def _smoothstep(x):
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def _smoothstep_d(x):
    return 30.0 * x * x * (1.0 - x) ** 2


def _smoothstep_int(x):
    return x ** 4 * (2.5 + x * (-3.0 + x))


def smooth_profile(x: np.ndarray, rho: float):
    """Rest-to-rest shape ``sigma(x), sigma'(x), sigma''(x)`` on ``x = t / T_f in [0, 1]``.

    Speed ``sigma' = phi / (1 - rho)``, ``phi`` = smoothstep ramp on ``[0, rho]``, 1, ramp down on
    ``[1 - rho, 1]``; ``0 < rho <= 1/2``.  ``sigma(0) = 0``, ``sigma(1) = 1``.
    """
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    k = 1.0 / (1.0 - rho)
    y = np.minimum(x, 1.0 - x)                   # distance to the nearer end
    up = y < rho
    z = np.where(up, y / rho, 1.0)
    phi = np.where(up, _smoothstep(z), 1.0)
    dphi = np.where(up, _smoothstep_d(z) / rho, 0.0) * np.where(x <= 0.5, 1.0, -1.0)
    # sigma for x <= 1/2; mirrored for x > 1/2.
    near = np.where(up, rho * _smoothstep_int(z), 0.5 * rho + (y - rho)) * k
    sigma = np.where(x <= 0.5, near, 1.0 - near)
    return sigma, phi * k, dphi * k


class SampledPath:
    """What every timed reference derives from its ``T_f`` and ``sample_many(t) -> (g, V, V')``: one sample,
    the time grid, the poses and the displayed Euler angles (:class:`Trajectory`, ``dynamic.DynamicTrajectory``)."""

    def sample(self, t: float):
        """``(g* (4,4), V* (6,), V*' (6,))`` at real time ``t`` (s).  Before 0: start pose at rest;
        after ``T_f``: the goal pose, zero twist, zero acceleration."""
        g, V, Vd = self.sample_many(np.array([float(t)]))
        return g[0], V[0], Vd[0]

    def times(self, n: int = 201) -> np.ndarray:
        return np.linspace(0.0, self.T_f, n)

    def path(self, n: int = 201) -> np.ndarray:
        """Poses along the manoeuvre at ``n`` equally spaced times, ``(n, 4, 4)``."""
        return self.sample_many(self.times(n))[0]

    def euler(self, n: int = 201) -> np.ndarray:
        """Display only: ``[x y z phi theta psi]`` along the manoeuvre, ``(n, 6)``."""
        g = self.path(n)
        return np.concatenate([g[:, :3, 3], se3.rotmat_to_rpy(g[:, :3, :3])], axis=1)


class Trajectory(SampledPath):
    """The timed reference ``g*(t), V*(t), V*'(t)`` and its force ``tau*(t)`` (paper (14), (15)).

    Attributes: ``T_f`` (s), ``time_law``, ``margin``, ``tau_limit`` (6,) = margin x limits (0 on
    unactuated axes), ``actuated`` (6,), ``tau_peak`` (6,) max |tau*_i| over the manoeuvre,
    ``tau_unactuated_peak`` (6,) the same on unactuated axes (0 on actuated ones: the part of
    ``tau*`` that the vehicle cannot produce, implied by the zero-sway/heave/roll kinematic plan),
    ``feasible`` (bool), ``rho`` (rest-to-rest ramp fraction or None).
    """

    def __init__(self, extremal, model, limits, time_law: str = 'uniform', margin: float = 1.0):
        self.time_law, self.margin = check_time_law(time_law, margin)
        self.extremal = extremal
        self.model = model
        self.limits = limits
        self.actuated = np.asarray(limits.actuated, dtype=bool)
        self.tau_limit = np.where(self.actuated, self.margin * np.asarray(limits.tau_max, dtype=float), 0.0)
        g_end = extremal.g[-1]
        self.g_start, self.g_end = extremal.g[0], g_end
        if not np.any(extremal.xi):
            self._at_rest()
            return
        x = np.linspace(0.0, 1.0, _GRID)
        self._table = (x,) + self._abc(x)
        self._feasible_limits(self._table[3])
        if self.time_law == 'uniform':
            self.rho = None
        else:
            self.rho = self._best_rho(x)
        # Final closed form on the exact (not interpolated) force decomposition.
        y = self._ymax(x, lambda xx: self._beta(xx, self.rho, exact=True))
        if not np.isfinite(y) or y <= 0.0:
            raise TimeLawError('time law: no finite T_f keeps the forces within the limits')
        # 1e-10 of head room so that round-off never puts a peak above its limit
        self.T_f = float(1.0 / np.sqrt(y * (1.0 - 1e-10)))
        tt = np.linspace(0.0, self.T_f, 4001)
        tau = self.tau_star(tt)
        peak = np.max(np.abs(tau), axis=0)
        self.tau_peak = peak
        self.tau_unactuated_peak = np.where(self.actuated, 0.0, peak)

    def _at_rest(self):
        """The extremal does not move (goal = start): ``T_f = 0``, the pose is held at rest for every
        ``t`` and the only force is the hydrostatic one (``tau_peak = |c|`` at that pose)."""
        self.rho = None
        self.T_f = 0.0
        c = self.model.tau_required(np.zeros((1, 6)), np.zeros((1, 6)), self.g_start[None, :3, :3])
        self._feasible_limits(c)
        self.tau_peak = np.abs(c[0])
        self.tau_unactuated_peak = np.where(self.actuated, 0.0, self.tau_peak)

    # -- the force decomposition tau* = a s'' + b s'^2 + c -------------------------------------------
    def _abc(self, s):
        g, _, xi, xip = self.extremal.evaluate(s)
        R = g[:, :3, :3]
        c = self.model.tau_required(np.zeros_like(xi), np.zeros_like(xi), R)
        b = self.model.tau_required(xi, xip, R) - c
        a = xi @ np.asarray(self.model.M).T
        return a, b, c

    def _feasible_limits(self, c):
        hyd = np.max(np.abs(c), axis=0)
        bad = self.actuated & (hyd > self.tau_limit)
        self.feasible = not bool(bad.any())
        self.hydrostatic_peak = hyd
        self._L = np.where(bad, 1.1 * hyd, self.tau_limit)

    def _shape(self, x, rho=None):
        rho = self.rho if rho is None else rho
        if self.time_law == 'uniform' or rho is None:
            x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
            return x, np.ones_like(x), np.zeros_like(x)
        return smooth_profile(x, rho)

    def _abc_table(self, s):
        xs = self._table[0]
        return tuple(np.stack([np.interp(s, xs, T[:, i]) for i in range(6)], axis=1) for T in self._table[1:])

    def _beta(self, x, rho, exact=False):
        sig, d1, d2 = self._shape(x, rho)
        a, b, c = self._abc(sig) if exact else self._abc_table(sig)
        return a * d2[:, None] + b * (d1 * d1)[:, None], c

    def _y_from(self, beta, c):
        L = self._L[None, :]
        act = self.actuated[None, :]
        with np.errstate(divide='ignore', invalid='ignore'):
            y = np.where(beta > 0.0, (L - c) / beta, np.where(beta < 0.0, (L + c) / (-beta), np.inf))
        y = np.where(act, y, np.inf)
        return y

    def _ymax(self, x, beta_fn):
        beta, c = beta_fn(x)
        y = self._y_from(beta, c)
        ymin = float(np.min(y))
        # Refine around the binding samples so that the limit is touched and not exceeded between.
        flat = np.min(y, axis=1)
        order = np.argsort(flat)[:4]
        dx = x[1] - x[0]
        for i in order:
            xr = np.clip(np.linspace(x[i] - dx, x[i] + dx, 2 * _REFINE + 1), 0.0, 1.0)
            br, cr = beta_fn(xr)
            ymin = min(ymin, float(np.min(self._y_from(br, cr))))
        return ymin

    def _best_rho(self, x):
        def y_of(rho):
            return self._ymax(x, lambda xx: self._beta(xx, rho))

        grid = np.linspace(0.05, 0.5, 10)
        ys = np.array([y_of(r) for r in grid])
        k = int(np.argmax(ys))
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
        gr = (np.sqrt(5.0) - 1.0) / 2.0
        x1, x2 = hi - gr * (hi - lo), lo + gr * (hi - lo)
        f1, f2 = y_of(x1), y_of(x2)
        for _ in range(12):
            if f1 > f2:
                hi, x2, f2 = x2, x1, f1
                x1 = hi - gr * (hi - lo)
                f1 = y_of(x1)
            else:
                lo, x1, f1 = x1, x2, f2
                x2 = lo + gr * (hi - lo)
                f2 = y_of(x2)
        cands = [(ys[k], grid[k]), (f1, x1), (f2, x2)]
        return float(max(cands)[1])

    # -- sampling --------------------------------------------------------------------------------------
    def s_of_t(self, t):
        """``s, s', s''`` at real times ``t (K,)`` (clamped outside ``[0, T_f]`` with zero rates)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        if self.T_f == 0.0:          # at rest (goal = start): s = 1 from t = 0 on, no motion
            return np.where(t >= 0.0, 1.0, 0.0), np.zeros_like(t), np.zeros_like(t)
        x = t / self.T_f
        sig, d1, d2 = self._shape(x)
        inside = (t >= 0.0) & (t <= self.T_f)
        sd = np.where(inside, d1 / self.T_f, 0.0)
        sdd = np.where(inside, d2 / self.T_f ** 2, 0.0)
        return sig, sd, sdd

    def sample_many(self, t):
        """Batched :meth:`sample`: ``t (K,)`` -> ``g* (K,4,4), V* (K,6), V*' (K,6)``."""
        t = np.asarray(t, dtype=float).reshape(-1)
        if not np.all(np.isfinite(t)):
            raise ValueError(f't: must be finite, got {t[~np.isfinite(t)][:3].tolist()}')
        s, sd, sdd = self.s_of_t(t)
        g, _, xi, xip = self.extremal.evaluate(s)
        V = xi * sd[:, None]
        Vd = xip * (sd * sd)[:, None] + xi * sdd[:, None]
        before, after = t < 0.0, t > self.T_f
        g[before] = self.g_start
        g[after] = self.g_end
        return g, V, Vd

    def tau_star(self, t):
        """Inverse-dynamics force ``tau*(t) = M V*' - N(V*, eta*)`` (paper (14)); (6,) or (K, 6)."""
        scalar = np.ndim(t) == 0
        g, V, Vd = self.sample_many(np.atleast_1d(t))
        tau = self.model.tau_required(V, Vd, g[:, :3, :3])
        return tau[0] if scalar else tau
