"""The attitude on /tf and attitude_imu, live over real DDS against the console script."""

import os
import time

import numpy as np
import pytest
from quat_tools import core
from quat_tools.ros_types import message_class
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from ros_harness import deadline_in, imu_msg, q_of, quaternion_msg, RELIABLE_ALL, stamp_ns

pytestmark = pytest.mark.ros
SEC = 10**9
TFMessage = message_class('tf2_msgs/msg/TFMessage')


def body_frame():
    return f'body_{os.getpid()}_{time.monotonic_ns()}'


def tf_subscriber(client):
    """Subscribe /tf (absolute); return the list the transforms arrive in."""
    seen = []
    client.node.create_subscription(
        TFMessage, '/tf', lambda m: seen.extend(m.transforms), RELIABLE_ALL)
    return seen


def mine(seen, frame):
    return [t for t in seen if frame in (t.child_frame_id, t.header.frame_id)]


def test_tf_and_imu_follow_every_attitude_output(start_node, make_client):
    frame = body_frame()
    node = start_node({'publish_tf': 'true', 'publish_imu': 'true', 'body_frame': frame})
    c = make_client(node.namespace, inputs=['orientation', 'imu'],
                    outputs=['attitude', 'attitude_imu'])
    seen = tf_subscriber(c)
    c.wait_for_node()
    c.spin_until(lambda: c.node.count_publishers('/tf') > 0, what='the /tf publisher')
    rng = np.random.default_rng(1)
    qs = core.from_axis_angle(rng.normal(size=(6, 3)), rng.uniform(0, 3, 6))
    stamps = [SEC + 10, SEC + 20, SEC + 20, SEC + 30, SEC + 5 * 10**8, SEC + 6 * 10**8]
    for q, s in zip(qs, stamps):                      # the third repeats a stamp
        c.pub['orientation'].publish(quaternion_msg(-q, s))
    imu = imu_msg([0.1, 0.2, 0.3], ns=2 * SEC)
    imu.linear_acceleration.z = 9.81
    imu.angular_velocity_covariance[0] = 0.5
    imu.linear_acceleration_covariance[8] = 0.25
    c.pub['imu'].publish(imu)                         # the first rate: sets the time
    attitude = c.wait_for('attitude', 7)
    imus = c.wait_for('attitude_imu', 7)
    c.spin_until(lambda: len(mine(seen, frame)) >= 6, what='6 transforms')
    time.sleep(0.3)
    c.executor.spin_once(timeout_sec=0.1)
    transforms = mine(seen, frame)
    assert len(transforms) == 6                       # 7 outputs, one repeated stamp
    assert [stamp_ns(t) for t in transforms] == sorted(set(stamps)) + [2 * SEC]
    broadcast = [a for k, a in enumerate(attitude) if k != 2]
    for t, a in zip(transforms, broadcast):
        assert (t.header.frame_id, t.child_frame_id) == ('world', frame)
        r = t.transform.rotation
        assert (r.w, r.x, r.y, r.z) == q_of(a)        # the same sign-continuous quaternion
        v = t.transform.translation
        assert (v.x, v.y, v.z) == (0.0, 0.0, 0.0)
    for m, a in zip(imus, attitude):
        assert m.header.frame_id == frame and stamp_ns(m) == stamp_ns(a)
        o = m.orientation
        assert (o.w, o.x, o.y, o.z) == q_of(a)
        # each orientation sets its covariance (orientation_stddev, with the 1e-12 floor);
        # the first rate only sets the time: nothing integrated, nothing grown
        np.testing.assert_array_equal(m.orientation_covariance,
                                      np.diag([1e-4 + 1e-12] * 3).ravel())
    for m in imus[:6]:                                # from orientations: not provided
        assert m.angular_velocity_covariance[0] == -1.0
        assert m.linear_acceleration_covariance[0] == -1.0
    last = imus[6]                                    # from the imu message: copied
    assert (last.angular_velocity.x, last.angular_velocity.y, last.angular_velocity.z) == \
        (0.1, 0.2, 0.3)
    assert last.linear_acceleration.z == 9.81
    assert last.angular_velocity_covariance[0] == 0.5
    assert last.linear_acceleration_covariance[8] == 0.25
    assert node.stop() == 0


def test_reverse_tf_and_the_rate_limit(start_node, make_client):
    frame = body_frame()
    node = start_node({'publish_tf': 'true', 'reverse_tf': 'true', 'tf_max_rate': 2.0,
                       'body_frame': frame})
    c = make_client(node.namespace, inputs=['orientation'], outputs=['attitude'])
    seen = tf_subscriber(c)
    c.wait_for_node()
    c.spin_until(lambda: c.node.count_publishers('/tf') > 0, what='the /tf publisher')
    q = core.from_axis_angle([0, 0, 1], 0.5)
    start = time.monotonic()
    for k in range(40):
        c.pub['orientation'].publish(quaternion_msg(q, SEC + k))
    c.wait_for('attitude', 40)
    elapsed = time.monotonic() - start
    c.executor.spin_once(timeout_sec=0.2)
    transforms = mine(seen, frame)
    assert 1 <= len(transforms) <= 1 + int(elapsed * 2.0)
    t = transforms[0]
    assert (t.header.frame_id, t.child_frame_id) == (frame, 'world')
    r = t.transform.rotation
    np.testing.assert_allclose([r.w, r.x, r.y, r.z], core.conjugate(q), atol=1e-15)
    assert node.stop() == 0


def set_parameter(client, node, name, value):
    cli = client.node.create_client(SetParameters, f'{node.namespace}/attitude_node/'
                                    'set_parameters')
    client.spin_until(cli.service_is_ready, what='set_parameters')
    request = SetParameters.Request(parameters=[Parameter(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=value))])
    future = cli.call_async(request)
    client.spin_until(future.done, what='set_parameters response')
    return future.result().results[0]


def test_the_parameters_are_checked_at_start_and_at_run_time(start_node, make_client):
    bad = start_node({'tf_max_rate': -1.0}, ready=False)
    assert bad.proc.wait(30) == 2
    assert 'tf_max_rate must be finite and in [0, 1e6], got -1.0' in bad.log
    bad = start_node({'orientation_stddev': 0.0}, ready=False)
    assert bad.proc.wait(30) == 2
    assert 'orientation_stddev must be finite and in (0, 3.14159], got 0.0' in bad.log
    node = start_node()
    c = make_client(node.namespace, inputs=[], outputs=[])
    result = set_parameter(c, node, 'orientation_stddev', -0.5)
    assert not result.successful and 'orientation_stddev must be' in result.reason
    result = set_parameter(c, node, 'tf_max_rate', -2.0)
    assert not result.successful and 'tf_max_rate must be' in result.reason
    assert set_parameter(c, node, 'tf_max_rate', 10.0).successful
    assert node.stop() == 0


def test_without_tf2_msgs_only_the_tf_features_fail_in_one_line(tmp_path, make_client):
    """As on a machine where tools/build_tf2_msgs.py found no compiler."""
    import subprocess
    from helpers import BIN, ros_env, without_tf2_msgs
    from ros_harness import unique_namespace
    env = {**ros_env(), 'PYTHONPATH': without_tf2_msgs(tmp_path)}
    for params in (['-p', 'publish_tf:=true'], ['-p', 'orientation_type:=TFMessage']):
        run = subprocess.run([str(BIN / 'attitude_node'), '--ros-args', '-r',
                              f'__ns:={unique_namespace("notf")}', *params],
                             capture_output=True, text=True, env=env, timeout=60)
        assert run.returncode == 2, run.stderr
        err = run.stderr.strip().splitlines()
        assert len(err) == 1 and 'Traceback' not in run.stderr, run.stderr
        assert 'the package tf2_msgs is not installed' in err[0]
        assert 'make install builds it' in err[0]
    # everything else works: the node starts, and refuses publish_tf at run time
    ns = unique_namespace('notf')
    proc = subprocess.Popen([str(BIN / 'attitude_node'), '--ros-args', '-r', f'__ns:={ns}'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env)
    try:
        deadline = deadline_in(30)
        line = ''
        while 'ready:' not in line and time.monotonic() < deadline:
            line = proc.stdout.readline()
        assert 'ready:' in line
        c = make_client(ns, inputs=[], outputs=[])
        cli = c.node.create_client(SetParameters, f'{ns}/attitude_node/set_parameters')
        c.spin_until(cli.service_is_ready, what='set_parameters')
        future = cli.call_async(SetParameters.Request(parameters=[Parameter(
            name='publish_tf', value=ParameterValue(type=ParameterType.PARAMETER_BOOL,
                                                    bool_value=True))]))
        c.spin_until(future.done, what='set_parameters response')
        result = future.result().results[0]
        assert not result.successful and 'tf2_msgs is not installed' in result.reason
    finally:
        proc.send_signal(2)
        proc.wait(15)
    assert proc.returncode == 0
