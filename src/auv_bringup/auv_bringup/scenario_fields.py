"""The scenario file's fields one at a time: the error every check raises, the pose as the file gives it,
and the checks of a number, a vector, a pose and the vehicle file that ``scenarios.scenario_from_dict``
composes into the validation of a whole scenario (``scenarios.py`` for the file format).

Below ``scenarios.py`` and ``graph.py`` both: the node graph's check of a scenario (``graph.check_scenario``)
raises :class:`ScenarioError` too, and ``scenarios.py`` runs that check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from auv_controller.core import ConfigError
from auv_msgs_py import se3
from auv_msgs_py.inputs import excerpt

__all__ = ['ScenarioError', 'ScenarioPose', 'number_field', 'vector_field', 'pose_field', 'vehicle_field']


class ScenarioError(ConfigError):
    """A scenario is missing or invalid; the message names the file, the field and the value."""



@dataclass(frozen=True)
class ScenarioPose:
    """A pose as the scenario file gives it: NED position ``xyz`` [m] and Fossen zyx ``rpy_deg`` [deg].

    ``rpy`` [rad] and ``matrix`` (4, 4) are derived once, the way every node builds its pose from its
    ``*_position`` / ``*_rpy`` parameters (``make_pose(rpy_to_rotmat(rpy), xyz)``), so the batch runner
    and the nodes start from the same matrix bit for bit.
    """

    xyz: tuple[float, float, float]
    rpy_deg: tuple[float, float, float]

    @property
    def rpy(self) -> list[float]:
        return [float(a) for a in np.radians(np.array(self.rpy_deg))]

    @property
    def position(self) -> list[float]:
        return [float(x) for x in self.xyz]

    @property
    def matrix(self) -> np.ndarray:
        return se3.make_pose(se3.rpy_to_rotmat(np.array(self.rpy)), np.array(self.position))

    def to_dict(self) -> dict:
        return {'xyz': list(self.xyz), 'rpy_deg': list(self.rpy_deg)}



def number_field(v, where: str, *, positive=False, minimum=None, maximum=None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ScenarioError(f'{where} must be a number, got {excerpt(v)}')
    v = float(v)
    if not math.isfinite(v):
        raise ScenarioError(f'{where} must be finite, got {excerpt(v)}')
    if positive and v <= 0:
        raise ScenarioError(f'{where} must be > 0, got {excerpt(v)}')
    if minimum is not None and v < minimum:
        raise ScenarioError(f'{where} must be >= {minimum}, got {excerpt(v)}')
    if maximum is not None and v > maximum:
        raise ScenarioError(f'{where} must be <= {maximum}, got {excerpt(v)}')
    return v


def vector_field(v, n: int, where: str) -> np.ndarray:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise ScenarioError(f'{where} must be a list of {n} numbers, got {excerpt(v)}')
    return np.array([number_field(x, f'{where}[{i}]') for i, x in enumerate(v)])


def pose_field(d, where: str) -> ScenarioPose:
    if d is None:
        d = {}
    if not isinstance(d, dict):
        raise ScenarioError(f'{where} must be a mapping with xyz and rpy_deg, got {excerpt(d)}')
    unknown = sorted(set(d) - {'xyz', 'rpy_deg'})
    if unknown:
        raise ScenarioError(f'{where}: unknown key {excerpt(unknown[0])} (expected xyz, rpy_deg)')
    xyz = vector_field(d.get('xyz', [0.0, 0.0, 0.0]), 3, f'{where}.xyz')
    rpy = vector_field(d.get('rpy_deg', [0.0, 0.0, 0.0]), 3, f'{where}.rpy_deg')
    return ScenarioPose(tuple(float(x) for x in xyz), tuple(float(a) for a in rpy))



def vehicle_field(value, where: str, origin: str, actuation: str = 'underactuated') -> str:
    """The scenario's ``vehicle`` as an absolute path ('' for the default), checked by loading it."""
    if value is None or value == '':
        return ''
    if not isinstance(value, str):
        raise ScenarioError(f'{where}: vehicle must be a vehicle file name or path, got {excerpt(value)}')
    cands = [Path(value)]
    if not Path(value).is_absolute():
        base = Path(origin).parent if Path(origin).is_file() else Path.cwd()
        cands = [base / value, Path.cwd() / value]
        try:
            from auv_msgs_py.paths import config_dir
            cands.append(config_dir('auv_sim') / value)
        except FileNotFoundError:
            pass
    path = next((c for c in cands if c.is_file()), None)
    if path is None:
        raise ScenarioError(f'{where}: vehicle {excerpt(value)} not found (looked in: '
                            f'{", ".join(str(c.parent) for c in cands)})')
    from auv_sim.vehicle import VehicleError, load_vehicle
    try:
        load_vehicle(path, actuation)
    except VehicleError as exc:
        raise ScenarioError(f'{where}: vehicle: {exc}') from None
    return str(path.resolve())

