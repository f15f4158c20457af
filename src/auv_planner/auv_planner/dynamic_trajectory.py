"""The dynamic stage's result: the collocation solution as a trajectory the controller consumes
(:class:`DynamicTrajectory`), its feasibility residual between the collocation points, and
:class:`DynamicResult` (the trajectory with the solver's report)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from auv_msgs_py import se3

from .collocation import ACTUATED, lagrange_basis
from .time_law import SampledPath

__all__ = ['DynamicTrajectory', 'DynamicResult', 'feasibility_residual']


class DynamicTrajectory(SampledPath):
    """The dynamic plan as the controller consumes it (``auv_planner.reference.Trajectory``).

    ``sample(t)``: the collocation polynomials of the solution (the Lagrange basis on the Radau points
    of each interval) give ``r``, ``q`` (normalised) and ``nu``; ``V*' = M^-1 (tau* + N(V*, eta*) + d0)``,
    the model's own acceleration under the planned force and the steady disturbance it was planned for
    (``steady_disturbance``, zero by default), so that the outer loop's feed-forward ``M V*' - N(V*, eta*)
    - d_hat`` is ``tau*`` with ``Y = Z = K = 0`` exactly where the observer's estimate is ``d0``.  Before 0:
    the start at rest; after ``T_f``: the end pose at rest.  Attributes as :class:`time_law.Trajectory` (``T_f``,
    ``time_law = 'dynamic'``, ``margin``, ``tau_limit``, ``tau_peak``, ``tau_unactuated_peak`` (zero:
    the plan asks for no Y, Z, K), ``feasible``, ``actuated``) plus ``feasibility_residual`` (see
    :func:`feasibility_residual`).
    """

    time_law = 'dynamic'
    rho = None

    def __init__(self, model, limits, margin, T, tau_c, nodes, coll, steady_disturbance=None):
        self.model = model
        self.steady_disturbance = (np.zeros(6) if steady_disturbance is None
                                   else np.asarray(steady_disturbance, dtype=float).copy())
        self.limits = limits
        self.margin = float(margin)
        self.actuated = np.asarray(limits.actuated, dtype=bool)
        self.tau_limit = np.where(self.actuated, self.margin * np.asarray(limits.tau_max, dtype=float), 0.0)
        self.T_f = float(T)
        self.n = nodes.shape[0] - 1
        self.h = self.T_f / self.n
        self._tau = np.asarray(tau_c)
        # (n, d + 1, 16): the states at the interval's start and its collocation points
        self._pts = np.concatenate([nodes[:-1, None, :], coll], axis=1)
        self._end = nodes[-1]
        self.g_start = self._pose(nodes[:1])[0]
        self.g_end = self._pose(nodes[-1:])[0]
        self.feasible = True
        tt = np.linspace(0.0, self.T_f, 8 * self.n + 1)
        tau = self.tau_star(tt)
        self.tau_peak = np.max(np.abs(tau), axis=0)
        self.tau_unactuated_peak = np.where(self.actuated, 0.0, self.tau_peak)

    @staticmethod
    def _pose(states):
        q = states[:, 3:7] / np.linalg.norm(states[:, 3:7], axis=1, keepdims=True)
        g = np.zeros((len(states), 4, 4))
        g[:, :3, :3] = se3.quat_to_rotmat(q)
        g[:, :3, 3] = states[:, :3]
        g[:, 3, 3] = 1.0
        return g

    def states(self, t, derivative=False):
        """Interpolated states ``(len(t), 16)`` for ``t`` in ``[0, T_f]`` (and their time derivative)."""
        t = np.clip(np.asarray(t, dtype=float).reshape(-1), 0.0, self.T_f)
        k = np.minimum((t / self.h).astype(int), self.n - 1)
        s = t / self.h - k
        L, dL = lagrange_basis(self._tau, s)
        pts = self._pts[k]                               # (K, d + 1, 16)
        x = np.einsum('kj,kjs->ks', L, pts)
        if not derivative:
            return x
        return x, np.einsum('kj,kjs->ks', dL, pts) / self.h

    def sample_many(self, t):
        t = np.asarray(t, dtype=float).reshape(-1)
        if not np.all(np.isfinite(t)):
            raise ValueError(f't: must be finite, got {t[~np.isfinite(t)][:3].tolist()}')
        x = self.states(t)
        g = self._pose(x)
        V = x[:, 7:13].copy()
        tau = np.zeros((len(t), 6))
        tau[:, ACTUATED] = x[:, 13:16]
        Vd = self.model.nu_dot(V, g[:, :3, :3], tau + self.steady_disturbance)
        before, after = t < 0.0, t > self.T_f
        g[before], g[after] = self.g_start, self.g_end
        V[before | after] = 0.0
        Vd[before | after] = 0.0
        return g, V, Vd

    def tau_star(self, t):
        """The planned force ``(X, 0, 0, 0, M, N)`` at ``t`` (zero outside ``[0, T_f]`` but the hydrostatic
        balance is then the hold's business); (6,) or (K, 6)."""
        scalar = np.ndim(t) == 0
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        x = self.states(tt)
        tau = np.zeros((len(tt), 6))
        tau[:, ACTUATED] = x[:, 13:16]
        tau[(tt < 0.0) | (tt > self.T_f)] = 0.0
        return tau[0] if scalar else tau


def feasibility_residual(traj: DynamicTrajectory, per_interval: int = 16) -> dict:
    """How far the plan is from a trajectory of the model, between the collocation points.

    At ``per_interval`` points of each interval the inverse dynamics of the interpolated motion,
    ``tau_req = M nu_poly' - N(nu, eta)`` (``nu_poly'`` the derivative of the collocation polynomial),
    is compared with the planned force plus the steady disturbance: ``Y, Z, K`` should be zero
    (``max_unactuated`` [N, N m], the number ``auv-plan`` reports), ``X, M, N`` equal to ``tau*``
    (``max_actuated``).  Also the largest position defect ``|r' - R nu_v|`` [m/s] and the quaternion norm
    error.
    """
    t = np.linspace(0.0, traj.T_f, per_interval * traj.n + 1)
    x, dx = traj.states(t, derivative=True)
    g = traj._pose(x)
    R = g[:, :3, :3]
    req = traj.model.tau_required(x[:, 7:13], dx[:, 7:13], R)
    planned = np.zeros_like(req)
    planned[:, ACTUATED] = x[:, 13:16]
    err = req - planned - traj.steady_disturbance
    un = [1, 2, 3]
    kin = np.linalg.norm(dx[:, 0:3] - np.einsum('kij,kj->ki', R, x[:, 7:10]), axis=1)
    return {'max_unactuated': float(np.max(np.abs(err[:, un]))),
            'max_actuated': float(np.max(np.abs(err[:, list(ACTUATED)]))),
            'max_velocity_defect': float(np.max(kin)),
            'quaternion_norm_error': float(np.max(np.abs(np.linalg.norm(x[:, 3:7], axis=1) - 1.0)))}


@dataclass
class DynamicResult:
    """Outcome of :func:`solve_dynamic`: the trajectory, its cost (``effort``, the NLP objective),
    ``energy_J`` (actuator work ``int |X u| + |M q| + |N r| dt``), the solver's report, which guess won
    (``'kinematic'``/``'forward'``/``'loop'``), the horizons tried, the solve time and the feasibility residual."""

    trajectory: DynamicTrajectory
    effort: float
    energy_J: float
    guess: str
    iterations: int
    solve_time_s: float
    attempts: list = field(default_factory=list)
    residual: dict = field(default_factory=dict)
    reverse_fraction: float = 0.0
