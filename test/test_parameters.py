"""The parameter table: one definition, its checks at their exact boundaries, the yaml file."""

import math
import pickle

from helpers import ROOT
import pytest
from quat_tools import parameters
from quat_tools.parameters import (BY_NAME, offline_settings, ParameterError, PARAMETERS,
                                   parse_assignment, Settings)
import yaml


def test_the_params_file_is_the_table():
    text = (ROOT / 'config' / 'attitude_node.yaml').read_text()
    assert text == parameters.yaml_text(), (
        'config/attitude_node.yaml differs from the table: '
        'python -m quat_tools.parameters > config/attitude_node.yaml')
    loaded = yaml.safe_load(text)['/**']['ros__parameters']
    assert list(loaded) == [p.name for p in PARAMETERS]
    for p in PARAMETERS:
        value = loaded[p.name]
        assert (tuple(value) if isinstance(value, list) else value) == p.default, p.name
        assert type(value) is (list if p.kind == 'double_array' else type(p.default)), p.name


def test_every_default_passes_its_own_check():
    for p in PARAMETERS:
        assert p.check(p.default) == p.default, p.name
        assert p.description and p.used_by in ('engine', 'outputs', 'node', 'services')


# (name, value, accepted): each range at and just beyond both of its ends
BOUNDARIES = [
    ('norm_tolerance', 0.0, True), ('norm_tolerance', 1.0, True),
    ('norm_tolerance', -1e-300, False), ('norm_tolerance', math.nextafter(1.0, 2.0), False),
    ('matrix_tolerance', 0.0, True), ('matrix_tolerance', 1.0, True),
    ('matrix_tolerance', math.nextafter(1.0, 2.0), False),
    ('imu_max_dt', 0.0, False), ('imu_max_dt', 5e-324, True), ('imu_max_dt', 3600.0, True),
    ('imu_max_dt', math.nextafter(3600.0, 4000.0), False), ('imu_max_dt', 7200, False),
    ('time_jump_threshold', 0.0, False), ('time_jump_threshold', -1.0, False),
    ('time_jump_threshold', 5e-324, True), ('time_jump_threshold', 1e9, True),
    ('time_jump_threshold', math.inf, False), ('time_jump_threshold', math.nan, False),
    ('qos_depth', 0, False), ('qos_depth', 1, True), ('qos_depth', 1_000_000, True),
    ('qos_depth', 1_000_001, False), ('qos_depth', 2.0, False),
    ('imu_max_dt', 1, True),                      # an integer for a double: as -p gives it
    ('imu_max_dt', True, False), ('publish_rpy', 1, False), ('base_frame', 7, False),
    ('increment_frame', 'base', True), ('increment_frame', 'Base', False),
    ('initial_attitude', [0, 0, 0, 1], True), ('initial_attitude', [0.0] * 4, False),
    ('initial_attitude', [1.0, 0.0, 0.0], False), ('initial_attitude', [math.nan, 1, 0, 0],
                                                   False),
    ('initial_attitude', 'identity', False), ('initial_attitude', None, False),
    ('mounting_rotation', [0, 0, 0, 1], True), ('mounting_rotation', [0, 0, 0, 0], False),
    ('gyro_bias', [0, 0, 0], True), ('gyro_bias', [0.01, -0.02, 0.0], True),
    ('gyro_bias', [0.0, 0.0], False), ('gyro_bias', [math.inf, 0, 0], False),
    ('input_convention', 'ned_frd', True), ('input_convention', 'ned', False),
    ('tare_mode', 'full', True), ('tare_mode', 'roll', False),
    ('bias_capture_duration', 0.0, False), ('bias_capture_duration', 5e-324, True),
    ('bias_capture_duration', 3600.0, True), ('bias_capture_duration', -2.0, False),
    ('bias_capture_max_std', 0.0, False), ('bias_capture_max_std', 100.0, True),
    ('bias_capture_max_std', math.nextafter(100.0, 200.0), False),
]


@pytest.mark.parametrize('name, value, accepted', BOUNDARIES)
def test_each_check_at_its_boundary(name, value, accepted):
    if accepted:
        assert Settings(**{name: value}).as_dict()[name] == BY_NAME[name].check(value)
    else:
        with pytest.raises(ParameterError, match=f'^{name} must be') as err:
            Settings(**{name: value})
        assert err.value.name == name


def test_numbers_are_floats_and_arrays_tuples():
    s = Settings(imu_max_dt=2, initial_attitude=[0, 0, 0, 1])
    assert type(s.imu_max_dt) is float and s.initial_attitude == (0.0, 0.0, 0.0, 1.0)


def test_settings_are_immutable_and_replace_checks():
    s = Settings()
    with pytest.raises(AttributeError):
        s.imu_max_dt = 3.0
    assert s.replace(imu_max_dt=3).imu_max_dt == 3.0 and s.imu_max_dt == 1.0
    with pytest.raises(ParameterError, match='imu_max_dt must be finite and in'):
        s.replace(imu_max_dt=-1)
    with pytest.raises(ParameterError, match="unknown parameter 'imu_max_td'"):
        Settings(imu_max_td=1.0)


def test_every_parameter_reads_as_an_attribute_and_none_hides_a_method():
    s = Settings(publish_tf=True, imu_max_dt=2)
    assert {p.name: getattr(s, p.name) for p in PARAMETERS} == s.as_dict()
    assert s.publish_tf is True and s.imu_max_dt == 2.0
    assert not [p.name for p in PARAMETERS if hasattr(Settings, p.name)]
    with pytest.raises(AttributeError):
        s.imu_max_td
    assert pickle.loads(pickle.dumps(s)) == s


def test_offline_refuses_the_node_only_parameters_by_name():
    assert offline_settings({'publish_rpy': False}).publish_rpy is False
    with pytest.raises(ParameterError, match='qos_depth is a parameter of the live node'):
        offline_settings({'qos_depth': 10})


@pytest.mark.parametrize('text, expected', [
    ('publish_rpy:=false', ('publish_rpy', False)), ('publish_rpy:=True', ('publish_rpy', True)),
    ('imu_max_dt:=2', ('imu_max_dt', 2)), ('imu_max_dt:=2.5', ('imu_max_dt', 2.5)),
    ('matrix_tolerance:=1e-3', ('matrix_tolerance', 1e-3)),
    ('imu_max_dt:=-.5', ('imu_max_dt', -0.5)),
    ('initial_attitude:=[0, 0, 0, 1]', ('initial_attitude', [0, 0, 0, 1])),
    ('initial_attitude:=[]', ('initial_attitude', [])),
    ('base_frame:=odom', ('base_frame', 'odom')), ("base_frame:='7'", ('base_frame', '7')),
    ('base_frame:=7', ('base_frame', 7)),          # as rcl: 7 is an integer, then refused
    ('time_jump_threshold:=.inf', ('time_jump_threshold', math.inf)),
])
def test_command_line_values_parse_as_the_node_reads_them(text, expected):
    assert parse_assignment(text) == expected


def test_a_list_of_mixed_types_is_refused_as_rcl_refuses_it():
    with pytest.raises(ParameterError, match='the values of a list must be of one type'):
        parse_assignment('mounting_rotation:=[0.7071068, 0, 0, 0.7071068]')
    assert parse_assignment('mounting_rotation:=[0.5, 0.0, 0.0, 0.5]')[1] == [0.5, 0, 0, 0.5]


def test_an_assignment_without_the_operator_is_refused():
    with pytest.raises(ParameterError, match='expected name:=value'):
        parse_assignment('imu_max_dt=2')
