"""Goals symmetric, or nearly symmetric, about body x (underactuated, ``c_q = c_r``).

A goal ``D0 = (Rx(phi), (L, 0, 0))`` commutes with every rotation ``Rx(a)``, and with ``c_q = c_r`` the
cost is invariant under conjugation by it: every extremal ``g(s)`` to ``D0`` comes with the orbit
``Rx(a) g(s) Rx(-a)`` of extremals of the same cost, and the roll costate ``mu_p`` (that symmetry's
Noether momentum) is constant along each (``'split4'`` conserves it exactly; see :mod:`integrators`).

* Exactly symmetric goals (:func:`solve_symmetric`): the starts of :func:`starts.symmetric_starts`,
  Levenberg-Marquardt at 2 steps per segment (stopped when it stalls), then, for the cheapest few
  families, at the full step count and, where it stalls, :func:`multiple_shooting.refine_valley`
  with the orbit as a zero-step direction.  Measured on 20 m + 179 deg roll: most starts reach the
  extremal of cost 575.99 (two half-turns in the middle of the run, whose position along the run is
  an exponentially soft direction: singular value 4e-8) and stall at residuals 1e-3..1e-6; the
  planner used to go on to 64 and 128 segments and return the end-turn family, 785.43, after 7 s.
* Nearly symmetric goals ``D = D0 exp(delta)`` (:func:`orbit_seeds`): the orbit is broken at first
  order, and the extremals of ``D`` near it sit where ``a -> J(D0) + 2 <mu_a(1), delta>`` is
  stationary (``mu_a(1) = (Rx(a) mu_v(1), Rx(a) mu_w(1))``, the terminal costate of the rotated
  extremal: the value function's gradient), i.e. ``c + A cos a + B sin a``: its minimum and maximum
  in closed form.  The rotated symmetric extremal at that ``a`` is a start within O(|delta|) of the
  solution, which converges in 10-25 iterations (measured: 10 m + 30 deg roll with 0.05 deg of
  pitch, 1 cm of sway, 1 deg, 5 deg of pitch).  From twelve seeds on the orbit at other angles the
  earlier code needed 300-800 iterations (the orbit's curvature in the unknowns limits the steps
  along it), and the general starts reached costlier families (152.0 and 337.6 against 122.14).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from auv_msgs_py import se3

from .multiple_shooting import refine_valley, solve_multiple
from .starts import joint_times, stiffness, symmetric_starts

__all__ = ['Solution', 'symmetric_part', 'solve_symmetric', 'orbit_seeds', 'rotate_about_x']

# coarse-pass candidates: residual below this (converged or stalled on a soft direction)
_CANDIDATE_RESIDUAL = 1e-2
# coarse extremals whose orbit invariants agree to this (relative) are one
_FAMILY_RTOL = 1e-3
# after a first converged extremal, refine the other candidates whose coarse cost is within this
# fraction of it (a stalled coarse cost is up to ~2e-3 above its extremal's: 576.94 -> 576.01)
_FAMILY_BAND = 5e-3
# refine_valley only from residuals below this (further away its local model does not hold)
_VALLEY_RESIDUAL = 1e-3
# ... and, once an extremal has converged, only for stalled points that may be cheaper: a stalled
# point's cost is within ~0.1 |r| (relative) of its extremal's (20 m + 179 deg roll, 256 steps: 575.99315
# at |r| = 2.6e-6 -> 575.993149; 576.00023 at 7.9e-6 -> 576.00040; 575.9989 at 3.9e-4 -> 575.9975;
# 576.0318 at 6.7e-4 -> 576.0014: 0.006 |r| to 0.08 |r|)
_VALLEY_MARGIN = 0.1


def _orbit_invariants(m: np.ndarray) -> np.ndarray:
    """Functions of ``m`` unchanged by rotations about x (:func:`rotate_about_x`)."""
    v, w = m[:3], m[3:]
    return np.array([v[0], w[0], math.hypot(v[1], v[2]), math.hypot(w[1], w[2]), v[1] * w[1] + v[2] * w[2],
                     v[1] * w[2] - v[2] * w[1]])


@dataclass
class Solution:
    """One refined extremal of the multiple-shooting system."""

    name: str
    m: np.ndarray            # (6,) spatial momentum (start frame)
    joints: np.ndarray       # (K+1, 4, 4)
    cost: float
    residual: float
    converged: bool
    s_j: np.ndarray
    n: int                   # steps per segment
    integrator: str
    iterations: int


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def symmetric_part(D: np.ndarray):
    """``(D0, delta, eps)``: the goal symmetric about body x nearest to ``D`` (the twist angle of ``R``
    about x, the x component of the translation), ``delta = log(D0^-1 D)`` and its size
    ``eps = |delta_w| + |delta_v| / (1 + |L|)``."""
    R = D[:3, :3]
    phi = math.atan2(R[2, 1] - R[1, 2], R[1, 1] + R[2, 2])
    D0 = np.eye(4)
    D0[:3, :3] = _rx(phi)
    D0[0, 3] = D[0, 3]
    delta = se3.log(se3.inverse(D0) @ D)
    eps = float(np.linalg.norm(delta[3:]) + np.linalg.norm(delta[:3]) / (1.0 + abs(float(D[0, 3]))))
    return D0, delta, eps


def rotate_about_x(m: np.ndarray, joints: np.ndarray, a: float):
    """The extremal rotated about body x by ``a``: ``(Rx(a) m_v, Rx(a) m_w)``, ``Rx(a) g_j Rx(-a)``."""
    Rx = _rx(a)
    g = np.eye(4)
    g[:3, :3] = Rx
    return np.concatenate([Rx @ m[:3], Rx @ m[3:]]), g[None] @ joints @ g.T[None]


def solve_symmetric(D0: np.ndarray, c: np.ndarray, cinv: np.ndarray, K: int, n: int, graded: bool, tol: float,
                    deadline=None, cancel=None, max_families: int = 4, below: float | None = None) -> list[Solution]:
    """Extremals to the symmetric goal ``D0`` with ``'split4'`` on ``K`` segments of ``n`` steps:
    the converged ones, cheapest first (module doc).  ``below``: refine only the coarse extremals
    cheaper than this (a search for a cheaper family than one in hand)."""
    kw = {'deadline': deadline, 'cancel': cancel}
    lam = stiffness(D0, c, 'underactuated')
    s_j = joint_times(K, lam, graded=graded)
    names, m0, G0 = symmetric_starts(D0, c, s_j)
    res = solve_multiple(m0, G0, cinv, min(n, 2), 'split4', s_j, tol=1e-7, max_iter=60, patience=None,
                         stall=10, **kw)
    cand = [int(i) for i in np.argsort(res.cost) if res.residual_norm[i] <= _CANDIDATE_RESIDUAL
            and np.isfinite(res.cost[i]) and (below is None or res.cost[i] < below)]
    out: list[Solution] = []
    seen: list[np.ndarray] = []
    for i in cand:
        if len(seen) >= max_families:
            break
        if out and res.cost[i] > out[0].cost * (1.0 + _FAMILY_BAND):
            break
        f = _orbit_invariants(res.m[i])
        if any(np.linalg.norm(f - g) <= _FAMILY_RTOL * (1.0 + np.linalg.norm(g)) for g in seen):
            continue                  # the same coarse extremal (up to a rotation about x) as one refined
        seen.append(f)
        fine = solve_multiple(res.m[i][None], res.joints[i][None], cinv, n, 'split4', s_j, tol=tol, max_iter=30,
                              patience=None, stall=6, **kw)
        m, G, its = fine.m[0], fine.joints[0], int(res.iterations[i] + fine.iterations[0])
        cost, nrm, conv = float(fine.cost[0]), float(fine.residual_norm[0]), bool(fine.converged[0])
        # a stalled point's cost is within ~1e-5 of its extremal's: once one has converged, finish
        # only those that may be cheaper
        cheaper = not out or cost < out[0].cost * (1.0 + 1e-6 + _VALLEY_MARGIN * nrm)
        if not conv and nrm <= _VALLEY_RESIDUAL and cheaper:
            v = refine_valley(m, G, cinv, n, 'split4', s_j, tol=tol, max_iter=40, symmetric_x=True, **kw)
            m, G, its = v.m[0], v.joints[0], its + int(v.iterations[0])
            cost, nrm, conv = float(v.cost[0]), float(v.residual_norm[0]), bool(v.converged[0])
        if conv:
            out.append(Solution(names[i], m, G, cost, nrm, conv, s_j, n, 'split4', its))
            out.sort(key=lambda x: x.cost)
    out.sort(key=lambda x: x.cost)
    return out


def orbit_seeds(sol: Solution, D0: np.ndarray, D: np.ndarray):
    """Starts for the nearly symmetric goal ``D`` from a symmetric extremal to ``D0``: the extremal
    rotated about x to the minimum and to the maximum of the first-order cost change (module doc),
    ``(names, m (2, 6), joints (2, K+1, 4, 4))``."""
    delta = se3.log(se3.inverse(D0) @ D)
    mu1 = se3.Ad(D0).T @ sol.m                   # terminal costate (body frame at the goal)

    def dJ(a):
        Rx = _rx(a)
        return 2.0 * float(np.concatenate([Rx @ mu1[:3], Rx @ mu1[3:]]) @ delta)

    c0 = 0.5 * (dJ(0.0) + dJ(math.pi))
    A, B = 0.5 * (dJ(0.0) - dJ(math.pi)), dJ(0.5 * math.pi) - c0
    a_min = math.atan2(-B, -A)
    names, ms, Gs = [], [], []
    for tag, a in (('min', a_min), ('max', a_min + math.pi)):
        m, G = rotate_about_x(sol.m, sol.joints, a)
        G[0], G[-1] = np.eye(4), D
        names.append(f'{sol.name}-orbit-{tag}')
        ms.append(m)
        Gs.append(G)
    return names, np.array(ms), np.array(Gs)
