"""Outer-loop tracking law, paper (22), with actuator saturation reported.

::

    tau = -k3 (nu - V_ref) + M V_ref_dot - N(nu, eta) - d_hat,      k3 > 1/2      (22)

(the paper's ``K`` in front of ``V*'`` is ``M``: ``docs/MATH.md``).  With the plant
``M nu' = tau + N + d`` the velocity error ``e = nu - V_ref`` obeys ``M e' = -k3 e + (d - d_hat)``, and
the paper's Lyapunov function ``<e, M e>`` decreases whenever ``(k3 - 1/2) |e|^2 > |d - d_hat|^2 / 2``
(Young's inequality): the error is ultimately bounded by the observer error.  That argument holds
for the fully actuated vehicle; in underactuated mode only the X, M, N rows are applied (the
saturation step zeroes the others), and the guidance layer (``guidance.py``) must feed the pose
error back through those rows.

``k3`` may be a scalar, a (6,) diagonal or a symmetric (6, 6) matrix, all eigenvalues > 1/2
[N s/m on the linear rows, N m s/rad on the angular rows].  The model (``M``, ``N``) is the
controller's own instance of ``auv_sim.remus100.Remus100`` (any object with ``.M`` (6, 6) and
``.N(nu, R)`` works), so a model mismatch against the plant is a test case.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auv_msgs_py.inputs import excerpt

from .observer import as_gain_matrix

__all__ = ['OuterLoop', 'OuterLoopOutput']


@dataclass(slots=True)
class OuterLoopOutput:
    """One evaluation of (22).

    ``tau_demand`` (6,): the law's value before saturation; ``tau`` (6,): the command after
    saturation (unactuated axes 0); ``saturated`` (6,) bool: the axes where a limit cut the demand
    (an unactuated axis counts only if it is not an axis at all, so it is never "saturated").
    """

    tau_demand: np.ndarray
    tau: np.ndarray
    saturated: np.ndarray


class OuterLoop:
    """Paper (22) with a model ``model`` (``.M``, ``.N(nu, R)``) and actuator limits.

    Parameters
    ----------
    model : object with ``M`` (6, 6) and ``N(nu, R) -> (6,)``
        The controller's vehicle model.
    k3 : float, (6,) or (6, 6)
        Velocity-error gain, symmetric with all eigenvalues > 1/2 (paper (22)-(23)).
    limits : object with ``saturate(tau) -> (tau_applied, saturated_mask)`` and ``actuated`` (6,), optional
        ``auv_sim.actuators.ActuatorLimits``; ``None`` means unlimited and fully actuated.
    """

    def __init__(self, model, k3, limits=None):
        M = np.asarray(getattr(model, 'M', None), dtype=float)
        if M.shape != (6, 6) or not callable(getattr(model, 'N', None)):
            raise ValueError(f'model must provide M (6x6) and N(nu, R), got {type(model).__name__}')
        self.model = model
        self.M = M
        self.k3 = as_gain_matrix(k3, 'k3', lower=0.5)
        self.limits = limits
        if limits is not None and not callable(getattr(limits, 'saturate', None)):
            raise ValueError(f'limits must provide saturate(tau), got {type(limits).__name__}')
        self._single = getattr(limits, 'saturate_single', None)
        self.diag_k3 = np.allclose(self.k3, np.diag(np.diag(self.k3)))
        self.k3_diag = np.diag(self.k3).copy()

    def command(self, nu: np.ndarray, R: np.ndarray, V_ref: np.ndarray, V_ref_dot: np.ndarray,
                d_hat: np.ndarray | None = None, N_value: np.ndarray | None = None,
                bias: np.ndarray | None = None) -> OuterLoopOutput:
        """Evaluate (22) and saturate.

        ``nu`` (6,) measured body twist; ``R`` (3, 3) attitude; ``V_ref``, ``V_ref_dot`` (6,) the
        velocity reference and its derivative; ``d_hat`` (6,) the observer's estimate (``None``:
        no observer, the ablation); ``N_value`` optionally the already evaluated ``N(nu, R)``;
        ``bias`` (6,) optionally added to the demand before saturation (the fading difference of a
        bumpless settings change, ``ControllerCore.continue_from``).
        """
        nu = np.asarray(nu, dtype=float)
        N_now = self.model.N(nu, R) if N_value is None else N_value
        e = nu - V_ref
        fb = self.k3_diag * e if self.diag_k3 else self.k3 @ e
        tau = -fb + self.M @ V_ref_dot - N_now
        if d_hat is not None:
            tau = tau - d_hat
        if bias is not None:
            tau = tau + bias
        if not np.isfinite(tau).all():
            raise FloatingPointError(f'outer loop produced a non-finite force {excerpt(tau)} (nu={excerpt(nu)}, '
                                     f'V_ref={excerpt(V_ref)})')
        if self.limits is None:
            return OuterLoopOutput(tau, tau.copy(), np.zeros(6, dtype=bool))
        if self._single is not None:
            applied, mask, _ = self._single(tau.tolist())       # float path, same clipping
            return OuterLoopOutput(tau, np.array(applied), np.array(mask))
        applied, mask = self.limits.saturate(tau)
        return OuterLoopOutput(tau, np.asarray(applied, dtype=float), np.asarray(mask, dtype=bool))
