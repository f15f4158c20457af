"""The dynamic stage's initial guesses: states sampled along a path, and that path flown by the model.

The kinematic extremal (the paper's first stage, re-timed to ``T``: :func:`kinematic_sampler`), and a
forward guess (a Dubins path in the horizontal plane with helical turns for steep depth changes, flown at
a cruise speed with the heave row trimmed by the angle of attack: :func:`forward_sampler`).  The kinematic
guess is tried first when it is flyable (forward, within the pitch the moment budget holds), else the
forward one (:func:`dynamic.solve_dynamic`).  Each is flown by the model first (:func:`rollout`).
"""

from __future__ import annotations

import math

import numpy as np

from auv_msgs_py import se3

from .collocation import ACTUATED, NX
from .dubins import dubins_sample, shortest_dubins
from .time_law import smooth_profile

__all__ = ['kinematic_sampler', 'forward_sampler', 'forward_path', 'rollout', 'stretched']


def _states_from_path(model, tmax, t, g, nu, nu_dot, d0=None):
    """Guess states ``(len(t), 16)`` from poses, twists and accelerations along a path (``d0``: the steady
    disturbance, whose share of the inverse dynamics the actuators need not give)."""
    q = se3.rotmat_to_quat(g[:, :3, :3])
    # one hemisphere: the quaternion is continuous along the path
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0.0:
            q[i] = -q[i]
    tau = model.tau_required(nu, nu_dot, g[:, :3, :3]) - (0.0 if d0 is None else d0)
    return np.concatenate([g[:, :3, 3], q, nu, np.clip(tau[:, ACTUATED], -tmax, tmax)], axis=1)


def kinematic_sampler(model, tmax, trajectory, T: float, d0=None):
    """States of the kinematic plan re-timed from its ``T_f`` to ``T`` (speeds scaled by ``T_f / T``)."""
    c = trajectory.T_f / T

    def sample(t):
        g, V, Vd = trajectory.sample_many(np.clip(t * c, 0.0, trajectory.T_f))
        return _states_from_path(model, tmax, t, g, V * c, Vd * c * c, d0)
    return sample


def forward_sampler(model, tmax, g0, gd, opts, d0=None, extra_loops: int = 0):
    """A forward guess and its duration: the shortest Dubins path (turn radius ``turn_radius``) from the
    start's heading to the goal's in the horizontal plane, full helical turns added to the first arc
    while the depth change is steeper than ``glide_max_deg`` (and ``extra_loops`` more), flown at
    ``cruise_speed`` with quintic speed ramps; attitude from the heading, the glide angle and the angle
    of attack that balances the heave row (:func:`_trim`).  Also returns the path's length [m]."""
    rho = float(opts['turn_radius'])
    q0, word, seg, L_h, dz, T = forward_path(g0, gd, opts, extra_loops)
    L = math.hypot(L_h, dz)
    ramp = _RAMP
    gamma = math.atan2(dz, L_h) if L_h > 0.0 else 0.0

    ts = np.linspace(0.0, T, 801)
    sig, sd, _ = smooth_profile(ts / T, ramp)
    pts = dubins_sample(q0, word, seg, rho, sig * L_h)
    r = np.stack([pts[:, 0], pts[:, 1], g0[2, 3] + sig * dz], axis=1)
    R, nu = _trim(model, ts, np.unwrap(pts[:, 2]), gamma, sd / T * L, 0.0 if d0 is None else float(d0[2]))
    g = np.zeros((len(ts), 4, 4))
    g[:, :3, :3], g[:, :3, 3], g[:, 3, 3] = R, r, 1.0
    table = _states_from_path(model, tmax, ts, g, nu, np.gradient(nu, ts, axis=0), d0)

    def sample(t):
        t = np.clip(np.asarray(t, dtype=float), 0.0, T)
        out = np.stack([np.interp(t, ts, table[:, i]) for i in range(NX)], axis=1)
        out[:, 3:7] /= np.linalg.norm(out[:, 3:7], axis=1, keepdims=True)
        return out
    return sample, T


_RAMP = 0.15


def forward_path(g0, gd, opts, extra_loops: int = 0):
    """The forward guess's path (:func:`forward_sampler`): start ``(x, y, psi)``, Dubins word and
    segments, horizontal length, depth change and duration."""
    rho = float(opts['turn_radius'])
    psi0 = math.atan2(g0[1, 0], g0[0, 0])
    psi1 = math.atan2(gd[1, 0], gd[0, 0])
    q0 = (float(g0[0, 3]), float(g0[1, 3]), psi0)
    word, seg, L_h = shortest_dubins((q0[0], q0[1], psi0), (float(gd[0, 3]), float(gd[1, 3]), psi1), rho)
    dz = float(gd[2, 3] - g0[2, 3])
    tan_max = math.tan(math.radians(float(opts['glide_max_deg'])))
    loops = extra_loops
    if abs(dz) > tan_max * L_h:
        loops += math.ceil((abs(dz) / tan_max - L_h) / (2.0 * math.pi * rho))
    if loops:
        seg = (seg[0] + 2.0 * math.pi * loops, seg[1], seg[2])
        L_h += 2.0 * math.pi * rho * loops
    T = max(math.hypot(L_h, dz) / float(opts['cruise_speed']) / (1.0 - _RAMP), 1.0)
    return q0, word, seg, L_h, dz, T


_ALPHA_MAX = math.radians(40.0)


def _trim(model, t, psi, gamma, speed, d0_z=0.0, alpha_max=_ALPHA_MAX):
    """Attitude and twist flying heading ``psi``, glide angle ``gamma`` at ``speed`` with the heave row
    balanced: the angle of attack ``alpha`` solves ``Z(s cos a, 0, s sin a, 0, 0, 0; theta = a - gamma) + d0_z = 0``
    (hull lift and cross-flow drag against the buoyancy; Newton, capped at ``alpha_max``)."""
    n = len(t)
    alpha = np.zeros(n)
    a = 0.0
    for i in range(n):
        s = float(speed[i])
        for _ in range(20):
            th = a - gamma
            f0 = model.N_single((s * math.cos(a), 0.0, s * math.sin(a), 0.0, 0.0, 0.0),
                                (-math.sin(th), 0.0, math.cos(th)))[2] + d0_z
            b = a + 1e-6
            th = b - gamma
            f1 = model.N_single((s * math.cos(b), 0.0, s * math.sin(b), 0.0, 0.0, 0.0),
                                (-math.sin(th), 0.0, math.cos(th)))[2] + d0_z
            df = (f1 - f0) / 1e-6
            if abs(df) < 1e-9:
                break
            step = f0 / df
            a = max(-alpha_max, min(alpha_max, a - step))
            if abs(step) < 1e-10:
                break
        alpha[i] = a
    # Below ~0.5 m/s no attitude within the pitch-moment budget balances the buoyancy: the guess flies
    # level there (the vehicle rises a little; the NLP finds what it can do instead).
    alpha *= np.clip(np.asarray(speed, dtype=float) / 0.5, 0.0, 1.0)
    th = alpha - gamma
    R = se3.rpy_to_rotmat(np.stack([np.zeros(n), th, psi], axis=1))
    psid = np.gradient(psi, t) if n > 1 else np.zeros(n)
    thd = np.gradient(th, t) if n > 1 else np.zeros(n)
    nu = np.zeros((n, 6))
    nu[:, 0] = speed * np.cos(alpha)
    nu[:, 2] = speed * np.sin(alpha)
    nu[:, 3] = -np.sin(th) * psid
    nu[:, 4] = thd
    nu[:, 5] = np.cos(th) * psid
    return R, nu


# -- the rollout: a guess the model has flown --------------------------------------------------------
def rollout(model, tmax, g0, sample, T: float, d0=None, dt: float = 0.1, lookahead: float = 3.0):
    """Fly the model (under the steady disturbance ``d0`` alone) after a reference ``sample(t) -> states``
    (the guess) for ``T`` seconds:
    the guess's own force as feed-forward plus PD laws on surge, pitch and heading toward line-of-sight
    targets (heading ``psi* - atan(e_y / lookahead)``, pitch ``theta* + atan(e_z / lookahead)``, ``e`` the
    position error in the reference frame), saturated at ``tmax``; classical RK4 on ``(r, q, nu)`` with the
    force held over each step.  Returns ``sample(t)`` of the flown states: a dynamically consistent guess
    (Y = Z = K = 0, the limits kept), which the collocation NLP starts from nearly feasible."""
    m = np.asarray(model.M)
    i_th, i_psi, m_u = float(m[4, 4]), float(m[5, 5]), float(m[0, 0])
    w_att, w_u = 0.8, 0.5
    k_th, d_th = i_th * w_att ** 2, 2.0 * i_th * w_att
    k_ps, d_ps = i_psi * w_att ** 2, 2.0 * i_psi * w_att
    k_u = m_u * w_u
    steps = max(1, int(math.ceil(T / dt)))
    dt = T / steps
    tt = np.arange(steps + 1) * dt
    ref = sample(tt)
    out = np.zeros((steps + 1, NX))
    r = np.asarray(g0[:3, 3], dtype=float).copy()
    q = se3.rotmat_to_quat(g0[:3, :3])
    nu = np.zeros(6)
    nu_dot = model.nu_dot_single
    d0 = [0.0] * 6 if d0 is None else [float(x) for x in d0]

    def deriv(qq, vv, f):
        x, y, z, w = qq
        R = _quat_matrix(qq)
        dr = R @ vv[:3]
        wx, wy, wz = vv[3], vv[4], vv[5]
        dq = 0.5 * np.array([w * wx + y * wz - z * wy, w * wy + z * wx - x * wz, w * wz + x * wy - y * wx,
                             -(x * wx + y * wy + z * wz)])
        return dr, dq, np.array(nu_dot(vv.tolist(), (R[2, 0], R[2, 1], R[2, 2]), f))

    for i in range(steps + 1):
        R = _quat_matrix(q)
        x_ref = ref[i]
        Rs = _quat_matrix(x_ref[3:7])
        e = Rs.T @ (r - x_ref[:3])
        th, ps = math.asin(max(-1.0, min(1.0, -R[2, 0]))), math.atan2(R[1, 0], R[0, 0])
        th_s, ps_s = math.asin(max(-1.0, min(1.0, -Rs[2, 0]))), math.atan2(Rs[1, 0], Rs[0, 0])
        ps_d = ps_s - math.atan2(e[1], lookahead)
        th_d = th_s + math.atan2(e[2], lookahead)
        u_d = x_ref[7] - max(-0.3, min(0.3, 0.2 * e[0]))
        dps = (ps_d - ps + math.pi) % (2.0 * math.pi) - math.pi
        tau = x_ref[13:16] + np.array([k_u * (u_d - nu[0]),
                                       k_th * (th_d - th) - d_th * (nu[4] - x_ref[11]),
                                       k_ps * dps - d_ps * (nu[5] - x_ref[12])])
        tau = np.clip(tau, -tmax, tmax)
        out[i, :3], out[i, 3:7], out[i, 7:13], out[i, 13:16] = r, q, nu, tau
        if i == steps:
            break
        f = (float(tau[0]) + d0[0], d0[1], d0[2], d0[3], float(tau[1]) + d0[4], float(tau[2]) + d0[5])
        d1 = deriv(q, nu, f)
        d2 = deriv(q + 0.5 * dt * d1[1], nu + 0.5 * dt * d1[2], f)
        d3 = deriv(q + 0.5 * dt * d2[1], nu + 0.5 * dt * d2[2], f)
        d4 = deriv(q + dt * d3[1], nu + dt * d3[2], f)
        r = r + dt / 6.0 * (d1[0] + 2.0 * d2[0] + 2.0 * d3[0] + d4[0])
        q = q + dt / 6.0 * (d1[1] + 2.0 * d2[1] + 2.0 * d3[1] + d4[1])
        q /= np.linalg.norm(q)
        nu = nu + dt / 6.0 * (d1[2] + 2.0 * d2[2] + 2.0 * d3[2] + d4[2])

    def flown(t):
        t = np.clip(np.asarray(t, dtype=float), 0.0, T)
        x = np.stack([np.interp(t, tt, out[:, i]) for i in range(NX)], axis=1)
        x[:, 3:7] /= np.linalg.norm(x[:, 3:7], axis=1, keepdims=True)
        return x
    flown.end = out[-1]
    return flown


def _quat_matrix(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def stretched(sample, T_from, T_to):
    """``sample`` (a guess of duration ``T_from``) flown in ``T_to``: the same path, the speeds scaled."""
    c = T_from / T_to

    def s(t):
        x = sample(np.asarray(t) * c)
        x[:, 7:13] *= c          # slower along the same path (accelerations are re-derived by the solver)
        return x
    return s
