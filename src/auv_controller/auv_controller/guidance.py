"""Guidance on SE(3): the velocity reference the outer loop (22) tracks.

The paper feeds the planned twist ``V*`` straight into (22) and argues that ``nu -> V*`` implies
``g -> g*`` (section 2.4).  That holds only if every axis can be driven: the underactuated REMUS
(only X, M, N act) is pushed off the path by any sway or heave force (the paper's 1 N sway and 5 N
heave constants, the 7 N net buoyancy, the centripetal sway force of a turn) and nothing brings
it back.  A guidance layer closes the pose loop through the actuated directions.

Pose error: ``E = g*^-1 g`` and ``xi_e = log(E) = (rho, phi)`` (``auv_msgs_py.se3.log``; the
vehicle relative to the reference, in the reference's body frame to first order).

Three laws, selected by name (:func:`make_guidance`):

``'paper'`` -- :class:`PaperLiteral`
    ``V_ref = V*``, ``V_ref' = V*'``: the paper's section 2.4 read literally (no pose feedback).

``'pose-full'`` -- :class:`FullPoseFeedback` (fully actuated vehicle)
    ``V_ref = Ad_{E^-1} V* - k_p xi_e``.  The first term is the reference twist seen from the
    vehicle, the second a proportional pose feedback on all six axes.  Since
    ``E' = E hat(nu - Ad_{E^-1} V*)`` and ``dexp^-1_{-xi} xi = xi``, a vehicle that tracks
    ``V_ref`` exactly has ``xi_e' = -k_p xi_e`` exactly (scalar ``k_p``), for any error size
    below a half turn.  (Bullo and Murray, "Tracking for fully actuated mechanical systems: a
    geometric framework", Automatica 35, 1999, the kinematic part.)

``'los'`` -- :class:`UnderactuatedLOS` (the underactuated vehicle: surge, pitch, yaw)
    3-D line-of-sight guidance with sideslip (crab) compensation on SE(3), after Fossen (2011,
    *Handbook of Marine Craft Hydrodynamics and Motion Control*, sections 10.3.2 and 10.5: LOS
    with crab-angle compensation) and Lekkas and Fossen (2014, "Integral LOS path following for
    curved paths based on a monotone cubic Hermite spline parametrization", IEEE TCST 22(6)):

    * cross-track errors from the pose error ``rho`` (reference frame): a desired attitude
      ``R_d = R* Rz(dpsi) Ry(dtheta)`` turns the nose back to the path with
      ``dpsi_los = -sigma atan(rho_y / Delta)``, ``dtheta_los = sigma atan(rho_z / Delta)``
      (``Delta`` the look-ahead distance, ``sigma`` the sign of the planned surge: the plan may
      drive backwards);
    * crab compensation from the observer: the sway velocity ``v_s`` at which the unactuated sway
      row balances, ``N_Y(nu_s) + d_hat_Y = 0`` (one damped Newton step per control step, warm
      started; this includes the sway force the plan's ``tau*`` needs but cannot get, e.g. the
      centripetal force of a turn), gives the heading offset that keeps the *course* on the path:
      ``dpsi_c = -atan(v_s / u)``.  With ``crab='measured'`` the measured ``v`` is used instead (no
      observer needed), with ``crab='none'`` none;
    * pitch trim for the net heave force (``trim='pitch'``, default): the pitch offset ``delta`` from
      the reference at which the heave row balances while the vehicle moves along the reference x
      axis at ``u_ref`` with its nose pitched by ``delta`` (body velocity ``Ry(delta)^T (u_ref, v_s,
      0)``, body acceleration ``Ry(delta)^T a*``, down vector ``k = Ry(delta)^T Rz(dpsi)^T R*^T e3``):
      ``F(delta) = N_Z(nu_b, k) + d_hat_Z - (M nu_b')_Z = 0``, hydrostatics, hull lift and cross-flow
      drag against the net buoyancy, the heave disturbance and the planned acceleration.  At rest it
      is the hover tilt ``(W - B) cos(theta) + d_Z = 0`` (44.4 deg nose down on the paper's +5 N),
      at cruise an angle of attack of a few degrees; one damped Newton step per control step on the
      branch with ``dF/ddelta < 0`` (nose down when buoyant: never the mirror root), ``|theta|``
      bounded so that the hydrostatic pitch moment leaves ``trim_moment_margin`` of ``M_max``, and
      at most ``trim_reverse_max`` against the buoyancy.  ``trim='crab'`` (the law before issue 12):
      the heave crab velocity ``w_s`` of ``N_Z + d_hat_Z = 0`` at ``u_ref`` and ``dtheta_c = atan(w_s /
      u)`` instead, a flight-path angle that at low speed (``u_min`` floor) is not the tilt the
      buoyancy needs;
    * attitude loop on SO(3): ``omega_ref = R^T R_d omega* - k_R log(R_d^T R)``, of which ``q`` and
      ``r`` are used (roll is unactuated and passively stable, ``z_G > 0``);
    * surge: ``u_ref = u* - sat(k_x x_b)`` with ``x_b`` the along-body position error
      ``(R^T (r - r*))_x``: when the nose points back at the reference (after a disturbance, or
      while holding the goal), surging closes the distance.

    The offsets are clipped (``psi_max``, ``theta_max``) and the surge correction saturates at
    ``du_max``; below ``u_min`` the crab angles use ``u_min`` (a crab angle is meaningless at rest).

    Holding the goal (the reference at rest, ``V* = V*' = 0``).  By default the controller core
    hands the hold to the station keeper (``station_keeping.py``: a pitched hover, heading
    turning) and runs this law with ``hold_mode='none'`` only to blend out of; with the core's
    ``hold='guidance'`` this law holds the goal itself (``hold_mode``):

    * ``'loiter'`` (default): the point of a horizontal circle of radius ``loiter_radius`` around
      the goal nearest the vehicle, moving along it at ``loiter_speed``, turning the way the vehicle
      already goes round the goal; depth is held by the LOS and trim terms above (the station
      keeper uses this where no hover exists: ``calm``);
    * ``'shuttle'``: back and forth along the goal's x axis at ``+-u_hold``, reversing when the
      along-track error leaves ``+-hold_band`` (each reversal flips the pitch, slowly: the vehicle
      loses depth meanwhile);
    * ``'none'``: the law as during the manoeuvre, with a zero reference twist.

All laws return ``(V_ref (6,), V_ref_dot (6,))``.  The feed-forward ``V_ref_dot`` is the plan's
``V*'`` (the correction's own derivative is left to the feedback, as in LOS practice).
"""

from __future__ import annotations

import copy
import math

import numpy as np

from auv_msgs_py import se3_single
from auv_msgs_py.inputs import excerpt

__all__ = ['model_N', 'trim_pitch_bound', 'PaperLiteral', 'FullPoseFeedback', 'UnderactuatedLOS', 'make_guidance',
           'GUIDANCE_NAMES']

GUIDANCE_NAMES = ('paper', 'pose-full', 'los')
JAC_EVERY = 10       # control steps between refreshes of the crab solve's Jacobian
CRAB_STEP = 0.02     # m/s, largest change of the crab velocities per control step
# N: heave-row differences from a dynamically feasible plan's own balance that the pitch trim leaves alone
# (the plan's feasibility residual is 0.2-0.6 N; at low speed the row hardly depends on the pitch, and the
# clamped Newton step would walk a residual of a few tenths of a newton to the trim bound)
PLAN_TRIM_DEADBAND = 0.25


def model_N(model, nu, R) -> list[float]:
    """``N(nu, eta)`` of one state as 6 floats: ``nu`` 6 numbers, ``R`` (3, 3) attitude (array or nested).

    Uses the model's unchecked float path when it has one (``Remus100.N_single`` on ``k = R^T e3``,
    ~20x faster than the checked, batched ``N``; the same arithmetic, so the same bits), else
    ``model.N``.
    """
    fast = getattr(model, 'N_single', None)
    if fast is not None:
        k = R[2]
        # tolist() gives the same Python floats as float() on each element, without a numpy scalar each.
        nu_f = nu.tolist() if type(nu) is np.ndarray and nu.dtype == np.float64 else [float(x) for x in nu]
        return list(fast(nu_f, (float(k[0]), float(k[1]), float(k[2]))))
    return np.asarray(model.N(np.asarray(nu, dtype=float), np.asarray(R, dtype=float)), dtype=float).tolist()


def trim_pitch_bound(model, pitch_max: float, moment_margin: float) -> float:
    """Largest ``|theta|`` whose hydrostatic pitch moment ``|W z_G - B z_B| sin(theta)`` leaves
    ``moment_margin`` of the vehicle's ``M_max`` (and at most ``pitch_max``) [rad]."""
    p = getattr(model, 'params', None)
    if p is None:
        return pitch_max
    wz = abs(p.W * p.z_G - p.B * p.z_B)
    if wz == 0.0:
        return pitch_max
    return min(pitch_max, math.asin(min(1.0, max(0.0, p.M_max - moment_margin) / wz)))


def _positive(name: str, value, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'guidance parameter {name} must be a number, got {excerpt(value)}') from None
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        raise ValueError(f'guidance parameter {name} must be {">= 0" if allow_zero else "> 0"}, got {excerpt(value)}')
    return v


def _clip(x: float, lim: float) -> float:
    return lim if x > lim else (-lim if x < -lim else x)


class PaperLiteral:
    """The paper's section 2.4: ``V_ref = V*`` (no pose feedback)."""

    name = 'paper'

    def reset(self) -> None:
        pass

    def reference(self, g, nu, g_star, V_star, V_star_dot, d_hat=None, model=None, a_plan=None):
        return np.array(V_star, dtype=float), np.array(V_star_dot, dtype=float)


class FullPoseFeedback:
    """``V_ref = Ad_{E^-1} V* - k_p log(E)``, ``E = g*^-1 g`` (module docstring); all six axes.

    ``k_p`` [1/s] > 0: the pose error decays as ``exp(-k_p t)`` when the velocity is tracked.
    """

    name = 'pose-full'

    def __init__(self, k_p: float = 0.5):
        self.k_p = _positive('k_p', k_p)

    def reset(self) -> None:
        pass

    def reference(self, g, nu, g_star, V_star, V_star_dot, d_hat=None, model=None, a_plan=None):
        g = np.asarray(g, dtype=float)
        g_star = np.asarray(g_star, dtype=float)
        E = np.empty((4, 4))
        E[:3, :3] = g_star[:3, :3].T @ g[:3, :3]
        E[:3, 3] = g_star[:3, :3].T @ (g[:3, 3] - g_star[:3, 3])
        E[3] = (0.0, 0.0, 0.0, 1.0)
        xi_e = np.array(se3_single.log_single(E))
        # Ad_{E^-1} = [[R_E^T, -R_E^T skew(p_E)], [0, R_E^T]]
        RT = E[:3, :3].T
        V = np.asarray(V_star, dtype=float)
        w_star = V[3:]
        v_part = RT @ (V[:3] + np.cross(w_star, E[:3, 3]))
        V_ref = np.concatenate([v_part, RT @ w_star]) - self.k_p * xi_e
        return V_ref, np.array(V_star_dot, dtype=float)


class UnderactuatedLOS:
    """3-D LOS guidance with observer-based crab compensation (module docstring).

    Parameters (SI units, radians)
    ----------
    lookahead : float
        ``Delta`` [m], the LOS look-ahead distance (smaller: stiffer return to the path).
    k_x : float
        Along-body position gain [1/s].
    du_max : float
        Saturation of the surge correction [m/s].
    k_R : float
        Attitude gain [1/s].
    psi_max, theta_max : float
        Clip of the heading and pitch offsets [rad].
    u_min : float
        Speed floor for the crab angles and the LOS sign [m/s].
    crab : ``'observer'`` | ``'measured'`` | ``'none'``
        Source of the sideslip compensation.
    hold_mode : ``'loiter'`` | ``'shuttle'`` | ``'none'``
        What the vehicle does while the reference holds the goal (class docstring).
    loiter_radius, loiter_speed : float
        Loiter circle around the goal [m] and the speed along it [m/s].
    crab_time_constant : float
        Low-pass time constant of the observer-based crab velocities [s] (0: none).
    dt : float
        Control step [s] (the core passes its own).
    u_hold : float
        Shuttle speed while holding the goal [m/s] (0: no shuttle, surge on the position error only).
    hold_band : float
        Half width of the shuttle's hysteresis band along the goal's x axis [m].
    trim : ``'pitch'`` | ``'crab'``
        How the heave row is balanced: the pitch trim (module docstring) or the heave crab angle.
    trim_max, trim_moment_margin : float
        Bounds of the trimmed pitch: ``|theta| <= trim_max`` [rad] and the hydrostatic pitch moment
        ``|W z_G - B z_B| sin(theta) <= M_max - trim_moment_margin`` [N m].
    trim_step : float
        Largest change of the trim per control step [rad].
    trim_reverse_max : float
        Largest trim against the buoyancy (nose up when buoyant) [rad].
    """

    name = 'los'

    def __init__(self, lookahead: float = 1.5, k_x: float = 0.4, du_max: float = 0.6, k_R: float = 1.0,
                 psi_max: float = math.radians(60.0), theta_max: float = math.radians(35.0), u_min: float = 0.3,
                 crab: str = 'observer', hold_mode: str = 'loiter', u_hold: float = 0.3, hold_band: float = 0.3,
                 loiter_radius: float = 1.0, loiter_speed: float = 0.2, crab_time_constant: float = 1.0,
                 dt: float = 0.05, trim: str = 'pitch', trim_max: float = math.radians(60.0),
                 trim_moment_margin: float = 0.5, trim_step: float = 0.05, trim_reverse_max: float = 0.17):
        self.lookahead = _positive('lookahead', lookahead)
        self.k_x = _positive('k_x', k_x, allow_zero=True)
        self.du_max = _positive('du_max', du_max, allow_zero=True)
        self.k_R = _positive('k_R', k_R)
        self.psi_max = _positive('psi_max', psi_max)
        self.theta_max = _positive('theta_max', theta_max)
        if self.psi_max >= math.pi / 2 or self.theta_max >= math.pi / 2:
            raise ValueError(f'guidance parameters psi_max, theta_max must be < pi/2, got {excerpt(psi_max)}, '
                             f'{excerpt(theta_max)}')
        self.u_min = _positive('u_min', u_min)
        if crab not in ('observer', 'measured', 'none'):
            raise ValueError(f"guidance parameter crab must be 'observer', 'measured' or 'none', got {excerpt(crab)}")
        self.crab = crab
        self.tan_max = math.tan(max(self.psi_max, self.theta_max))
        if hold_mode not in ('loiter', 'shuttle', 'none'):
            raise ValueError(f"guidance parameter hold_mode must be 'loiter', 'shuttle' or 'none', "
                             f'got {excerpt(hold_mode)}')
        self.hold_mode = hold_mode
        self.loiter_radius = _positive('loiter_radius', loiter_radius)
        self.loiter_speed = _positive('loiter_speed', loiter_speed)
        self.crab_time_constant = _positive('crab_time_constant', crab_time_constant, allow_zero=True)
        self.dt = _positive('dt', dt)
        self.crab_alpha = 1.0 if self.crab_time_constant == 0.0 else 1.0 - math.exp(-self.dt / self.crab_time_constant)
        self.u_hold = _positive('u_hold', u_hold, allow_zero=True)
        self.hold_band = _positive('hold_band', hold_band, allow_zero=True)
        if trim not in ('pitch', 'crab'):
            raise ValueError(f"guidance parameter trim must be 'pitch' or 'crab', got {excerpt(trim)}")
        self.trim = trim
        self.trim_max = _positive('trim_max', trim_max)
        if self.trim_max >= math.pi / 2:
            raise ValueError(f'guidance parameter trim_max must be < pi/2, got {excerpt(trim_max)}')
        self.trim_moment_margin = _positive('trim_moment_margin', trim_moment_margin, allow_zero=True)
        self.trim_step = _positive('trim_step', trim_step)
        self.trim_reverse_max = _positive('trim_reverse_max', trim_reverse_max, allow_zero=True)
        self._trim_bound = {}      # model id -> pitch bound from its moment budget
        self.reset()

    def reset(self) -> None:
        self._vw = (0.0, 0.0)      # warm start of the crab solve
        self._crab_f = (0.0, 0.0)  # its low-passed value
        self._jac = None           # its chord Jacobian (inverse), refreshed every JAC_EVERY calls
        self._calls = 0
        self._delta = 0.0          # pitch trim (warm start)
        self._dz_f = 0.0
        self._trim_init = False
        self._shuttle = 0.0        # hold shuttle direction: 0 (not holding), +1, -1
        self._loiter_dir = 0.0     # loiter direction: 0 (not holding), +1 clockwise seen from above (NED), -1
        self.last = {}             # diagnostics of the latest call (offsets, crab velocities)

    def _crab_velocities(self, nu, R, u_ref, d_hat, model, a_yz=(0.0, 0.0)) -> tuple[float, float]:
        """Sway/heave velocities where the unactuated rows balance: one chord-Newton step per call.

        The rows balance with the planned acceleration: ``N_Y(nu_s) + d_Y = (M V*')_Y`` (``a_yz``, the
        sway and heave rows of ``M V*'``), so that on a dynamically feasible plan without disturbance the
        balance is the plan's own sideslip ``v*``.

        The 2x2 Jacobian of ``N_Y, N_Z`` in ``(v, w)`` (finite differences, damped by -1 N s/m because
        the hydrodynamic slope vanishes at rest) is refreshed every ``JAC_EVERY`` calls; the
        residual is evaluated every call, so the iteration converges to the same balance.
        """
        if self.crab == 'none':
            return 0.0, 0.0
        if self.crab == 'measured' or d_hat is None or model is None:
            return float(nu[1]), float(nu[2])
        v, w = self._vw
        p, q, r = float(nu[3]), float(nu[4]), float(nu[5])
        f0 = model_N(model, (u_ref, v, w, p, q, r), R)
        if self._jac is None or self._calls % JAC_EVERY == 0:
            h = 1e-4
            fv = model_N(model, (u_ref, v + h, w, p, q, r), R)
            fw = model_N(model, (u_ref, v, w + h, p, q, r), R)
            a = (fv[1] - f0[1]) / h - 1.0
            b = (fw[1] - f0[1]) / h
            c = (fv[2] - f0[2]) / h
            d = (fw[2] - f0[2]) / h - 1.0
            det = a * d - b * c
            self._jac = (d / det, -b / det, -c / det, a / det) if det != 0.0 and math.isfinite(det) else None
        self._calls += 1
        if self._jac is None:
            return v, w
        i00, i01, i10, i11 = self._jac
        r1, r2 = f0[1] + float(d_hat[1]) - a_yz[0], f0[2] + float(d_hat[2]) - a_yz[1]
        vmax = max(abs(u_ref), self.u_min) * self.tan_max
        # Steps limited to CRAB_STEP: the v|v| terms make a full Newton step from rest overshoot wildly.
        v = _clip(v - _clip(i00 * r1 + i01 * r2, CRAB_STEP), vmax)
        w = _clip(w - _clip(i10 * r1 + i11 * r2, CRAB_STEP), vmax)
        self._vw = (v, w)
        return v, w

    def _pitch_trim(self, nu, k_star, dpsi, u_ref, v_s, a_ref, d_hat, model, w_star=0.0, v_star=0.0,
                    a_plan=None) -> float:
        """Pitch offset delta from the reference attitude at which the heave row balances (one Newton step).

        The vehicle moves with the reference's velocity ``(u_ref, v_s, w*)`` (reference frame; ``w* = 0`` on
        a kinematic plan) with its nose pitched by ``delta``: body velocity ``Ry(delta)^T (u_ref, v_s, w*)``,
        body acceleration ``Ry(delta)^T a_ref``; the down
        vector ``k = Ry(delta)^T Rz(dpsi)^T R*^T e3``.  Residual
        ``F(delta) = N_Z(nu_b, k) + d_Z - (M nu_b')_Z``: hydrostatics, hull lift and cross-flow drag
        against the net heave force and the planned acceleration.  At rest it is the hover balance
        ``(W - B) cos(theta) + d_Z = 0``; at speed a small angle of attack.

        A dynamically feasible plan's heave row balances with the steady disturbance it was planned for,
        ``d0_Z = (M V*')_Z - N_Z(V*)`` (zero for a calm-water plan; ``a_plan`` = ``V*'``): the trim answers
        ``d_Z - d0_Z``, and of the feed-forward's step-average acceleration ``a_ref`` only its difference
        from ``V*'`` (``f_plan``), not the plan's own balance.
        """
        dZ = 0.0 if d_hat is None else float(d_hat[2])
        self._dz_f += self.crab_alpha * (dZ - self._dz_f) if self._trim_init else 0.0
        if not self._trim_init:
            self._dz_f = dZ
            self._trim_init = True
        dz = self._dz_f
        cp, sp = math.cos(dpsi), math.sin(dpsi)
        kx = cp * k_star[0] + sp * k_star[1]
        ky = -sp * k_star[0] + cp * k_star[1]
        kz = k_star[2]
        M = model.M
        m20, m22, m24 = float(M[2, 0]), float(M[2, 2]), float(M[2, 4])
        ax, az, aq = float(a_ref[0]), float(a_ref[2]), float(a_ref[4])
        p, q, r = float(nu[3]), float(nu[4]), float(nu[5])

        # A dynamically feasible plan (sway or heave in V*: the kinematic plans have none) balances its own
        # heave row with d0: F(0) = d_Z - d0_Z, the step average's share of the acceleration taken out.
        f_plan = 0.0
        dynamic = v_star != 0.0 or w_star != 0.0
        if dynamic and a_plan is not None:
            f_plan = (m20 * (float(a_plan[0]) - ax) + m22 * (float(a_plan[2]) - az)
                      + m24 * (float(a_plan[4]) - aq))

        def F(dl):
            c, s = math.cos(dl), math.sin(dl)
            nb = (c * u_ref - s * w_star, v_s, s * u_ref + c * w_star, p, q, r)
            k = (c * kx - s * kz, ky, s * kx + c * kz)
            abx, abz = c * ax - s * az, s * ax + c * az
            return (model_N(model, nb, ((0, 0, 0), (0, 0, 0), k))[2] + dz - (m20 * abx + m22 * abz + m24 * aq)
                    - f_plan)

        dl = self._delta
        f_raw = F(dl)
        f0 = f_raw
        if dynamic:
            f0 = 0.0 if abs(f_raw) <= PLAN_TRIM_DEADBAND else f_raw - math.copysign(PLAN_TRIM_DEADBAND, f_raw)
        h = 1e-4
        d = (F(dl + h) - f_raw) / h
        # The branch with dF/ddelta < 0 (nose down when buoyant, up when heavy): never the mirror root.
        d = min(d, -1.0) if math.isfinite(d) else -1.0
        dl -= _clip(f0 / d, self.trim_step)
        # Pitch bound from the moment budget (absolute pitch ~ plan pitch + delta).
        bound = self._trim_bound.get(id(model))
        if bound is None:
            bound = self._trim_bound[id(model)] = trim_pitch_bound(model, self.trim_max, self.trim_moment_margin)
        th_p = math.asin(max(-1.0, min(1.0, -kx)))  # plan pitch (k_x = -sin(theta))
        lo, hi = -bound - th_p, bound - th_p
        # Against the buoyancy (nose up when buoyant) at most trim_reverse_max: braking at low speed
        # would otherwise flip the nose up just before the hold needs it down.
        mp = getattr(model, 'params', None)
        if mp is None or mp.W <= mp.B:
            hi = min(hi, self.trim_reverse_max)
        else:
            lo = max(lo, -self.trim_reverse_max)
        dl = lo if dl < lo else (hi if dl > hi else dl)
        self._delta = dl
        return dl

    def reference(self, g, nu, g_star, V_star, V_star_dot, d_hat=None, model=None, a_plan=None):
        """``(V_ref, V_ref')``; ``V_star_dot`` the acceleration the feed-forward uses (the step average),
        ``a_plan`` the plan's own ``V*'`` (None: the same), whose heave row the pitch trim reads."""
        # any() of the floats: the same test as np.any (NaN counts as nonzero), without numpy's reduction.
        holding = not any(np.asarray(V_star).tolist()) and not any(np.asarray(V_star_dot).tolist())
        if holding and self.hold_mode == 'loiter':
            g_t, V_t = self._loiter_target(g, g_star)
            V_ref, V_ref_dot = self._track(g, nu, g_t, V_t, np.zeros(6), d_hat, model, shuttle=False, a_plan=None)
            self.last['holding'] = True
            return V_ref, V_ref_dot
        if not holding:
            self._loiter_dir = 0.0
        return self._track(g, nu, g_star, V_star, V_star_dot, d_hat, model,
                           shuttle=holding and self.hold_mode == 'shuttle', a_plan=a_plan)

    def _loiter_target(self, g, g_star):
        """The point of the horizontal loiter circle around the goal nearest the vehicle, moving along it."""
        c = g_star[:3, 3]
        dx, dy = float(g[0, 3] - c[0]), float(g[1, 3] - c[1])
        hx, hy = float(g[0, 0]), float(g[1, 0])         # body x axis, horizontal part
        if dx * dx + dy * dy < 1e-12:
            dx, dy = -hy, hx                            # on the centre: start beside the heading
        if self._loiter_dir == 0.0:
            # Keep turning the way the vehicle already goes round the goal.
            self._loiter_dir = 1.0 if dx * hy - dy * hx >= 0.0 else -1.0
        phi = math.atan2(dy, dx)
        psi = phi + self._loiter_dir * math.pi / 2
        cp, sp = math.cos(psi), math.sin(psi)
        g_t = np.array([[cp, -sp, 0.0, c[0] + self.loiter_radius * math.cos(phi)],
                        [sp, cp, 0.0, c[1] + self.loiter_radius * math.sin(phi)],
                        [0.0, 0.0, 1.0, c[2]], [0.0, 0.0, 0.0, 1.0]])
        yaw_rate = self._loiter_dir * self.loiter_speed / self.loiter_radius
        V_t = np.array([self.loiter_speed, 0.0, 0.0, 0.0, 0.0, yaw_rate])
        return g_t, V_t

    def _track(self, g, nu, g_star, V_star, V_star_dot, d_hat, model, shuttle, a_plan=None):
        # Python floats throughout: on 3x3 matrices numpy's per-call overhead dominates.
        G = np.asarray(g, dtype=float).tolist()
        S = np.asarray(g_star, dtype=float).tolist()
        Vs = np.asarray(V_star, dtype=float).tolist()
        (a00, a01, a02, rx), (a10, a11, a12, ry), (a20, a21, a22, rz) = G[0], G[1], G[2]
        (b00, b01, b02, sx), (b10, b11, b12, sy), (b20, b21, b22, sz) = S[0], S[1], S[2]
        dx, dy, dz = rx - sx, ry - sy, rz - sz
        # E = g*^-1 g: rotation R*^T R, translation R*^T (r - r*); xi_e = log(E).
        E = [[b00 * a00 + b10 * a10 + b20 * a20, b00 * a01 + b10 * a11 + b20 * a21, b00 * a02 + b10 * a12 + b20 * a22,
              b00 * dx + b10 * dy + b20 * dz],
             [b01 * a00 + b11 * a10 + b21 * a20, b01 * a01 + b11 * a11 + b21 * a21, b01 * a02 + b11 * a12 + b21 * a22,
              b01 * dx + b11 * dy + b21 * dz],
             [b02 * a00 + b12 * a10 + b22 * a20, b02 * a01 + b12 * a11 + b22 * a21, b02 * a02 + b12 * a12 + b22 * a22,
              b02 * dx + b12 * dy + b22 * dz]]
        rho = se3_single.log_single(E)
        u_star = Vs[0]
        sigma = -1.0 if u_star < -self.u_min else 1.0
        # Surge: the along-body position error (vehicle ahead of the reference -> slow down).
        x_b = a00 * dx + a10 * dy + a20 * dz
        u_ref = u_star - _clip(self.k_x * x_b, self.du_max)
        holding = shuttle and self.u_hold > 0.0
        if holding:
            if self._shuttle == 0.0:
                self._shuttle = 1.0 if nu[0] >= 0.0 else -1.0
            if rho[0] > self.hold_band:
                self._shuttle = -1.0
            elif rho[0] < -self.hold_band:
                self._shuttle = 1.0
            sigma = self._shuttle
            u_ref = sigma * self.u_hold
        else:
            self._shuttle = 0.0
        # LOS back to the path (reference-frame cross-track errors).
        dpsi_los = -sigma * math.atan2(rho[1], self.lookahead)
        dth_los = sigma * math.atan2(rho[2], self.lookahead)
        # Crab compensation: keep the course, not the heading, on the path.
        a_yz = (0.0, 0.0)
        if model is not None and d_hat is not None and self.crab == 'observer':
            Mx = model.M
            ad = np.asarray(V_star_dot, dtype=float).tolist()
            a_yz = (sum(float(Mx[1, j]) * ad[j] for j in range(6)), sum(float(Mx[2, j]) * ad[j] for j in range(6)))
        v_s, w_s = self._crab_velocities(nu, G, u_ref, d_hat, model, a_yz)
        if self.crab == 'observer' and self.crab_alpha < 1.0:
            # Low-pass the balance velocities: d_hat carries the white random part of d (K0 trades
            # lag for noise), which would otherwise shake the attitude reference.
            vf, wf = self._crab_f
            a = self.crab_alpha
            v_s, w_s = vf + a * (v_s - vf), wf + a * (w_s - wf)
            self._crab_f = (v_s, w_s)
        u_eff = sigma * max(abs(u_ref), self.u_min) if abs(u_ref) < self.u_min else u_ref
        # The course offset relative to the plan's own: a dynamically feasible plan already slips by v*.
        u_se = sigma * max(abs(u_star), self.u_min) if abs(u_star) < self.u_min else u_star
        v_star, w_star = Vs[1], Vs[2]
        dpsi = _clip(dpsi_los - math.atan(v_s / u_eff) + math.atan(v_star / u_se), self.psi_max)
        if self.trim == 'pitch' and model is not None:
            delta = self._pitch_trim(nu, (b20, b21, b22), dpsi, u_ref, v_s, V_star_dot, d_hat, model, w_star, v_star,
                                     V_star_dot if a_plan is None else a_plan)
            dth = _clip(dth_los, self.theta_max) + delta
        else:
            dth = _clip(dth_los + math.atan(w_s / u_eff), self.theta_max)
        # R_d = R* Rz(dpsi) Ry(dth);  Rz Ry = [[cp ct, -sp, cp st], [sp ct, cp, sp st], [-st, 0, ct]].
        cp, sp, ct, st = math.cos(dpsi), math.sin(dpsi), math.cos(dth), math.sin(dth)
        q00, q01, q02 = cp * ct, -sp, cp * st
        q10, q11, q12 = sp * ct, cp, sp * st
        q20, q21, q22 = -st, 0.0, ct
        d00 = b00 * q00 + b01 * q10 + b02 * q20
        d01 = b00 * q01 + b01 * q11 + b02 * q21
        d02 = b00 * q02 + b01 * q12 + b02 * q22
        d10 = b10 * q00 + b11 * q10 + b12 * q20
        d11 = b10 * q01 + b11 * q11 + b12 * q21
        d12 = b10 * q02 + b11 * q12 + b12 * q22
        d20 = b20 * q00 + b21 * q10 + b22 * q20
        d21 = b20 * q01 + b21 * q11 + b22 * q21
        d22 = b20 * q02 + b21 * q12 + b22 * q22
        # F = R_d^T R (vehicle relative to the desired attitude), e_R = log(F).
        F = [[d00 * a00 + d10 * a10 + d20 * a20, d00 * a01 + d10 * a11 + d20 * a21, d00 * a02 + d10 * a12 + d20 * a22],
             [d01 * a00 + d11 * a10 + d21 * a20, d01 * a01 + d11 * a11 + d21 * a21, d01 * a02 + d11 * a12 + d21 * a22],
             [d02 * a00 + d12 * a10 + d22 * a20, d02 * a01 + d12 * a11 + d22 * a21, d02 * a02 + d12 * a12 + d22 * a22]]
        ex, ey, ez = se3_single.so3_log_single(F)
        # omega_ref = F^T omega* - k_R e_R  (R^T R_d = F^T); only q and r are used.
        wx, wy, wz = Vs[3], Vs[4], Vs[5]
        k_R = self.k_R
        q_ref = F[0][1] * wx + F[1][1] * wy + F[2][1] * wz - k_R * ey
        r_ref = F[0][2] * wx + F[1][2] * wy + F[2][2] * wz - k_R * ez
        V_ref = np.array(Vs)
        V_ref[0] = u_ref
        V_ref[4] = q_ref
        V_ref[5] = r_ref
        self.last = {'dpsi': dpsi, 'dtheta': dth, 'v_crab': v_s, 'w_crab': w_s, 'x_b': x_b, 'holding': holding,
                     'attitude_error': (ex, ey, ez)}
        return V_ref, np.array(V_star_dot, dtype=float)


def carry_state(old, new) -> bool:
    """Give ``new``, a guidance law just built with other parameters, the running state of ``old`` if it is the
    same law: what its ``reset()`` sets (the LOS law's crab warm start and low-pass, pitch trim, hold
    direction), so a live parameter change goes on from where the law was.  False (nothing carried) for
    another law, which starts afresh."""
    if type(old) is not type(new):
        return False
    probe = object.__new__(type(new))
    probe.reset()                     # the names reset() sets are the law's whole running state
    for name in vars(probe):
        setattr(new, name, copy.deepcopy(getattr(old, name)))
    return True


def make_guidance(name: str, **params):
    """A guidance law by name: ``'paper'``, ``'pose-full'`` (``k_p``) or ``'los'`` (see its parameters)."""
    if name == 'paper':
        if params:
            raise ValueError(f'guidance paper takes no parameters, got {sorted(params)}')
        return PaperLiteral()
    cls = {'pose-full': FullPoseFeedback, 'los': UnderactuatedLOS}.get(name)
    if cls is not None:
        try:
            return cls(**params)
        except TypeError:
            import inspect
            known = [k for k in inspect.signature(cls).parameters]
            bad = sorted(set(params) - set(known))
            raise ValueError(f'guidance {name}: unknown parameter {excerpt(bad[0] if bad else params)} '
                             f'(expected {", ".join(known)})') from None
    raise ValueError(f'unknown guidance {excerpt(name)}; expected one of {", ".join(GUIDANCE_NAMES)}')
