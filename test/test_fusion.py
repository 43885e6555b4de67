"""
imu_mode fused: gyro, accelerometer and magnetometer fused into an attitude that does not drift.

Synthetic sensors with known truth (scipy's Rotation as the oracle), the BROAD excerpt with
its optical ground truth (the BROAD error definitions written out here), the rejections
with their reasons, the frames, the magnetometer's timing and declination, and the
per-message path against the batch path (what the node does against what process does).
"""

import math
import re

from helpers import fed_one_by_one
import numpy as np
import pytest
from quat_tools import conversions as conv, sample_data
from quat_tools.batch import feed_many
from quat_tools.engine import AttitudeEngine, Rejected
from quat_tools.fusion import STANDARD_GRAVITY
from quat_tools.parameters import ParameterError, Settings
from scipy.spatial.transform import Rotation

G = STANDARD_GRAVITY
FS = 100.0
PERIOD_NS = 10_000_000
T0 = 5_000_000_000
FUSED = {'imu_mode': 'fused'}


def imu_raw(stamp, gyro, acc):
    values = [0.0, 0.0, 0.0, 1.0, -1.0] + [0.0] * 8 + list(gyro) + [0.0] * 9 + list(acc) + \
        [0.0] * 9
    return conv.encode_imu(stamp, 'imu_link', values)


def mag_raw(stamp, field_tesla):
    return bytes(conv.encode_magnetic_field_rows([stamp], 'imu_link', [field_tesla])[0])


def static(r, seconds, bias=(0.0, 0.0, 0.0), noise=0.0, seed=0, start=T0):
    """IMU messages of a sensor held still at rotation r: (stamps, raws)."""
    rng = np.random.default_rng(seed)
    n = int(seconds * FS) + 1
    acc = r.inv().apply([0.0, 0.0, G])
    stamps = [start + k * PERIOD_NS for k in range(n)]
    raws = [imu_raw(t, np.add(bias, rng.normal(0.0, noise, 3)) if noise else bias,
                    acc + (rng.normal(0.0, noise * 5, 3) if noise else 0.0))
            for t in stamps]
    return stamps, raws


def feed_all(engine, names, raws, stamps):
    """Feed one by one; return the attitudes of the outputs (None for mag, rejected)."""
    out = []
    for name, raw, t in zip(names, raws, stamps):
        try:
            o = engine.feed(name, raw, lambda t=t: t)
        except Rejected:
            o = None
        out.append(None if o is None else o)
    return out


def rot(q):
    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w])


def inclination_deg(q, truth):
    """Return the inclination error (BROAD's) of q against the truth, degrees."""
    x, y, z, w = (truth.inv() * q).as_quat()
    return math.degrees(2.0 * math.acos(min(1.0, math.sqrt(w * w + z * z))))


# -- levelling, rest, slow turns -----------------------------------------------------------

@pytest.mark.parametrize('rpy', [(math.pi, 0.0, 0.0), (0.5, 0.0, 0.0), (0.0, 0.3, 0.0),
                                 (0.5, 0.3, 0.0), (-2.0, 1.2, 0.0)])
def test_the_first_output_of_a_static_sensor_is_levelled_from_gravity(rpy):
    truth = Rotation.from_euler('xyz', rpy)
    stamps, raws = static(truth, 0.0)
    (out,) = feed_all(AttitudeEngine(Settings(**FUSED)), ['imu'], raws, stamps)
    assert inclination_deg(rot(out.attitude), truth) < 2.0
    assert abs(rot(out.attitude).as_euler('xyz')[2]) < 1e-9     # 6D: yaw 0 at start
    if rpy[1] == 0.0:                                             # so it is the truth
        assert truth.inv() * rot(out.attitude) is not None
        assert (truth.inv() * rot(out.attitude)).magnitude() < math.radians(2.0)


def test_upside_down_starts_at_roll_180_not_at_the_identity():
    stamps, raws = static(Rotation.from_euler('x', math.pi), 0.0)
    (out,) = feed_all(AttitudeEngine(Settings(**FUSED)), ['imu'], raws, stamps)
    roll, pitch, _ = out.rpy
    assert abs(abs(roll) - math.pi) < math.radians(2.0) and abs(pitch) < math.radians(2.0)


def test_sixty_seconds_at_rest_with_a_bias_of_0_01_rad_s_stay_within_half_a_degree():
    stamps, raws = static(Rotation.identity(), 60.0, bias=(0.004, -0.006, 0.01), noise=0.003)
    engine = AttitudeEngine(Settings(**FUSED))
    outs = feed_all(engine, ['imu'] * len(raws), raws, stamps)
    assert abs(math.degrees(outs[-1].rpy[2])) < 0.5
    # and integrated alone, the gyro turns by 60 s times the bias (0.73 rad)
    gyro = feed_all(AttitudeEngine(Settings()), ['imu'] * len(raws), raws, stamps)
    assert rot(gyro[-1].attitude).magnitude() == pytest.approx(
        60 * math.sqrt(0.004**2 + 0.006**2 + 0.01**2), rel=0.02)
    assert engine.fusion.counts['rest'] > 0.9 * len(raws)
    np.testing.assert_allclose(engine.fusion.bias, [0.004, -0.006, 0.01], atol=1e-3)


def turning(rate, seconds, noise=0.003, seed=1):
    """Return (stamps, raws) of a level sensor turning about z at a constant rate."""
    rng = np.random.default_rng(seed)
    n = int(seconds * FS) + 1
    stamps = [T0 + k * PERIOD_NS for k in range(n)]
    raws = [imu_raw(t, (rng.normal(0, noise), rng.normal(0, noise), rate + rng.normal(0, noise)),
                    (rng.normal(0, 0.015), rng.normal(0, 0.015), G + rng.normal(0, 0.015)))
            for t in stamps]
    return stamps, raws


def test_a_slow_constant_turn_is_not_taken_for_rest():
    """0.02 rad/s for 60 s: 1.2 rad of yaw, within 2% (a bias would have stopped it)."""
    stamps, raws = turning(0.02, 60.0)
    engine = AttitudeEngine(Settings(**FUSED))
    outs = feed_all(engine, ['imu'] * len(raws), raws, stamps)
    assert outs[-1].rpy[2] == pytest.approx(1.2, rel=0.02)
    assert engine.fusion.counts['rest'] == 0


def test_a_turn_below_the_bias_clip_is_taken_for_a_bias_as_documented():
    """The limit, pinned: 0.01 rad/s (below fusion_bias_clip 0.015) is learnt as a bias."""
    stamps, raws = turning(0.01, 60.0)
    outs = feed_all(AttitudeEngine(Settings(**FUSED)), ['imu'] * len(raws), raws, stamps)
    assert outs[-1].rpy[2] < 0.3 * 0.6
    clipped = AttitudeEngine(Settings(**FUSED, fusion_bias_clip=0.005))
    outs = feed_all(clipped, ['imu'] * len(raws), raws, stamps)
    assert outs[-1].rpy[2] == pytest.approx(0.6, rel=0.05)


def test_several_turns_give_multi_turn_rpy_and_a_sign_continuous_stream():
    stamps, raws = turning(2.0, 10.0)                       # 20 rad: more than 3 turns
    outs = feed_all(AttitudeEngine(Settings(**FUSED)), ['imu'] * len(raws), raws, stamps)
    q = np.array([o.attitude for o in outs])
    assert np.all(np.abs(np.linalg.norm(q, axis=1) - 1.0) < 1e-12)
    assert np.all((q[1:] * q[:-1]).sum(axis=1) > 0.0)
    assert outs[-1].rpy[2] == pytest.approx(20.0, rel=0.01)


# -- the BROAD excerpt against its ground truth --------------------------------------------

def broad_errors(q, data):
    """Return the RMSE (BROAD's: total, heading, inclination; deg) over the movement."""
    ref = data['opt_quat']
    ok = (data['movement'] == 1) & np.isfinite(ref).all(axis=1)
    w1, x1, y1, z1 = np.asarray(q)[ok].T
    w2, x2, y2, z2 = ref[ok].T * np.array([[1.0], [-1.0], [-1.0], [-1.0]])
    ew = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    ez = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    total = 2.0 * np.arccos(np.clip(np.abs(ew), 0.0, 1.0))
    heading = 2.0 * np.arctan(np.abs(ez / ew))
    incl = 2.0 * np.arccos(np.clip(np.sqrt(ew * ew + ez * ez), 0.0, 1.0))
    return tuple(math.degrees(math.sqrt(np.mean(e * e))) for e in (total, heading, incl))


@pytest.fixture(scope='module')
def excerpt():
    return sample_data.load()


@pytest.mark.parametrize('magnetometer', [False, True])
def test_the_excerpt_is_as_accurate_as_vqf_itself(excerpt, magnetometer):
    """No worse than the reference filter with its defaults, on BROAD's definitions."""
    import vqf
    config = dict(FUSED, use_magnetometer=magnetometer)
    names, raws, times = sample_data.messages(excerpt)
    batch = feed_many(AttitudeEngine(Settings(**config)), names, raws, times)
    assert len(batch.attitude) == len(excerpt['imu_gyr'])
    ours = broad_errors(batch.attitude, excerpt)
    ref = vqf.VQF(1.0 / float(excerpt['sampling_rate'])).updateBatch(
        *(np.ascontiguousarray(excerpt[k]) for k in ('imu_gyr', 'imu_acc', 'imu_mag')))
    theirs = broad_errors(ref['quat9D' if magnetometer else 'quat6D'], excerpt)
    if magnetometer:
        assert ours[0] <= theirs[0] * 1.02 and ours[0] < 2.0, (ours, theirs)
    else:
        assert ours[2] <= theirs[2] * 1.02 and ours[2] < 1.0, (ours, theirs)
    # the gyro alone, for scale: the drift the fusion removes
    gyro = feed_many(AttitudeEngine(Settings()), [n for n in names if n == 'imu'],
                     raws[::2], times[::2])
    assert broad_errors(gyro.attitude, excerpt)[2] > 3 * ours[2]


@pytest.mark.parametrize('config', [
    FUSED, dict(FUSED, use_magnetometer=True, magnetic_declination=0.1),
    dict(FUSED, use_magnetometer=True, mounting_rotation=[0.5, 0.5, -0.5, 0.5],
         gyro_bias=[0.01, -0.02, 0.0], input_convention='ned_frd')])
def test_feed_one_by_one_equals_feed_many(excerpt, config):
    """The node's path and process's path: the same outputs to 1e-12, counts alike."""
    names, raws, times = sample_data.messages(excerpt, n=4000)
    one, many = AttitudeEngine(Settings(**config)), AttitudeEngine(Settings(**config))
    outs = fed_one_by_one(one, names, raws, times)
    batch = feed_many(many, names, raws, times)
    assert len(outs) == len(batch.attitude) == 4000
    np.testing.assert_allclose([o.attitude for o in outs], batch.attitude, rtol=0, atol=1e-12)
    np.testing.assert_allclose([o.rpy for o in outs], batch.rpy, rtol=0, atol=1e-12)
    assert one.stats == many.stats
    assert one.fusion.counts == many.fusion.counts
    np.testing.assert_allclose(one.fusion.bias, many.fusion.bias, rtol=0, atol=1e-15)
    # in pieces of any length, with the same answer
    pieces = AttitudeEngine(Settings(**config))
    got = [feed_many(pieces, names[a:a + 333], raws[a:a + 333], times[a:a + 333]).attitude
           for a in range(0, len(names), 333)]
    np.testing.assert_allclose(np.concatenate(got), batch.attitude, rtol=0, atol=1e-12)


# -- magnetometer: timing, declination, disturbances ---------------------------------------

EARTH = np.array([0.0, 20e-6, -40e-6])          # ENU, tesla: north and down


def with_magnetometer(truth_yaw, declination, seconds=30.0):
    """Return a level sensor at yaw truth_yaw; the field's north declination east of true."""
    r = Rotation.from_euler('z', truth_yaw)
    field = Rotation.from_euler('z', -declination).apply(EARTH)   # magnetic north, in ENU
    n = int(seconds * FS) + 1
    names, raws, times = [], [], []
    for k in range(n):
        t = T0 + k * PERIOD_NS
        m = r.inv().apply(field)
        names += ['magnetic_field', 'imu']
        raws += [mag_raw(t, m), imu_raw(t, (0.0, 0.0, 0.0), r.inv().apply([0.0, 0.0, G]))]
        times += [t, t]
    return names, raws, times


@pytest.mark.parametrize('declination', [0.0, 0.2, -0.35])
def test_the_heading_is_enu_about_true_north_with_the_declination(declination):
    names, raws, times = with_magnetometer(0.8, declination)
    engine = AttitudeEngine(Settings(**FUSED, use_magnetometer=True,
                                     magnetic_declination=declination))
    outs = [o for o in feed_all(engine, names, raws, times) if o is not None]
    assert len(outs) == len(raws) // 2                  # one per imu message, none per field
    assert outs[-1].rpy[2] == pytest.approx(0.8, abs=math.radians(1.0))
    # without the declination, a sensor facing true east reads the magnetic heading:
    # magnetic east lies the declination clockwise of it, so the yaw is +declination
    names, raws, times = with_magnetometer(0.0, declination)
    engine = AttitudeEngine(Settings(**FUSED, use_magnetometer=True))
    outs = [o for o in feed_all(engine, names, raws, times) if o is not None]
    assert outs[-1].rpy[2] == pytest.approx(declination, abs=math.radians(1.0))


def spinning(rate, seconds, magnet=None):
    """Return a level sensor turning about z at rate (rad/s), a magnet during (t0, t1) s."""
    n = int(seconds * FS) + 1
    names, raws, times, truth = [], [], [], []
    for k in range(n):
        t = T0 + k * PERIOD_NS
        yaw = 0.3 + rate * k / FS
        r = Rotation.from_euler('z', yaw)
        m = r.inv().apply(EARTH)
        if magnet is not None and magnet[0] <= k / FS < magnet[1]:
            m = m + np.array([60e-6, 30e-6, 0.0])          # a magnet fixed to the sensor
        names += ['magnetic_field', 'imu']
        raws += [mag_raw(t, m), imu_raw(t, (0.0, 0.0, rate), r.inv().apply([0.0, 0.0, G]))]
        times += [t, t]
        truth.append(yaw)
    return names, raws, times, np.array(truth)


def test_a_magnet_nearby_is_counted_and_the_heading_held_on_the_gyro():
    names, raws, times, truth = spinning(0.5, 60.0, magnet=(30.0, 45.0))
    engine = AttitudeEngine(Settings(**FUSED, use_magnetometer=True))
    outs = [o for o in feed_all(engine, names, raws, times) if o is not None]
    error = np.degrees(np.array([o.rpy[2] for o in outs]) - truth)
    assert 15 * FS <= engine.fusion.counts['magnetic disturbed'] < 25 * FS
    # (the first output comes before any field: its heading is 0, the next the field's)
    assert abs(error[0] - np.degrees(-0.3)) < 1e-9 and np.abs(error[1:]).max() < 1.0
    unprotected = AttitudeEngine(Settings(**FUSED, use_magnetometer=True,
                                          fusion_mag_rejection=False))
    outs = [o for o in feed_all(unprotected, names, raws, times) if o is not None]
    assert np.abs(np.degrees(np.array([o.rpy[2] for o in outs]) - truth)).max() > 20.0
    assert unprotected.fusion.counts['magnetic disturbed'] == 0     # nothing detected


def test_magnetometer_messages_are_ignored_without_use_magnetometer():
    names, raws, times = with_magnetometer(0.8, 0.0, seconds=1.0)
    for config in (FUSED, {'use_magnetometer': True}):
        engine = AttitudeEngine(Settings(**config))
        feed_all(engine, names, raws, times)
        stats = engine.stats['magnetic_field']
        assert stats.ignored == stats.received == len(raws) // 2 and stats.accepted == 0
        batched = AttitudeEngine(Settings(**config))
        feed_many(batched, names, raws, times)
        assert batched.stats == engine.stats


@pytest.mark.parametrize('field', [(float('nan'), 0.0, 0.0), (0.0, 0.0, 0.0)])
def test_bad_magnetometer_samples_are_rejected_with_their_reason(field):
    engine = AttitudeEngine(Settings(**FUSED, use_magnetometer=True))
    with pytest.raises(Rejected) as info:
        engine.feed('magnetic_field', mag_raw(T0, field), lambda: T0)
    assert info.value.reason == ('non_finite' if field[0] != 0.0 else 'zero_norm')


# -- bad accelerometer samples -------------------------------------------------------------

@pytest.mark.parametrize('acc, reason', [
    ((float('nan'), 0.0, G), 'non_finite'), ((0.0, 0.0, 0.0), 'bad_acceleration'),
    ((0.0, 0.0, 100 * G), 'bad_acceleration'), ((0.0, float('inf'), 0.0), 'non_finite'),
    ((1e200, 0.0, 0.0), 'bad_acceleration')])
def test_a_bad_acceleration_is_rejected_and_changes_nothing(acc, reason):
    stamps, raws = static(Rotation.from_euler('xyz', [0.2, -0.1, 0.0]), 3.0, noise=0.01)
    bad = imu_raw(stamps[150] + PERIOD_NS // 2, (0.1, 0.0, 0.0), acc)
    clean, dirty = AttitudeEngine(Settings(**FUSED)), AttitudeEngine(Settings(**FUSED))
    expected = feed_all(clean, ['imu'] * len(raws), raws, stamps)
    feed_all(dirty, ['imu'] * 151, raws[:151], stamps[:151])
    with pytest.raises(Rejected) as info:
        dirty.feed('imu', bad, lambda: 0)
    assert info.value.reason == reason
    rest = feed_all(dirty, ['imu'] * (len(raws) - 151), raws[151:], stamps[151:])
    assert [o.attitude for o in rest] == [o.attitude for o in expected[151:]]
    # and in a block, the same
    block = AttitudeEngine(Settings(**FUSED))
    batch = feed_many(block, ['imu'] * (len(raws) + 1), raws[:151] + [bad] + raws[151:],
                      stamps[:151] + [0] + stamps[151:])
    np.testing.assert_allclose(batch.attitude, [o.attitude for o in expected], atol=1e-12)
    assert block.stats['imu'].by_reason == {reason: 1}


@pytest.mark.parametrize('scale, accepted', [(1.0, True), (1.0 + 1e-12, False)])
def test_fusion_max_acc_is_inclusive(scale, accepted):
    """|a| exactly at fusion_max_acc is fused, just above it rejected: per message and rows."""
    limit = 50.0
    acc = (0.0, 0.0, limit * scale)
    stamps = [T0 + k * PERIOD_NS for k in range(40)]
    raws = [imu_raw(t, (0.0, 0.0, 0.0), (0.0, 0.0, G)) for t in stamps]
    raws[20] = imu_raw(stamps[20], (0.0, 0.0, 0.0), acc)
    config = dict(FUSED, fusion_max_acc=limit)
    one, many = AttitudeEngine(Settings(**config)), AttitudeEngine(Settings(**config))
    feed_all(one, ['imu'] * 40, raws, stamps)
    feed_many(many, ['imu'] * 40, raws, stamps)
    for engine in (one, many):
        assert engine.stats['imu'].accepted == (40 if accepted else 39)
        assert engine.fusion.counts['acceleration disturbed'] == int(accepted)


# -- the other inputs, resets, the parameters ------------------------------------------------

def test_an_absolute_orientation_replaces_the_state_and_the_filter_goes_on_from_it():
    stamps, raws = static(Rotation.identity(), 2.0)
    engine = AttitudeEngine(Settings(**FUSED))
    feed_all(engine, ['imu'] * len(raws), raws, stamps)
    given = Rotation.from_euler('xyz', [0.0, 0.0, 1.3])          # a heading from elsewhere
    x, y, z, w = given.as_quat()
    raw = conv.encode_quaternion_stamped(stamps[-1] + 1, '', (w, x, y, z))
    out = engine.feed('orientation', raw, lambda: 0)
    assert out.rpy[2] == pytest.approx(1.3, abs=1e-12)
    more = [T0 + 3 * 10**9 + k * PERIOD_NS for k in range(200)]
    outs = feed_all(engine, ['imu'] * 200, [imu_raw(t, (0, 0, 0), (0, 0, G)) for t in more],
                    more)
    assert outs[-1].rpy[2] == pytest.approx(1.3, abs=1e-6)          # the heading kept


def test_a_reset_levels_afresh():
    stamps, raws = static(Rotation.from_euler('x', 0.4), 1.0)
    engine = AttitudeEngine(Settings(**FUSED))
    feed_all(engine, ['imu'] * len(raws), raws, stamps)
    engine.reset()
    later, tilted = static(Rotation.from_euler('y', -0.7), 0.0, start=stamps[-1] + PERIOD_NS)
    (out,) = feed_all(engine, ['imu'], tilted, later)
    assert out.rpy[1] == pytest.approx(-0.7, abs=1e-9) and abs(out.rpy[0]) < 1e-9


def test_a_gap_is_rejected_and_the_next_sample_integrates_from_it():
    stamps, raws = turning(1.0, 2.0, noise=0.0)
    stamps = stamps[:100] + [t + 3 * 10**9 for t in stamps[100:]]   # a 3 s gap
    raws = raws[:100] + [imu_raw(t, (0.0, 0.0, 1.0), (0.0, 0.0, G)) for t in stamps[100:]]
    engine = AttitudeEngine(Settings(**FUSED))
    outs = feed_all(engine, ['imu'] * len(raws), raws, stamps)
    assert outs[100] is None and engine.stats['imu'].by_reason == {'bad_dt': 1}
    assert outs[-1].rpy[2] == pytest.approx((99 + 100) * 0.01, abs=1e-3)


def test_without_vqf_fused_is_refused_naming_the_extra(monkeypatch):
    import importlib.util
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, 'find_spec',
                        lambda name, *a: None if name == 'vqf' else real(name, *a))
    message = "imu_mode fused needs the vqf package: pip install 'quat_tools[fusion]'"
    with pytest.raises(ParameterError, match=re.escape(message)):
        Settings(imu_mode='fused')
    assert Settings(imu_mode='orientation').imu_mode == 'orientation'


def test_the_default_mode_is_unchanged_by_the_fusion():
    """angular_velocity stays the default; no filter exists unless asked for."""
    engine = AttitudeEngine(Settings())
    assert Settings().imu_mode == 'angular_velocity' and engine.fusion is None


# -- process: the live stream and --smooth ---------------------------------------------------

@pytest.fixture(scope='module')
def excerpt_bag(tmp_path_factory, excerpt):
    return sample_data.write_bag(tmp_path_factory.mktemp('broad') / 'bag', excerpt)


def attitudes_of(path):
    from bag_factory import read_bag
    msgs = read_bag(path)['/attitude']
    return (np.array([bag_ns for bag_ns, _ in msgs]),
            np.array([[m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z]
                      for _, m in msgs]))


def test_smooth_is_better_than_the_live_stream_and_than_offline_vqf_itself(
        tmp_path, excerpt, excerpt_bag):
    import vqf
    from helpers import tool
    live = tool('process', excerpt_bag, tmp_path / 'live', '-p', 'imu_mode:=fused')
    smooth = tool('process', excerpt_bag, tmp_path / 'smooth', '-p', 'imu_mode:=fused',
                  '--smooth')
    assert live.returncode == 0 and smooth.returncode == 0, smooth.stderr
    assert 'fusion: rest' in smooth.stdout
    t_live, q_live = attitudes_of(tmp_path / 'live')
    t_smooth, q_smooth = attitudes_of(tmp_path / 'smooth')
    assert np.array_equal(t_live, t_smooth) and len(t_live) == len(excerpt['imu_gyr'])
    assert np.all((q_smooth[1:] * q_smooth[:-1]).sum(axis=1) > 0.0)
    ours = broad_errors(q_smooth, excerpt)[2]
    assert ours < broad_errors(q_live, excerpt)[2]
    arrays = [np.ascontiguousarray(excerpt[k]) for k in ('imu_gyr', 'imu_acc', 'imu_mag')]
    ref = vqf.offlineVQF(*arrays, 1.0 / float(excerpt['sampling_rate']))
    assert ours <= broad_errors(ref['quat6D'], excerpt)[2] * 1.02
    nine = tool('process', excerpt_bag, tmp_path / 'nine', '-p', 'imu_mode:=fused', '-p',
                'use_magnetometer:=true', '--smooth')
    assert nine.returncode == 0, nine.stderr
    assert broad_errors(attitudes_of(tmp_path / 'nine')[1], excerpt)[0] <= \
        broad_errors(ref['quat9D'], excerpt)[0] * 1.02


def test_smooth_is_refused_where_it_cannot_be_what_it_says(tmp_path, excerpt_bag):
    from helpers import tool
    run = tool('process', excerpt_bag, tmp_path / 'out', '--smooth')
    assert run.returncode == 2 and 'needs -p imu_mode:=fused' in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1
    imu_stamps, imu = sample_data.imu_rows(sample_data.load())
    mixed = tmp_path / 'both'
    from rosbags.rosbag2 import Writer
    from bag_factory import STORE
    with Writer(mixed, version=9) as writer:
        c_imu = writer.add_connection('/imu', 'sensor_msgs/msg/Imu', typestore=STORE)
        c_or = writer.add_connection('/orientation', 'geometry_msgs/msg/QuaternionStamped',
                                     typestore=STORE)
        for k in range(300):
            writer.write(c_imu, int(imu_stamps[k]), imu[k].tobytes())
            if k == 150:
                writer.write(c_or, int(imu_stamps[k]) + 1, conv.encode_quaternion_stamped(
                    int(imu_stamps[k]) + 1, '', (1.0, 0.0, 0.0, 0.0)))
    run = tool('process', mixed, tmp_path / 'out2', '-p', 'imu_mode:=fused', '--smooth')
    assert run.returncode == 2 and "accepted attitudes from {'orientation': 1}" in run.stderr
    assert not (tmp_path / 'out2').exists()


def test_smooth_works_with_mounting_from_tf_as_with_the_same_mounting_rotation(tmp_path):
    # the imu mounted turned (its frame's mounting from /tf_static): --smooth takes the
    # static transforms (they give no attitude) and equals --smooth with the same mounting
    # given as mounting_rotation, bit for bit
    from bag_factory import raw_bag, STORE
    from helpers import tool
    from rosbags.rosbag2 import Writer
    data = sample_data.load()
    stamps, imu = sample_data.imu_rows(data, 'imu_link')
    mount = (0.5, 0.5, -0.5, 0.5)
    paths = {}
    for kind in ('tf', 'param'):
        paths[kind] = tmp_path / kind
        with Writer(paths[kind], version=9) as writer:
            c_imu = writer.add_connection('/imu', 'sensor_msgs/msg/Imu', typestore=STORE)
            if kind == 'tf':
                c_tf = writer.add_connection('/tf_static', 'tf2_msgs/msg/TFMessage',
                                             typestore=STORE)
                writer.write(c_tf, int(stamps[0]) - 1, conv.encode_tf_message(
                    0, 'base_link', 'imu_link', mount))
            for k in range(2000):
                writer.write(c_imu, int(stamps[k]), imu[k].tobytes())
    args = ('-p', 'imu_mode:=fused', '--smooth')
    tf = tool('process', paths['tf'], tmp_path / 'out_tf', *args, '-p', 'mounting_from_tf:=true')
    assert tf.returncode == 0, tf.stderr
    param = tool('process', paths['param'], tmp_path / 'out_param', *args, '-p',
                 f'mounting_rotation:=[{", ".join(map(str, mount))}]')
    assert param.returncode == 0, param.stderr
    got, want = raw_bag(tmp_path / 'out_tf'), raw_bag(tmp_path / 'out_param')
    assert len(got['/attitude']) == 2000 and got['/attitude'] == want['/attitude']


def test_the_imu_output_carries_the_rate_less_the_learnt_bias_on_both_paths(tmp_path):
    """attitude_imu: the gyro rate less gyro_bias and the filter's estimate, raw acceleration."""
    from bag_factory import read_bag, STORE
    from quat_tools.bag import processing
    from quat_tools.outputs import OutputPolicy
    from rosbags.rosbag2 import Writer
    bias = (0.004, -0.006, 0.01)
    stamps, raws = static(Rotation.from_euler('x', 0.3), 20.0, bias=bias, noise=0.002)
    config = Settings(**FUSED, publish_imu=True, gyro_bias=[0.001, 0.0, 0.0],
                      mounting_rotation=[0.5, 0.5, -0.5, 0.5])
    engine, policy = AttitudeEngine(config), OutputPolicy(config)
    live = []
    for raw, t in zip(raws, stamps):
        out = engine.feed('imu', raw, lambda t=t: t)
        assert out.rate_bias is not None
        for name, data in policy.messages(out, lambda t=t: t):
            if name == 'attitude_imu':
                live.append(STORE.deserialize_cdr(data, 'sensor_msgs/msg/Imu'))
    with Writer(tmp_path / 'in', version=9) as writer:
        conn = writer.add_connection('/imu', 'sensor_msgs/msg/Imu', typestore=STORE)
        for raw, t in zip(raws, stamps):
            writer.write(conn, t, raw)
    processing.process(tmp_path / 'in', tmp_path / 'out', config)
    offline = [m for _, m in read_bag(tmp_path / 'out')['/attitude_imu']]
    assert len(live) == len(offline) == len(raws)

    def rates(msgs):
        return np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                         for m in msgs])
    np.testing.assert_allclose(rates(live), rates(offline), rtol=0, atol=1e-12)
    # the sensor's rate in the body frame, less both biases: about zero after the rest
    to_body = rot((0.5, 0.5, -0.5, 0.5))
    raw_body = to_body.apply(np.subtract(bias, [0.001, 0.0, 0.0]))
    assert np.abs(rates(live)[-200:].mean(axis=0)).max() < 5e-4 < np.abs(raw_body).max()
    # the last one exactly: R_BS (w - gyro_bias) - the filter's estimate then
    gyro = np.array(conv.decode_imu(raws[-1])[4])
    np.testing.assert_allclose(rates(live)[-1], to_body.apply(gyro - [0.001, 0.0, 0.0])
                               - np.array(out.rate_bias), rtol=0, atol=1e-15)
    assert np.abs(out.rate_bias - raw_body).max() < 5e-4
    acc = np.array([[m.linear_acceleration.x, m.linear_acceleration.y,
                     m.linear_acceleration.z] for m in live])
    assert np.abs(np.linalg.norm(acc, axis=1) - G).max() < 0.1        # raw, with gravity


@pytest.mark.parametrize('offset, counted', [(1.0, False), (1.0 + 1e-9, True)])
def test_an_acceleration_exactly_fusion_acc_disturbance_from_gravity_is_not_counted(
        offset, counted):
    """The count's boundary (strictly more than the threshold), per message and in rows."""
    stamps = [T0 + k * PERIOD_NS for k in range(40)]
    raws = [imu_raw(t, (0.0, 0.0, 0.0), (0.0, 0.0, G)) for t in stamps]
    raws[25] = imu_raw(stamps[25], (0.0, 0.0, 0.0), (0.0, 0.0, G + offset))
    for path in ('feed', 'feed_many'):
        engine = AttitudeEngine(Settings(**FUSED, fusion_acc_disturbance=1.0))
        if path == 'feed':
            feed_all(engine, ['imu'] * 40, raws, stamps)
        else:
            feed_many(engine, ['imu'] * 40, raws, stamps)
        assert engine.fusion.counts['acceleration disturbed'] == int(counted), path


def test_each_rate_is_integrated_over_its_own_dt_whatever_the_jitter():
    """Stamps 5 to 15 ms apart (and a dropped message): yaw = rate times the time elapsed."""
    rng = np.random.default_rng(12)
    dts = rng.integers(5_000_000, 15_000_001, size=400)
    dts[200] = 40_000_000                                       # a message lost
    stamps = (T0 + np.concatenate([[0], np.cumsum(dts)])).tolist()
    raws = [imu_raw(t, (0.0, 0.0, 1.0), (0.0, 0.0, G)) for t in stamps]
    elapsed = (stamps[-1] - stamps[0]) * 1e-9
    for path in ('feed', 'feed_many'):
        engine = AttitudeEngine(Settings(**FUSED))
        if path == 'feed':
            yaw = feed_all(engine, ['imu'] * len(raws), raws, stamps)[-1].rpy[2]
        else:
            yaw = feed_many(engine, ['imu'] * len(raws), raws, stamps).rpy[-1, 2]
        assert yaw == pytest.approx(elapsed, abs=1e-9), path


def test_a_field_before_or_after_its_imu_sample_gives_the_same_stream(excerpt):
    """DDS does not order the two topics: the field of a stamp meets the imu sample of it."""
    n = 3000
    stamps, imu = sample_data.imu_rows(excerpt)
    _, mag = sample_data.magnetic_rows(excerpt)
    rng = np.random.default_rng(25)
    orders = {'after': np.ones(n, bool), 'before': np.zeros(n, bool),
              'mixed': rng.random(n) < 0.5}
    results = {}
    config = Settings(**FUSED, use_magnetometer=True, publish_imu=True)
    for name, after in orders.items():
        names, raws, times = [], [], []
        for k in range(n):
            pair = [('imu', imu[k].tobytes()), ('magnetic_field', mag[k].tobytes())]
            for topic, raw in (pair if after[k] else pair[::-1]):
                names.append(topic)
                raws.append(raw)
                times.append(int(stamps[k]))
        one = AttitudeEngine(config)
        outs = [o for o in (one.feed(a, b, lambda t=t: t) for a, b, t in zip(names, raws, times))
                if o is not None]
        many = AttitudeEngine(config)
        batch = feed_many(many, names, raws, times)
        np.testing.assert_allclose([o.attitude for o in outs], batch.attitude, rtol=0,
                                   atol=1e-12)
        assert one.stats == many.stats and one.fusion.counts == many.fusion.counts
        results[name] = batch.attitude
    np.testing.assert_allclose(results['before'], results['after'], rtol=0, atol=1e-12)
    np.testing.assert_allclose(results['mixed'], results['after'], rtol=0, atol=1e-12)


# -- the rules the independent mutation list found unpinned, each against an oracle -------

def jittered(seconds=30.0, seed=4, bias=(0.02, -0.01, 0.005)):
    """Return a sensor at rest with a gyro bias, stamps 5 to 15 ms apart: (stamps, raws)."""
    rng = np.random.default_rng(seed)
    n = int(seconds * FS)
    stamps = (T0 + np.concatenate([[0], np.cumsum(rng.integers(5_000_000, 15_000_001,
                                                               size=n - 1))])).tolist()
    raws = [imu_raw(t, np.add(bias, rng.normal(0.0, 1e-3, 3)), (0.0, 0.0, G)) for t in stamps]
    return stamps, raws


def test_the_bias_of_each_row_is_the_filter_s_divided_by_that_row_s_scale_on_both_paths():
    # stamps 5 to 15 ms apart: VQF is given each rate scaled by s = dt / period (period:
    # the first dt) and learns a bias b_v of those; the rate it takes off sample k is
    # b_v / s_k (the angle b_v * period over dt_k), which the Imu output subtracts. The
    # oracle: the filter's own estimate after each sample and s_k from the stamps; then
    # the batch's rows, which must be the live node's numbers
    bias = np.array([0.02, -0.01, 0.005])
    stamps, raws = jittered(bias=bias)
    config = Settings(**FUSED)
    one, many = AttitudeEngine(config), AttitudeEngine(config)
    per_message, oracle = [], []
    period = stamps[1] - stamps[0]
    for k, (raw, t) in enumerate(zip(raws, stamps)):
        one.feed('imu', raw, lambda t=t: t)
        per_message.append(one.fusion.bias)
        if k:
            scale = (stamps[k] - stamps[k - 1]) / period
            oracle.append(one.fusion._filter.getBiasEstimate()[0] / scale)
    np.testing.assert_allclose(per_message[1:], oracle, rtol=1e-14, atol=1e-18)
    feed_many(many, ['imu'] * len(raws), raws, stamps)
    rows = many.fusion.row_bias                      # of its one run of rows: all but the first
    assert len(rows) == len(raws) - 1
    np.testing.assert_allclose(rows, per_message[1:], rtol=0, atol=1e-15)
    scales = np.diff(stamps) / period
    assert scales.min() < 0.7 and scales.max() > 1.2     # the jitter is there to divide out


@pytest.mark.parametrize('declination', [0.3, -0.5])
def test_an_adopted_attitude_is_the_next_output_whatever_the_declination(declination):
    # level and still, a heading given by an orientation: the next fused output (no field
    # yet) is that attitude (the heading turn of the declination undone and redone)
    stamps, raws = static(Rotation.identity(), 1.0)
    config = Settings(**FUSED, use_magnetometer=True, magnetic_declination=declination)
    given = Rotation.from_euler('z', 1.1)
    x, y, z, w = given.as_quat()
    for path in ('feed', 'feed_many'):
        engine = AttitudeEngine(config)
        names = ['imu'] * len(raws) + ['orientation'] + ['imu']
        runs = raws + [conv.encode_quaternion_stamped(stamps[-1] + 1, '', (w, x, y, z)),
                       imu_raw(stamps[-1] + PERIOD_NS, (0.0, 0.0, 0.0), (0.0, 0.0, G))]
        times = stamps + [stamps[-1] + 1, stamps[-1] + PERIOD_NS]
        if path == 'feed':
            last = feed_all(engine, names, runs, times)[-1].attitude
        else:
            last = feed_many(engine, names, runs, times).attitude[-1]
        assert rot(last).as_euler('xyz')[2] == pytest.approx(1.1, abs=1e-9), path


def test_the_filter_goes_on_from_the_last_of_a_span_of_other_attitudes():
    # imu samples, then 40 orientations (a batched span between two refused messages, so
    # that the batch adopts for the span as a whole), then imu samples: the filter goes
    # on from the last orientation on both paths (the live node adopts each in turn)
    stamps, raws = static(Rotation.identity(), 1.0)
    config = Settings(**FUSED)
    yaws = np.linspace(0.1, 2.0, 40)
    names, runs, times = ['imu'] * len(raws), list(raws), list(stamps)
    names.append('orientation')               # refused: the span starts after it
    runs.append(conv.encode_quaternion_stamped(stamps[-1], '', (0.0, 0.0, 0.0, 0.0)))
    times.append(stamps[-1])
    for k, yaw in enumerate(yaws):
        x, y, z, w = Rotation.from_euler('z', yaw).as_quat()
        t = stamps[-1] + 1 + k
        names.append('orientation')
        runs.append(conv.encode_quaternion_stamped(t, '', (w, x, y, z)))
        times.append(t)
    names.append('orientation')
    runs.append(conv.encode_quaternion_stamped(times[-1] + 1, '', (0.0, 0.0, 0.0, 0.0)))
    times.append(times[-1] + 1)
    after = [stamps[-1] + (k + 1) * PERIOD_NS for k in range(30)]
    names += ['imu'] * 30
    runs += [imu_raw(t, (0.0, 0.0, 0.0), (0.0, 0.0, G)) for t in after]
    times += after
    one, many = AttitudeEngine(config), AttitudeEngine(config)
    live = [o for o in feed_all(one, names, runs, times) if o is not None]
    batch = feed_many(many, names, runs, times)
    np.testing.assert_allclose(batch.attitude, [o.attitude for o in live], rtol=0, atol=1e-12)
    assert rot(batch.attitude[-1]).as_euler('xyz')[2] == pytest.approx(2.0, abs=1e-9)
