"""The controller core: observer (16)-(17) + guidance + outer loop (22), one call per control step.

This is the whole per-step work of the controller, free of ROS: the batch runner
(``batch.py``) and the ROS controller node call :meth:`ControllerCore.step` with the same
arguments, so a lockstep ROS run reproduces a batch run exactly (``ARCHITECTURE.md``).

Order of work inside a step at time ``t`` with the measured pose ``g`` and twist ``nu``:

1. ``N(nu, eta)`` from the controller's own model (one evaluation, shared by 2 and 4);
2. observer update with the force *applied* over the step that just ended (after saturation,
   unactuated axes 0): ``d_hat`` at ``t``;
3. reference ``(g*, V*, V*')`` from the trajectory at ``t`` (after ``T_f``: the goal, at rest)
   and the guidance law's corrected ``(V_ref, V_ref')``;
4. outer loop (22) and saturation: the command ``tau`` held until the next step.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, fields, replace
from math import isfinite as _isfinite

import numpy as np

from auv_msgs_py.inputs import excerpt

from .guidance import GUIDANCE_NAMES, carry_state, make_guidance, model_N
from .observer import DisturbanceObserver, as_gain_matrix
from .station_keeping import smoothstep
from .tracking import OuterLoop

__all__ = ['ControllerConfig', 'ControllerCore', 'ControlStep', 'ConfigError']


class ConfigError(ValueError):
    """A controller or scenario setting is invalid; the message names the field and the value."""


@dataclass(frozen=True)
class ControllerConfig:
    """Controller settings (defaults: ``config/controller_node.yaml``; as node parameters: ``settings.py``).

    ``dt`` control step [s]; ``k3`` outer-loop gain (> 1/2, scalar or 6 values); ``K0`` observer
    gain [1/s] (scalar or 6 values); ``observer`` on/off (off: ``d_hat = 0``, the ablation);
    ``observer_hold`` ``'foh'``/``'zoh'``; ``guidance`` ``'auto'`` (``'los'`` underactuated,
    ``'pose-full'`` fully actuated), ``'los'``, ``'pose-full'`` or ``'paper'``;
    ``guidance_params``: keyword arguments of the guidance law, by law name; ``feedforward``
    ``'instant'`` (``M V*'(t)`` in (22), the paper) or ``'step-average'`` (``M (V*(t + h) - V*(t)) / h``:
    the acceleration the held command must produce over the coming step, which removes the
    O(h) lag of a zero-order-held ``M V*'(t)``); ``hold``: what the vehicle does while the
    reference holds the goal (after ``T_f``): ``'auto'`` (``'station'`` underactuated, ``'guidance'``
    fully actuated), ``'station'`` (``station_keeping.StationKeeping``, blended in smoothly) or
    ``'guidance'`` (the guidance law's own hold: the LOS law's ``hold_mode``); ``station_params``:
    keyword arguments of ``StationKeeping``; ``transfer_time`` [s]: after a live change of settings
    (:meth:`ControllerCore.continue_from`) the wrench demand goes over from the old settings' to the new
    ones' within this time (``0``: at once, the change's whole effect in one step).
    """

    dt: float = 0.05
    k3: object = (60.0, 80.0, 80.0, 4.0, 40.0, 40.0)
    K0: object = 5.0
    observer: bool = True
    observer_hold: str = 'foh'
    guidance: str = 'auto'
    guidance_params: dict = field(default_factory=dict)
    feedforward: str = 'step-average'
    hold: str = 'auto'
    station_params: dict = field(default_factory=dict)
    transfer_time: float = 3.0

    @classmethod
    def from_dict(cls, d: dict | None, origin: str = 'controller') -> ControllerConfig:
        d = dict(d or {})
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f'{origin}: unknown controller setting {excerpt(unknown[0])}')
        cfg = cls(**d)
        cfg.validate(origin)
        return cfg

    def merged(self, overrides: dict | None, origin: str = 'controller') -> ControllerConfig:
        """A copy with some settings replaced (``guidance_params`` merged per law)."""
        if not overrides:
            return self
        overrides = dict(overrides)
        names = {f.name for f in fields(self)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise ConfigError(f'{origin}: unknown controller setting {excerpt(unknown[0])}')
        gp = {k: dict(v) for k, v in self.guidance_params.items()}
        for law, params in (overrides.pop('guidance_params', None) or {}).items():
            if not isinstance(params, dict):
                raise ConfigError(f'{origin}: guidance_params.{law} must be a mapping, got {excerpt(params)}')
            gp.setdefault(law, {}).update(params)
        hp = dict(self.station_params)
        extra = overrides.pop('station_params', None) or {}
        if not isinstance(extra, dict):
            raise ConfigError(f'{origin}: station_params must be a mapping, got {excerpt(extra)}')
        hp.update(extra)
        cfg = replace(self, guidance_params=gp, station_params=hp, **overrides)
        cfg.validate(origin)
        return cfg

    def validate(self, origin: str = 'controller') -> None:
        if isinstance(self.dt, bool) or not isinstance(self.dt, (int, float)) or not (np.isfinite(self.dt)
                                                                                      and self.dt > 0):
            raise ConfigError(f'{origin}: dt must be a positive number of seconds, got {excerpt(self.dt)}')
        try:
            as_gain_matrix(self.k3, 'k3', lower=0.5)
            as_gain_matrix(self.K0, 'K0')
        except ValueError as exc:
            raise ConfigError(f'{origin}: {exc}') from None
        if not isinstance(self.observer, bool):
            raise ConfigError(f'{origin}: observer must be true or false, got {excerpt(self.observer)}')
        if self.observer_hold not in ('foh', 'zoh'):
            raise ConfigError(f"{origin}: observer_hold must be 'foh' or 'zoh', got {excerpt(self.observer_hold)}")
        if self.guidance not in ('auto',) + GUIDANCE_NAMES:
            raise ConfigError(f'{origin}: guidance must be one of auto, {", ".join(GUIDANCE_NAMES)}, '
                              f'got {excerpt(self.guidance)}')
        if self.feedforward not in ('instant', 'step-average'):
            raise ConfigError(f"{origin}: feedforward must be 'instant' or 'step-average', "
                              f'got {excerpt(self.feedforward)}')
        if self.hold not in ('auto', 'station', 'guidance'):
            raise ConfigError(f"{origin}: hold must be 'auto', 'station' or 'guidance', got {excerpt(self.hold)}")
        if isinstance(self.transfer_time, bool) or not isinstance(self.transfer_time, (int, float)) or not (
                np.isfinite(self.transfer_time) and self.transfer_time >= 0):
            raise ConfigError(f'{origin}: transfer_time must be a number of seconds >= 0, '
                              f'got {excerpt(self.transfer_time)}')
        if not isinstance(self.station_params, dict):
            raise ConfigError(f'{origin}: station_params must be a mapping, got {excerpt(self.station_params)}')
        if not isinstance(self.guidance_params, dict):
            raise ConfigError(f'{origin}: guidance_params must be a mapping, got {excerpt(self.guidance_params)}')

    def hold_law(self, actuation: str) -> str:
        if self.hold != 'auto':
            return self.hold
        return 'guidance' if actuation == 'full' else 'station'

    def guidance_law(self, actuation: str) -> str:
        if self.guidance != 'auto':
            return self.guidance
        return 'pose-full' if actuation == 'full' else 'los'


@dataclass(slots=True)
class ControlStep:
    """Output of one :meth:`ControllerCore.step`.

    ``tau`` (6,) the command after saturation (send this); ``tau_demand`` (6,) before it;
    ``saturated`` (6,) bool; ``d_hat`` (6,) the disturbance estimate (zeros without observer);
    ``g_star`` (4, 4), ``V_star``, ``V_star_dot`` (6,) the plan at ``t``; ``V_ref`` (6,) the
    guidance's corrected velocity reference.
    """

    t: float
    tau: np.ndarray
    tau_demand: np.ndarray
    saturated: np.ndarray
    d_hat: np.ndarray
    g_star: np.ndarray
    V_star: np.ndarray
    V_star_dot: np.ndarray
    V_ref: np.ndarray


class ControllerCore:
    """Observer + guidance + outer loop around a trajectory.

    Parameters
    ----------
    trajectory : object with ``sample(t) -> (g* (4, 4), V* (6,), V*' (6,))``
        ``auv_planner.time_law.Trajectory`` (holds the goal at rest after ``T_f``).
    model : ``auv_sim.remus100.Remus100``
        The controller's own vehicle model (may differ from the plant's: model mismatch).
    limits : ``auv_sim.actuators.ActuatorLimits`` or None
        Actuation mode and saturation; ``None``: fully actuated, unlimited.
    config : ControllerConfig
    actuation : ``'underactuated'`` | ``'full'``
        Picks the guidance law when ``config.guidance == 'auto'``.
    """

    def __init__(self, trajectory, model, limits=None, config: ControllerConfig | None = None,
                 actuation: str = 'underactuated'):
        if actuation not in ('underactuated', 'full'):
            raise ConfigError(f"actuation must be 'underactuated' or 'full', got {excerpt(actuation)}")
        self.config = config = config or ControllerConfig()
        config.validate()
        if not callable(getattr(trajectory, 'sample', None)):
            raise ConfigError(f'trajectory must provide sample(t), got {type(trajectory).__name__}')
        self.trajectory = trajectory
        self.model = model
        self.limits = limits
        self.actuation = actuation
        self.observer = (DisturbanceObserver(model.M, model.N, config.K0, config.dt, hold=config.observer_hold)
                         if config.observer else None)
        law = config.guidance_law(actuation)
        params = dict(config.guidance_params.get(law, {}))
        if law == 'los':
            params['dt'] = config.dt
        self.station = None
        if config.hold_law(actuation) == 'station':
            from .station_keeping import StationKeeping
            los = {k: v for k, v in config.guidance_params.get('los', {}).items()
                   if k not in ('hold_mode', 'loiter_radius', 'loiter_speed', 'dt')}
            if law == 'los':
                params['hold_mode'] = 'none'     # the tracking law's own hold is blended out
            try:
                self.station = StationKeeping(model, limits, dt=config.dt, los_params=los, **config.station_params)
            except TypeError as exc:
                raise ConfigError(f'station_params: {exc}') from None
            except ValueError as exc:
                raise ConfigError(str(exc)) from None
        try:
            self.guidance = make_guidance(law, **params)
        except TypeError as exc:
            raise ConfigError(f'guidance_params.{law}: {exc}') from None
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        self.outer = OuterLoop(model, config.k3, limits)
        self.step_average = config.feedforward == 'step-average'
        self.reset()

    def reset(self) -> None:
        """Start over (the observer forgets its history, the guidance its warm starts)."""
        if self.observer is not None:
            self.observer.reset()
        self.guidance.reset()
        if self.station is not None:
            self.station.reset()
        self._tau_prev = np.zeros(6)
        self.t_prev: float | None = None
        self.transfer_from: ControllerCore | None = None   # the replaced core, evaluated at the next step
        self._bias: np.ndarray | None = None                # old minus new demand at the change, fading out
        self._bias_t0 = 0.0

    def continue_from(self, old: ControllerCore) -> list[str]:
        """Take over the running state of ``old``, the core this one replaces after a change of settings (the
        same model, limits, actuation and ``dt``; a live ``ros2 param set``), so the change is bumpless.

        Kept: the observer's estimate (``DisturbanceObserver.continue_from``: ``q`` re-derived for a new
        ``K0``), the command held over the current step, the guidance law's warm starts and filters (same
        law: ``guidance.carry_state``), the station keeper's hold (its ``HoldState``: entry time, filters,
        depth trim, the slow estimate ``d_slow`` and the chosen steady state with its blends; its loiter law's
        state).  Started afresh, because the change makes them invalid: an observer switched on (no estimate
        yet), a guidance law replaced by another, a hold whose law or ``mode`` changed (it blends in again from
        the tracking reference).  Returns the names of what started afresh (empty: nothing).

        The wrench goes over within ``config.transfer_time`` (bumpless transfer): a gain multiplies a live
        error (``k3`` the hold's velocity error, which the underactuated hold keeps large; ``station.k_x``
        its position error), so new settings, even with every state kept, change the demand at once by
        that error times the change (on ``paper``'s hold, at moments where no axis is saturated: up to 63 %
        of ``X_max`` in the demand, 45 % applied, for ``k3`` x 1.5; 85 % for ``station.k_x`` x 1.5).  At the
        next step the old core (a copy, with the state it had) is evaluated once more on the same sample,
        and the difference of the two demands is added to the new one's, fading out with the quintic
        smoothstep over ``transfer_time``: the first command equals the old settings' and each step moves by
        at most ``15/8 h / transfer_time`` of that difference (3 % at 20 Hz and 3 s) on top of the closed
        loop's own motion.  The new law is in the loop from the first step (the fading term is an input
        that vanishes, not a second controller), so (22)'s stability argument is the new gain's; a gain
        ramp instead would cover only ``k3``, not the guidance and hold gains.  A change during a transfer
        goes over from what the old core commands then, its own fading term included.
        """
        restarted = []
        self._tau_prev = np.array(old._tau_prev, dtype=float)
        self.t_prev = old.t_prev
        if self.observer is not None:
            if old.observer is not None:
                self.observer.continue_from(old.observer)
            else:
                restarted.append('observer (switched on)')
        if not carry_state(old.guidance, self.guidance):
            restarted.append(f'guidance ({self.guidance.name})')
        st, was = self.station, old.station
        if st is not None:
            if was is not None:
                st.state = replace(was.state)
                st.last = dict(was.last)
                carry_state(was.loiter, st.loiter)
            if was is None or was.mode != st.mode:
                if st.active:
                    st.leave()              # keeps the slow heave estimate; the hold blends in again
                restarted.append('hold')
        self._bias = None
        self.transfer_from = None
        if old.t_prev is not None and self.config.transfer_time > 0.0:
            shared = {id(x): x for x in (old.trajectory, old.model, old.limits)}     # not state: shared
            self.transfer_from = copy.deepcopy(old, shared)
        return restarted

    def set_trajectory(self, trajectory) -> None:
        """Switch to a new plan (a new goal) without resetting the observer."""
        self.trajectory = trajectory
        if self.transfer_from is not None:
            self.transfer_from.set_trajectory(trajectory)
        self.guidance.reset()
        if self.station is not None:
            self.station.leave()         # a hold under the new plan blends in afresh

    def step(self, t: float, g: np.ndarray, nu: np.ndarray) -> ControlStep:
        """One control step at time ``t`` [s] with pose ``g`` (4, 4) and body twist ``nu`` (6,)."""
        old = self.transfer_from
        if old is not None:
            self.transfer_from = None
            was = old.step(t, g, nu)        # what the replaced settings command on this sample
        g = np.asarray(g, dtype=float)
        nu = np.asarray(nu, dtype=float)
        # math.isfinite on the floats: the same test as np.isfinite(...).all(), without numpy's reductions.
        if g.shape != (4, 4) or nu.shape != (6,) or not (all(map(_isfinite, g.ravel().tolist()))
                                                         and all(map(_isfinite, nu.tolist()))):
            raise ValueError(f'controller step needs a finite pose (4, 4) and twist (6,), got {g.shape}, {nu.shape}')
        R = g[:3, :3]
        N_now = np.array(model_N(self.model, nu, R))
        if self.observer is not None:
            step_dt = None if self.t_prev is None else t - self.t_prev
            d_hat = self.observer.update(nu, R, self._tau_prev, N_value=N_now, dt=step_dt)
        else:
            d_hat = np.zeros(6)
        g_star, V_star, V_star_dot = self.trajectory.sample(t)
        V_ff = V_star_dot
        moving = any(np.asarray(V_star).tolist())
        if self.step_average:
            _, V_next, Vd_next = self.trajectory.sample(t + self.config.dt)
            if moving and not any(np.asarray(V_next).tolist()) and not any(np.asarray(Vd_next).tolist()):
                V_ff = V_star_dot       # the plan ends within the step: its own acceleration, not the jump to rest
            else:
                V_ff = (V_next - V_star) / self.config.dt
        d_obs = d_hat if self.observer is not None else None
        st = self.station
        holding = st is not None and not moving and not any(np.asarray(V_star_dot).tolist())
        if st is not None:
            st.observe(d_obs)
            if not holding and st.active:
                st.leave()
        if holding and st.active and st.blend(t) >= 1.0:
            V_ref, V_ref_dot = st.reference(t, g, nu, g_star, d_obs)     # blended in: the tracking law rests
        else:
            V_ref, V_ref_dot = self.guidance.reference(g, nu, g_star, V_star, V_ff, d_obs, self.model,
                                                       a_plan=V_star_dot)
            if holding:
                V_h, V_h_dot = st.reference(t, g, nu, g_star, d_obs)
                b = st.blend(t)
                V_ref = V_ref + b * (V_h - V_ref)
                V_ref_dot = V_ref_dot + b * (V_h_dot - V_ref_dot)
        N_ff = N_now
        if self.step_average:
            # N at mid-step of the predicted motion: the held command meets the step-average N.
            N_ff = np.array(model_N(self.model, nu + 0.5 * self.config.dt * V_ff, R))
        bias = None
        if self._bias is not None:                   # a settings change going over (continue_from)
            x = (t - self._bias_t0) / self.config.transfer_time
            if x >= 1.0:
                self._bias = None
            else:
                bias = (1.0 - smoothstep(x)) * self._bias
        out = self.outer.command(nu, R, V_ref, V_ref_dot, d_obs, N_ff, bias=bias)
        if old is not None:                          # the change's first step: start from the old demand
            self._bias, self._bias_t0 = was.tau_demand - out.tau_demand, float(t)
            out = self.outer.command(nu, R, V_ref, V_ref_dot, d_obs, N_ff, bias=self._bias)
        self._tau_prev = out.tau
        self.t_prev = float(t)
        return ControlStep(float(t), out.tau, out.tau_demand, out.saturated, d_hat, np.asarray(g_star),
                           np.asarray(V_star), np.asarray(V_star_dot), V_ref)
