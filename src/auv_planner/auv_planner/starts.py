"""Initial guesses for multiple shooting: kinematic paths and their spatial momentum.

Why these starts (measured, see README): with ``m = (m_v, m_w)`` the conserved spatial momentum,
the surge speed on an underactuated extremal is ``u = m_v . e1 / c_u`` (``e1`` the heading) and the
heading relative to ``m_v`` obeys a pendulum equation whose upright state, "aligned with ``m_v``",
is a saddle with rate ``lambda ~ |dr| sqrt(c_u / c_turn)`` (about 20-50 on the test goals).  The
optimal manoeuvres therefore turn quickly near both ends (boundary layers of width ``~ 1/lambda``)
and run straight in between, forwards or backwards.  The starts below are that picture:

* ``layer`` paths: turn at the start towards ``sigma dr`` (``sigma = +1`` forward, ``-1`` backward),
  run straight along the chord, turn into the goal attitude at the end; the roll change about the
  chord is taken the short way or the long way round (two "turn" families).  Momentum guess
  ``m = (c_u U d, 0)``: straight running at speed ``U`` along ``d = dr / |dr|``, no moment.
* the ``full`` path: the fully actuated product-metric optimum (straight line, SO(3) geodesic),
  with ``m`` fitted by least squares so that the actuated costates along it match ``c xi``.

All in the start frame (``g0 = I``, goal ``D = g0^-1 gd``).
"""

from __future__ import annotations

import numpy as np

from auv_msgs_py import se3

_WIDE_TURN = np.radians(150.0)
# goals shorter than this (m) also get the rotation-loop starts in the first attempt
_LOOP_LENGTH = 1.0
# the loop-then-run start's loop gets at least this share of the run's time in its 'wide' variant:
# with the time-optimal share a 40 deg roll loop spans ~2 of 32 segments (joints more than pi apart)
# and the start converges to a costlier family (12 m / 4 m / -3 m with 40 deg roll, 20 deg yaw:
# 204.95, or no convergence on 32 segments and 204.0007 on 64; with 0.25: 204.0007 on 32)
_WIDE_LOOP = 0.25

__all__ = ['isotropic', 'stiffness', 'joint_times', 'full_path', 'layer_path', 'fit_momentum', 'initial_guesses',
           'flip_path', 'symmetric_starts', 'chord_roll']


def isotropic(weights: np.ndarray) -> bool:
    """Weights ``(a, a, a, b, b, b)``: the fully actuated cost is then the product metric."""
    w = [float(x) for x in weights]
    # plain floats: np.allclose costs ~30 us a call, and this runs several times per plan
    return all(abs(w[i] - w[0]) <= 1e-12 * abs(w[0]) for i in (1, 2)) and \
        all(abs(w[i] - w[3]) <= 1e-12 * abs(w[3]) for i in (4, 5))


def stiffness(D: np.ndarray, weights: np.ndarray, actuation: str) -> float:
    """Estimated saddle rate ``lambda = |dr| sqrt(c_u / min(c_turn))``.

    Underactuated: turning weights ``c_q, c_r``.  Fully actuated with isotropic weights: 1 (the
    product metric has no saddle).  Fully actuated otherwise: the same estimate over ``c_p, c_q,
    c_r`` (costly sway or heave make the vehicle behave like the underactuated one).
    """
    if actuation == 'full' and isotropic(weights):
        return 1.0
    L = float(np.linalg.norm(D[:3, 3]))
    turn = min(weights[4], weights[5]) if actuation != 'full' else min(weights[3:])
    return max(1.0, L * np.sqrt(weights[0] / turn))


def joint_times(K: int, lam: float, graded: bool = True) -> np.ndarray:
    """Joint virtual times ``(K+1,)`` on [0, 1], clustered at both ends when ``graded``.

    ``s = (1 + tanh(b x) / tanh(b)) / 2`` on a uniform ``x`` grid, ``b = clip(0.7 ln lambda, 0.5, 3)``:
    the end segments are a few times shorter than the middle ones, matching the boundary layers.
    """
    x = np.linspace(-1.0, 1.0, K + 1)
    if not graded or lam <= 1.5:
        return 0.5 * (x + 1.0)
    b = float(np.clip(0.7 * np.log(lam), 0.5, 3.0))
    s = 0.5 * (np.tanh(b * x) / np.tanh(b) + 1.0)
    s[0], s[-1] = 0.0, 1.0
    return s


def _exp_batch(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula for a batch of rotation vectors ``(n, 3) -> (n, 3, 3)``, a few numpy calls
    (``se3.so3_exp`` adds series branches and a Newton-Schulz polish: ~0.1 ms a call, several per
    start).  Only for the starts, which are initial guesses: round-off ~1e-15 is all they need."""
    w = np.asarray(w, dtype=float)
    th2 = np.einsum('ni,ni->n', w, w)
    th = np.sqrt(th2)
    small = th < 1e-4
    ts = np.where(small, 1.0, th)
    A = np.where(small, 1.0 - th2 / 6.0, np.sin(ts) / ts)
    B = np.where(small, 0.5 - th2 / 24.0, 2.0 * (np.sin(0.5 * ts) / ts) ** 2)
    W = np.zeros((len(w), 3, 3))
    W[:, 0, 1], W[:, 0, 2], W[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    W[:, 1, 0], W[:, 2, 0], W[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    return np.eye(3) + A[:, None, None] * W + B[:, None, None] * (W @ W)


def full_path(D: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Product-metric optimum sampled at ``s``: ``(R0 exp(s w), s dr)``; ``(K+1, 4, 4)``."""
    w = se3.so3_log(D[:3, :3])
    return se3.make_pose(_exp_batch(s[:, None] * w), s[:, None] * D[:3, 3])


def _align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector ``a`` to unit vector ``b``."""
    ax = np.cross(a, b)
    sn, cs = np.linalg.norm(ax), float(a @ b)
    if sn < 1e-12:
        if cs > 0.0:
            return np.eye(3)
        perp = np.cross(a, [0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.cross(a, [0.0, 1.0, 0.0])
        return se3.so3_exp(np.pi * perp / np.linalg.norm(perp))
    return se3.so3_exp(ax / sn * np.arctan2(sn, cs))


def _roll_by_turns(phi: float, a, via: str) -> np.ndarray:
    """A roll ``Rx(phi)`` made of turns the vehicle can do: pitch (or yaw) by 90 deg, yaw (pitch) by
    ``+-phi``, turn back (``Ry(b) Rz(phi) Ry(-b) = Rx(phi)`` for ``b = 90 deg``); ``a in [0, 1]``
    (scalar: ``(3, 3)``; array ``(n,)``: ``(n, 3, 3)``)."""
    b = np.pi / 2
    e1, e2 = (np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])) if via.startswith('pitch') else \
        (np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]))
    sgn = 1.0 if via.endswith('+') else -1.0
    # Ry(b) e_z = e_x, Ry(-b) e_z = -e_x, Rz(b) e_y = -e_x, Rz(-b) e_y = e_x
    turn = sgn * phi * (1.0 if via.startswith('pitch') else -1.0)
    x = 3.0 * np.atleast_1d(np.asarray(a, dtype=float))
    x1, x2, x3 = np.clip(x, 0.0, 1.0), np.clip(x - 1.0, 0.0, 1.0), np.clip(x - 2.0, 0.0, 1.0)
    out = (se3.so3_exp((sgn * b * x1)[:, None] * e1) @ se3.so3_exp((turn * x2)[:, None] * e2)
           @ se3.so3_exp((-sgn * b * x3)[:, None] * e1))
    return out if np.ndim(a) else out[0]


def _long_way(w: np.ndarray) -> np.ndarray:
    """The same rotation as ``exp(w)`` taken the other way round its axis (angle - 2 pi)."""
    ang = np.linalg.norm(w)
    return w * (ang - 2.0 * np.pi) / ang if ang > 1e-9 else w


def turn_angles(D: np.ndarray, sigma: float) -> tuple[float, float]:
    """Heading change at the start and at the end of the ``sigma`` layer path (rad)."""
    d = D[:3, 3] / np.linalg.norm(D[:3, 3])
    return (float(np.arccos(np.clip(sigma * d[0], -1.0, 1.0))),
            float(np.arccos(np.clip(sigma * d @ D[:3, 0], -1.0, 1.0))))


def layer_path(D: np.ndarray, s: np.ndarray, sigma: float, tau: float, long_roll: bool = False,
               roll_via: str | None = None, long_start: bool = False, long_end: bool = False,
               axis: int = 0, loop_roll: bool = False, loop_share: float | None = None) -> np.ndarray:
    """Turn / run along the chord / turn, sampled at ``s``; ``(K+1, 4, 4)``.  See module doc.

    ``roll_via`` (``'pitch+'``, ``'pitch-'``, ``'yaw+'``, ``'yaw-'``) makes the roll change about
    the chord out of pitch and yaw turns (the unactuated roll is reached through the bracket of
    pitch and yaw) instead of a pure roll.  ``loop_roll``: make that roll first, in place, by the
    cheapest :func:`rotation_loops` loop (time share ``sqrt(J_loop) / (sqrt(J_loop) + |dr|)``, the
    optimal split of two manoeuvres done one after the other), then run; ``loop_share``: at least this
    share of the run's time for the loop (a loop in two or three segments aliases: its joints are
    more than pi apart)."""
    dr = D[:3, 3]
    L = np.linalg.norm(dr)
    d = dr / L
    Rd = D[:3, :3]
    # ``axis``: the body axis run along the chord (0 = surge; fully actuated vehicles with costly
    # surge prefer to move along their cheapest axis)
    Ra = _align(np.eye(3)[axis], sigma * d)
    Rb = _align(Rd[:, axis], sigma * d) @ Rd
    w_mid = se3.so3_log(Ra.T @ Rb)            # a rotation about body x (both x-axes are sigma d)
    if long_roll:
        ang = np.linalg.norm(w_mid)
        axis = w_mid / ang if ang > 1e-9 else np.array([1.0, 0.0, 0.0])
        w_mid = axis * (ang - 2.0 * np.pi)
    wa, wb = se3.so3_log(Ra), se3.so3_log(Rb.T @ Rd)
    if long_start:      # turn towards the chord the other way round (left instead of right, ...)
        wa = _long_way(wa)
    if long_end:
        wb = _long_way(wb)
    loop, f = None, 0.0
    if loop_roll:
        sols = rotation_loops(se3.so3_exp(w_mid))
        if sols:
            loop = sols[0]
            f = float(np.sqrt(loop[0] ** 2 + loop[1] ** 2) / (np.sqrt(loop[0] ** 2 + loop[1] ** 2) + L))
            if loop_share is not None:
                f = max(f, loop_share)
    s = np.asarray(s, dtype=float)
    n = len(s)
    R = np.empty((n, 3, 3))
    pos = np.zeros((n, 3))
    first, last = s <= tau, s >= 1.0 - tau
    mid = ~(first | last)
    # vectorised over the samples (a per-sample loop took seconds on the ~2000-segment far goals)
    R[first] = _exp_batch((s[first] / tau)[:, None] * wa)
    R[last] = Rb @ _exp_batch(((s[last] - 1.0 + tau) / tau)[:, None] * wb)
    pos[last] = dr
    a = (s[mid] - tau) / (1.0 - 2.0 * tau)
    if loop is not None:
        Rm = np.empty((a.size, 3, 3))
        pm = np.zeros((a.size, 3))
        lp = a < f
        if lp.any():
            Rm[lp] = Ra @ loop_path(loop, np.zeros(3), a[lp] / f)[:, :3, :3]
        Rm[~lp] = Ra @ se3.so3_exp(w_mid)
        pm[~lp] = ((a[~lp] - f) / (1.0 - f))[:, None] * dr
        R[mid], pos[mid] = Rm, pm
    else:
        if roll_via is None:
            R[mid] = Ra @ _exp_batch(a[:, None] * w_mid)
        else:
            phi = float(w_mid[0] if abs(w_mid[0]) >= np.linalg.norm(w_mid[1:]) else
                        np.sign(w_mid @ [1, 0, 0] + 1e-300) * np.linalg.norm(w_mid))
            R[mid] = Ra @ _roll_by_turns(phi, a, roll_via)
        pos[mid] = a[:, None] * dr
    return se3.make_pose(R, pos)


def fit_momentum(G: np.ndarray, s: np.ndarray, weights: np.ndarray, mask: np.ndarray,
                 ridge: float = 1e-6) -> np.ndarray:
    """Least-squares ``m`` with ``(Ad_{g(s)}^T m)_A = c_A xi_A(s)`` along the path samples ``G``."""
    seg = se3.log(se3.inverse(G[:-1]) @ G[1:]) / np.diff(s)[:, None]
    xi = np.empty((len(s), 6))
    xi[0], xi[-1] = seg[0], seg[-1]
    xi[1:-1] = 0.5 * (seg[:-1] + seg[1:])
    AdT = np.swapaxes(se3.Ad(G), -1, -2)
    A = AdT[:, mask, :].reshape(-1, 6)
    b = (weights * xi)[:, mask].reshape(-1)
    sc = float(np.sum(A * A)) + 1.0
    return np.linalg.solve(A.T @ A + ridge * sc * np.eye(6), A.T @ b)


def initial_guesses(D: np.ndarray, weights: np.ndarray, actuation: str, s: np.ndarray, extra: bool = False,
                    loop_first: bool = False, roll_first: bool = False):
    """Starts for :func:`multiple_shooting.solve_multiple`: ``(names, m0 (S,6), joints0 (S,K+1,4,4))``.

    ``extra`` adds the long-roll and roll-by-turns variants (used when the first attempt fails: in
    100 random goals they never gave the lowest cost, but they widen the net).  ``loop_first`` adds
    the roll-loop-then-run layer paths to the first attempt (goals symmetric about x); ``roll_first``
    those and the same with a wider loop (:data:`_WIDE_LOOP`) for goals with a large roll about the
    chord (:func:`chord_roll`).
    """
    mask = np.ones(6, dtype=bool) if actuation == 'full' else np.array([1, 0, 0, 0, 1, 1], dtype=bool)
    names, ms, Gs = [], [], []
    G = full_path(D, s)
    if actuation == 'full' and isotropic(weights):
        w = se3.so3_log(D[:3, :3])
        names.append('full')
        ms.append(weights * np.concatenate([D[:3, 3], w]))   # exact m for isotropic weights
        G = G.copy()
        G[0], G[-1] = np.eye(4), D
        return names, np.array(ms), G[None]
    L = float(np.linalg.norm(D[:3, 3]))
    lam = stiffness(D, weights, actuation)
    if L > 1e-6:
        tau = min(0.25, 2.0 / lam)
        d = D[:3, 3] / L
        U = L / (1.0 - tau)
        for sigma, tag in ((1.0, 'forward'), (-1.0, 'backward')):
            variants = [('', {})]
            if extra:
                # near-reversal turns: the other way round is a competing family (in 60 random
                # goals it never beat the first attempt's optimum, so only in the fallback)
                th0, th1 = turn_angles(D, sigma)
                if th0 > _WIDE_TURN:
                    variants.append(('-other-way-start', {'long_start': True}))
                if th1 > _WIDE_TURN:
                    variants.append(('-other-way-end', {'long_end': True}))
                variants += [('-long-roll', {'long_roll': True})] + [
                    (f'-roll-via-{v}', {'roll_via': v}) for v in ('pitch+', 'pitch-', 'yaw+', 'yaw-')]
            for suffix, kw in variants:
                names.append(tag + suffix)
                ms.append(np.concatenate([weights[0] * U * d, np.zeros(3)]))
                Gs.append(layer_path(D, s, sigma, tau, **kw))
            if actuation != 'full' and (extra or loop_first or roll_first):
                shares = ((None, ''), (_WIDE_LOOP, '-wide')) if roll_first else ((None, ''),)
                for share, sfx in shares:
                    Gl = layer_path(D, s, sigma, tau, loop_roll=True, loop_share=share)
                    names.append(tag + '-loop-roll' + sfx)
                    ms.append(fit_momentum(Gl, s, weights, mask))
                    Gs.append(Gl)
            if actuation == 'full':
                for axis, ax_name in ((1, 'sway'), (2, 'heave')):
                    names.append(f'{tag}-{ax_name}')
                    ms.append(np.concatenate([weights[axis] * U * d, np.zeros(3)]))
                    Gs.append(layer_path(D, s, sigma, tau, axis=axis))
    if actuation != 'full' and (L < _LOOP_LENGTH or extra):
        # rotation loops (pitch/yaw only, roll through their bracket): the optimum of an in-place
        # rotation has u = 0, since the attitude does not depend on the surge; no layer path exists
        # then, and the product-metric path rolls, which the vehicle cannot do
        cbar = np.sqrt(weights[4] * weights[5])
        for i, z in enumerate(rotation_loops(D[:3, :3])):
            names.append(f'loop-{i}')
            ms.append(np.concatenate([weights[0] * D[:3, 3], [cbar * z[2], weights[4] * z[0], weights[5] * z[1]]]))
            Gs.append(loop_path(z, D[:3, 3], s))
    names.append('full')
    ms.append(fit_momentum(G, s, weights, mask))
    Gs.append(G)
    Gs = np.array(Gs)
    Gs[:, 0], Gs[:, -1] = np.eye(4), D          # the fixed ends exactly (the paths are within round-off)
    return names, np.array(ms), Gs


def _loop_residual(z, Rd):
    """``log(Rd^T exp(w0 + k e_x) Rx(-k))`` for ``z = (q0, r0, k)`` of shape ``(..., 3)``: ``(..., 3)``."""
    z = np.asarray(z, dtype=float)
    zb = z.reshape(-1, 3)
    w = zb[:, [2, 0, 1]]
    back = np.zeros_like(w)
    back[:, 0] = -zb[:, 2]
    out = se3.so3_log(Rd.T[None] @ _exp_batch(w) @ _exp_batch(back))
    return out.reshape(z.shape)


_LOOP_CACHE: dict = {}


def rotation_loops(Rd: np.ndarray, max_count: int = 4) -> list[np.ndarray]:
    """:func:`_rotation_loops`, cached per rotation (each plan's attempts and starts ask for the same
    few; a call takes ~20-40 ms)."""
    key = (np.asarray(Rd, dtype=float).tobytes(), int(max_count))
    if key not in _LOOP_CACHE:
        if len(_LOOP_CACHE) > 64:
            _LOOP_CACHE.clear()
        _LOOP_CACHE[key] = _rotation_loops(np.asarray(Rd, dtype=float), max_count)
    return [z.copy() for z in _LOOP_CACHE[key]]


def _rotation_loops(Rd: np.ndarray, max_count: int = 4) -> list[np.ndarray]:
    """Sub-Riemannian extremals on SO(3) reaching ``Rd`` with pitch and yaw only (``c_q = c_r``).

    With ``u = 0`` (no translation) and ``c_q = c_r = c`` the costate's roll component ``a`` is
    constant and the turn rate ``omega = (0, q, r)`` rotates about body x at the rate ``a / c``, so
    ``R(s) = exp(s (omega0 + k e_x)) Rx(-k s)``, ``k = a / c``, cost ``c |omega0|^2``.  A pure roll
    ``Rx(phi)`` is then a loop: ``k = +-2 pi - phi``, ``|omega0|^2 = 4 pi^2 - k^2`` (cost
    ``c |phi| (4 pi - |phi|)``), in any direction ``omega0`` of the y-z plane (the goal is symmetric
    about x).  Solves ``R(1) = Rd`` for ``z = (q0, r0, k)`` by Newton from pitch/yaw guesses and from
    loops in four directions (all guesses at once: the per-guess loop in Python took ~70 ms a call);
    returns up to ``max_count`` distinct solutions, cheapest first.
    """
    ell = se3.so3_log(Rd)
    phi = float(ell[0])
    guesses = [np.array([ell[1], ell[2], 0.0])]
    for k in (np.copysign(2.0 * np.pi, phi if phi != 0.0 else 1.0) - phi,
              -np.copysign(2.0 * np.pi, phi if phi != 0.0 else 1.0) - phi):
        rad = np.sqrt(max(4.0 * np.pi ** 2 - k * k, 0.0))
        for a in (0.0, 0.5 * np.pi, np.pi, 1.5 * np.pi):
            guesses.append(np.array([ell[1] + rad * np.cos(a), ell[2] + rad * np.sin(a), k]))
    z = np.array(guesses)
    G = len(z)
    f = _loop_residual(z, Rd)
    nf = np.linalg.norm(f, axis=1)
    live = np.ones(G, dtype=bool)
    eye = np.eye(3)
    for _ in range(40):
        live &= nf >= 1e-13
        if not live.any():
            break
        a = np.flatnonzero(live)
        za, fa = z[a], f[a]
        Jm = np.stack([(_loop_residual(za + 1e-7 * eye[i], Rd) - fa) / 1e-7 for i in range(3)], axis=-1)
        step = -np.einsum('gij,gj->gi', np.linalg.pinv(Jm, rcond=1e-10), fa)
        t = np.ones(a.size)
        moved = np.zeros(a.size, dtype=bool)
        while True:
            todo = ~moved & (t > 1e-3)
            if not todo.any():
                break
            zt = za[todo] + t[todo, None] * step[todo]
            ft = _loop_residual(zt, Rd)
            better = np.linalg.norm(ft, axis=1) < nf[a[todo]]
            idx = np.flatnonzero(todo)
            good = idx[better]
            z[a[good]], f[a[good]] = zt[better], ft[better]
            moved[good] = True
            t[idx[~better]] *= 0.5
        nf = np.linalg.norm(f, axis=1)
        live[a[~moved]] = False          # no descent: this guess has converged or stalled
    sols: list[np.ndarray] = []
    for g in range(G):
        if nf[g] < 1e-8 and not any(np.linalg.norm(z[g] - y) < 1e-6 for y in sols):
            sols.append(z[g].copy())
    sols.sort(key=lambda z: z[0] ** 2 + z[1] ** 2)
    return sols[:max_count]


def loop_path(z: np.ndarray, dr: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Joint poses ``(exp(s (omega0 + k e_x)) Rx(-k s), s dr)`` of a :func:`rotation_loops` solution."""
    w = np.array([z[2], z[0], z[1]])
    R = se3.so3_exp(s[:, None] * w) @ se3.so3_exp(s[:, None] * np.array([-z[2], 0.0, 0.0]))
    return se3.make_pose(R, s[:, None] * dr)


def flip_path(D: np.ndarray, s: np.ndarray, second: float = -1.0, t1: float = 0.4, t2: float = 0.6,
              tau: float = 0.1) -> np.ndarray:
    """A goal ``(Rx(phi), (L, 0, 0))`` reached by two half-turns in the middle of the run: run along x
    until ``t1``, turn the nose round by pi about body z in ``tau`` (the vehicle now runs backwards,
    still along x), run, turn round by pi about the body axis ``n = Rx(-phi / 2) e_z`` (so that
    ``Rz(pi) R_n(pi) = Rx(phi)``), ``second`` = the sense of that turn (+-1), run to the goal;
    ``(K+1, 4, 4)``.

    Why: for large rolls the roll-during-run extremals (a corkscrew, ~4 |phi| L above the straight
    run's L^2) and loop-then-run ones ((L + sqrt(J_loop))^2) are costlier than this family (measured,
    20 m + 179 deg: 575.99 against 646.8 for the loop-then-run bound and 785.43 for the end-turn
    family the planner used to return), whose extremal CasADi/IPOPT reached from every start tried.
    """
    phi = float(se3.so3_log(D[:3, :3])[0])
    L = float(D[0, 3])
    n2 = np.array([0.0, np.sin(0.5 * phi), np.cos(0.5 * phi)])          # Rx(-phi / 2) e_z
    ez = np.array([0.0, 0.0, 1.0])
    U = L / (1.0 - 2.0 * tau)
    s = np.asarray(s, dtype=float)
    n = len(s)
    R = np.empty((n, 3, 3))
    x = np.empty(n)
    a1 = np.clip((s - t1) / tau, 0.0, 1.0)
    a2 = np.clip((s - t2) / tau, 0.0, 1.0)
    first = _exp_batch((np.pi * a1)[:, None] * ez)
    R[:] = first @ _exp_batch((second * np.pi * a2)[:, None] * n2)
    x[:] = U * (s - tau * (a1 + a2))
    G = se3.make_pose(R, x[:, None] * np.array([1.0, 0.0, 0.0]))
    G[0], G[-1] = np.eye(4), D
    return G


def symmetric_starts(D: np.ndarray, weights: np.ndarray, s: np.ndarray):
    """Starts for a goal symmetric about body x (``(Rx(phi), (L, 0, 0))``, ``c_q = c_r``): those of
    :func:`initial_guesses` (with the fallbacks' variants) less the ones that are rotations about x of
    another (the four roll-by-turns of one direction, the four loop directions, the other-way-round
    turns: measured to converge to the same extremals) and less the straight and product-metric
    paths (fixed points of that rotation: Levenberg-Marquardt stays on them and cannot roll), plus
    the two :func:`flip_path` s.  ``(names, m0, joints0)``."""
    names, ms, Gs = initial_guesses(D, weights, 'underactuated', s, extra=True, loop_first=True)
    keep_names = ('backward', 'backward-long-roll', 'forward-roll-via-yaw+', 'backward-roll-via-yaw+',
                  'forward-loop-roll', 'backward-loop-roll', 'loop-0')
    keep = [i for i, nm in enumerate(names) if nm in keep_names]
    names = [names[i] for i in keep]
    ms, Gs = list(ms[keep]), list(Gs[keep])
    mask = np.array([1, 0, 0, 0, 1, 1], dtype=bool)
    if abs(float(D[0, 3])) > 1e-6:
        for sign, tag in ((1.0, 'flip+'), (-1.0, 'flip-')):
            G = flip_path(D, s, second=sign)
            names.append(tag)
            ms.append(fit_momentum(G, s, weights, mask))
            Gs.append(G)
    return names, np.array(ms), np.array(Gs)


def chord_roll(D: np.ndarray) -> float:
    """Angle (rad) of the roll about the chord that the forward layer path makes between its end
    turns (:func:`layer_path`'s ``w_mid``): what the vehicle must achieve through pitch and yaw alone."""
    L = float(np.linalg.norm(D[:3, 3]))
    if L <= 1e-9:
        return float(np.linalg.norm(se3.so3_log(D[:3, :3])))
    d = D[:3, 3] / L
    Ra = _align(np.array([1.0, 0.0, 0.0]), d)
    Rb = _align(D[:3, 0], d) @ D[:3, :3]
    return float(np.linalg.norm(se3.so3_log(Ra.T @ Rb)))
