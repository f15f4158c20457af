"""The mission's node graph: which nodes, from which packages, with which parameters.

One table (:data:`NODES`, :data:`RECORDER`) serves every way of running the mission:

* ``launch/mission.launch.py`` on a ROS 2 Jazzy install (``ros2 launch auv_bringup mission.launch.py
  scenario:=paper``): each entry as a ``launch_ros.actions.Node`` (``package``, ``executable``,
  ``name``) with the parameters file :data:`PARAMS_FILE` and the scenario's values;
* ``auv-mission --processes``: each entry's ``module`` as ``python -m <module> --ros-args
  --params-file params/<name>.yaml``;
* ``auv-mission`` (one process): each entry's ``node_class`` in one executor.

The parameters of a node: its package defaults (``config/<name>.yaml`` of its package, declared by
the node itself), then ``auv_bringup/config/mission.yaml``'s section for it (:func:`fixed_parameters`),
then the scenario's values (:func:`scenario_parameters`): start and goal as given in the scenario
file, the planner settings, the controller's settings as its typed parameters
(``auv_controller.settings``), the plant and control steps, disturbances and seed.  The runners add
what only they need (:func:`node_parameters`: the history, log files, pacing).
``tests/test_launch.py`` checks the launch file against this table.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path

from .run_config import controller_config
from .scenario_fields import ScenarioError

__all__ = ['MissionNode', 'NODES', 'RECORDER', 'PARAMS_FILE', 'params_file', 'fixed_parameters',
           'scenario_parameters', 'node_parameters', 'clock_start', 'check_scenario', 'PUBLISHERS']

PARAMS_FILE = 'mission.yaml'


@dataclass(frozen=True)
class MissionNode:
    """One node of the mission: ``ros2 run <package> <executable>`` named ``name``; ``module`` is its
    ``python -m`` entry (``main``), ``node_class`` the rclpy node class in it."""

    name: str
    package: str
    executable: str
    module: str
    node_class: str

    def load_class(self):
        return getattr(importlib.import_module(self.module), self.node_class)


# The closed loop, in start order: the planner first (its latched plan waits for the others).
NODES: tuple[MissionNode, ...] = (
    MissionNode('planner_node', 'auv_planner', 'planner_node', 'auv_planner.node', 'PlannerNode'),
    MissionNode('controller_node', 'auv_controller', 'controller_node', 'auv_controller.node', 'ControllerNode'),
    MissionNode('sim_node', 'auv_sim', 'sim_node', 'auv_sim.node', 'SimNode'),
)
# The bag of every contract topic: its own node in a launch; attached to the runner's own node in
# auv-mission (auv_msgs_py.recorder.attach_recorder with this section's topics and storage).
RECORDER = MissionNode('recorder_node', 'auv_msgs_py', 'recorder_node', 'auv_msgs_py.recorder', 'RecorderNode')


# Who publishes each contract topic (auv_msgs_py.topics keys) in the mission: what the recorder must have
# matched before the sim takes its first step (auv_bringup.mission_bag.StartGate), so the bag holds the run
# from its start.
PUBLISHERS: dict[str, tuple[str, ...]] = {
    'odom': ('sim_node',), 'sim_disturbance': ('sim_node',), 'clock': ('sim_node',), 'sim_end': ('sim_node',),
    'wrench': ('controller_node',), 'disturbance_estimate': ('controller_node',),
    'path': ('planner_node',), 'reference': ('planner_node',), 'twist_ref': ('planner_node',),
    'accel_ref': ('planner_node',), 'pose_ref': ('planner_node',),
    'diagnostics': ('planner_node', 'controller_node', 'sim_node'), 'goal_pose': (),
    'markers': (),          # RViz drawings, not part of the run's data: not awaited
}


def params_file() -> Path:
    """``auv_bringup/config/mission.yaml`` (source tree, or ``share/auv_bringup/config`` when installed)."""
    from auv_msgs_py.paths import config_file
    return config_file('auv_bringup', PARAMS_FILE)


def fixed_parameters(node_name: str) -> dict:
    """The mission's fixed settings for ``node_name`` (its section of :data:`PARAMS_FILE`)."""
    from auv_msgs_py.params import load_defaults
    return load_defaults(params_file(), node_name)


def clock_start() -> float:
    """The sim's first stamp in the mission [s] (``sim_node.clock_start`` of :data:`PARAMS_FILE`)."""
    return float(fixed_parameters('sim_node')['clock_start'])


def _plan_weights(sc, weights) -> list[float]:
    """The planner node's numeric weights: ``'energy'`` becomes the energy weights of the scenario's
    vehicle (what ``auv_planner.planner.plan(weights='energy')`` computes in the batch runner)."""
    if isinstance(weights, str):
        from auv_planner.extremals import energy_weights
        from auv_sim.vehicle import load_vehicle
        return [float(w) for w in energy_weights(load_vehicle(sc.vehicle or None, sc.actuation).model.M,
                                                 sc.actuation)]
    return [float(w) for w in weights]


def scenario_parameters(scenario, out_dir: str | Path) -> dict[str, dict]:
    """What a scenario sets on each node of :data:`NODES`, as typed parameters (name -> value).

    Start and goal go as the scenario gives them (position and roll-pitch-yaw; the nodes build the
    same pose matrices as the batch runner), the controller's settings as
    :func:`auv_controller.settings.settings_from_config` of the run's config
    (:func:`auv_bringup.run_config.controller_config`).  A scenario whose disturbances are a mapping
    writes them to ``<out_dir>/params/disturbances.yaml`` (the sim takes a preset or a file).
    """
    import yaml

    from auv_msgs_py.atomic import atomic_write

    sc = scenario
    if isinstance(sc.disturbances, dict):
        dist_file = Path(out_dir) / 'params' / 'disturbances.yaml'
        atomic_write(dist_file, yaml.safe_dump({'disturbances': sc.disturbances}, sort_keys=False))
        disturbances = str(dist_file.resolve())
    else:
        disturbances = str(sc.disturbances)
    return _scenario_values(sc, disturbances)


def _scenario_values(sc, disturbances: str) -> dict[str, dict]:
    from auv_controller.settings import settings_from_config

    # null steps / integrator: the planner's own choice (node values 0 / 'auto'), as the batch runner calls it
    pl = dict(sc.planner, steps=sc.planner['steps'] or 0, integrator=sc.planner['integrator'] or 'auto')
    d0 = sc.planned_disturbance()          # the node's zeros are calm water, the scenario's 'none'
    return {
        'planner_node': {
            'start_position': sc.start.position, 'start_rpy': sc.start.rpy,
            'goal_position': sc.goal.position, 'goal_rpy': sc.goal.rpy,
            'weights': _plan_weights(sc, pl['weights']), 'actuation': sc.actuation, 'steps': int(pl['steps']),
            'integrator': pl['integrator'], 'time_law': pl['time_law'], 'limit_fraction': float(pl['limit_fraction']),
            'stage': pl['stage'], 'reference_dt': float(sc.control_dt), 'vehicle_file': sc.vehicle,
            'steady_disturbance': [0.0] * 6 if d0 is None else [float(x) for x in d0],
            'terminal_pitch': pl.get('terminal_pitch', 'hold'),
        },
        'controller_node': {
            **settings_from_config(controller_config(sc), origin=f'{sc.source or sc.name}: controller'),
            'actuation': sc.actuation, 'model_scale': float(sc.model_scale),
            'model_seed': -1 if sc.model_seed is None else int(sc.model_seed), 'vehicle_file': sc.vehicle,
        },
        'sim_node': {
            'dt': float(sc.plant_dt), 'steps_per_command': int(sc.control_ratio), 'duration': float(sc.duration),
            'actuation': sc.actuation, 'disturbances': disturbances, 'seed': int(sc.seed),
            'initial_position': sc.start.position, 'initial_rpy': sc.start.rpy, 'vehicle_file': sc.vehicle,
        },
    }


# The scenario field behind each node parameter a scenario sets (errors name the scenario's own words);
# a controller parameter not listed is the scenario's controller.<name>.
_SCENARIO_FIELDS = {
    'sim_node': {'dt': 'plant_dt', 'steps_per_command': 'control_dt / plant_dt', 'duration': 'duration',
                 'seed': 'seed', 'initial_position': 'start.xyz', 'initial_rpy': 'start.rpy_deg',
                 'disturbances': 'disturbances', 'actuation': 'actuation', 'vehicle_file': 'vehicle'},
    'planner_node': {'start_position': 'start.xyz', 'start_rpy': 'start.rpy_deg', 'goal_position': 'goal.xyz',
                     'goal_rpy': 'goal.rpy_deg', 'weights': 'planner.weights', 'steps': 'planner.steps',
                     'integrator': 'planner.integrator', 'time_law': 'planner.time_law',
                     'limit_fraction': 'planner.limit_fraction', 'stage': 'planner.stage', 'reference_dt': 'control_dt',
                     'steady_disturbance': 'planner.steady_disturbance', 'terminal_pitch': 'planner.terminal_pitch',
                     'actuation': 'actuation', 'vehicle_file': 'vehicle'},
    'controller_node': {'model_scale': 'model.scale', 'model_seed': 'model.seed', 'dt': 'control_dt',
                        'actuation': 'actuation', 'vehicle_file': 'vehicle'},
}


def check_scenario(scenario) -> None:
    """Check a scenario against the declared parameters of the nodes it configures (their ``PARAMS``
    specs: type, range, length, choices): the one validation of a scenario, which ``scenario_from_dict``
    runs for every mode (batch, one process, processes, the launch file), so nothing the nodes would
    refuse at start is accepted by the batch loop.  Raises ``ScenarioError`` naming the scenario field,
    the value and the node's reason."""
    from auv_controller.core import ConfigError
    from auv_msgs_py.params import ParameterError, validate_value

    sc = scenario
    origin = sc.source or sc.name
    try:
        values = _scenario_values(sc, 'scenario-mapping' if isinstance(sc.disturbances, dict) else sc.disturbances)
    except ConfigError as exc:
        raise ScenarioError(str(exc)) from None
    for node in NODES:
        specs = {s.name: s for s in importlib.import_module(node.module).PARAMS}
        for name, value in values[node.name].items():
            try:
                validate_value(specs[name], value)
            except ParameterError as exc:
                field = _SCENARIO_FIELDS[node.name].get(name, f'controller.{name}')
                raise ScenarioError(f'{origin}: {field} = {_shown(value)} is refused by {node.name} '
                                    f'({exc})') from None


def _shown(value) -> str:
    if isinstance(value, list):
        return '[' + ', '.join(f'{v:.6g}' if isinstance(v, float) else repr(v) for v in value) + ']'
    return f'{value:.6g}' if isinstance(value, float) else repr(value)


def node_parameters(scenario, out_dir: str | Path, *, real_time_factor: float = 0.0, log_files: bool = False,
                    clock_period: float | None = None) -> dict[str, dict]:
    """Every parameter the mission runners give each node of :data:`NODES` for ``scenario``:
    :func:`fixed_parameters`, then :func:`scenario_parameters`, then the runner's own (history in
    memory, ``real_time_factor``, ``clock_period`` if given, the sim's ``exit_at_end`` off, and with
    ``log_files`` each node's log
    in ``out_dir``: sim and controller ``.npz``, the planner's ``plan.json``, for multi-process runs)."""
    out = Path(out_dir)
    scen = scenario_parameters(scenario, out)
    logs = {name: (str((out / f).resolve()) if log_files else '')
            for name, f in (('sim_node', 'sim_log.npz'), ('controller_node', 'controller_log.npz'),
                            ('planner_node', 'plan.json'))}
    params = {}
    for node in NODES:
        p = dict(fixed_parameters(node.name), **scen[node.name])
        p['log_file'] = logs[node.name]
        if node.name != 'planner_node':
            # the runner reads the whole run: in memory (bounded by the run's duration) or streamed to log_file
            p['keep_history'] = True
            p['history_length'] = float(scenario.duration) + 1.0
        params[node.name] = p
    sim = params['sim_node']
    sim['real_time_factor'] = float(real_time_factor)
    sim['exit_at_end'] = False          # the runner reads the end on sim/end and stops the processes itself
    if clock_period is not None:
        sim['clock_period'] = float(clock_period)
    return params
