"""
The sensor frames, the Imu output, the tare and the capture against closed forms.

Each expectation here is written from the definitions (README "Sensor frames", REP 145,
tf2's ``R C R^T`` for an Imu's covariances) with scipy's Rotation and plain numpy, never
with quat_tools' own helpers, and checked on both paths: one message at a time (the
node's: ``feed`` and ``OutputPolicy.messages``) and the batch path (``process``). Where
the two paths share a helper, a wrong helper makes them agree on a wrong answer: only a
closed form sees it.
"""

from bag_factory import imu, read_bag, SEC, STORE
import numpy as np
import pytest
from quat_tools import conversions as conv
from quat_tools.bag import processing
from quat_tools.batch import feed_many
from quat_tools.engine import AttitudeEngine, Rejected
from quat_tools.frames import GyroCapture
from quat_tools.outputs import OutputPolicy
from quat_tools.parameters import Settings
from scipy.spatial.transform import Rotation

MS = 10**6
FRD = np.diag([1.0, -1.0, -1.0])            # FRD <-> FLU, its own inverse
# a mounting with no symmetry: sensor {S} in body {B}, [w, x, y, z]
MOUNT = Rotation.from_rotvec([0.4, -0.9, 0.7]).as_quat()[[3, 0, 1, 2]]
BIAS = np.array([0.01, -0.02, 0.005])


def rot(q):
    """Return the scipy Rotation of a scalar-first quaternion."""
    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w])


def wxyz(r):
    x, y, z, w = r.as_quat()
    return np.array([w, x, y, z])


def same_rotation(q, expected, atol=1e-12):
    q, expected = np.asarray(q, dtype=float), np.asarray(expected, dtype=float)
    assert min(np.abs(q - expected).max(), np.abs(q + expected).max()) < atol, (q, expected)


def sensor_to_body(convention):
    """Return the matrix taking a vector of the sensor (its input convention) to the body."""
    m = rot(MOUNT).as_matrix()
    return m @ FRD if convention == 'ned_frd' else m


def spd(seed):
    """Return a random symmetric positive definite 3x3 with no structure."""
    a = np.random.default_rng(seed).normal(size=(3, 3))
    return a @ a.T + 0.1 * np.eye(3)


def imu_records(n=12, marker=False, frames=('imu_link',), big_endian=()):
    """Imu messages (serialized) with motion and general covariances; some big-endian."""
    rng = np.random.default_rng(4)
    out = []
    for k in range(n):
        t = SEC + k * 10 * MS
        msg = imu(t, omega=rng.normal(size=3))
        msg.header.frame_id = frames[k % len(frames)]
        msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = \
            rng.normal(size=3) + [0.0, 0.0, 9.81]
        gyro_cov, acc_cov = spd(2 * k), spd(2 * k + 1)
        if marker:
            gyro_cov = np.zeros((3, 3))
            gyro_cov[0, 0] = -1.0
        msg.angular_velocity_covariance = gyro_cov.ravel()
        msg.linear_acceleration_covariance = acc_cov.ravel()
        raw = bytes(STORE.serialize_cdr(msg, 'sensor_msgs/msg/Imu',
                                        little_endian=k not in big_endian))
        out.append((t, msg, raw))
    return out


def expected_motion(msg, convention, bias=BIAS):
    """Return the Imu output's motion of one input message, from the definitions."""
    m = sensor_to_body(convention)
    w = np.array([msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z])
    a = np.array([msg.linear_acceleration.x, msg.linear_acceleration.y,
                  msg.linear_acceleration.z])
    covs = []
    for c in (msg.angular_velocity_covariance, msg.linear_acceleration_covariance):
        c = np.asarray(c, dtype=float).reshape(3, 3)
        covs.append(c if c[0, 0] == -1.0 else m @ c @ m.T)   # REP 145: -1 stays as given
    return m @ (w - bias), covs[0], m @ a, covs[1]


def motion_of(out_msg):
    v, a = out_msg.angular_velocity, out_msg.linear_acceleration
    return (np.array([v.x, v.y, v.z]), out_msg.angular_velocity_covariance.reshape(3, 3),
            np.array([a.x, a.y, a.z]), out_msg.linear_acceleration_covariance.reshape(3, 3))


def node_imu_outputs(records, settings):
    """Return the Imu outputs one message at a time, as the node publishes them."""
    engine, policy = AttitudeEngine(settings), OutputPolicy(settings)
    outs = []
    for t, _, raw in records:
        out = engine.feed('imu', raw, lambda: t)
        for name, data in policy.messages(out, lambda: t):
            if name == 'attitude_imu':
                outs.append(STORE.deserialize_cdr(data, 'sensor_msgs/msg/Imu'))
    return outs


def process_imu_outputs(tmp_path, records, settings, storage='sqlite3'):
    """Return the Imu outputs of process (the batch path)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(tmp_path / 'in', version=9, storage_plugin=plugin) as writer:
        conn = writer.add_connection('/imu', 'sensor_msgs/msg/Imu', typestore=STORE)
        for t, _, raw in records:
            writer.write(conn, t, raw)
    processing.process(tmp_path / 'in', tmp_path / 'out', settings)
    return [m for _, m in read_bag(tmp_path / 'out')['/attitude_imu']]


def check_motion(outs, records, convention):
    assert len(outs) == len(records)
    for out, (_, msg, _) in zip(outs, records):
        for got, want in zip(motion_of(out), expected_motion(msg, convention)):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-13)


# -- the Imu output: R C R^T, the REP 145 marker, every layout ---------------------------

@pytest.mark.parametrize('convention', ['enu_flu', 'ned_frd'])
@pytest.mark.parametrize('path', ['node', 'process'])
def test_the_imu_outputs_motion_and_covariances_are_r_c_rt(tmp_path, convention, path):
    settings = Settings(publish_imu=True, input_convention=convention,
                        mounting_rotation=MOUNT.tolist(), gyro_bias=BIAS.tolist())
    records = imu_records()
    outs = (node_imu_outputs(records, settings) if path == 'node'
            else process_imu_outputs(tmp_path, records, settings))
    check_motion(outs, records, convention)


@pytest.mark.parametrize('path', ['node', 'process'])
def test_a_covariance_marked_not_provided_stays_minus_one(tmp_path, path):
    """REP 145: element 0 = -1 means 'not provided': kept as received, not rotated."""
    settings = Settings(publish_imu=True, input_convention='ned_frd',
                        mounting_rotation=MOUNT.tolist(), gyro_bias=BIAS.tolist())
    records = imu_records(marker=True)
    outs = (node_imu_outputs(records, settings) if path == 'node'
            else process_imu_outputs(tmp_path, records, settings))
    check_motion(outs, records, 'ned_frd')
    for out in outs:
        assert out.angular_velocity_covariance[0] == -1.0
        assert not out.angular_velocity_covariance[1:].any()


@pytest.mark.parametrize('framed', [False, True])
@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_process_copies_the_motion_of_imu_messages_of_every_layout(tmp_path, framed,
                                                                   storage):
    """frame_ids of different lengths and big-endian messages among the block's layout."""
    config = {'publish_imu': True}
    if framed:
        config.update(input_convention='ned_frd', mounting_rotation=MOUNT.tolist(),
                      gyro_bias=BIAS.tolist())
    settings = Settings(**config)
    records = imu_records(n=30, frames=('imu_link', 'imu', 'a_much_longer_imu_frame'),
                          big_endian=(3, 4, 10, 17, 29))
    outs = process_imu_outputs(tmp_path, records, settings, storage)
    if framed:
        check_motion(outs, records, 'ned_frd')
    else:                          # the frames are the identity: the motion as received
        for out, (_, msg, _) in zip(outs, records):
            for got, want in zip(motion_of(out), motion_of(msg)):
                assert np.array_equal(got, want)
    assert [o.header.stamp for o in outs] == [m.header.stamp for _, m, _ in records]


# -- the bias capture: a per-axis rule ---------------------------------------------------

def capture(rates, max_std=0.02):
    c = GyroCapture(1.0, max_std)
    result = None
    for k, w in enumerate(rates):
        result = c.add(SEC + k * 10 * MS, w)
        if result is not None:
            return result
    raise AssertionError('the capture did not end')


def test_one_axis_moving_beyond_max_std_fails_the_capture_while_the_others_are_still():
    rng = np.random.default_rng(1)
    n = 101
    moving = rng.normal(size=n)
    moving = (moving - moving.mean()) / moving.std() * 0.025   # std 0.025 > 0.02, one axis
    rates = np.column_stack([moving, np.zeros(n), np.zeros(n)])
    bias, message = capture(rates)
    assert bias is None and 'the sensor moved' in message
    # at 0.019 on that axis it passes, the mean per axis
    bias, _ = capture(np.column_stack([moving * 0.019 / 0.025, np.zeros(n), np.zeros(n)]))
    np.testing.assert_allclose(bias, [0.0, 0.0, 0.0], atol=1e-15)


def test_still_axes_of_different_biases_are_a_capture():
    """Each axis constant, at its own bias: every per-axis std is 0."""
    rates = np.tile([0.05, -0.3, 0.2], (101, 1))
    bias, message = capture(rates)
    np.testing.assert_allclose(bias, [0.05, -0.3, 0.2], rtol=0, atol=1e-15)
    assert 'gyro_bias =' in message


# -- the tare: T* q before a second one --------------------------------------------------

def orientation(q, ns):
    return conv.encode_quaternion_stamped(ns, '', tuple(q))


def yaw_tare_of(r):
    """Return the yaw tare of a rotation: Rz(-yaw), yaw of REP 103 (extrinsic x, y, z)."""
    return Rotation.from_euler('z', -r.as_euler('xyz')[2])


@pytest.mark.parametrize('mode', ['yaw', 'full'])
def test_a_second_tare_after_motion_starts_from_the_untared_attitude(mode):
    engine = AttitudeEngine(Settings())
    first = Rotation.from_euler('xyz', [0.3, 0.2, 0.5])
    engine.feed('orientation', orientation(wxyz(first), SEC), lambda: 0)
    engine.tare(mode)
    # motion after the tare: an absolute orientation (untared) and a body increment
    second = Rotation.from_euler('xyz', [-0.25, 0.4, 1.2])
    step = Rotation.from_rotvec([0.1, -0.2, 0.3])
    engine.feed('orientation', orientation(wxyz(second), 2 * SEC), lambda: 0)
    engine.feed('increment', orientation(wxyz(step), 3 * SEC), lambda: 0)
    untared = second * step
    t1 = yaw_tare_of(first) if mode == 'yaw' else first.inv()
    same_rotation(engine.attitude, wxyz(t1 * untared))
    tare, now = engine.tare(mode)
    t2 = yaw_tare_of(untared) if mode == 'yaw' else untared.inv()
    same_rotation(tare, wxyz(t2))
    same_rotation(now, wxyz(t2 * untared))
    if mode == 'yaw':              # roll and pitch of the untared attitude, yaw 0
        np.testing.assert_allclose((t2 * untared).as_euler('xyz')[:2],
                                   untared.as_euler('xyz')[:2], atol=1e-12)
        assert abs(rot(now).as_euler('xyz')[2]) < 1e-12
    # and the next input is tared by the new tare
    third = Rotation.from_euler('xyz', [0.1, -0.5, 2.5])
    out = engine.feed('orientation', orientation(wxyz(third), 4 * SEC), lambda: 0)
    same_rotation(out.attitude, wxyz(t2 * third))


# -- base-frame gyro rates after a tare ---------------------------------------------------

def imu_raw(t, omega):
    return bytes(STORE.serialize_cdr(imu(t, omega=omega), 'sensor_msgs/msg/Imu'))


@pytest.mark.parametrize('convention', ['enu_flu', 'ned_frd'])
def test_base_frame_gyro_rates_after_a_tare_turn_the_base(convention):
    """Turn q <- exp(w dt) q about the input's base; the output T q, one by one and in blocks."""
    settings = Settings(increment_frame='base', input_convention=convention)
    start = Rotation.from_euler('xyz', [0.3, -0.2, 0.9])
    base_c = (Rotation.from_matrix([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
              if convention == 'ned_frd' else Rotation.identity())
    # the input orientation whose output is `start` (before the tare): C_A q C_B*, inverted
    body_c = Rotation.from_matrix(FRD) if convention == 'ned_frd' else Rotation.identity()
    given = base_c.inv() * start * body_c
    omega = np.array([0.4, -0.1, 0.2])
    dt, n = 0.01, 50
    rates = [imu_raw(2 * SEC + k * 10 * MS, omega) for k in range(n + 1)]
    results = []
    for path in ('feed', 'feed_many'):
        engine = AttitudeEngine(settings)
        engine.feed('orientation', orientation(wxyz(given), SEC), lambda: 0)
        same_rotation(engine.attitude, wxyz(start))
        tare, _ = engine.tare('yaw')
        if path == 'feed':
            for raw in rates:
                engine.feed('imu', raw, lambda: 0)
        else:
            feed_many(engine, ['imu'] * len(rates), rates, [0] * len(rates))
        results.append((rot(tare), engine.attitude))
    for tare, attitude in results:
        turn = Rotation.from_rotvec(base_c.apply(omega) * dt * n)    # about the ENU base
        same_rotation(attitude, wxyz(tare * turn * start), atol=1e-12)


# -- attitude_history changed at run time -------------------------------------------------

def test_attitude_history_changed_at_run_time_is_the_new_duration():
    """A change empties the history (as at a reset) and keeps the new duration from then."""
    engine = AttitudeEngine(Settings(attitude_history=10.0))

    def attitudes(ks):
        for k in ks:                 # yaw 0.1 k rad at SEC + k * 100 ms
            q = wxyz(Rotation.from_rotvec([0.0, 0.0, 0.1 * k]))
            engine.feed('orientation', orientation(q, SEC + k * 100 * MS), lambda: 0)

    def rotated(k):
        raw = conv.encode_vector3_stamped(SEC + k * 100 * MS, '', (1.0, 0.0, 0.0))
        return engine.feed('vector', raw, lambda: 0).vector

    attitudes(range(31))
    np.testing.assert_allclose(rotated(5), [np.cos(0.5), np.sin(0.5), 0.0], atol=1e-12)
    engine.configure(Settings(attitude_history=1.0))
    attitudes(range(31, 51))         # kept: the last second, 4.0 to 5.0 s
    with pytest.raises(Rejected) as info:
        rotated(35)                  # 1.5 s before the newest
    assert info.value.reason == 'too_old'
    np.testing.assert_allclose(rotated(45), [np.cos(4.5), np.sin(4.5), 0.0], atol=1e-12)
    engine.configure(Settings(attitude_history=5.0))
    attitudes(range(51, 81))
    np.testing.assert_allclose(rotated(65), [np.cos(6.5), np.sin(6.5), 0.0], atol=1e-12)
