"""Station keeping of the underactuated vehicle after ``T_f``: fly the best steady state the physics allows.

The reference holds the goal at rest after ``T_f``.  A vehicle with only X, M, N cannot in general
stay still (``auv_sim.steady_state``): the heave row is reached only through the attitude (REMUS is
``B - W = 7 N`` positively buoyant, and the buoyancy acts along the body's down vector ``k = R^T e3``),
the body-fixed sway force is not balanced at all by a roll-stable vehicle, and with too little or
too much heave force no tilt balances the heave row at rest.  What it can do is a *steady state*: a
constant body twist ``nu*`` while the heading turns at ``Omega`` about the vertical (``omega = Omega
k``); it then runs round a circle of radius ``|v*| / |Omega|`` about the goal.  ``auv_sim.steady_state
.best_hold`` finds the one of least radius for a body-fixed disturbance:

* the *hover* (``u* = 0``) where the tilt balances heave and buoyancy, ``(W - B) cos(theta) + d_Z = 0``
  with the pitch moment ``W z_G sin(theta)`` within the fins' authority (the paper's ``d_Z = 5 N``:
  -44 deg and up; a heave force in [3.96, 7] N): the unbalanced sway drifts the vehicle sideways and
  the spin circles the drift; the spin's direction and rate come from the moment budget (the spin's
  own heave and pitch terms change the balance: 0.31 rad/s on the paper's disturbance, with the margins);
* the tightest steady *circle* where no hover exists: a little forward speed along the pitched nose
  whose hull lift makes up the heave the tilt cannot give (0.25 m at 0.05 m/s for 0.65 of the paper's
  disturbance).  Circles that need more speed (``u_steady_max``; calm water: 0.48 m at 0.11 m/s surge,
  -53 deg) rest on the lift and cross-flow drag at speed, which the tilt law below does not steer: there
  the LOS law's loiter flies instead.

The law (``mode='auto'``) chooses from those for the observer's disturbance estimate ``d_hat``
averaged since the start (:meth:`StationKeeping.observe`; the first second, the observer's start-up,
left out; a running mean, then a low-pass over ``decision_time``; for the later decisions the mean since
the hold settled), with ``thrust_margin``,
``pitch_margin`` and ``yaw_margin`` of the limits left to the feedback, and flies the chosen state
(:class:`SteadyTarget`: ``u*``, ``Omega``, the tilt bound, the vehicle's place on the circle ``rho_b``); of two
hovers within ``hover_slack`` of each other it flies the one that leaves ``hover_pitch_margin`` of ``M_max``
(:func:`choose_target`).
The decision is made when the hold starts and again every ``decision_period`` once the estimate has moved
by more than ``decision_tolerance`` from the one it was made for (hysteresis; the turning direction is
kept unless the other promises ``switch_margin`` less radius); a new target is blended in over
``blend_time`` (the targets' numbers interpolated, so the reference stays continuous).  Where no steady
state exists at all it loiters (the LOS law's loiter, ``loiter_radius`` at ``loiter_speed``).

The steady-state law gives the outer loop (22) a velocity reference ``V_ref = (u_ref, 0, 0, 0, q_ref,
r_ref)`` (``v, w, p`` are not actuated):

* position error relative to the vehicle's place on the circle, in body axes:
  ``e_b = R^T (r - r_goal) - rho_b`` (``rho_b = -(k* x v*) / Omega``, fixed in the body frame);
* surge: ``u_ref = u* - sat(k_x x_b, du_max)`` (the outer loop's ``-N - d_hat`` adds the trim thrust);
* heave through the tilt of the buoyancy: the body-z force the position loop wants, ``f_z = sat(-m_33
  (omega_z^2 z_b + 2 zeta_z omega_z (w - w*)), f_z_max)`` plus the depth trim's share, comes from the tilt
  ``alpha`` with ``(W - B) cos(alpha) + Z_hyd(nu) + d_Z = f_z`` (``Z_hyd`` the hydrodynamic heave force at
  the measured ``nu``, the hull lift at speed included; ``d_Z`` the estimate low-passed over
  ``filter_time``), solved about the balance without feedback, ``alpha = alpha_eq + (cos(alpha_eq) -
  k_z,d) / max(sin(alpha_eq), sin 25 deg)`` (near level the exact slope vanishes, and the heave noise
  would swing the tilt by tens of degrees), within ``[0, theta_b]`` (``theta_b`` the tilt at which the
  moment that holds it, at the target's heel, speeds and spin, leaves ``tilt_margin`` of ``M_max``:
  ``auv_sim.steady_state.tilt_bound``);
* the depth trim ``f_i`` [N]: the world-vertical force the depth error integrates to, ``f_i' = -k_i m_33
  omega_z^2 e_z``, bounded by ``f_i_max`` (default the whole net buoyancy, 7 N: a saturated trim stays at
  the bound); it enters as the depth offset ``f_i / (m_33 omega_z^2)``, so that the surge along the pitched
  nose carries it as well as the tilt (its body-z share is added to ``f_z`` outside the clip);
* sway trim (hovers): spinning, ``e_b' = v - Omega k x e_b`` makes the mean body-y error ``-(mean u - u*) / (Omega
  k_z)``, which no loop steers (the surge sinusoid's saturated half leaves a mean backward ``u``); ``u_ref``
  gains ``sat(k_y Omega k_z int(y_b), du_y_max)``, which moves the mean surge back to ``u*`` and ``y_b`` to 0;
* tilt loop, ``k' = k x omega`` with ``p`` left to the righting moment: the tilt ``alpha = atan2(k_x, k_z)``
  has ``alpha' = -q``, so ``q_ref = Omega k_y + k_R (alpha - alpha_d)`` turns ``k`` towards the target from
  either side (``alpha_d`` on the target's nose side); ``r_ref = Omega k_z - k_R (k_y,d - k_y) / k_x``
  (``|k_x| >= 0.2`` in the division).  A roll-stable vehicle (``z_G > 0``) keeps its own heel, ``k_y,d =
  k_y``; one without righting moment (the paper's, ``z_G = 0``) holds any heel, so ``k_y,d = (f_y - Y_hyd -
  d_Y) / (W - B)`` balances the sway row too, and its best steady state is the static hover (no spin).

``mode='hover'`` flies the hover with a fixed spin ``yaw_rate`` and the tilt bound ``pitch_max`` /
``moment_margin`` (the law before issue 19; also what ``auto`` does without an observer, which gives it
no estimate to choose with); ``mode='loiter'`` loiters.

The switch from tracking is smooth: over ``blend_time`` the core blends the tracking law's
reference into the hold's, ``V_ref = V_track + beta (V_hold - V_track)``, ``beta`` the quintic
smoothstep (zero slope at both ends, largest slope 15/8), so ``tau`` has no step at ``T_f``.

All of it is arithmetic on the measured state and on the explicit state (:class:`HoldState`: a
reconfiguration can carry it over); the decisions call ``auv_sim.steady_state`` (deterministic), the
loiter the LOS law with its one Newton step per control step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from auv_msgs_py.inputs import excerpt

from .guidance import UnderactuatedLOS, model_N

__all__ = ['StationKeeping', 'HoldState', 'SteadyTarget', 'HOLD_MODES', 'smoothstep', 'SMOOTHSTEP_MAX_SLOPE',
           'choose_target']

HOLD_MODES = ('auto', 'hover', 'loiter')
SMOOTHSTEP_MAX_SLOPE = 15.0 / 8.0      # max of d/dx (6x^5 - 15x^4 + 10x^3) on [0, 1], at x = 1/2
WARMUP_TIME = 1.0        # s of observer start-up left out of the decision's estimate
_ZERO3 = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))   # an "attitude" whose k is 0: no hydrostatics
_ROUND = 0.01        # N, N m: the estimate a decision is made for is rounded to this (the same choice, cached)
SIN_FLOOR = math.sin(math.radians(25.0))   # least slope d(cos alpha)/d(alpha) of the tilt law's heave balance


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


@dataclass(frozen=True)
class SteadyTarget:
    """The steady state the law flies (all floats, so that targets blend by interpolation).

    ``u`` surge [m/s]; ``w`` body heave speed [m/s]; ``yaw_rate`` ``Omega`` [rad/s]; ``rho`` (3,) the
    vehicle's place relative to the circle's centre in body axes [m]; ``kz_min`` the least ``k_z`` (the
    tilt bound, ``cos(theta_b)``); ``nose`` +1 / -1 the sign of ``k_x`` of the tilt; ``error_m`` the
    radius it promises [m] (diagnostics).
    """

    u: float = 0.0
    w: float = 0.0
    yaw_rate: float = 0.0
    rho: tuple = (0.0, 0.0, 0.0)
    kz_min: float = 1.0
    nose: float = 1.0
    error_m: float = 0.0

    def blend(self, other: SteadyTarget, b: float) -> SteadyTarget:
        """``self + b (other - self)`` field by field (``nose`` switches at ``b = 1/2``)."""
        def mix(a, c):
            return a + b * (c - a)
        return SteadyTarget(mix(self.u, other.u), mix(self.w, other.w), mix(self.yaw_rate, other.yaw_rate),
                            tuple(mix(a, c) for a, c in zip(self.rho, other.rho)), mix(self.kz_min, other.kz_min),
                            self.nose if b < 0.5 else other.nose, mix(self.error_m, other.error_m))


@dataclass
class HoldState:
    """The station keeper's whole memory (explicit, so that a vectorised loop can carry it and a
    reconfiguration keep it).

    ``t0`` entry time of the current hold (None: not holding); ``mode`` ``'steady'`` (a steady state of
    ``auv_sim.steady_state``, or the fixed hover of ``mode='hover'``) / ``'loiter'``; ``kind`` what the
    steady state is (``'hover'``, ``'circle'``; ``'loiter'``); ``target`` the :class:`SteadyTarget` flown,
    ``prev_target`` the one blended out of since ``t_switch`` (None: none); ``prev_mode`` the mode blended
    out of (None: none); ``dz_f``, ``dy_f`` ``d_Z``, ``d_Y`` low-passed over ``filter_time`` [N]; ``d_slow``
    (6,) ``d_hat`` averaged since the start of the run (None before the first sample), ``n_obs`` the
    samples seen; ``f_i`` the depth trim [N]; ``decided`` whether the decision had a mature estimate;
    ``d_dec`` the (rounded) estimate of the last decision, ``t_dec`` its time; ``d_hold`` (6,) the mean of
    ``d_hat`` since the hold settled (``blend_time`` after entry), over ``n_hold`` samples; ``i_y`` the integral of
    the body-y error of the steady-state law since the hold settled [m s] (the sway trim).
    """

    t0: float | None = None
    mode: str = 'steady'
    kind: str = 'hover'
    target: SteadyTarget = field(default_factory=SteadyTarget)
    prev_target: SteadyTarget | None = None
    prev_mode: str | None = None
    t_switch: float = 0.0
    dz_f: float = 0.0
    dy_f: float = 0.0
    d_slow: tuple | None = None
    n_obs: int = 0
    f_i: float = 0.0
    decided: bool = False
    d_dec: tuple | None = None
    t_dec: float = 0.0
    d_hold: tuple | None = None
    n_hold: int = 0
    i_y: float = 0.0


_CHOICES: dict = {}


def choose_target(model, limits, d, margins, hover_slack: float, tilt_margin: float, u_max: float,
                  spin: float | None = None, hover_margin: float | None = None):
    """``(kind, SteadyTarget)`` of ``auv_sim.steady_state.best_hold`` for the estimate ``d`` (6,), nose down,
    within ``limits`` less ``margins`` ``(X, M, N)`` (turning the way ``spin`` says, if given);
    ``('loiter', None)`` where no steady state exists, or only one whose surge exceeds ``u_max`` [m/s] (its heave
    balance rests on the hull's lift and drag at speed, which the tilt law does not steer: the LOS loiter
    flies those).  Where that is a hover and another hover leaves ``hover_margin`` [N m] of ``M_max`` (instead of
    ``margins[1]``) within ``hover_slack`` of its radius, that one: on ``paper`` (seeds 0-19) the runs that flew the
    least-radius hover (+0.31 rad/s, M 4.73 of 4.83 N m at rest, N saturated 40 % of the hold) swung 0.17 m rms
    along the nose, those that flew the other way (-0.29 rad/s, 4.04 N m, N saturated 20 %) 0.10 m (README,
    hold section).
    Memoised on the model's parameters and the numbers (the decision is a pure function of them)."""
    from auv_sim.steady_state import as_input_limits, best_hold, hold_options, tilt_bound
    p = model.params
    lim = as_input_limits(limits, (0.0, 0.0, 0.0))
    key = (p, lim, tuple(d), tuple(margins), hover_slack, tilt_margin, u_max, spin, hover_margin)   # p: hashable
    hit = _CHOICES.get(key)
    if hit is not None:
        return hit
    sol = best_hold(model, limits, d, margins=margins, hover_slack=hover_slack, nose='down', spin=spin)
    if hover_margin is not None and hover_margin > margins[1] and sol.feasible and sol.mode == 'hover':
        roomy = hold_options(model, limits, d, margins=(margins[0], hover_margin, margins[2]), nose='down',
                             spin=spin)['hover']
        if roomy.feasible and roomy.mode == 'hover' and roomy.error_m <= sol.error_m + hover_slack:
            sol = roomy
    if not sol.feasible or abs(sol.nu[0]) > u_max:
        out = ('loiter', None)
    else:
        # the depth loop may tilt on until the pitch moment leaves tilt_margin of M_max (at the target's heel)
        theta_b = tilt_bound(model, sol, d, max(lim[1] - tilt_margin, 0.0))
        nose = 1.0 if sol.down[0] >= 0.0 else -1.0
        out = (sol.mode, SteadyTarget(sol.nu[0], sol.nu[2], sol.yaw_rate, tuple(sol.offset_b),
                                      min(sol.down[2], math.cos(theta_b) * math.cos(sol.roll)), nose, sol.error_m))
    if len(_CHOICES) > 4096:
        _CHOICES.clear()
    _CHOICES[key] = out
    return out


class StationKeeping:
    """The best steady state for the estimated disturbance (module docstring); a fixed hover; a loiter.

    Parameters (SI units, radians)
    ----------
    model : ``auv_sim.remus100.Remus100``
        The controller's model (``W``, ``B``, ``z_G``, the hydrodynamic forces, its steady states).
    limits : ``auv_sim.actuators.ActuatorLimits`` or None
        The inputs' bounds (steady states within them less the margins; ``M_max`` bounds the tilt).
    dt : float
        Control step [s].
    mode : ``'auto'`` | ``'hover'`` | ``'loiter'``
    yaw_rate : float
        Spin of ``mode='hover'`` [rad/s] (sign: clockwise seen from above, NED).
    k_x, du_max : float
        Along-body position gain [1/s] and its surge saturation [m/s].
    omega_z, zeta_z : float
        Natural frequency [rad/s] and damping of the body-z position loop (through the tilt).
    f_z_max : float
        Bound of the heave force that loop asks for [N].
    k_i, f_i_max : float
        Depth-trim gain [1/s] and the bound of the trim force [N].
    k_R : float
        Tilt gain [1/s] of the loop on the down vector.
    pitch_max, moment_margin : float
        Tilt bound of the fixed hover (``mode='hover'``; ``auto`` without an observer): ``|theta| <= pitch_max``
        and ``W z_G |sin(theta)| <= M_max - moment_margin`` [N m].
    thrust_margin, pitch_margin, yaw_margin : float
        Shares of ``X_max`` [N], ``M_max`` and ``N_max`` [N m] a chosen steady state leaves free.
    tilt_margin : float
        The depth loop may tilt beyond the chosen steady state until the pitch moment leaves this of ``M_max``
        [N m].
    hover_pitch_margin : float
        A hover that leaves this of ``M_max`` [N m] is preferred to the least-radius one while its radius is within
        ``hover_slack`` of it (:func:`choose_target`).
    k_y, du_y_max : float
        Gain [1/s] of the sway trim: the surge offset ``k_y Omega k_z int(y_b)`` that drives the mean body-y
        error of a spinning hover to zero (module docstring), and the bound of that offset [m/s].
    hover_slack : float
        The hover is chosen while its radius is within this of the best circle's [m].
    switch_margin : float
        A new decision turns the other way only when that promises a radius smaller by this [m].
    u_steady_max : float
        The fastest surge of a steady state the law flies [m/s]; beyond it (a circle held by lift) it loiters.
    blend_time : float
        Duration of the blends (from the tracking reference, between targets, between modes) [s].
    filter_time : float
        Low-pass time constant of ``d_hat`` for the tilt [s].
    decision_time, decision_period, decision_tolerance : float
        Low-pass time constant of the first decision's estimate [s] (later ones: the mean since the hold
        settled, once it spans this long), how often a decision is reconsidered [s], and the change of the
        estimate (any component, N or N m) that makes it decide again.
    loiter_radius, loiter_speed : float
        The loiter [m, m/s] (``mode='loiter'``, and where no steady state exists).
    los_params : dict, optional
        Parameters of the LOS law that flies the loiter (the core passes its own).
    """

    def __init__(self, model, limits=None, dt: float = 0.05, mode: str = 'auto', yaw_rate: float = 0.25,
                 k_x: float = 0.4, du_max: float = 0.3, omega_z: float = 0.3, zeta_z: float = 0.9,
                 f_z_max: float = 3.0, k_i: float = 0.05, f_i_max: float = 7.0, k_R: float = 1.0,
                 pitch_max: float = math.radians(60.0), moment_margin: float = 0.5, pitch_margin: float = 0.1,
                 thrust_margin: float = 0.5, yaw_margin: float = 0.2, tilt_margin: float = 0.05,
                 hover_pitch_margin: float = 0.7, k_y: float = 0.1, du_y_max: float = 0.03,
                 hover_slack: float = 0.02, switch_margin: float = 0.05, u_steady_max: float = 0.1,
                 blend_time: float = 8.0, filter_time: float = 2.0, decision_time: float = 20.0,
                 decision_period: float = 10.0, decision_tolerance: float = 0.5, loiter_radius: float = 0.2,
                 loiter_speed: float = 0.07, los_params: dict | None = None):
        if mode not in HOLD_MODES:
            raise ValueError(f"hold parameter mode must be one of {', '.join(HOLD_MODES)}, got {excerpt(mode)}")
        self.mode = mode
        self.model = model
        self.limits = limits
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
        self.f_i_max = _number('f_i_max', f_i_max)
        self.k_R = _number('k_R', k_R, strict=True)
        self.pitch_max = _number('pitch_max', pitch_max, strict=True, high=math.pi / 2)
        self.moment_margin = _number('moment_margin', moment_margin)
        self.pitch_margin = _number('pitch_margin', pitch_margin)
        self.thrust_margin = _number('thrust_margin', thrust_margin)
        self.yaw_margin = _number('yaw_margin', yaw_margin)
        self.tilt_margin = _number('tilt_margin', tilt_margin)
        self.hover_pitch_margin = _number('hover_pitch_margin', hover_pitch_margin)
        self.k_y = _number('k_y', k_y)
        self.du_y_max = _number('du_y_max', du_y_max)
        self.hover_slack = _number('hover_slack', hover_slack)
        self.switch_margin = _number('switch_margin', switch_margin)
        self.u_steady_max = _number('u_steady_max', u_steady_max)
        self.blend_time = _number('blend_time', blend_time)
        self.filter_time = _number('filter_time', filter_time)
        self.decision_time = _number('decision_time', decision_time)
        self.decision_period = _number('decision_period', decision_period, strict=True)
        self.decision_tolerance = _number('decision_tolerance', decision_tolerance)
        self.loiter_radius = _number('loiter_radius', loiter_radius, strict=True)
        self.loiter_speed = _number('loiter_speed', loiter_speed, strict=True)
        self.alpha = 1.0 - math.exp(-self.dt / self.filter_time) if self.filter_time > 0.0 else 1.0
        self.alpha_slow = 1.0 - math.exp(-self.dt / self.decision_time) if self.decision_time > 0.0 else 1.0
        # The fixed hover's tilt bound: the hydrostatic pitch moment must leave moment_margin of M_max.
        M_max = float(limits.tau_max[4]) if limits is not None else math.inf
        wz = abs(p.W * p.z_G - p.B * p.z_B)
        s_max = 1.0 if wz == 0.0 else min(1.0, max(0.0, M_max - self.moment_margin) / wz)
        self.theta_max = min(self.pitch_max, math.asin(s_max))
        self.c_min = math.cos(self.theta_max)
        # Roll stiffness W z_G - B z_B: without it the heel is free (and a spin would need a roll moment).
        self.roll_neutral = abs(p.W * p.z_G - p.B * p.z_B) < 1e-9
        self.spin = 0.0 if self.roll_neutral else self.yaw_rate
        self.ky_max = 0.5
        nose = 1.0 if self.delta <= 0.0 else -1.0           # k_x > 0 (nose down) when buoyant
        self.fixed_target = SteadyTarget(0.0, 0.0, self.spin, (0.0, 0.0, 0.0), self.c_min, nose, math.nan)
        self.margins = (self.thrust_margin, self.pitch_margin, self.yaw_margin)
        self.can_choose = (mode == 'auto' and limits is not None and self.delta != 0.0 and _steady_ok(model))
        lp = dict(los_params or {})
        lp.update(hold_mode='loiter', loiter_radius=self.loiter_radius, loiter_speed=self.loiter_speed, dt=self.dt)
        self.loiter = UnderactuatedLOS(**lp)
        self.state = HoldState()
        self.last: dict = {}

    def reset(self) -> None:
        """Forget everything (a new run)."""
        self.state = HoldState()
        self.loiter.reset()
        self.last = {}

    def leave(self) -> None:
        """The reference moves again (a new plan): end the hold, keep the slow estimate."""
        self.state = HoldState(d_slow=self.state.d_slow, n_obs=self.state.n_obs)
        self.loiter.reset()

    @property
    def active(self) -> bool:
        return self.state.t0 is not None

    @property
    def hold_kind(self) -> str | None:
        """What the hold does: ``'hover'``, ``'circle'`` or ``'loiter'`` (None: not holding)."""
        return self.state.kind if self.active else None

    def observe(self, d_hat) -> None:
        """Every control step (tracking or holding): the slow estimate of ``d`` for the decisions."""
        if d_hat is None:
            return
        s = self.state
        s.n_obs += 1
        k = s.n_obs - int(round(WARMUP_TIME / self.dt))      # samples after the observer's start-up
        if k <= 0:
            return
        d = [float(x) for x in d_hat]
        # Running mean at first (unbiased while short), then a low-pass over decision_time.
        a = max(1.0 / k, self.alpha_slow)
        s.d_slow = tuple(d) if s.d_slow is None else tuple(x + a * (y - x) for x, y in zip(s.d_slow, d))

    def blend(self, t: float) -> float:
        """Weight of the hold reference at ``t`` (0 at entry, 1 after ``blend_time``)."""
        t0 = self.state.t0
        if t0 is None:
            return 0.0
        if self.blend_time <= 0.0:
            return 1.0
        return smoothstep((t - t0) / self.blend_time)

    def _mature(self) -> bool:
        return self.state.n_obs * self.dt >= WARMUP_TIME + self.decision_time

    def _choice(self, d_hat, d=None):
        """``(mode, kind, target)`` for the estimate ``d`` (default: the slow one; ``self.state.d_dec`` set to it).
        A re-decision keeps the current turning direction unless the other promises ``switch_margin`` less."""
        s = self.state
        if self.mode == 'loiter':
            return 'loiter', 'loiter', None
        if not self.can_choose or d_hat is None or (d is None and not self._mature()):
            return 'steady', 'hover', self.fixed_target       # provisional until the estimate matures
        if d is None:
            d = s.d_slow if s.d_slow is not None else tuple(float(x) for x in d_hat)
        s.d_dec = tuple(round(x / _ROUND) * _ROUND for x in d)
        args = (self.model, self.limits, s.d_dec, self.margins, self.hover_slack, self.tilt_margin, self.u_steady_max)
        room = self.hover_pitch_margin
        kind, target = choose_target(*args, hover_margin=room)
        if s.t0 is not None and s.mode == 'steady' and target is not None and s.target.yaw_rate != 0.0 \
                and target.yaw_rate * s.target.yaw_rate < 0.0:
            kind_k, keep = choose_target(*args, spin=1.0 if s.target.yaw_rate > 0.0 else -1.0, hover_margin=room)
            if keep is not None and keep.error_m < target.error_m + self.switch_margin:
                kind, target = kind_k, keep
        return ('loiter', 'loiter', None) if target is None else ('steady', kind, target)

    def _switch(self, t: float, mode: str, kind: str, target) -> None:
        s = self.state
        if mode == 'steady' and s.mode == 'steady':
            if target != s.target:
                s.prev_target = self._current_target(t)
                s.target = target
                s.t_switch = float(t)
        elif mode != s.mode:
            s.prev_mode, s.mode, s.t_switch = s.mode, mode, float(t)
            s.prev_target = None
            if target is not None:
                s.target = target
        s.kind = kind

    def _weight(self, t: float) -> float:
        return smoothstep((t - self.state.t_switch) / self.blend_time) if self.blend_time > 0.0 else 1.0

    def _current_target(self, t: float) -> SteadyTarget:
        s = self.state
        if s.prev_target is None:
            return s.target
        b = self._weight(t)
        if b >= 1.0:
            s.prev_target = None
            return s.target
        return s.prev_target.blend(s.target, b)

    def reference(self, t: float, g, nu, goal, d_hat, model=None):
        """``(V_ref (6,), V_ref_dot (6,))`` holding the goal position ``goal[:3, 3]`` at time ``t``."""
        s = self.state
        G = np.asarray(g, dtype=float).tolist()
        dZ = 0.0 if d_hat is None else float(d_hat[2])
        if s.t0 is None:
            s.t0 = float(t)
            s.dz_f = dZ
            s.dy_f = 0.0 if d_hat is None else float(d_hat[1])
            s.f_i = 0.0
            s.i_y = 0.0
            s.d_hold, s.n_hold = None, 0
            self.enter(t, d_hat)
        else:
            s.dz_f += self.alpha * (dZ - s.dz_f)
            if d_hat is not None:
                s.dy_f += self.alpha * (float(d_hat[1]) - s.dy_f)
                if t - s.t0 >= self.blend_time:
                    # the mean since the hold settled: the sinusoids average out as 1 / (omega T)
                    s.n_hold += 1
                    a = 1.0 / s.n_hold
                    d = [float(x) for x in d_hat]
                    s.d_hold = tuple(d) if s.d_hold is None else tuple(x + a * (y - x) for x, y in zip(s.d_hold, d))
            self.reconsider(t, d_hat)
        V = self._mode_reference(s.mode, t, G, g, nu, goal, d_hat, model)
        if s.prev_mode is not None:
            b = self._weight(t)
            if b >= 1.0:
                s.prev_mode = None
            else:
                V_old = self._mode_reference(s.prev_mode, t, G, g, nu, goal, d_hat, model)
                V = V_old + b * (V - V_old)
        return V, np.zeros(6)

    def enter(self, t: float, d_hat) -> None:
        """The first decision of a hold (``HoldState`` only: the vectorised loop calls it per run too)."""
        s = self.state
        s.prev_mode, s.prev_target = None, None
        mode, kind, target = self._choice(d_hat)
        s.mode, s.kind = mode, kind
        if target is not None:
            s.target = target
        s.decided = not self.can_choose or d_hat is None or self._mature()
        s.t_dec = float(t)

    def reconsider(self, t: float, d_hat) -> None:
        """A hold that began before the estimate was ready decides once it is; then every ``decision_period``
        when the estimate moved by more than ``decision_tolerance`` (``HoldState`` only)."""
        s = self.state
        if not (self.can_choose and d_hat is not None and s.d_slow is not None):
            return
        if not s.decided and not self._mature():
            return               # a provisional hold is not re-decided on an estimate that is not ready yet
        late = not s.decided
        if late or t - s.t_dec >= self.decision_period - 1e-9:
            s.t_dec = float(t)
            d = s.d_hold if s.d_hold is not None and s.n_hold * self.dt >= self.decision_time else s.d_slow
            if late or s.d_dec is None or max(abs(a - b) for a, b in zip(d, s.d_dec)) > self.decision_tolerance:
                s.decided = True
                self._switch(t, *self._choice(d_hat, d))

    def _mode_reference(self, mode, t, G, g, nu, goal, d_hat, model) -> np.ndarray:
        if mode == 'loiter':
            V_ref, _ = self.loiter.reference(g, nu, goal, np.zeros(6), np.zeros(6), d_hat,
                                              self.model if model is None else model)
            return V_ref
        return self._steady(G, nu, goal, self._current_target(t), t - self.state.t0 >= self.blend_time)

    def _steady(self, G, nu, goal, T: SteadyTarget, settled: bool = True) -> np.ndarray:
        s = self.state
        (a00, a01, a02, rx), (a10, a11, a12, ry), (a20, a21, a22, rz) = G[0], G[1], G[2]
        ex, ey, ez = rx - float(goal[0][3]), ry - float(goal[1][3]), rz - float(goal[2][3])
        kx, ky, kz = a20, a21, a22
        oz = self.omega_z
        stiff = self.m33 * oz * oz                 # N/m: the position loop's stiffness
        if self.k_i > 0.0:
            # The depth trim f_i [N, world down], f_i' = -k_i stiff e_z, bounded by f_i_max: it enters as the
            # depth offset f_i / stiff, so both the surge (along the pitched nose) and the tilt carry it.
            s.f_i = _clip(s.f_i - self.k_i * stiff * ez * self.dt, self.f_i_max)
            ez -= s.f_i / stiff
        # Body-frame error relative to the vehicle's place on the circle (rho: fixed in the body frame).
        x_b = a00 * ex + a10 * ey + a20 * ez - T.rho[0]
        y_b = a01 * ex + a11 * ey + a21 * ez - T.rho[1]
        z_b = a02 * ex + a12 * ey + a22 * ez - T.rho[2]
        nu_l = nu.tolist() if type(nu) is np.ndarray else [float(x) for x in nu]
        u_ref = T.u - _clip(self.k_x * x_b, self.du_max)
        om_kz = T.yaw_rate * kz
        if self.k_y > 0.0 and om_kz != 0.0 and T.u == 0.0 and settled:
            # Sway trim: spinning, e_b' = v - Omega k x e_b gives x_b' = u - u* + Omega k_z y_b about the target, so
            # the mean body-y error is -(mean u - u*) / (Omega k_z), which nothing else steers: the saturated half
            # of the surge sinusoid leaves a mean backward u (0.1 m of y_b at the paper's roomy hover).  Its
            # integral moves the mean surge back to u*.  Hovers only (on a heeled circle it settles 5 % inside the
            # promised radius under a constant disturbance), from blend_time after entry on (integrated from entry,
            # the arrival's transient winds it up: at k_y 0.05 3.1 % off a constant-disturbance hover's radius 80 s
            # on, against 1.3 % so at k_y 0.1, which settles to it).
            s.i_y += y_b * self.dt
            u_ref += _clip(self.k_y * om_kz * s.i_y, self.du_y_max)
        N_hyd = model_N(self.model, nu_l, _ZERO3)          # hydrodynamic forces at nu, no hydrostatics
        # Heave through the tilt of the buoyancy: (W - B) k_z + Z_hyd + d_Z = f_z; the trim's share unclipped.
        f_trim = kz * s.f_i
        f_z = _clip(-stiff * (z_b + f_trim / stiff) - 2.0 * self.zeta_z * oz * self.m33 * (nu_l[2] - T.w),
                    self.f_z_max) + f_trim
        f_i = s.f_i
        if self.delta != 0.0:
            # The tilt alpha that balances the heave row, (W - B) cos(alpha) + Z_hyd + d_Z = f_z, about the
            # balance without position feedback, kz_eq: alpha = alpha_eq + (kz_eq - kz_d) / sin(alpha_eq).
            # Near level sin(alpha_eq) -> 0 would turn the heave noise into tilt swings of tens of degrees,
            # so the slope is taken no smaller than sin(_ALPHA_FLOOR).
            kz_raw = (f_z - N_hyd[2] - s.dz_f) / self.delta
            kz_eq = (-N_hyd[2] - s.dz_f) / self.delta
            kz_eq = 1.0 if kz_eq > 1.0 else (T.kz_min if kz_eq < T.kz_min else kz_eq)
            a_eq = math.acos(kz_eq)
            a_d = a_eq + (kz_eq - kz_raw) / max(math.sin(a_eq), SIN_FLOOR)
            a_max = math.acos(T.kz_min)
            a_d = 0.0 if a_d < 0.0 else (a_max if a_d > a_max else a_d)
            kz_d = math.cos(a_d)
        else:
            kz_d = kz
        if self.roll_neutral:
            # No righting moment: the heel is free, so the buoyancy balances the sway row as well.
            f_y = _clip(-self.m22 * (oz * oz * y_b + 2.0 * self.zeta_z * oz * nu_l[1]), self.f_z_max)
            ky_d = _clip((f_y - N_hyd[1] - s.dy_f) / self.delta, self.ky_max) if self.delta != 0.0 else ky
        else:
            ky_d = ky                                       # the righting moment sets the heel
        kx_d = T.nose * math.sqrt(max(0.0, 1.0 - kz_d * kz_d - ky_d * ky_d))
        # Tilt loop on the down vector, k' = k x omega (p left to the righting moment): the tilt angle
        # alpha = atan2(k_x, k_z) has alpha' = -q, so q = k_R (alpha - alpha_d) turns k towards k_d from
        # either side; the heel k_y' = -k_x r (k_x bounded away from 0 in the division).
        q_ref = T.yaw_rate * ky + self.k_R * (math.atan2(kx, kz) - math.atan2(kx_d, kz_d))
        kxe = kx if abs(kx) > 0.2 else (0.2 if kx >= 0.0 else -0.2)
        r_ref = T.yaw_rate * kz - self.k_R * (ky_d - ky) / kxe
        self.last = {'mode': 'steady', 'kz_d': kz_d, 'ky_d': ky_d, 'f_z': f_z, 'f_i': f_i, 'x_b': x_b, 'y_b': y_b,
                     'z_b': z_b, 'dz_f': s.dz_f, 'i_y': s.i_y, 'target': T}
        return np.array([u_ref, 0.0, 0.0, 0.0, q_ref, r_ref])


def _steady_ok(model) -> bool:
    from auv_sim.steady_state import unsupported_model
    return unsupported_model(model) is None
