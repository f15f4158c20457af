"""Lie group integrators for the extremal system on SE(3) x se(3)* (paper Theorem 1, eq. (13)).

Both schemes advance the pose by right multiplication with a closed-form exponential, so the
iterate stays on SE(3) to round-off, and both update the costate by an exact coadjoint motion,
``mu_{k+1} = Ad_F^T mu_k`` for the step's group increment ``F``.  Since ``Ad_{gF} = Ad_g Ad_F``
this keeps ``mu_k = Ad_{g_k}^T m`` with the *same* spatial momentum ``m`` at every node: ``m`` and
the Casimirs (invariant under coadjoint motions) are conserved to round-off for any step count.

* ``'paper'``: the paper's scheme (MATH.md), ``xi_k = dH/dmu(mu_k)``, ``F = exp(h xi_k)``.
  Order 1.  Cost: ``J = h sum_k 2 H(mu_k)``, the exact cost (9) of the piecewise-constant
  control that the scheme applies (``g_k exp(s xi_k)`` is the exact trajectory of that control).
* ``'rkmk4'``: Runge-Kutta-Munthe-Kaas of order 4 on the reduced equation
  ``g' = g hat(dH/dmu(Ad_g^T m))`` (the costate is a function of the pose once ``m`` is fixed),
  classical RK4 tableau in the exponential chart ``g = g_k exp(Omega)``,
  ``Omega' = dexp^-1_{-Omega}(xi) = xi + [Omega, xi]/2 + [Omega, [Omega, xi]]/12 + O(h^4)``.
  Cost: the running cost ``2 H`` integrated by the same tableau at the stage points
  (``J += h (L1 + 2 L2 + 2 L3 + L4) / 6``), so ``J`` is accurate to the scheme's order.

The kernels below are fused, batched versions of ``auv_msgs_py.se3.exp`` and ``se3.coadjoint``
(same closed forms, same series near ``theta = 0``; tested equal to them): numpy's per-call
overhead dominates 3x3 work, and the shooting Jacobian integrates 7 x (starts) trajectories per
step, so every call counts.  State layout: ``R (B, 3, 3)``, ``p (B, 3)``, ``mu (B, 6)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auv_msgs_py import se3

from .extremals import hamiltonian, running_cost, spatial_momentum

__all__ = ['INTEGRATORS', 'ORDER', 'check_integrator', 'propagate', 'integrate', 'Extremal',
           'substep', 'IntegratorInputError']

INTEGRATORS = ('paper', 'rkmk4')
ORDER = {'paper': 1, 'rkmk4': 4}

_SERIES_THETA = 1e-4
_EYE3 = np.eye(3)

# Linear maps from a vector to its skew matrix / a twist to its ad matrix (flattened), so that
# ``skew`` and ``ad`` cost one matmul each on a batch.
_SKEW = np.zeros((3, 9))
for _i, _j, _k, _s in ((0, 1, 2, -1.0), (0, 2, 1, 1.0), (1, 0, 2, 1.0), (1, 2, 0, -1.0),
                       (2, 0, 1, -1.0), (2, 1, 0, 1.0)):
    _SKEW[_k, 3 * _i + _j] = _s
_AD = np.zeros((6, 36))
for _i in range(3):
    for _j in range(3):
        for _k in range(3):
            s_ = _SKEW[_k, 3 * _i + _j]
            if s_:
                _AD[3 + _k, 6 * _i + _j] = s_              # skew(w) block, top-left
                _AD[3 + _k, 6 * (3 + _i) + 3 + _j] = s_    # skew(w) block, bottom-right
                _AD[_k, 6 * _i + 3 + _j] = s_              # skew(v) block, top-right


class IntegratorInputError(ValueError):
    """Unknown integrator name or bad step count."""


def check_integrator(name: str, steps) -> tuple[str, int]:
    """Validate an integrator name and a step count (an integer >= 1)."""
    if name not in INTEGRATORS:
        raise IntegratorInputError(f'integrator: unknown name {name!r} (expected one of {list(INTEGRATORS)})')
    try:
        n = int(steps)
        ok = float(steps) == n
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok or n < 1:
        raise IntegratorInputError(f'steps: must be an integer >= 1, got {steps!r}')
    return name, n


def _exp_parts(xi):
    """``exp(hat(xi)) = [[E, t], [0, 1]]`` for a batch ``xi (B, 6)``: returns ``E (B,3,3), t (B,3)``."""
    w = xi[:, 3:]
    th2 = np.einsum('bi,bi->b', w, w)
    th = np.sqrt(th2)
    # The forms below have no cancellation that matters: (t - sin t)/t^3 loses digits as t -> 0,
    # but it multiplies W^2 = O(t^2), so its error in V stays O(eps).  Only t ~ 0 needs a series.
    small = th < _SERIES_THETA
    if small.any():
        t = np.where(small, 1.0, th)
        s = np.sin(t)
        A = np.where(small, 1.0 - th2 / 6.0, s / t)
        B = np.where(small, 0.5 - th2 / 24.0, 2.0 * (np.sin(0.5 * t) / t) ** 2)
        C = np.where(small, 1.0 / 6.0 - th2 / 120.0, (t - s) / (t * t * t))
    else:
        s = np.sin(th)
        A = s / th
        B = 2.0 * (np.sin(0.5 * th) / th) ** 2
        C = (th - s) / (th2 * th)
    W = (w @ _SKEW).reshape(-1, 3, 3)
    W2 = W @ W
    Bn = B[:, None, None]
    E = _EYE3 + A[:, None, None] * W + Bn * W2
    V = _EYE3 + Bn * W + C[:, None, None] * W2
    t_ = (V @ xi[:, :3, None])[:, :, 0]
    return E, t_


def _coadjoint(E, t, mu):
    """``Ad_F^T mu`` for ``F = [[E, t], [0, 1]]``: ``(E^T mu_v, E^T (mu_w + mu_v x t))``."""
    X = mu.reshape(-1, 2, 3).copy()
    T = (t @ _SKEW).reshape(-1, 3, 3)
    X[:, 1] += (X[:, 0:1] @ T)[:, 0]
    return (X @ E).reshape(-1, 6)


def _dexpinv_neg(u, f):
    """``f + [u, f]/2 + [u, [u, f]]/12`` (``dexp^-1_{-u} f`` to third order), batched ``(B, 6)``."""
    adu = (u @ _AD).reshape(-1, 6, 6)
    a1 = (adu @ f[:, :, None])
    a2 = (adu @ a1)
    return f + 0.5 * a1[:, :, 0] + a2[:, :, 0] / 12.0


def _flat(h):
    return h if np.ndim(h) == 0 else np.reshape(h, -1)


def _step_paper(R, p, mu, cinv, h):
    xi = mu * cinv
    L = np.einsum('bi,bi->b', xi, mu)            # 2 H = sum c u^2
    E, t = _exp_parts(h * xi)
    p = p + (R @ t[:, :, None])[:, :, 0]
    R = R @ E
    mu = _coadjoint(E, t, mu)
    return R, p, mu, _flat(h) * L


def _step_rkmk4(R, p, mu, cinv, h):
    k1 = mu * cinv
    L1 = np.einsum('bi,bi->b', k1, mu)
    u = 0.5 * h * k1
    E, t = _exp_parts(u)
    m2 = _coadjoint(E, t, mu)
    f = m2 * cinv
    L2 = np.einsum('bi,bi->b', f, m2)
    k2 = _dexpinv_neg(u, f)
    u = 0.5 * h * k2
    E, t = _exp_parts(u)
    m3 = _coadjoint(E, t, mu)
    f = m3 * cinv
    L3 = np.einsum('bi,bi->b', f, m3)
    k3 = _dexpinv_neg(u, f)
    u = h * k3
    E, t = _exp_parts(u)
    m4 = _coadjoint(E, t, mu)
    f = m4 * cinv
    L4 = np.einsum('bi,bi->b', f, m4)
    k4 = _dexpinv_neg(u, f)
    E, t = _exp_parts((h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4))
    p = p + (R @ t[:, :, None])[:, :, 0]
    R = R @ E
    mu = _coadjoint(E, t, mu)
    return R, p, mu, (_flat(h) / 6.0) * (L1 + 2.0 * (L2 + L3) + L4)


_STEPS = {'paper': _step_paper, 'rkmk4': _step_rkmk4}


def propagate(mu0: np.ndarray, cinv: np.ndarray, steps: int, integrator: str = 'rkmk4',
              record: bool = False, h=None):
    """Integrate the extremal from ``g(0) = I`` over ``s in [0, 1]`` for a batch of costates.

    ``mu0 (B, 6)`` initial costates (body frame at the start), ``cinv (6,)`` or ``(B, 6)``
    inverse weights (see :func:`extremals.inverse_weights`), ``steps`` N (h = 1/N).  Left
    invariance: the trajectory from ``g0`` is ``g0`` times this one.

    Returns ``(R (B,3,3), p (B,3), mu (B,6), J (B,))`` at ``s = 1``; with ``record=True`` the
    node arrays ``R (N+1,B,3,3)``, ``p (N+1,B,3)``, ``mu (N+1,B,6)`` and ``J`` instead.
    """
    step = _STEPS[integrator]
    mu = np.array(mu0, dtype=float).reshape(-1, 6)
    B = mu.shape[0]
    R = np.broadcast_to(_EYE3, (B, 3, 3)).copy()
    p = np.zeros((B, 3))
    J = np.zeros(B)
    h = 1.0 / steps if h is None else (np.asarray(h, dtype=float).reshape(-1, 1) if np.ndim(h) else float(h))
    if record:
        Rs, ps, mus = [R], [p], [mu]
    for _ in range(steps):
        R, p, mu, dJ = step(R, p, mu, cinv, h)
        J = J + dJ
        if record:
            Rs.append(R)
            ps.append(p)
            mus.append(mu)
    if record:
        return np.stack(Rs), np.stack(ps), np.stack(mus), J
    return R, p, mu, J


def substep(R, p, mu, cinv, h, integrator: str):
    """One step of ``integrator`` of size ``h`` (scalar or ``(B, 1)``) from node states ``(B, ...)``.

    This is the scheme's own continuous extension: with ``h`` a fraction of the step it gives the
    state inside a step, and at the full step it reproduces the next node exactly.
    """
    R, p, mu, _ = _STEPS[integrator](R, p, mu, cinv, h)
    return R, p, mu


@dataclass(frozen=True)
class Extremal:
    """A discrete extremal on ``s in [0, 1]`` (virtual time of paper Step 1).

    ``s (N+1,)`` node times (uniform for single shooting, graded for multiple shooting),
    ``g (N+1, 4, 4)`` poses (world), ``mu (N+1, 6)`` costates (body), ``cost`` J of paper (9)
    evaluated as the integrator states (see the module doc).
    """

    g0: np.ndarray
    mu0: np.ndarray
    cinv: np.ndarray
    integrator: str
    s: np.ndarray
    g: np.ndarray
    mu: np.ndarray
    cost: float

    @property
    def steps(self) -> int:
        return len(self.s) - 1

    @property
    def xi(self) -> np.ndarray:
        """Twists ``dH/dmu(mu)`` at the nodes, ``(N+1, 6)``."""
        return self.mu * self.cinv

    def evaluate(self, s: np.ndarray):
        """Pose, costate, twist and twist rate at virtual times ``s (K,)`` in ``[0, 1]``.

        Inside step k the state is the scheme's own step of size ``(s - s_k)`` from node k (see
        :func:`substep`), continuous at the nodes.  ``xi = dH/dmu(mu)`` and
        ``xi' = d2H/dmu2 ad_xi^T mu`` in closed form.  Returns ``g (K,4,4), mu (K,6), xi (K,6),
        xi_prime (K,6)``.
        """
        from .extremals import xi_prime
        s = np.clip(np.asarray(s, dtype=float).reshape(-1), 0.0, 1.0)
        k = np.clip(np.searchsorted(self.s, s, side='right') - 1, 0, self.steps - 1)
        frac = (s - self.s[k])[:, None]
        R, p, mu = substep(self.g[k, :3, :3], self.g[k, :3, 3], self.mu[k], self.cinv, frac, self.integrator)
        g = se3.make_pose(R, p)
        return g, mu, mu * self.cinv, xi_prime(mu, self.cinv)

    def diagnostics(self) -> dict:
        """Conservation along the discrete extremal (relative to the initial values).

        ``energy_drift`` = max |H_k - H_0| / H_0; ``casimir_drift`` = max change of ``|mu_v|^2``
        and ``mu_v . mu_w`` over ``|mu_0|^2``; ``momentum_drift`` = max |m_k - m_0| / |m_0|.
        """
        H = hamiltonian(self.mu, self.cinv)
        H0 = max(abs(H[0]), 1e-300)
        mv, mw = self.mu[:, :3], self.mu[:, 3:]
        c1 = np.sum(mv * mv, axis=1)
        c2 = np.sum(mv * mw, axis=1)
        scale = max(float(self.mu[0] @ self.mu[0]), 1e-300)
        m = spatial_momentum(self.g, self.mu)
        return {
            'energy_drift': float(np.max(np.abs(H - H[0])) / H0),
            'casimir_drift': float(max(np.max(np.abs(c1 - c1[0])), np.max(np.abs(c2 - c2[0]))) / scale),
            'momentum_drift': float(np.max(np.linalg.norm(m - m[0], axis=1)) / max(np.linalg.norm(m[0]), 1e-300)),
        }

    def running_cost(self) -> np.ndarray:
        """``sum c_i u_i^2`` at the nodes (N+1,)."""
        return running_cost(self.mu, self.cinv)


def integrate(g0: np.ndarray, mu0: np.ndarray, cinv: np.ndarray, steps: int,
              integrator: str = 'rkmk4') -> Extremal:
    """Integrate one extremal from pose ``g0 (4,4)`` with initial costate ``mu0 (6,)``."""
    integrator, steps = check_integrator(integrator, steps)
    g0 = np.asarray(g0, dtype=float)
    Rs, ps, mus, J = propagate(np.asarray(mu0, dtype=float)[None], cinv, steps, integrator, record=True)
    g = g0 @ se3.make_pose(Rs[:, 0], ps[:, 0])
    return Extremal(g0=g0, mu0=np.array(mu0, dtype=float), cinv=np.asarray(cinv, dtype=float),
                    integrator=integrator, s=np.linspace(0.0, 1.0, steps + 1), g=g, mu=mus[:, 0],
                    cost=float(J[0]))
