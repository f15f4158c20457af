"""Every YAML file of the suite is read by auv_msgs_py.yaml_files: one-line errors naming the file."""

import pytest

from auv_bringup.scenario_fields import ScenarioError
from auv_bringup.scenarios import load_scenario
from auv_controller.core import ConfigError
from auv_controller.settings import default_config
from auv_msgs_py.params import ParameterError as NodeParameterError
from auv_msgs_py.params import load_defaults
from auv_msgs_py.yaml_files import load_yaml, parse_yaml
from auv_sim.disturbances import DisturbanceConfig, DisturbanceConfigError
from auv_sim.remus100 import ParameterError, Remus100Params

READERS = [
    (lambda p: Remus100Params.from_yaml(p), ParameterError),
    (lambda p: DisturbanceConfig.from_yaml(p), DisturbanceConfigError),
    (lambda p: load_scenario(str(p)), ScenarioError),
    (lambda p: default_config(p), ConfigError),
    (lambda p: load_defaults(p, 'node'), NodeParameterError),
]


@pytest.mark.parametrize('read,error', READERS)
@pytest.mark.parametrize('content,needle', [(b'a: [1, 2\n', 'not valid YAML'), (b'a:\xff\xfe\n', 'not a text file')])
def test_bad_files_are_one_line_errors_naming_the_file(tmp_path, read, error, content, needle):
    f = tmp_path / 'bad.yaml'
    f.write_bytes(content)
    with pytest.raises(error, match=needle) as info:
        read(f)
    assert str(f) in str(info.value) and len(str(info.value).splitlines()) == 1


@pytest.mark.parametrize('read,error', READERS)
def test_a_missing_file_is_named(tmp_path, read, error):
    with pytest.raises(error, match='missing.yaml'):
        read(tmp_path / 'missing.yaml')


def test_libyaml_and_pure_python_parsers_agree_on_the_vehicle_file():
    import yaml

    from auv_msgs_py.paths import config_file
    text = config_file('auv_sim', 'remus100.yaml').read_text()
    assert parse_yaml(text) == yaml.safe_load(text)
    assert load_yaml(config_file('auv_sim', 'remus100.yaml'), 'vehicle file') == yaml.safe_load(text)
