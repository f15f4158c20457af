"""One place that builds the vehicle from a vehicle file: parameters, model and actuator limits.

Every user of a model (the sim, planner and controller nodes, the batch runner, ``auv-simulate``,
``auv-bag replay-controller``) calls :func:`load_vehicle`, so "the controller's model with 20 %
mismatch" means the same thing everywhere (CONVENTIONS.md: the vehicle description is one YAML
file, read by every node that needs a model; a node may be given a perturbed copy).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from auv_msgs_py.inputs import excerpt

from .actuators import ActuatorLimits
from .remus100 import Remus100, Remus100Params

__all__ = ['Vehicle', 'load_vehicle', 'check_vehicle', 'VehicleError', 'MAX_PARAMETER']


class VehicleError(ValueError):
    """The vehicle file, the actuation mode or the mismatch is invalid (the message says which)."""


@dataclass(frozen=True)
class Vehicle:
    """``params`` (the possibly mismatched parameters), ``model`` (a fresh :class:`Remus100`) and
    ``limits`` (:class:`ActuatorLimits` of the actuation mode; mismatch never changes them)."""

    params: Remus100Params
    model: Remus100
    limits: ActuatorLimits

    def limits_for(self, actuation: str) -> ActuatorLimits:
        """The limits of this vehicle in another actuation mode (``'underactuated'`` or ``'full'``)."""
        return ActuatorLimits.for_mode(actuation, self.params)


def load_vehicle(vehicle_file: str | Path | None = None, actuation: str = 'underactuated', *,
                 scale: float = 1.0, seed: int | None = None) -> Vehicle:
    """The vehicle of ``vehicle_file`` (None or '': the shipped ``config/remus100.yaml``) with ``actuation``.

    ``scale`` != 1 or a ``seed`` gives a mismatched model (:meth:`Remus100Params.scaled`: every
    inertia and hydrodynamic coefficient times ``scale``, or with ``seed`` each by its own factor
    drawn from ``[1 - |scale - 1|, 1 + |scale - 1|]``); the limits are the vehicle file's.
    The vehicle is checked once here, for every command (:func:`check_vehicle`).
    Raises :class:`VehicleError` with a one-line reason.
    """
    where = str(vehicle_file) if vehicle_file else 'remus100.yaml'
    try:
        params = Remus100Params.from_yaml(vehicle_file or None)
        limits = ActuatorLimits.for_mode(actuation, params)
        model = check_vehicle(params, limits, where)
        if scale != 1.0 or seed is not None:
            if seed is not None and (isinstance(seed, bool) or int(seed) != seed or seed < 0):
                raise VehicleError(f'model seed must be None or an integer >= 0, got {excerpt(seed)}')
            rng = None if seed is None else np.random.default_rng(int(seed))
            params = params.scaled(scale, rng=rng)
            model = check_vehicle(params, limits, f'{where} with model mismatch scale {scale:g}')
    except VehicleError:
        raise
    except (ValueError, OSError) as exc:      # remus100.ParameterError, an unknown mode, a missing file
        raise VehicleError(str(exc).splitlines()[0]) from None
    return Vehicle(params, model, limits)


#: The largest magnitude of a vehicle parameter (REMUS 100's are below 400; beyond this the model's products
#: overflow, e.g. ``m: 1e300``).
MAX_PARAMETER = 1e9
#: The largest condition number of the mass matrix ``M`` (REMUS 100: about 30).
MAX_MASS_CONDITION = 1e9
_LIMIT_NAMES = ('X_max', 'Y_max', 'Z_max', 'K_max', 'M_max', 'N_max')


def check_vehicle(params: Remus100Params, limits: ActuatorLimits, where: str = 'vehicle') -> Remus100:
    """The one validation of a vehicle, applied by :func:`load_vehicle` for every command; returns its model.

    Beyond :class:`Remus100Params`' own checks (numbers, finite, ``W``, ``B``, ``m``, inertias positive):
    every parameter within ``+-MAX_PARAMETER``; the mass matrix ``M = M_RB + M_A`` (paper (5)) symmetric
    and positive definite with a condition number below ``MAX_MASS_CONDITION`` (``Xudot: 40`` makes
    ``M_11 = m - Xudot < 0``); a positive limit on every actuated axis of the mode (``X_max: 0`` gave a plan of
    ``T_f = 6.3e11 s``).  Raises :class:`VehicleError` naming the parameter and the value.
    """
    for name, value in params.to_dict().items():
        if abs(value) > MAX_PARAMETER:
            raise VehicleError(f'{where}: vehicle parameter {name!r} = {value:g} is beyond +-{MAX_PARAMETER:g} '
                               '(not a physical vehicle)')
    for i, name in enumerate(_LIMIT_NAMES):
        if limits.actuated[i] and not getattr(params, name) > 0.0:
            raise VehicleError(f'{where}: vehicle parameter {name!r} must be > 0 on an axis the {limits.mode} '
                               f'vehicle actuates, got {getattr(params, name)!r}')
    try:
        model = Remus100(params)
    except ValueError as exc:                 # ParameterError: M not symmetric or not positive definite
        raise VehicleError(f'{where}: {str(exc).splitlines()[0]}') from None
    eig = np.linalg.eigvalsh(model.M)
    if not (np.all(np.isfinite(eig)) and eig[-1] <= MAX_MASS_CONDITION * eig[0]):
        raise VehicleError(f'{where}: mass matrix M is nearly singular (eigenvalues {eig[0]:.3g} .. {eig[-1]:.3g}, '
                           f'condition number beyond {MAX_MASS_CONDITION:g})')
    return model
