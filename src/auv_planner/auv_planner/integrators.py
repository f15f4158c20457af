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

The kernels are the component-major batched ``se3_cm.exp_cm`` / ``se3_cm.coadjoint_cm`` /
``se3.bracket_cm`` / ``se3.compose_cm`` of ``auv_msgs_py.se3`` (same closed forms as ``se3.exp`` and
``se3.coadjoint``; tested equal to them).  Multiple shooting integrates (starts) x (segments) x 7
trajectories at once, and numpy's batched 3x3 matmul costs ~40 ns per product, several times an
elementwise update, so the kernels work component-major (vectors ``(3, B)``, matrices
``(3, 3, B)``) with explicit cross products.  The public functions take and return the usual
row-major batches ``R (B, 3, 3)``, ``p (B, 3)``, ``mu (B, 6)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auv_msgs_py import se3, se3_cm
from auv_msgs_py.inputs import excerpt

from .extremals import hamiltonian, running_cost, spatial_momentum

__all__ = ['INTEGRATORS', 'ORDER', 'check_integrator', 'propagate', 'integrate', 'Extremal',
           'substep', 'IntegratorInputError']

INTEGRATORS = ('paper', 'rkmk4', 'split4')
ORDER = {'paper': 1, 'rkmk4': 4, 'split4': 4}
# Yoshida's triple jump: a symmetric composition of Strang steps S(g1 h) S(g2 h) S(g1 h) is order 4
_YOSHIDA = (1.0 / (2.0 - 2.0 ** (1.0 / 3.0)), 1.0 - 2.0 / (2.0 - 2.0 ** (1.0 / 3.0)))

# far beyond any useful resolution (RKMK4 is at round-off by ~1e3 steps); also bounds memory and time
MAX_STEPS = 1_000_000

class IntegratorInputError(ValueError):
    """Unknown integrator name or bad step count."""


def check_integrator(name: str, steps) -> tuple[str, int]:
    """Validate an integrator name and a step count (an integer >= 1)."""
    if name not in INTEGRATORS:
        raise IntegratorInputError(f'integrator: unknown name {excerpt(name)} (expected one of {list(INTEGRATORS)})')
    try:
        n = int(steps)
        ok = float(steps) == n
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok or n < 1:
        raise IntegratorInputError(f'steps: must be an integer >= 1, got {excerpt(steps)}')
    if n > MAX_STEPS:
        raise IntegratorInputError(f'steps: at most {MAX_STEPS}, got {excerpt(steps)}')
    return name, n


# ---- kernels: auv_msgs_py.se3's component-major ones (vectors (3, B), matrices (3, 3, B), costates (6, B))

_exp_cm = se3_cm.exp_cm
_coad_cm = se3_cm.coadjoint_cm
_bracket_cm = se3_cm.bracket_cm
_advance = se3_cm.compose_cm          # g <- g F: p += R t, R <- R E
_exp_parts = se3_cm.exp_parts
_coadjoint = se3_cm.coadjoint_parts


def _dexpinv_neg(u, f):
    """``f + [u, f]/2 + [u, [u, f]]/12`` (``dexp^-1_{-u} f`` to third order), twists ``(6, B)``."""
    a1 = _bracket_cm(u, f)
    return f + 0.5 * a1 + _bracket_cm(u, a1) / 12.0


def _step_paper(R, p, mu, cinv, h):
    xi = mu * cinv
    L = (xi * mu).sum(axis=0)                    # 2 H = sum c u^2
    hx = h * xi
    E, t = _exp_cm(hx[:3], hx[3:])
    R, p = _advance(R, p, E, t)
    return R, p, _coad_cm(E, t, mu), h * L


def _stage(mu, cinv, u):
    E, t = _exp_cm(u[:3], u[3:])
    m = _coad_cm(E, t, mu)
    f = m * cinv
    return _dexpinv_neg(u, f), (f * m).sum(axis=0)


def _step_rkmk4(R, p, mu, cinv, h):
    k1 = mu * cinv
    L1 = (k1 * mu).sum(axis=0)
    k2, L2 = _stage(mu, cinv, (0.5 * h) * k1)
    k3, L3 = _stage(mu, cinv, (0.5 * h) * k2)
    k4, L4 = _stage(mu, cinv, h * k3)
    v = (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
    E, t = _exp_cm(v[:3], v[3:])
    R, p = _advance(R, p, E, t)
    return R, p, _coad_cm(E, t, mu), (h / 6.0) * (L1 + 2.0 * (L2 + L3) + L4)


def _split_surge(R, p, mu, cinv, tau):
    """Exact flow of ``H1 = mu_u^2 / (2 c_u)`` for ``tau``: a surge ``u = mu_u / c_u`` (pure translation)."""
    d = tau * cinv[0] * mu[0]
    t = np.zeros_like(mu[:3])
    t[0] = d
    p = p + R[:, 0] * d
    mw = mu[3:] + np.array([mu[1] * 0.0, mu[2] * d, -mu[1] * d])      # mu_w + mu_v x (d, 0, 0)
    return R, p, np.concatenate([mu[:3], mw]), tau * cinv[0] * mu[0] * mu[0]


def _split_turn(R, p, mu, cinv, tau):
    """Exact flow of ``H2 = (mu_q^2 + mu_r^2) / (2 c)`` (``c_q = c_r = c``) for ``tau``: the body rate
    ``(0, q, r)`` turns about body x at ``k = mu_p / c``, so ``R(tau) = exp(tau (w0 + k e_x)) Rx(-k tau)``
    (the rotation loop of :func:`starts.rotation_loops`); ``mu <- Ad_F^T mu`` for that rotation."""
    ci = cinv[4]
    z = np.zeros_like(mu[0])
    k = ci * mu[3]
    w = np.array([tau * k, tau * ci * mu[4], tau * ci * mu[5]])
    E1, _ = _exp_cm(np.zeros_like(w), w)
    E2, _ = _exp_cm(np.zeros_like(w), np.array([-tau * k, z, z]))
    E = (E1[:, :, None, :] * E2[None]).sum(axis=1)
    t = np.zeros_like(w)
    R, p = _advance(R, p, E, t)
    return R, p, _coad_cm(E, t, mu), tau * ci * (mu[4] * mu[4] + mu[5] * mu[5])


def _strang(R, p, mu, cinv, tau):
    R, p, mu, j1 = _split_surge(R, p, mu, cinv, 0.5 * tau)
    R, p, mu, j2 = _split_turn(R, p, mu, cinv, tau)
    R, p, mu, j3 = _split_surge(R, p, mu, cinv, 0.5 * tau)
    return R, p, mu, j1 + j2 + j3


def _step_split4(R, p, mu, cinv, h):
    """``'split4'``: a Lie-Poisson splitting of ``H = H1 + H2`` (surge / pitch-yaw with ``c_q = c_r``),
    each part's exact flow, Strang-composed and made order 4 by Yoshida's triple jump.  Every substep
    is an exact coadjoint motion (``m`` conserved) of a Hamiltonian invariant under rotations about
    body x, so the roll costate ``mu_p`` (that symmetry's Noether momentum, constant along exact
    extremals) is conserved to round-off; RKMK4 lets it drift by O(h^4), which is the residual floor
    of goals symmetric about body x.  Cost: ``sum_i tau_i 2 H_i`` over the substeps (order 4)."""
    g1, g2 = _YOSHIDA
    R, p, mu, ja = _strang(R, p, mu, cinv, g1 * h)
    R, p, mu, jb = _strang(R, p, mu, cinv, g2 * h)
    R, p, mu, jc = _strang(R, p, mu, cinv, g1 * h)
    return R, p, mu, ja + jb + jc


_STEPS = {'paper': _step_paper, 'rkmk4': _step_rkmk4, 'split4': _step_split4}


def split_applies(cinv) -> bool:
    """``'split4'`` integrates only the underactuated Hamiltonian with ``c_q = c_r`` (surge, pitch, yaw)."""
    c = np.asarray(cinv, dtype=float).reshape(-1, 6)
    return bool(np.all(c[:, 1:4] == 0.0) and np.all(c[:, 4] == c[:, 5]))


def _cm_inputs(mu, cinv, h):
    mu = np.asarray(mu, dtype=float).reshape(-1, 6).T.copy()
    cinv = np.asarray(cinv, dtype=float)
    cinv = cinv[:, None] if cinv.ndim == 1 else cinv.T
    if h is not None and np.ndim(h):
        h = np.asarray(h, dtype=float).reshape(-1)
    return mu, cinv, h


def propagate(mu0: np.ndarray, cinv: np.ndarray, steps: int, integrator: str = 'rkmk4',
              record: bool = False, h=None):
    """Integrate the extremal from ``g(0) = I`` over ``s in [0, 1]`` for a batch of costates.

    ``mu0 (B, 6)`` initial costates (body frame at the start), ``cinv (6,)`` or ``(B, 6)``
    inverse weights (see :func:`extremals.inverse_weights`), ``steps`` N; step size ``h = 1/N``
    unless ``h`` (scalar or ``(B,)``, per trajectory) is given, in which case each trajectory
    covers ``N h`` of virtual time.  Left invariance: the trajectory from ``g0`` is ``g0`` times
    this one.

    Returns ``(R (B,3,3), p (B,3), mu (B,6), J (B,))`` at the end; with ``record=True`` the node
    arrays ``R (N+1,B,3,3)``, ``p (N+1,B,3)``, ``mu (N+1,B,6)`` and ``J`` instead.
    """
    step = _STEPS[integrator]
    mu, cinv, h = _cm_inputs(mu0, cinv, 1.0 / steps if h is None else h)
    B = mu.shape[1]
    R = np.zeros((3, 3, B))
    R[0, 0] = R[1, 1] = R[2, 2] = 1.0
    p = np.zeros((3, B))
    J = np.zeros(B)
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
        return (np.moveaxis(np.stack(Rs), -1, 1), np.swapaxes(np.stack(ps), 1, 2),
                np.swapaxes(np.stack(mus), 1, 2), J)
    return np.moveaxis(R, -1, 0), p.T, mu.T, J


def substep(R, p, mu, cinv, h, integrator: str):
    """One step of ``integrator`` of size ``h`` (scalar, ``(B,)`` or ``(B, 1)``) from node states
    ``R (B,3,3), p (B,3), mu (B,6)``.

    This is the scheme's own continuous extension: with ``h`` a fraction of the step it gives the
    state inside a step, and at the full step it reproduces the next node exactly.
    """
    mu_c, cinv_c, h_c = _cm_inputs(mu, cinv, h)
    Rc = np.moveaxis(np.asarray(R, dtype=float), 0, -1)
    pc = np.asarray(p, dtype=float).T
    Rn, pn, mun, _ = _STEPS[integrator](Rc, pc, mu_c, cinv_c, h_c)
    return np.moveaxis(Rn, -1, 0), pn.T, mun.T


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
        from . import kernels
        from .flow_kernels import conservation
        if kernels.ready() and self.g.dtype == np.float64 and self.mu.dtype == np.float64:
            e, cd, md = conservation(np.ascontiguousarray(self.g), np.ascontiguousarray(self.mu),
                                     np.ascontiguousarray(self.cinv, dtype=float))
            return {'energy_drift': float(e), 'casimir_drift': float(cd), 'momentum_drift': float(md)}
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
