"""Shared helpers of the tests/test_control_*.py files: an analytic reference (no planner needed)."""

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
