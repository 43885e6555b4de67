"""
output_convention ned_frd: every output is the REP 103 one converted by the closed form.

Per message and through process; /tf unchanged.
"""

import math

from bag_factory import read_bag, STORE
from helpers import wxyz
import numpy as np
import pytest
from quat_tools import conversions as conv, core
from quat_tools.bag import processing
from quat_tools.engine import AttitudeEngine, Rejected
from quat_tools.outputs import OutputPolicy
from quat_tools.parameters import Settings
from scipy.spatial.transform import Rotation

SEC = 10**9
P = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])    # ENU -> NED
F = np.diag([1.0, -1.0, -1.0])                                        # FLU -> FRD
ON = {'publish_imu': True, 'publish_tf': True, 'publish_angular_velocity': True,
      'publish_acceleration_world': True}


def rot(q):
    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w])


def stream(seed=3, n=120):
    """IMU rates and accelerations, orientations, vectors: (names, raws, times)."""
    rng = np.random.default_rng(seed)
    names, raws, times = [], [], []
    t = 2 * SEC
    for k in range(n):
        t += 10_000_000
        if k % 20 == 3:
            names.append('orientation')
            raws.append(conv.encode_quaternion_stamped(t, '', tuple(core.normalize(
                rng.normal(size=4)).tolist())))
        elif k % 7 == 2:
            names.append('vector')
            raws.append(conv.encode_vector3_stamped(t - 5_000_000, '', tuple(rng.normal(
                size=3).tolist())))
        else:
            gyro, acc = rng.normal(0, 1, 3), rng.normal(0, 3, 3)
            values = [0.0, 0.0, 0.0, 1.0, -1.0] + [0.0] * 8 + gyro.tolist() + \
                np.diag(rng.uniform(1, 2, 3) * 1e-4).ravel().tolist() + acc.tolist() + \
                (np.full(9, 0.01)).tolist()
            names.append('imu')
            raws.append(conv.encode_imu(t, 'imu', values))
        times.append(t)
    return names, raws, times


TYPES = {'attitude': 'geometry_msgs/msg/QuaternionStamped', 'rpy':
         'geometry_msgs/msg/Vector3Stamped', 'attitude_matrix': 'std_msgs/msg/Float64MultiArray',
         'attitude_imu': 'sensor_msgs/msg/Imu', 'tf': 'tf2_msgs/msg/TFMessage',
         'angular_velocity': 'geometry_msgs/msg/Vector3Stamped',
         'acceleration_world': 'geometry_msgs/msg/Vector3Stamped',
         'vector_rotated': 'geometry_msgs/msg/Vector3Stamped'}


def node_path(settings, names, raws, times):
    engine, policy = AttitudeEngine(settings), OutputPolicy(settings)
    out = {}
    for name, raw, t in zip(names, raws, times):
        try:
            outs = [engine.feed(name, raw, lambda t=t: t)]
        except Rejected:
            outs = []
        for o in [x for x in outs if x is not None] + engine.take_released():
            for topic, data in policy.messages(o, lambda t=t: t):
                out.setdefault(topic, []).append(STORE.deserialize_cdr(data, TYPES[topic]))
    return out


def process_path(tmp_path, settings, names, raws, times, tag):
    from rosbags.rosbag2 import Writer
    types = {'imu': 'sensor_msgs/msg/Imu', 'vector': 'geometry_msgs/msg/Vector3Stamped',
             'orientation': 'geometry_msgs/msg/QuaternionStamped'}
    with Writer(tmp_path / f'in_{tag}', version=9) as writer:
        conns = {n: writer.add_connection(f'/{n}', t, typestore=STORE) for n, t in types.items()}
        for name, raw, t in zip(names, raws, times):
            writer.write(conns[name], t, raw)
    processing.process(tmp_path / f'in_{tag}', tmp_path / f'out_{tag}', settings)
    return {topic.lstrip('/'): [m for _, m in msgs]
            for topic, msgs in read_bag(tmp_path / f'out_{tag}').items()}


def v_of(m):
    return np.array([m.x, m.y, m.z])


def test_a_level_body_nose_north_is_the_identity_in_ned():
    north = core.from_axis_angle([0, 0, 1], math.pi / 2)      # ENU yaw 90: x to the north
    settings = Settings(output_convention='ned_frd')
    out = node_path(settings, ['orientation'], [conv.encode_quaternion_stamped(
        SEC, '', tuple(north.tolist()))], [SEC])
    q = np.array(wxyz(out['attitude'][0].quaternion))
    assert min(np.abs(q - [1, 0, 0, 0]).max(), np.abs(q + [1, 0, 0, 0]).max()) < 1e-15
    np.testing.assert_allclose(v_of(out['rpy'][0].vector), [0.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(out['attitude_matrix'][0].data, np.eye(3).ravel(), atol=1e-15)


@pytest.mark.parametrize('path', ['node', 'process'])
def test_every_output_is_the_rep_103_one_converted(tmp_path, path):
    names, raws, times = stream()
    get = (lambda s, tag: node_path(s, names, raws, times)) if path == 'node' else (
        lambda s, tag: process_path(tmp_path, s, names, raws, times, tag))
    enu = get(Settings(**ON), 'enu')
    ned = get(Settings(**ON, output_convention='ned_frd'), 'ned')
    assert {k: len(v) for k, v in enu.items()} == {k: len(v) for k, v in ned.items()}
    for a, b in zip(enu['attitude'], ned['attitude']):
        r = P @ rot(wxyz(a.quaternion)).as_matrix() @ F
        np.testing.assert_allclose(rot(wxyz(b.quaternion)).as_matrix(), r, atol=1e-12)
        assert a.header == b.header
    # the same sign-continuous stream: the conversion keeps every dot product
    qa = np.array([wxyz(m.quaternion) for m in enu['attitude']])
    qb = np.array([wxyz(m.quaternion) for m in ned['attitude']])
    np.testing.assert_allclose((qa[1:] * qa[:-1]).sum(1), (qb[1:] * qb[:-1]).sum(1),
                               atol=1e-12)
    for a, b in zip(enu['rpy'], ned['rpy']):
        roll, pitch, yaw = v_of(a.vector)
        np.testing.assert_allclose(v_of(b.vector), [roll, -pitch, math.pi / 2 - yaw],
                                   atol=1e-12)
    for a, b in zip(ned['rpy'], ned['attitude']):       # the RPY is the NED attitude's
        r = Rotation.from_euler('xyz', v_of(a.vector)).as_matrix()
        np.testing.assert_allclose(r, rot(wxyz(b.quaternion)).as_matrix(), atol=1e-9)
    for a, b in zip(enu['attitude_matrix'], ned['attitude_matrix']):
        np.testing.assert_allclose(np.reshape(b.data, (3, 3)),
                                   P @ np.reshape(a.data, (3, 3)) @ F, atol=1e-12)
    for a, b in zip(enu['angular_velocity'], ned['angular_velocity']):
        np.testing.assert_allclose(v_of(b.vector), F @ v_of(a.vector), atol=1e-9)
    for key in ('vector_rotated', 'acceleration_world'):
        for a, b in zip(enu[key], ned[key]):
            np.testing.assert_allclose(v_of(b.vector), P @ v_of(a.vector), atol=1e-12)
    for a, b in zip(enu['attitude_imu'], ned['attitude_imu']):
        np.testing.assert_allclose(rot(wxyz(b.orientation)).as_matrix(),
                                   P @ rot(wxyz(a.orientation)).as_matrix() @ F, atol=1e-12)
        np.testing.assert_allclose(b.orientation_covariance.reshape(3, 3),
                                   P @ a.orientation_covariance.reshape(3, 3) @ P, atol=1e-15)
        for f in ('angular_velocity', 'linear_acceleration'):
            np.testing.assert_allclose(v_of(getattr(b, f)), F @ v_of(getattr(a, f)),
                                       atol=1e-12)
            ca = getattr(a, f + '_covariance').reshape(3, 3)
            cb = getattr(b, f + '_covariance').reshape(3, 3)
            if ca[0, 0] == -1.0:
                np.testing.assert_array_equal(cb, ca)           # REP 145: not provided
            else:
                np.testing.assert_allclose(cb, F @ ca @ F, atol=1e-15)
    for a, b in zip(enu['tf'], ned['tf']):               # /tf: REP 103 either way
        assert a == b


def test_the_conversion_is_refused_with_a_reason_for_a_bad_value():
    from quat_tools.parameters import ParameterError
    with pytest.raises(ParameterError, match='output_convention must be one of'):
        Settings(output_convention='nwu')


def test_a_covariance_marked_not_provided_is_kept_as_received_in_ned():
    """REP 145: element 0 = -1; the rest as received, not turned (F C F would flip some)."""
    cov = [-1.0, 0.3, 0.2, 0.3, 0.5, 0.1, 0.2, 0.1, 0.7]
    values = [0.0, 0.0, 0.0, 1.0, -1.0] + [0.0] * 8 + [0.1, 0.2, 0.3] + cov + \
        [0.0, 0.0, 9.8] + cov
    raws = [conv.encode_imu(SEC + k * 10**7, 'imu', values) for k in range(3)]
    out = node_path(Settings(publish_imu=True, output_convention='ned_frd'), ['imu'] * 3,
                    raws, [SEC + k * 10**7 for k in range(3)])
    for m in out['attitude_imu']:
        np.testing.assert_array_equal(m.angular_velocity_covariance, cov)
        np.testing.assert_array_equal(m.linear_acceleration_covariance, cov)
