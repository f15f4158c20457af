"""The controller's settings as typed node parameters: one table, one way from a config to parameters.

:data:`SETTINGS` lists every setting of :class:`auv_controller.core.ControllerConfig` as a declared
``controller_node`` parameter (``auv_msgs_py.params.ParamSpec``: type, description, range, choices,
read-only): the gains per axis as double arrays (``k3``, ``K0``), the switches, and each guidance
law's settings under the law's namespace (``los.lookahead``, ``los.hold_mode``, ...,
``pose_full.k_p``), and the station keeper's under ``station.`` (``station.yaw_rate``, ...:
``ControllerConfig.station_params``, the keywords of ``station_keeping.StationKeeping``).  Their
defaults live in ``config/controller_node.yaml`` (CONVENTIONS.md,
"Parameters"); the batch runner reads the same file (:func:`default_settings`), so the node and
the batch loop start from one set of numbers.

Adding a setting is one line here (its spec) plus its default in ``controller_node.yaml``; a
guidance law's keyword argument ``x`` of law ``L`` is the parameter ``<L with - as _>.x``.
``tests/test_controller_settings.py`` checks that the table, the YAML defaults and the code
defaults (``ControllerConfig``'s fields and the guidance laws' keyword defaults) agree.

The mapping both ways: :func:`config_from_settings` (parameters -> config, what the node does) and
:func:`settings_from_config` (config -> parameters, what the mission runner does once with a
scenario's settings); :func:`as_config_overrides` accepts either vocabulary for overrides
(``{k3: 25.0}``, ``{los.lookahead: 2.0}`` or ``{guidance_params: {los: {lookahead: 2.0}}}``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from auv_msgs_py.inputs import excerpt
from auv_msgs_py.params import ParameterError, ParamSpec, load_defaults, validate_value
from auv_msgs_py.paths import config_file

from .core import ConfigError, ControllerConfig
from .guidance import GUIDANCE_NAMES

__all__ = ['SETTINGS', 'SETTING_NAMES', 'STATION_PREFIX', 'NODE_NAME', 'default_settings', 'default_config',
           'config_from_settings', 'settings_from_config', 'as_config_overrides', 'law_prefix']

NODE_NAME = 'controller_node'
_HALF_TURN = math.pi / 2


def _below_half_turn(x: float) -> str | None:
    return None if x < _HALF_TURN else 'must be below pi/2'


SETTINGS: tuple[ParamSpec, ...] = (
    ParamSpec('dt', 'double', 'control step [s]: the sim answers every steps_per_command x its dt; the observer '
              'and the step-average feed-forward use it', low=1e-4, high=10.0, read_only=True),
    ParamSpec('k3', 'double_array', 'outer-loop gain k3 of (22) per axis u v w p q r [N s/m, N m s/rad], each > 1/2',
              length=6, low=0.5, high=1e6, low_open=True),
    ParamSpec('K0', 'double_array', 'observer gain K0 of (16)-(17) per axis [1/s]: bandwidth of '
              "d_hat' = K0 (d - d_hat)", length=6, low=0.0, high=1e4, low_open=True),
    ParamSpec('observer', 'bool', 'disturbance observer on (off: d_hat = 0, the ablation)'),
    ParamSpec('observer_hold', 'string', "observer discretisation: 'foh' (nu and N linear over the step) or "
              "'zoh' (the paper read literally)", choices=('foh', 'zoh')),
    ParamSpec('guidance', 'string', 'guidance law: auto (los underactuated, pose-full fully actuated), los, '
              'pose-full or paper (no pose feedback)', choices=('auto',) + GUIDANCE_NAMES),
    ParamSpec('feedforward', 'string', "instant (M V*'(t), the paper) or step-average (M (V*(t+h) - V*(t))/h)",
              choices=('instant', 'step-average')),
    ParamSpec('transfer_time', 'double', 'a live settings change goes over from the old settings\' wrench demand to '
              'the new ones\' within this time [s] (0: at once)', low=0.0, high=1e3),
    ParamSpec('los.lookahead', 'double', 'LOS look-ahead distance Delta [m]', low=0.0, high=1e3, low_open=True),
    ParamSpec('los.k_x', 'double', 'along-body position gain of the surge reference [1/s]', low=0.0, high=100.0),
    ParamSpec('los.du_max', 'double', 'saturation of the surge correction [m/s]', low=0.0, high=10.0),
    ParamSpec('los.k_R', 'double', 'attitude gain [1/s]', low=0.0, high=100.0, low_open=True),
    ParamSpec('los.psi_max', 'double', 'clip of the heading offset [rad]', low=0.0, high=_HALF_TURN, low_open=True,
              check=_below_half_turn),
    ParamSpec('los.theta_max', 'double', 'clip of the pitch offset [rad]', low=0.0, high=_HALF_TURN, low_open=True,
              check=_below_half_turn),
    ParamSpec('los.u_min', 'double', 'speed floor of the crab angles and the LOS sign [m/s]', low=0.0, high=10.0,
              low_open=True),
    ParamSpec('los.crab', 'string', 'source of the sideslip compensation', choices=('observer', 'measured', 'none')),
    ParamSpec('los.crab_time_constant', 'double', 'low-pass time constant of the observer-based crab velocities '
              '[s] (0: none)', low=0.0, high=1e3),
    ParamSpec('los.hold_mode', 'string', 'what the vehicle does while the reference holds the goal',
              choices=('loiter', 'shuttle', 'none')),
    ParamSpec('los.loiter_radius', 'double', 'radius of the loiter circle round the goal [m]', low=0.0, high=1e3,
              low_open=True),
    ParamSpec('los.loiter_speed', 'double', 'speed along the loiter circle [m/s]', low=0.0, high=10.0,
              low_open=True),
    ParamSpec('los.u_hold', 'double', 'shuttle speed while holding the goal [m/s] (0: surge on the position error '
              'only)', low=0.0, high=10.0),
    ParamSpec('los.hold_band', 'double', "half width of the shuttle's band along the goal's x axis [m]", low=0.0,
              high=1e3),
    ParamSpec('los.trim', 'string', "pitch: trim the pitch for the net heave force (buoyancy, d_hat_Z, planned "
              "acceleration); crab: the heave crab angle instead", choices=('pitch', 'crab')),
    ParamSpec('los.trim_max', 'double', 'bound of the trimmed pitch [rad]', low=0.0, high=_HALF_TURN, low_open=True,
              check=_below_half_turn),
    ParamSpec('los.trim_moment_margin', 'double', 'share of M_max the hydrostatic pitch moment of the trim leaves '
              'free [N m]', low=0.0, high=100.0),
    ParamSpec('los.trim_reverse_max', 'double', 'largest trim against the buoyancy (nose up when buoyant) [rad]',
              low=0.0, high=_HALF_TURN, check=_below_half_turn),
    ParamSpec('los.trim_step', 'double', 'largest change of the pitch trim per control step [rad]', low=0.0,
              high=1.0, low_open=True),
    ParamSpec('pose_full.k_p', 'double', 'pose feedback gain of the fully actuated law [1/s]', low=0.0, high=100.0,
              low_open=True),
    ParamSpec('hold', 'string', 'what the vehicle does once the reference holds the goal: auto (station '
              'underactuated, guidance fully actuated), station (station keeping) or guidance (the law\'s own hold)',
              choices=('auto', 'station', 'guidance')),
    ParamSpec('station.mode', 'string', 'station keeping: auto (the best steady state for the estimated disturbance: '
              'a hover where one exists, else the tightest steady circle), hover (a fixed spin) or loiter',
              choices=('auto', 'hover', 'loiter')),
    ParamSpec('station.yaw_rate', 'double', 'spin of the fixed hover (mode hover, or auto without observer) [rad/s] '
              '(the body-fixed sway drift circles at v / yaw_rate)', low=-1.0, high=1.0),
    ParamSpec('station.k_x', 'double', 'along-body position gain of the hold [1/s]', low=0.0, high=100.0),
    ParamSpec('station.du_max', 'double', 'saturation of the hold\'s surge correction [m/s]', low=0.0, high=10.0),
    ParamSpec('station.omega_z', 'double', 'natural frequency of the body-z position loop through the tilt '
              '[rad/s]', low=0.0, high=100.0, low_open=True),
    ParamSpec('station.zeta_z', 'double', 'damping ratio of that loop', low=0.0, high=10.0),
    ParamSpec('station.f_z_max', 'double', 'bound of the heave force that loop asks for [N]', low=0.0, high=1e3),
    ParamSpec('station.k_i', 'double', 'depth-trim gain [1/s] (the trim force integrates -k_i m33 omega_z^2 e_z)',
              low=0.0, high=10.0),
    ParamSpec('station.f_i_max', 'double', 'bound of the depth-trim force [N] (default the net buoyancy, 7 N)',
              low=0.0, high=1e3),
    ParamSpec('station.k_R', 'double', 'tilt gain of the hold [1/s]', low=0.0, high=100.0, low_open=True),
    ParamSpec('station.pitch_max', 'double', 'bound of the fixed hover\'s tilt [rad]', low=0.0, high=_HALF_TURN,
              low_open=True),
    ParamSpec('station.moment_margin', 'double', 'share of M_max the fixed hover\'s hydrostatic pitch moment leaves '
              'free [N m]', low=0.0, high=100.0),
    ParamSpec('station.pitch_margin', 'double', 'share of M_max a chosen steady state leaves free [N m]', low=0.0,
              high=100.0),
    ParamSpec('station.yaw_margin', 'double', 'share of N_max a chosen steady state leaves free [N m]', low=0.0,
              high=100.0),
    ParamSpec('station.thrust_margin', 'double', 'share of X_max a chosen steady state leaves free [N]', low=0.0,
              high=100.0),
    ParamSpec('station.tilt_margin', 'double', 'the depth loop may tilt on until the pitch moment leaves this of '
              'M_max [N m]', low=0.0, high=100.0),
    ParamSpec('station.hover_pitch_margin', 'double', 'a hover leaving this of M_max is preferred to the least-radius '
              'one within hover_slack of its radius [N m]', low=0.0, high=100.0),
    ParamSpec('station.k_y', 'double', 'sway-trim gain [1/s] (the surge offset k_y Omega k_z int(y_b) that zeroes '
              'the mean body-y error of a spinning hover)', low=0.0, high=10.0),
    ParamSpec('station.du_y_max', 'double', 'bound of the sway trim\'s surge offset [m/s]', low=0.0, high=10.0),
    ParamSpec('station.hover_slack', 'double', 'the hover is chosen while its radius is within this of the best '
              'circle\'s [m]', low=0.0, high=100.0),
    ParamSpec('station.switch_margin', 'double', 'a new choice turns the other way only for a radius smaller by this '
              '[m]', low=0.0, high=100.0),
    ParamSpec('station.u_steady_max', 'double', 'fastest surge of a steady state the hold flies [m/s] (faster '
              'circles rest on lift: it loiters)', low=0.0, high=10.0),
    ParamSpec('station.blend_time', 'double', 'blend from the tracking reference into the hold, and between holds '
              '[s] (0: at once)', low=0.0, high=1e3),
    ParamSpec('station.filter_time', 'double', 'low-pass time constant of d_hat for the tilt [s]', low=0.0,
              high=1e3),
    ParamSpec('station.decision_time', 'double', 'averaging time of d_hat for the choice of the steady state [s]',
              low=0.0, high=1e4),
    ParamSpec('station.decision_period', 'double', 'how often the choice is reconsidered [s]', low=0.0, high=1e4,
              low_open=True),
    ParamSpec('station.decision_tolerance', 'double', 'change of the estimate (any component) that makes it choose '
              'again [N, N m]', low=0.0, high=1e3),
    ParamSpec('station.loiter_radius', 'double', 'loiter circle (mode loiter, or where no steady state exists) [m]',
              low=0.0, high=1e3, low_open=True),
    ParamSpec('station.loiter_speed', 'double', 'speed along that circle [m/s]', low=0.0, high=10.0, low_open=True),
)
STATION_PREFIX = 'station'     # station.<x>: StationKeeping keyword x (ControllerConfig.station_params)
SETTING_NAMES = tuple(s.name for s in SETTINGS)
_BY_NAME = {s.name: s for s in SETTINGS}
_TOP = tuple(n for n in SETTING_NAMES if '.' not in n)


def law_prefix(law: str) -> str:
    """The parameter namespace of a guidance law's settings (``'pose-full'`` -> ``'pose_full'``)."""
    return law.replace('-', '_')


_LAW_OF_PREFIX = {law_prefix(law): law for law in GUIDANCE_NAMES}


def default_settings(path: str | Path | None = None) -> dict[str, Any]:
    """The settings' values in a ``controller_node`` params file (default: the shipped
    ``config/controller_node.yaml``), validated; raises :class:`ConfigError` naming the file."""
    if path is None:
        path = config_file('auv_controller', f'{NODE_NAME}.yaml')
    try:
        values = load_defaults(path, NODE_NAME)
        missing = [n for n in SETTING_NAMES if n not in values]
        if missing:
            raise ParameterError(f'{path}: no value for controller setting(s) {", ".join(missing)}')
        return {n: validate_value(_BY_NAME[n], values[n]) for n in SETTING_NAMES}
    except ParameterError as exc:
        raise ConfigError(str(exc)) from None


def default_config(path: str | Path | None = None) -> ControllerConfig:
    """The :class:`ControllerConfig` of a ``controller_node`` params file (default: the shipped
    ``config/controller_node.yaml``, the node's and the batch runner's defaults)."""
    return config_from_settings(default_settings(path), origin=str(path or f'{NODE_NAME}.yaml'))


def config_from_settings(values: Mapping[str, Any], origin: str = f'{NODE_NAME} parameters') -> ControllerConfig:
    """The :class:`ControllerConfig` of a complete set of setting values (flat parameter names)."""
    missing = [n for n in SETTING_NAMES if n not in values]
    if missing:
        raise ConfigError(f'{origin}: no value for controller setting(s) {", ".join(missing)}')
    top = {n: values[n] for n in _TOP}
    gp: dict[str, dict] = {}
    sp: dict[str, Any] = {}
    for name in SETTING_NAMES:
        if '.' in name:
            prefix, key = name.split('.', 1)
            if prefix == STATION_PREFIX:
                sp[key] = values[name]
            else:
                gp.setdefault(_LAW_OF_PREFIX[prefix], {})[key] = values[name]
    return ControllerConfig.from_dict(dict(top, guidance_params=gp, station_params=sp), origin=origin)


def settings_from_config(config: ControllerConfig, origin: str = 'controller settings') -> dict[str, Any]:
    """The typed parameter values of ``config`` (every setting; a guidance setting the config leaves
    out has its :func:`default_settings` value).  Raises :class:`ConfigError` for what has no
    parameter (a 6x6 gain matrix, a guidance keyword not in :data:`SETTINGS`)."""
    out = dict(default_settings())
    for name in _TOP:
        value = getattr(config, name)
        if name in ('k3', 'K0'):
            value = _per_axis(value, name, origin)
        out[name] = value
    for law, params in config.guidance_params.items():
        for key, value in params.items():
            name = f'{law_prefix(law)}.{key}'
            if name not in _BY_NAME:
                raise ConfigError(f'{origin}: guidance_params.{law}.{key} is not a controller setting '
                                  f'(known: {", ".join(n for n in SETTING_NAMES if "." in n)})')
            out[name] = value
    for key, value in config.station_params.items():
        name = f'{STATION_PREFIX}.{key}'
        if name not in _BY_NAME:
            raise ConfigError(f'{origin}: station_params.{key} is not a controller setting '
                              f'(known: {", ".join(n for n in SETTING_NAMES if n.startswith(STATION_PREFIX + "."))})')
        out[name] = value
    try:
        return {n: validate_value(_BY_NAME[n], out[n]) for n in SETTING_NAMES}
    except ParameterError as exc:
        raise ConfigError(f'{origin}: {exc}') from None


def _per_axis(value, name: str, origin: str) -> list[float]:
    import numpy as np
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return [float(arr)] * 6
    if arr.shape == (6,):
        return [float(x) for x in arr]
    if arr.shape == (6, 6) and np.array_equal(arr, np.diag(np.diag(arr))):
        return [float(x) for x in np.diag(arr)]
    raise ConfigError(f'{origin}: {name} must be one number or 6 values (per axis) to be a node parameter, '
                      f'got shape {arr.shape}')


def as_config_overrides(overrides: Mapping[str, Any] | None, origin: str = 'controller settings') -> dict:
    """Controller overrides in :meth:`ControllerConfig.merged`'s form, from either vocabulary: config
    entries (``k3``, ``guidance_params: {los: {...}}``) or parameter names (``los.lookahead``)."""
    out: dict[str, Any] = {}
    for key, value in dict(overrides or {}).items():
        if not isinstance(key, str):
            raise ConfigError(f'{origin}: a controller setting name must be a string, got {excerpt(key)}')
        if '.' in key:
            prefix, sub = key.split('.', 1)
            if key not in _BY_NAME:
                raise ConfigError(f'{origin}: unknown controller setting {excerpt(key)}')
            if prefix == STATION_PREFIX:
                out.setdefault('station_params', {})[sub] = value
            else:
                out.setdefault('guidance_params', {}).setdefault(_LAW_OF_PREFIX[prefix], {})[sub] = value
        elif key == 'guidance_params':
            if not isinstance(value, Mapping):
                raise ConfigError(f'{origin}: guidance_params must be a mapping, got {excerpt(value)}')
            for law, params in value.items():
                if not isinstance(params, Mapping):
                    raise ConfigError(f'{origin}: guidance_params.{law} must be a mapping, got {excerpt(params)}')
                out.setdefault('guidance_params', {}).setdefault(law, {}).update(params)
        elif key == 'station_params':
            if not isinstance(value, Mapping):
                raise ConfigError(f'{origin}: station_params must be a mapping, got {excerpt(value)}')
            out.setdefault('station_params', {}).update(value)
        else:
            out[key] = value
    return out
