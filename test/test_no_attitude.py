"""
Runs that give no attitude: one line, exit code 2, nothing left behind, for every command.

Real recordings often hold nothing the tool reads by default (a Nav2 bag with /odom,
/amcl_pose, /tf and /tf_static; evo's tf example bag): every command says what it read,
what gave nothing and why, and the mapping that would help, through the real console
script. A /tf_static is read only under mounting_from_tf (as the node subscribes to it),
and static transforms, vectors and magnetometer samples give no attitude of their own.
"""

import json

from bag_factory import (header, orientation_msg, quaternion, SEC, T, tf_static, vector,
                         write_bag)
from helpers import tool
import numpy as np
import pytest

NAV2 = {'/odom': 'nav_msgs/msg/Odometry', '/tf_static': 'tf2_msgs/msg/TFMessage',
        '/tf': 'tf2_msgs/msg/TFMessage'}


def nav2_bag(path, storage='sqlite3'):
    """Write an Odometry topic, a /tf of other frames and a /tf_static: none read by default."""
    records = [('/tf_static', 1 * SEC, tf_static([('base_link', 'imu_link', (1, 0, 0, 0))]))]
    for k in range(20):
        t = 2 * SEC + k * 10**7
        records.append(('/odom', t, orientation_msg('Odometry', (1, 0, 0, 0), t, 'odom')))
        records.append(('/tf', t, orientation_msg('TFMessage', (1, 0, 0, 0), t, 'map',
                                                  'odom')))
    return write_bag(path, records, storage, types=NAV2)


def magnetometer_bag(path):
    field = T['geometry_msgs/msg/Vector3'](2e-5, 0.0, -4e-5)
    msgs = [T['sensor_msgs/msg/MagneticField'](header=header(SEC + k), magnetic_field=field,
                                               magnetic_field_covariance=np.zeros(9))
            for k in range(5)]
    return write_bag(path, [('/magnetic_field', SEC + k, m) for k, m in enumerate(msgs)])


def rejected_bag(path):
    """Orientations of zero norm, then one of NaN: every one refused."""
    records = [('/orientation', SEC + k, quaternion((0, 0, 0, 0), SEC + k)) for k in range(9)]
    records.append(('/orientation', 2 * SEC, quaternion((np.nan, 0, 0, 1), 2 * SEC)))
    return write_bag(path, records)


COMMANDS = {
    'process': lambda bag, out: ('process', bag, out),
    'export': lambda bag, out: ('export', bag, '-o', out),
    'resample': lambda bag, out: ('resample', bag, out, '--rate', '100'),
    'plot': lambda bag, out: ('plot', bag, '-o', out),
}


def one_line_and_nothing_left(run, out, *words):
    assert run.returncode == 2, (run.stdout, run.stderr)
    assert 'Traceback' not in run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('attitude_tool: error: '), run.stderr
    for word in words:
        assert word in lines[0], lines[0]
    assert not out.exists()
    assert not list(out.parent.glob(f'.{out.name}.partial*'))


@pytest.mark.parametrize('command', COMMANDS)
@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_a_bag_of_only_tf_static_and_other_topics_names_the_mapping(tmp_path, command,
                                                                    storage):
    bag = nav2_bag(tmp_path / 'nav2', storage)
    out = tmp_path / 'out'
    run = tool(*COMMANDS[command](bag, out))
    one_line_and_nothing_left(run, out, 'no message on any input topic',
                              '/tf_static is read with -p mounting_from_tf:=true only',
                              '--orientation-topic /odom')
    # mapped, the same bag runs
    if command == 'process':
        run = tool(*COMMANDS[command](bag, out), '--orientation-topic', '/odom')
        assert run.returncode == 0, run.stderr


def test_info_says_what_process_reads_and_what_would_help(tmp_path):
    run = tool('info', nav2_bag(tmp_path / 'nav2'))
    assert run.returncode == 0, run.stderr
    reads = [line for line in run.stdout.splitlines() if line.startswith('process reads:')]
    assert reads == ['process reads: nothing (/tf_static only with -p mounting_from_tf:=true)'
                     ' - no attitude without a mapping; map a topic to an input, e.g. '
                     '--orientation-topic /odom']
    assert 'its default topic), with -p mounting_from_tf:=true only' in run.stdout
    run = tool('info', magnetometer_bag(tmp_path / 'mag'))
    assert run.stdout.strip().splitlines()[-1] == (
        'process reads: /magnetic_field as magnetic_field - no attitude without a mapping '
        '(see above)')


def test_under_mounting_from_tf_the_static_transforms_alone_give_no_attitude(tmp_path):
    bag = nav2_bag(tmp_path / 'nav2')
    out = tmp_path / 'out'
    run = tool('process', bag, out, '-p', 'mounting_from_tf:=true')
    one_line_and_nothing_left(run, out, 'no input topic that gives an attitude',
                              '/tf_static as tf_static', '--orientation-topic /odom')
    # a --tf-static-topic mapped on purpose without mounting_from_tf says what it needs
    run = tool('process', bag, out, '--tf-static-topic', '/tf_static',
               '--orientation-topic', '/odom')
    one_line_and_nothing_left(run, out, '--tf-static-topic /tf_static',
                              'read with -p mounting_from_tf:=true only')


@pytest.mark.parametrize('command', COMMANDS)
def test_vectors_or_a_magnetometer_alone_give_no_attitude(tmp_path, command):
    bag = write_bag(tmp_path / 'vectors', [('/vector', SEC + k, vector((1, 0, 0), SEC + k))
                                           for k in range(5)])
    out = tmp_path / 'out'
    one_line_and_nothing_left(tool(*COMMANDS[command](bag, out)), out,
                              'no input topic that gives an attitude', '/vector as vector')
    bag = magnetometer_bag(tmp_path / 'mag')
    one_line_and_nothing_left(tool(*COMMANDS[command](bag, out), '-p', 'imu_mode:=fused',
                                   '-p', 'use_magnetometer:=true'), out,
                              '/magnetic_field as magnetic_field')


@pytest.mark.parametrize('command', COMMANDS)
def test_only_rejected_messages_say_why_per_input(tmp_path, command):
    bag = rejected_bag(tmp_path / 'imu')
    out = tmp_path / 'out'
    run = tool(*COMMANDS[command](bag, out))
    one_line_and_nothing_left(run, out, 'no attitude from the messages read',
                              '/orientation as orientation: 10 read, 10 rejected (non_finite 1,'
                              ' zero_norm 9; the last: non_finite: ', 'nothing written')


def test_ignored_messages_say_why(tmp_path):
    # a /tf of other frames as the orientation input: every message ignored
    bag = nav2_bag(tmp_path / 'nav2')
    out = tmp_path / 'out'
    run = tool('process', bag, out, '--orientation-topic', '/tf')
    one_line_and_nothing_left(run, out, '/tf as orientation: 20 read, 20 ignored '
                              '(other_transforms: no world -> base_link transform',
                              '--orientation-topic /odom')


@pytest.mark.parametrize('command', COMMANDS)
def test_a_window_without_an_attitude_is_one_line(tmp_path, command):
    # attitudes in the first second, vectors (rotated by the latest) after them
    records = [('/orientation', SEC + k * 10**7, quaternion((1, 0, 0, 0), SEC + k * 10**7))
               for k in range(10)]
    records += [('/vector', 3 * SEC + k, vector((1, 0, 0), 3 * SEC + k)) for k in range(5)]
    bag = write_bag(tmp_path / 'bag', records)
    out = tmp_path / 'out'
    run = tool(*COMMANDS[command](bag, out), '--start', '+1.5', '-p',
               'vector_timing:=latest')
    one_line_and_nothing_left(run, out, 'no attitude in the window [2.500000000, inf] s',
                              'the run gave 10')
    # the window just at the last attitude keeps it
    run = tool(*COMMANDS[command](bag, out), '--start', '+0.09', '-p',
               'vector_timing:=latest')
    assert run.returncode == 0, run.stderr


def test_compare_of_streams_without_a_common_attitude_is_one_line(tmp_path):
    est = write_bag(tmp_path / 'est', [('/attitude', SEC + k,
                                        quaternion((1, 0, 0, 0), SEC + k)) for k in range(5)],
                    types={'/attitude': 'geometry_msgs/msg/QuaternionStamped'})
    ref = write_bag(tmp_path / 'ref', [('/attitude', 9 * SEC + k,
                                        quaternion((1, 0, 0, 0), 9 * SEC + k))
                                       for k in range(5)],
                    types={'/attitude': 'geometry_msgs/msg/QuaternionStamped'})
    out = tmp_path / 'c.json'
    run = tool('compare', est, ref, '--json', out)
    one_line_and_nothing_left(run, out, 'no estimate stamp within the span of the reference')
    run = tool('compare', est, ref, '--json', out, '--start', '+0.000000002', '--end',
               '+0.000000002')
    assert run.returncode == 2 and 'Traceback' not in run.stderr
    run = tool('compare', est, est, '--json', out)
    assert run.returncode == 0 and json.loads(out.read_text())['count'] == 5
