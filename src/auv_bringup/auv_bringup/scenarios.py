"""Named mission scenarios: data (YAML), read by the batch runner and the ROS main job alike.

A scenario fixes everything a closed-loop run depends on: start and goal poses, actuation mode,
the planner's settings (weights, steps, integrator, time law, and the fraction of the actuator
limits the plan may use), the disturbance set, the seed, the duration, the control and plant
steps, controller overrides and the controller's model mismatch.

Where scenario files are found (:func:`load_scenario`), first hit wins:

1. ``name_or_path`` itself if it is an existing file (any path, e.g. ``my_run.yaml``);
2. ``<repo>/scenarios/<name>.yaml``: the repository's top-level ``scenarios/`` folder (found from
   this package's source location, i.e. in a source checkout or an editable install), the place
   for a user's own scenarios;
3. ``<config_dir('auv_bringup')>/scenarios/<name>.yaml``: the shipped scenarios
   (``src/auv_bringup/config/scenarios`` in the source tree, ``share/auv_bringup/config/
   scenarios`` after ``colcon build``; located by ``auv_msgs_py.paths.config_dir``).

The shipped set (:func:`list_scenarios`): ``paper`` (goal (24), the paper's disturbances,
underactuated), ``paper-full`` (the same, fully actuated), ``calm`` (goal (24), no disturbances),
``turn-dive`` (goal (20, 10, 5) m, yaw 90 deg), ``reversal`` (a heading reversal with a depth change),
``paper-uniform`` (the paper's uniform time law at the full limits, for comparison), ``paper-model``
(``paper`` with the paper's own vehicle values, ``vehicle: remus100_paper.yaml``), ``paper-energy``
(``paper`` planned with the paper's weights (10)-(11), ``planner.weights: energy``).

File format (top-level key ``scenario``; angles in degrees in the file, radians in code)::

    scenario:
      name: paper
      description: ...
      start: {xyz: [0, 0, 0], rpy_deg: [0, 0, 0]}       # NED position [m], Fossen zyx angles
      goal:  {xyz: [20, 0, 0], rpy_deg: [0, 0, 0]}
      actuation: underactuated                        # or full
      planner: {weights: [1, 1, 1, 1, 1, 1], steps: null, integrator: null,   # null: planner defaults
                time_law: rest-to-rest, limit_fraction: 0.5,  # weights: energy = paper (10)-(11)
                stage: dynamic,                       # or kinematic (the paper's plan alone)
                terminal_pitch: hold,                 # dynamic stage: arrive with the keeper's tilt, or free
                steady_disturbance: expected}         # what the dynamic stage plans for: expected (the
                                                      # disturbances' expected value, body frame), none
                                                      # (calm water) or 6 numbers [N, N m]
      disturbances: paper                             # paper | none | a mapping (auv_sim format)
      seed: 0
      duration: 100.0                                 # [s]
      plant_dt: 0.01                                  # [s]
      control_dt: 0.01                                # [s], an integer multiple of plant_dt
      controller: {}                                  # controller settings (auv_controller/settings.py
                                                      # names, e.g. {k3: [...], los.lookahead: 2.0})
      model: {scale: 1.0, seed: null}                 # controller's model vs the plant's
      vehicle: ''                                     # vehicle file: '' = auv_sim's remus100.yaml; a name in
                                                      # auv_sim's config (remus100_paper.yaml) or a path
                                                      # (relative: to the scenario file's folder)

``vehicle`` is the one vehicle description of the run: the planner's inverse dynamics, the plant
and the controller's model (before its mismatch ``model``) all read it, in the batch runner and
as the ``vehicle_file`` parameter of the three nodes.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from auv_controller.core import ConfigError
from auv_controller.settings import as_config_overrides
from auv_msgs_py.inputs import excerpt
from auv_msgs_py.yaml_files import load_yaml

from .graph import check_scenario
from .scenario_fields import ScenarioError, ScenarioPose, number_field, pose_field, vector_field, vehicle_field

__all__ = ['Scenario', 'load_scenario', 'list_scenarios', 'scenario_from_dict', 'scenario_dirs']


_TOP_KEYS = {'name', 'description', 'start', 'goal', 'actuation', 'planner', 'disturbances', 'seed', 'duration',
             'plant_dt', 'control_dt', 'controller', 'model', 'vehicle'}
_PLANNER_KEYS = {'weights', 'steps', 'integrator', 'time_law', 'limit_fraction', 'stage', 'steady_disturbance',
                 'terminal_pitch'}


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (see the module docstring for the fields and units).

    ``start``, ``goal`` (:class:`ScenarioPose`) as given, ``g0``, ``gd`` (4, 4) their poses;
    ``disturbances`` is ``'paper'``, ``'none'`` or a mapping in ``auv_sim.disturbances`` format;
    ``planner`` a dict with ``weights`` (6 numbers, or ``'energy'``: the kinetic-energy weights of
    paper (10)-(11) of the scenario's vehicle, ``auv_planner.extremals.energy_weights``), ``steps``,
    ``integrator``, ``time_law``, ``limit_fraction`` in (0, 1], ``stage``, ``terminal_pitch`` (``'hold'`` or
    ``'free'``), ``steady_disturbance``
    (``'expected'``, ``'none'`` or 6 numbers; :meth:`planned_disturbance` resolves it); ``controller`` the
    controller overrides (``auv_controller.settings.as_config_overrides`` form).
    """

    name: str
    start: ScenarioPose
    goal: ScenarioPose
    actuation: str = 'underactuated'
    planner: dict = field(default_factory=dict)
    disturbances: object = 'paper'
    seed: int = 0
    duration: float = 100.0
    plant_dt: float = 0.01
    control_dt: float = 0.01
    controller: dict = field(default_factory=dict)
    model_scale: float = 1.0
    model_seed: int | None = None
    vehicle: str = ''
    description: str = ''
    source: str = ''

    @property
    def g0(self) -> np.ndarray:
        """Start pose (4, 4)."""
        return self.start.matrix

    @property
    def gd(self) -> np.ndarray:
        """Goal pose (4, 4)."""
        return self.goal.matrix

    def planned_disturbance(self, setting=None):
        """The steady disturbance the dynamic stage plans for, (6,) body frame [N, N m], or None (calm water):
        ``planner.steady_disturbance`` (or ``setting``) resolved, ``'expected'`` being the expected value of
        the scenario's disturbances (``DisturbanceConfig.mean_force``: their constant parts), which a
        vehicle trimmed at the start knows."""
        setting = self.planner.get('steady_disturbance', 'expected') if setting is None else setting
        if isinstance(setting, str):
            if setting == 'none':
                return None
            return np.asarray(self.disturbance_config().mean_force, dtype=float)
        return np.asarray(setting, dtype=float)

    def disturbance_config(self):
        """The scenario's ``auv_sim.disturbances.DisturbanceConfig`` (a preset name or its mapping)."""
        from auv_sim.disturbances import DisturbanceConfig
        if isinstance(self.disturbances, dict):
            return DisturbanceConfig.from_dict(self.disturbances, name=f'{self.name}-disturbances')
        return DisturbanceConfig.preset(self.disturbances)

    @property
    def control_ratio(self) -> int:
        """Plant steps per control step."""
        return int(round(self.control_dt / self.plant_dt))

    def with_changes(self, **kw) -> Scenario:
        """A validated copy with some fields replaced (e.g. ``seed``, ``duration``)."""
        out = replace(self, **kw)
        return scenario_from_dict(out.to_dict(), origin=self.source or self.name)

    def to_dict(self) -> dict:
        """The scenario as a file mapping (round-trips through :func:`scenario_from_dict`)."""
        return {'name': self.name, 'description': self.description, 'start': self.start.to_dict(),
                'goal': self.goal.to_dict(), 'actuation': self.actuation, 'planner': dict(self.planner),
                'disturbances': self.disturbances, 'seed': self.seed, 'duration': self.duration,
                'plant_dt': self.plant_dt, 'control_dt': self.control_dt, 'controller': dict(self.controller),
                'model': {'scale': self.model_scale, 'seed': self.model_seed}, 'vehicle': self.vehicle}


def scenario_from_dict(d: dict, origin: str = 'scenario') -> Scenario:
    """Validate a scenario mapping (the content under the file's ``scenario:`` key)."""
    if not isinstance(d, dict):
        raise ScenarioError(f'{origin}: a scenario must be a mapping, got {type(d).__name__}')
    unknown = sorted(set(d) - _TOP_KEYS)
    if unknown:
        raise ScenarioError(f'{origin}: unknown scenario key {excerpt(unknown[0])}')
    name = d.get('name')
    if not isinstance(name, str) or not name:
        raise ScenarioError(f'{origin}: name must be a non-empty string, got {excerpt(name)}')
    where = f'{origin}'
    actuation = d.get('actuation', 'underactuated')
    if actuation not in ('underactuated', 'full'):
        raise ScenarioError(f"{where}: actuation must be 'underactuated' or 'full', got {excerpt(actuation)}")
    pl = d.get('planner') or {}
    if not isinstance(pl, dict):
        raise ScenarioError(f'{where}: planner must be a mapping, got {excerpt(pl)}')
    unknown = sorted(set(pl) - _PLANNER_KEYS)
    if unknown:
        raise ScenarioError(f'{where}: unknown planner key {excerpt(unknown[0])} (expected {sorted(_PLANNER_KEYS)})')
    raw_w = pl.get('weights', [1.0] * 6)
    if isinstance(raw_w, str):
        if raw_w != 'energy':
            raise ScenarioError(f"{where}: planner.weights must be 6 numbers or 'energy', got {excerpt(raw_w)}")
        weights = raw_w
    else:
        weights = vector_field(raw_w, 6, f'{where}: planner.weights')
        if np.any(weights <= 0):
            raise ScenarioError(f'{where}: planner.weights must all be > 0, got {weights.tolist()}')
        weights = weights.tolist()
    steps = pl.get('steps')
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
        raise ScenarioError(f'{where}: planner.steps must be null or an integer >= 1, got {excerpt(steps)}')
    integrator = pl.get('integrator')
    if integrator is not None and not isinstance(integrator, str):
        raise ScenarioError(f'{where}: planner.integrator must be null or a name, got {excerpt(integrator)}')
    time_law = pl.get('time_law', 'rest-to-rest')
    if time_law not in ('uniform', 'rest-to-rest'):
        raise ScenarioError(f"{where}: planner.time_law must be 'uniform' or 'rest-to-rest', got {excerpt(time_law)}")
    stage = pl.get('stage', 'dynamic')
    if stage not in ('kinematic', 'dynamic'):
        raise ScenarioError(f"{where}: planner.stage must be 'kinematic' or 'dynamic', got {excerpt(stage)}")
    terminal_pitch = pl.get('terminal_pitch', 'hold')
    if terminal_pitch not in ('hold', 'free'):
        raise ScenarioError(f"{where}: planner.terminal_pitch must be 'hold' or 'free', got {excerpt(terminal_pitch)}")
    steady = pl.get('steady_disturbance', 'expected')
    if isinstance(steady, str):
        if steady not in ('expected', 'none'):
            raise ScenarioError(f"{where}: planner.steady_disturbance must be 'expected', 'none' or 6 numbers "
                                f'[N, N m], got {excerpt(steady)}')
    else:
        steady = vector_field(steady, 6, f'{where}: planner.steady_disturbance').tolist()
    planner = {'weights': weights, 'steps': steps, 'integrator': integrator, 'time_law': time_law,
               'limit_fraction': number_field(pl.get('limit_fraction', 0.5), f'{where}: planner.limit_fraction',
                                         positive=True, maximum=1.0),
               'stage': stage, 'terminal_pitch': terminal_pitch, 'steady_disturbance': steady}
    dist = d.get('disturbances', 'paper')
    if not (dist in ('paper', 'none') or isinstance(dist, dict)):
        raise ScenarioError(f"{where}: disturbances must be 'paper', 'none' or a mapping, got {excerpt(dist)}")
    if isinstance(dist, dict):
        from auv_sim.disturbances import DisturbanceConfig
        try:
            DisturbanceConfig.from_dict(dist)
        except ValueError as exc:
            raise ScenarioError(f'{where}: disturbances: {exc}') from None
    seed = d.get('seed', 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f'{where}: seed must be an integer >= 0, got {excerpt(seed)}')
    duration = number_field(d.get('duration', 100.0), f'{where}: duration', positive=True)
    plant_dt = number_field(d.get('plant_dt', 0.01), f'{where}: plant_dt', positive=True)
    control_dt = number_field(d.get('control_dt', plant_dt), f'{where}: control_dt', positive=True)
    ratio = control_dt / plant_dt
    if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-9:
        raise ScenarioError(f'{where}: control_dt ({control_dt}) must be an integer multiple of plant_dt ({plant_dt})')
    if duration < control_dt * (1.0 - 1e-9):    # less than one control step: nothing would run
        raise ScenarioError(f'{where}: duration ({duration} s) must be at least one control step '
                            f'(control_dt = {control_dt} s)')
    ctl = d.get('controller') or {}
    if not isinstance(ctl, dict):
        raise ScenarioError(f'{where}: controller must be a mapping of controller settings, got {excerpt(ctl)}')
    if 'dt' in ctl:
        raise ScenarioError(f'{where}: controller.dt is set by control_dt, remove it')
    try:
        ctl = as_config_overrides(ctl, f'{where}: controller')
    except ConfigError as exc:
        raise ScenarioError(str(exc)) from None
    model = d.get('model') or {}
    if not isinstance(model, dict) or set(model) - {'scale', 'seed'}:
        raise ScenarioError(f'{where}: model must be a mapping with scale and seed, got {excerpt(model)}')
    scale = number_field(model.get('scale', 1.0), f'{where}: model.scale', positive=True)
    mseed = model.get('seed')
    if mseed is not None and (isinstance(mseed, bool) or not isinstance(mseed, int) or mseed < 0):
        raise ScenarioError(f'{where}: model.seed must be null or an integer >= 0, got {excerpt(mseed)}')
    goal = d.get('goal')
    if not isinstance(goal, dict) or 'xyz' not in goal:
        # no default goal: one would be the origin, and the run would silently fly back to the start
        raise ScenarioError(f'{where}: goal is required, with xyz (and rpy_deg, default 0): got {excerpt(goal)}')
    vehicle = vehicle_field(d.get('vehicle'), where, origin, actuation)
    sc = Scenario(name=name, start=pose_field(d.get('start'), f'{where}: start'),
                  goal=pose_field(goal, f'{where}: goal'),
                  actuation=actuation, planner=planner, disturbances=dist, seed=seed, duration=duration,
                  plant_dt=plant_dt, control_dt=control_dt, controller=dict(ctl), model_scale=scale,
                  model_seed=mseed, vehicle=vehicle, description=str(d.get('description', '')), source=origin)
    check_scenario(sc)          # the nodes' own parameter specs: the same bounds for every mode
    return sc


def scenario_dirs() -> list[Path]:
    """Folders searched for scenarios by name, in order (module docstring)."""
    out = []
    root = Path(__file__).resolve().parents[3]                   # <repo>/src/auv_bringup/auv_bringup
    repo = root / 'scenarios'
    if repo.is_dir() and (root / 'src' / 'auv_bringup').is_dir():   # a source checkout, not site-packages
        out.append(repo)
    try:
        from auv_msgs_py.paths import config_dir
        shipped = config_dir('auv_bringup') / 'scenarios'
        if shipped.is_dir() and shipped not in out:
            out.append(shipped)
    except FileNotFoundError:
        pass
    return out


def list_scenarios() -> list[str]:
    """Names of the scenarios found in :func:`scenario_dirs` (sorted, duplicates once)."""
    names = set()
    for folder in scenario_dirs():
        names.update(p.stem for p in folder.glob('*.yaml'))
    return sorted(names)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a scenario by name (``paper``, ``calm``, ...) or from a YAML file path."""
    if isinstance(name_or_path, Scenario):
        return name_or_path
    text = str(name_or_path)
    path = Path(text)
    if not path.is_file():
        path = None
        for folder in scenario_dirs():
            cand = folder / f'{text}.yaml'
            if cand.is_file():
                path = cand
                break
        if path is None:
            known = ', '.join(list_scenarios()) or 'none found'
            raise ScenarioError(f'unknown scenario {excerpt(text)} (known: {known})')
    doc = load_yaml(path, 'scenario file', ScenarioError)
    if not isinstance(doc, dict) or 'scenario' not in doc:
        raise ScenarioError(f'{path}: missing top-level key "scenario"')
    return scenario_from_dict(doc['scenario'], origin=str(path))
