"""The batch paths give the per-message answer: tracker, CDR rows, engine.feed_many."""

from bag_factory import imu as imu_msg, matrix, STORE
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from quat_tools import conversions as conv, core
from quat_tools.batch import Batch, feed_many, MIN_BATCH
from quat_tools.engine import AttitudeEngine, MAX_QUEUED, Rejected
from quat_tools.inputs import NAMES
from quat_tools.parameters import Settings

SEC = 10**9


def random_unit(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1)[:, None]


def hostile_stream(rng, n):
    """Quaternions of random sign with exact 180 degree steps and exact zero dots."""
    q = random_unit(rng, n) * (1 + rng.uniform(-0.004, 0.004, size=(n, 1)))
    q[10:14] = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, 0], [0, 0, 1, 0]]
    q[20:23] = [[0.5, 0.5, 0.5, 0.5], [-0.5, 0.5, -0.5, 0.5], [0.5, -0.5, -0.5, 0.5]]
    return q


def test_set_attitudes_is_set_attitude_row_by_row_bit_for_bit():
    rng = np.random.default_rng(1)
    q = hostile_stream(rng, 3000)
    one, many = core.AttitudeTracker(norm_tolerance=0.01), core.AttitudeTracker(
        norm_tolerance=0.01)
    expected, expected_rpy = [], []
    for row in q:
        expected.append(one.set_attitude(row))
        expected_rpy.append(one.rpy)          # read at every step, as the node does
    att1, rpy1 = many.set_attitudes(q[:1234])
    att2, rpy2 = many.set_attitudes(q[1234:])
    np.testing.assert_array_equal(np.concatenate([att1, att2]), expected)
    np.testing.assert_allclose(np.concatenate([rpy1, rpy2]), expected_rpy, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(many.attitude, one.attitude)
    # the RPY decisions do not depend on how the stream is cut into batches
    whole = core.AttitudeTracker(norm_tolerance=0.01).set_attitudes(q)[1]
    np.testing.assert_array_equal(np.concatenate([rpy1, rpy2]), whole)


def test_the_rpy_chain_decides_ties_alike_row_by_row_and_in_batches():
    # exact half-turn steps about x: each step is a tie between +pi and -pi
    q = np.tile([[1.0, 0, 0, 0], [0, 1.0, 0, 0]], (50, 1))
    one = core.AttitudeTracker()
    stepwise = []
    for row in q:
        one.set_attitude(row)
        stepwise.append(one.rpy)
    batch = core.AttitudeTracker().set_attitudes(q)[1]
    np.testing.assert_array_equal(batch, stepwise)


def test_set_attitudes_validates_every_row_first():
    tracker = core.AttitudeTracker(norm_tolerance=0.01)
    tracker.set_attitude([0, 1, 0, 0])
    with pytest.raises(core.InvalidQuaternionError, match='row 1') as err:
        tracker.set_attitudes([[1, 0, 0, 0], [2, 0, 0, 0]])
    assert err.value.reason == 'norm_out_of_tolerance'
    with pytest.raises(core.InvalidQuaternionError) as err:
        tracker.set_attitudes([[1, 0, 0, 0], [np.nan, 0, 0, 0]])
    assert err.value.reason == 'non_finite'
    np.testing.assert_array_equal(tracker.attitude, [0, 1, 0, 0])
    att, rpy = tracker.set_attitudes(np.empty((0, 4)))
    assert att.shape == (0, 4) and rpy.shape == (0, 3)


def test_accepts_is_unit_quaternion_as_an_array():
    rng = np.random.default_rng(2)
    q = random_unit(rng, 400) * rng.choice([0.0, 0.99, 0.995, 1.0, 1.01, 1.0100001, 1e250,
                                            1e-250], size=(400, 1))
    q[5, 2] = np.inf
    tracker = core.AttitudeTracker(norm_tolerance=0.01)
    expected = []
    for row in q:
        try:
            tracker.unit_quaternion(row)
            expected.append(True)
        except core.InvalidQuaternionError:
            expected.append(False)
    np.testing.assert_array_equal(tracker.accepts(q), expected)
    assert 0 < sum(expected) < len(expected)


@pytest.mark.parametrize('frame', ['body', 'base'])
def test_apply_increments_is_apply_increment_to_rounding(frame):
    rng = np.random.default_rng(3)
    d = core.from_axis_angle(rng.normal(size=(5000, 3)), rng.uniform(0, 0.3, 5000))
    d *= rng.choice([-1.0, 1.0], size=(5000, 1))
    one, many = core.AttitudeTracker(frame), core.AttitudeTracker(frame)
    one.set_attitude([0.5, 0.5, 0.5, 0.5])
    many.set_attitude([0.5, 0.5, 0.5, 0.5])
    expected = np.array([one.apply_increment(row) for row in d])
    att, rpy = many.apply_increments(d)
    np.testing.assert_allclose(att, expected, rtol=0, atol=1e-13)
    assert np.all(np.einsum('ij,ij->i', att[1:], att[:-1]) > 0)
    np.testing.assert_allclose(rpy[-1], one.rpy, rtol=0, atol=1e-12)


def test_make_continuous_keeps_a_row_after_a_zero_dot_as_the_tracker_does():
    q = np.array([[1.0, 0, 0, 0], [-1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, -1.0, 0, 0]])
    tracker = core.AttitudeTracker()
    expected = [tracker.set_attitude(row) for row in q]
    np.testing.assert_array_equal(core.make_continuous(q), expected)
    np.testing.assert_array_equal(expected[2], [0, 1, 0, 0])   # as given after dot 0


# -- CDR rows ---------------------------------------------------------------------------

def test_quaternion_rows_decode_exactly_what_the_message_decoder_does():
    rng = np.random.default_rng(4)
    q = rng.normal(size=(300, 4))
    stamps = rng.integers(-2**31 * SEC, 2**31 * SEC, 300)
    raws = [conv.encode_quaternion_stamped(int(s), 'imu_link', r) for s, r in zip(stamps, q)]
    # a big-endian copy of record 3 (another layout), another frame, bad bytes
    x, y, z, w = q[3][[1, 2, 3, 0]]
    sec, nsec = divmod(int(stamps[3]), SEC)
    text = b'imu_link\x00'
    raws[3] = b'\x00\x00\x00\x00' + np.array([sec], '>i4').tobytes() + np.array(
        [nsec, len(text)], '>u4').tobytes() + text + b'\x00' * 3 + np.array(
        [x, y, z, w], '>f8').tobytes()
    raws[4] = conv.encode_quaternion_stamped(5, 'other', q[4])
    raws[5] = raws[5][:20]
    raws[6] = raws[6][:16] + b'\xff' + raws[6][17:]           # not UTF-8
    raws[7] = raws[7][:19] + b'\x00' + raws[7][20:]           # a NUL inside the text
    fits, got_stamps, got_q = conv.decode_quaternion_stamped_rows(raws)
    assert list(np.flatnonzero(~fits)) == [3, 4, 5, 6, 7]
    for k in np.flatnonzero(fits):
        stamp, _, expected = conv.decode_quaternion_stamped(raws[k])
        assert got_stamps[k] == stamp
        assert tuple(got_q[k]) == expected
    assert conv.decode_quaternion_stamped(raws[3])[2] == (w, x, y, z)   # valid, just other


def test_rows_encode_exactly_what_the_message_encoders_do():
    rng = np.random.default_rng(5)
    v = rng.normal(size=(200, 9))
    stamps = rng.integers(-2**31 * SEC, 2**31 * SEC, 200)
    for frame in ('', 'world', 'odom_frame_0'):
        rows = conv.encode_quaternion_stamped_rows(stamps, frame, v[:, :4])
        assert [r.tobytes() for r in rows] == [
            conv.encode_quaternion_stamped(int(s), frame, q) for s, q in zip(stamps, v[:, :4])]
        rows = conv.encode_vector3_stamped_rows(stamps, frame, v[:, :3])
        assert [r.tobytes() for r in rows] == [
            conv.encode_vector3_stamped(int(s), frame, x) for s, x in zip(stamps, v[:, :3])]
    rows = conv.encode_matrix_3x3_rows(v)
    assert [r.tobytes() for r in rows] == [conv.encode_matrix_3x3(m.tolist()) for m in v]


# -- AttitudeEngine.feed_many --------------------------------------------------------------

def hostile_records(rng, name, n):
    """Return serialized QuaternionStamped with every kind of trouble, and bag times."""
    if name == 'orientation':
        q = core.from_axis_angle([0.2, 0.5, 1.0], np.linspace(0, 60, n))
        q *= rng.choice([-1.0, 1.0], size=(n, 1))
    else:
        q = core.from_axis_angle(rng.normal(size=(n, 3)), rng.uniform(0, 0.2, n))
    stamps = SEC + np.arange(n) * 10**6
    stamps[rng.integers(0, n, 20)] = 0
    raws = [conv.encode_quaternion_stamped(int(s), 'imu', r) for s, r in zip(stamps, q)]
    for i, k in enumerate(rng.choice(n, 42, replace=False)):
        kind = i % 7
        if kind == 0:
            raws[k] = b'\x00\x01\x00\x00zz'                                   # undecodable
        elif kind == 1:
            raws[k] = conv.encode_quaternion_stamped(int(stamps[k]), 'imu', q[k] * 1.5)
        elif kind == 2:                                                      # stale
            raws[k] = conv.encode_quaternion_stamped(int(stamps[k]) - SEC // 2, 'imu', q[k])
        elif kind == 3:                                                      # time jump
            raws[k] = conv.encode_quaternion_stamped(int(stamps[k]) - 5 * SEC, 'imu', q[k])
        elif kind == 4:                                 # another layout, within tolerance
            raws[k] = conv.encode_quaternion_stamped(int(stamps[k]), 'other', q[k] * 1.009)
        elif kind == 5:
            raws[k] = conv.encode_quaternion_stamped(int(stamps[k]), 'imu', [np.nan, 0, 0, 1])
        else:
            raws[k] = conv.encode_quaternion_stamped(int(stamps[k]), 'imu', [0, 0, 0, 0])
    return raws, (SEC + np.arange(n) * 10**6).tolist()


def one_by_one(engine, names, raws, times):
    """Feed every message with feed(); return its outputs (stamp, attitude, rpy, vector)."""
    names = [names] * len(raws) if isinstance(names, str) else names
    out = []
    for name, raw, t in zip(names, raws, times):
        try:
            o = engine.feed(name, raw, lambda: t)
            if o is not None:              # None: a message with no output of its own
                out.append((o.stamp_ns, o.attitude, o.rpy, o.vector))
        except Rejected:
            pass
        out += [(o.stamp_ns, o.attitude, o.rpy, o.vector)         # vector_timing stamp
                for o in engine.take_released()]
    return out


def in_pieces(engine, names, raws, times, cut):
    """Feed every message with feed_many, cut messages at a time; return one Batch."""
    names = [names] * len(raws) if isinstance(names, str) else names
    got = [feed_many(engine, names[lo:lo + cut], raws[lo:lo + cut], times[lo:lo + cut])
           for lo in range(0, len(raws), cut)]
    return Batch(*(np.concatenate(column) for column in zip(*got)))


def assert_feed_many_is_feed(settings, names, raws, times, cut, max_samples=None):
    """
    Assert feed_many gives what feed gives message by message; return both engines.

    max_samples: the most samples the attitude history keeps (vector_timing stamp).

    The same outputs in order (stamps, kinds, attitudes and signs to rounding, vectors),
    the same counts and reasons, time jumps, last stamps and IMU time reference.
    """
    single, batched = AttitudeEngine(settings), AttitudeEngine(settings)
    if max_samples:
        single.vectors.history.max_samples = batched.vectors.history.max_samples = max_samples
    expected = one_by_one(single, names, raws, times)
    got = in_pieces(batched, names, raws, times, cut)
    assert len(got.stamps) == len(expected)
    assert list(got.is_vector) == [e[3] is not None for e in expected]
    np.testing.assert_array_equal(got.stamps, [e[0] for e in expected])
    # signs included: at a step of exactly 180 degrees both paths keep the candidate
    np.testing.assert_allclose(got.attitude, np.array([e[1] for e in expected]).reshape(-1, 4),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        got.vector[got.is_vector],
        np.array([e[3] for e in expected if e[3] is not None]).reshape(-1, 3),
        rtol=1e-12, atol=1e-11)
    assert batched.stats == single.stats
    for name, s in single.stats.items():           # every message has one outcome
        assert s.received == s.accepted + s.rejected + s.ignored + s.queued
        assert s.rejected == sum(s.by_reason.values())
        assert s.queued == (len(single.vectors.pending) if name == 'vector' else 0)
    assert batched.time_jumps == single.time_jumps
    assert ({n: batched.order.last_stamp(n) for n in NAMES}
            == {n: single.order.last_stamp(n) for n in NAMES})
    assert batched.imu.reference == single.imu.reference
    assert list(batched.vectors.pending) == list(single.vectors.pending)
    if single.vectors.history is not None:
        assert batched.vectors.history.span == single.vectors.history.span
        assert len(batched.vectors.history) == len(single.vectors.history)
    return single, batched


@pytest.mark.parametrize('name', ['orientation', 'increment'])
@pytest.mark.parametrize('seed', range(4))
def test_feed_many_is_feed_one_by_one(name, seed):
    raws, times = hostile_records(np.random.default_rng(seed), name, 4000)
    single, batched = AttitudeEngine(Settings()), AttitudeEngine(Settings())
    expected = one_by_one(single, name, raws, times)
    got = in_pieces(batched, name, raws, times, 1500)
    stamps, att, rpy = got.stamps, got.attitude, got.rpy
    assert len(att) == len(expected) > 3500
    np.testing.assert_array_equal(stamps, [e[0] for e in expected])
    if name == 'orientation':
        np.testing.assert_array_equal(att, [e[1] for e in expected])
    else:
        np.testing.assert_allclose(att, [e[1] for e in expected], rtol=0, atol=1e-13)
    np.testing.assert_allclose(rpy, [e[2] for e in expected], rtol=0, atol=1e-11)
    assert batched.stats == single.stats
    assert batched.time_jumps == single.time_jumps > 0
    assert batched.order.last_stamp(name) == single.order.last_stamp(name)
    assert set(single.stats[name].by_reason) >= {'undecodable', 'stale', 'non_finite'}


def test_feed_many_of_other_inputs_is_feed():
    rng = np.random.default_rng(9)
    v = rng.normal(size=(100, 3))
    raws = [conv.encode_vector3_stamped(SEC + k, 'base_link' if k % 7 else 'cam', x)
            for k, x in enumerate(v)]
    times = list(range(100))
    latest = Settings(vector_timing='latest')        # the vectors are newer than the attitude
    single, batched = AttitudeEngine(latest), AttitudeEngine(latest)
    start = conv.encode_quaternion_stamped(1, '', [0.5, 0.5, 0.5, 0.5])
    single.feed('orientation', start, lambda: 0)
    batched.feed('orientation', start, lambda: 0)
    expected = []
    for raw in raws:
        try:
            expected.append(single.feed('vector', raw, lambda: 0).vector)
        except Rejected:
            pass
    got = feed_many(batched, 'vector', raws, times)
    np.testing.assert_array_equal(got.vector, expected)
    assert batched.stats == single.stats
    assert list(got.index) == [k for k in range(100) if k % 7]


def mixed_records(rng, n, body='base_link'):
    """
    Return (names, raws, times) of all five inputs, with trouble of each kind.

    In bursts of one input (some long, some short) with vectors among them, as recorders
    give them, and single messages of every input in between.
    """
    names, raws, times = [], [], []
    t = 7 * SEC
    ref = core.AttitudeTracker()
    burst = 0.0
    for k in range(n):
        t += int(rng.integers(1, 3)) * 10**6
        stamp = t
        trouble = rng.random() < 0.02
        if rng.random() < 0.03:
            burst = rng.choice([0.1, 0.5, 0.7, 0.9, 0.98, rng.random()])
        r = rng.random() if rng.random() < 0.2 else burst
        if rng.random() < 0.25:
            r = 0.5                                                   # a vector
        if r < 0.35:
            name = 'imu'
            omega = rng.normal(size=3)
            if trouble:
                choice = rng.integers(0, 4)
                stamp = [0, t - 3 * 10**6, t + 3 * SEC, t][choice]   # zero, stale, gap
                if choice == 3:
                    omega = [np.nan, 0.0, 0.0]
            q = ref.attitude if rng.random() < 0.9 else [0.0, 0.0, 0.0, 0.0]
            cov0 = -1.0 if rng.random() < 0.01 else 0.0
            raw = STORE.serialize_cdr(imu_msg(stamp, omega, q, cov0), 'sensor_msgs/msg/Imu')
        elif r < 0.6:
            name = 'vector'
            v = rng.normal(size=3)
            frame = body if not trouble else rng.choice(['elsewhere', '', body])
            if trouble and rng.random() < 0.5:
                v = [1.7e308, 1.7e308, 0.0] if rng.random() < 0.5 else [1e308, 1e308, 0.0]
            raw = conv.encode_vector3_stamped(stamp, frame, v)
        elif r < 0.8:
            name = 'increment'
            dq = core.from_axis_angle(rng.normal(size=3), rng.uniform(0, 0.5))
            if trouble:
                dq = dq * rng.choice([0.0, 1.5, np.inf])
            raw = conv.encode_quaternion_stamped(stamp, '', dq)
        elif r < 0.9:
            name = 'orientation'
            q = random_unit(rng, 1)[0] * rng.choice([-1.0, 1.0])
            if trouble:
                stamp = t - rng.choice([5 * SEC, SEC // 2])           # time jump, stale
            raw = conv.encode_quaternion_stamped(stamp, 'cam', q)
        else:
            name = 'rotation_matrix'
            m = core.to_matrix(random_unit(rng, 1)[0]) + (0.1 if trouble else 0.0)
            m = m + rng.normal(scale=1e-7, size=(3, 3))          # within the tolerances
            if rng.random() < 0.7:
                raw = conv.encode_matrix_3x3(m.reshape(-1).tolist())
            else:                          # other layouts: empty, or of the wrong size
                values = m.reshape(-1)[:8] if trouble and rng.random() < 0.5 else m.reshape(-1)
                raw = STORE.serialize_cdr(matrix(values, dims=()),
                                          'std_msgs/msg/Float64MultiArray')
        names.append(name)
        raws.append(raw)
        times.append(t)
    return names, raws, times


@pytest.mark.parametrize('settings', [
    Settings(),
    Settings(increment_frame='base', imu_max_dt=0.002),
    Settings(imu_mode='orientation', body_frame='cam'),
    Settings(matrix_order='column_major', matrix_tolerance=1e-3),
    # sensor frames: every input converted, per message and as arrays
    Settings(input_convention='ned_frd', gyro_bias=[0.01, 0.0, -0.02],
             mounting_rotation=core.from_axis_angle([0.2, 0.9, -0.4], 0.8).tolist()),
    Settings(input_convention='ned_frd', increment_frame='base',
             mounting_rotation=core.from_axis_angle([1.0, 0.0, 0.3], 2.5).tolist()),
])
@pytest.mark.parametrize('seed', range(3))
def test_feed_many_of_interleaved_inputs_is_feed_one_by_one(settings, seed):
    names, raws, times = mixed_records(np.random.default_rng(seed), 6000, settings.body_frame)
    single, _ = assert_feed_many_is_feed(settings, names, raws, times, 2500)
    assert single.time_jumps > 0
    reasons = {r for s in single.stats.values() for r in s.by_reason}
    imu_reason = 'bad_dt' if settings.imu_mode == 'angular_velocity' else 'no_orientation'
    assert {'stale', imu_reason, 'non_finite', 'foreign_frame', 'overflow',
            'not_orthonormal', 'wrong_size'} <= reasons
    assert single.stats['rotation_matrix'].accepted > 100


@pytest.mark.parametrize('frame', ['body', 'base'])
@pytest.mark.parametrize('n', [300, 5000])
def test_extend_restarts_the_composition_at_every_attitude(frame, n):
    rng = np.random.default_rng(n)
    absolute = rng.random(n) < 0.05
    absolute[:3] = [False, True, True]
    rows = core.from_axis_angle(rng.normal(size=(n, 3)), rng.uniform(0, 0.4, n))
    rows[absolute] = random_unit(rng, int(absolute.sum())) * 1.003
    one, many = core.AttitudeTracker(frame, norm_tolerance=0.01), core.AttitudeTracker(
        frame, norm_tolerance=0.01)
    one.set_attitude([0.0, 0.6, 0.0, 0.8])
    many.set_attitude([0.0, 0.6, 0.0, 0.8])
    expected = np.array([one.set_attitude(r) if a else one.apply_increment(r)
                         for r, a in zip(rows, absolute)])
    att, rpy = many.extend(rows, absolute)
    np.testing.assert_array_equal(att[absolute], expected[absolute])     # bit for bit
    np.testing.assert_allclose(att, expected, rtol=0, atol=1e-13)
    np.testing.assert_allclose(rpy[-1], one.rpy, rtol=0, atol=1e-12)
    with pytest.raises(core.InvalidQuaternionError, match='row 7'):
        many.extend(np.vstack([rows[:7], [[0.0, 0.0, 0.0, 0.0]]]), absolute[:8])
    np.testing.assert_array_equal(many.attitude, att[-1])


def test_rate_increments_are_the_per_sample_increments():
    rng = np.random.default_rng(11)
    omegas = rng.normal(size=(500, 3))
    omegas[3] = 0.0
    dts = rng.uniform(1e-4, 0.1, 500)
    one, many = core.AttitudeTracker(), core.AttitudeTracker()
    expected = np.array([one.integrate_angular_velocity(w, dt) for w, dt in zip(omegas, dts)])
    att, _ = many.integrate_angular_velocities(omegas, dts)
    np.testing.assert_allclose(att, expected, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(core.AttitudeTracker.rate_increments(omegas, dts)[3],
                                  [1.0, 0.0, 0.0, 0.0])
    with pytest.raises(core.InvalidInputError, match='row 2') as err:
        many.integrate_angular_velocities(omegas[:3], [0.1, 0.1, 0.0])
    assert err.value.reason == 'bad_dt'
    strict = core.AttitudeTracker(norm_tolerance=0.0)   # rate increments are trusted
    assert strict.integrate_angular_velocities(omegas, dts)[0].shape == (500, 4)


@pytest.mark.parametrize('dt, reason', [('0.1', 'bad_dt'), (b'1', 'bad_dt'), (None, 'bad_dt'),
                                        (1j, 'bad_dt'), (10 ** 400, 'overflow'),
                                        (0.0, 'bad_dt'), (float('inf'), 'bad_dt')],
                         ids=['str', 'bytes', 'none', 'complex', 'huge_int', 'zero', 'inf'])
def test_a_bad_dt_is_refused_alike_one_by_one_and_in_rows(dt, reason):
    one, many = core.AttitudeTracker(), core.AttitudeTracker()
    with pytest.raises(core.InvalidInputError) as err:
        one.integrate_angular_velocity((0.0, 0.0, 1.0), dt)
    assert err.value.reason == reason
    with pytest.raises(core.InvalidInputError) as err:
        many.integrate_angular_velocities([[0.0, 0.0, 1.0]] * 2, [0.1, dt])
    assert err.value.reason == reason
    assert one.attitude_tuple == many.attitude_tuple == (1.0, 0.0, 0.0, 0.0)


def test_is_rotation_is_what_from_matrix_accepts():
    rng = np.random.default_rng(12)
    m = core.to_matrix(random_unit(rng, 600))
    scale = rng.choice([0.0, 1e-9, 1e-7, 1e-6, 1e-3], size=(600, 1, 1))
    m += rng.normal(size=(600, 3, 3)) * scale
    m[::50] *= -1.0                                            # reflections
    m[7, 1, 2] = np.nan
    for atol in (1e-6, 1e-5, 1e-3):
        expected = []
        for x in m:
            try:
                core.from_matrix(x, atol=atol)
                expected.append(True)
            except core.InvalidRotationError:
                expected.append(False)
        np.testing.assert_array_equal(core.is_rotation(m, atol), expected)
        assert 0 < sum(expected) < len(expected)


def test_multiarray_rows_decode_exactly_what_the_message_decoder_does():
    rng = np.random.default_rng(13)
    v = rng.normal(size=(50, 9))
    raws = [conv.encode_matrix_3x3(x.tolist()) for x in v]
    raws[3] = STORE.serialize_cdr(matrix(v[3], dims=()), 'std_msgs/msg/Float64MultiArray')
    raws[4] = raws[4][:40]
    fits, dims, offset, data = conv.decode_float64_multiarray_rows(raws)
    assert list(np.flatnonzero(~fits)) == [3, 4]
    assert [tuple(d) for d in dims] == [(3, 9), (3, 3)] and offset == 0
    for k in np.flatnonzero(fits):
        assert tuple(data[k]) == conv.decode_float64_multiarray(raws[k])[2]


# -- generated streams (hypothesis chooses the structure, numpy the values) ---------------

WEIRD = [0.0, -0.0, 5e-324, 1e-310, 1e-160, 1e-9, 1.0, -1.0, 0.5, 1e154, 1e300, -1e308,
         np.nan, np.inf, -np.inf]


def generated_stream(seed, bursts):
    """Return (names, raws, times): bursts of (input, length, share of vectors, of trouble)."""
    rng = np.random.default_rng(seed)
    names, raws, times = [], [], []
    t = 50 * SEC
    last = {}

    def stamp(name, trouble):
        prev = last.get(name, t)
        ns = t if not trouble else int(rng.choice(
            [prev, 0, prev - SEC // 2, prev - 5 * SEC, (2**31 - 1) * SEC, t + 2 * SEC]))
        ns = max(ns, 0)
        if ns:
            last[name] = ns
        return ns

    def weird(n):
        return [float(rng.choice(WEIRD)) for _ in range(n)]

    for name, length, vectors, troubles in bursts:
        for _ in range(length):
            t += int(rng.integers(0, 3)) * 10**6
            kind = 'vector' if rng.random() < vectors else name
            bad = rng.random() < troubles
            if kind == 'vector':
                v = weird(3) if bad else rng.normal(size=3).tolist()
                raw = conv.encode_vector3_stamped(stamp(kind, bad), rng.choice(
                    ['', 'base_link', 'cam']) if bad else 'base_link', v)
            elif kind in ('orientation', 'increment'):
                q = weird(4) if bad else random_unit(rng, 1)[0].tolist()
                raw = conv.encode_quaternion_stamped(stamp(kind, bad), 'x', q)
            elif kind == 'imu':
                omega = weird(3) if bad else rng.normal(size=3).tolist()
                q = weird(4) if bad else random_unit(rng, 1)[0].tolist()
                raw = STORE.serialize_cdr(imu_msg(stamp(kind, bad), omega, q, 0.0),
                                          'sensor_msgs/msg/Imu')
            else:
                m = core.to_matrix(random_unit(rng, 1)[0]).reshape(-1)
                raw = conv.encode_matrix_3x3((np.array(weird(9)) if bad else m).tolist())
            if bad and rng.random() < 0.2:
                raw = raw[:int(rng.integers(1, len(raw)))]             # truncated
            names.append(kind)
            raws.append(raw)
            times.append(t)
    return names, raws, times


burst = st.tuples(st.sampled_from(['orientation', 'increment', 'imu', 'rotation_matrix']),
                  st.integers(1, 120), st.sampled_from([0.0, 0.2, 0.5]),
                  st.sampled_from([0.0, 0.0, 0.02, 0.3]))


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), bursts=st.lists(burst, min_size=1, max_size=8),
       cut=st.integers(1, 400))
def test_feed_many_is_feed_for_generated_streams(seed, bursts, cut):
    names, raws, times = generated_stream(seed, bursts)
    assert_feed_many_is_feed(Settings(), names, raws, times, cut)


# -- vector_timing stamp: the history, the queue, expiry, as arrays ------------------------

def timed_stream(rng, n, ahead_burst=0):
    """
    Return (names, raws, times): attitudes and vectors stamped around them, under trouble.

    Vectors stamped before, at, between and after the attitudes (waiting, some until they
    expire), far too old, zero; attitudes from orientation, increment and imu (whose
    samples come out of stamp order when two sources interleave), with stale stamps,
    time jumps and a clock that sometimes stands still. ahead_burst: that many vectors
    ahead of every attitude in a row (the queue bound).
    """
    names, raws, times = [], [], []
    t = 50 * SEC
    source, lag, last = 'orientation', 0, 0
    for k in range(n):
        t += int(rng.choice([0, 1, 2, 3])) * 10**6
        if rng.random() < 0.01:
            source = str(rng.choice(['orientation', 'increment', 'imu']))
        trouble = rng.random()
        if k == n // 2 and ahead_burst:
            for j in range(ahead_burst):
                names.append('vector')
                raws.append(conv.encode_vector3_stamped(t + 10 * SEC + j, 'base_link',
                                                        rng.normal(size=3).tolist()))
                times.append(t)
        if rng.random() < 0.005:
            lag = int(rng.choice([-3, -1, 0, 0, 1, 2, 7, 40, -600])) * 10**6
        if rng.random() < 0.35:
            stamp = max(t + lag + int(rng.choice([0, 10**6, rng.integers(0, 10**6)])), last)
            last = stamp
            stamp = 0 if trouble < 0.03 else stamp
            raw = conv.encode_vector3_stamped(stamp, 'base_link', rng.normal(size=3).tolist())
            names.append('vector')
        else:
            name = source if rng.random() < 0.98 else 'orientation'
            stamp = t - (10**6 if name == 'orientation' else 0)   # each source in order
            if trouble < 0.005:
                stamp -= 5 * SEC                                  # a time jump
            elif trouble < 0.015:
                stamp -= 10**8                                    # stale
            elif trouble < 0.025:
                stamp = 0
            q = random_unit(rng, 1)[0]
            if name == 'imu':
                raw = STORE.serialize_cdr(imu_msg(stamp, rng.normal(size=3).tolist(),
                                                  q.tolist(), 0.0), 'sensor_msgs/msg/Imu')
            elif name == 'increment':
                dq = core.from_axis_angle(rng.normal(size=3), 0.01)
                raw = conv.encode_quaternion_stamped(stamp, 'x', dq.tolist())
            else:
                raw = conv.encode_quaternion_stamped(stamp, 'x', q.tolist())
            names.append(name)
        raws.append(raw)
        times.append(t)
    return names, raws, times


TIMED = Settings(vector_timing='stamp', attitude_history=0.5, vector_timeout=0.01)


@pytest.fixture
def timed_spans(monkeypatch):
    """Count the spans the arrays took under vector_timing stamp (the path tested)."""
    from quat_tools.engine import VectorQueue
    calls = []
    apply = VectorQueue.apply_rows

    def counted(self, plan, attitudes):
        calls.append(plan.received)
        return apply(self, plan, attitudes)
    monkeypatch.setattr(VectorQueue, 'apply_rows', counted)
    return calls


@pytest.mark.parametrize('settings', [
    TIMED,
    TIMED.replace(attitude_history=0.004),               # shorter than the waits
    TIMED.replace(vector_timeout=0.1, imu_mode='orientation'),
    TIMED.replace(input_convention='ned_frd', increment_frame='base'),
    (TIMED, 7),                                           # a history of 7 samples at most
])
@pytest.mark.parametrize('seed', range(3))
@pytest.mark.parametrize('cut', [7, 300, 5000])
def test_feed_many_with_stamp_timing_is_feed_one_by_one(settings, seed, cut, timed_spans):
    settings, max_samples = settings if isinstance(settings, tuple) else (settings, None)
    names, raws, times = timed_stream(np.random.default_rng(seed), 5000)
    single, _ = assert_feed_many_is_feed(settings, names, raws, times, cut, max_samples)
    stats = single.stats['vector']
    assert {'too_old', 'reset'} <= set(stats.by_reason)
    assert ('future' in stats.by_reason) == (settings.vector_timeout < 0.04)
    assert stats.accepted > 500
    if cut > MIN_BATCH:
        assert sum(timed_spans) > stats.received / 2      # most went through the arrays


def test_the_queue_bound_under_stamp_timing_is_feed(timed_spans):
    names, raws, times = timed_stream(np.random.default_rng(5), 3000,
                                      ahead_burst=MAX_QUEUED + 50)
    settings = TIMED.replace(vector_timeout=0.2)
    single, _ = assert_feed_many_is_feed(settings, names, raws, times, 2000)
    assert single.stats['vector'].by_reason['queue_full'] >= 50
    assert sum(timed_spans) > 500


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 1500), cut=st.integers(1, 600),
       history=st.sampled_from([0.002, 0.03, 10.0]),
       timeout=st.sampled_from([0.0, 0.003, 0.05]))
def test_feed_many_with_stamp_timing_is_feed_for_generated_streams(
        seed, n, cut, history, timeout):
    names, raws, times = timed_stream(np.random.default_rng(seed), n)
    assert_feed_many_is_feed(TIMED.replace(attitude_history=history, vector_timeout=timeout),
                             names, raws, times, cut)
