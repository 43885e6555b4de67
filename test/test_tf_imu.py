"""
The attitude on /tf and as sensor_msgs/Imu, offline: the rules, and the bags written.

/tf: one transform per attitude output (base_frame -> body_frame, or reversed), the
input's stamp, never a stamp twice, at most tf_max_rate (bag time offline), again after a
time jump. attitude_imu: frame_id body_frame, the attitude, diag(stddev^2), the motion of
an imu input (in the body frame), -1 where not provided. Read back by rosbags and by the
independent MCAP ROS 2 decoder; per message (the node's path) equal to the batch path.
"""

from bag_factory import imu, quaternion, read_bag, SEC, STORE, vector, write_bag
from helpers import tool, wxyz
import numpy as np
import pytest
from quat_tools import core
from quat_tools.engine import AttitudeEngine, Rejected
from quat_tools.outputs import OutputPolicy, TfGate
from quat_tools.parameters import ParameterError, Settings

MS = 10**6


def recording(jump=True):
    """IMU rates at 100 Hz with motion, orientations, vectors, a stale and a time jump."""
    records = []
    rng = np.random.default_rng(2)
    for k in range(120):
        t = 10 * SEC + k * 10 * MS
        stamp = t if not (jump and k >= 80) else t - 30 * SEC      # a source restart
        msg = imu(stamp, omega=rng.normal(size=3))
        msg.linear_acceleration.x, msg.linear_acceleration.z = rng.normal(), 9.81
        msg.angular_velocity_covariance = np.diag([1e-4, 2e-4, 3e-4]).ravel()
        msg.linear_acceleration_covariance = np.diag([0.01, 0.02, 0.03]).ravel()
        records.append(('/imu', t, msg))
        if k % 10 == 5:
            q = core.from_axis_angle(rng.normal(size=3), rng.uniform(0, 3))
            records.append(('/orientation', t + 1, quaternion(q, stamp + 1)))
            records.append(('/orientation', t + 2, quaternion(q, stamp + 1)))  # same stamp
        if k % 7 == 3:
            records.append(('/vector', t + 3, vector([1, 0, 0], stamp + 3)))
    return records


PARAMS = ['-p', 'publish_tf:=true', '-p', 'publish_imu:=true']


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp('tf')
    return {s: write_bag(root / f'in_{s}', recording(), s) for s in ('sqlite3', 'mcap')}


def process(bags, tmp_path, storage, *params):
    out = tmp_path / f'out_{storage}'
    run = tool('process', bags[storage], out, *PARAMS, *params)
    assert run.returncode == 0, run.stderr
    return read_bag(out), out


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_tf_has_one_transform_per_new_stamp_and_restarts_after_a_jump(tmp_path, bags,
                                                                      storage):
    got, _ = process(bags, tmp_path, storage)
    attitude, tf = got['/attitude'], got['/tf']
    # every attitude output is broadcast except a repeated stamp (the orientation sent
    # twice with one stamp, and IMU stamps equal to an orientation's are different)
    stamps = [m.header.stamp.sec * SEC + m.header.stamp.nanosec for _, m in attitude]
    expected, last = [], None
    for k, s in enumerate(stamps):
        if k and s < stamps[k - 1] - SEC:          # the time jump: broadcast again
            last = None
        if last is None or s > last:
            expected.append(k)
            last = s
    assert len(tf) == len(expected) < len(attitude)
    for (t_tf, msg), k in zip(tf, expected):
        (transform,) = msg.transforms
        t_att, att = attitude[k]
        assert t_tf == t_att                                     # at its input's bag time
        assert transform.header == att.header.__class__(stamp=att.header.stamp,
                                                        frame_id='world')
        assert transform.child_frame_id == 'base_link'
        r = transform.transform.rotation
        assert wxyz(r) == wxyz(att.quaternion)                   # the same, sign and all
        v = transform.transform.translation
        assert (v.x, v.y, v.z) == (0.0, 0.0, 0.0)


def test_reverse_tf_swaps_the_frames_and_inverts_the_rotation(tmp_path, bags):
    got, _ = process(bags, tmp_path, 'sqlite3', '-p', 'reverse_tf:=true')
    attitude = dict(got['/attitude'])
    assert len(got['/tf']) > 50
    for t, msg in got['/tf']:
        (transform,) = msg.transforms
        assert (transform.header.frame_id, transform.child_frame_id) == ('base_link', 'world')
        q = attitude[t].quaternion
        assert wxyz(transform.transform.rotation) == (q.w, -q.x, -q.y, -q.z)


@pytest.mark.parametrize('rate', [25.0, 100.0 / 3])
def test_tf_max_rate_in_bag_time(tmp_path, bags, rate):
    got, _ = process(bags, tmp_path, 'mcap', '-p', f'tf_max_rate:={rate}')
    period = round(1e9 / rate)
    # the rule as the docs state it, over the attitude outputs in order
    expected, last_t, last_s, previous = [], None, None, None
    for t, m in got['/attitude']:
        s = m.header.stamp.sec * SEC + m.header.stamp.nanosec
        if previous is not None and s < previous - SEC:       # the time jump
            last_t = last_s = None
        previous = s
        if (last_s is None or s > last_s) and (last_t is None or t - last_t >= period):
            expected.append(t)
            last_t, last_s = t, s
    assert [t for t, _ in got['/tf']] == expected
    assert 10 < len(expected) < len(got['/attitude']) / 2


def test_attitude_imu_fields(tmp_path, bags):
    # with no gyro noise nor bias the covariance stays what the last orientation set
    got, _ = process(bags, tmp_path, 'sqlite3', '-p', 'orientation_stddev:=0.05', '-p',
                     'gyro_noise_density:=0.0', '-p', 'gyro_bias_stddev:=0.0')
    source = {(m.header.stamp.sec, m.header.stamp.nanosec): m
              for topic, t, m in recording() if topic == '/imu'}
    imus, attitude = got['/attitude_imu'], got['/attitude']
    assert len(imus) == len(attitude)
    copied = absent = 0
    fixed, last = False, None
    for (t, m), (t_att, att) in zip(imus, attitude):
        assert t == t_att and m.header == att.header.__class__(stamp=att.header.stamp,
                                                               frame_id='base_link')
        assert wxyz(m.orientation) == wxyz(att.quaternion)
        key = (m.header.stamp.sec, m.header.stamp.nanosec)
        stamp = key[0] * 10**9 + key[1]
        if last is not None and stamp < last - 10**9:
            fixed = False                            # a time jump: a reset, relative again
        last = stamp
        fixed |= key not in source                   # an orientation sets the covariance
        variance = (0.05 ** 2 if fixed else 0.0) + 1e-12
        np.testing.assert_array_equal(m.orientation_covariance,
                                      np.diag([variance] * 3).ravel())
        if key in source:                                 # from an imu message: copied
            s = source[key]
            for f in ('angular_velocity', 'linear_acceleration'):
                a, b = getattr(m, f), getattr(s, f)
                assert (a.x, a.y, a.z) == (b.x, b.y, b.z), f
                np.testing.assert_array_equal(getattr(m, f + '_covariance'),
                                              getattr(s, f + '_covariance'))
            copied += 1
        else:                                             # from an orientation: not given
            for f in ('angular_velocity', 'linear_acceleration'):
                a = getattr(m, f)
                assert (a.x, a.y, a.z) == (0.0, 0.0, 0.0)
                cov = getattr(m, f + '_covariance')
                assert cov[0] == -1.0 and not cov[1:].any()
            absent += 1
    assert copied > 50 and absent > 5


def test_a_mounted_imu_gives_its_motion_in_the_body_frame(tmp_path):
    mount = core.from_axis_angle([0, 0, 1], np.pi / 2)            # sensor yawed 90 deg
    records = [('/imu', SEC + k * 10 * MS, imu(SEC + k * 10 * MS, omega=[0.1, 0.0, 0.0]))
               for k in range(5)]
    for _, _, m in records:
        m.linear_acceleration.x = 2.0
        m.angular_velocity_covariance = np.diag([1.0, 4.0, 9.0]).ravel()
    bag = write_bag(tmp_path / 'in', records)
    run = tool('process', bag, tmp_path / 'out', '-p', 'publish_imu:=true', '-p',
               'mounting_rotation:=[%s]' % ', '.join(map(str, mount)), '-p',
               'gyro_bias:=[0.01, 0.0, 0.0]')
    assert run.returncode == 0, run.stderr
    (_, m), *_ = read_bag(tmp_path / 'out')['/attitude_imu']
    # sensor x is body y: the rate (less the bias) and the acceleration turn with it
    np.testing.assert_allclose([m.angular_velocity.x, m.angular_velocity.y,
                                m.angular_velocity.z], [0.0, 0.09, 0.0], atol=1e-15)
    np.testing.assert_allclose([m.linear_acceleration.x, m.linear_acceleration.y],
                               [0.0, 2.0], atol=1e-15)
    np.testing.assert_allclose(np.diag(m.angular_velocity_covariance.reshape(3, 3)),
                               [4.0, 1.0, 9.0], atol=1e-15)


def test_the_mcap_output_reads_with_the_independent_decoder(tmp_path, bags):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    got, out = process(bags, tmp_path, 'mcap')
    (path,) = [f for f in out.iterdir() if f.suffix == '.mcap']
    decoded = {}
    with open(path, 'rb') as f:
        for _, channel, message, ros in make_reader(
                f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            decoded.setdefault(channel.topic, []).append((message.log_time, ros))
    assert sorted(decoded) == sorted(got)
    for (t, ours), (t2, theirs) in zip(got['/tf'], decoded['/tf']):
        assert t == t2
        a, b = ours.transforms[0], theirs.transforms[0]
        assert (b.header.frame_id, b.child_frame_id) == (a.header.frame_id, a.child_frame_id)
        assert wxyz(b.transform.rotation) == wxyz(a.transform.rotation)
    for (t, ours), (t2, theirs) in zip(got['/attitude_imu'], decoded['/attitude_imu']):
        assert t == t2 and list(theirs.orientation_covariance) == list(
            ours.orientation_covariance)
        assert theirs.linear_acceleration.z == ours.linear_acceleration.z


def node_path(raws_by_topic, settings):
    """Feed messages as the node does (feed + OutputPolicy.messages): {name: [bytes]}."""
    engine, policy = AttitudeEngine(settings), OutputPolicy(settings)
    out = {}
    for name, bag_ns, raw in raws_by_topic:
        clock = lambda: bag_ns                        # noqa: E731 (the bag time)
        try:
            outs = [engine.feed(name, raw, clock)]
        except Rejected:
            outs = []
        for o in outs + engine.take_released():      # and the vectors it released
            for topic, data in policy.messages(o, clock):
                out.setdefault('/' + ('tf' if topic == 'tf' else topic), []).append(data)
    return out


@pytest.mark.parametrize('rate', [0.0, 30.0])
def test_per_message_equals_the_batch_path(tmp_path, rate):
    """The same messages; bytes equal but for the attitudes composed from rates (rounding)."""
    records = recording()
    bag = write_bag(tmp_path / 'in', records)
    run = tool('process', bag, tmp_path / 'out', *PARAMS, '-p', f'tf_max_rate:={rate}')
    assert run.returncode == 0, run.stderr
    offline = {t: [m for _, m in msgs] for t, msgs in read_bag(tmp_path / 'out').items()}
    feed = [(topic[1:], t, bytes(STORE.serialize_cdr(m, type(m).__msgtype__)))
            for topic, t, m in records]
    live = node_path(feed, Settings(publish_tf=True, publish_imu=True, tf_max_rate=rate))
    live = {t: [STORE.deserialize_cdr(raw, offline[t][0].__msgtype__) for raw in raws]
            for t, raws in live.items()}
    assert sorted(live) == sorted(offline)
    assert len(live['/tf']) == len(offline['/tf'])
    for a, b in zip(live['/tf'], offline['/tf']):
        (x,), (y,) = a.transforms, b.transforms
        assert (x.header, x.child_frame_id) == (y.header, y.child_frame_id)
        np.testing.assert_allclose(wxyz(x.transform.rotation), wxyz(y.transform.rotation),
                                   rtol=0, atol=1e-12)
    assert len(live['/attitude_imu']) == len(offline['/attitude_imu'])
    for a, b in zip(live['/attitude_imu'], offline['/attitude_imu']):
        np.testing.assert_allclose(wxyz(a.orientation), wxyz(b.orientation), atol=1e-12)
        # the propagated covariance: sums in another order (cumulative sums in rows)
        np.testing.assert_allclose(a.orientation_covariance, b.orientation_covariance,
                                   rtol=1e-12, atol=1e-18)
        a.orientation = b.orientation
        a.orientation_covariance = b.orientation_covariance
        assert bytes(STORE.serialize_cdr(a, a.__msgtype__)) == \
            bytes(STORE.serialize_cdr(b, b.__msgtype__))


def test_the_gate_at_its_boundaries():
    gate = TfGate()
    assert gate.admit(10, 0, 100)
    assert not gate.admit(10, 200, 100)          # the same stamp: never twice
    assert not gate.admit(9, 300, 100)           # older
    assert not gate.admit(11, 99, 100)           # newer, but 99 ns after: too soon
    assert gate.admit(11, 100, 100)              # exactly the period: broadcast
    gate.reset()
    assert gate.admit(5, 101, 100)               # after a reset, whatever came before
    rows = TfGate()
    mask = rows.admit_rows(np.array([3, 3, 2, 4, 4, 5]), np.arange(6), 0)
    assert mask.tolist() == [True, False, False, True, False, True]
    assert (rows.stamp, rows.time) == (5, 5)
    assert rows.admit_rows(np.array([5, 6]), np.array([6, 7]), 0).tolist() == [False, True]


def test_parameters_refused():
    for name, value, reason in (('tf_max_rate', -1.0, r'tf_max_rate must be finite and in '
                                 r'\[0, 1e6\]'),
                                ('orientation_stddev', 0.0, r'orientation_stddev must be '
                                 r'finite and in \(0, 3.14159\]'),
                                ('orientation_stddev', -0.1, 'orientation_stddev must be')):
        with pytest.raises(ParameterError, match=reason):
            Settings(**{name: value})


def turning_records(jump=False):
    axis = np.array([0.2, -0.5, 1.0]) / np.linalg.norm([0.2, -0.5, 1.0])
    rng = np.random.default_rng(9)
    records = []
    for k in range(60):
        t = 10 * SEC + k * 10 * MS
        stamp = t - (5 * SEC if jump and k >= 30 else 0)
        q = core.from_axis_angle(axis, 1.3 * (t - 10 * SEC) * 1e-9) * rng.choice([-1, 1])
        records.append(('/orientation', t, quaternion(q, stamp)))
        if k == 20:
            records.append(('/orientation', t + 1, quaternion(q, stamp)))   # same stamp
    return records, 1.3 * axis


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_angular_velocity_output_is_the_constant_body_rate(tmp_path, storage):
    records, omega = turning_records(jump=True)
    bag = write_bag(tmp_path / 'in', records, storage)
    run = tool('process', bag, tmp_path / 'out', '-p', 'publish_angular_velocity:=true')
    assert run.returncode == 0, run.stderr
    out = read_bag(tmp_path / 'out')
    rates, attitude = out['/angular_velocity'], out['/attitude']
    # every attitude output but the first, the repeated stamp and the one after the jump
    assert len(attitude) == 61 and len(rates) == 58
    for _, m in rates:
        assert m.header.frame_id == 'base_link'
        np.testing.assert_allclose([m.vector.x, m.vector.y, m.vector.z], omega, atol=1e-9)
    # per message (the node's path) the same bytes
    feed = [(topic[1:], t, bytes(STORE.serialize_cdr(m, type(m).__msgtype__)))
            for topic, t, m in records]
    live = node_path(feed, Settings(publish_angular_velocity=True))
    assert live['/angular_velocity'] == [bytes(STORE.serialize_cdr(m, m.__msgtype__))
                                         for _, m in rates]
