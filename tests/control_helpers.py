"""Shared helpers of the tests: analytic references (no planner needed)."""

import numpy as np

from auv_msgs_py import se3


class StraightLine:
    """Rest-to-rest straight run along body x from ``g0``: ``s = 3x^2 - 2x^3``, ``x = t / T_f``.

    The Trajectory contract of auv_planner: ``sample(t)`` / ``sample_many(t)`` -> ``(g*, V*, V*')``;
    before 0 the start at rest, after ``T_f`` the goal at rest.
    """

    def __init__(self, length=20.0, T_f=30.0, g0=None):
        self.length, self.T_f = float(length), float(T_f)
        self.g0 = np.eye(4) if g0 is None else np.asarray(g0, dtype=float)

    def sample_many(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        x = np.clip(t / self.T_f, 0.0, 1.0)
        inside = (t > 0.0) & (t < self.T_f)
        s = 3 * x ** 2 - 2 * x ** 3
        sd = np.where(inside, (6 * x - 6 * x ** 2) / self.T_f, 0.0)
        sdd = np.where(inside, (6 - 12 * x) / self.T_f ** 2, 0.0)
        xi = np.zeros((t.size, 6))
        xi[:, 0] = self.length
        g = self.g0 @ se3.exp(xi * s[:, None])
        V = xi * sd[:, None]
        Vd = xi * sdd[:, None]
        return g, V, Vd

    def sample(self, t):
        g, V, Vd = self.sample_many(np.array([float(t)]))
        return g[0], V[0], Vd[0]


def straight_reference(T=2.0, dt=0.01):
    """x = t^2/10 for t < 5 s, then 1 m/s: a simple surge manoeuvre as samples (t, g, V, V_dot)."""
    t = np.arange(int(round(T / dt)) + 1) * dt
    g = np.tile(np.eye(4), (len(t), 1, 1))
    g[:, 0, 3] = np.where(t < 5, t ** 2 / 10, 2.5 + (t - 5))
    V = np.zeros((len(t), 6))
    V[:, 0] = np.minimum(t / 5, 1.0)
    V_dot = np.zeros((len(t), 6))
    V_dot[:, 0] = np.where(t < 5, 0.2, 0.0)
    return t, g, V, V_dot
