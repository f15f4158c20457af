"""auv_controller.settings: the controller's settings as typed parameters, one table.

The table, the defaults in controller_node.yaml and the code defaults (ControllerConfig's fields,
the guidance laws' keyword defaults) agree; a scenario's settings reach the node as typed
parameters once and come back as the batch runner's config; overrides take either vocabulary.
"""

import dataclasses
import inspect

import numpy as np
import pytest

from auv_controller import guidance
from auv_controller.core import ConfigError, ControllerConfig
from auv_controller.node import PARAMS
from auv_controller.settings import (
    SETTING_NAMES,
    SETTINGS,
    as_config_overrides,
    config_from_settings,
    default_config,
    default_settings,
    law_prefix,
    settings_from_config,
)
from auv_msgs_py.params import load_defaults
from auv_msgs_py.paths import config_file

LAWS = {'los': guidance.UnderactuatedLOS, 'pose-full': guidance.FullPoseFeedback}
CORE_SUPPLIED = {'dt'}          # keyword arguments the core passes itself (ControllerCore: los gets dt)


def test_every_setting_is_a_declared_node_parameter_with_a_yaml_default_and_nothing_else():
    node_names = [s.name for s in PARAMS]
    assert len(node_names) == len(set(node_names))
    assert set(SETTING_NAMES) <= set(node_names)
    yaml_defaults = load_defaults(config_file('auv_controller', 'controller_node.yaml'), 'controller_node')
    assert set(yaml_defaults) - {'use_sim_time'} == set(node_names)
    for spec in SETTINGS:
        assert spec.description and spec.kind in ('double', 'double_array', 'bool', 'string'), spec.name
        if spec.kind in ('double', 'double_array'):
            assert spec.low is not None and spec.high is not None, spec.name
    assert [s.name for s in SETTINGS if s.read_only] == ['dt']


def test_gains_are_per_axis_double_arrays():
    by = {s.name: s for s in SETTINGS}
    assert by['k3'].kind == by['K0'].kind == 'double_array' and by['k3'].length == by['K0'].length == 6


def test_every_guidance_keyword_has_a_setting_and_the_defaults_agree():
    """A guidance law's keyword argument without a setting (or a setting the law does not take) fails
    here: adding a setting is its table line plus its YAML default."""
    yaml_values = default_settings()
    for law, cls in LAWS.items():
        sig = inspect.signature(cls)
        keywords = {k: p.default for k, p in sig.parameters.items() if k not in CORE_SUPPLIED}
        names = {n.split('.', 1)[1] for n in SETTING_NAMES if n.startswith(law_prefix(law) + '.')}
        assert names == set(keywords), law
        for key, default in keywords.items():
            assert yaml_values[f'{law_prefix(law)}.{key}'] == default, (law, key)


def test_every_station_keeping_keyword_has_a_setting_and_the_defaults_agree():
    from auv_controller.settings import STATION_PREFIX
    from auv_controller.station_keeping import StationKeeping
    yaml_values = default_settings()
    sig = inspect.signature(StationKeeping)
    keywords = {k: p.default for k, p in sig.parameters.items()
                if k not in ('model', 'limits', 'dt', 'los_params')}           # the core supplies these
    names = {n.split('.', 1)[1] for n in SETTING_NAMES if n.startswith(STATION_PREFIX + '.')}
    assert names == set(keywords)
    for key, default in keywords.items():
        assert yaml_values[f'{STATION_PREFIX}.{key}'] == default, key
    cfg = config_from_settings(yaml_values)
    assert cfg.station_params == {k: yaml_values[f'{STATION_PREFIX}.{k}'] for k in keywords}
    assert as_config_overrides({'station.yaw_rate': 0.1}) == {'station_params': {'yaw_rate': 0.1}}
    assert settings_from_config(ControllerConfig(station_params={'yaw_rate': 0.1}))['station.yaw_rate'] == 0.1
    with pytest.raises(ConfigError, match='station_params.k_z'):
        settings_from_config(ControllerConfig(station_params={'k_z': 1.0}))


def test_controller_config_code_defaults_agree_with_the_yaml():
    code, shipped = ControllerConfig(), default_config()
    for f in dataclasses.fields(ControllerConfig):
        if f.name in ('guidance_params', 'station_params'):
            continue                                        # {} = the laws' own defaults (tests above)
        a, b = getattr(code, f.name), getattr(shipped, f.name)
        if f.name in ('k3', 'K0'):
            assert np.array_equal(np.broadcast_to(np.asarray(a, float), (6,)), np.asarray(b, float)), f.name
        else:
            assert a == b, f.name
    assert settings_from_config(code) == settings_from_config(shipped)


def test_parameters_and_config_round_trip():
    values = default_settings()
    cfg = config_from_settings(values)
    assert settings_from_config(cfg) == values
    changed = cfg.merged(as_config_overrides({'k3': 25.0, 'los.lookahead': 2.0, 'K0': [1, 2, 3, 4, 5, 6]}))
    p = settings_from_config(changed)
    assert p['k3'] == [25.0] * 6 and p['los.lookahead'] == 2.0 and p['K0'] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    back = config_from_settings(p)
    assert back.guidance_params['los']['lookahead'] == 2.0 and back.k3 == [25.0] * 6


def test_overrides_take_either_vocabulary():
    a = as_config_overrides({'los.lookahead': 2.0, 'pose_full.k_p': 0.3, 'observer': False})
    b = as_config_overrides({'guidance_params': {'los': {'lookahead': 2.0}, 'pose-full': {'k_p': 0.3}},
                             'observer': False})
    assert a == b
    with pytest.raises(ConfigError, match='los.look_ahead'):
        as_config_overrides({'los.look_ahead': 2.0})


def test_what_has_no_parameter_is_a_named_error():
    cfg = default_config()
    with pytest.raises(ConfigError, match='guidance_params.los.gain'):
        settings_from_config(cfg.merged({'guidance_params': {'los': {'gain': 1.0}}}))
    full = np.diag([1.0, 2, 3, 4, 5, 6])
    full[0, 1] = full[1, 0] = 0.5
    with pytest.raises(ConfigError, match='K0'):
        settings_from_config(cfg.merged({'K0': full.tolist()}))


def test_scenario_settings_reach_the_node_as_typed_parameters_once(tmp_path):
    """The mission's controller parameters are the batch runner's config, and the planner's and the
    sim's start and goal parameters give the batch runner's pose matrices bit for bit."""
    from auv_bringup.graph import node_parameters
    from auv_bringup.run_config import controller_config
    from auv_bringup.scenarios import list_scenarios, load_scenario, scenario_from_dict
    from auv_msgs_py import se3

    def pose(xyz, rpy):
        return se3.make_pose(se3.rpy_to_rotmat(np.array(rpy)), np.array(xyz))

    odd = load_scenario('paper').to_dict()
    odd.update(name='odd', controller={'K0': 3.0, 'los.hold_mode': 'shuttle'},
               start={'xyz': [1.0, -2.0, 0.5], 'rpy_deg': [3.3, -7.1, 123.4]},
               goal={'xyz': [20.0, 3.0, 1.0], 'rpy_deg': [0.1, 10.0, -170.3]})
    for sc in [load_scenario(n) for n in list_scenarios()] + [scenario_from_dict(odd)]:
        params = node_parameters(sc, tmp_path)
        ctl = params['controller_node']
        assert all(isinstance(v, (bool, int, float, str, list)) for v in ctl.values())
        assert config_from_settings(ctl) == config_from_settings(settings_from_config(controller_config(sc)))
        pl, sim = params['planner_node'], params['sim_node']
        assert np.array_equal(pose(pl['start_position'], pl['start_rpy']), sc.g0), sc.name
        assert np.array_equal(pose(pl['goal_position'], pl['goal_rpy']), sc.gd), sc.name
        assert np.array_equal(pose(sim['initial_position'], sim['initial_rpy']), sc.g0), sc.name
    assert ctl['K0'] == [3.0] * 6 and ctl['los.hold_mode'] == 'shuttle'


@pytest.mark.parametrize('rate', [-1.0, -0.25, 0.0, 0.25, 1.0])
def test_station_yaw_rate_takes_both_turn_directions_up_to_one_rad_per_s(rate):
    """The heading may turn either way (the sign is the direction, StationKeeping's docstring); beyond
    1 rad/s is refused by name."""
    from auv_controller.core import ControllerCore
    from auv_sim.vehicle import load_vehicle
    cfg = ControllerConfig(station_params={'yaw_rate': rate})
    assert settings_from_config(cfg)['station.yaw_rate'] == rate
    back = config_from_settings(settings_from_config(cfg))
    veh = load_vehicle(None, 'underactuated')
    traj = type('Hold', (), {'T_f': 0.0, 'sample': lambda self, t: (np.eye(4), np.zeros(6), np.zeros(6))})()
    core = ControllerCore(traj, veh.model, veh.limits, back, actuation='underactuated')
    assert core.station.yaw_rate == rate and core.station.spin == rate


@pytest.mark.parametrize('rate', [-1.01, 1.01])
def test_station_yaw_rate_beyond_one_rad_per_s_is_refused(rate):
    with pytest.raises(ConfigError, match=r'station\.yaw_rate'):
        settings_from_config(ControllerConfig(station_params={'yaw_rate': rate}))


@pytest.mark.parametrize('name', ['los.psi_max', 'los.theta_max', 'los.trim_max', 'los.trim_reverse_max'])
def test_angle_settings_stop_short_of_a_right_angle(name):
    """pi/2 itself is refused (the crab bound tan(psi_max) and the LOS angles degenerate there); the float
    just below it is taken."""
    import math
    law, key = name.split('.')
    below = math.nextafter(math.pi / 2, 0.0)
    cfg = ControllerConfig(guidance_params={law: {key: below}})
    assert settings_from_config(cfg)[name] == below
    with pytest.raises(ConfigError, match=rf'{name}: must be below pi/2 \(got {math.pi / 2!r}\)'):
        settings_from_config(ControllerConfig(guidance_params={law: {key: math.pi / 2}}))


def test_an_observer_gain_of_zero_on_any_axis_is_refused():
    """K0 > 0 per axis (open at 0: a zero bandwidth never estimates that axis); the smallest positive gain is taken."""
    import math
    tiny = [math.ulp(0.0)] * 6
    assert settings_from_config(ControllerConfig(K0=tiny))['K0'] == tiny
    with pytest.raises(ConfigError, match=r'K0\[5\]: 0.0 must be above 0.0'):
        settings_from_config(ControllerConfig(K0=[5.0, 5.0, 5.0, 5.0, 5.0, 0.0]))


def test_station_blend_time_zero_switches_at_once():
    """0 is valid (no blend: the hold's reference at once), as every 'seconds >= 0' setting."""
    cfg = ControllerConfig(station_params={'blend_time': 0.0})
    assert settings_from_config(cfg)['station.blend_time'] == 0.0
    with pytest.raises(ConfigError, match=r'station\.blend_time'):
        settings_from_config(ControllerConfig(station_params={'blend_time': -1.0}))
