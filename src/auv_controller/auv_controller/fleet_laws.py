"""The guidance and station-keeping laws for many runs at once (:class:`LOSStack`, :class:`StationStack`).

The vectorised twins of ``guidance.UnderactuatedLOS`` and ``station_keeping.StationKeeping`` that
:class:`auv_controller.fleet.ControllerStack` steps: the scalar laws' operations in the same order on (N,)
arrays, every parameter read from the scalar objects (their public derived constants), the result of each
run the scalar law's, bit for bit (``tests/test_fleet.py``).
"""

from __future__ import annotations

import math

import numpy as np

from auv_msgs_py import se3_kernels

from .guidance import CRAB_STEP, JAC_EVERY, PLAN_TRIM_DEADBAND, trim_pitch_bound
from .station_keeping import SIN_FLOOR, WARMUP_TIME, HoldState

__all__ = ['LOSStack', 'StationStack', 'column', 'clip_each', 'log_runs']

STEADY, LOITER, NONE = 0, 1, -1   # the station keeper's law per run


def column(values):
    """One parameter over the runs as an (N,) array (numpy multiplies arrays faster than by a Python float)."""
    return np.array(values, dtype=float)


def clip_each(x, lim):
    """``guidance``'s clip per entry: ``lim`` above it, ``-lim`` below ``-lim`` (no arithmetic: the same bits)."""
    return np.minimum(np.maximum(x, -lim), lim)


class LOSStack:
    """``UnderactuatedLOS`` (``reference`` without the shuttle) for N runs; its state per run."""

    def __init__(self, laws, models, n, obs_on):
        self.n = n
        self.obs_on = obs_on                 # runs with an observer: the others' crab is the measured one
        L = laws[0]
        self.crab, self.trim, self.hold_mode = L.crab, L.trim, L.hold_mode
        self.filtered = L.crab_alpha < 1.0
        for name in ('lookahead', 'k_x', 'du_max', 'k_R', 'psi_max', 'theta_max', 'u_min', 'tan_max', 'crab_alpha',
                     'loiter_radius', 'loiter_speed', 'trim_step', 'trim_reverse_max'):
            setattr(self, name.lstrip('_'), column([getattr(x, name) for x in laws]))
        self.models = models
        self.m20 = column([float(m.M[2, 0]) for m in models.models])
        self.m22 = column([float(m.M[2, 2]) for m in models.models])
        self.m24 = column([float(m.M[2, 4]) for m in models.models])
        self.M_yz = [[column([float(m.M[i, j]) for m in models.models]) for j in range(6)] for i in (1, 2)]
        self.trim_bound = column([trim_pitch_bound(m, x.trim_max, x.trim_moment_margin)
                                for m, x in zip(models.models, laws)])
        self.buoyant = np.array([m.params.W <= m.params.B for m in models.models])
        self.reset(np.ones(n, dtype=bool))

    def reset(self, mask) -> None:
        z = np.zeros(self.n)
        if not hasattr(self, 'v'):
            self.v, self.w, self.vf, self.wf, self.delta, self.dz_f, self.loiter_dir = (z.copy() for _ in range(7))
            self.jac = [z.copy() for _ in range(4)]
            self.jac_ok = np.zeros(self.n, dtype=bool)
            self.calls = np.zeros(self.n, dtype=np.int64)
            self.trim_init = np.zeros(self.n, dtype=bool)
            return
        for name in ('v', 'w', 'vf', 'wf', 'delta', 'dz_f', 'loiter_dir'):
            setattr(self, name, np.where(mask, 0.0, getattr(self, name)))
        self.jac_ok = self.jac_ok & ~mask
        self.calls = np.where(mask, 0, self.calls)
        self.trim_init = self.trim_init & ~mask

    def reference(self, m, G, nu, S, Vs, Vsd, d_hat, holding, a_plan=None):
        """``(V_ref, V_ref_dot)`` (six (N,) arrays each) of :meth:`UnderactuatedLOS.reference`; state
        advanced where ``m``; ``a_plan`` the plan's own ``V*'`` (six (N,) arrays; None: ``Vsd``)."""
        if self.hold_mode == 'loiter':
            lo = m & holding
            self.loiter_dir = np.where(m & ~holding, 0.0, self.loiter_dir)
            if lo.any():
                S_t, V_t = self._loiter_target(lo, G, S)
                if holding.all():
                    return self._track(m, G, nu, S_t, V_t, [np.zeros(self.n)] * 6, d_hat)
                S2 = [[np.where(lo, a, b) for a, b in zip(ra, rb)] for ra, rb in zip(S_t, S)]
                V2 = [np.where(lo, a, b) for a, b in zip(V_t, Vs)]
                Vd2 = [np.where(lo, 0.0, b) for b in Vsd]
                Ap2 = None if a_plan is None else [np.where(lo, 0.0, b) for b in a_plan]
                return self._track(m, G, nu, S2, V2, Vd2, d_hat, Ap2)
        else:
            self.loiter_dir = np.where(m & ~holding, 0.0, self.loiter_dir)
        return self._track(m, G, nu, S, Vs, Vsd, d_hat, a_plan)

    def _loiter_target(self, m, G, S):
        c0, c1, c2 = S[0][3], S[1][3], S[2][3]
        dx, dy = G[0][3] - c0, G[1][3] - c1
        hx, hy = G[0][0], G[1][0]
        centre = dx * dx + dy * dy < 1e-12
        dx, dy = np.where(centre, -hy, dx), np.where(centre, hx, dy)
        new = (self.loiter_dir == 0.0) & m
        self.loiter_dir = np.where(new, np.where(dx * hy - dy * hx >= 0.0, 1.0, -1.0), self.loiter_dir)
        ld = self.loiter_dir
        phi = np.arctan2(dy, dx)
        psi = phi + ld * math.pi / 2
        cp, sp = np.cos(psi), np.sin(psi)
        z, o = np.zeros(self.n), np.ones(self.n)
        S_t = [[cp, -sp, z, c0 + self.loiter_radius * np.cos(phi)], [sp, cp, z, c1 + self.loiter_radius * np.sin(phi)],
               [z, z, o, c2 + z]]
        yaw_rate = ld * self.loiter_speed / self.loiter_radius
        V_t = [z + self.loiter_speed, z, z, z, z, yaw_rate]
        return S_t, V_t

    def _crab_velocities(self, m, nu, k_row, u_ref, d_hat, a_yz):
        if self.crab == 'none':
            z = np.zeros(self.n)
            return z, z
        if self.crab == 'measured' or not self.obs_on.any():
            return nu[1], nu[2]
        m = m & self.obs_on
        v, w = self.v, self.w
        p, q, r = nu[3], nu[4], nu[5]
        N0 = self.models.N0
        f0 = N0(u_ref, v, w, p, q, r, *k_row)
        refresh = (~self.jac_ok | (self.calls % JAC_EVERY == 0)) & m
        if refresh.any():
            h = 1e-4
            fv = N0(u_ref, v + h, w, p, q, r, *k_row)
            fw = N0(u_ref, v, w + h, p, q, r, *k_row)
            a = (fv[1] - f0[1]) / h - 1.0
            b = (fw[1] - f0[1]) / h
            c = (fv[2] - f0[2]) / h
            d = (fw[2] - f0[2]) / h - 1.0
            with np.errstate(divide='ignore', invalid='ignore'):
                det = a * d - b * c
                ok = (det != 0.0) & np.isfinite(det)
                new = (d / det, -b / det, -c / det, a / det)
            self.jac = [np.where(refresh, x, y) for x, y in zip(new, self.jac)]
            self.jac_ok = np.where(refresh, ok, self.jac_ok)
        self.calls = np.where(m, self.calls + 1, self.calls)
        i00, i01, i10, i11 = self.jac
        r1, r2 = f0[1] + d_hat[:, 1] - a_yz[0], f0[2] + d_hat[:, 2] - a_yz[1]
        vmax = np.maximum(abs(u_ref), self.u_min) * self.tan_max
        v_new = clip_each(v - clip_each(i00 * r1 + i01 * r2, CRAB_STEP), vmax)
        w_new = clip_each(w - clip_each(i10 * r1 + i11 * r2, CRAB_STEP), vmax)
        upd = m & self.jac_ok
        v_out, w_out = np.where(self.jac_ok, v_new, v), np.where(self.jac_ok, w_new, w)
        self.v, self.w = np.where(upd, v_new, v), np.where(upd, w_new, w)
        if not self.obs_on.all():
            v_out, w_out = np.where(self.obs_on, v_out, nu[1]), np.where(self.obs_on, w_out, nu[2])
        return v_out, w_out

    def _pitch_trim(self, m, nu, k_star, dpsi, u_ref, v_s, a_ref, d_hat, w_star, v_star, a_plan):
        dZ = d_hat[:, 2]                     # 0 without an observer, as the scalar law's
        dz_f = np.where(self.trim_init, self.dz_f + self.crab_alpha * (dZ - self.dz_f), dZ)
        self.dz_f = np.where(m, dz_f, self.dz_f)
        self.trim_init = self.trim_init | m
        dz = dz_f
        cp, sp = np.cos(dpsi), np.sin(dpsi)
        kx = cp * k_star[0] + sp * k_star[1]
        ky = -sp * k_star[0] + cp * k_star[1]
        kz = k_star[2]
        ax, az, aq = a_ref[0], a_ref[2], a_ref[4]
        p, q, r = nu[3], nu[4], nu[5]
        N0 = self.models.N0
        m20, m22, m24 = self.m20, self.m22, self.m24
        # the scalar law's balance of a dynamically feasible plan with its steady disturbance
        # (guidance.PLAN_TRIM_DEADBAND): the step average's difference from V*' alone
        dynamic = (v_star != 0.0) | (w_star != 0.0)
        f_plan = 0.0
        if dynamic.any():
            f_plan = np.where(dynamic, m20 * (a_plan[0] - ax) + m22 * (a_plan[2] - az) + m24 * (a_plan[4] - aq), 0.0)

        def F(dl):
            c, s = np.cos(dl), np.sin(dl)
            Z = N0(c * u_ref - s * w_star, v_s, s * u_ref + c * w_star, p, q, r, c * kx - s * kz, ky,
                   s * kx + c * kz)[2]
            abx, abz = c * ax - s * az, s * ax + c * az
            return Z + dz - (m20 * abx + m22 * abz + m24 * aq) - f_plan

        dl = self.delta
        f_raw = F(dl)
        db = PLAN_TRIM_DEADBAND
        f0 = np.where(dynamic, np.where(np.abs(f_raw) <= db, 0.0, f_raw - np.copysign(db, f_raw)), f_raw)
        h = 1e-4
        d = (F(dl + h) - f_raw) / h
        d = np.where(np.isfinite(d), np.minimum(d, -1.0), -1.0)
        dl = dl - clip_each(f0 / d, self.trim_step)
        bound = self.trim_bound
        th_p = np.arcsin(np.maximum(-1.0, np.minimum(1.0, -kx)))
        lo, hi = -bound - th_p, bound - th_p
        hi = np.where(self.buoyant, np.minimum(hi, self.trim_reverse_max), hi)
        lo = np.where(self.buoyant, lo, np.maximum(lo, -self.trim_reverse_max))
        dl = np.where(dl < lo, lo, np.where(dl > hi, hi, dl))
        self.delta = np.where(m, dl, self.delta)
        return dl

    def _track(self, m, G, nu, S, Vs, Vsd, d_hat, a_plan=None):
        a20, a21, a22 = G[2][:3]
        b20, b21, b22 = S[2][:3]
        A, B = _rows12(G), _rows12(S)
        out = np.empty((7, self.n))
        _los_error_runs(A, B, 0.5, out)               # the pose error's log and x_b, compiled
        rho, x_b = out[:6], out[6]
        u_star = Vs[0]
        sigma = np.where(u_star < -self.u_min, -1.0, 1.0)
        u_ref = u_star - clip_each(self.k_x * x_b, self.du_max)
        dpsi_los = -sigma * np.arctan2(rho[1], self.lookahead)
        dth_los = sigma * np.arctan2(rho[2], self.lookahead)
        # the sway and heave rows of M V*' (the scalar law's a_yz, the same sums in the same order)
        # (zero where the scalar law has no estimate: crab other than 'observer', or no observer)
        a_yz = []
        for row in self.M_yz:
            acc = 0.0 + row[0] * Vsd[0]
            for j in range(1, 6):
                acc = acc + row[j] * Vsd[j]
            a_yz.append(np.where(self.obs_on, acc, 0.0) if self.crab == 'observer' else np.zeros(self.n))
        v_s, w_s = self._crab_velocities(m, nu, (a20, a21, a22), u_ref, d_hat, a_yz)
        if self.crab == 'observer' and self.filtered:
            vf, wf = self.vf, self.wf
            a = self.crab_alpha
            v_s, w_s = vf + a * (v_s - vf), wf + a * (w_s - wf)
            self.vf, self.wf = np.where(m, v_s, vf), np.where(m, w_s, wf)
        au = abs(u_ref)
        u_eff = np.where(au < self.u_min, sigma * np.maximum(au, self.u_min), u_ref)
        aus = abs(u_star)
        u_se = np.where(aus < self.u_min, sigma * np.maximum(aus, self.u_min), u_star)
        dpsi = clip_each(dpsi_los - np.arctan(v_s / u_eff) + np.arctan(Vs[1] / u_se), self.psi_max)
        if self.trim == 'pitch':
            delta = self._pitch_trim(m, nu, (b20, b21, b22), dpsi, u_ref, v_s, Vsd, d_hat, Vs[2], Vs[1],
                                     Vsd if a_plan is None else a_plan)
            dth = clip_each(dth_los, self.theta_max) + delta
        else:
            dth = clip_each(dth_los + np.arctan(w_s / u_eff), self.theta_max)
        wx, wy, wz = Vs[3], Vs[4], Vs[5]
        k_R = self.k_R
        out = np.empty((2, self.n))
        _attitude_runs(A, B, dpsi, dth, wx, wy, wz, k_R, 0.5, out)    # the attitude law, compiled
        return [u_ref, Vs[1], Vs[2], Vs[3], out[0], out[1]], list(Vsd)


def _rows12(T) -> np.ndarray:
    """The top rows of a pose given as a 3x4 nested sequence of (N,) arrays, run-major (N, 12)."""
    return np.stack([x for row in T for x in row], axis=1)


_jit = se3_kernels.jit


@_jit
def _los_error_runs(A, B, half, out):
    """``LOSStack._track``'s pose error per run: ``E = S^-1 G`` (top rows ``A[j]`` of ``G``, ``B[j]`` of
    ``S``), ``rho = log(E)`` in ``out[:6, j]``, ``x_b`` in ``out[6, j]`` (the scalar law's operations)."""
    for j in range(A.shape[0]):
        a00, a01, a02, rx, a10, a11, a12 = A[j, 0], A[j, 1], A[j, 2], A[j, 3], A[j, 4], A[j, 5], A[j, 6]
        ry, a20, a21, a22, rz = A[j, 7], A[j, 8], A[j, 9], A[j, 10], A[j, 11]
        b00, b01, b02, sx, b10, b11, b12 = B[j, 0], B[j, 1], B[j, 2], B[j, 3], B[j, 4], B[j, 5], B[j, 6]
        sy, b20, b21, b22, sz = B[j, 7], B[j, 8], B[j, 9], B[j, 10], B[j, 11]
        dx, dy, dz = rx - sx, ry - sy, rz - sz
        rho = se3_kernels.log(
            b00 * a00 + b10 * a10 + b20 * a20, b00 * a01 + b10 * a11 + b20 * a21, b00 * a02 + b10 * a12 + b20 * a22,
            b00 * dx + b10 * dy + b20 * dz,
            b01 * a00 + b11 * a10 + b21 * a20, b01 * a01 + b11 * a11 + b21 * a21, b01 * a02 + b11 * a12 + b21 * a22,
            b01 * dx + b11 * dy + b21 * dz,
            b02 * a00 + b12 * a10 + b22 * a20, b02 * a01 + b12 * a11 + b22 * a21, b02 * a02 + b12 * a12 + b22 * a22,
            b02 * dx + b12 * dy + b22 * dz, half)
        for i in range(6):
            out[i, j] = rho[i]
        out[6, j] = a00 * dx + a10 * dy + a20 * dz


@_jit
def _attitude_runs(A, B, dpsi, dth, wx, wy, wz, k_R, half, out):
    """``LOSStack._track``'s attitude law per run: the desired frame ``S Rz(dpsi) Ry(dth)``, its error
    against ``G`` and ``(q_ref, r_ref)`` in ``out[:, j]`` (the scalar law's operations)."""
    for j in range(A.shape[0]):
        a00, a01, a02, a10, a11, a12 = A[j, 0], A[j, 1], A[j, 2], A[j, 4], A[j, 5], A[j, 6]
        a20, a21, a22 = A[j, 8], A[j, 9], A[j, 10]
        b00, b01, b02, b10, b11, b12 = B[j, 0], B[j, 1], B[j, 2], B[j, 4], B[j, 5], B[j, 6]
        b20, b21, b22 = B[j, 8], B[j, 9], B[j, 10]
        cp, sp, ct, st = math.cos(dpsi[j]), math.sin(dpsi[j]), math.cos(dth[j]), math.sin(dth[j])
        q00, q01, q02 = cp * ct, -sp, cp * st
        q10, q11, q12 = sp * ct, cp, sp * st
        q20, q22 = -st, ct
        q21 = 0.0
        d00 = b00 * q00 + b01 * q10 + b02 * q20
        d01 = b00 * q01 + b01 * q11 + b02 * q21
        d02 = b00 * q02 + b01 * q12 + b02 * q22
        d10 = b10 * q00 + b11 * q10 + b12 * q20
        d11 = b10 * q01 + b11 * q11 + b12 * q21
        d12 = b10 * q02 + b11 * q12 + b12 * q22
        d20 = b20 * q00 + b21 * q10 + b22 * q20
        d21 = b20 * q01 + b21 * q11 + b22 * q21
        d22 = b20 * q02 + b21 * q12 + b22 * q22
        f00 = d00 * a00 + d10 * a10 + d20 * a20
        f01 = d00 * a01 + d10 * a11 + d20 * a21
        f02 = d00 * a02 + d10 * a12 + d20 * a22
        f10 = d01 * a00 + d11 * a10 + d21 * a20
        f11 = d01 * a01 + d11 * a11 + d21 * a21
        f12 = d01 * a02 + d11 * a12 + d21 * a22
        f20 = d02 * a00 + d12 * a10 + d22 * a20
        f21 = d02 * a01 + d12 * a11 + d22 * a21
        f22 = d02 * a02 + d12 * a12 + d22 * a22
        ex, ey, ez = se3_kernels.so3_log(f00, f01, f02, f10, f11, f12, f20, f21, f22, half)
        out[0, j] = f01 * wx[j] + f11 * wy[j] + f21 * wz[j] - k_R[j] * ey
        out[1, j] = f02 * wx[j] + f12 * wy[j] + f22 * wz[j] - k_R[j] * ez


@_jit
def log_runs(E, half, out):
    """``se3_single.log_single`` of each run's pose ``E[j]`` (N, 4, 4) into ``out[j]`` (N, 6), compiled."""
    for j in range(E.shape[0]):
        xi = se3_kernels.log(E[j, 0, 0], E[j, 0, 1], E[j, 0, 2], E[j, 0, 3], E[j, 1, 0], E[j, 1, 1], E[j, 1, 2],
                             E[j, 1, 3], E[j, 2, 0], E[j, 2, 1], E[j, 2, 2], E[j, 2, 3], half)
        for i in range(6):
            out[j, i] = xi[i]


def _smoothstep(x):
    y = x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
    y = np.where(y > 1.0, 1.0, y)
    return np.where(x <= 0.0, 0.0, np.where(x >= 1.0, 1.0, y))


class StationStack:
    """``StationKeeping`` for N runs: the per-step law on arrays (filters, depth trim, the steady-state law, the
    target blends, the loiter LOS as a :class:`LOSStack`); the decisions (rare: at entry, then every
    ``decision_period``) per run by the scalar keeper's own ``enter`` / ``reconsider`` on that run's
    ``HoldState`` (one implementation of the choice), whose outcome is copied into the arrays."""

    _FIELDS = ('u', 'w', 'yaw_rate', 'rho0', 'rho1', 'rho2', 'kz_min', 'nose', 'error_m')

    def __init__(self, stations, models, n, obs_on):
        self.n = n
        self.obs_on = obs_on
        self.stations = stations          # the scalar keepers (shared: their parameters; a run's state per call)
        S = stations[0]
        self.roll_neutral = S.roll_neutral
        for name in ('delta', 'm22', 'm33', 'dt', 'k_x', 'du_max', 'omega_z', 'zeta_z', 'f_z_max', 'k_i', 'f_i_max',
                     'k_y', 'du_y_max', 'k_R', 'blend_time', 'decision_time', 'decision_period', 'ky_max', 'alpha',
                     'alpha_slow'):
            setattr(self, name.lstrip('_'), column([getattr(s, name) for s in stations]))
        self.warm = np.array([int(round(WARMUP_TIME / s.dt)) for s in stations])
        self.blend_on = S.blend_time > 0.0           # shared by the stack (structure_of)
        self.can_choose = np.array([s.can_choose for s in stations])
        self.models = models
        self.loiter = LOSStack([s.loiter for s in stations], models, n, obs_on)
        z = np.zeros(n)
        self.hs = [HoldState() for _ in range(n)]     # the decisions' state per run (authoritative for them)
        self.active = np.zeros(n, dtype=bool)
        self.t0, self.dz_f, self.dy_f, self.f_i, self.i_y = z.copy(), z.copy(), z.copy(), z.copy(), z.copy()
        self.d_slow = np.zeros((n, 6))
        self.has_d_slow = np.zeros(n, dtype=bool)
        self.n_obs = np.zeros(n, dtype=np.int64)
        self.d_hold = np.zeros((n, 6))
        self.has_d_hold = np.zeros(n, dtype=bool)
        self.n_hold = np.zeros(n, dtype=np.int64)
        self.mode = np.full(n, STEADY)
        self.prev_mode = np.full(n, NONE)
        self.t_switch, self.t_dec = z.copy(), z.copy()
        self.decided = np.zeros(n, dtype=bool)
        self.T = {f: z.copy() for f in self._FIELDS}
        self.P = {f: z.copy() for f in self._FIELDS}
        self.has_prev = np.zeros(n, dtype=bool)
        for j in range(n):
            self._store(j)

    # -- the per-run decisions through the scalar keeper ------------------------------------------------------
    def _store(self, j: int) -> None:
        h = self.hs[j]
        self.mode[j] = LOITER if h.mode == 'loiter' else STEADY
        self.prev_mode[j] = NONE if h.prev_mode is None else (LOITER if h.prev_mode == 'loiter' else STEADY)
        self.t_switch[j], self.t_dec[j], self.decided[j] = h.t_switch, h.t_dec, h.decided
        for dst, tgt in ((self.T, h.target), (self.P, h.prev_target)):
            if tgt is not None:
                for f, v in zip(self._FIELDS, (tgt.u, tgt.w, tgt.yaw_rate, tgt.rho[0], tgt.rho[1], tgt.rho[2],
                                               tgt.kz_min, tgt.nose, tgt.error_m)):
                    dst[f][j] = v
        self.has_prev[j] = h.prev_target is not None

    def _call(self, j: int, method: str, t: float, d_hat) -> None:
        h = self.hs[j]
        h.t0 = float(self.t0[j])
        h.n_obs = int(self.n_obs[j])
        h.d_slow = tuple(self.d_slow[j].tolist()) if self.has_d_slow[j] else None
        h.n_hold = int(self.n_hold[j])
        h.d_hold = tuple(self.d_hold[j].tolist()) if self.has_d_hold[j] else None
        st = self.stations[j]
        saved, st.state = st.state, h
        try:
            getattr(st, method)(t, d_hat[j] if self.obs_on[j] else None)
        finally:
            st.state = saved
        self._store(j)

    def kind(self, j: int) -> str | None:
        """The hold of run ``j`` (``'hover'``, ``'circle'``, ``'loiter'``; None: not holding)."""
        return self.hs[j].kind if self.active[j] else None

    def leave(self, mask) -> None:
        if not mask.any():
            return
        self.active = self.active & ~mask
        for name in ('t0', 'dz_f', 'dy_f', 'f_i', 'i_y'):
            setattr(self, name, np.where(mask, 0.0, getattr(self, name)))
        self.has_d_hold = self.has_d_hold & ~mask
        self.n_hold = np.where(mask, 0, self.n_hold)
        for j in np.nonzero(mask)[0]:
            self.hs[j] = HoldState()
            self._store(j)
        self.loiter.reset(mask)

    def observe(self, d_hat) -> None:
        on = self.obs_on
        self.n_obs = self.n_obs + on
        k = self.n_obs - self.warm
        go = (k > 0) & on
        if not go.any():
            return
        with np.errstate(divide='ignore'):
            a = np.maximum(1.0 / np.where(go, k, 1), self.alpha_slow)[:, None]
        new = np.where(self.has_d_slow[:, None], self.d_slow + a * (d_hat - self.d_slow), d_hat)
        self.d_slow = np.where(go[:, None], new, self.d_slow)
        self.has_d_slow = self.has_d_slow | go

    def blend(self, t):
        if self.blend_on:
            with np.errstate(divide='ignore', invalid='ignore'):
                b = _smoothstep((t - self.t0) / self.blend_time)
        else:
            b = np.ones(self.n)
        return np.where(self.active, b, 0.0)

    def _weight(self, t):
        if self.blend_on:
            with np.errstate(divide='ignore', invalid='ignore'):
                return _smoothstep((t - self.t_switch) / self.blend_time)
        return np.ones(self.n)

    def reference(self, m, t, G, nu, S, d_hat):
        """``StationKeeping.reference`` for the runs ``m`` (six arrays of V_ref; V_ref_dot is zero)."""
        dZ = d_hat[:, 2]                     # 0 without an observer
        enter = m & ~self.active
        stay = m & self.active
        if enter.any():
            self.t0 = np.where(enter, t, self.t0)
            self.dz_f = np.where(enter, dZ, self.dz_f)
            self.dy_f = np.where(enter, d_hat[:, 1], self.dy_f)
            self.f_i = np.where(enter, 0.0, self.f_i)
            self.i_y = np.where(enter, 0.0, self.i_y)
            self.has_d_hold = self.has_d_hold & ~enter
            self.n_hold = np.where(enter, 0, self.n_hold)
            self.active = self.active | enter
            for j in np.nonzero(enter)[0]:
                self._call(j, 'enter', t, d_hat)
        if stay.any():
            self.dz_f = np.where(stay, self.dz_f + self.alpha * (dZ - self.dz_f), self.dz_f)
            so = stay & self.obs_on
            self.dy_f = np.where(so, self.dy_f + self.alpha * (d_hat[:, 1] - self.dy_f), self.dy_f)
            acc = so & (t - self.t0 >= self.blend_time)
            if acc.any():
                self.n_hold = self.n_hold + acc
                with np.errstate(divide='ignore'):
                    a = (1.0 / np.where(acc, self.n_hold, 1))[:, None]
                new = np.where(self.has_d_hold[:, None], self.d_hold + a * (d_hat - self.d_hold), d_hat)
                self.d_hold = np.where(acc[:, None], new, self.d_hold)
                self.has_d_hold = self.has_d_hold | acc
            mature = self.n_obs * self.dt >= WARMUP_TIME + self.decision_time
            cand = so & self.can_choose & self.has_d_slow & ((~self.decided & mature)
                                                             | (t - self.t_dec >= self.decision_period - 1e-9))
            for j in np.nonzero(cand)[0]:
                self._call(j, 'reconsider', t, d_hat)
        blending = m & (self.prev_mode != NONE)
        mixing = np.zeros(self.n, dtype=bool)
        if blending.any():
            b = self._weight(t)
            done = blending & (b >= 1.0)
            mixing = blending & ~done
            for j in np.nonzero(done)[0]:
                self.hs[j].prev_mode = None
            self.prev_mode = np.where(done, NONE, self.prev_mode)
        steady = self.mode == STEADY
        need_steady = m & (steady | (mixing & (self.prev_mode == STEADY)))
        need_loiter = m & (~steady | (mixing & (self.prev_mode == LOITER)))
        z = np.zeros(self.n)
        V_s = self._steady(need_steady, t, G, nu, S) if need_steady.any() else [z] * 6
        if need_loiter.any():
            zero6 = [z] * 6
            V_l, _ = self.loiter.reference(need_loiter, G, nu, S, zero6, zero6, d_hat, np.ones(self.n, dtype=bool))
        else:
            V_l = [z] * 6
        V = [np.where(steady, a, b_) for a, b_ in zip(V_s, V_l)]
        if mixing.any():
            V_old = [np.where(steady, b_, a) for a, b_ in zip(V_s, V_l)]     # the previous mode's
            V = [np.where(mixing, o + b * (v - o), v) for o, v in zip(V_old, V)]
        return V

    def _target(self, m, t):
        """The target of each run ``m`` flies at ``t`` (``StationKeeping._current_target``: the previous one
        blended into it; a finished blend forgets the previous one)."""
        hp = m & self.has_prev
        T = dict(self.T)
        if not hp.any():
            return T
        b = self._weight(t)
        clear = hp & (b >= 1.0)
        mix = hp & ~clear
        for j in np.nonzero(clear)[0]:
            self.hs[j].prev_target = None
        self.has_prev = self.has_prev & ~clear
        if mix.any():
            P = self.P
            for f in self._FIELDS:
                if f != 'nose':
                    T[f] = np.where(mix, P[f] + b * (self.T[f] - P[f]), self.T[f])
            T['nose'] = np.where(mix & (b < 0.5), P['nose'], self.T['nose'])
        return T

    def _steady(self, m, t, G, nu, S):
        (a00, a01, a02, rx), (a10, a11, a12, ry), (a20, a21, a22, rz) = G
        T = self._target(m, t)
        ex, ey, ez = rx - S[0][3], ry - S[1][3], rz - S[2][3]
        kx, ky, kz = a20, a21, a22
        oz = self.omega_z
        stiff = self.m33 * oz * oz
        use_i = self.k_i > 0.0
        f_new = clip_each(self.f_i - self.k_i * stiff * ez * self.dt, self.f_i_max)
        fi = np.where(use_i, f_new, self.f_i)
        self.f_i = np.where(m, fi, self.f_i)
        with np.errstate(divide='ignore', invalid='ignore'):
            ez = np.where(use_i, ez - fi / stiff, ez)
        x_b = a00 * ex + a10 * ey + a20 * ez - T['rho0']
        y_b = a01 * ex + a11 * ey + a21 * ez - T['rho1']
        z_b = a02 * ex + a12 * ey + a22 * ez - T['rho2']
        u_ref = T['u'] - clip_each(self.k_x * x_b, self.du_max)
        om_kz = T['yaw_rate'] * kz
        # the sway trim (StationKeeping._steady), from blend_time after entry on
        trim = m & (self.k_y > 0.0) & (om_kz != 0.0) & (T['u'] == 0.0) & (t - self.t0 >= self.blend_time)
        iy = np.where(trim, self.i_y + y_b * self.dt, self.i_y)
        self.i_y = iy
        u_ref = np.where(trim, u_ref + clip_each(self.k_y * om_kz * iy, self.du_y_max), u_ref)
        z = np.zeros(self.n)
        N_hyd = self.models.N0(*nu, z, z, z)
        f_trim = kz * fi
        f_z = clip_each(-stiff * (z_b + f_trim / stiff) - 2.0 * self.zeta_z * oz * self.m33 * (nu[2] - T['w']),
                    self.f_z_max) + f_trim
        delta = self.delta
        kz_min = T['kz_min']
        with np.errstate(divide='ignore', invalid='ignore'):
            kz_raw = (f_z - N_hyd[2] - self.dz_f) / delta
            kz_eq = (-N_hyd[2] - self.dz_f) / delta
            kz_eq = np.where(kz_eq > 1.0, 1.0, np.where(kz_eq < kz_min, kz_min, kz_eq))
            a_eq = np.arccos(kz_eq)
            a_d = a_eq + (kz_eq - kz_raw) / np.maximum(np.sin(a_eq), SIN_FLOOR)
            a_max = np.arccos(kz_min)
            a_d = np.where(a_d < 0.0, 0.0, np.where(a_d > a_max, a_max, a_d))
            kz_d = np.where(delta != 0.0, np.cos(a_d), kz)
        if self.roll_neutral:
            f_y = clip_each(-self.m22 * (oz * oz * y_b + 2.0 * self.zeta_z * oz * nu[1]), self.f_z_max)
            with np.errstate(divide='ignore', invalid='ignore'):
                ky_d = np.where(delta != 0.0, clip_each((f_y - N_hyd[1] - self.dy_f) / delta, self.ky_max), ky)
        else:
            ky_d = ky
        kx_d = T['nose'] * np.sqrt(np.maximum(0.0, 1.0 - kz_d * kz_d - ky_d * ky_d))
        q_ref = T['yaw_rate'] * ky + self.k_R * (np.arctan2(kx, kz) - np.arctan2(kx_d, kz_d))
        kxe = np.where(abs(kx) > 0.2, kx, np.where(kx >= 0.0, 0.2, -0.2))
        r_ref = T['yaw_rate'] * kz - self.k_R * (ky_d - ky) / kxe
        return [u_ref, z, z, z, q_ref, r_ref]
