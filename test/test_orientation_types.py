"""
Orientation from the message types robots publish: poses, odometry and /tf.

Per message, in blocks, and through attitude_tool on real bags.

The bytes are rosbags' serialization of each type (an independent encoder), so the
decoders are checked against the real layout; a bag of each type must give exactly the
stream that the same attitudes as QuaternionStamped give.
"""

from bag_factory import (orientation_msg, ORIENTATION_MSGTYPES, read_bag, SEC, STORE, vector,
                         write_bag)
from helpers import tool
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from quat_tools import conversions as conv, core
from quat_tools.batch import feed_many
from quat_tools.engine import AttitudeEngine, Ignored, Rejected
from quat_tools.inputs import INPUTS, orientation_type_of, ORIENTATION_TYPES
from quat_tools.parameters import offline_settings, ParameterError, Settings

KINDS = list(ORIENTATION_MSGTYPES)
POSE_KINDS = [k for k in KINDS if k != 'TFMessage']


def serialized(kind, q, ns, **kw):
    return bytes(STORE.serialize_cdr(orientation_msg(kind, q, ns, **kw),
                                     ORIENTATION_MSGTYPES[kind]))


def attitudes(n=60, seed=5):
    """Return n attitudes of a tumble, each of a random sign."""
    rng = np.random.default_rng(seed)
    q = core.from_axis_angle([0.2, 1.0, 0.3], 0.21 * np.arange(n))
    return q * rng.choice([-1.0, 1.0], size=(n, 1))


def test_the_types_are_the_parameter_choices_and_the_real_type_names():
    assert ORIENTATION_TYPES == ORIENTATION_MSGTYPES
    for name, msgtype in ORIENTATION_TYPES.items():
        assert orientation_type_of(msgtype) == name
        assert msgtype in STORE.types               # the real ROS 2 type of that name
    assert orientation_type_of('geometry_msgs/msg/Vector3Stamped') is None
    assert orientation_type_of('other_msgs/msg/PoseStamped') is None
    assert INPUTS['orientation'].msgtypes[0] == 'geometry_msgs/msg/QuaternionStamped'


@pytest.mark.parametrize('kind', POSE_KINDS)
def test_decode_orientation_reads_the_real_layout(kind):
    for k, q in enumerate(attitudes(12)):
        raw = serialized(kind, q, 7 * SEC + k, frame=f'frame_{k}', child=f'child{k}' * k,
                         seed=k)
        stamp, frame, child, got = conv.decode_orientation(raw, ORIENTATION_TYPES[kind])
        assert stamp == 7 * SEC + k and frame == f'frame_{k}'
        assert child == (f'child{k}' * k if kind in ('TransformStamped', 'Odometry') else '')
        assert got == tuple(q)                       # bit for bit
        with pytest.raises(conv.CdrError):           # every truncation is refused
            conv.decode_orientation(raw[:-1], ORIENTATION_TYPES[kind])


@pytest.mark.parametrize('kind', POSE_KINDS)
def test_rows_equal_the_per_message_decoder(kind):
    msgtype = ORIENTATION_TYPES[kind]
    qs = attitudes(40)
    raws = [serialized(kind, q, SEC + k, seed=k) for k, q in enumerate(qs)]
    raws[7] = serialized(kind, qs[7], SEC + 7, frame='another_frame')   # another layout
    raws[9] = raws[9][:-3]                                              # truncated
    fits, stamps, values = conv.decode_orientation_rows(raws, msgtype)
    assert fits.tolist() == [k not in (7, 9) for k in range(40)]
    for k in np.flatnonzero(fits):
        stamp, _, _, q = conv.decode_orientation(raws[k], msgtype)
        assert stamps[k] == stamp and tuple(values[k]) == q


def test_tf_message_takes_the_base_to_body_transform_and_ignores_the_rest():
    q = attitudes(1)[0]
    raw = serialized('TFMessage', q, 3 * SEC, others=4)
    transforms = conv.decode_tf_message(raw)
    assert len(transforms) == 5
    assert transforms[2] == (3 * SEC, 'world', 'base_link', tuple(q))
    assert [t[1] for t in transforms] == ['other_0', 'other_1', 'world', 'other_2', 'other_3']

    settings = Settings(orientation_type='TFMessage')
    engine = AttitudeEngine(settings)
    out = engine.feed('orientation', raw, lambda: 0)
    assert out.stamp_ns == 3 * SEC
    np.testing.assert_allclose(abs(np.dot(out.attitude, q)), 1.0, rtol=0, atol=1e-15)
    # a message of other transforms only (and one reversed) is ignored, not rejected
    others = serialized('TFMessage', q, 4 * SEC, frame='base_link', child='world')
    with pytest.raises(Ignored) as info:
        engine.feed('orientation', others, lambda: 0)
    assert info.value.reason == 'other_transforms'
    assert 'no world -> base_link transform among the 3' in info.value.detail
    stats = engine.stats['orientation']
    assert (stats.received, stats.accepted, stats.rejected, stats.ignored) == (2, 1, 0, 1)
    assert not stats.by_reason
    # a frame pair of the settings' frames is the one taken
    mine = AttitudeEngine(settings.replace(base_frame='odom', body_frame='imu'))
    raw = serialized('TFMessage', q, 5 * SEC, frame='odom', child='imu')
    assert mine.feed('orientation', raw, lambda: 0).stamp_ns == 5 * SEC
    with pytest.raises(Ignored):
        mine.feed('orientation', serialized('TFMessage', q, 6 * SEC), lambda: 0)


def test_tf_message_with_several_matching_transforms_takes_the_last():
    a, b = attitudes(2)
    msg = orientation_msg('TFMessage', a, 2 * SEC)
    msg.transforms.append(orientation_msg('TransformStamped', b, 2 * SEC + 5))
    raw = bytes(STORE.serialize_cdr(msg, 'tf2_msgs/msg/TFMessage'))
    out = AttitudeEngine(Settings(orientation_type='TFMessage')).feed('orientation', raw,
                                                                      lambda: 0)
    assert out.stamp_ns == 2 * SEC + 5
    np.testing.assert_allclose(abs(np.dot(out.attitude, b)), 1.0, rtol=0, atol=1e-15)


def test_bad_tf_messages_are_rejected_with_their_reason():
    engine = AttitudeEngine(Settings(orientation_type='TFMessage'))
    good = serialized('TFMessage', attitudes(1)[0], SEC)
    cases = {
        'undecodable': good[:-1],
        'oversized': good[:4] + (10**6).to_bytes(4, 'little') + good[8:],
    }
    for reason, raw in cases.items():
        with pytest.raises(Rejected) as info:
            engine.feed('orientation', raw, lambda: 0)
        assert info.value.reason == reason and not isinstance(info.value, Ignored)
    zero = serialized('TFMessage', [0.0, 0.0, 0.0, 0.0], 2 * SEC)
    with pytest.raises(Rejected) as info:
        engine.feed('orientation', zero, lambda: 0)
    assert info.value.reason == 'zero_norm'
    assert engine.stats['orientation'].rejected == 3


@pytest.mark.parametrize('kind', KINDS)
def test_feed_many_equals_feed_for_every_type(kind):
    settings = Settings(orientation_type=kind)
    qs = attitudes(80)
    raws = [serialized(kind, q, SEC + k * 10**7, seed=k) for k, q in enumerate(qs)]
    raws[30] = serialized(kind, [np.nan, 0.0, 0.0, 1.0], SEC + 30 * 10**7)
    raws[50] = serialized(kind, qs[50], SEC + 10**7)                  # stale
    if kind == 'TFMessage':
        raws[60] = serialized(kind, qs[60], SEC + 60 * 10**7, frame='map')   # ignored
    single, batched = AttitudeEngine(settings), AttitudeEngine(settings)
    outputs = []
    for k, raw in enumerate(raws):
        try:
            outputs.append((k, single.feed('orientation', raw, lambda: 0)))
        except Rejected:
            continue
    batch = feed_many(batched, 'orientation', raws, [0] * len(raws))
    assert batch.index.tolist() == [k for k, _ in outputs]
    assert batched.stats == single.stats
    stats = single.stats['orientation']
    assert stats.by_reason == {'non_finite': 1, 'stale': 1}
    assert stats.ignored == (1 if kind == 'TFMessage' else 0)
    assert stats.received == stats.accepted + stats.rejected + stats.ignored == 80
    np.testing.assert_array_equal(batch.attitude, [o.attitude for _, o in outputs])
    # sign-continuous, and the recorded attitudes up to sign
    assert (np.sum(batch.attitude[1:] * batch.attitude[:-1], axis=1) > 0).all()
    dots = np.abs(np.sum(batch.attitude * qs[batch.index], axis=1))
    np.testing.assert_allclose(dots, 1.0, rtol=0, atol=1e-15)


def test_orientation_type_is_a_node_parameter_refused_offline_with_the_reason():
    with pytest.raises(ParameterError, match="read from the bag's connection"):
        offline_settings({'orientation_type': 'Odometry'})
    with pytest.raises(ParameterError, match='orientation_type must be one of'):
        Settings(orientation_type='Pose')


def type_bag(path, kind, storage, qs, topic):
    records = []
    for k, q in enumerate(qs):
        records.append((topic, 10 * SEC + k * 10**7,
                        orientation_msg(kind, q, 20 * SEC + k * 10**7, seed=k)))
        if k % 3 == 1:
            records.append(('/vector', 10 * SEC + k * 10**7 + 1,
                            vector([1.0, 0.5, 0.0], 20 * SEC + k * 10**7 + 1)))
    return write_bag(path, records, storage, types={topic: ORIENTATION_MSGTYPES[kind]})


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
@pytest.mark.parametrize('kind', KINDS)
def test_process_a_bag_of_each_type_gives_the_quaternion_stream(tmp_path, kind, storage):
    qs = attitudes(50)
    reference = type_bag(tmp_path / 'reference', 'QuaternionStamped', storage, qs,
                         '/orientation')
    topic = {'Odometry': '/odom', 'TFMessage': '/tf'}.get(kind, '/orientation')
    bag = type_bag(tmp_path / 'bag', kind, storage, qs, topic)
    args = ['--orientation-topic', topic] if topic != '/orientation' else []
    assert tool('process', reference, tmp_path / 'ref_out').returncode == 0
    run = tool('process', bag, tmp_path / 'out', *args)
    assert run.returncode == 0, run.stderr
    assert f'{topic} 50' in run.stdout
    expected, got = read_bag(tmp_path / 'ref_out'), read_bag(tmp_path / 'out')
    assert sorted(got) == sorted(expected)
    for name in expected:
        assert [t for t, _ in got[name]] == [t for t, _ in expected[name]]
        mine = np.array([values(m) for _, m in got[name]])
        theirs = np.array([values(m) for _, m in expected[name]])
        if name in ('/attitude', '/vector_rotated'):        # bit for bit
            np.testing.assert_array_equal(mine, theirs)
        else:                        # rpy and matrix: to rounding (the batch path's)
            np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-12)


def values(msg):
    for field in ('quaternion', 'vector'):
        if hasattr(msg, field):
            part = getattr(msg, field)
            return [getattr(part, c) for c in 'xyzw' if hasattr(part, c)]
    return list(msg.data)


def test_a_tf_bag_counts_the_messages_without_the_transform_as_ignored(tmp_path):
    qs = attitudes(20)
    records = [('/tf', SEC + k,
                orientation_msg('TFMessage', q, SEC + k, frame='map' if k % 4 else 'world'))
               for k, q in enumerate(qs)]
    bag = write_bag(tmp_path / 'tf', records, types={'/tf': 'tf2_msgs/msg/TFMessage'})
    run = tool('process', bag, tmp_path / 'out', '--orientation-topic', '/tf')
    assert run.returncode == 0, run.stderr
    assert 'ignored 15 messages not for this run' in run.stdout
    assert 'without use_magnetometer): /tf 15' in run.stdout
    assert 'rejected 0 messages' in run.stdout
    assert len(read_bag(tmp_path / 'out')['/attitude']) == 5


def test_a_topic_of_a_type_no_input_reads_is_one_line(tmp_path):
    records = [('/orientation', SEC, vector([1.0, 0.0, 0.0], SEC))]
    bag = write_bag(tmp_path / 'bag', records,
                    types={'/orientation': 'geometry_msgs/msg/Vector3Stamped'})
    run = tool('process', bag, tmp_path / 'out')
    assert run.returncode == 2 and 'Traceback' not in run.stderr
    assert run.stderr.count('\n') == 1
    assert ('topic /orientation has message type geometry_msgs/msg/Vector3Stamped; the '
            'orientation input reads geometry_msgs/msg/QuaternionStamped or') in run.stderr


def test_the_no_input_error_names_an_odometry_topic_to_map(tmp_path):
    records = [('/odom', SEC, orientation_msg('Odometry', [1.0, 0, 0, 0], SEC))]
    bag = write_bag(tmp_path / 'bag', records, types={'/odom': 'nav_msgs/msg/Odometry'})
    run = tool('process', bag, tmp_path / 'out')
    assert run.returncode == 2
    assert 'map a topic to an input, e.g. --orientation-topic /odom' in run.stderr


@pytest.mark.parametrize('kind', KINDS)
@given(data=st.data())
@settings(max_examples=60, deadline=None)
def test_mangled_bytes_of_every_type_are_rejected_never_raised(kind, data):
    """Random byte edits, truncations, extensions: an Output or a Rejected, never more."""
    qs = attitudes(20, seed=data.draw(st.integers(0, 10)))
    raws = [serialized(kind, q, SEC + k, seed=k) for k, q in enumerate(qs)]
    for k in data.draw(st.lists(st.integers(0, 19), max_size=8)):
        raw = bytearray(raws[k])
        edit = data.draw(st.sampled_from(['flip', 'cut', 'grow', 'length']))
        if edit == 'grow' or not raw:             # (an earlier cut may have emptied it)
            raw += bytes(data.draw(st.integers(1, 64)))
        elif edit == 'flip':
            at = data.draw(st.integers(0, len(raw) - 1))
            raw[at] = data.draw(st.integers(0, 255))
        elif edit == 'cut':
            raw = raw[:data.draw(st.integers(0, len(raw) - 1))]
        else:                                     # a string or sequence length field
            at = data.draw(st.sampled_from([4, 12, 16, 20, 24]))
            raw[at:at + 4] = data.draw(st.integers(0, 2**32 - 1)).to_bytes(4, 'little')
        raws[k] = bytes(raw)
    config = Settings(orientation_type=kind)
    single, batched = AttitudeEngine(config), AttitudeEngine(config)
    accepted = []
    for k, raw in enumerate(raws):
        try:
            out = single.feed('orientation', raw, lambda: 0)
        except Rejected:
            continue
        accepted.append(k)
        assert np.all(np.isfinite(out.attitude))
        assert abs(np.linalg.norm(out.attitude) - 1.0) < 1e-12
    batch = feed_many(batched, 'orientation', raws, [0] * len(raws))
    assert batch.index.tolist() == accepted
    assert batched.stats == single.stats
    stats = single.stats['orientation']
    assert stats.received == stats.accepted + stats.rejected + stats.ignored == 20
