"""Nonlinear disturbance observer, paper (16)-(17), discretised exactly over the control step.

Continuous form (paper (16)-(17), ``docs/MATH.md``)::

    d_hat = q + K0 M nu
    q'    = -K0 q - K0 (N(nu, eta) + tau + K0 M nu),      K0 = K0^T > 0

With the plant ``M nu' = tau + N(nu, eta) + d`` (paper (6)) this gives ``d_hat' = K0 (d - d_hat)``:
a first-order low-pass filter of the true disturbance with matrix time constant ``K0^-1``.

Discretisation over one control step ``h`` (the step from sample ``k`` to ``k+1``).  ``N + tau``
``tau`` is the applied force, piecewise constant over the step (zero-order hold), and
``Phi = expm(-K0 h)`` is computed once.  Two holds for the sampled signals ``N`` and ``K0 M nu``:

* ``hold='foh'`` (default): ``nu`` and ``N`` linear between the samples ``k`` and ``k+1``
  (first-order hold; both samples are known when the update runs).  Integrating (17) over the
  step with the ``M nu'`` term exact and ``N`` by its two-sample average gives, in closed form,
  ``d_hat_{k+1} = Phi d_hat_k + (I - Phi) (M (nu_{k+1} - nu_k) / h - (N_k + N_{k+1}) / 2 - tau_k)``:
  the sampled filter ``d_hat' = K0 (d - d_hat)`` driven by the step-average disturbance, with unit
  DC gain for every ``K0 h`` (exact for a constant ``d``).  For ``N`` linear over the step the exact
  weight of ``N_{k+1} - N_k`` is ``I - (K0 h)^-1 (I - Phi)``, not ``(I - Phi) / 2``: the difference is
  about ``(K0 h)^2 / 12`` of that increment (2 % of the step's update at ``K0 h = 0.25``).
* ``hold='zoh'``: ``nu`` held at ``nu_k`` too (MATH.md read literally):
  ``q_{k+1} = Phi q_k + (Phi - I) (N_k + tau_k + K0 M nu_k)``.  In quasi-steady state it errs by
  ``(K0 h (I - Phi)^-1 - I) M nu'`` (about ``K0 h / 2`` of the momentum rate: 5 % at ``K0 h = 0.1``),
  zero only in steady motion; kept for comparison.

Both keep the paper's state ``q`` (so ``d_hat = q + K0 M nu`` holds at every sample).

Shapes: ``M``, ``K0`` (6, 6) (a scalar or a (6,) diagonal is accepted for ``K0``); ``nu``, ``tau``,
``N`` (6,).  Units: ``d_hat`` in N and N m (body frame, order X Y Z K M N), ``K0`` in 1/s.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.linalg import expm

from auv_msgs_py.inputs import excerpt

__all__ = ['DisturbanceObserver', 'as_gain_matrix']


def as_gain_matrix(value, name: str, n: int = 6, *, lower: float = 0.0) -> np.ndarray:
    """A symmetric gain matrix from a scalar, an (n,) diagonal or an (n, n) matrix.

    Raises ``ValueError`` naming ``name`` unless the result is finite, symmetric and has all
    eigenvalues ``> lower``.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a number, {n} numbers or an {n}x{n} matrix, got {excerpt(value)}') from None
    if arr.ndim == 0:
        mat = float(arr) * np.eye(n)
    elif arr.shape == (n,):
        mat = np.diag(arr)
    elif arr.shape == (n, n):
        mat = arr.copy()
    else:
        raise ValueError(f'{name} must be a number, {n} numbers or an {n}x{n} matrix, got shape {arr.shape}')
    if not np.all(np.isfinite(mat)):
        raise ValueError(f'{name} must be finite, got {excerpt(value)}')
    if not np.allclose(mat, mat.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(mat).max())):
        raise ValueError(f'{name} must be symmetric, got {excerpt(value)}')
    mat = 0.5 * (mat + mat.T)
    eig = np.linalg.eigvalsh(mat)
    if eig.min() <= lower:
        raise ValueError(f'{name} must have all eigenvalues > {lower}, smallest is {eig.min():.6g}')
    return mat


class DisturbanceObserver:
    """Disturbance observer (16)-(17) with an exact step discretisation.

    Parameters
    ----------
    M : (6, 6) array
        Inertia matrix (rigid body + added mass) of the controller's model [kg, kg m, kg m^2].
    N : callable ``N(nu (6,), R (3, 3)) -> (6,)``
        The model's ``N(nu, eta) = -C(nu) nu - D(nu) nu - g(eta)`` (paper (5)-(6)).
    K0 : float, (6,) or (6, 6)
        Observer gain, symmetric positive definite [1/s].  Bandwidth of the filter
        ``d_hat' = K0 (d - d_hat)``.
    dt : float
        Control step h [s] (the interval between calls to :meth:`update`).
    hold : ``'foh'`` | ``'zoh'``
        How ``nu`` is interpolated over the step (module docstring).
    d0 : (6,) array, optional
        Initial estimate (default zero).
    """

    def __init__(self, M: np.ndarray, N: Callable[[np.ndarray, np.ndarray], np.ndarray], K0, dt: float,
                 hold: str = 'foh', d0: np.ndarray | None = None):
        M = np.asarray(M, dtype=float)
        if M.shape != (6, 6) or not np.all(np.isfinite(M)):
            raise ValueError(f'M must be a finite 6x6 matrix, got shape {M.shape}')
        if not callable(N):
            raise ValueError(f'N must be callable N(nu, R), got {excerpt(N)}')
        if not (np.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt must be a positive number of seconds, got {excerpt(dt)}')
        if hold not in ('foh', 'zoh'):
            raise ValueError(f"hold must be 'foh' or 'zoh', got {excerpt(hold)}")
        self.M = M
        self.N = N
        self.K0 = as_gain_matrix(K0, 'K0')
        self.dt = float(dt)
        self.hold = hold
        self.Phi = expm(-self.K0 * self.dt)            # computed once: exact transition over h
        self.I_minus_Phi = np.eye(6) - self.Phi
        self.K0M = self.K0 @ self.M
        self.M_over_dt = self.M / self.dt
        self._cache: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.d_hat0 = np.zeros(6) if d0 is None else np.asarray(d0, dtype=float).copy()
        if self.d_hat0.shape != (6,) or not np.all(np.isfinite(self.d_hat0)):
            raise ValueError(f'd0 must be 6 finite numbers, got {excerpt(d0)}')
        self.reset()

    def reset(self, d0: np.ndarray | None = None) -> None:
        """Forget the history; the next :meth:`update` only records its sample."""
        if d0 is not None:
            self.d_hat0 = np.asarray(d0, dtype=float).copy()
        self.d_hat = self.d_hat0.copy()
        self.q: np.ndarray | None = None           # paper's state, set at the first sample
        self._nu_prev: np.ndarray | None = None
        self._N_prev: np.ndarray | None = None

    def continue_from(self, other: DisturbanceObserver) -> None:
        """Go on from ``other``'s estimate (the same model and step; another gain ``K0`` or hold): ``d_hat`` and
        the last sample are kept and the paper's state ``q`` is re-derived for this ``K0`` so that
        ``d_hat = q + K0 M nu`` (16) still holds.  A gain change then moves the estimate only through the
        updates that follow (at the new bandwidth), never by a jump: a live ``K0`` change is bumpless."""
        self.d_hat = np.array(other.d_hat, dtype=float)
        self._nu_prev = None if other._nu_prev is None else np.array(other._nu_prev, dtype=float)
        self._N_prev = None if other._N_prev is None else np.array(other._N_prev, dtype=float)
        self.q = None if self._nu_prev is None else self.d_hat - self.K0M @ self._nu_prev

    def _transition(self, dt: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``Phi``, ``I - Phi`` and ``M / h`` for the nominal step or an irregular one (cached)."""
        if dt is None or abs(dt - self.dt) <= 1e-9 * self.dt:
            return self.Phi, self.I_minus_Phi, self.M_over_dt
        if not (np.isfinite(dt) and dt > 0.0):
            raise ValueError(f'observer step dt must be a positive number of seconds, got {excerpt(dt)}')
        key = round(float(dt), 12)
        hit = self._cache.get(key)
        if hit is None:
            Phi = expm(-self.K0 * key)
            hit = (Phi, np.eye(6) - Phi, self.M / key)
            if len(self._cache) < 64:
                self._cache[key] = hit
        return hit

    def update(self, nu: np.ndarray, R: np.ndarray, tau_prev: np.ndarray | None = None,
               N_value: np.ndarray | None = None, dt: float | None = None) -> np.ndarray:
        """Advance one control step to the new sample and return ``d_hat`` (6,).

        ``nu`` (6,) and ``R`` (3, 3) are the new measurement; ``tau_prev`` (6,) is the force that was
        *applied* (after saturation) over the step that just ended (ignored at the first call).
        ``N_value`` optionally passes ``N(nu, R)`` if the caller has already evaluated it.  ``dt``
        is the length of the step that ended if it differs from the nominal ``self.dt`` (a late
        sample): the update stays exact for it (its ``expm`` is computed and cached).
        """
        nu = np.asarray(nu, dtype=float)
        N_now = self.N(nu, R) if N_value is None else np.asarray(N_value, dtype=float)
        if self._nu_prev is None:
            # First sample: q chosen so that d_hat = d0 (16).
            self.q = self.d_hat - self.K0M @ nu
        else:
            if tau_prev is None:
                raise ValueError('tau_prev is required after the first observer update')
            tau_prev = np.asarray(tau_prev, dtype=float)
            Phi, I_minus_Phi, M_over_dt = self._transition(dt)
            if self.hold == 'foh':
                d_avg = M_over_dt @ (nu - self._nu_prev) - 0.5 * (self._N_prev + N_now) - tau_prev
                self.d_hat = Phi @ self.d_hat + I_minus_Phi @ d_avg
                self.q = self.d_hat - self.K0M @ nu
            else:
                u = self._N_prev + tau_prev + self.K0M @ self._nu_prev
                self.q = Phi @ self.q - I_minus_Phi @ u
                self.d_hat = self.q + self.K0M @ nu
        self._nu_prev = nu.copy()
        self._N_prev = N_now
        return self.d_hat.copy()

    @property
    def last_N(self) -> np.ndarray | None:
        """``N(nu, R)`` at the latest sample (reused by the outer loop: one model call per step)."""
        return self._N_prev

    def frequency_response(self, omega: float) -> np.ndarray:
        """Continuous transfer matrix ``(j omega I + K0)^-1 K0`` from ``d`` to ``d_hat`` (6, 6) complex."""
        return np.linalg.solve(1j * omega * np.eye(6) + self.K0, self.K0.astype(complex))
