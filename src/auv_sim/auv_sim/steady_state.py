"""The steady states of the underactuated vehicle under a constant body-fixed disturbance: how
well it can hold a point at all.

A vehicle with only ``X``, ``M``, ``N`` (``Y = Z = K = 0``) cannot in general stay at rest: the
body-fixed sway and heave forces, the net buoyancy ``B - W`` and the righting moment ``W z_G`` must
be balanced by the attitude and by hydrodynamic forces, which need motion.  What it can do is a
*steady state*: a constant body twist ``nu`` while the attitude turns about the world vertical at a
constant rate ``Omega`` (the down vector ``k = R^T e3`` is then fixed in the body frame and the
angular velocity is ``omega = Omega k``).  With ``M nu' = tau + N(nu, eta) + d`` (paper (5)-(6)) and
``nu' = 0`` a steady state solves

    ``N(nu, k) + d + tau = 0``,   ``nu = (u, v, w, Omega k)``,   ``tau = (X, 0, 0, 0, M, N)``,
    ``k . (u, v, w) = 0`` (no vertical speed: the depth holds),

with ``k = (-sin theta, sin phi cos theta, cos phi cos theta)`` (pitch ``theta``, roll ``phi``).  The
rows ``Y, Z, K`` and the depth condition fix four of the six unknowns ``(u, v, w, theta, phi, Omega)``;
``X``, ``M``, ``N`` follow from their rows and must lie within the limits.  The vehicle then runs
round a horizontal circle at the speed ``|(u, v, w)|`` (horizontal, by the depth condition) with the
radius ``|(u, v, w)| / |Omega|``; its centre can be the goal, so the radius is the position error of
that steady state.  The vehicle's position relative to the centre is fixed in the body frame,
``rho_b = -(k x (u, v, w)) / Omega`` (:attr:`HoldSolution.offset_b`: the centre is where
``r - R rho_b`` is).  ``Omega = 0`` with ``(u, v, w) = 0`` is the static hover (error 0), which exists
only where the sway and roll rows balance at rest (the paper's ``z_G = 0`` vehicle heels into the
sway force; REMUS's righting moment ``W z_G`` does not let it).

:func:`best_hold` finds the steady state of least error in two families: the *hover* (``u = 0``: the
vehicle drives nowhere, the spin circles the drift the unbalanced sway leaves) and the *circle*
(``u`` free).  A damped Newton solve of the four equations for ``(v, w, theta, phi)`` at each point of
a grid of ``(Omega, u)`` (both pitch branches) finds the feasible regions; a pattern search in the
``(Omega, u)`` plane (``Omega`` alone for the hover), each point a warm-started Newton solve, then
walks from the best point of each spin sign and pitch branch to the least radius within the limits
(the optimum usually lies where ``M`` and ``N`` reach their limits).  The hover is chosen where it
exists and is within ``hover_slack`` of the best circle.  The kernels are compiled with numba where it
is there (``auv_msgs_py.se3_kernels.jit``; the same code runs as Python without it): about 2-5 ms a
call.

Hand-computable checks (``tests/test_steady_state.py``): the balance at rest (:func:`static_hover`) is
``(W - B) cos theta + d_Z = 0``, ``X = (W - B) sin theta - d_X``, ``M = W z_G sin theta - d_M``, so a
hover exists for ``d_Z`` in ``[|W - B| cos theta_M, |W - B|]`` with ``W z_G sin theta_M = M_max``:
[3.96, 7.00] N for REMUS.  Calm water: no hover (``W z_G = 5.86 N m > 4.83 N m``); the best circle is
0.483 m (0.38 rad/s, 0.184 m/s, -52.8 deg, ``M`` and ``N`` at their limits).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from auv_msgs_py.se3_kernels import jit as _jit

from . import run_kernels
from .remus100 import Remus100
from .run_kernels import N0_j

__all__ = ['HoldSolution', 'best_hold', 'hold_options', 'static_hover', 'steady_rows', 'as_input_limits',
           'unsupported_model', 'tilt_bound']

_DEPTH_SCALE = 100.0       # N per m/s: the depth condition's weight against the force rows
_TOL = 1e-8                # residual of an accepted steady state [N]
_OMEGA_MIN = 0.02          # rad/s: slower turns are not circles worth the name (the radius grows as 1/Omega)
_OMEGA_MAX = 1.5
_U_MAX = 1.0               # m/s: bound of the search (the optimum is far slower)
_ROLL_MAX = 0.6            # rad: heel of an accepted steady state (an upright vehicle)
_PITCH_MAX = 1.45          # rad: short of vertical
_OMEGA_GRID = (0.08, 0.15, 0.22, 0.3, 0.38, 0.46, 0.56, 0.7)
_U_GRID = (-0.25, -0.15, -0.08, -0.03, 0.0, 0.03, 0.08, 0.15, 0.25)
_NEWTON_ITERS = 15         # from a grid point's first guess
_WARM_ITERS = 12           # from a neighbour's solution (the pattern search)
_MAX_EVALS = 400           # pattern-search points per start
_STEP_MIN = 1e-6           # rad/s (and m/s): the pattern search's last step


@dataclass(frozen=True)
class HoldSolution:
    """A steady state (module docstring).

    ``mode``: ``'hover'`` (``u = 0``: the vehicle drives nowhere, the spin circles the sway drift),
    ``'circle'`` (it moves along its nose round the goal) or ``'none'`` (no steady state within the
    limits; ``error_m`` is then ``inf``).  ``error_m``: the circle's radius about the goal [m] (0 for a
    static hover); ``pitch``, ``roll`` [rad]; ``yaw_rate``: ``Omega`` [rad/s] (NED: + turns clockwise
    seen from above); ``speed``: ``|(u, v, w)|`` [m/s]; ``nu`` (6,) the body twist; ``tau`` (6,) the
    inputs ``(X, 0, 0, 0, M, N)``; ``down``: ``k = R^T e3`` (3,); ``offset_b``: the vehicle's position
    relative to the circle's centre in body axes [m] (3,); ``limits``: the ``(X, M, N)`` bounds it was
    found within [N, N m].
    """

    mode: str
    error_m: float
    pitch: float = 0.0
    roll: float = 0.0
    yaw_rate: float = 0.0
    speed: float = 0.0
    nu: tuple = (0.0,) * 6
    tau: tuple = (0.0,) * 6
    down: tuple = (0.0, 0.0, 1.0)
    offset_b: tuple = (0.0, 0.0, 0.0)
    limits: tuple = field(default=(0.0, 0.0, 0.0), compare=False)

    @property
    def feasible(self) -> bool:
        return self.mode != 'none'

    def as_dict(self) -> dict:
        """Plain floats and lists (JSON-ready; ``error_m`` None when there is no steady state)."""
        return {'mode': self.mode, 'error_m': self.error_m if math.isfinite(self.error_m) else None,
                'pitch_rad': self.pitch, 'roll_rad': self.roll, 'yaw_rate_rad_s': self.yaw_rate,
                'speed_m_s': self.speed, 'nu': list(self.nu), 'tau': list(self.tau), 'offset_b': list(self.offset_b)}


def unsupported_model(model) -> str | None:
    """Why :func:`best_hold` cannot take ``model`` (None when it can): it needs Prestero's form."""
    if not isinstance(model, Remus100) or getattr(model._N0, '__func__', None) is not Remus100._N0_prestero:
        return 'the vehicle is not in Prestero form (x_G = y_G = 0, origin at the CB)'
    return None


def as_input_limits(limits, margins=(0.0, 0.0, 0.0)) -> tuple[float, float, float]:
    """``(X_max, M_max, N_max)`` [N, N m, N m] of ``limits`` (an ``ActuatorLimits``, a 6-sequence
    ``tau_max`` or a 3-sequence), each less its margin (never below 0)."""
    tm = getattr(limits, 'tau_max', limits)
    tm = [float(x) for x in np.asarray(tm, dtype=float).ravel()]
    if len(tm) == 6:
        tm = [tm[0], tm[4], tm[5]]
    mg = [float(x) for x in np.asarray(margins, dtype=float).ravel()]
    if len(tm) != 3 or len(mg) != 3 or not all(math.isfinite(x) and x >= 0.0 for x in tm + mg):
        raise ValueError(f'limits and margins must give finite X, M, N bounds >= 0, got {tm!r} and {mg!r}')
    return tuple(max(0.0, a - b) for a, b in zip(tm, mg))


# -- the compiled kernels (scalar code; numba where it is there) -------------------------------------------------

@_jit
def _rows(P, d, u, v, w, th, ph, om):
    """The unactuated rows ``Y, Z, K`` of ``N(nu, k) + d``, 100 x the vertical speed, and the inputs ``X, M, N``."""
    ct = math.cos(th)
    k1, k2, k3 = -math.sin(th), math.sin(ph) * ct, math.cos(ph) * ct
    X, Y, Z, K, M, N = N0_j(P, 0, u, v, w, om * k1, om * k2, om * k3, k1, k2, k3)
    return (Y + d[1], Z + d[2], K + d[3], _DEPTH_SCALE * (k1 * u + k2 * v + k3 * w),
            -(X + d[0]), -(M + d[4]), -(N + d[5]))


@_jit
def _solve4(A, b):
    """``A x = b`` for 4x4 ``A`` by Gaussian elimination with partial pivoting (``b`` overwritten by ``x``)."""
    for c in range(4):
        piv = c
        for r in range(c + 1, 4):
            if abs(A[r, c]) > abs(A[piv, c]):
                piv = r
        if A[piv, c] == 0.0:
            return False
        if piv != c:
            for k in range(4):
                A[c, k], A[piv, k] = A[piv, k], A[c, k]
            b[c], b[piv] = b[piv], b[c]
        for r in range(c + 1, 4):
            f = A[r, c] / A[c, c]
            for k in range(c, 4):
                A[r, k] -= f * A[c, k]
            b[r] -= f * b[c]
    for c in range(3, -1, -1):
        s = b[c]
        for k in range(c + 1, 4):
            s -= A[c, k] * b[k]
        b[c] = s / A[c, c]
    return True


@_jit
def _newton(P, d, om, u, z, iters, out):
    """Damped Newton on ``F(v, w, theta, phi) = 0`` at ``(om, u)`` from ``z`` (4,, updated in place);
    ``out`` (4,) = (largest residual, X, M, N) at the end."""
    J = np.empty((4, 4))
    A = np.empty((4, 4))
    g = np.empty(4)
    F = np.empty(4)
    lim = (0.05, 0.05, 0.25, 0.25)
    h = 1e-7
    r = _rows(P, d, u, z[0], z[1], z[2], z[3], om)
    for _ in range(iters):
        res = 0.0
        for i in range(4):
            F[i] = r[i]
            res = max(res, abs(r[i]))
        if res < 1e-12:
            break
        for j in range(4):
            z[j] += h
            rj = _rows(P, d, u, z[0], z[1], z[2], z[3], om)
            z[j] -= h
            for i in range(4):
                J[i, j] = (rj[i] - F[i]) / h
        # Levenberg-Marquardt normal equations (the drag terms' slope vanishes at rest)
        for i in range(4):
            s = 0.0
            for k in range(4):
                s += J[k, i] * F[k]
            g[i] = -s
            for j in range(4):
                s = 0.0
                for k in range(4):
                    s += J[k, i] * J[k, j]
                A[i, j] = s
            A[i, i] += 1e-10
        if not _solve4(A, g):
            break
        for i in range(4):
            step = g[i]
            if not math.isfinite(step):
                step = 0.0
            z[i] += min(max(step, -lim[i]), lim[i])
        r = _rows(P, d, u, z[0], z[1], z[2], z[3], om)
    res = 0.0
    for i in range(4):
        res = max(res, abs(r[i]))
    out[0], out[1], out[2], out[3] = res, r[4], r[5], r[6]


@_jit
def _error(P, d, lim, om, u, z, iters, branch, work):
    """Radius of the steady state at ``(om, u)`` solved from ``z`` (updated), ``inf`` where there is none
    within the limits (``branch`` +1 / -1: the sign of theta it must have, 0: either)."""
    _newton(P, d, om, u, z, iters, work)
    if not (work[0] < _TOL and abs(work[1]) <= lim[0] and abs(work[2]) <= lim[1] and abs(work[3]) <= lim[2]
            and abs(z[3]) <= _ROLL_MAX and abs(z[2]) <= _PITCH_MAX and abs(om) >= _OMEGA_MIN):
        return math.inf
    if branch != 0 and z[2] * branch <= 0.0:
        return math.inf
    return math.sqrt(u * u + z[0] * z[0] + z[1] * z[1]) / abs(om)


@_jit
def _grid(P, d, lim, oms, us, th0s, v0, out):
    """Every grid point ``(oms[i], us[j])`` from the first guess of pitch ``th0s[b]``: ``out[n]`` =
    (radius, om, u, v, w, theta, phi)."""
    work = np.empty(4)
    z = np.empty(4)
    n = 0
    for b in range(th0s.size):
        for i in range(oms.size):
            for j in range(us.size):
                z[0], z[1], z[2], z[3] = v0, us[j] * math.tan(th0s[b]), th0s[b], 0.0
                e = _error(P, d, lim, oms[i], us[j], z, _NEWTON_ITERS, 0, work)
                out[n, 0], out[n, 1], out[n, 2] = e, oms[i], us[j]
                for k in range(4):
                    out[n, 3 + k] = z[k]
                n += 1


@_jit
def _pattern(P, d, lim, x, fix_u, branch, step_om, step_u):
    """Pattern search from the feasible point ``x`` = (radius, om, u, v, w, theta, phi) (updated in place)
    to a least radius in the ``(om, u)`` plane (``om`` alone when ``fix_u``), spin sign kept."""
    work = np.empty(4)
    z = np.empty(4)
    dirs = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, 1.0],
                     [-1.0, -1.0]])
    nd = 2 if fix_u else 8
    evals = 0
    while (step_om > _STEP_MIN or (not fix_u and step_u > _STEP_MIN)) and evals < _MAX_EVALS:
        moved = False
        for k in range(nd):
            om = x[1] + dirs[k, 0] * step_om
            u = x[2] + dirs[k, 1] * step_u
            if om * x[1] <= 0.0 or abs(om) > _OMEGA_MAX or abs(u) > _U_MAX:
                continue
            for i in range(4):
                z[i] = x[3 + i]
            e = _error(P, d, lim, om, u, z, _WARM_ITERS, branch, work)
            evals += 1
            if e < x[0]:
                x[0], x[1], x[2] = e, om, u
                for i in range(4):
                    x[3 + i] = z[i]
                moved = True
                break
        if not moved:
            step_om *= 0.5
            step_u *= 0.5


@_jit
def _solve_n(A, b, n):
    """``A x = b`` for the leading ``n x n`` block (Gaussian elimination, partial pivoting; ``b`` becomes ``x``)."""
    for c in range(n):
        piv = c
        for r in range(c + 1, n):
            if abs(A[r, c]) > abs(A[piv, c]):
                piv = r
        if A[piv, c] == 0.0:
            return False
        if piv != c:
            for k in range(n):
                A[c, k], A[piv, k] = A[piv, k], A[c, k]
            b[c], b[piv] = b[piv], b[c]
        for r in range(c + 1, n):
            f = A[r, c] / A[c, c]
            for k in range(c, n):
                A[r, k] -= f * A[c, k]
            b[r] -= f * b[c]
    for c in range(n - 1, -1, -1):
        s = b[c]
        for k in range(c + 1, n):
            s -= A[c, k] * b[k]
        b[c] = s / A[c, c]
    return True


@_jit
def _eqs(P, d, lim, y, act, sgn, out):
    """The four steady-state equations and ``tau_a = sgn_a lim_a`` for each active input ``a`` in ``act``
    (indices 0, 1, 2 for X, M, N; -1: none) at ``y`` = (u, v, w, theta, phi, om); ``out[n]``, returns n."""
    r = _rows(P, d, y[0], y[1], y[2], y[3], y[4], y[5])
    for i in range(4):
        out[i] = r[i]
    n = 4
    for a in range(act.size):
        if act[a] >= 0:
            out[n] = r[4 + act[a]] - sgn[a] * lim[act[a]]
            n += 1
    return n


@_jit
def _newton_active(P, d, lim, y, free, act, sgn, iters):
    """Newton on :func:`_eqs` over the unknowns ``free`` (indices into ``y``; as many as equations), ``y``
    updated in place; returns the largest residual of the four steady-state equations."""
    n = free.size
    F = np.empty(6)
    Fj = np.empty(6)
    J = np.empty((6, 6))
    b = np.empty(6)
    h = 1e-7
    lim_step = (0.05, 0.05, 0.05, 0.25, 0.25, 0.05)
    for _ in range(iters):
        m = _eqs(P, d, lim, y, act, sgn, F)
        if m != n:
            return math.inf
        res = 0.0
        for i in range(n):
            res = max(res, abs(F[i]))
        if res < 1e-12:
            break
        for j in range(n):
            y[free[j]] += h
            _eqs(P, d, lim, y, act, sgn, Fj)
            y[free[j]] -= h
            for i in range(n):
                J[i, j] = (Fj[i] - F[i]) / h
        for i in range(n):
            b[i] = -F[i]
        if not _solve_n(J, b, n):
            return math.inf
        for j in range(n):
            st = b[j]
            if not math.isfinite(st):
                return math.inf
            k = free[j]
            y[k] += min(max(st, -lim_step[k]), lim_step[k])
    _eqs(P, d, lim, y, act, sgn, F)
    res = 0.0
    for i in range(4):
        res = max(res, abs(F[i]))
    return res


@_jit
def _check(P, d, lim, y, branch, slack):
    """Radius of the steady state ``y`` (inf where it is not one within the limits, plus ``slack``)."""
    r = _rows(P, d, y[0], y[1], y[2], y[3], y[4], y[5])
    res = max(abs(r[0]), abs(r[1]), abs(r[2]), abs(r[3]))
    if not (res < _TOL and abs(r[4]) <= lim[0] + slack and abs(r[5]) <= lim[1] + slack
            and abs(r[6]) <= lim[2] + slack and abs(y[4]) <= _ROLL_MAX and abs(y[3]) <= _PITCH_MAX
            and abs(y[5]) >= _OMEGA_MIN):
        return math.inf
    if branch != 0 and y[3] * branch <= 0.0:
        return math.inf
    return math.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2]) / abs(y[5])


@_jit
def _active(P, d, lim, y, act, sgn):
    """The inputs within 1e-4 (relative) of their limits at ``y``, most active first, into ``act``/``sgn``
    (-1 where fewer); returns how many."""
    r = _rows(P, d, y[0], y[1], y[2], y[3], y[4], y[5])
    n = 0
    act[0] = act[1] = -1
    for a in range(3):
        x = r[4 + a]
        if lim[a] > 0.0 and abs(x) >= lim[a] * (1.0 - 1e-4) and n < 2:
            act[n] = a
            sgn[n] = 1.0 if x > 0.0 else -1.0
            n += 1
    return n


@_jit
def _polish(P, d, lim, x, branch):
    """From the pattern search's point ``x`` = (radius, om, u, v, w, theta, phi) of the circle family (updated
    in place): along the edge of the one input at its limit (a search in ``om``, the other unknowns solved
    with that limit as an equation), then to the corner where a second input reaches its limit."""
    y = np.empty(6)
    t = np.empty(6)
    act = np.full(2, -1)
    sgn = np.zeros(2)
    y[0], y[1], y[2], y[3], y[4], y[5] = x[2], x[3], x[4], x[5], x[6], x[1]
    na = _active(P, d, lim, y, act, sgn)
    if na == 1:
        free = np.array([0, 1, 2, 3, 4])
        step = 0.01
        evals = 0
        best = x[0]
        while step > _STEP_MIN and evals < _MAX_EVALS:
            moved = False
            for s in (1.0, -1.0):
                for i in range(6):
                    t[i] = y[i]
                t[5] = y[5] + s * step
                if t[5] * y[5] <= 0.0:
                    continue
                evals += 1
                if _newton_active(P, d, lim, t, free, act, sgn, _WARM_ITERS) >= _TOL:
                    continue
                e = _check(P, d, lim, t, branch, 1e-9)
                if e < best:
                    best = e
                    for i in range(6):
                        y[i] = t[i]
                    moved = True
                    break
            if not moved:
                step *= 0.5
        if best < x[0]:
            x[0], x[1], x[2], x[3], x[4], x[5], x[6] = best, y[5], y[0], y[1], y[2], y[3], y[4]
        act2 = np.full(2, -1)
        sgn2 = np.zeros(2)
        na = _active(P, d, lim, y, act2, sgn2)
        if na == 2:
            act, sgn = act2, sgn2
    if na == 2:
        for i in range(6):
            t[i] = y[i]
        free = np.array([0, 1, 2, 3, 4, 5])
        if _newton_active(P, d, lim, t, free, act, sgn, _WARM_ITERS) < _TOL:
            e = _check(P, d, lim, t, branch, 1e-9)
            if e < x[0]:
                x[0], x[1], x[2], x[3], x[4], x[5], x[6] = e, t[5], t[0], t[1], t[2], t[3], t[4]


def _solution(model, d, x, lim, mode) -> HoldSolution:
    _, om, u, v, w, th, ph = (float(a) for a in x)
    r = steady_rows(model, d, u, v, w, th, ph, om)
    ct = math.cos(th)
    k = (-math.sin(th), math.sin(ph) * ct, math.cos(ph) * ct)
    speed = math.sqrt(u * u + v * v + w * w)
    err = speed / abs(om)
    rho = tuple(-c / om for c in (k[1] * w - k[2] * v, k[2] * u - k[0] * w, k[0] * v - k[1] * u))
    return HoldSolution(mode, err, th, ph, om, speed, (u, v, w, om * k[0], om * k[1], om * k[2]),
                        (r[4], 0.0, 0.0, 0.0, r[5], r[6]), k, rho, tuple(lim))


def _coefficients(model) -> np.ndarray:
    why = unsupported_model(model)
    if why:
        raise ValueError(f'steady states: {why}')
    return run_kernels.model_rows(model)[0][None]


def steady_rows(model, d_body, u, v, w, theta, phi, omega) -> tuple[float, ...]:
    """The rows of a candidate steady state (module docstring): ``(Y, Z, K, 100 k . (u, v, w), X, M, N)``,
    the unactuated rows of ``N(nu, k) + d`` [N, N, N m], the vertical speed weighted by 100 N s/m, and
    the inputs that balance the actuated rows [N, N m, N m]."""
    return tuple(float(x) for x in _rows(_coefficients(model), np.asarray(d_body, dtype=float), float(u), float(v),
                                         float(w), float(theta), float(phi), float(omega)))


def static_hover(model, limits, d_body, nose: str = 'down') -> dict:
    """The hand-computable balance at rest, ``nu = 0``, no spin, no heel: the heave row
    ``(W - B) cos theta + d_Z = 0``, then ``X = (W - B) sin theta - d_X`` and ``M = W z_G sin theta - d_M``
    (Prestero's form, origin at the CB).  Returns ``{'exists', 'pitch', 'X', 'M', 'reason'}``; the sway
    and roll rows are not part of it (the spin of :func:`best_hold` deals with them)."""
    p = model.params
    d = [float(x) for x in d_body]
    X_max, M_max, _ = as_input_limits(limits)
    delta = p.W - p.B
    none = {'exists': False, 'pitch': None, 'X': None, 'M': None}
    if delta == 0.0:
        return dict(none, reason='neutrally buoyant: no tilt balances heave')
    c = -d[2] / delta
    if not 0.0 <= c <= 1.0:
        return dict(none, reason='the heave force exceeds the net buoyancy' if c > 1.0 else
                    'the balance needs the vehicle past vertical')
    s = math.sqrt(max(0.0, 1.0 - c * c))
    sign = 1.0 if (nose == 'down') == (delta < 0.0) else -1.0
    theta = -sign * math.asin(s)                     # nose down (theta < 0) when buoyant
    n = model.N_single((0.0,) * 6, (-math.sin(theta), 0.0, math.cos(theta)))
    X, M = -(n[0] + d[0]), -(n[4] + d[4])
    ok = abs(X) <= X_max and abs(M) <= M_max
    return {'exists': ok, 'pitch': theta, 'X': X, 'M': M,
            'reason': '' if ok else ('the pitch moment exceeds M_max' if abs(M) > M_max
                                     else 'the thrust exceeds X_max')}


def _static(model, d, lim):
    """The static hover with the heel balancing the sway (``Omega = 0``, ``nu = 0``) when it exists."""
    p = model.params
    delta = p.W - p.B
    if delta == 0.0:
        return None
    k2, k3 = -d[1] / delta, -d[2] / delta
    rest = 1.0 - k2 * k2 - k3 * k3
    if rest < 0.0 or k3 <= 0.0:
        return None
    for sign in (1.0, -1.0):          # nose down first (k_x > 0 when buoyant)
        k1 = sign * math.sqrt(rest) * (1.0 if delta < 0.0 else -1.0)
        n = model.N_single((0.0,) * 6, (k1, k2, k3))
        if max(abs(n[1] + d[1]), abs(n[2] + d[2]), abs(n[3] + d[3])) > _TOL:
            continue                  # the roll row does not balance at that heel (z_G > 0)
        X, M, N = -(n[0] + d[0]), -(n[4] + d[4]), -(n[5] + d[5])
        if abs(X) <= lim[0] and abs(M) <= lim[1] and abs(N) <= lim[2]:
            th = -math.asin(max(-1.0, min(1.0, k1)))
            return HoldSolution('hover', 0.0, th, math.atan2(k2, k3), 0.0, 0.0, (0.0,) * 6, (X, 0.0, 0.0, 0.0, M, N),
                                (k1, k2, k3), (0.0, 0.0, 0.0), tuple(lim))
    return None


_OM = np.array([-x for x in _OMEGA_GRID[::-1]] + list(_OMEGA_GRID))
_US = np.array(_U_GRID)


def hold_options(model, limits, d_body, *, margins=(0.0, 0.0, 0.0), nose: str | None = None,
                 spin: float | None = None) -> dict:
    """``{'hover': HoldSolution, 'circle': HoldSolution}``: the best steady state of each family (module
    docstring) for the disturbance ``d_body`` (6,) [N, N m], within ``limits`` less ``margins`` ``(X, M, N)``.
    ``nose``: ``'down'`` / ``'up'`` keeps one pitch branch (nose down: ``theta < 0`` for a buoyant vehicle);
    None: both.  ``spin``: +1 / -1 keeps one turning direction (the sign of ``Omega``); None: both.  A family
    without a steady state within the limits has ``mode='none'``."""
    d = np.array([float(x) for x in np.asarray(d_body, dtype=float).ravel()])
    if d.shape != (6,) or not np.isfinite(d).all():
        raise ValueError(f'd_body must be 6 finite numbers, got {d_body!r}')
    if nose not in (None, 'down', 'up'):
        raise ValueError(f"nose must be 'down', 'up' or None, got {nose!r}")
    lim_t = as_input_limits(limits, margins)
    P = _coefficients(model)
    static = _static(model, d, lim_t)
    if static is not None:                 # no spin at all: either direction's
        return {'hover': static, 'circle': static}
    p = model.params
    delta = p.W - p.B
    c = min(max(-d[2] / delta if delta else 0.7, 0.2), 0.98)
    down = -math.acos(c) if delta <= 0.0 else math.acos(c)          # the nose-down pitch of the first guess
    th0 = {'down': [down], 'up': [-down], None: [down, -down]}[nose]
    branch = 0 if nose is None else (1 if th0[0] > 0.0 else -1)
    lim = np.array(lim_t)
    v0 = math.copysign(math.sqrt(abs(d[1]) / abs(p.Yvv)), d[1]) if d[1] and p.Yvv else 0.0
    grid = np.empty((len(th0) * _OM.size * _US.size, 7))
    _grid(P, d, lim, _OM, _US, np.array(th0), v0, grid)
    if branch:
        grid[grid[:, 5] * branch <= 0.0, 0] = math.inf
    out = {}
    for family in ('hover', 'circle'):
        rows = grid if family == 'circle' else grid[grid[:, 2] == 0.0]
        best = None
        for s_om in ((1.0, -1.0) if spin is None else (1.0 if spin > 0.0 else -1.0,)):
            for s_th in (1.0, -1.0):
                m = (np.sign(rows[:, 1]) == s_om) & (np.sign(rows[:, 5]) == s_th) & np.isfinite(rows[:, 0])
                if not m.any():
                    continue
                x = rows[m][int(np.argmin(rows[m, 0]))].copy()
                _pattern(P, d, lim, x, family == 'hover', int(s_th), 0.5 * (_OMEGA_GRID[1] - _OMEGA_GRID[0]), 0.03)
                if family == 'circle':
                    _polish(P, d, lim, x, int(s_th))
                if best is None or x[0] < best[0]:
                    best = x
        out[family] = (_solution(model, d, best, lim_t, family) if best is not None
                       else HoldSolution('none', math.inf, limits=lim_t))
    if out['hover'].error_m < out['circle'].error_m:      # the hover is a circle of speed 0 along the nose
        h = out['hover']
        out['circle'] = HoldSolution('circle', h.error_m, h.pitch, h.roll, h.yaw_rate, h.speed, h.nu, h.tau, h.down,
                                     h.offset_b, h.limits)
    return out


@_jit
def _tilt_bound(P, d, u, v, w, side, lo, hi, phi, om, M_limit):
    """:func:`tilt_bound`'s bisection (64 halvings of ``[lo, hi]``)."""
    if abs(_rows(P, d, u, v, w, side * hi, phi, om)[5]) <= M_limit:
        return hi
    if abs(_rows(P, d, u, v, w, side * lo, phi, om)[5]) > M_limit:
        return lo
    for _ in range(64):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        if abs(_rows(P, d, u, v, w, side * mid, phi, om)[5]) <= M_limit:
            lo = mid
        else:
            hi = mid
    return lo


def tilt_bound(model, sol: HoldSolution, d_body, M_limit: float) -> float:
    """The largest tilt ``|theta|`` [rad] on the side of ``sol``'s (its heel, speeds and spin kept) at which
    the pitch moment that holds it, ``|M|`` of :func:`steady_rows`, stays within ``M_limit`` [N m]: how far
    a depth loop may tilt the vehicle beyond the steady state before the fins saturate (at least
    ``|sol.pitch|``, at most 85 deg)."""
    u, v, w = (float(x) for x in sol.nu[:3])
    side = 1.0 if sol.pitch >= 0.0 else -1.0
    return float(_tilt_bound(_coefficients(model), np.asarray(d_body, dtype=float), u, v, w, side, abs(sol.pitch),
                             math.radians(85.0), float(sol.roll), float(sol.yaw_rate), float(M_limit)))


def best_hold(model, limits, d_body, *, margins=(0.0, 0.0, 0.0), hover_slack: float = 0.02,
              nose: str | None = None, spin: float | None = None) -> HoldSolution:
    """The steady state of least position error (module docstring) for ``model`` (``auv_sim.remus100.Remus100``)
    under the body-fixed disturbance ``d_body`` (6,) [N, N m] with the inputs within ``limits`` less
    ``margins`` ``(X, M, N)``: the hover where one exists within ``hover_slack`` [m] of the best circle,
    else the best circle, else ``mode='none'`` (``error_m = inf``); ``nose``, ``spin``: :func:`hold_options`."""
    opts = hold_options(model, limits, d_body, margins=margins, nose=nose, spin=spin)
    h, c = opts['hover'], opts['circle']
    if h.feasible and h.error_m <= c.error_m + hover_slack:
        return h
    return c
