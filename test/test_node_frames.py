"""Sensor frames over real DDS: the conventions, ~/tare and ~/capture_gyro_bias."""

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from quat_tools import core
from rcl_interfaces.srv import GetParameters
from ros_harness import imu_msg, q_of, quaternion_msg
from std_srvs.srv import Trigger

pytestmark = pytest.mark.ros
SEC = 10**9


def call(client, node, service, srv_type=Trigger, request=None):
    """
    Call a service of the node; ask again where no response comes within 10 s.

    On a loaded machine a response can be lost once, written before the server has
    matched the client's reply reader (seen in a fresh-clone run: the node answered, the
    client never saw it); asking again is what a user's retry does.
    """
    cli = client.node.create_client(srv_type, f'{node.namespace}/attitude_node/{service}')
    client.spin_until(cli.service_is_ready, what=service)
    for _ in range(3):
        future = cli.call_async(request or srv_type.Request())
        try:
            client.spin_until(future.done, timeout=10, what=f'{service} response')
        except AssertionError:
            continue
        return future.result()
    raise AssertionError(f'no response from {service} to three requests\n{node.log}')


def rpy(q):
    return core.to_rpy(np.array(q))


def test_a_ned_frd_sensor_mounted_on_the_body_comes_out_in_enu(start_node, make_client):
    mount = core.from_axis_angle([0, 0, 1], np.pi / 2)
    node = start_node({'input_convention': 'ned_frd',
                       'mounting_rotation': '[%s]' % ', '.join(map(str, mount))})
    c = make_client(node.namespace)
    c.wait_for_node()
    # the sensor reads level, nose north in NED/FRD; it is turned 90 deg in the body
    c.pub['orientation'].publish(quaternion_msg([1, 0, 0, 0], ns=SEC))
    out = q_of(c.wait_for('attitude', 1)[0])
    expected = core.multiply(core.from_rpy([0, 0, np.pi / 2]), core.conjugate(mount))
    assert min(np.abs(out - expected).max(), np.abs(out + expected).max()) < 1e-12
    assert node.stop() == 0


def test_tare_then_reset(start_node, make_client):
    node = start_node()
    c = make_client(node.namespace)
    c.wait_for_node()
    c.pub['orientation'].publish(quaternion_msg(core.from_rpy([0.1, 0.2, 1.0]), ns=SEC))
    c.wait_for('attitude', 1)
    answer = call(c, node, 'tare')
    assert answer.success and 'yaw' in answer.message
    c.pub['orientation'].publish(quaternion_msg(core.from_rpy([0.1, 0.2, 1.3]), ns=2 * SEC))
    np.testing.assert_allclose(rpy(q_of(c.wait_for('attitude', 2)[-1])), [0.1, 0.2, 0.3],
                               atol=1e-12)
    assert call(c, node, 'reset').success
    c.pub['orientation'].publish(quaternion_msg(core.from_rpy([0.1, 0.2, 1.3]), ns=3 * SEC))
    np.testing.assert_allclose(rpy(q_of(c.wait_for('attitude', 3)[-1])), [0.1, 0.2, 1.3],
                               atol=1e-12)
    assert node.stop() == 0


def gyro_bias(c, node):
    request = GetParameters.Request(names=['gyro_bias'])
    return list(call(c, node, 'get_parameters', GetParameters, request).values[0]
                .double_array_value)


def test_capturing_the_gyro_bias_at_rest_and_moving(start_node, make_client):
    node = start_node({'bias_capture_duration': 0.5})
    c = make_client(node.namespace, inputs=['imu'], outputs=['attitude'])
    diagnostics = []
    c.node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, 10)
    c.wait_for_node()
    assert 'capture started' in call(c, node, 'capture_gyro_bias').message
    assert not call(c, node, 'capture_gyro_bias').success        # one at a time
    for k in range(80):                                           # 0.79 s at rest, 100 Hz
        c.pub['imu'].publish(imu_msg([0.0, 0.001, 0.01], ns=SEC + k * SEC // 100))
    c.wait_for('attitude', 80)
    node.wait_for_log('gyro bias capture: gyro_bias =')
    np.testing.assert_allclose(gyro_bias(c, node), [0.0, 0.001, 0.01], atol=1e-12)
    # from now on the same rates integrate to (about) nothing
    for k in range(80, 160):
        c.pub['imu'].publish(imu_msg([0.0, 0.001, 0.01], ns=SEC + k * SEC // 100))
    out = c.wait_for('attitude', 160)
    assert np.abs(rpy(q_of(out[-1])) - rpy(q_of(out[80]))).max() < 1e-9
    # a moving sensor: the capture fails and says why; the bias stays
    call(c, node, 'capture_gyro_bias')
    for k in range(160, 240):
        c.pub['imu'].publish(imu_msg([0.0, 0.0, 0.5 * np.sin(k / 5)], ns=SEC + k * SEC // 100))
    node.wait_for_log('gyro bias capture failed: the sensor moved')
    np.testing.assert_allclose(gyro_bias(c, node), [0.0, 0.001, 0.01], atol=1e-12)

    def capture_status():
        for msg in reversed(diagnostics):
            for s in msg.status:
                if node.namespace in s.name:
                    return {kv.key: kv.value for kv in s.values}.get('gyro bias capture', '')
        return ''
    c.spin_until(lambda: 'the sensor moved' in capture_status(), what='the diagnostics')
    assert node.stop() == 0


def test_a_capture_without_gyro_samples_fails_by_itself(start_node, make_client):
    node = start_node({'bias_capture_duration': 0.2})
    c = make_client(node.namespace, inputs=[], outputs=[])
    assert call(c, node, 'capture_gyro_bias').success
    node.wait_for_log('gyro bias capture failed: no (or too few) gyro samples', timeout=30)
    assert node.stop() == 0


Z90 = core.from_axis_angle([0, 0, 1], np.pi / 2)
MOUNT = '[%s]' % ', '.join(map(str, Z90))
# (parameters, input, messages as (quaternion or rate), expected rpy of the last output)
CASES = {
    'nose north': ({'input_convention': 'ned_frd'}, 'orientation', [[1, 0, 0, 0]],
                   [0, 0, np.pi / 2]),
    'nose east': ({'input_convention': 'ned_frd'}, 'orientation',
                  [core.from_rpy([0, 0, np.pi / 2])], [0, 0, 0]),
    'frd yaw rate': ({'input_convention': 'ned_frd'}, 'imu', [[0, 0, 0.1]] * 101,
                     [0, 0, -0.1]),
    'mounted orientation': ({'mounting_rotation': MOUNT}, 'orientation', [Z90], [0, 0, 0]),
    'mounted gyro': ({'mounting_rotation': MOUNT}, 'imu', [[0.3, 0, 0]] * 101,
                     [0, 0.3, 0]),
    'mounting and base increments': ({'mounting_rotation': MOUNT, 'increment_frame': 'base'},
                                     'increment', [core.from_rpy([0.1, 0, 0])] * 3,
                                     [0.3, 0, 0]),
    'gyro bias': ({'gyro_bias': '[0.0, 0.0, 0.01]'}, 'imu', [[0, 0, 0.01]] * 101, [0, 0, 0]),
}


def case_messages(kind, values, msg_builder):
    return [msg_builder(kind, v, SEC + k * SEC // 100) for k, v in enumerate(values)]


def live_msg(kind, v, ns):
    return imu_msg(v, ns=ns) if kind == 'imu' else quaternion_msg(v, ns=ns)


@pytest.mark.parametrize('name', list(CASES))
def test_each_definition_live_and_offline(tmp_path, start_node, make_client, name):
    from bag_factory import imu as bag_imu, quaternion as bag_quaternion, read_bag, write_bag
    from helpers import tool
    params, kind, values, expected = CASES[name]
    node = start_node(params)
    c = make_client(node.namespace, inputs=[kind], outputs=['attitude', 'rpy'])
    c.wait_for_node()
    for msg in case_messages(kind, values, live_msg):
        c.pub[kind].publish(msg)
    live = c.wait_for('rpy', len(values))[-1]
    np.testing.assert_allclose([live.vector.x, live.vector.y, live.vector.z], expected,
                               atol=1e-9)
    assert node.stop() == 0
    # offline: the same messages through attitude_tool process, the same answer

    def bag_msg(kind, v, ns):
        return bag_imu(ns, v) if kind == 'imu' else bag_quaternion(v, ns)
    records = [(f'/{kind}', SEC + k, m)
               for k, m in enumerate(case_messages(kind, values, bag_msg))]
    bag = write_bag(tmp_path / 'in', records)
    args = [a for n, v in params.items() for a in ('-p', f'{n}:={v}')]
    run = tool('process', bag, tmp_path / 'out', *args)
    assert run.returncode == 0, run.stderr
    _, offline = read_bag(tmp_path / 'out')['/rpy'][-1]
    np.testing.assert_allclose([offline.vector.x, offline.vector.y, offline.vector.z],
                               [live.vector.x, live.vector.y, live.vector.z], atol=1e-12)


def test_tare_full_live(start_node, make_client):
    node = start_node({'tare_mode': 'full'})
    c = make_client(node.namespace)
    c.wait_for_node()
    q = core.from_rpy([0.4, -0.2, 2.0])
    c.pub['orientation'].publish(quaternion_msg(q, ns=SEC))
    c.wait_for('attitude', 1)
    assert 'the whole attitude' in call(c, node, 'tare').message
    step = core.from_axis_angle([0, 0, 1], 0.25)
    c.pub['increment'].publish(quaternion_msg(step, ns=2 * SEC))   # motion after the tare
    out = q_of(c.wait_for('attitude', 2)[-1])
    assert min(np.abs(out - step).max(), np.abs(out + step).max()) < 1e-12
    assert node.stop() == 0
