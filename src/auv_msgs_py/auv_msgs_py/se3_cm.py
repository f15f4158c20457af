"""Component-major batched SE(3) kernels: the batch axis last, for the planner's Lie group integrators.

Vectors ``(3, B)``, matrices ``(3, 3, B)``, costates / twists ``(6, B)``: the exponential, the coadjoint
(costate) update, the Lie bracket and the group product on components with explicit cross products, plus
their row-major wrappers ``exp_parts`` / ``coadjoint_parts``.  Same closed forms as
:func:`auv_msgs_py.se3.exp` and :func:`auv_msgs_py.se3.coadjoint` (without the Newton-Schulz polish).
"""

from __future__ import annotations

import numpy as np

__all__ = ['cross_cm', 'exp_cm', 'coadjoint_cm', 'bracket_cm', 'compose_cm', 'exp_parts', 'coadjoint_parts']


# ---- component-major batched kernels --------------------------------------------------------------------
# Vectors ``(3, B)``, matrices ``(3, 3, B)``, costates / twists ``(6, B)`` (batch axis last).  Used by the
# planner's Lie group integrators, which advance (starts) x (segments) x 7 trajectories at once: numpy's
# batched 3x3 matmul costs ~40 ns per product, several times an elementwise update, so these work on
# components with explicit cross products.  Same closed forms as ``se3.exp`` and ``se3.coadjoint``
# (without the Newton-Schulz polish; tests/test_planner_integrators.py checks them equal to 1e-14).
# Below this angle the exponential's coefficients use their series (the closed forms lose nothing that
# matters above it: (t - sin t)/t^3 loses digits as t -> 0 but multiplies W^2 = O(t^2)).
_CM_SERIES_THETA = 1e-4


def cross_cm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of component-major vectors ``a, b (3, B) -> (3, B)``."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def exp_cm(v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``exp(hat(v, w)) = [[E, t], [0, 1]]`` component-major: ``v, w (3, B) -> E (3, 3, B), t (3, B)``.

    ``E = cos(th) I + (sin th / th) W + ((1 - cos th) / th^2) w w^T`` (Rodrigues), ``t = V v`` with
    ``V = I + ((1 - cos th) / th^2) W + ((th - sin th) / th^3) W^2`` (MATH.md), ``th = |w|``.
    """
    th2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    th = np.sqrt(th2)
    small = th < _CM_SERIES_THETA
    if small.any():
        t_ = np.where(small, 1.0, th)
        s = np.sin(t_)
        A = np.where(small, 1.0 - th2 / 6.0, s / t_)
        B = np.where(small, 0.5 - th2 / 24.0, 2.0 * (np.sin(0.5 * t_) / t_) ** 2)
        C = np.where(small, 1.0 / 6.0 - th2 / 120.0, (t_ - s) / (t_ * t_ * t_))
    else:
        s = np.sin(th)
        A = s / th
        B = 2.0 * (np.sin(0.5 * th) / th) ** 2
        C = (th - s) / (th2 * th)
    wxv = cross_cm(w, v)
    t = v + B * wxv + C * cross_cm(w, wxv)
    # E = cos(t) I + A W + B w w^T  (W^2 = w w^T - t^2 I)
    E = (B * w)[:, None, :] * w[None, :, :]
    c = 1.0 - B * th2
    Aw = A * w
    E[0, 0] += c
    E[1, 1] += c
    E[2, 2] += c
    E[0, 1] -= Aw[2]
    E[0, 2] += Aw[1]
    E[1, 0] += Aw[2]
    E[1, 2] -= Aw[0]
    E[2, 0] -= Aw[1]
    E[2, 1] += Aw[0]
    return E, t


def coadjoint_cm(E: np.ndarray, t: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """``Ad_F^T mu = (E^T mu_v, E^T (mu_w + mu_v x t))`` for ``F = [[E, t], [0, 1]]``, component-major:
    ``E (3, 3, B), t (3, B), mu (6, B) -> (6, B)`` (the costate update of paper (13))."""
    X = np.concatenate([mu[:3], mu[3:] + cross_cm(mu[:3], t)]).reshape(2, 3, 1, -1)
    return (E[None] * X).sum(axis=1).reshape(6, -1)


def bracket_cm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Lie bracket ``[a, b] = ad_a b = (w_a x v_b + v_a x w_b, w_a x w_b)`` of twists ``(6, B)``."""
    return np.concatenate([cross_cm(a[3:], b[:3]) + cross_cm(a[:3], b[3:]), cross_cm(a[3:], b[3:])])


def compose_cm(R: np.ndarray, p: np.ndarray, E: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``[[R, p], [0, 1]] [[E, t], [0, 1]]`` component-major: ``(R E, p + R t)``, ``R, E (3, 3, B)``,
    ``p, t (3, B)``."""
    p = p + (R * t[None]).sum(axis=1)
    R = (R[:, :, None, :] * E[None]).sum(axis=1)
    return R, p


def exp_parts(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row-major :func:`exp_cm`: ``xi (B, 6) -> E (B, 3, 3), t (B, 3)`` (``exp(hat(xi))`` unpacked)."""
    xi = np.asarray(xi, dtype=float).T
    E, t = exp_cm(xi[:3], xi[3:])
    return np.moveaxis(E, -1, 0), t.T


def coadjoint_parts(E: np.ndarray, t: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Row-major :func:`coadjoint_cm`: ``E (B, 3, 3), t (B, 3), mu (B, 6) -> Ad_F^T mu (B, 6)``."""
    return coadjoint_cm(np.moveaxis(E, 0, -1), t.T, np.asarray(mu, dtype=float).T).T
