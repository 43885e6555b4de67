"""attitude_node parameters at run time, and the colcon / ``ros2 run`` install contract."""

import os
from pathlib import Path
import shutil
import subprocess
import sys

from bag_factory import quaternion as bag_quaternion, write_bag
from helpers import tool
import numpy as np
import pytest
from quat_tools import core
from quat_tools.parameters import (offline_settings, ParameterError, PARAMETERS,
                                   parse_assignment)
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, SetParameters
from ros_harness import BIN, q_of, quaternion_msg, ROOT, ros_env

pytestmark = pytest.mark.ros
SEC = 10**9


def call(client, service_type, name, request):
    cli = client.node.create_client(service_type, name)
    client.spin_until(cli.service_is_ready, what=name)
    future = cli.call_async(request)
    client.spin_until(future.done, what=f'{name} response')
    return future.result()


def set_params(client, node, **values):
    request = SetParameters.Request()
    for name, value in values.items():
        v = ParameterValue()
        if isinstance(value, bool):
            v.type, v.bool_value = ParameterType.PARAMETER_BOOL, value
        elif isinstance(value, float):
            v.type, v.double_value = ParameterType.PARAMETER_DOUBLE, value
        elif isinstance(value, list):
            v.type, v.double_array_value = ParameterType.PARAMETER_DOUBLE_ARRAY, value
        else:
            v.type, v.string_value = ParameterType.PARAMETER_STRING, value
        request.parameters.append(Parameter(name=name, value=v))
    return call(client, SetParameters, f'{node.namespace}/attitude_node/set_parameters',
                request).results


def test_invalid_values_are_refused_and_valid_ones_take_effect(start_node, make_client):
    node = start_node()
    c = make_client(node.namespace)
    c.wait_for_node()
    refused = {
        'increment_frame': 'sideways',
        'matrix_order': 'diagonal',
        'imu_mode': 'magic',
        'norm_tolerance': 3.0,
        'imu_max_dt': -1.0,
        'initial_attitude': [0.0, 0.0, 0.0, 0.0],
        'qos_reliability': 'best_effort',
    }
    reasons = {}
    for name, value in refused.items():
        (result,) = set_params(c, node, **{name: value})
        assert not result.successful, name
        reasons[name] = result.reason
    assert 'increment_frame must be one of' in reasons['increment_frame']
    assert 'initial_attitude must be' in reasons['initial_attitude']
    assert 'read-only' in reasons['qos_reliability'] or 'read only' in reasons[
        'qos_reliability'].lower()
    # valid changes take effect without a restart
    step = core.from_axis_angle([1, 0, 0], np.pi / 2)
    yaw = core.from_axis_angle([0, 0, 1], np.pi / 2)
    c.pub['orientation'].publish(quaternion_msg(yaw, ns=SEC))
    c.wait_for('attitude', 1)
    assert all(r.successful for r in set_params(c, node, increment_frame='base',
                                                base_frame='odom', publish_rpy=False))
    c.pub['increment'].publish(quaternion_msg(step, ns=2 * SEC))
    out = c.wait_for('attitude', 2)
    np.testing.assert_allclose(q_of(out[-1]), core.multiply(step, yaw), atol=1e-15)
    assert out[-1].header.frame_id == 'odom'
    # publish_rpy false: the rpy count stays at one while attitude goes on
    c.pub['increment'].publish(quaternion_msg([1, 0, 0, 0], ns=3 * SEC))
    c.wait_for('attitude', 3)
    c.wait_for('attitude_matrix', 3)
    assert len(c.received['rpy']) == 1
    assert node.stop() == 0


def test_parameters_have_the_descriptors_of_the_table(start_node, make_client):
    node = start_node()
    c = make_client(node.namespace, inputs=[], outputs=[])
    names = [p.name for p in PARAMETERS]
    result = call(c, DescribeParameters, f'{node.namespace}/attitude_node/describe_parameters',
                  DescribeParameters.Request(names=names))
    d = {x.name: x for x in result.descriptors}
    assert sorted(d) == sorted(names)
    for p in PARAMETERS:
        assert (d[p.name].description, d[p.name].read_only,
                d[p.name].additional_constraints) == (p.description, p.read_only,
                                                      p.constraints()), p.name
    assert d['norm_tolerance'].additional_constraints == 'in [0, 1]'
    assert d['norm_tolerance'].type == ParameterType.PARAMETER_DOUBLE
    assert d['qos_depth'].read_only and d['qos_history'].read_only
    assert not d['increment_frame'].read_only
    assert "['body', 'base']" in d['increment_frame'].additional_constraints
    assert node.stop() == 0


def test_colcon_build_gives_what_ros2_run_finds(tmp_path, start_node):
    colcon = BIN / 'colcon'
    src = tmp_path / 'ws' / 'src' / 'quat_tools'
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        '.venv', '.git', 'build', 'install', 'log', '__pycache__', '*.egg-info', '.pytest*',
        '.hypothesis'))
    env = ros_env()
    env['PATH'] = f'{BIN}{os.pathsep}{env["PATH"]}'
    build = subprocess.run([str(colcon), 'build', '--packages-select', 'quat_tools'],
                           cwd=tmp_path / 'ws', env=env, capture_output=True, text=True,
                           timeout=600)
    assert build.returncode == 0, build.stdout + build.stderr
    install = tmp_path / 'ws' / 'install'
    exe = install / 'quat_tools' / 'lib' / 'quat_tools' / 'attitude_node'
    assert exe.is_file() and os.access(exe, os.X_OK)
    assert (install / 'quat_tools' / 'share' / 'quat_tools' / 'config' /
            'attitude_node.yaml').is_file()
    # exactly what `ros2 run quat_tools attitude_node` resolves, through the ament index
    env['AMENT_PREFIX_PATH'] = str(install / 'quat_tools')
    find = subprocess.run(
        [sys.executable, '-c', 'from ament_index_python.packages import get_package_prefix;'
         "print(get_package_prefix('quat_tools'))"], env=env, capture_output=True, text=True,
        timeout=60, check=True)
    prefix = Path(find.stdout.strip())
    assert prefix == install / 'quat_tools'
    node = start_node(executable=prefix / 'lib' / 'quat_tools' / 'attitude_node')
    assert node.stop() == 0


def table_reason(text):
    """Return the reason the parameter table gives for refusing name:=value."""
    with pytest.raises(ParameterError) as err:
        offline_settings(dict([parse_assignment(text)]))
    return str(err.value)


@pytest.mark.parametrize('text', [
    'imu_max_dt:=7200', 'imu_max_dt:=0.0', 'time_jump_threshold:=-1', 'time_jump_threshold:=0',
    'norm_tolerance:=1.5', 'increment_frame:=sideways', 'initial_attitude:=[0, 0, 0, 0]',
    'initial_attitude:=[1.0, 0.0]', 'base_frame:=7', 'publish_rpy:=1',
    'mounting_rotation:=[0, 0, 0, 0]', 'gyro_bias:=[1.0, 2.0]', 'input_convention:=nwu'])
def test_the_node_and_the_tool_refuse_the_same_values_with_the_same_reason(
        tmp_path, start_node, text):
    reason = table_reason(text)
    name, value = text.split(':=')
    node = start_node({name: value}, ready=False)
    assert node.proc.wait(30) == 2
    assert f'attitude_node: invalid parameters: {reason}' in node.log
    assert 'Traceback' not in node.log
    bag = write_bag(tmp_path / 'in', [('/orientation', 1, bag_quaternion([1, 0, 0, 0], 1))])
    run = tool('process', bag, tmp_path / 'out', '-p', text)
    assert run.returncode == 2
    assert run.stderr == f'attitude_tool: error: invalid parameter: {reason}\n'
    assert not (tmp_path / 'out').exists()


@pytest.mark.parametrize('text', ['imu_max_dt:=3600', 'imu_max_dt:=1', 'norm_tolerance:=0',
                                  'time_jump_threshold:=1e9', 'initial_attitude:=[0, 0, 0, 2]'])
def test_the_node_and_the_tool_accept_the_same_boundary_values(tmp_path, start_node, text):
    name, value = text.split(':=')
    node = start_node({name: value})
    assert 'parameters' not in node.log.split('ready:')[0]
    assert node.stop() == 0
    bag = write_bag(tmp_path / 'in', [('/orientation', 1, bag_quaternion([1, 0, 0, 0], 1))])
    run = tool('process', bag, tmp_path / 'out', '-p', text)
    assert run.returncode == 0, run.stderr


def test_arguments_rcl_cannot_parse_are_one_line_for_node_and_tool(tmp_path, start_node):
    text = 'mounting_rotation:=[0.7071068, 0, 0, 0.7071068]'       # ints among floats
    node = start_node({'mounting_rotation': text.split(':=')[1]}, ready=False)
    assert node.proc.wait(30) == 2
    assert 'attitude_node: invalid arguments: ' in node.log
    assert 'Sequence should be of same type' in node.log and 'Traceback' not in node.log
    bag = write_bag(tmp_path / 'in', [('/orientation', 1, bag_quaternion([1, 0, 0, 0], 1))])
    run = tool('process', bag, tmp_path / 'out', '-p', text)
    assert run.returncode == 2 and 'must be of one type' in run.stderr
    assert 'Traceback' not in run.stderr


@pytest.mark.parametrize('args, unknown', [
    (['--bogus'], '--bogus'),
    # rcl takes publish_tf:=true for a remap rule of the old syntax (and warns so)
    (['--ros-arg', '-p', 'publish_tf:=true'], '--ros-arg -p'),
    (['extra', '--ros-args', '-r', '__ns:=/unknown_args'], 'extra')])
def test_arguments_that_are_not_ros_arguments_are_refused_in_one_line(args, unknown):
    # the node takes no arguments of its own: a mistyped --ros-args must not start it
    # with its parameters silently unread
    run = subprocess.run([str(BIN / 'attitude_node'), *args], env=ros_env(), cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2, run.stdout + run.stderr
    ours = [line for line in run.stderr.splitlines() if not line.startswith('[WARN] [')]
    assert ours == [f'attitude_node: unrecognized arguments: {unknown} (it takes none of '
                    'its own: parameters and remappings go after --ros-args)']
    assert 'ready:' not in run.stdout


def test_run_time_refusals_give_the_tables_reason(start_node, make_client):
    node = start_node()
    c = make_client(node.namespace, inputs=[], outputs=[])
    for name, value, text in (('imu_max_dt', 7200.0, 'imu_max_dt:=7200.0'),
                              ('time_jump_threshold', 0.0, 'time_jump_threshold:=0.0'),
                              ('increment_frame', 'up', 'increment_frame:=up'),
                              ('mounting_rotation', [0.0, 0.0, 0.0, 0.0],
                               'mounting_rotation:=[0.0, 0.0, 0.0, 0.0]'),
                              ('mounting_rotation', [float('nan'), 1.0, 0.0, 0.0],
                               'mounting_rotation:=[.nan, 1.0, 0.0, 0.0]'),
                              ('gyro_bias', [0.1, 0.2], 'gyro_bias:=[0.1, 0.2]'),
                              ('bias_capture_duration', -1.0, 'bias_capture_duration:=-1.0')):
        (result,) = set_params(c, node, **{name: value})
        assert not result.successful and result.reason == table_reason(text)
    assert node.stop() == 0
