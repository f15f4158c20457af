"""The dynamic stage: the paper's extremal turned into a trajectory of the vehicle's own dynamics.

The kinematic plan (paper (8)-(9), Steps 1-4) chooses surge, pitch rate and yaw rate and never
looks at the forces; its time law only stretches time.  The underactuated REMUS (only X, M, N act)
cannot fly most such plans: a kinematic plan has no sideslip in a turn, no angle of attack to hold
depth against the 7 N of buoyancy, pitches as steeply as the path asks (beyond ~55 deg even the
hydrostatic moment exceeds M_max) and slows down where the vehicle needs speed for lift.

This stage solves the optimal control problem of the model itself (``auv_sim.remus100``, paper (5)
with the disturbance ``d`` replaced by its steady part ``d0``, zero by default): state
``x = (r, q, nu, tau_a)`` (position, unit quaternion body-to-NED in
``(x, y, z, w)``, body twist, the actuated forces ``tau_a = (X, M, N)``), control ``tau_a'``,

    ``r' = R(q) nu_v``,  ``q' = q (x) (omega, 0) / 2``,
    ``M nu' = tau + N(nu, eta) + d0``,  ``tau = (X, 0, 0, 0, M, N)``     (paper (5)-(7), Y = Z = K = 0),

minimising the actuator effort ``J = int sum_i (tau_i / tau_max_i)^2 + eps (tau_i' / tau_max_i)^2 dt``
over ``i in {X, M, N}`` (the energy measure of (9)-(11) carried from the twist to the force that
the actuators spend; each axis in units of its own limit, so surge and moments are commensurate;
the small ``eps`` keeps ``tau*`` smooth for the feed-forward), with ``|tau_i| <= margin tau_max_i``,
from rest at the start pose to the goal position with the goal heading, at rest in surge, sway,
roll, pitch and yaw rates (see :class:`Terminal` for why heave and the attitude's pitch and roll
are left free by default).  ``T_f`` is fixed per solve (the kinematic time law's, or the forward
path's); a solve that fails is retried with a longer horizon.

Transcription: direct collocation, Legendre-Gauss-Radau of degree 3 on ``n_intervals`` intervals
(order 5 at the mesh points, L-stable: the lightly damped 0.8 Hz roll mode, far faster than any
manoeuvre, is not resolved on a 1-2 s mesh and must not ring numerically), the NLP laid out stage
by stage (states, then controls and collocation states, constraints gap-closing first) so that
IPOPT's sparse solver and fatrop's Riccati recursion both see its banded structure.  CasADi 3.8
builds the expression graph and its exact derivatives once per problem size and process.

Initial guesses: the kinematic extremal (the paper's first stage, re-timed to ``T``), and a forward
guess (a Dubins path in the horizontal plane with helical turns for steep depth changes, flown at a
cruise speed with the heave row trimmed by the angle of attack).  The kinematic guess is tried
first when it is flyable (forward, within the pitch the moment budget holds), else the forward one.

The steady disturbance ``d0`` (body frame, ``(X, Y, Z, K, M, N)`` [N, N m]; ``steady_disturbance``) is
what a vehicle trimmed at the start knows of its environment: the paper's 5 N of heave disturbance takes
five sevenths of the buoyancy that a calm-water plan spends to climb and that its slow phases fight
nose down.  Planned for it, the unactuated rows balance with ``d0`` instead of zero, and the outer loop's
observer cancels only what differs from it (docs/DYNAMIC_STAGE.md, "Planned for the steady disturbance").
"""

from __future__ import annotations

import functools
import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from auv_msgs_py import se3

from .time_law import SampledPath

__all__ = ['DynamicStageError', 'DynamicTrajectory', 'DynamicResult', 'Terminal', 'solve_dynamic',
           'hold_pitch_bound', 'DEFAULTS', 'feasibility_residual']

ACTUATED = (0, 4, 5)          # X, M, N in tau = (X, Y, Z, K, M, N)
NX = 16                       # r (3), q (4), nu (6), tau_a (3)
DEGREE = 3                    # Radau collocation points per interval
SIZES = (16, 24, 32, 48, 64, 96, 128)   # interval counts with a cached NLP

DEFAULTS = {
    'interval_s': 2.5,        # target mesh width [s]: n_intervals = T / interval_s, rounded up to SIZES
    'force_share': 0.75,      # the plan's X, M, N within this share of the limits (the rest is the feedback's)
    'forward_only': True,     # surge u >= 0 throughout (README: reversing plans are what the LOS loop tracks worst)
    'smoothing': 0.1,         # eps of the cost [s^2]
    'abs_smoothing': 0.01,    # |x| ~ sqrt(x^2 + a^2) in the model's quadratic drag [m/s, rad/s]
    'solver': 'ipopt',        # 'ipopt' or 'fatrop'
    'max_iter': 300,
    'tol': 1e-7,
    'retries': 2,             # longer horizons tried after a failed solve (x 1.5 each)
    'max_guesses': 0,         # guesses tried (each with its retries) before giving up; 0: all of them
    'cruise_speed': 0.8,      # forward guess [m/s]
    'turn_radius': 4.0,       # forward guess [m]
    'glide_max_deg': 15.0,    # forward guess: steeper depth changes get helical turns
    'max_horizon_s': 1200.0,  # longer manoeuvres are refused (the guess's rollout and a 128-interval mesh of
                              # 9+ s: fly them with the kinematic stage or as waypoints)
    'loop_below_m': 5.0,      # a goal nearer than this along the forward path: the loop guess comes first
}


class DynamicStageError(RuntimeError):
    """No dynamically feasible plan was found; the message names the goal and the reason, ``tried`` what
    each attempt reached (the message's last parenthesis)."""

    def __init__(self, message: str, tried: str = ''):
        super().__init__(message)
        self.tried = tried


def _collocation():
    """Radau points ``tau_0 = 0 < tau_1 < .. < tau_d = 1`` and the matrices of the Lagrange basis on them:
    ``C[j, r]`` = derivative of basis ``j`` at point ``r``, ``D[j]`` = basis ``j`` at 1, ``B[j]`` its integral."""
    import casadi as ca
    tau = np.append(0.0, ca.collocation_points(DEGREE, 'radau'))
    C = np.zeros((DEGREE + 1, DEGREE + 1))
    D = np.zeros(DEGREE + 1)
    B = np.zeros(DEGREE + 1)
    for j in range(DEGREE + 1):
        p = np.poly1d([1.0])
        for r in range(DEGREE + 1):
            if r != j:
                p *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        D[j] = p(1.0)
        dp = np.polyder(p)
        C[j] = [dp(t) for t in tau]
        B[j] = np.polyint(p)(1.0)
    return tau, C, D, B


def _lagrange(tau, s):
    """Basis values ``(len(s), d + 1)`` and derivatives at local times ``s`` in ``[0, 1]``."""
    s = np.asarray(s, dtype=float)[:, None]
    n = len(tau)
    L = np.ones((s.shape[0], n))
    dL = np.zeros((s.shape[0], n))
    for j in range(n):
        for r in range(n):
            if r == j:
                continue
            f = (s[:, 0] - tau[r]) / (tau[j] - tau[r])
            # product rule for the derivative, accumulated alongside the product
            dL[:, j] = dL[:, j] * f + L[:, j] / (tau[j] - tau[r])
            L[:, j] = L[:, j] * f
    return L, dL


def hold_pitch_bound(model, limits, margin: float) -> float:
    """Largest ``|theta|`` whose hydrostatic pitch moment ``|W z_G - B z_B| sin(theta)`` the plan's
    share ``margin M_max`` of the pitch moment can hold at rest [rad] (pi/2 if any)."""
    p = model.params
    wz = abs(p.W * p.z_G - p.B * p.z_B)
    m = margin * float(limits.tau_max[4])
    return math.pi / 2 if wz <= m else math.asin(m / wz)


@dataclass(frozen=True)
class Terminal:
    """The end condition of the dynamic plan.

    Always: the goal position, the goal heading (the nose in the goal's vertical plane, pointing
    forward), surge, sway and all three body rates zero.  ``pitch``: None (free: the vehicle arrives
    with the attitude that costs least) or the pitch to arrive with [rad].  Heave is free: a 7 N
    positively buoyant vehicle without heave force cannot be at rest *and* at a depth (there is no
    static balance in calm water: ``W z_G > M_max`` at the nose-down tilt that would balance the
    buoyancy with thrust), so at the goal it rises at most at its terminal rate; what holds it there
    afterwards is the station keeper's steady state.  Roll is not actuated and is free.
    """

    pitch: float | None = None


@functools.lru_cache(maxsize=1)
def _ca():
    import casadi
    return casadi


def _deadline_callback(nx: int, ng: int):
    """An IPOPT iteration callback that stops the solve (``User_Requested_Stop``) once ``perf_counter()``
    passes its ``deadline`` attribute (None: never): the planner's ``max_time`` holds inside an attempt."""
    ca = _ca()

    class DeadlineStop(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.deadline = None
            self.construct('deadline_stop', {})

        def get_n_in(self):
            return ca.nlpsol_n_out()

        def get_n_out(self):
            return 1

        def get_name_in(self, i):
            return ca.nlpsol_out(i)

        def get_name_out(self, i):
            return 'ret'

        def get_sparsity_in(self, i):
            name = ca.nlpsol_out(i)
            if name == 'f':
                return ca.Sparsity.scalar()
            if name in ('x', 'lam_x'):
                return ca.Sparsity.dense(nx)
            if name in ('g', 'lam_g'):
                return ca.Sparsity.dense(ng)
            return ca.Sparsity(0, 0)

        def eval(self, arg):
            return [1 if self.deadline is not None and time.perf_counter() > self.deadline else 0]

    return DeadlineStop()


class _NLP:
    """One collocation NLP for a vehicle, its limits and a number of intervals (built once, reused)."""

    def __init__(self, model, tau_max, n: int, smoothing: float, solver: str, pitch_fixed: bool,
                 max_iter: int, tol: float, abs_smoothing: float, forward_only: bool = False):
        ca = _ca()
        self.n = n
        self.tau_c, C, D, B = _collocation()
        tmax = np.asarray(tau_max, dtype=float)
        self.tmax = tmax
        Mi = ca.DM(np.asarray(model.M_inv))
        xs = ca.SX.sym('x', NX)
        us = ca.SX.sym('u', 3)
        q, nu, ta = xs[3:7], xs[7:13], xs[13:16]
        R = _quat_R(ca, q)
        # |x| in the quadratic drag smoothed (sqrt(x^2 + eps^2)): x|x| is only C1, and the sign flips of its
        # second derivative at 0 (sway, roll, pitch and yaw rates cross zero all the time) stall Newton's method
        e2 = float(abs_smoothing) ** 2
        n0 = model.N_terms(nu[0], nu[1], nu[2], nu[3], nu[4], nu[5], R[2, 0], R[2, 1], R[2, 2],
                           absf=(lambda a: ca.sqrt(a * a + e2)) if e2 > 0.0 else abs)
        ds = ca.SX.sym('d0', 6)     # the steady disturbance, a parameter: one NLP for every d0
        force = ca.vertcat(ta[0] + n0[0], n0[1], n0[2], n0[3], ta[1] + n0[4], ta[2] + n0[5]) + ds
        w = nu[3:6]
        qd = ca.vertcat(0.5 * (q[3] * w + ca.cross(q[0:3], w)), -0.5 * ca.dot(q[0:3], w))
        f = ca.Function('f', [xs, us, ds], [ca.vertcat(R @ nu[0:3], qd, Mi @ force, us)])
        self.f = f
        P = ca.SX.sym('P', 20)      # r0 (3), q0 (4), r_d (3), cos psi_d, sin psi_d, nose_z, h, d0 (6)
        h = P[13]
        w_, g_, eq = [], [], []
        lbg, ubg = [], []

        def con(expr, lo, hi):
            expr = ca.vec(expr)
            m = expr.numel()
            g_.append(expr)
            lo = np.broadcast_to(np.asarray(lo, dtype=float), (m,))
            hi = np.broadcast_to(np.asarray(hi, dtype=float), (m,))
            lbg.append(lo)
            ubg.append(hi)
            eq.extend(bool(a == b) for a, b in zip(lo, hi))

        X = [ca.SX.sym(f'x{k}', NX) for k in range(n + 1)]
        U = [ca.SX.sym(f'u{k}', 3 + DEGREE * NX) for k in range(n)]
        J = 0
        for k in range(n):
            w_ += [X[k], U[k]]
            xk, uk = X[k], U[k][:3]
            Xc = [U[k][3 + j * NX:3 + (j + 1) * NX] for j in range(DEGREE)]
            x_end = D[0] * xk
            for j in range(1, DEGREE + 1):
                x_end = x_end + D[j] * Xc[j - 1]
                J += B[j] * h * (ca.sumsqr(Xc[j - 1][13:16] / tmax) + smoothing * ca.sumsqr(uk / tmax))
            con(X[k + 1] - x_end, 0.0, 0.0)                         # gap-closing first (stage layout)
            if k == 0:
                con(xk[0:7] - P[0:7], 0.0, 0.0)
                con(xk[7:13], 0.0, 0.0)                              # from rest
            for j in range(1, DEGREE + 1):
                xp = C[0, j] * xk
                for r in range(DEGREE):
                    xp = xp + C[r + 1, j] * Xc[r]
                con(h * f(Xc[j - 1], uk, P[14:20]) - xp, 0.0, 0.0)
        xn = X[n]
        w_.append(xn)
        con(xn[0:3] - P[7:10], 0.0, 0.0)
        con(ca.vertcat(xn[7], xn[8], xn[10], xn[11], xn[12]), 0.0, 0.0)   # u, v, p, q, r; heave free
        Rn = _quat_R(ca, xn[3:7])
        nose = Rn[:, 0]
        con(-P[11] * nose[0] + P[10] * nose[1], 0.0, 0.0)                   # in the goal's vertical plane
        if pitch_fixed:
            con(nose[2] - P[12], 0.0, 0.0)
        con(P[10] * nose[0] + P[11] * nose[1], 0.0, np.inf)                 # pointing forward
        self.equality = eq
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        xlb = np.full(NX, -np.inf)
        xub = np.full(NX, np.inf)
        xlb[13:16], xub[13:16] = -tmax, tmax
        if forward_only:
            xlb[7] = 0.0
        ulb = np.full(3 + DEGREE * NX, -np.inf)
        uub = np.full(3 + DEGREE * NX, np.inf)
        for j in range(DEGREE):
            ulb[3 + j * NX + 13:3 + j * NX + 16] = -tmax
            uub[3 + j * NX + 13:3 + j * NX + 16] = tmax
            if forward_only:
                ulb[3 + j * NX + 7] = 0.0
        self.lbx = np.concatenate([np.concatenate([xlb, ulb])] * n + [xlb])
        self.ubx = np.concatenate([np.concatenate([xub, uub])] * n + [xub])
        nlp = {'x': ca.vertcat(*w_), 'f': J, 'g': ca.vertcat(*g_), 'p': P}
        self.stop = None
        if solver == 'fatrop':
            opts = {'structure_detection': 'auto', 'equality': eq, 'expand': True, 'print_time': False,
                    'fatrop.print_level': 0, 'fatrop.max_iter': max_iter, 'fatrop.tol': tol}
        elif solver == 'ipopt':
            self.stop = _deadline_callback(nlp['x'].numel(), nlp['g'].numel())
            opts = {'print_time': False, 'ipopt.print_level': 0, 'ipopt.sb': 'yes', 'ipopt.max_iter': max_iter,
                    'ipopt.tol': tol, 'ipopt.mumps_pivot_order': 5, 'iteration_callback': self.stop}
        else:
            raise ValueError(f"dynamic stage solver must be 'ipopt' or 'fatrop', got {solver!r}")
        self.solver_name = solver
        self.problem = nlp
        self.solver = ca.nlpsol('dynamic_stage', solver, nlp, opts)
        self.per = NX + 3 + DEGREE * NX
        self.lock = threading.Lock()      # one solve at a time per NLP instance (planner node's worker + callers)

    def unpack(self, z):
        z = np.asarray(z, dtype=float).ravel()
        n, per = self.n, self.per
        blocks = z[:n * per].reshape(n, per)
        nodes = np.vstack([blocks[:, :NX], z[n * per:][None, :]])
        udot = blocks[:, NX:NX + 3]
        coll = blocks[:, NX + 3:].reshape(n, DEGREE, NX)
        return nodes, coll, udot

    def pack(self, nodes, coll, udot):
        n = self.n
        blocks = np.concatenate([nodes[:n], udot, coll.reshape(n, DEGREE * NX)], axis=1)
        return np.concatenate([blocks.ravel(), nodes[n]])


def _quat_R(ca, q):
    """Rotation of a (not necessarily unit) quaternion ``(x, y, z, w)``: the homogeneous form, divided by
    ``|q|^2``, is a rotation for any ``q != 0`` (collocation does not keep ``|q| = 1`` exactly)."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    s = 1.0 / (x * x + y * y + z * z + w * w)
    return s * ca.vertcat(
        ca.horzcat(w * w + x * x - y * y - z * z, 2 * (x * y - z * w), 2 * (x * z + y * w)),
        ca.horzcat(2 * (x * y + z * w), w * w - x * x + y * y - z * z, 2 * (y * z - x * w)),
        ca.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), w * w - x * x - y * y + z * z))


_NLPS: dict = {}
_NLPS_LOCK = threading.Lock()


def _nlp(model, tau_max, n, opts, pitch_fixed) -> _NLP:
    key = (tuple(model.params.to_dict().items()), tuple(float(x) for x in tau_max), n, opts['smoothing'],
           opts['solver'], pitch_fixed, opts['max_iter'], opts['tol'], opts['abs_smoothing'],
           bool(opts['forward_only']))
    with _NLPS_LOCK:
        nlp = _NLPS.get(key)
        if nlp is None:
            nlp = _NLPS[key] = _NLP(model, tau_max, n, opts['smoothing'], opts['solver'], pitch_fixed,
                                    opts['max_iter'], opts['tol'], opts['abs_smoothing'], bool(opts['forward_only']))
    return nlp


def _intervals(T: float, interval_s: float) -> int:
    want = T / interval_s
    for n in SIZES:
        if n >= want:
            return n
    return SIZES[-1]


# -- initial guesses ---------------------------------------------------------------------------------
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


def _guess(nlp: _NLP, sample, T: float):
    """The NLP vector from ``sample(t) -> states (len(t), 16)`` at the mesh and collocation times."""
    n, tau = nlp.n, nlp.tau_c
    h = T / n
    tk = np.arange(n + 1) * h
    tc = (np.arange(n)[:, None] + tau[None, 1:]) * h
    X = sample(np.concatenate([tk, tc.ravel()]))
    nodes = X[:n + 1]
    coll = X[n + 1:].reshape(n, DEGREE, NX)
    for k in range(n):                    # collocation quaternions in the node's hemisphere
        for j in range(DEGREE):
            if np.dot(coll[k, j, 3:7], nodes[k, 3:7]) < 0.0:
                coll[k, j, 3:7] *= -1.0
        if np.dot(nodes[k + 1, 3:7], nodes[k, 3:7]) < 0.0:
            nodes[k + 1:, 3:7] *= -1.0
    udot = np.diff(nodes[:, 13:16], axis=0) / h
    return nlp.pack(nodes, coll, udot)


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
    from .time_law import smooth_profile
    rho = float(opts['turn_radius'])
    q0, word, seg, L_h, dz, T = _forward_path(g0, gd, opts, extra_loops)
    L = math.hypot(L_h, dz)
    ramp = _RAMP
    gamma = math.atan2(dz, L_h) if L_h > 0.0 else 0.0

    ts = np.linspace(0.0, T, 801)
    sig, sd, _ = smooth_profile(ts / T, ramp)
    pts = _dubins_sample(q0, word, seg, rho, sig * L_h)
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


def _forward_path(g0, gd, opts, extra_loops: int = 0):
    """The forward guess's path (:func:`forward_sampler`): start ``(x, y, psi)``, Dubins word and
    segments, horizontal length, depth change and duration."""
    rho = float(opts['turn_radius'])
    psi0 = math.atan2(g0[1, 0], g0[0, 0])
    psi1 = math.atan2(gd[1, 0], gd[0, 0])
    q0 = (float(g0[0, 3]), float(g0[1, 3]), psi0)
    word, seg, L_h = _dubins((q0[0], q0[1], psi0), (float(gd[0, 3]), float(gd[1, 3]), psi1), rho)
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


# -- Dubins paths (Shkel and Lumelsky, "Classification of the Dubins set", 2001) ----------------------
def _mod2pi(a):
    return a % (2.0 * math.pi)


def _dubins(q0, q1, rho):
    """The shortest of the six Dubins words from ``(x, y, psi)`` to ``(x, y, psi)`` with turn radius
    ``rho`` (``L``: heading increasing, i.e. to starboard in NED): ``(word, (t, p, q), length)``."""
    dx, dy = q1[0] - q0[0], q1[1] - q0[1]
    D = math.hypot(dx, dy)
    d = D / rho
    th = _mod2pi(math.atan2(dy, dx)) if D > 1e-12 else 0.0
    a, b = _mod2pi(q0[2] - th), _mod2pi(q1[2] - th)
    sa, sb, ca, cb = math.sin(a), math.sin(b), math.cos(a), math.cos(b)
    cab = math.cos(a - b)
    words = {}
    p2 = 2 + d * d - 2 * cab + 2 * d * (sa - sb)
    if p2 >= 0:
        t = math.atan2(cb - ca, d + sa - sb)
        words['LSL'] = (_mod2pi(-a + t), math.sqrt(p2), _mod2pi(b - t))
    p2 = 2 + d * d - 2 * cab + 2 * d * (sb - sa)
    if p2 >= 0:
        t = math.atan2(ca - cb, d - sa + sb)
        words['RSR'] = (_mod2pi(a - t), math.sqrt(p2), _mod2pi(-b + t))
    p2 = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
    if p2 >= 0:
        p = math.sqrt(p2)
        t = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        words['LSR'] = (_mod2pi(-a + t), p, _mod2pi(-_mod2pi(b) + t))
    p2 = -2 + d * d + 2 * cab - 2 * d * (sa + sb)
    if p2 >= 0:
        p = math.sqrt(p2)
        t = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        words['RSL'] = (_mod2pi(a - t), p, _mod2pi(b - t))
    c = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8
    if abs(c) <= 1:
        p = _mod2pi(2 * math.pi - math.acos(c))
        t = _mod2pi(a - math.atan2(ca - cb, d - sa + sb) + p / 2)
        words['RLR'] = (t, p, _mod2pi(a - b - t + p))
    c = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8
    if abs(c) <= 1:
        p = _mod2pi(2 * math.pi - math.acos(c))
        t = _mod2pi(-a - math.atan2(ca - cb, d + sa - sb) + p / 2)
        words['LRL'] = (t, p, _mod2pi(b - a - t + p))
    word, seg = min(words.items(), key=lambda kv: sum(kv[1]))
    return word, seg, sum(seg) * rho


def _advance(x, y, psi, ch, L, rho):
    if ch == 'S':
        return x + L * math.cos(psi), y + L * math.sin(psi), psi
    sg = 1.0 if ch == 'L' else -1.0
    cx, cy = x - sg * rho * math.sin(psi), y + sg * rho * math.cos(psi)
    psi2 = psi + sg * L / rho
    return cx + sg * rho * math.sin(psi2), cy - sg * rho * math.cos(psi2), psi2


def _dubins_sample(q0, word, seg, rho, s):
    """``(x, y, psi)`` at arc lengths ``s`` (sorted) along a Dubins path."""
    lengths = [v * rho for v in seg]
    starts = [0.0, lengths[0], lengths[0] + lengths[1]]
    states = [q0]
    for k in range(2):
        states.append(_advance(*states[k], word[k], lengths[k], rho))
    out = np.zeros((len(s), 3))
    for i, si in enumerate(s):
        k = 2 if si >= starts[2] else (1 if si >= starts[1] else 0)
        out[i] = _advance(*states[k], word[k], min(max(si - starts[k], 0.0), lengths[k]), rho)
    return out


# -- the result ----------------------------------------------------------------------------------------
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
        L, dL = _lagrange(self._tau, s)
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


def _flyable(traj, model, limits, margin) -> bool:
    """Is the kinematic plan a sensible guess: forward on nearly all of it, within the pitch the share of
    the pitch moment holds (plus 10 deg)?"""
    g, V, _ = traj.sample_many(np.linspace(0.0, traj.T_f, 101))
    forward = np.mean(V[:, 0] >= -1e-3) >= 0.9
    pitch = np.abs(np.arcsin(np.clip(-g[:, 2, 0], -1.0, 1.0)))
    return bool(forward and np.max(pitch) <= hold_pitch_bound(model, limits, margin) + math.radians(10.0))


def solve_dynamic(g0, gd, model, limits, margin: float, kinematic=None, terminal: Terminal | None = None,
                  options: dict | None = None, deadline: float | None = None,
                  steady_disturbance=None) -> DynamicResult:
    """The dynamic plan from ``g0`` (at rest) to ``gd`` (module docstring).

    ``kinematic``: the kinematic plan's trajectory (``time_law.Trajectory``), the first guess and the
    first horizon; ``terminal``: :class:`Terminal`; ``options``: over :data:`DEFAULTS`; ``deadline``: a
    ``time.perf_counter()`` value after which no further attempt starts and IPOPT stops the one in
    progress (an iteration callback; fatrop finishes its attempt); ``steady_disturbance``: ``d0`` (6,) in the
    body frame [N, N m] (module docstring), None for calm water.  Raises :class:`DynamicStageError`
    naming the goal and what each attempt reached.
    """
    opts = dict(DEFAULTS, **(options or {}))
    terminal = terminal or Terminal()
    t_start = time.perf_counter()
    # The dynamic plan's own share of the limits, not the time law's margin (which bounds the kinematic
    # plan): at 0.5 of the 7 N thruster the 7 N positively buoyant vehicle can hardly dive (README).
    share = float(opts['force_share'])
    d0 = np.zeros(6) if steady_disturbance is None else np.asarray(steady_disturbance, dtype=float).reshape(6)
    tmax = share * np.asarray(limits.tau_max, dtype=float)[list(ACTUATED)]
    psi_d = math.atan2(gd[1, 0], gd[0, 0])
    nose_z = 0.0 if terminal.pitch is None else -math.sin(terminal.pitch)
    q0 = se3.rotmat_to_quat(g0[:3, :3])
    fwd, T_fwd = forward_sampler(model, tmax, g0, gd, opts, d0)

    # Each guess is flown by the model first (rollout): the NLP then starts nearly feasible, which is what
    # makes it converge on goals whose paths the model cannot follow as drawn.
    def forward(T):
        return rollout(model, tmax, g0, fwd if T == T_fwd else _stretched(fwd, T_fwd, T), T, d0)

    def looped(T):            # built only when tried
        loop, T_loop = forward_sampler(model, tmax, g0, gd, opts, d0, extra_loops=1)
        return rollout(model, tmax, g0, loop if T == T_loop else _stretched(loop, T_loop, T), T, d0)

    guesses = [('forward', forward, T_fwd)]
    if kinematic is not None and kinematic.T_f > 0.0:
        kin = ('kinematic',
               lambda T: rollout(model, tmax, g0, kinematic_sampler(model, tmax, kinematic, T, d0), T, d0),
               kinematic.T_f)
        guesses = [kin] + guesses if _flyable(kinematic, model, limits, share) else guesses + [kin]
    # A near goal at rest: from rest the 7 N of buoyancy lifts the vehicle at once, and only speed (hull
    # lift, thrust along a pitched nose) brings it back down; a few metres give no room to build it, a
    # full turn first does (0.5-3 m ahead: every direct attempt infeasible, the loop planned; 4.5 m: two of three).
    _, _, _, L_h, dz, _ = _forward_path(g0, gd, opts)
    loop_guess = ('loop', looped, _forward_path(g0, gd, opts, extra_loops=1)[-1])
    guesses = [loop_guess] + guesses if math.hypot(L_h, dz) < float(opts['loop_below_m']) else guesses + [loop_guess]
    attempts = []
    if int(opts['max_guesses']) > 0:
        guesses = guesses[:int(opts['max_guesses'])]
    for name, make, T0 in guesses:
        T = T0
        for _ in range(int(opts['retries']) + 1):
            if deadline is not None and time.perf_counter() > deadline:
                break
            if T > float(opts['max_horizon_s']):
                why = f"beyond max_horizon_s={float(opts['max_horizon_s']):g} s"
                attempts.append({'guess': name, 'T': T, 'intervals': 0, 'success': False, 'iterations': 0,
                                 'status': why, 'effort': math.nan})
                break
            n = _intervals(T, float(opts['interval_s']))
            nlp = _nlp(model, tmax, n, opts, terminal.pitch is not None)
            z0 = _guess(nlp, make(T), T)
            p = np.concatenate([g0[:3, 3], q0, gd[:3, 3], [math.cos(psi_d), math.sin(psi_d), nose_z, T / n], d0])
            call = {'x0': z0, 'p': p, 'lbx': nlp.lbx, 'ubx': nlp.ubx, 'lbg': nlp.lbg, 'ubg': nlp.ubg}
            with nlp.lock:
                if nlp.stop is not None:
                    nlp.stop.deadline = deadline
                sol = nlp.solver(**call)
                stats = nlp.solver.stats()
            ok = bool(stats.get('success'))
            status = str(stats.get('return_status'))
            attempts.append({'guess': name, 'T': T, 'intervals': n, 'success': ok,
                             'status': 'stopped at the deadline' if status == 'User_Requested_Stop' else status,
                             'iterations': int(stats.get('iter_count', -1)), 'effort': float(sol['f'])})
            if ok:
                nodes, coll, _ = nlp.unpack(sol['x'])
                traj = DynamicTrajectory(model, limits, share, T, nlp.tau_c, nodes, coll, d0)
                tt = np.linspace(0.0, T, 8 * n + 1)
                g, V, _ = traj.sample_many(tt)
                tau = traj.tau_star(tt)
                power = np.abs(tau[:, 0] * V[:, 0]) + np.abs(tau[:, 4] * V[:, 4]) + np.abs(tau[:, 5] * V[:, 5])
                energy = float(np.trapezoid(power, tt))
                return DynamicResult(traj, float(sol['f']), energy, name, attempts[-1]['iterations'],
                                     time.perf_counter() - t_start, attempts, feasibility_residual(traj),
                                     float(np.mean(V[:, 0] < -0.05)))
            T *= 1.5
    tried = '; '.join(f"{a['guess']} T={a['T']:.1f} s: {a['status']}" for a in attempts) or 'no attempt (deadline)'
    raise DynamicStageError(f'dynamic stage: no feasible plan to {np.round(gd[:3, 3], 3).tolist()} '
                            f'(heading {math.degrees(psi_d):.1f} deg) within the limits x {share:g} ({tried})', tried)


def _stretched(sample, T_from, T_to):
    c = T_from / T_to

    def s(t):
        x = sample(np.asarray(t) * c)
        x[:, 7:13] *= c          # slower along the same path (accelerations are re-derived by the solver)
        return x
    return s
