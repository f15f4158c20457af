"""Baseline: the planner's optimal control problem by direct multiple shooting in CasADi + IPOPT.

The same problem as ``auv_planner.planner.plan`` (paper (8), (9), MATH.md): minimise
``J = int_0^1 sum_i c_i u_i^2 ds`` subject to ``r' = R v``, ``R' = R w^``, ``g(0) = g0``, ``g(1) = gd``,
twists on the actuated directions only.  Transcription: ``N`` intervals (default 200) with
piecewise-constant controls, one classical RK4 step per interval on the 12 states ``(r, R)``
(row-major ``R``), shooting nodes as NLP variables, continuity as equality constraints.  End
condition: ``r_N = r_d`` and ``vee(R_d^T R_N - R_N^T R_d) / 2 = 0`` (three independent equations;
nine entry-wise ones would violate LICQ), with ``tr(R_d^T R_N) >= 1`` (angle below 90 deg) to
exclude the rotations by pi that also zero the skew part.  Cost: ``h sum_k sum_i c_i u_ik^2``
(exact for piecewise-constant controls).

Initial guess, as a CasADi user would start it: the straight line and the slerp
``R(s) = R0 exp(s log(R0^T Rd))`` at the nodes, controls from that path (body velocity of the
straight line, constant body rate of the slerp, unactuated directions zeroed).

The NLP is built once per (weights, actuation, N) with the goal as a parameter, and reused: only
the solve is timed.  CasADi is a benchmark dependency (requirements.lock), not a runtime one.

:class:`IpoptQuatBaseline` is a tighter transcription of the same problem (issue 18): a unit
quaternion instead of the 9 entries of ``R`` (7 states a node), the NLP one SX graph, and ``N`` per goal
(:func:`mesh_for_goal`: 4 intervals per unit of the saddle rate, in [40, 200]); its cost is above ours by
its coarser transcription (~1e-4..1e-3 at the smaller N).
"""

from __future__ import annotations

import math
import time

import numpy as np

from auv_msgs_py import se3

__all__ = ['IpoptBaseline', 'IpoptQuatBaseline', 'mesh_for_goal']


class IpoptBaseline:
    """Direct multiple shooting of the planner's problem; ``solve(g0, gd)`` -> dict."""

    def __init__(self, weights=(1.0,) * 6, actuation: str = 'underactuated', N: int = 200,
                 ipopt_options: dict | None = None):
        import casadi as ca

        self.ca = ca
        self.N = N
        self.weights = np.asarray(weights, dtype=float)
        self.act = np.ones(6, dtype=bool) if actuation == 'full' else np.array([1, 0, 0, 0, 1, 1], dtype=bool)
        nu = int(self.act.sum())
        h = 1.0 / N
        x = ca.SX.sym('x', 12)
        u = ca.SX.sym('u', nu)
        v, w = _twist(ca, self.act, u)

        def f(xx):
            R = ca.reshape(xx[3:], 3, 3).T                         # row-major storage
            W = ca.vertcat(ca.horzcat(0, -w[2], w[1]), ca.horzcat(w[2], 0, -w[0]), ca.horzcat(-w[1], w[0], 0))
            dR = R @ W
            return ca.vertcat(R @ v, ca.reshape(dR.T, 9, 1))

        step = ca.Function('step', [x, u], [_rk4(f, x, h)])
        X, U, P, g, J = _shooting(ca, step, 12, nu, N, self.weights[self.act], 24)   # P: x0 (12), xd (12)
        RN = ca.reshape(X[3:, N], 3, 3).T
        Rd = ca.reshape(P[15:], 3, 3).T
        E = Rd.T @ RN
        g.append(X[:3, N] - P[12:15])
        g.append(0.5 * ca.vertcat(E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]))
        n_eq = 12 * (N + 1) + 6
        g.append(ca.trace(E))
        self.n_eq = n_eq
        opts = _ipopt_opts(ipopt_options)
        nlp = {'x': ca.vertcat(ca.reshape(X, -1, 1), ca.reshape(U, -1, 1)), 'f': J, 'g': ca.vertcat(*g), 'p': P}
        self.solver = ca.nlpsol('ipopt_ms', 'ipopt', nlp, opts)
        self.nx = 12 * (N + 1)
        self.nu = nu

    def initial_guess(self, g0, gd) -> np.ndarray:
        """Straight line + slerp at the nodes, controls from that path (module doc)."""
        N = self.N
        s = np.linspace(0.0, 1.0, N + 1)
        R0, Rd = g0[:3, :3], gd[:3, :3]
        dr = gd[:3, 3] - g0[:3, 3]
        w = se3.so3_log(R0.T @ Rd)
        R = R0 @ se3.so3_exp(s[:, None] * w)
        p = g0[:3, 3] + s[:, None] * dr
        X = np.concatenate([p, R.reshape(N + 1, 9)], axis=1)       # (N+1, 12), row-major R
        return np.concatenate([X.reshape(-1), _guess_controls(R0, dr, w, s, self.act)])

    def solve(self, g0, gd) -> dict:
        """Solve from the straight-line guess; returns ``cost, success, status, time_s, iterations,
        endpoint_error`` (``|log(gd^-1 g_N)|`` of the NLP's own end state)."""
        g0 = np.eye(4) if g0 is None else np.asarray(g0, dtype=float)
        gd = np.asarray(gd, dtype=float)
        pvec = np.concatenate([g0[:3, 3], g0[:3, :3].reshape(9), gd[:3, 3], gd[:3, :3].reshape(9)])
        lbg = np.concatenate([np.zeros(self.n_eq), [1.0]])
        ubg = np.concatenate([np.zeros(self.n_eq), [np.inf]])
        x0 = self.initial_guess(g0, gd)
        t0 = time.perf_counter()
        sol = self.solver(x0=x0, p=pvec, lbg=lbg, ubg=ubg)
        dt = time.perf_counter() - t0
        st = self.solver.stats()
        xs = np.asarray(sol['x']).reshape(-1)
        xN = xs[12 * self.N:12 * (self.N + 1)]
        RN = xN[3:].reshape(3, 3)
        U, S, Vt = np.linalg.svd(RN)
        gN = se3.make_pose(U @ Vt, xN[:3])
        return {'cost': float(sol['f']), 'success': bool(st['success']), 'status': st['return_status'],
                'time_s': dt, 'iterations': int(st.get('iter_count', -1)),
                'endpoint_error': float(np.linalg.norm(se3.log(se3.inverse(gd) @ gN)))}


def mesh_for_goal(g0, gd, weights=(1.0,) * 6, actuation: str = 'underactuated', n_min: int = 40,
                  n_max: int = 200, per_rate: float = 4.0) -> int:
    """The tight baseline's ``N`` for a goal: ``per_rate`` intervals per unit of the saddle rate
    ``lambda = |dr| sqrt(c_u / c_turn)`` (the boundary layers are ~1/lambda wide), in [n_min, n_max],
    rounded up to a multiple of 10 (few distinct NLPs to build)."""
    from auv_planner.starts import stiffness
    g0 = np.eye(4) if g0 is None else np.asarray(g0, dtype=float)
    lam = stiffness(se3.inverse(g0) @ np.asarray(gd, dtype=float), np.asarray(weights, dtype=float), actuation)
    return int(min(n_max, max(n_min, 10 * math.ceil(per_rate * lam / 10.0))))


class IpoptQuatBaseline:
    """A tighter transcription of the same problem: state ``(r, q)`` with a unit quaternion (7 states a
    node, not 12), the whole NLP one SX graph, ``N`` chosen per goal (:func:`mesh_for_goal`); ``solve(g0,
    gd)`` -> the same dict as :class:`IpoptBaseline` (and ``N``).

    One RK4 step per interval of ``r' = R(q) v``, ``q' = q (x) (w, 0) / 2``, the quaternion normalised
    after each step (so every node is a unit quaternion); end condition ``r_N = r_d`` and the vector part
    of ``conj(q_d) (x) q_N`` zero (three equations, whose only solutions are ``q_N = +-q_d``: no
    rotation-by-pi branch to exclude).  Controls piecewise constant, cost ``h sum_k sum_i c_i u_ik^2``,
    the same straight-line + slerp guess.  The NLP of each ``N`` is built once and reused.
    """

    def __init__(self, weights=(1.0,) * 6, actuation: str = 'underactuated', ipopt_options: dict | None = None):
        self.weights = np.asarray(weights, dtype=float)
        self.actuation = actuation
        self.act = np.ones(6, dtype=bool) if actuation == 'full' else np.array([1, 0, 0, 0, 1, 1], dtype=bool)
        self.nu = int(self.act.sum())
        self.opts = _ipopt_opts(ipopt_options)
        self._solvers = {}

    def _solver(self, N: int):
        if N in self._solvers:
            return self._solvers[N]
        import casadi as ca
        nu, h = self.nu, 1.0 / N
        x = ca.SX.sym('x', 7)                                       # r (3), q = (x, y, z, w)
        u = ca.SX.sym('u', nu)
        v, w = _twist(ca, self.act, u)

        def rot(qv, qs, a):                                         # R(q) a
            t = 2.0 * ca.cross(qv, a)
            return a + qs * t + ca.cross(qv, t)

        def f(xx):
            qv, qs = xx[3:6], xx[6]
            return ca.vertcat(rot(qv, qs, v), 0.5 * (qs * w + ca.cross(qv, w)), -0.5 * ca.dot(qv, w))

        xn = _rk4(f, x, h)
        step = ca.Function('step', [x, u], [ca.vertcat(xn[:3], xn[3:] / ca.norm_2(xn[3:]))])
        X, U, P, g, J = _shooting(ca, step, 7, nu, N, self.weights[self.act], 14)     # P: x0 (7), xd (7)
        qNv, qNs, qdv, qds = X[3:6, N], X[6, N], P[10:13], P[13]
        g.append(X[:3, N] - P[7:10])
        g.append(qds * qNv - qNs * qdv - ca.cross(qdv, qNv))
        nlp = {'x': ca.vertcat(ca.reshape(X, -1, 1), ca.reshape(U, -1, 1)), 'f': J, 'g': ca.vertcat(*g), 'p': P}
        self._solvers[N] = ca.nlpsol(f'ipopt_quat_{N}', 'ipopt', nlp, self.opts)
        return self._solvers[N]

    def initial_guess(self, g0, gd, N: int) -> np.ndarray:
        """Straight line + slerp at the nodes (the quaternion continuous from ``q0``), controls from that path."""
        s = np.linspace(0.0, 1.0, N + 1)
        R0 = g0[:3, :3]
        dr = gd[:3, 3] - g0[:3, 3]
        w = se3.so3_log(R0.T @ gd[:3, :3])
        th = np.linalg.norm(w)
        axis = w / th if th > 0.0 else np.zeros(3)
        dq = np.concatenate([np.sin(0.5 * s * th)[:, None] * axis, np.cos(0.5 * s * th)[:, None]], axis=1)
        q0 = se3.rotmat_to_quat(R0)
        q = _qmul(np.broadcast_to(q0, dq.shape), dq)
        p = g0[:3, 3] + s[:, None] * dr
        X = np.concatenate([p, q], axis=1)
        return np.concatenate([X.reshape(-1), _guess_controls(R0, dr, w, s, self.act)])

    def solve(self, g0, gd, N: int | None = None) -> dict:
        g0 = np.eye(4) if g0 is None else np.asarray(g0, dtype=float)
        gd = np.asarray(gd, dtype=float)
        N = mesh_for_goal(g0, gd, self.weights, self.actuation) if N is None else int(N)
        solver = self._solver(N)
        q0, qd = se3.rotmat_to_quat(g0[:3, :3]), se3.rotmat_to_quat(gd[:3, :3])
        pvec = np.concatenate([g0[:3, 3], q0, gd[:3, 3], qd])
        x0 = self.initial_guess(g0, gd, N)
        t0 = time.perf_counter()
        sol = solver(x0=x0, p=pvec, lbg=0.0, ubg=0.0)
        dt = time.perf_counter() - t0
        st = solver.stats()
        xN = np.asarray(sol['x']).reshape(-1)[7 * N:7 * (N + 1)]
        gN = se3.make_pose(se3.quat_to_rotmat(xN[3:] / np.linalg.norm(xN[3:])), xN[:3])
        return {'cost': float(sol['f']), 'success': bool(st['success']), 'status': st['return_status'],
                'time_s': dt, 'iterations': int(st.get('iter_count', -1)), 'N': N,
                'endpoint_error': float(np.linalg.norm(se3.log(se3.inverse(gd) @ gN)))}


def _ipopt_opts(ipopt_options: dict | None) -> dict:
    opts = {'ipopt.print_level': 0, 'print_time': False, 'ipopt.sb': 'yes', 'ipopt.max_iter': 3000}
    if ipopt_options:
        opts.update({f'ipopt.{k}': v for k, v in ipopt_options.items()})
    return opts


def _twist(ca, act, u):
    """The body twist ``(v, w)`` of the controls ``u`` on the actuated axes ``act`` (zero elsewhere)."""
    xi, k = [], 0
    for i in range(6):
        if act[i]:
            xi.append(u[k])
            k += 1
        else:
            xi.append(ca.SX(0))
    return ca.vertcat(*xi[:3]), ca.vertcat(*xi[3:])


def _rk4(f, x, h):
    """One classical RK4 step of ``x' = f(x)``."""
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    return x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def _shooting(ca, step, n_state, nu, N, cw, n_param):
    """Multiple shooting over ``N`` intervals of ``h = 1/N``: node states ``X``, controls ``U``, parameters
    ``P`` (the start state first), the constraints ``g`` (start, then every join) and the cost
    ``J = h sum_k sum_i c_i u_ik^2``."""
    h = 1.0 / N
    X = ca.SX.sym('X', n_state, N + 1)
    U = ca.SX.sym('U', nu, N)
    P = ca.SX.sym('P', n_param)
    g = [X[:, 0] - P[:n_state]]
    J = 0
    for kk in range(N):
        g.append(X[:, kk + 1] - step(X[:, kk], U[:, kk]))
        J += h * ca.sum1(cw * U[:, kk] ** 2)
    return X, U, P, g, J


def _guess_controls(R0, dr, w, s, act):
    """The straight-line + slerp guess's controls: the body twist at each interval's middle (flattened)."""
    sm = 0.5 * (s[:-1] + s[1:])
    Rm = R0 @ se3.so3_exp(sm[:, None] * w)
    v = np.einsum('kji,j->ki', Rm, dr)
    return np.concatenate([v, np.broadcast_to(w, v.shape)], axis=1)[:, act].reshape(-1)


def _qmul(a, b):
    """Quaternion products ``a (x) b`` of ``(n, 4)`` arrays, order ``(x, y, z, w)``."""
    av, as_, bv, bs = a[:, :3], a[:, 3:], b[:, :3], b[:, 3:]
    return np.concatenate([as_ * bv + bs * av + np.cross(av, bv), as_ * bs - np.sum(av * bv, axis=1, keepdims=True)],
                          axis=1)


if __name__ == '__main__':        # one solve of the README turning goal, as JSON (make bench runs every script)
    import json
    gd = se3.make_pose(se3.rpy_to_rotmat(np.radians([0.0, 10.0, 150.0])), np.array([5.0, 15.0, 2.0]))
    print(json.dumps({'ipopt': IpoptBaseline().solve(None, gd), 'ipopt_tight': IpoptQuatBaseline().solve(None, gd)}))
