"""Fully actuated, isotropic weights ``(a, a, a, b, b, b)``: the product-metric optimum in closed form,
refined on the discrete extremal by single shooting with the continuous Jacobian (:func:`solve_isotropic`)."""

from __future__ import annotations

import math

import numpy as np

from auv_msgs_py import se3

from . import kernels
from .flow_kernels import INTEGRATOR_IDS, flow
from .integrators import propagate
from .plan_assembly import plan_from
from .plan_result import Plan
from .symmetric import Solution

__all__ = ['solve_isotropic']


def _rodrigues(w: np.ndarray) -> np.ndarray:
    """``exp(w^)`` (3, 3), plainly (a chord step's Jacobian needs no round-off polish)."""
    th2 = float(w @ w)
    W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th2 < 1e-8:
        A, B = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        A, B = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    return np.eye(3) + A * W + B * (W @ W)


def _so3_jr_inv(w: np.ndarray) -> np.ndarray:
    """Inverse right Jacobian of SO(3)'s exponential: ``exp(w + Jr^-1(w) d) = exp(w) exp(d)`` to first order."""
    th2 = float(w @ w)
    W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th2 < 1e-8:
        k = 1.0 / 12.0 + th2 / 720.0
    else:
        th = math.sqrt(th2)
        k = 1.0 / th2 - (1.0 + math.cos(th)) / (2.0 * th * math.sin(th))
    return np.eye(3) + 0.5 * W + k * (W @ W)


def _endpoint(m, cinv, steps, integrator):
    """``g(1)`` (4, 4) and the cost of the discrete extremal from ``g = I`` with costate ``m``, one segment."""
    if kernels.AVAILABLE and kernels.ready():
        R, p, mu = np.empty((3, 3)), np.empty(3), np.empty(6)
        J = flow(np.ascontiguousarray(m, dtype=float), cinv, 1.0 / steps, steps,
                 INTEGRATOR_IDS[integrator], R, p, mu)
    else:
        Rb, pb, _, Jb = propagate(np.asarray(m, dtype=float)[None], cinv, steps, integrator)
        R, p, J = Rb[0], pb[0], Jb[0]
    g = np.eye(4)
    g[:3, :3], g[:3, 3] = R, p
    return g, float(J)


def solve_isotropic(g0, gd, D, c, cinv, actuation, integrator, steps, tol, t_start, max_iter=8) -> Plan | None:
    """Fully actuated with isotropic weights ``(a, a, a, b, b, b)``: the product-metric optimum in
    closed form, refined on the discrete extremal by single shooting with the continuous Jacobian.

    The continuous extremal from ``m = (m_v, m_w)`` ends at ``(exp(m_w / b), m_v / a)`` (``mu_w`` is
    constant and the world velocity ``R mu_v / a`` too, MATH.md), so the end residual's Jacobian is
    ``diag(R1^T / a, Jr(m_w / b) / b)``, within the scheme's O(h^4) of the discrete one: each chord step
    gains ~8 digits, and the closed-form start (residual ~1e-8, the discretisation error) converges in
    1-2 steps of one segment flow each.  (It was 4 segments and a chord iteration with a 4x coarser
    Jacobian: 0.7-1.3 ms a plan, measured, against ~0.3 ms.)  ``None`` if it does not converge."""
    a, b = float(c[0]), float(c[3])
    w = se3.so3_log(D[:3, :3])
    m = np.concatenate([a * D[:3, 3], b * w])
    Dinv = se3.inverse(D)
    its = 0
    for _ in range(max_iter + 1):
        g1, J = _endpoint(m, cinv, steps, integrator)
        r = se3.log(Dinv @ g1)
        nrm = float(math.sqrt(float(r @ r)))
        if not math.isfinite(nrm):
            return None
        if nrm <= tol:
            break
        if its == max_iter:
            return None
        its += 1
        wm = m[3:] / b
        m = m - np.concatenate([a * (_rodrigues(wm) @ r[:3]), b * (_so3_jr_inv(wm) @ r[3:])])
    sol = Solution('full', m, np.stack([np.eye(4), D]), J, nrm, True, np.array([0.0, 1.0]), steps, integrator, its)
    return plan_from(g0, gd, c, cinv, actuation, sol, t_start,
                     [{'start': 'full', 'cost': J, 'converged': True}], 1)
