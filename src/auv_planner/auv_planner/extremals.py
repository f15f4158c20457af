"""Pontryagin extremals of the kinematic optimal control problem on SE(3) (paper (8), (9)).

The problem (``docs/MATH.md``): minimise ``J = int_0^1 sum_i c_i u_i^2 ds`` subject to
``g' = g hat(xi)``, ``g(0) = g0``, ``g(1) = gd``, with ``xi = sum_{i in A} u_i e_i`` over the actuated
directions ``A`` (twist index order ``u v w p q r``):

* ``'underactuated'`` (the paper's vehicle): ``A = {u, q, r}`` (surge, pitch, yaw);
* ``'full'``: all six directions.

Costate ``mu = (mu_v, mu_w)`` in body coordinates.  Normal extremals:

* Hamiltonian ``H(mu) = 1/2 sum_{i in A} mu_i^2 / c_i``; along an extremal ``J = 2 H``;
* control law ``u_i = mu_i / c_i`` for ``i in A`` (``xi = dH/dmu``);
* Lie-Poisson equations ``mu' = ad_xi^T mu``: ``mu_v' = mu_v x w``, ``mu_w' = mu_w x w + mu_v x v``;
* ``xi'(s) = d2H/dmu2 mu'`` in closed form (used by the time law, paper (15)).

Conserved by the exact flow: ``H``, the Casimirs ``|mu_v|^2`` and ``mu_v . mu_w``, and the spatial
momentum ``m = Ad_{g^-1}^T mu``.

The inverse weights ``cinv`` (6,) (``1/c_i`` on actuated directions, 0 elsewhere) carry both the
weights and the actuation mode through the numerical code.
"""

from __future__ import annotations

import numpy as np

from auv_msgs_py import se3
from auv_msgs_py.inputs import excerpt

__all__ = [
    'ACTUATION_MODES', 'PAPER_BASIS_TO_NU', 'actuated_mask', 'check_weights', 'inverse_weights',
    'hamiltonian', 'control', 'lie_poisson', 'xi_prime', 'running_cost', 'spatial_momentum',
    'casimirs', 'closed_form_full', 'energy_weights', 'ExtremalInputError',
]

#: Actuated directions per mode, in twist order ``u v w p q r``.
ACTUATION_MODES = {
    'underactuated': np.array([True, False, False, False, True, True]),
    'full': np.ones(6, dtype=bool),
}

#: The paper's basis (4) ``B1..B6`` as twist indices: B1-B3 translations x, y, z; B4 = rotation
#: about body y (pitch, q), B5 = about body x (roll, p), B6 = about body z (yaw, r).  MATH.md.
PAPER_BASIS_TO_NU = (0, 1, 2, 4, 3, 5)


class ExtremalInputError(ValueError):
    """Bad weights or actuation name (names the field and the value)."""


def actuated_mask(actuation: str) -> np.ndarray:
    """Boolean mask (6,) of the actuated twist directions for ``'underactuated'`` or ``'full'``."""
    try:
        return ACTUATION_MODES[actuation].copy()
    except (KeyError, TypeError):
        raise ExtremalInputError(
            f'actuation: unknown mode {excerpt(actuation)} (expected one of {sorted(ACTUATION_MODES)})') from None


def check_weights(weights) -> np.ndarray:
    """Validate the cost weights ``c`` (6,) of paper (9): finite and strictly positive."""
    try:
        c = np.asarray(weights, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ExtremalInputError(f'weights: not a list of 6 numbers: {excerpt(weights)}') from None
    if c.shape != (6,):
        raise ExtremalInputError(f'weights: expected 6 values (c_u c_v c_w c_p c_q c_r), got {c.size}')
    if not np.all(np.isfinite(c)):
        raise ExtremalInputError(f'weights: must be finite, got {c.tolist()}')
    if np.any(c <= 0.0):
        raise ExtremalInputError(f'weights: must be > 0, got {c.tolist()}')
    return c


def inverse_weights(weights, actuation: str = 'underactuated') -> np.ndarray:
    """``cinv`` (6,): ``1 / c_i`` on the actuated directions, 0 on the others."""
    c = check_weights(weights)
    return np.where(actuated_mask(actuation), 1.0 / c, 0.0)


def hamiltonian(mu: np.ndarray, cinv: np.ndarray) -> np.ndarray:
    """``H = 1/2 sum_i cinv_i mu_i^2``; ``(..., 6) -> (...)`` (MATH.md, Pontryagin extremals)."""
    mu = np.asarray(mu, dtype=float)
    return 0.5 * np.sum(cinv * mu * mu, axis=-1)


def control(mu: np.ndarray, cinv: np.ndarray) -> np.ndarray:
    """Control law ``xi = dH/dmu``, i.e. ``u_i = mu_i / c_i`` on actuated directions; ``(..., 6)``."""
    return np.asarray(mu, dtype=float) * cinv


def lie_poisson(mu: np.ndarray, cinv: np.ndarray) -> np.ndarray:
    """Lie-Poisson vector field ``mu' = ad_xi^T mu`` with ``xi = dH/dmu``; ``(..., 6) -> (..., 6)``.

    ``mu_v' = mu_v x w``, ``mu_w' = mu_w x w + mu_v x v``.  (The wrong sign ``-ad^T`` would conserve
    ``H`` and the Casimirs too; only the spatial momentum and optimality catch it, see the tests.)
    """
    mu = np.asarray(mu, dtype=float)
    xi = mu * cinv
    v, w = xi[..., :3], xi[..., 3:]
    mv, mw = mu[..., :3], mu[..., 3:]
    return np.concatenate([np.cross(mv, w), np.cross(mw, w) + np.cross(mv, v)], axis=-1)


def xi_prime(mu: np.ndarray, cinv: np.ndarray) -> np.ndarray:
    """``xi'(s) = d2H/dmu2 mu' = cinv * ad_xi^T mu`` (closed form, used by paper (15)); ``(..., 6)``."""
    return cinv * lie_poisson(mu, cinv)


def running_cost(mu: np.ndarray, cinv: np.ndarray) -> np.ndarray:
    """Integrand of paper (9), ``sum_i c_i u_i^2 = 2 H(mu)`` on an extremal; ``(..., 6) -> (...)``."""
    return 2.0 * hamiltonian(mu, cinv)


def spatial_momentum(g: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Noether momentum ``m = Ad_{g^-1}^T mu`` (constant along exact extremals); ``(..., 6)``."""
    return se3.coadjoint(g, mu)


def casimirs(mu: np.ndarray) -> np.ndarray:
    """The two Casimirs of se(3)*, ``(|mu_v|^2, mu_v . mu_w)``; ``(..., 6) -> (..., 2)``."""
    mu = np.asarray(mu, dtype=float)
    mv, mw = mu[..., :3], mu[..., 3:]
    return np.stack([np.sum(mv * mv, axis=-1), np.sum(mv * mw, axis=-1)], axis=-1)


def closed_form_full(g0: np.ndarray, gd: np.ndarray, weights=(1.0,) * 6) -> tuple[np.ndarray, float]:
    """Initial costate and cost of the product-metric optimum on R^3 x SO(3).

    With weights ``(a, a, a, b, b, b)`` and all six directions actuated, the cost
    ``a |v|^2 + b |w|^2`` is the product metric: the optimum moves the origin on the straight line
    at constant world velocity ``dr = r_d - r_0`` and turns along the SO(3) geodesic with constant
    body rate ``w = log(R0^T Rd)``; ``J = a |dr|^2 + b theta^2`` (MATH.md; this is *not*
    ``exp(s log(g0^-1 gd))``).  The body velocity is ``v(s) = R(s)^T dr``, so
    ``mu(0) = (a R0^T dr, b w)``.  For other weights it is only a starting guess (the returned
    cost is then ``c_u |dr|^2 + c_p theta^2``, exact only in the isotropic case).

    Returns ``(mu0 (6,), J)``.
    """
    c = check_weights(weights)
    g0 = np.asarray(g0, dtype=float)
    gd = np.asarray(gd, dtype=float)
    R0 = g0[:3, :3]
    dr = gd[:3, 3] - g0[:3, 3]
    w = se3.so3_log(R0.T @ gd[:3, :3])
    mu0 = c * np.concatenate([R0.T @ dr, w])
    return mu0, float(c[0] * (dr @ dr) + c[3] * (w @ w))


def _max_det_diagonal(M: np.ndarray) -> np.ndarray:
    """The diagonal ``c > 0`` maximising ``sum log c_i`` subject to ``diag(c) <= M`` (Loewner order).

    Solved in the unit-free coordinates ``M~ = D^-1/2 M D^-1/2`` (``D = diag(M)``; the problem is
    invariant under that scaling) by a log-barrier method: maximise
    ``sum log c + log det(M~ - diag c) / t`` by damped Newton steps, ``t = 1, 10, ..., 1e13``.  At the
    barrier optimum ``1/c_i = [S^-1]_ii / t`` (``S = M~ - diag c``), so each ``c_i`` is within a
    relative ``1/t`` of its largest feasible value: every ``c_i`` is maximal to ~1e-13.
    """
    d = np.sqrt(np.diag(M))
    Mt = M / np.outer(d, d)
    n = len(d)
    c = np.full(n, 0.5 * float(np.linalg.eigvalsh(Mt)[0]))
    t = 1.0
    while t <= 1e13:
        for _ in range(60):
            S = Mt - np.diag(c)
            Si = np.linalg.inv(S)
            g = 1.0 / c - np.diag(Si) / t
            H = -np.diag(1.0 / c ** 2) - (Si * Si) / t
            step = -np.linalg.solve(H, g)
            dec = float(g @ step)              # Newton decrement^2 (>= 0: H is negative definite)
            f0 = np.sum(np.log(c)) + np.linalg.slogdet(S)[1] / t
            a = 1.0
            while a > 1e-12:                   # backtracking: stay strictly feasible, ascend
                cn = c + a * step
                if np.all(cn > 0.0):
                    sgn, ld = np.linalg.slogdet(Mt - np.diag(cn))
                    if sgn > 0.0 and np.linalg.eigvalsh(Mt - np.diag(cn))[0] > 0.0 \
                            and np.sum(np.log(cn)) + ld / t >= f0 + 0.25 * a * dec:
                        break
                a *= 0.5
            else:
                break
            c = cn
            if dec < 1e-20:
                break
        t *= 10.0
    return c * d * d


def energy_weights(M, actuation: str = 'underactuated') -> np.ndarray:
    """Cost weights of paper (10)-(11): the largest diagonal ``C`` with ``||V||_C <= ||V||_T``,
    ``||V||_T = V^T M V`` the kinetic-energy metric of the vehicle (rigid body plus added mass).

    "Largest" is not unique for a non-diagonal ``M`` (raising one ``c_i`` can force another down);
    the choice here maximises ``det C`` (``sum log c_i``) over ``C <= M``.  Why: it is the unique
    maximiser of a strictly concave function on a convex set, it does not depend on the units of
    the axes (scaling an axis scales its ``c_i`` and nothing else, unlike maximising ``trace C``,
    which adds kg to kg m^2), and at the optimum no ``c_i`` can grow without breaking ``C <= M``
    (each is maximal, to ~1e-13 relative).

    ``(10)`` needs ``||V||_C <= ||V||_T`` only for admissible twists: underactuated ``V`` lies in
    ``span{u, q, r}``, so there the condition is ``C_AA <= M_AA`` on that 3x3 block (larger weights
    than the 6x6 condition would allow); the unactuated entries (which do not enter the cost, since
    ``u_i = 0`` there) are those of the 6x6 solution.  Fully actuated: ``C <= M`` on all six axes.
    Returns ``c (6,)``, order ``u v w p q r``.
    """
    M = np.asarray(M, dtype=float)
    if M.shape != (6, 6) or not np.all(np.isfinite(M)) \
            or not np.allclose(M, M.T, rtol=0.0, atol=1e-9 * np.abs(M).max()):
        raise ExtremalInputError(f'M: expected a finite symmetric 6x6 mass matrix, got shape {M.shape}')
    if np.linalg.eigvalsh(0.5 * (M + M.T))[0] <= 0.0:
        raise ExtremalInputError('M: the mass matrix is not positive definite')
    M = 0.5 * (M + M.T)
    mask = actuated_mask(actuation)
    c = _max_det_diagonal(M)
    if not mask.all():
        idx = np.flatnonzero(mask)
        c[idx] = _max_det_diagonal(M[np.ix_(idx, idx)])
    return c
