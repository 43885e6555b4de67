"""
Gravity-free and world-frame acceleration, per message (the node's path) and in process.

attitude_imu with imu_remove_gravity, and the acceleration_world output.
"""

import math

from bag_factory import read_bag, STORE
import numpy as np
import pytest
from quat_tools import conversions as conv, sample_data
from quat_tools.bag import processing
from quat_tools.batch import feed_many
from quat_tools.engine import AttitudeEngine
from quat_tools.outputs import OutputPolicy
from quat_tools.parameters import Settings
from scipy.spatial.transform import Rotation

G = 9.80665
ON = {'publish_imu': True, 'imu_remove_gravity': True, 'publish_acceleration_world': True}


def imu_raw(stamp, q, acc, gyro=(0.0, 0.0, 0.0)):
    w, x, y, z = q
    values = [x, y, z, w, 0.01] + [0.0] * 8 + list(gyro) + [0.0] * 9 + list(acc) + [0.0] * 9
    return conv.encode_imu(stamp, 'imu_link', values)


def outputs(settings, raws, stamps):
    """Feed as the node does; return {output name: [deserialized messages]}."""
    engine, policy = AttitudeEngine(settings), OutputPolicy(settings)
    out = {}
    for raw, t in zip(raws, stamps):
        o = engine.feed('imu', raw, lambda t=t: t)
        for name, data in policy.messages(o, lambda t=t: t):
            msgtype = {'attitude_imu': 'sensor_msgs/msg/Imu'}.get(
                name, 'geometry_msgs/msg/Vector3Stamped')
            if name in ('attitude_imu', 'acceleration_world'):
                out.setdefault(name, []).append(STORE.deserialize_cdr(data, msgtype))
    return out


def processed(tmp_path, settings, raws, stamps):
    from rosbags.rosbag2 import Writer
    with Writer(tmp_path / 'in', version=9) as writer:
        conn = writer.add_connection('/imu', 'sensor_msgs/msg/Imu', typestore=STORE)
        for raw, t in zip(raws, stamps):
            writer.write(conn, t, raw)
    processing.process(tmp_path / 'in', tmp_path / 'out', settings)
    bag = read_bag(tmp_path / 'out')
    return {'attitude_imu': [m for _, m in bag['/attitude_imu']],
            'acceleration_world': [m for _, m in bag['/acceleration_world']]}


def vec(v):
    return np.array([v.x, v.y, v.z])


@pytest.mark.parametrize('rpy', [(0.0, 0.0, 0.0), (math.pi, 0.0, 0.0), (0.5, -0.3, 2.0),
                                 (0.0, 1.2, -1.0), (2.5, 0.4, 0.3)])
@pytest.mark.parametrize('path', ['node', 'process'])
def test_a_static_imu_at_a_known_attitude_reads_no_acceleration(tmp_path, rpy, path):
    """imu_mode orientation: the attitude known exactly; 9.80665 m/s^2 up, within 1e-9 g."""
    r = Rotation.from_euler('xyz', rpy)
    x, y, z, w = r.as_quat()
    stamps = [10**9 + k * 10**7 for k in range(20)]
    raws = [imu_raw(t, (w, x, y, z), r.inv().apply([0.0, 0.0, G])) for t in stamps]
    settings = Settings(imu_mode='orientation', **ON)
    out = (outputs(settings, raws, stamps) if path == 'node'
           else processed(tmp_path, settings, raws, stamps))
    assert len(out['acceleration_world']) == len(out['attitude_imu']) == 20
    for imu, world in zip(out['attitude_imu'], out['acceleration_world']):
        assert np.abs(vec(imu.linear_acceleration)).max() < 1e-9 * G
        assert np.abs(vec(world.vector)).max() < 1e-9 * G
        assert world.header.frame_id == 'world' and world.header.stamp == imu.header.stamp


def test_with_gravity_kept_the_imu_output_is_the_specific_force_as_rep_145():
    r = Rotation.from_euler('x', math.pi)                 # upside down: +g on the -z axis
    x, y, z, w = r.as_quat()
    raws = [imu_raw(10**9, (w, x, y, z), r.inv().apply([0.0, 0.0, G]))]
    out = outputs(Settings(imu_mode='orientation', publish_imu=True,
                           publish_acceleration_world=True), raws, [10**9])
    np.testing.assert_allclose(vec(out['attitude_imu'][0].linear_acceleration),
                               [0.0, 0.0, -G], atol=1e-12)
    np.testing.assert_allclose(vec(out['acceleration_world'][0].vector), [0, 0, 0],
                               atol=1e-12)


def test_a_moving_accelerating_sensor_reads_its_acceleration_in_the_base_frame(tmp_path):
    """A mounted NED sensor with a known attitude, accelerating: R f - g on both paths."""
    mount = [0.5, 0.5, -0.5, 0.5]
    settings = Settings(imu_mode='orientation', input_convention='ned_frd',
                        mounting_rotation=mount, **ON)
    rng = np.random.default_rng(5)
    stamps = [10**9 + k * 10**7 for k in range(40)]
    sensor = [Rotation.random(random_state=k) for k in range(40)]          # in NED / FRD
    accel = rng.normal(0, 3, (40, 3))                                       # ENU, m/s^2
    ned_to_enu = Rotation.from_matrix([[0, 1, 0], [1, 0, 0], [0, 0, -1]])
    raws = []
    for t, s, a in zip(stamps, sensor, accel):
        x, y, z, w = s.as_quat()
        # s takes the sensor's FRD vectors into NED: the FRD axes in ENU, whatever the
        # mounting (it cancels: the body's attitude times the mounting is the sensor's)
        axes = ned_to_enu.as_matrix() @ s.as_matrix()
        raws.append(imu_raw(t, (w, x, y, z), axes.T @ (a + [0.0, 0.0, G])))
    one = outputs(settings, raws, stamps)
    many = processed(tmp_path, settings, raws, stamps)
    for out in (one, many):
        got = np.array([vec(m.vector) for m in out['acceleration_world']])
        np.testing.assert_allclose(got, accel, atol=1e-9)
    np.testing.assert_allclose([vec(m.linear_acceleration) for m in one['attitude_imu']],
                               [vec(m.linear_acceleration) for m in many['attitude_imu']],
                               atol=1e-12)


def test_only_attitudes_of_imu_messages_get_a_world_acceleration():
    settings = Settings(**ON)
    engine, policy = AttitudeEngine(settings), OutputPolicy(settings)
    o = engine.feed('orientation', conv.encode_quaternion_stamped(10**9, '', (1.0, 0, 0, 0)),
                    lambda: 0)
    assert 'acceleration_world' not in dict(policy.messages(o))
    o = engine.feed('imu', imu_raw(10**9 + 1, (1, 0, 0, 0), (0, 0, G)), lambda: 0)
    assert 'acceleration_world' in dict(policy.messages(o))


def test_in_broads_rest_phase_the_fused_world_acceleration_is_the_sensors_noise():
    """With the fused attitude: RMS at most 0.25 m/s^2 (the sensor's own is about 0.14)."""
    data = sample_data.load()
    stamps, imu = sample_data.imu_rows(data)
    rest = np.arange(len(stamps)) < int(35 * float(data['sampling_rate']))   # before motion
    assert not data['movement'][rest].any()
    settings = Settings(imu_mode='fused', publish_acceleration_world=True)
    engine, policy = AttitudeEngine(settings), OutputPolicy(settings)
    batch = feed_many(engine, ['imu'] * len(stamps), [r.tobytes() for r in imu],
                      stamps.tolist())
    from quat_tools.outputs import world_acceleration
    world = world_acceleration(batch.attitude, data['imu_acc'], policy)
    rms = np.sqrt(np.mean(np.sum(world[rest] ** 2, axis=1)))
    assert rms <= 0.25
    truth = np.isfinite(data['opt_quat']).all(axis=1) & rest
    with_truth = world_acceleration(data['opt_quat'][truth], data['imu_acc'][truth], policy)
    own = np.sqrt(np.mean(np.sum(with_truth ** 2, axis=1)))
    assert rms < 2 * own
