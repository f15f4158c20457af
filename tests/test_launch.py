"""``auv_bringup/launch/mission.launch.py`` against the table the mission runners use (auv_bringup.graph).

``launch`` and ``launch_ros`` are not installable here (TOOLCHAIN.md), so the launch file is imported
with stand-ins for them that record what it builds: the declared arguments, and for each
``launch_ros.actions.Node`` its package, executable, name and parameters.  Its nodes must be the
table's (``NODES`` and ``RECORDER``, in that order), each with the table's parameters file
(``auv_bringup/config/mission.yaml``) and, for the closed loop, exactly the scenario's values that
``auv-mission --processes`` gives the same node (``graph.node_parameters`` = the file's section,
then the scenario's values, then what only the runner needs).  :func:`launch_differences` is also
run on altered copies of the launch file, so a check that cannot fail would show.
"""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path

import pytest
import yaml

from auv_bringup import graph
from auv_bringup.scenarios import load_scenario

REPO = Path(__file__).resolve().parents[1]
LAUNCH = REPO / 'src' / 'auv_bringup' / 'launch' / 'mission.launch.py'
# graph.node_parameters adds these
RUNNER_ONLY = {'keep_history', 'history_length', 'log_file', 'real_time_factor', 'exit_at_end'}


class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _LaunchDescription(_Recorded):
    @property
    def entities(self):
        return list(self.args[0]) if self.args else list(self.kwargs.get('initial_entities', []))


class _DeclareLaunchArgument(_Recorded):
    @property
    def name(self):
        return self.args[0] if self.args else self.kwargs['name']


class _OpaqueFunction(_Recorded):
    pass


class _LaunchConfiguration:
    def __init__(self, name, default=None):
        self.name, self.default = name, default

    def perform(self, context):
        return context.launch_configurations[self.name]


class _Node(_Recorded):
    pass


class _RegisterEventHandler(_Recorded):
    pass


class _OnProcessExit(_Recorded):
    pass


class _EmitEvent(_Recorded):
    pass


class _Shutdown(_Recorded):
    pass


def _stub_modules(share: dict[str, Path]) -> dict[str, types.ModuleType]:
    def module(name, **attrs):
        m = types.ModuleType(name)
        m.__dict__.update(attrs)
        return m

    def get_package_share_directory(pkg):
        return str(share[pkg])

    return {
        'launch': module('launch', LaunchDescription=_LaunchDescription),
        'launch.actions': module('launch.actions', DeclareLaunchArgument=_DeclareLaunchArgument,
                                 OpaqueFunction=_OpaqueFunction, RegisterEventHandler=_RegisterEventHandler,
                                 EmitEvent=_EmitEvent),
        'launch.event_handlers': module('launch.event_handlers', OnProcessExit=_OnProcessExit),
        'launch.events': module('launch.events', Shutdown=_Shutdown),
        'launch.substitutions': module('launch.substitutions', LaunchConfiguration=_LaunchConfiguration),
        'launch_ros': module('launch_ros'),
        'launch_ros.actions': module('launch_ros.actions', Node=_Node),
        'ament_index_python': module('ament_index_python'),
        'ament_index_python.packages': module('ament_index_python.packages',
                                              get_package_share_directory=get_package_share_directory),
    }


def evaluate_launch(path: Path, arguments: dict[str, str], monkeypatch, entities: list | None = None
                    ) -> tuple[dict, list[_Node]]:
    """Import ``path`` with the stand-ins; return (declared arguments by name, the nodes it launches); every
    entity it launches is appended to ``entities`` if given."""
    share = {'auv_bringup': REPO / 'src' / 'auv_bringup'}      # share/auv_bringup/config = the source config
    for name, mod in _stub_modules(share).items():
        monkeypatch.setitem(sys.modules, name, mod)
    spec = importlib.util.spec_from_file_location('mission_launch_under_test', path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    ld = mod.generate_launch_description()
    declared = {e.name: e for e in ld.entities if isinstance(e, _DeclareLaunchArgument)}
    values = {name: arg.kwargs.get('default_value') for name, arg in declared.items()}
    values.update(arguments)
    context = types.SimpleNamespace(launch_configurations=values)
    nodes, launched = [], []
    for entity in ld.entities:
        if isinstance(entity, _OpaqueFunction):
            launched.extend(entity.kwargs['function'](context))
        else:
            launched.append(entity)
    nodes = [e for e in launched if isinstance(e, _Node)]
    if entities is not None:
        entities.extend(launched)
    return declared, nodes


def launch_differences(path: Path, scenario: str, tmp_path: Path, monkeypatch) -> list[str]:
    """What differs between the launch file and the runners' table for ``scenario`` (empty: nothing)."""
    declared, nodes = evaluate_launch(path, {'scenario': scenario}, monkeypatch)
    problems = []
    if 'scenario' not in declared:
        problems.append('no scenario launch argument')
    table = list(graph.NODES) + [graph.RECORDER]
    got = [(n.kwargs.get('package'), n.kwargs.get('executable'), n.kwargs.get('name')) for n in nodes]
    want = [(e.package, e.executable, e.name) for e in table]
    if got != want:
        problems.append(f'nodes {got} != the table {want}')
    sc = load_scenario(scenario)
    runner = graph.node_parameters(sc, tmp_path)
    mission_file = graph.params_file().resolve()
    for node in nodes:
        name = node.kwargs.get('name')
        params = list(node.kwargs.get('parameters', []))
        files = [Path(p).resolve() for p in params if isinstance(p, str)]
        dicts = [p for p in params if isinstance(p, dict)]
        if files != [mission_file]:
            problems.append(f'{name}: parameter files {files} != [{mission_file}]')
        launched = {k: v for d in dicts for k, v in d.items()}
        if name in runner:
            # what the node ends up with: the file's section, then the launch file's values
            effective = {k: v for k, v in {**graph.fixed_parameters(name), **launched}.items() if k not in RUNNER_ONLY}
            expected = {k: v for k, v in runner[name].items() if k not in RUNNER_ONLY}
            if effective != expected:
                diff = sorted(k for k in set(effective) | set(expected) if effective.get(k) != expected.get(k))
                problems.append(f'{name}: launch parameters differ from the runner\'s in {diff}')
    return problems


def test_mission_yaml_is_consistent():
    sim, planner = graph.fixed_parameters('sim_node'), graph.fixed_parameters('planner_node')
    assert planner['start_time'] == sim['clock_start']            # the plan starts with the sim's first stamp
    assert planner['reference_rate'] == pytest.approx(1.0 / sim['clock_period'])
    for node in list(graph.NODES) + [graph.RECORDER]:
        assert graph.fixed_parameters(node.name)['use_sim_time'] is True, node.name


@pytest.mark.parametrize('scenario', ['paper', 'paper-full', 'turn-dive'])
def test_the_launch_file_launches_the_runners_table(scenario, tmp_path, monkeypatch):
    assert launch_differences(LAUNCH, scenario, tmp_path, monkeypatch) == []


def test_the_launch_file_declares_its_arguments(monkeypatch):
    from auv_bringup.scenarios import list_scenarios
    declared, _ = evaluate_launch(LAUNCH, {}, monkeypatch)
    assert declared['scenario'].kwargs['default_value'] == 'paper'
    assert declared['scenario'].kwargs.get('description') and 'bag' in declared
    described = declared['scenario'].kwargs['description']
    names = list_scenarios()
    assert len(names) >= 8 and all(name in described for name in names), described     # every scenario


def _launch_exits(entities) -> list:
    """The OnProcessExit handlers the launch registers: (target node, the events emitted on exit)."""
    out = []
    for e in entities:
        if isinstance(e, _RegisterEventHandler):
            handler = e.args[0] if e.args else e.kwargs['event_handler']
            if isinstance(handler, _OnProcessExit):
                out.append((handler.kwargs['target_action'], handler.kwargs['on_exit']))
    return out


def test_the_launch_ends_when_the_sim_exits(monkeypatch):
    # the sim exits at the end of a run with a duration (exit_at_end): the launch shuts down with it
    entities = []
    _, nodes = evaluate_launch(LAUNCH, {'scenario': 'paper'}, monkeypatch, entities)
    exits = _launch_exits(entities)
    assert len(exits) == 1, exits
    target, on_exit = exits[0]
    assert isinstance(target, _Node) and target.kwargs['name'] == 'sim_node' and target in nodes
    assert [type(a) for a in on_exit] == [_EmitEvent] and isinstance(on_exit[0].kwargs['event'], _Shutdown)
    from auv_msgs_py.params import load_defaults
    from auv_msgs_py.paths import config_file
    sim_defaults = load_defaults(config_file('auv_sim', 'sim_node.yaml'), 'sim_node')
    assert sim_defaults['exit_at_end'] is True and 'exit_at_end' not in graph.fixed_parameters('sim_node')
    # ... and the check sees a launch without the handler
    altered = LAUNCH.read_text().replace('RegisterEventHandler(OnProcessExit(target_action=sim', 'RegisterEventHandler('
                                         'OnProcessExit(target_action=None')
    entities = []
    evaluate_launch_text(altered, monkeypatch, entities)
    assert _launch_exits(entities)[0][0] is None


def evaluate_launch_text(text: str, monkeypatch, entities: list, tmp=None):
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / 'altered.launch.py'
        path.write_text(text)
        return evaluate_launch(path, {'scenario': 'paper'}, monkeypatch, entities)


def test_the_launch_leaves_no_folder_behind_for_a_preset_scenario(monkeypatch, tmp_path):
    import tempfile
    made = []
    real = tempfile.mkdtemp
    monkeypatch.setattr(tempfile, 'mkdtemp', lambda *a, **k: made.append(real(dir=tmp_path, **k)) or made[-1])
    evaluate_launch(LAUNCH, {'scenario': 'paper'}, monkeypatch)
    assert made == []                                        # `ros2 launch` left an empty /tmp/auv_mission_*
    scenario = tmp_path / 'mapping.yaml'
    sc = yaml.safe_load((REPO / 'src' / 'auv_bringup' / 'config' / 'scenarios' / 'paper.yaml').read_text())
    sc['scenario']['disturbances'] = {'constant': {'value': [0.0, 1.0, 2.0, 0.0, 0.0, 0.0]}}
    scenario.write_text(yaml.safe_dump(sc))
    _, nodes = evaluate_launch(LAUNCH, {'scenario': str(scenario)}, monkeypatch)
    assert len(made) == 1 and (Path(made[0]) / 'params' / 'disturbances.yaml').is_file()     # needed: the sim's file


@pytest.mark.parametrize('change,needle', [
    (("        Node(package='auv_msgs_py', executable='recorder_node', name='recorder_node', output='screen',\n"
      "             parameters=[mission, {'output': bag}]),\n", ''), 'nodes'),
    (("executable='sim_node', name='sim_node'", "executable='sim_node', name='simulator'"), 'nodes'),
    (("parameters=[mission, values['controller_node']]", "parameters=[values['controller_node']]"),
     'controller_node: parameter files'),
    (("parameters=[mission, values['sim_node']]", "parameters=[mission, dict(values['sim_node'], seed=7)]"),
     "sim_node: launch parameters differ from the runner's in ['seed']"),
])
def test_the_check_fails_on_a_node_or_parameter_file_that_differs(change, needle, tmp_path, monkeypatch):
    old, new = change
    text = LAUNCH.read_text()
    assert old in text
    altered = tmp_path / 'altered.launch.py'
    altered.write_text(text.replace(old, new))
    problems = launch_differences(altered, 'paper', tmp_path, monkeypatch)
    assert any(needle in p for p in problems), problems


def test_the_table_is_what_ros2_run_and_python_m_start():
    from test_packaging import console_scripts
    for node in list(graph.NODES) + [graph.RECORDER]:
        assert node.executable in console_scripts(REPO / 'src' / node.package / 'setup.py'), node
        module = importlib.import_module(node.module)
        assert callable(getattr(module, 'main', None)) and node.load_class().__name__ == node.node_class
    installed = (REPO / 'src' / 'auv_bringup' / 'setup.py').read_text()
    assert "glob('launch/*.launch.py')" in installed            # installed to share/auv_bringup/launch
