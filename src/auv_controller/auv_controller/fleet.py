"""The controller core for many runs at once: observer, guidance, station keeping, outer loop on (N,) arrays.

For campaigns on one machine (``auv_bringup.fleet``).  :class:`ControllerStack` is built from one
scalar :class:`~auv_controller.core.ControllerCore` per run (so every parameter is the one the
scalar core derived: the observer's ``Phi``, the guidance and station-keeping settings, the trim
bounds) and :meth:`ControllerStack.step` is ``ControllerCore.step`` for all of them: the same
operations in the same order on arrays, the branches of the scalar laws taken per run by masks, and
every piece of state (warm starts, filters, the hold's state machine) advanced only for the runs whose
scalar counterpart would have advanced it.  The result of each run is the scalar core's, bit for bit
(``tests/test_fleet.py``); the scalar modules stay the reference.

Per run, by masks: the observer on or off and its hold (``foh``/``zoh``), the guidance law (``los``,
``paper``, ``pose-full``) and the hold law (station keeping or the guidance's own), so that the
ablation variants of a campaign share one stack; and every number (gains, guidance and hold
parameters, the controller's model, i.e. a model mismatch per run).  Shared by the runs of a stack
(:func:`structure_of`): the LOS law's crab and trim sources and hold mode, the station keeper's mode
setting, the feed-forward.  :func:`unsupported_core` says why a core cannot be stacked (e.g. the LOS
shuttle hold, a full ``k3`` matrix).
"""


from __future__ import annotations

import numpy as np

from .fleet_laws import LOSStack, StationStack, column, log_runs
from .guidance import FullPoseFeedback, PaperLiteral, UnderactuatedLOS

__all__ = ['ControllerStack', 'unsupported_core', 'structure_of', 'compatible']

def structure_of(core) -> tuple:
    """What the cores of one stack must share: ``(LOS law, station keeper, feed-forward)``, where the
    LOS part (crab and trim sources, hold mode, crab filter on) and the station part (mode setting,
    roll-neutral vehicle, blend and depth integral on, its loiter law) are None for a core without one."""
    g = core.guidance
    los = (g.crab, g.trim, g.hold_mode, g.crab_alpha < 1.0) if isinstance(g, UnderactuatedLOS) else None
    st = core.station
    station = None if st is None else (st.mode, st.roll_neutral, st.blend_time > 0.0, st.k_i > 0.0,
                                       (st.loiter.crab, st.loiter.trim, st.loiter.crab_alpha < 1.0))
    return los, station, core.step_average


def compatible(structures) -> bool:
    """Whether cores of these :func:`structure_of` can share a stack (the parts they have are equal)."""
    structures = list(structures)
    for i in range(2):
        parts = {x[i] for x in structures if x[i] is not None}
        if len(parts) > 1:
            return False
    return len({x[2] for x in structures}) == 1


def unsupported_core(core) -> str | None:
    """Why a scalar core cannot be stacked (None when it can)."""
    g = core.guidance
    if not isinstance(g, (UnderactuatedLOS, PaperLiteral, FullPoseFeedback)):
        return f'guidance {type(g).__name__} is not in the vectorised controller'
    if isinstance(g, UnderactuatedLOS) and g.hold_mode == 'shuttle':
        return "the LOS hold_mode 'shuttle' is not in the vectorised controller"
    if not core.outer.diag_k3:
        return 'a full (non-diagonal) k3 matrix is not in the vectorised controller'
    if core.limits is None:
        return 'unlimited actuation is not in the vectorised controller'
    if type(core.trajectory).__name__ == 'LatestSample':
        return 'a streamed reference is not in the vectorised controller'
    return None


class _ObserverStack:
    """``DisturbanceObserver.update`` (nominal step) for the runs that have an observer (``on``); ``foh`` and
    ``zoh`` per run.  The others get ``d_hat = 0`` (the core's ``np.zeros(6)``)."""

    def __init__(self, observers, n):
        ref = next(o for o in observers if o is not None)
        obs = [o if o is not None else ref for o in observers]
        self.on = np.array([o is not None for o in observers])
        self.zoh = np.array([o.hold == 'zoh' for o in obs])
        self.any_zoh, self.any_foh = bool(self.zoh.any()), bool((~self.zoh).any())
        self.Phi = np.stack([o.Phi for o in obs])
        self.I_minus_Phi = np.stack([o.I_minus_Phi for o in obs])
        self.K0M = np.stack([o.K0M for o in obs])
        self.M_over_dt = np.stack([o.M_over_dt for o in obs])
        self.d_hat = np.stack([o.d_hat0 for o in obs]).astype(float)
        self.q = None
        self.nu_prev = None
        self.N_prev = None
        self._on6 = self.on[:, None]
        self._zoh6 = self.zoh[:, None]

    @staticmethod
    def _mv(A, x):
        return np.matmul(A, x[:, :, None])[:, :, 0]

    def update(self, nu, N_now, tau_prev):
        K0M_nu = self._mv(self.K0M, nu)
        if self.nu_prev is None:
            self.q = self.d_hat - K0M_nu
        else:
            if self.any_foh:
                d_avg = self._mv(self.M_over_dt, nu - self.nu_prev) - 0.5 * (self.N_prev + N_now) - tau_prev
                d_foh = self._mv(self.Phi, self.d_hat) + self._mv(self.I_minus_Phi, d_avg)
                q_foh = d_foh - K0M_nu
            if self.any_zoh:
                u = self.N_prev + tau_prev + self._mv(self.K0M, self.nu_prev)
                q_zoh = self._mv(self.Phi, self.q) - self._mv(self.I_minus_Phi, u)
                d_zoh = q_zoh + K0M_nu
            if not self.any_zoh:
                self.d_hat, self.q = d_foh, q_foh
            elif not self.any_foh:
                self.d_hat, self.q = d_zoh, q_zoh
            else:
                self.d_hat = np.where(self._zoh6, d_zoh, d_foh)
                self.q = np.where(self._zoh6, q_zoh, q_foh)
        self.nu_prev = nu.copy()
        self.N_prev = N_now
        return np.where(self._on6, self.d_hat, 0.0)


class ControllerStack:
    """``ControllerCore.step`` for N runs (module docstring).

    ``cores``: one scalar :class:`~auv_controller.core.ControllerCore` per run (fresh, not stepped; their
    trajectories are not used: the references come to :meth:`step`), ``models``: an
    ``auv_sim.fleet.ModelStack`` of the cores' models (in the same order).
    """

    def __init__(self, cores: list, models):
        for c in cores:
            why = unsupported_core(c)
            if why:
                raise ValueError(why)
        if not compatible(structure_of(c) for c in cores):
            raise ValueError('the cores of one stack must share their LOS, station and feed-forward structure '
                             '(structure_of)')
        if len({c.config.dt for c in cores}) > 1:
            raise ValueError('the cores of one stack must share their control step')
        self.n = n = len(cores)
        c0 = cores[0]
        self.models = models
        self.dt = c0.config.dt
        self.step_average = c0.step_average
        self.obs_on = np.array([c.observer is not None for c in cores])
        self.observer = _ObserverStack([c.observer for c in cores], n) if self.obs_on.any() else None
        kinds = [type(c.guidance) for c in cores]
        self.is_los = np.array([k is UnderactuatedLOS for k in kinds])
        self.is_pose = np.array([k is FullPoseFeedback for k in kinds])
        self.is_paper = np.array([k is PaperLiteral for k in kinds])
        self.los = None
        if self.is_los.any():
            ref = next(c.guidance for c in cores if isinstance(c.guidance, UnderactuatedLOS))
            self.los = LOSStack([c.guidance if isinstance(c.guidance, UnderactuatedLOS) else ref for c in cores],
                                 models, n, self.obs_on)
        self.k_p = (column([c.guidance.k_p if isinstance(c.guidance, FullPoseFeedback) else 0.0 for c in cores])
                    if self.is_pose.any() else None)
        self.has_station = np.array([c.station is not None for c in cores])
        self.station = None
        if self.has_station.any():
            ref = next(c.station for c in cores if c.station is not None)
            self.station = StationStack([c.station if c.station is not None else ref for c in cores], models, n,
                                         self.obs_on)
        self.k3 = np.stack([c.outer.k3_diag for c in cores])
        self.M = models.M
        lim = [c.limits for c in cores]
        self.tau_max = np.stack([np.asarray(x.tau_max) for x in lim])
        self.actuated = np.stack([np.asarray(x.actuated) for x in lim])
        self.tau_prev = np.zeros((n, 6))
        self._zero6 = np.zeros((n, 6))

    def _pose_full(self, G, S, V, Vff):
        """``FullPoseFeedback.reference`` (numpy's stacked matmuls: the single ones, per run)."""
        g = G
        Rg, Rs = g[:, :3, :3], S[:, :3, :3]
        RsT = np.swapaxes(Rs, 1, 2)
        E = np.zeros_like(g)
        E[:, :3, :3] = np.matmul(RsT, Rg)
        E[:, :3, 3] = np.matmul(RsT, (g[:, :3, 3] - S[:, :3, 3])[:, :, None])[:, :, 0]
        E[:, 3, 3] = 1.0
        xi_e = np.empty((self.n, 6))
        log_runs(E, 0.5, xi_e)
        RT = np.swapaxes(E[:, :3, :3], 1, 2)
        w_star = V[:, 3:]
        Et = E[:, :3, 3]
        cr = np.stack([w_star[:, 1] * Et[:, 2] - w_star[:, 2] * Et[:, 1],
                       w_star[:, 2] * Et[:, 0] - w_star[:, 0] * Et[:, 2],
                       w_star[:, 0] * Et[:, 1] - w_star[:, 1] * Et[:, 0]], axis=1)       # np.cross's order
        v_part = np.matmul(RT, (V[:, :3] + cr)[:, :, None])[:, :, 0]
        w_part = np.matmul(RT, w_star[:, :, None])[:, :, 0]
        return np.concatenate([v_part, w_part], axis=1) - self.k_p[:, None] * xi_e, Vff

    def step(self, t: float, g: np.ndarray, nu: np.ndarray, g_star, V_star, V_star_dot, V_next, Vd_next=None):
        """One control step of every run at ``t``: pose ``g`` (N, 4, 4), twist ``nu`` (N, 6), the reference
        at ``t`` (``g_star`` (N, 4, 4), ``V_star``, ``V_star_dot`` (N, 6)) and ``V*``, ``V*'`` at ``t + dt``
        (``V_next``, ``Vd_next``, for the step-average feed-forward; ``Vd_next`` None: zero).  Returns
        ``(tau, tau_demand, saturated, d_hat, V_ref)`` ((N, 6) each)."""
        n = self.n
        nu_c = [nu[:, i] for i in range(6)]
        k_row = (g[:, 2, 0], g[:, 2, 1], g[:, 2, 2])
        N0 = self.models.N0
        N_now = np.stack(N0(*nu_c, *k_row), axis=1)
        d_hat = self.observer.update(nu, N_now, self.tau_prev) if self.observer is not None else self._zero6
        moving = (V_star != 0.0).any(axis=1)
        if self.step_average:
            # the plan ends within the step: its own acceleration, not the jump to rest (ControllerCore.step)
            ends = moving & ~(V_next != 0.0).any(axis=1)
            if Vd_next is not None:
                ends = ends & ~(Vd_next != 0.0).any(axis=1)
            V_ff = np.where(ends[:, None], V_star_dot, (V_next - V_star) / self.dt)
        else:
            V_ff = V_star_dot
        st = self.station
        if st is not None:
            holding = self.has_station & ~moving & ~(V_star_dot != 0.0).any(axis=1)
            st.observe(d_hat)
            st.leave(~holding & st.active)
            rest = holding & st.active & (st.blend(t) >= 1.0)
        else:
            holding = rest = np.zeros(n, dtype=bool)
        G = S = None
        if self.los is not None or st is not None:
            G = [[g[:, i, j] for j in range(4)] for i in range(3)]
            S = [[g_star[:, i, j] for j in range(4)] for i in range(3)]
        # each law for its runs; the paper's V_ref = V*, V_ref' = V_ff where no other applies
        V_ref, V_ref_dot = V_star, V_ff
        if self.los is not None:
            m = self.is_los & ~rest
            if m.any():
                los_holding = ~(V_star != 0.0).any(axis=1) & ~(V_ff != 0.0).any(axis=1)
                Vr, Vrd = self.los.reference(m, G, nu_c, S, [V_star[:, i] for i in range(6)],
                                             [V_ff[:, i] for i in range(6)], d_hat, los_holding,
                                             [V_star_dot[:, i] for i in range(6)])
                V_ref = np.where(self.is_los[:, None], np.stack(Vr, axis=1), V_ref)
                V_ref_dot = np.where(self.is_los[:, None], np.stack(Vrd, axis=1), V_ref_dot)
        if self.k_p is not None:
            Vp, _ = self._pose_full(g, g_star, V_star, V_ff)
            V_ref = np.where(self.is_pose[:, None], Vp, V_ref)
        if st is not None and holding.any():
            V_h = np.stack(st.reference(holding, t, G, nu_c, S, d_hat), axis=1)
            b = st.blend(t)[:, None]
            mix = (holding & ~rest)[:, None]
            V_ref = np.where(rest[:, None], V_h, np.where(mix, V_ref + b * (V_h - V_ref), V_ref))
            V_ref_dot = np.where(rest[:, None], 0.0, np.where(mix, V_ref_dot + b * (0.0 - V_ref_dot), V_ref_dot))
        if self.step_average:
            nu_m = nu + 0.5 * self.dt * V_ff
            N_ff = np.stack(N0(*[nu_m[:, i] for i in range(6)], *k_row), axis=1)
        else:
            N_ff = N_now
        e = nu - V_ref
        fb = self.k3 * e
        tau = -fb + np.matmul(self.M, V_ref_dot[:, :, None])[:, :, 0] - N_ff
        tau = tau - d_hat                     # d_hat = 0 without an observer: tau - 0 is tau, bit for bit
        c = self.tau_max
        applied = np.where(self.actuated, np.minimum(np.maximum(tau, -c), c), 0.0)
        saturated = self.actuated & ((tau > c) | (tau < -c))
        self.tau_prev = applied
        return applied, tau, saturated, d_hat, V_ref
