"""
The hard-iron offset tracked online (quat_tools.hard_iron; fusion_mag_offset_tracking).

Synthetic turning bodies with a known offset that comes and goes (scipy's Rotation as the
oracle of the attitudes), the decision rules at their exact boundaries, the 3x3 helpers
against numpy, and in the fused filter: the node's path against process's path bit for
bit with the offset applied, and nothing changed where no offset is trusted.
"""

import math

from helpers import fed_one_by_one, tool
import numpy as np
import pytest
from quat_tools import hard_iron, sample_data
from quat_tools.batch import feed_many
from quat_tools.engine import AttitudeEngine
from quat_tools.fusion import both_ways
from quat_tools.hard_iron import (CHANGE, EXCITE, HardIronTracker, LEAST, ROBUST, STEP,
                                  WINDOW)
from quat_tools.parameters import Settings
from scipy.spatial.transform import Rotation

EARTH = np.array([0.0, 19.0, -40.0])          # uT, in the base frame
HZ = 100.0


def tumble(seconds, seed=0):
    """Return (times s, attitudes Rotation) of a body turning about axes that wander."""
    rng = np.random.default_rng(seed)
    n = int(seconds * HZ)
    axis = np.cumsum(rng.normal(0.0, 0.05, (n, 3)), axis=0) + [1.0, 0.5, 0.2]
    rate = 1.5 * axis / np.linalg.norm(axis, axis=1)[:, None]
    steps = Rotation.from_rotvec(rate / HZ)
    q = [Rotation.identity()]
    for s in steps[1:]:
        q.append(q[-1] * s)
    return np.arange(n) / HZ, Rotation.concatenate(q)


def wxyz(r):
    x, y, z, w = r.as_quat()
    return (float(w), float(x), float(y), float(z))


def run(times, attitudes, offset_at, noise=0.0, seed=1, earth=EARTH):
    """Feed a tracker fields R^T h + b(t) (+ noise); return it and its offsets by sample."""
    rng = np.random.default_rng(seed)
    tracker = HardIronTracker()
    out = []
    for t, r in zip(times, attitudes):
        m = r.inv().apply(earth) + offset_at(t) + rng.normal(0.0, noise, 3)
        out.append((tracker.update(float(t), wxyz(r), tuple(m.tolist())), tracker.trusted,
                    tracker.offset))
    return tracker, out


def test_an_offset_that_comes_and_goes_is_found_applied_and_dropped():
    times, attitudes = tumble(60.0)
    b = np.array([12.0, -6.0, 25.0])
    tracker, out = run(times, attitudes, lambda t: b if 20.0 <= t < 40.0 else 0.0,
                       noise=0.3)
    trusted = np.array([o[1] for o in out])
    offsets = np.array([o[2] for o in out])
    used = np.array([o[0] for o in out])
    # before the magnet: an estimate near 0, never applied (below LEAST)
    assert not trusted[times < 20.0].any()
    assert np.abs(offsets[(times > 5.0) & (times < 20.0)]).max() < 0.5
    # on: trusted within 8 s of turning at 1.5 rad/s (the information of TAU builds up),
    # within 0.3 uT of the truth, and applied
    on = (times >= 28.0) & (times < 40.0)
    assert trusted[on].all()
    assert np.abs(offsets[on] - b).max() < 0.3
    np.testing.assert_array_equal(used[on], offsets[on])
    # off: dropped within RECENT + WINDOW, the change counted, then not applied again
    assert not trusted[times >= 40.0 + 1.5].any()
    assert (used[times >= 41.5] == 0.0).all()
    assert tracker.changes >= 1


def test_at_rest_nothing_is_learnt_whatever_the_offset():
    times = np.arange(int(30 * HZ)) / HZ
    r = Rotation.from_euler('xyz', [0.3, -0.2, 1.0])
    tracker, out = run(times, [r] * len(times), lambda t: np.array([30.0, 0.0, 0.0]),
                       noise=0.3)
    assert not any(o[1] for o in out) and tracker.least_information == 0.0


def test_a_turn_about_one_axis_gives_the_offset_across_it_only():
    # a level body turning about z fixes b's x and y; its z stays unknown: b is solved in
    # the plane (x, y) and applied there, its z left in the field
    times = np.arange(int(40 * HZ)) / HZ
    attitudes = Rotation.from_rotvec(np.outer(0.8 * times, [0.0, 0.0, 1.0]))
    tracker, out = run(times, attitudes, lambda t: np.array([20.0, 10.0, 5.0]))
    assert abs(hard_iron._eigenvalues(tracker._h)[0]) < 1e-9         # nothing along z
    assert tracker.axes == 2 and tracker.trusted
    assert tracker.least_information >= EXCITE             # the plane's least
    np.testing.assert_allclose(tracker.offset, [20.0, 10.0, 0.0], atol=1e-6)
    assert out[-1][0] == tracker.offset
    first = next(k for k, o in enumerate(out) if o[1]) / HZ
    assert WINDOW < first < 3.0                            # once the plane is determined
    assert tracker.changes == 0


@pytest.mark.parametrize('low, planar', [
    (hard_iron.PLANE * 3.0, False), (math.nextafter(hard_iron.PLANE * 3.0, 0.0), True)])
def test_a_plane_is_below_plane_of_the_most_information(low, planar):
    assert hard_iron._planar(low, 3.0) == planar


def test_the_plane_s_solution_is_the_least_squares_one_across_the_axis():
    rng = np.random.default_rng(8)
    for _ in range(100):
        axes = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
        values = np.array([rng.uniform(0.0, 1e-4), rng.uniform(0.5, 2.0),
                           rng.uniform(2.0, 5.0)])
        h = axes @ np.diag(values) @ axes.T
        g = rng.normal(size=3)
        packed = (h[0, 0], h[1, 1], h[2, 2], h[0, 1], h[0, 2], h[1, 2])
        plane = axes[:, 1:]
        want = plane @ ((plane.T @ g) / values[1:])
        np.testing.assert_allclose(hard_iron._solve_plane(packed, tuple(g)), want,
                                   rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(hard_iron._eigenvalues(packed), values, rtol=1e-6,
                                   atol=1e-9)
    assert hard_iron._solve_plane((0.0,) * 6, (1.0, 0.0, 0.0)) is None


def test_a_field_that_does_not_turn_with_the_body_is_not_taken_for_an_offset():
    # a field that changes on its own (noise of 8 uT RMS: far beyond ROBUST) never fits
    times, attitudes = tumble(40.0, seed=3)
    tracker, out = run(times, attitudes, lambda t: np.array([15.0, 15.0, 0.0]), noise=8.0)
    assert not any(o[1] for o in out)
    assert tracker.residual >= ROBUST


@pytest.mark.parametrize('scale, applied', [(1.0 + 1e-6, True), (1.0 - 1e-6, False)])
def test_an_offset_just_above_least_is_applied_and_just_below_is_not(scale, applied):
    # noiseless: the estimate is the offset to ~1e-9 uT (the exact bound: the rule's test)
    times, attitudes = tumble(20.0, seed=4)
    b = np.array([3.0, 4.0, 0.0]) / 5.0 * LEAST * scale
    tracker, out = run(times, attitudes, lambda t: b)
    assert np.linalg.norm(np.subtract(tracker.offset, b)) < 1e-7 * LEAST
    assert tracker.trusted == applied


def decide(tracker, info, residual, offset, trusted):
    tracker.least_information, tracker.residual = info, residual
    tracker.offset, tracker.trusted = offset, trusted
    return tracker._decide()


@pytest.mark.parametrize('info, residual, offset, before, want', [
    (EXCITE, 0.0, (LEAST, 0.0, 0.0), False, True),           # EXCITE, LEAST inclusive
    (math.nextafter(EXCITE, 0.0), 0.0, (LEAST, 0.0, 0.0), False, False),
    (0.0, 0.0, (LEAST, 0.0, 0.0), True, True),               # kept at rest
    (EXCITE, ROBUST, (LEAST, 0.0, 0.0), False, False),       # ROBUST exclusive
    (EXCITE, math.nextafter(ROBUST, 0.0), (LEAST, 0.0, 0.0), True, True),
    (EXCITE, ROBUST, (LEAST, 0.0, 0.0), True, False),        # a misfit drops it
    (EXCITE, 0.0, (math.nextafter(LEAST, 0.0), 0.0, 0.0), True, False),
])
def test_the_trust_rule_at_its_boundaries(info, residual, offset, before, want):
    assert decide(HardIronTracker(), info, residual, offset, before) == want


@pytest.mark.parametrize('recent, trusted, info, axes, want', [
    (CHANGE, True, 0.0, 3, False),                              # CHANGE exclusive
    (math.nextafter(CHANGE, math.inf), True, 0.0, 3, True),
    (math.nextafter(CHANGE, math.inf), False, EXCITE, 3, True),  # an established estimate
    (math.nextafter(CHANGE, math.inf), False, math.nextafter(EXCITE, 0.0), 3, False),
    (math.nextafter(CHANGE, math.inf), False, EXCITE, 2, False),  # a plane's, never applied
    (math.nextafter(CHANGE, math.inf), True, EXCITE, 2, True),
])
def test_the_change_rule_at_its_boundaries(recent, trusted, info, axes, want):
    tracker = HardIronTracker()
    tracker.recent_residual, tracker.trusted, tracker.least_information = recent, trusted, info
    tracker.axes = axes
    assert tracker._changed() == want


def test_samples_closer_than_step_keep_the_estimate_and_pairs_are_window_apart():
    tracker = HardIronTracker()
    q = (1.0, 0.0, 0.0, 0.0)
    assert tracker.due(0.0)
    tracker.update(0.0, q, (1.0, 2.0, 3.0))
    assert not tracker.due(math.nextafter(STEP, 0.0)) and tracker.due(STEP)
    for k in range(1, 60):
        tracker.update(k * STEP, q, (1.0, 2.0, 3.0))
    # every pair is at least WINDOW apart: the first at the update WINDOW after the start
    assert tracker._weight > 0.0
    late = HardIronTracker()
    for k in range(int(WINDOW / STEP)):
        late.update(k * STEP, q, (1.0, 2.0, 3.0))
    assert late._weight == 0.0
    late.update(WINDOW, q, (1.0, 2.0, 3.0))
    assert late._weight > 0.0


@pytest.mark.parametrize('size, weight', [
    (ROBUST / 2, 1.0), (ROBUST, 1.0), (4.0 * ROBUST, 0.25), (100.0 * ROBUST, 0.01)])
def test_a_pair_beyond_robust_counts_as_robust_over_its_residual(size, weight):
    # a quarter turn about z from then to now; no offset yet, so the residual is y itself
    tracker = HardIronTracker()
    quarter = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))
    span = 0.02
    tracker._add((0.0, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), (WINDOW, quarter, (size, 0.0, 0.0)),
                 span)
    # M = R_k^T R_j, a quarter turn back about z; (I - M)^T y = y - M^T y = (size, -size, 0)
    np.testing.assert_allclose(tracker._g, [span * weight * size, -span * weight * size, 0.0],
                               rtol=1e-12, atol=1e-12 * size)
    np.testing.assert_allclose(tracker._h[:3], [span * weight * 2.0, span * weight * 2.0, 0.0],
                               rtol=1e-12, atol=1e-15)
    assert tracker._weight == span                 # the RMS counts every pair by its time


def test_time_that_goes_back_starts_the_pairs_again():
    tracker = HardIronTracker()
    q = (1.0, 0.0, 0.0, 0.0)
    for k in range(40):
        tracker.update(k * STEP, q, (1.0, 2.0, 3.0))
    assert tracker._past
    assert tracker.due(0.1)                       # back in time: due, and restarted
    assert tracker._past == [] and tracker._last is None


def test_the_3x3_helpers_against_numpy():
    rng = np.random.default_rng(5)
    for _ in range(200):
        a = rng.normal(size=(3, 3)) * rng.choice([1e-3, 1.0, 1e3])
        h = a @ a.T + np.eye(3) * rng.uniform(0.0, 1.0)
        packed = (h[0, 0], h[1, 1], h[2, 2], h[0, 1], h[0, 2], h[1, 2])
        assert hard_iron._eigenvalues(packed)[0] == pytest.approx(
            np.linalg.eigvalsh(h)[0], rel=1e-6, abs=1e-9 * np.abs(h).max())
        g = rng.normal(size=3)
        np.testing.assert_allclose(hard_iron._solve(packed, tuple(g)), np.linalg.solve(h, g),
                                   rtol=1e-6)
    assert hard_iron._eigenvalues((2.0, 3.0, 1.0, 0.0, 0.0, 0.0))[0] == 1.0
    assert hard_iron._solve((0.0,) * 6, (1.0, 0.0, 0.0)) is None
    m = hard_iron._relative(wxyz(Rotation.from_rotvec([0.3, 0.0, 0.0])),
                            wxyz(Rotation.from_rotvec([0.0, 0.4, 0.1])))
    want = (Rotation.from_rotvec([0.3, 0.0, 0.0]).inv()
            * Rotation.from_rotvec([0.0, 0.4, 0.1])).as_matrix()
    np.testing.assert_allclose(m, want, atol=1e-15)


# -- in the fused filter -----------------------------------------------------------------

@pytest.fixture(scope='module')
def magnet_excerpt():
    """Give the BROAD excerpt (90 s of trial 02) with a body-fixed offset from 45 to 70 s."""
    data = dict(sample_data.load())
    t = np.arange(len(data['imu_mag'])) / float(data['sampling_rate'])
    on = (t >= 45.0) & (t < 70.0)
    data['imu_mag'] = data['imu_mag'] + np.where(on[:, None], [0.0, 5.0, 25.0], 0.0)
    return data


FUSED9 = {'imu_mode': 'fused', 'use_magnetometer': True}


def test_the_node_s_path_and_process_s_path_agree_with_an_offset_applied(magnet_excerpt):
    # to 1e-12, as without the tracker (test_fusion): VQF's one sample and its batch
    names, raws, times = sample_data.messages(magnet_excerpt)
    one, many = AttitudeEngine(Settings(**FUSED9)), AttitudeEngine(Settings(**FUSED9))
    outs = [o.attitude for o in fed_one_by_one(one, names, raws, times)]
    batch = feed_many(many, names, raws, times)
    np.testing.assert_allclose(outs, batch.attitude, rtol=0, atol=1e-12)
    assert one.fusion.counts == many.fusion.counts
    applied = one.fusion.counts['magnetic offset applied']
    assert 10 * 285 < applied < 25 * 285               # seconds of the 25 s with a magnet
    np.testing.assert_allclose(one.fusion.iron.offset, many.fusion.iron.offset, rtol=0,
                               atol=1e-9)
    # in pieces of any length, the same
    pieces = AttitudeEngine(Settings(**FUSED9))
    got = [feed_many(pieces, names[a:a + 5001], raws[a:a + 5001], times[a:a + 5001]).attitude
           for a in range(0, len(names), 5001)]
    np.testing.assert_allclose(np.concatenate(got), batch.attitude, rtol=0, atol=1e-12)


def test_the_offset_found_in_the_filter_is_the_magnet_s(magnet_excerpt):
    engine = AttitudeEngine(Settings(**FUSED9))
    names, raws, times = sample_data.messages(magnet_excerpt)
    seen = []
    cut = len(names) * 68 // 90                       # 68 s: the magnet still on
    feed_many(engine, names[:cut], raws[:cut], times[:cut])
    seen.append((engine.fusion.iron.trusted, engine.fusion.iron.offset))
    feed_many(engine, names[cut:], raws[cut:], times[cut:])
    trusted, offset = seen[0]
    assert trusted
    # the excerpt's own field is not a perfect rigid rotation: within 1 uT
    assert np.abs(np.subtract(offset, [0.0, 5.0, 25.0])).max() < 1.0
    assert not engine.fusion.iron.trusted and engine.fusion.iron.changes >= 1


def errors_deg(q, truth):
    """Return the angle (degrees) between attitudes q (n, 4) w x y z and truth (Rotation)."""
    return np.degrees((Rotation.from_quat(np.asarray(q)[:, [1, 2, 3, 0]])
                       * truth.inv()).magnitude())


def planar_robot(seconds=160.0, on_at=30.0, offset=(20.0, 10.0, 5.0)):
    """Return (data, truth (n, 4) w x y z) of a level robot turning back and forth about z."""
    rng = np.random.default_rng(2)
    t = np.arange(int(seconds * HZ)) / HZ
    rate = np.where(t < 5.0, 0.0, 0.6 * np.where(np.sin(2 * np.pi * (t - 5.0) / 20.0) >= 0,
                                                 1.0, -1.0))
    r = Rotation.from_euler('z', np.concatenate([[0.0], np.cumsum(rate[1:] / HZ)])[:, None])
    n = len(t)
    data = {'imu_gyr': np.column_stack([np.zeros(n), np.zeros(n), rate])
            + rng.normal(0.0, 0.002, (n, 3)),
            'imu_acc': r.inv().apply([0.0, 0.0, 9.81]) + rng.normal(0.0, 0.02, (n, 3)),
            'imu_mag': r.inv().apply(EARTH) + np.where((t >= on_at)[:, None], offset, 0.0)
            + rng.normal(0.0, 0.3, (n, 3)),
            'sampling_rate': HZ}
    return t, data, r


def test_a_ground_robot_turning_about_its_vertical_keeps_its_heading_with_a_magnet():
    # motors start at 30 s: 22 uT across the vertical, more than the earth's horizontal
    # 19 uT. VQF alone holds the heading on the gyro, then takes the disturbed field for
    # the earth's; tracked in the plane, the offset is taken from the field
    t, data, truth = planar_robot()
    names, raws, times = sample_data.messages(data)
    errors = {}
    for tracking in (True, False):
        engine = AttitudeEngine(Settings(**FUSED9, fusion_mag_offset_tracking=tracking))
        error = errors_deg(feed_many(engine, names, raws, times).attitude, truth)
        errors[tracking] = error[t >= 90.0]
        if tracking:
            assert engine.fusion.iron.axes == 2 and engine.fusion.iron.trusted
            np.testing.assert_allclose(engine.fusion.iron.offset, [20.0, 10.0, 0.0],
                                       atol=0.2)
    assert errors[True].max() < 1.0
    assert errors[False].max() > 5.0


def test_a_magnet_on_from_the_start_is_found_and_the_heading_comes_right():
    # the first heading is the disturbed field's (nothing can know better yet); once the
    # offset is learnt and taken away, the filter's own rejection of the changed field
    # and its acceptance of the earth's bring the heading to the truth
    t, data, truth = planar_robot(seconds=120.0, on_at=0.0)
    names, raws, times = sample_data.messages(data)
    late = {}
    for tracking in (True, False):
        engine = AttitudeEngine(Settings(**FUSED9, fusion_mag_offset_tracking=tracking))
        error = errors_deg(feed_many(engine, names, raws, times).attitude, truth)
        assert error[t < 5.0].max() > 20.0              # the disturbed field's heading
        late[tracking] = error[t >= 60.0].max()
    assert late[True] < 1.0 and late[False] > 3.0


def test_smooth_knows_a_magnet_from_both_directions_of_time():
    # live, the magnet on from the start misleads the first heading; offline, a tracker
    # run backward knows it from the end of the run back to its start
    t, data, truth = planar_robot(seconds=120.0, on_at=0.0)
    names, raws, times = sample_data.messages(data)
    errors = {}
    for tracking in (True, False):
        engine = AttitudeEngine(Settings(**FUSED9, fusion_mag_offset_tracking=tracking))
        engine.fusion.record()
        live = feed_many(engine, names, raws, times).attitude
        for name, q in (('live', live), ('smooth', engine.fusion.smoothed())):
            errors[name, tracking] = errors_deg(q, truth)
    assert errors['live', True][t < 5.0].max() > 20.0
    assert errors['smooth', True].max() < 0.5
    assert errors['smooth', False].max() > 3.0


def test_both_ways_takes_the_mean_where_both_trust_one_the_one_where_one_does():
    forward = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 0.0, 0.0], [10.0, 2.0, 0.0]])
    backward = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 12.0, 0.0],
                         [14.0, 4.0, -2.0]])
    np.testing.assert_array_equal(both_ways(forward, backward), [
        [0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 12.0, 0.0], [12.0, 3.0, -1.0]])


def test_smooth_without_a_magnet_is_the_smooth_without_tracking():
    names, raws, times = sample_data.messages(sample_data.load())
    smooth = []
    for tracking in (True, False):
        engine = AttitudeEngine(Settings(**FUSED9, fusion_mag_offset_tracking=tracking))
        engine.fusion.record()
        feed_many(engine, names, raws, times)
        smooth.append(engine.fusion.smoothed())
    np.testing.assert_array_equal(smooth[0], smooth[1])


def test_without_an_offset_the_stream_is_the_one_without_tracking():
    data = sample_data.load()
    names, raws, times = sample_data.messages(data)
    on = feed_many(AttitudeEngine(Settings(**FUSED9)), names, raws, times).attitude
    off = feed_many(AttitudeEngine(Settings(**FUSED9, fusion_mag_offset_tracking=False)),
                    names, raws, times).attitude
    np.testing.assert_array_equal(on, off)


def test_tracking_off_or_without_the_magnetometer_there_is_no_tracker():
    assert AttitudeEngine(Settings(**FUSED9, fusion_mag_offset_tracking=False)).fusion.iron \
        is None
    assert AttitudeEngine(Settings(imu_mode='fused')).fusion.iron is None
    assert 'magnetic offset applied' not in AttitudeEngine(
        Settings(imu_mode='fused')).fusion.counts


def test_process_says_what_it_applied(tmp_path, magnet_excerpt):
    bag = sample_data.write_bag(tmp_path / 'bag', data=magnet_excerpt)
    run = tool('process', bag, tmp_path / 'out', '-p', 'imu_mode:=fused', '-p',
               'use_magnetometer:=true')
    assert run.returncode == 0, run.stderr
    assert 'magnetic offset applied' in run.stdout


def test_the_status_says_why_an_estimate_is_not_applied():
    tracker = HardIronTracker()
    values = dict(tracker.status())
    assert values['magnetic offset (T)'] == [0.0, 0.0, 0.0]
    assert values['magnetic offset state'] == ('not applied: the turning seen does not '
                                               'determine it yet')
    times, attitudes = tumble(30.0)
    tracker, _ = run(times, attitudes, lambda t: np.array([12.0, -6.0, 25.0]))
    values = dict(tracker.status())
    assert values['magnetic offset state'] == 'applied'
    assert values['magnetic offset axes'] == 3
    np.testing.assert_allclose(values['magnetic offset (T)'], [12e-6, -6e-6, 25e-6],
                               atol=1e-9)
    tracker, _ = run(times, attitudes, lambda t: np.array([3.0, 0.0, 0.0]))
    assert dict(tracker.status())['magnetic offset state'] == 'not applied: below 12 uT'
    tracker, _ = run(times, attitudes, lambda t: 0.0, noise=8.0)
    state = dict(tracker.status())['magnetic offset state']
    assert state in ('not applied: the field does not turn with the body',
                     'not applied: the turning seen does not determine it yet')
