"""
mounting_from_tf: the sensor frames' mountings taken from the static transforms.

Offline through the real console script on bags written by rosbags: the mounting from a
bag's /tf_static gives the output of mounting_rotation, bit for bit; a transform that
comes late leaves the messages before it ``no_mounting``; a changed one is refused; chains
compose as tf2 composes them. The engine's rules per message beside it.
"""

from bag_factory import imu, raw_bag, SEC, tf_static, write_bag
from helpers import tool
import numpy as np
import pytest
from quat_tools import conversions as conv, core
from quat_tools.engine import AttitudeEngine, Rejected
from quat_tools.parameters import Settings
from scipy.spatial.transform import Rotation

MS = 10**6
T0 = 100 * SEC
MOUNT = (0.7071067811865476, 0.0, 0.0, 0.7071067811865476)     # 90 degrees about z
MOUNT_PARAM = '[0.7071067811865476, 0.0, 0.0, 0.7071067811865476]'


def imu_records(n=400, start=0, frame='imu_link', mode='angular_velocity'):
    """Imu messages every 5 ms: changing rates, and an orientation turning about x and y."""
    rng = np.random.default_rng(7)
    omega = rng.normal(scale=0.8, size=(n, 3))
    out = []
    for k in range(start, n):
        t = T0 + k * 5 * MS
        q = core.from_axis_angle([1.0, 1.0, 0.0], 0.01 * k)
        out.append(('/imu', t, imu(t, omega=omega[k], q=q, frame=frame)))
    return out


def raw_topic(bag, topic):
    """Return [(bag_ns, bytes)] of a topic, the bytes as written."""
    return raw_bag(bag).get(topic, [])


def process(tmp_path, name, records, *params):
    bag = write_bag(tmp_path / f'in_{name}', records)
    out = tmp_path / f'out_{name}'
    args = ['process', bag, out]
    for p in params:
        args += ['-p', p]
    run = tool(*args)
    assert run.returncode == 0, run.stderr
    assert 'Traceback' not in run.stderr
    return out, run


@pytest.mark.parametrize('mode', ['angular_velocity', 'orientation'])
def test_a_static_mounting_is_mounting_rotation_bit_for_bit(tmp_path, mode):
    static = ('/tf_static', T0 - SEC, tf_static([('base_link', 'imu_link', MOUNT)], T0))
    mounted, _ = process(tmp_path, 'tf', [static] + imu_records(), f'imu_mode:={mode}',
                         'mounting_from_tf:=true')
    given, _ = process(tmp_path, 'param', imu_records(), f'imu_mode:={mode}',
                       f'mounting_rotation:={MOUNT_PARAM}')
    plain, _ = process(tmp_path, 'none', imu_records(), f'imu_mode:={mode}')
    for topic in ('/attitude', '/rpy'):
        assert raw_topic(mounted, topic) == raw_topic(given, topic)
        assert len(raw_topic(mounted, topic)) == 400
    assert raw_topic(mounted, '/attitude') != raw_topic(plain, '/attitude')


def test_a_late_transform_rejects_what_came_before_it_then_mounts(tmp_path):
    # offline the bag's /tf_static counts from its bag time on, as live: not read ahead
    records = imu_records()
    late = ('/tf_static', T0 + 100 * 5 * MS - 1,
            tf_static([('base_link', 'imu_link', MOUNT)], T0))
    mounted, run = process(tmp_path, 'late', records[:100] + [late] + records[100:],
                           'mounting_from_tf:=true')
    assert 'no_mounting 100' in run.stdout + run.stderr
    given, _ = process(tmp_path, 'after', records[100:], f'mounting_rotation:={MOUNT_PARAM}')
    assert raw_topic(mounted, '/attitude') == raw_topic(given, '/attitude')
    assert len(raw_topic(mounted, '/attitude')) == 300


def test_a_changed_mounting_is_refused_by_name_and_the_first_kept(tmp_path):
    records = imu_records()
    first = ('/tf_static', T0 - SEC, tf_static([('base_link', 'imu_link', MOUNT)]))
    other = core.from_axis_angle([0.0, 0.0, 1.0], 0.1)
    changed = ('/tf_static', T0 + 200 * 5 * MS - 1,
               tf_static([('base_link', 'imu_link', other)]))
    again = ('/tf_static', T0 + 300 * 5 * MS - 1,
             tf_static([('base_link', 'imu_link', MOUNT)]))
    mounted, run = process(tmp_path, 'changed',
                           [first] + records[:200] + [changed] + records[200:300] + [again]
                           + records[300:], 'mounting_from_tf:=true')
    assert 'mounting_changed 1' in run.stdout + run.stderr
    # the same run with the first transform sent again in place of the changed one
    same = (changed[0], changed[1], first[2])
    kept, run = process(tmp_path, 'kept', [first] + records[:200] + [same] + records[200:300]
                        + [again] + records[300:], 'mounting_from_tf:=true')
    assert 'mounting_changed' not in run.stdout + run.stderr
    assert raw_topic(mounted, '/attitude') == raw_topic(kept, '/attitude')
    assert len(raw_topic(kept, '/attitude')) == 400


def test_without_mounting_from_tf_static_transforms_are_ignored(tmp_path):
    static = ('/tf_static', T0 - SEC, tf_static([('base_link', 'imu_link', MOUNT)]))
    out, run = process(tmp_path, 'off', [static] + imu_records())
    plain, _ = process(tmp_path, 'plain', imu_records())
    assert raw_topic(out, '/attitude') == raw_topic(plain, '/attitude')


def feed(engine, name, raw, t=T0):
    return engine.feed(name, raw, lambda: t)


def test_chains_vectors_and_frames_without_a_mounting():
    engine = AttitudeEngine(Settings(mounting_from_tf=True, imu_mode='orientation',
                                     vector_timing='latest'))
    a = core.from_axis_angle([0.0, 1.0, 0.0], 0.4)
    b = core.from_axis_angle([1.0, 0.0, 0.0], -1.1)
    q_imu = core.from_axis_angle([0.3, -0.2, 0.9], 2.0)
    tf = conv.encode_tf_message                                     # one transform each
    msg = lambda ns, frame, q: conv.encode_imu(ns, frame, conv.imu_values(   # noqa: E731
        q, np.zeros(9), np.zeros(24)))
    # nothing known yet: rejected as no_mounting, never taken with the identity
    for frame in ('imu_link', ''):
        with pytest.raises(Rejected) as info:
            feed(engine, 'imu', msg(T0, frame, q_imu))
        assert info.value.reason == 'no_mounting'
    # a chain base_link -> mount -> imu_link, in either order, composes as tf2 does
    assert feed(engine, 'tf_static', tf(0, 'mount', 'imu_link', b)) is None
    with pytest.raises(Rejected):
        feed(engine, 'imu', msg(T0, 'imu_link', q_imu))
    assert feed(engine, 'tf_static', tf(0, 'base_link', 'mount', a)) is None
    out = feed(engine, 'imu', msg(T0 + MS, 'imu_link', q_imu))
    m = Rotation.from_quat(a[[1, 2, 3, 0]]) * Rotation.from_quat(b[[1, 2, 3, 0]])
    want = Rotation.from_quat(q_imu[[1, 2, 3, 0]]) * m.inv()        # q_AS q_BS*
    assert Rotation.from_quat(np.array(out.attitude)[[1, 2, 3, 0]]).approx_equal(
        want, atol=1e-12)
    # the body frame itself needs no transform
    out = feed(engine, 'imu', msg(T0 + 2 * MS, 'base_link', q_imu))
    np.testing.assert_allclose(np.abs(np.dot(out.attitude, q_imu)), 1.0, atol=1e-15)
    # a vector in a mounted sensor frame is that sensor's: turned by the mounting first
    # (the attitude is q_imu now: the last imu message was the body's own)
    v = (0.3, -1.2, 2.0)
    body = Rotation.from_quat(q_imu[[1, 2, 3, 0]])
    out = feed(engine, 'vector', conv.encode_vector3_stamped(T0 + 3 * MS, 'imu_link', v))
    np.testing.assert_allclose(out.vector, (body * m).apply(v), atol=1e-12)
    out = feed(engine, 'vector', conv.encode_vector3_stamped(T0 + 3 * MS, '', v))
    np.testing.assert_allclose(out.vector, body.apply(v), atol=1e-12)
    with pytest.raises(Rejected) as info:
        feed(engine, 'vector', conv.encode_vector3_stamped(T0 + 4 * MS, 'camera', v))
    assert info.value.reason == 'no_mounting'
    stats = engine.stats
    assert (stats['tf_static'].accepted, stats['imu'].by_reason['no_mounting']) == (2, 3)
    # static transforms order nothing in time: an older stamp is no stale message
    other = core.from_axis_angle([0.0, 0.0, 1.0], 0.5)
    assert feed(engine, 'tf_static', tf(T0 + 50 * SEC, 'base_link', 'lidar', other)) is None
    assert feed(engine, 'tf_static', tf(T0 + 49 * SEC, 'base_link', 'gps', other)) is None
    assert engine.stats['tf_static'].rejected == 0 and engine.time_jumps == 0
    # a reset keeps the mountings: static transforms are the robot's, not the stream's
    engine.reset()
    assert feed(engine, 'imu', msg(T0 + 5 * MS, 'imu_link', q_imu)) is not None


@pytest.mark.parametrize('mode', ['angular_velocity', 'orientation', 'fused'])
@pytest.mark.parametrize('cut', [1000, 37])
def test_feed_many_is_feed_under_mounting_from_tf(mode, cut):
    # imu messages in two sensor frames, one unknown until late, a chain that completes,
    # a changed transform, vectors in the body and a sensor frame: both paths the same
    from test_batch import assert_feed_many_is_feed
    rng = np.random.default_rng(11)
    a = core.from_axis_angle([0.0, 0.0, 1.0], 0.6)
    b = core.from_axis_angle([0.0, 1.0, 0.0], -0.3)
    names, raws, times = [], [], []

    def add(name, raw, t):
        names.append(name)
        raws.append(raw)
        times.append(t)
    for k in range(600):
        t = T0 + k * 5 * MS
        if k in (0, 250, 400, 450):
            link = {0: ('base_link', 'imu_link', a), 250: ('mount', 'imu2', b),
                    400: ('base_link', 'mount', a), 450: ('base_link', 'imu_link', b)}[k]
            add('tf_static', conv.encode_tf_message(0, *link), t)
        # stretches of one frame, long enough for the batch path to take them as arrays
        frame = 'imu2' if (k // 40) % 3 == 0 else 'imu_link'
        q = core.from_axis_angle([1.0, 0.0, 0.0], 0.002 * k)
        motion = np.concatenate([rng.normal(scale=0.5, size=3), np.zeros(9),
                                 [0.1, 0.2, 9.8] + rng.normal(scale=0.01, size=3),
                                 np.zeros(9)])
        add('imu', conv.encode_imu(t, frame, conv.imu_values(q, np.zeros(9), motion)), t)
        if k % 7 == 0 and (k // 40) % 3 == 2:     # not inside the imu2 stretches
            add('vector', conv.encode_vector3_stamped(t, 'imu2' if k % 2 else '',
                                                      rng.normal(size=3).tolist()), t)
    settings = Settings(mounting_from_tf=True, imu_mode=mode, vector_timing='latest')
    single, batched = assert_feed_many_is_feed(settings, names, raws, times, cut)
    stats = single.stats
    assert stats['imu'].by_reason['no_mounting'] > 50 and stats['imu'].accepted > 300
    assert stats['tf_static'].by_reason == {'mounting_changed': 1}
    assert stats['vector'].by_reason['no_mounting'] > 5 and stats['vector'].accepted > 10
