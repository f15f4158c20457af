"""The input of :func:`planner.plan`: its defaults (``config/planner.yaml``; the shipped vehicle and its
limits, parsed once per process; the kinetic-energy weights of a mass matrix, cached) and the checks that
turn bad input into :class:`plan_result.PlanInputError`, naming the field and the value."""

from __future__ import annotations

import functools
import math

import numpy as np

from .extremals import energy_weights
from .plan_result import PlanInputError

__all__ = ['DEFAULTS', 'STAGES', 'MAX_SEGMENTS', 'STEADY_DISTURBANCE_MAX', 'default_model', 'default_limits',
           'load_defaults', 'check_pose', 'check_max_time', 'check_steady_disturbance', 'energy_weights_of']

DEFAULTS = {
    'steps': 128, 'integrator': 'rkmk4', 'time_law': 'uniform', 'margin': 1.0, 'segments': 32,
    'mesh': 'graded', 'tol': 1e-10, 'coarse_steps_per_segment': 2, 'max_iter': 120, 'max_time': 30.0,
    'stage': 'dynamic',
}
STAGES = ('dynamic', 'kinematic')
MAX_SEGMENTS = 4096    # multiple-shooting segments at most (the ``segments`` input, the planner's own choice)
_MAX_POSITION = 1e6    # m; beyond any vehicle's range, and keeps the shooting arithmetic finite


@functools.lru_cache(maxsize=1)
def default_model():
    """The shipped vehicle (``auv_sim`` ``config/remus100.yaml``), parsed once per process (the
    vehicle file used to be parsed on every ``plan()`` call: ~20 % of an underactuated plan)."""
    from auv_sim.remus100 import Remus100
    return Remus100()


@functools.lru_cache(maxsize=4)
def default_limits(actuation: str):
    """``ActuatorLimits.for_mode(actuation)`` of :func:`default_model`'s parameters, built once."""
    from auv_sim.actuators import ActuatorLimits
    return ActuatorLimits.for_mode(actuation, default_model().params)


def load_defaults() -> dict:
    """Defaults from ``config/planner.yaml`` of ``auv_planner`` (falls back to :data:`DEFAULTS`)."""
    return dict(_load_defaults())


@functools.lru_cache(maxsize=1)
def _load_defaults() -> dict:
    out = dict(DEFAULTS)
    try:
        import yaml

        from auv_msgs_py.paths import config_file
        with open(config_file('auv_planner', 'planner.yaml')) as f:
            data = yaml.safe_load(f) or {}
        out.update({k: v for k, v in (data.get('planner', data) or {}).items() if k in DEFAULTS})
    except FileNotFoundError:
        pass
    return out


def check_pose(name: str, g) -> np.ndarray:
    try:
        g = np.asarray(g, dtype=float)
    except (TypeError, ValueError):
        raise PlanInputError(f'{name}: not a 4x4 pose matrix: {g!r}') from None
    if g.shape != (4, 4):
        raise PlanInputError(f'{name}: expected a 4x4 pose matrix, got shape {g.shape}')
    a = g.tolist()                  # plain floats: the numpy version took ~90 us a pose
    if not all(math.isfinite(x) for row in a for x in row):
        raise PlanInputError(f'{name}: contains NaN or infinite values: {a}')
    if max(abs(a[0][3]), abs(a[1][3]), abs(a[2][3])) > _MAX_POSITION:
        raise PlanInputError(f'{name}: position beyond {_MAX_POSITION:.0e} m: {g[:3, 3].tolist()}')
    R = [row[:3] for row in a[:3]]
    det = (R[0][0] * (R[1][1] * R[2][2] - R[1][2] * R[2][1]) - R[0][1] * (R[1][0] * R[2][2] - R[1][2] * R[2][0])
           + R[0][2] * (R[1][0] * R[2][1] - R[1][1] * R[2][0]))
    ortho = max(abs(sum(R[k][i] * R[k][j] for k in range(3)) - (1.0 if i == j else 0.0))
                for i in range(3) for j in range(i, 3))
    if ortho > 1e-6 or det < 0.0:
        raise PlanInputError(f'{name}: rotation block is not a rotation matrix')
    if max(abs(a[3][0]), abs(a[3][1]), abs(a[3][2]), abs(a[3][3] - 1.0)) > 1e-12:
        raise PlanInputError(f'{name}: last row must be [0, 0, 0, 1], got {g[3].tolist()}')
    return g


def check_max_time(max_time) -> float | None:
    if max_time is None:
        return None
    try:
        t = float(max_time)
    except (TypeError, ValueError):
        raise PlanInputError(f'max_time: not a number: {max_time!r}') from None
    if not (t > 0.0 and math.isfinite(t)):
        raise PlanInputError(f'max_time: must be a positive number of seconds, got {max_time!r}')
    return t


def check_steady_disturbance(value, name: str = 'steady_disturbance'):
    """``value`` as a (6,) float array (None stays None); :class:`PlanInputError` naming ``name`` and the
    value when it is not 6 finite numbers of at most ``STEADY_DISTURBANCE_MAX`` [N, N m] each."""
    if value is None:
        return None
    try:
        if isinstance(value, (str, bytes)) or any(isinstance(x, bool) for x in value):
            raise TypeError
        d0 = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise PlanInputError(f'{name}: must be 6 numbers (X, Y, Z, K, M, N) [N, N m], got {value!r}') from None
    if d0.shape != (6,) or not np.all(np.isfinite(d0)) or np.max(np.abs(d0)) > STEADY_DISTURBANCE_MAX:
        raise PlanInputError(f'{name}: must be 6 finite numbers (X, Y, Z, K, M, N) within '
                             f'+-{STEADY_DISTURBANCE_MAX:g} [N, N m], got {np.round(d0, 6).tolist()}')
    return d0


# A sanity bound only (a campaign scales disturbances by up to 1e6 to test divergence; the paper reaches 15 N).
STEADY_DISTURBANCE_MAX = 1e9


_ENERGY_CACHE: dict = {}


def energy_weights_of(M, actuation: str) -> np.ndarray:
    """:func:`extremals.energy_weights`, cached per mass matrix (the barrier solve takes ~50 ms)."""
    M = np.asarray(M, dtype=float)
    key = (M.tobytes(), actuation)
    if key not in _ENERGY_CACHE:
        if len(_ENERGY_CACHE) > 16:
            _ENERGY_CACHE.clear()
        _ENERGY_CACHE[key] = energy_weights(M, actuation)
    return _ENERGY_CACHE[key].copy()
