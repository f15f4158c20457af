"""The dynamic stage's transcription: direct collocation of the optimal control problem of
:mod:`dynamic` (the vehicle model, paper (5)-(7), with the steady disturbance ``d0``) as one NLP.

Legendre-Gauss-Radau of degree 3 on ``n_intervals`` intervals (order 5 at the mesh points, L-stable:
the lightly damped 0.8 Hz roll mode, far faster than any manoeuvre, is not resolved on a 1-2 s mesh and
must not ring numerically), the NLP laid out stage by stage (states, then controls and collocation
states, constraints gap-closing first) so that IPOPT's sparse solver and fatrop's Riccati recursion
both see its banded structure.  CasADi 3.8 builds the expression graph and its exact derivatives once
per problem size and process (:func:`cached_nlp`).

Also the state layout ``x = (r, q, nu, tau_a)`` (:data:`NX`, :data:`ACTUATED`), the Lagrange basis
the trajectory is interpolated with (:func:`lagrange_basis`) and the NLP vector of a guess
(:func:`guess_vector`).
"""

from __future__ import annotations

import functools
import threading
import time

import numpy as np

__all__ = ['ACTUATED', 'NX', 'DEGREE', 'SIZES', 'lagrange_basis', 'cached_nlp', 'mesh_intervals', 'guess_vector']

ACTUATED = (0, 4, 5)          # X, M, N in tau = (X, Y, Z, K, M, N)
NX = 16                       # r (3), q (4), nu (6), tau_a (3)
DEGREE = 3                    # Radau collocation points per interval
SIZES = (16, 24, 32, 48, 64, 96, 128)   # interval counts with a cached NLP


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


def lagrange_basis(tau, s):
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


@functools.lru_cache(maxsize=1)
def _ca():
    import casadi
    return casadi


def _deadline_callback(nx: int, ng: int):
    """An IPOPT iteration callback that stops the solve (``User_Requested_Stop``) once ``perf_counter()``
    passes its ``deadline`` attribute (None: never) or its ``cancel`` (None or a callable) says so: the planner's
    ``max_time`` holds inside an attempt, and a node that is stopping is not left inside IPOPT."""
    ca = _ca()

    class DeadlineStop(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.deadline = None
            self.cancel = None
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
            late = self.deadline is not None and time.perf_counter() > self.deadline
            return [1 if late or (self.cancel is not None and self.cancel()) else 0]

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


def cached_nlp(model, tau_max, n, opts, pitch_fixed) -> _NLP:
    """The collocation NLP of ``n`` intervals for the vehicle, its force limits ``tau_max`` and the options
    ``opts`` (:data:`dynamic.DEFAULTS`), built once per process and reused (thread-safe)."""
    key = (tuple(model.params.to_dict().items()), tuple(float(x) for x in tau_max), n, opts['smoothing'],
           opts['solver'], pitch_fixed, opts['max_iter'], opts['tol'], opts['abs_smoothing'],
           bool(opts['forward_only']))
    with _NLPS_LOCK:
        nlp = _NLPS.get(key)
        if nlp is None:
            nlp = _NLPS[key] = _NLP(model, tau_max, n, opts['smoothing'], opts['solver'], pitch_fixed,
                                    opts['max_iter'], opts['tol'], opts['abs_smoothing'], bool(opts['forward_only']))
    return nlp


def mesh_intervals(T: float, interval_s: float) -> int:
    """The interval count for a horizon ``T`` [s]: the smallest of :data:`SIZES` with intervals of at most
    ``interval_s`` (the largest beyond them)."""
    want = T / interval_s
    for n in SIZES:
        if n >= want:
            return n
    return SIZES[-1]


def guess_vector(nlp: _NLP, sample, T: float):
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
