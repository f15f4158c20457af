"""Station keeping of the underactuated vehicle after ``T_f``: pitched hover, heading turning.

The reference holds the goal at rest after ``T_f``.  A vehicle with only X, M, N cannot hover with
its nose level: the heave row ``Z`` is not actuated, and REMUS is ``B - W = 7 N`` positively
buoyant.  But the heave row *is* reachable through the attitude: the hydrostatic force in the body
frame is ``(W - B) k`` with ``k = R^T e3`` (``auv_sim.remus100``), so at rest

    ``Z``:  ``(W - B) cos(theta) cos(phi) + d_Z = 0``       (pitch balances heave and buoyancy)
    ``X``:  ``X = (W - B) sin(theta) - d_X``                 (thrust balances the axial part)
    ``M``:  ``M = W z_G sin(theta) - d_M``                   (the fins hold the pitch)

With the paper's ``d = (1, 1, 5, 0, 0, 0)`` N (plus zero-mean parts): ``cos(theta) = 5/7``,
``theta = -44.4 deg`` (nose down, so that the thrust is forward), ``X = 3.9 N``, ``M = -4.1 N m``:
all within the limits (7 N, 4.83 N m).  What cannot be balanced is the sway row: the body-fixed
1 N sway pushes the vehicle sideways at ``v = sqrt(1 N / |Y_vv|) = 0.028 m/s``, and roll, which
would tilt the buoyancy into it, is unactuated.  So the heading turns at ``yaw_rate``: the sway
drift then runs round a circle of radius ``v / yaw_rate`` (0.11 m at 0.25 rad/s) instead of away.

The law (:class:`StationKeeping`, ``mode='hover'``) gives the outer loop (22) a velocity reference
``V_ref = (u_ref, 0, 0, 0, q_ref, r_ref)`` (``v, w, p`` are not actuated).  It steers the *down
vector* ``k = R^T e3`` (a reduced attitude: the heading does not matter to the balance):

* position error in the body frame ``e_b = R^T (r - r_goal)``, its depth component replaced by
  ``e_z + k_i int(e_z)`` (the depth integral: the tilt has far less authority downwards than
  upwards, 0.3 N against 2 N at the paper's trim, so a proportional loop alone settles high);
* surge: ``u_ref = -sat(k_x x_b, du_max)``: the thrust moves the vehicle along its nose; the
  outer loop's ``-N - d_hat`` adds the trim thrust ``X`` above;
* heave through the tilt: the body-z force the position loop wants, ``f_z = -m_33 (omega_z^2 z_b +
  2 zeta_z omega_z w)``, comes from the buoyancy: ``k_z,d = (f_z - Z_hyd(nu) - d_Z) / (W - B)``,
  ``Z_hyd`` the hydrodynamic heave force at the measured ``nu``, ``d_Z`` the observer's estimate
  low-passed over ``filter_time``; ``k_z,d >= cos(theta_max)``, where the hydrostatic pitch moment
  ``W z_G sin(theta_max)`` leaves ``moment_margin`` of ``M_max`` (47.6 deg for REMUS), and
  ``theta_max <= pitch_max``;
* sway: a roll-stable vehicle (``z_G > 0``) keeps its heel at zero by itself, so ``k_y`` is left
  to it and the vehicle spins about the vertical at ``yaw_rate`` (``omega = yaw_rate k``; the roll
  rate this needs, ``yaw_rate k_x``, the righting moment supplies); a vehicle without righting
  moment (the paper's, ``z_G = 0``) holds any heel, so ``k_y,d = (f_y - Y_hyd - d_Y) / (W - B)``
  balances the sway row too (``k_y = 1/7`` for the paper's 1 N) and it does not spin;
* tilt loop: ``k' = k x omega`` gives ``k_z' = k_x q`` and ``k_y' = -k_x r`` (``p = 0``), so
  ``q_ref = yaw_rate k_y + k_R (k_z,d - k_z) / k_x`` and ``r_ref = yaw_rate k_z - k_R (k_y,d - k_y) /
  k_x`` (``k_x`` is about 0.7 nose down; ``|k_x| >= 0.2`` in the division).

When the hover cannot balance the heave row (``mode='auto'``): ``calm`` has no heave disturbance,
so ``cos(theta) = 0`` (nose straight down) and ``W z_G = 5.9 N m > 4.83 N m``.  Depth can then be
held only while moving (cross-flow drag and hull lift at an angle of attack: at least 0.17 m/s
horizontally, ``benchmarks/mission.py`` ``hold_bounds``), and the law loiters on a circle of
``loiter_radius`` at ``loiter_speed`` (the LOS law's loiter, whose pitch trim holds the depth).
``auto`` decides when the hold starts, from ``d_Z`` averaged since the start of the run (the
first second, the observer's start-up, left out; a running mean, then a low-pass over
``decision_time``): hover if ``d_Z >= (B - W) cos(theta_max) + decision_margin``.  A hold that
starts before the estimate has ``decision_time`` behind it (a plan with ``T_f = 0``) hovers
provisionally and decides once, blending to the loiter if so.

The switch from tracking is smooth: over ``blend_time`` the core blends the tracking law's
reference into the hold's, ``V_ref = V_track + beta (V_hold - V_track)``, ``beta`` the quintic
smoothstep (zero slope at both ends), so ``tau`` has no step at ``T_f``.

The hover is plain arithmetic on the measured state and on the explicit state (:class:`HoldState`):
no iteration, no randomness (the loiter is the LOS law's, with its one Newton step per control step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from auv_msgs_py.inputs import excerpt

from .guidance import UnderactuatedLOS, model_N

__all__ = ['StationKeeping', 'HoldState', 'HOLD_MODES', 'smoothstep']

HOLD_MODES = ('auto', 'hover', 'loiter')
_WARMUP = 1.0        # s of observer start-up left out of the decision's estimate
_ZERO3 = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))   # an "attitude" whose k is 0: no hydrostatics


def _clip(x: float, lim: float) -> float:
    return lim if x > lim else (-lim if x < -lim else x)


def smoothstep(x: float) -> float:
    """Quintic ``6x^5 - 15x^4 + 10x^3`` on ``[0, 1]`` (0 and 1 outside): zero slope and curvature at both ends."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    y = x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
    return 1.0 if y > 1.0 else y                # round-off can pass 1 by an ulp or two near x = 1


def _number(name: str, value, *, low: float | None = 0.0, strict: bool = False, high: float | None = None) -> float:
    if isinstance(value, bool):
        raise ValueError(f'hold parameter {name} must be a number, got {excerpt(value)}')
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'hold parameter {name} must be a number, got {excerpt(value)}') from None
    if not math.isfinite(v) or (low is not None and (v < low or (strict and v == low))) or \
            (high is not None and v > high):
        rng = f'{">" if strict else ">="} {low}' if low is not None else 'finite'
        if high is not None:
            rng += f' and <= {high}'
        raise ValueError(f'hold parameter {name} must be {rng}, got {excerpt(value)}')
    return v


@dataclass
class HoldState:
    """The station keeper's whole memory (explicit, so that a vectorised loop can carry it).

    ``t0`` entry time of the current hold (None: not holding); ``psi0`` heading at entry [rad];
    ``mode`` ``'hover'``/``'loiter'`` chosen at entry; ``dz_f`` ``d_Z`` low-passed over
    ``filter_time`` [N]; ``dz_slow`` ``d_Z`` low-passed over ``decision_time`` since the start of the
    run [N] (None before the first sample); ``i_z`` integral of the depth error [m s].
    """

    t0: float | None = None
    psi0: float = 0.0
    mode: str = 'hover'
    dz_f: float = 0.0
    dy_f: float = 0.0
    dz_slow: float | None = None
    i_z: float = 0.0
    n_obs: int = 0
    decided: bool = False
    prev_mode: str | None = None
    t_switch: float = 0.0


class StationKeeping:
    """Pitched hover with a turning heading (module docstring); the loiter where hovering is impossible.

    Parameters (SI units, radians)
    ----------
    model : ``auv_sim.remus100.Remus100``
        The controller's model (``W``, ``B``, ``z_G`` and the hydrodynamic heave force).
    limits : ``auv_sim.actuators.ActuatorLimits`` or None
        ``M_max`` bounds the hover pitch.
    dt : float
        Control step [s].
    mode : ``'auto'`` | ``'hover'`` | ``'loiter'``
    yaw_rate : float
        Heading turn rate while hovering [rad/s] (sign: clockwise seen from above, NED).
    k_x, du_max : float
        Along-body position gain [1/s] and its surge saturation [m/s].
    omega_z, zeta_z : float
        Natural frequency [rad/s] and damping of the body-z position loop (through pitch).
    f_z_max : float
        Bound of the heave force that loop asks for [N].
    k_i, i_max : float
        Depth-integral gain [1/s] and the bound of its contribution ``k_i int(e_z)`` [m].
    k_R : float
        Tilt gain [1/s] of the loop on the down vector.
    pitch_max, moment_margin : float
        Bounds of the hover pitch [rad]: ``|theta| <= pitch_max`` and ``W z_G |sin(theta)| <= M_max -
        moment_margin`` [N m].
    blend_time : float
        Duration of the blend from the tracking reference [s] (0: switch at once).
    filter_time, decision_time, decision_margin : float
        Low-pass time constants of ``d_Z`` for the pitch [s] and for the ``auto`` decision [s], and
        the heave-force margin of that decision [N].
    loiter_radius, loiter_speed : float
        The loiter of ``mode='loiter'`` [m, m/s].
    los_params : dict, optional
        Parameters of the LOS law that flies the loiter (the core passes its own).
    """

    def __init__(self, model, limits=None, dt: float = 0.05, mode: str = 'auto', yaw_rate: float = 0.25,
                 k_x: float = 0.4, du_max: float = 0.3, omega_z: float = 0.3, zeta_z: float = 0.9,
                 f_z_max: float = 3.0, k_i: float = 0.05, i_max: float = 0.5, k_R: float = 1.0,
                 pitch_max: float = math.radians(60.0), moment_margin: float = 0.5, blend_time: float = 8.0,
                 filter_time: float = 2.0, decision_time: float = 10.0, decision_margin: float = -1.0,
                 loiter_radius: float = 0.2, loiter_speed: float = 0.07, los_params: dict | None = None):
        if mode not in HOLD_MODES:
            raise ValueError(f"hold parameter mode must be one of {', '.join(HOLD_MODES)}, got {excerpt(mode)}")
        self.mode = mode
        self.model = model
        p = model.params
        self.delta = p.W - p.B                     # net weight [N]; < 0: positively buoyant
        self.m22 = float(model.M[1, 1])
        self.m33 = float(model.M[2, 2])
        self.dt = _number('dt', dt, strict=True)
        self.yaw_rate = _number('yaw_rate', yaw_rate, low=-1.0, high=1.0)
        self.k_x = _number('k_x', k_x)
        self.du_max = _number('du_max', du_max)
        self.omega_z = _number('omega_z', omega_z, strict=True)
        self.zeta_z = _number('zeta_z', zeta_z)
        self.f_z_max = _number('f_z_max', f_z_max)
        self.k_i = _number('k_i', k_i)
        self.i_max = _number('i_max', i_max)
        self.k_R = _number('k_R', k_R, strict=True)
        self.pitch_max = _number('pitch_max', pitch_max, strict=True, high=math.pi / 2)
        self.moment_margin = _number('moment_margin', moment_margin)
        self.blend_time = _number('blend_time', blend_time)
        self.filter_time = _number('filter_time', filter_time)
        self.decision_time = _number('decision_time', decision_time)
        self.decision_margin = _number('decision_margin', decision_margin, low=None)
        self.loiter_radius = _number('loiter_radius', loiter_radius, strict=True)
        self.loiter_speed = _number('loiter_speed', loiter_speed, strict=True)
        self._alpha = 1.0 - math.exp(-self.dt / self.filter_time) if self.filter_time > 0.0 else 1.0
        self._alpha_slow = 1.0 - math.exp(-self.dt / self.decision_time) if self.decision_time > 0.0 else 1.0
        # Hover pitch bound: the hydrostatic pitch moment must leave moment_margin of M_max.
        M_max = float(limits.tau_max[4]) if limits is not None else math.inf
        wz = abs(p.W * p.z_G - p.B * p.z_B)
        s_max = 1.0 if wz == 0.0 else min(1.0, max(0.0, M_max - self.moment_margin) / wz)
        self.theta_max = min(self.pitch_max, math.asin(s_max))
        self.c_min = math.cos(self.theta_max)
        # Roll stiffness W z_G - B z_B: without it the heel is free (and a spin would need a roll moment).
        self.roll_neutral = abs(p.W * p.z_G - p.B * p.z_B) < 1e-9
        self.spin = 0.0 if self.roll_neutral else self.yaw_rate
        self.ky_max = 0.5
        lp = dict(los_params or {})
        lp.update(hold_mode='loiter', loiter_radius=self.loiter_radius, loiter_speed=self.loiter_speed, dt=self.dt)
        self._loiter = UnderactuatedLOS(**lp)
        self.state = HoldState()
        self.last: dict = {}

    def reset(self) -> None:
        """Forget everything (a new run)."""
        self.state = HoldState()
        self._loiter.reset()
        self.last = {}

    def leave(self) -> None:
        """The reference moves again (a new plan): end the hold, keep the slow estimate."""
        self.state = HoldState(dz_slow=self.state.dz_slow, n_obs=self.state.n_obs)
        self._loiter.reset()

    @property
    def active(self) -> bool:
        return self.state.t0 is not None

    def hover_feasible(self, d_Z: float) -> bool:
        """Can the pitch balance the heave row at rest, ``(W - B) cos(theta) + d_Z = 0`` with
        ``|theta| <= theta_max``, with ``decision_margin`` [N] to spare?"""
        if self.delta == 0.0:
            return False
        need = -d_Z / self.delta * abs(self.delta)          # |W - B| cos(theta) at the balance
        return abs(self.delta) * self.c_min + self.decision_margin <= need <= abs(self.delta)

    def observe(self, d_hat) -> None:
        """Every control step (tracking or holding): the slow ``d_Z`` estimate for the ``auto`` decision."""
        if d_hat is None:
            return
        s = self.state
        s.n_obs += 1
        k = s.n_obs - int(round(_WARMUP / self.dt))      # samples after the observer's start-up
        if k <= 0:
            return
        dz = float(d_hat[2])
        # Running mean at first (unbiased while short), then a low-pass over decision_time.
        a = max(1.0 / k, self._alpha_slow)
        s.dz_slow = dz if s.dz_slow is None else s.dz_slow + a * (dz - s.dz_slow)

    def blend(self, t: float) -> float:
        """Weight of the hold reference at ``t`` (0 at entry, 1 after ``blend_time``)."""
        t0 = self.state.t0
        if t0 is None:
            return 0.0
        if self.blend_time <= 0.0:
            return 1.0
        return smoothstep((t - t0) / self.blend_time)

    def reference(self, t: float, g, nu, goal, d_hat, model=None):
        """``(V_ref (6,), V_ref_dot (6,))`` holding the goal position ``goal[:3, 3]`` at time ``t``."""
        s = self.state
        G = np.asarray(g, dtype=float).tolist()
        dZ = 0.0 if d_hat is None else float(d_hat[2])
        if s.t0 is None:
            s.t0 = float(t)
            s.dz_f = dZ
            s.dy_f = 0.0 if d_hat is None else float(d_hat[1])
            s.i_z = 0.0
            s.mode = self._decide() if self.mode == 'auto' else self.mode
            s.decided = self.mode != 'auto' or self._mature()
        else:
            s.dz_f += self._alpha * (dZ - s.dz_f)
            if d_hat is not None:
                s.dy_f += self._alpha * (float(d_hat[1]) - s.dy_f)
            if not s.decided and self._mature():
                # A hold that began before the estimate was ready (e.g. T_f = 0): decide once, blend over.
                s.decided = True
                new = self._decide()
                if new != s.mode:
                    s.prev_mode, s.mode, s.t_switch = s.mode, new, float(t)
        V = self._mode_reference(s.mode, G, g, nu, goal, d_hat, model)
        if s.prev_mode is not None:
            b = smoothstep((t - s.t_switch) / self.blend_time) if self.blend_time > 0.0 else 1.0
            if b >= 1.0:
                s.prev_mode = None
            else:
                V_old = self._mode_reference(s.prev_mode, G, g, nu, goal, d_hat, model)
                V = V_old + b * (V - V_old)
        return V, np.zeros(6)

    def _mature(self) -> bool:
        return self.state.n_obs * self.dt >= _WARMUP + self.decision_time

    def _decide(self) -> str:
        dz = self.state.dz_slow
        if dz is None or not self._mature():
            return 'hover'          # provisional: decided again once the estimate has matured
        return 'hover' if self.hover_feasible(dz) else 'loiter'

    def _mode_reference(self, mode, G, g, nu, goal, d_hat, model) -> np.ndarray:
        if mode == 'loiter':
            V_ref, _ = self._loiter.reference(g, nu, goal, np.zeros(6), np.zeros(6), d_hat,
                                              self.model if model is None else model)
            return V_ref
        return self._hover(G, nu, goal)

    def _hover(self, G, nu, goal) -> np.ndarray:
        s = self.state
        (a00, a01, a02, rx), (a10, a11, a12, ry), (a20, a21, a22, rz) = G[0], G[1], G[2]
        ex, ey, ez = rx - float(goal[0][3]), ry - float(goal[1][3]), rz - float(goal[2][3])
        if self.k_i > 0.0:
            s.i_z = _clip(s.i_z + ez * self.dt, self.i_max / self.k_i)
            ez += self.k_i * s.i_z
        # Body-frame position error and the down vector k = R^T e3 (row 2 of R).
        x_b = a00 * ex + a10 * ey + a20 * ez
        y_b = a01 * ex + a11 * ey + a21 * ez
        z_b = a02 * ex + a12 * ey + a22 * ez
        kx, ky, kz = a20, a21, a22
        nu_l = nu.tolist() if type(nu) is np.ndarray else [float(x) for x in nu]
        u_ref = -_clip(self.k_x * x_b, self.du_max)
        N_hyd = model_N(self.model, nu_l, _ZERO3)          # hydrodynamic forces at nu, no hydrostatics
        oz = self.omega_z
        # Heave through the tilt of the buoyancy: (W - B) k_z + Z_hyd + d_Z = f_z.
        f_z = _clip(-self.m33 * (oz * oz * z_b + 2.0 * self.zeta_z * oz * nu_l[2]), self.f_z_max)
        kz_d = (f_z - N_hyd[2] - s.dz_f) / self.delta if self.delta != 0.0 else kz
        kz_d = 1.0 if kz_d > 1.0 else (self.c_min if kz_d < self.c_min else kz_d)
        if self.roll_neutral:
            # No righting moment: the heel is free, so the buoyancy balances the sway row as well.
            f_y = _clip(-self.m22 * (oz * oz * y_b + 2.0 * self.zeta_z * oz * nu_l[1]), self.f_z_max)
            ky_d = _clip((f_y - N_hyd[1] - s.dy_f) / self.delta, self.ky_max) if self.delta != 0.0 else ky
        else:
            ky_d = ky                                       # the righting moment sets the heel
        # Tilt loop on the down vector: k' = k x omega, so k_z' = k_x q and k_y' = -k_x r (p = 0).
        kxe = kx if abs(kx) > 0.2 else (0.2 if kx >= 0.0 else -0.2)
        spin = self.spin
        q_ref = spin * ky + self.k_R * (kz_d - kz) / kxe
        r_ref = spin * kz - self.k_R * (ky_d - ky) / kxe
        self.last = {'mode': 'hover', 'kz_d': kz_d, 'ky_d': ky_d, 'f_z': f_z, 'x_b': x_b, 'y_b': y_b,
                     'z_b': z_b, 'dz_f': s.dz_f, 'i_z': s.i_z}
        return np.array([u_ref, 0.0, 0.0, 0.0, q_ref, r_ref])
