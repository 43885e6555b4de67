"""SLERP, interpolation of a sampled stream, angular velocity, AttitudeHistory (scipy oracle)."""

import math
import warnings

from hypothesis import given, strategies as st
import numpy as np
import pytest
from quat_tools import core
from scipy.spatial.transform import Rotation, Slerp

SEC = 10**9


def to_scipy(q):
    return Rotation.from_quat(np.asarray(q)[..., [1, 2, 3, 0]])


def same_rotation(a, b, atol):
    dots = np.abs(np.sum(np.asarray(a) * np.asarray(b), axis=-1))
    np.testing.assert_allclose(dots, 1.0, rtol=0, atol=atol)


def random_q(rng, n):
    return core.normalize(rng.normal(size=(n, 4)))


def test_slerp_against_scipy_with_the_sign_of_p():
    rng = np.random.default_rng(0)
    p, q = random_q(rng, 500), random_q(rng, 500)
    t = rng.uniform(0, 1, 500)
    out = core.slerp(p, q, t)
    for k in range(0, 500, 7):
        ref = Slerp([0.0, 1.0], to_scipy(np.stack([p[k], q[k]])))([t[k]])
        same_rotation(out[k], ref.as_quat()[0][[3, 0, 1, 2]], 1e-14)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-15)
    assert (np.sum(out * p, axis=1) > 0).all()          # the shorter arc, from p
    np.testing.assert_array_equal(core.slerp(p, q, 0.0), p)       # t = 0: p exactly
    same_rotation(core.slerp(p, q, 1.0), q, 1e-15)
    same_rotation(core.slerp(p, -q, t), out, 1e-15)               # q and -q alike


def test_slerp_is_accurate_for_nearly_equal_and_opposite_inputs():
    p = core.from_axis_angle([0.3, 0.1, 1.0], 0.7)
    for gap in (1e-6, 1e-9, 1e-12, 1e-15):
        q = core.multiply(p, core.from_axis_angle([1.0, 0.0, 0.0], gap))
        half = core.slerp(p, q, 0.5)
        angle = core.to_axis_angle(core.multiply(core.conjugate(p), half))[1]
        assert abs(angle - gap / 2) <= 2e-16, gap       # rounding, not sqrt(eps) of acos
        np.testing.assert_allclose(core.slerp(p, -q, 0.5), half, atol=1e-16)
    # exactly opposite signs of one rotation: the same rotation for every t
    same_rotation(core.slerp(p, -p, 0.3), p, 1e-15)


def test_slerp_broadcasts_and_refuses_bad_input():
    p = core.from_axis_angle([0, 0, 1], [0.0, 1.0])
    out = core.slerp(p[:, None, :], p[None, :, :], np.array([0.25, 0.5]))
    assert out.shape == (2, 2, 4)
    with pytest.raises(core.InvalidInputError) as info:
        core.slerp(p, p, [0.1, 0.2, 0.3])
    assert info.value.reason == 'wrong_shape'
    with pytest.raises(core.InvalidInputError):
        core.slerp(p[0], p[1], math.nan)
    with pytest.raises(core.InvalidQuaternionError):
        core.slerp([0, 0, 0, 0], p[1], 0.5)


@given(st.floats(0.0, 1.0), st.floats(-20.0, 20.0), st.floats(0.0, 1.0))
def test_slerp_follows_one_great_circle_at_constant_speed(angle_fraction, offset, t):
    """Slerp(p, q, t) of q = p R(theta) is p R(t theta) (theta < pi: the shorter arc)."""
    theta = angle_fraction * math.pi * 0.999
    p = core.from_axis_angle([0.2, -0.4, 1.0], offset)
    q = core.multiply(p, core.from_axis_angle([0.5, 0.5, -0.1], theta))
    expected = core.multiply(p, core.from_axis_angle([0.5, 0.5, -0.1], t * theta))
    same_rotation(core.slerp(p, q, t), expected, 1e-14)


def test_interpolate_between_samples_and_exactly_at_them():
    rng = np.random.default_rng(1)
    stamps = np.cumsum(rng.uniform(0.01, 0.1, 50))
    qs = random_q(rng, 50)
    at = rng.uniform(stamps[0], stamps[-1], 300)
    out = core.interpolate(stamps, qs, at)
    ref = Slerp(stamps, to_scipy(qs))(at).as_quat()[:, [3, 0, 1, 2]]
    same_rotation(out, ref, 1e-13)
    np.testing.assert_array_equal(core.interpolate(stamps, qs, stamps), qs)   # exactly
    np.testing.assert_array_equal(core.interpolate(stamps, qs, stamps[7]), qs[7])
    # equal stamps: a time equal to them gives the last of them
    dup = np.array([0.0, 1.0, 1.0, 2.0])
    np.testing.assert_array_equal(core.interpolate(dup, qs[:4], 1.0), qs[2])


def test_interpolate_never_extrapolates():
    stamps, qs = [1.0, 2.0], core.from_axis_angle([0, 0, 1], [0.0, 1.0])
    with pytest.raises(core.ExtrapolationError) as info:
        core.interpolate(stamps, qs, [1.5, 0.999])
    assert info.value.reason == 'too_old' and 'into the past' in str(info.value)
    with pytest.raises(core.ExtrapolationError) as info:
        core.interpolate(stamps, qs, 2.0000001)
    assert info.value.reason == 'future' and 'into the future' in str(info.value)
    assert isinstance(info.value, ValueError)
    with pytest.raises(core.InvalidInputError) as info:
        core.interpolate([2.0, 1.0], qs, 1.5)
    assert info.value.reason == 'not_sorted'


@pytest.mark.parametrize('frame', ['body', 'base'])
def test_angular_velocity_is_exact_for_a_constant_rate(frame):
    omega = np.array([0.4, -1.1, 2.5])
    tracker = core.AttitudeTracker(frame, initial=core.from_axis_angle([1, 2, 3], 0.8))
    stamps, qs = [0.0], [tracker.attitude]
    for k in range(1, 40):
        dt = 0.01 * (1 + k % 3)
        tracker.integrate_angular_velocity(omega, dt)
        stamps.append(stamps[-1] + dt)
        qs.append(tracker.attitude)
    w = core.angular_velocity(stamps, qs, frame)
    assert w.shape == (39, 3)
    np.testing.assert_allclose(w, np.broadcast_to(omega, w.shape), rtol=0, atol=1e-12)
    # the signs of the samples do not matter (the shorter arc)
    flipped = np.array(qs) * np.where(np.arange(40) % 2, -1.0, 1.0)[:, None]
    np.testing.assert_allclose(core.angular_velocity(stamps, flipped, frame), w, atol=1e-12)


def test_angular_velocity_refuses_bad_stamps():
    qs = core.from_axis_angle([0, 0, 1], [0.0, 0.1, 0.2])
    for stamps, reason in (([0.0, 0.0, 1.0], 'bad_dt'), ([0.0, 1.0], 'wrong_shape'),
                           ([0.0, 2.0, 1.0], 'not_sorted')):
        with pytest.raises(core.InvalidInputError) as info:
            core.angular_velocity(stamps, qs)
        assert info.value.reason == reason
    with pytest.raises(core.InvalidInputError):
        core.angular_velocity([0.0, 1.0, 2.0], qs, frame='world')
    np.testing.assert_allclose(core.angular_velocity([0.0, 1e-3], [qs[0], qs[0]]), 0.0)


def test_angular_velocity_beyond_float64_is_overflow_not_inf():
    # a turn over a subnormal dt: the rate is beyond float64 (it was inf with a
    # RuntimeWarning); the largest finite rates still come out
    qs = core.from_axis_angle([0, 0, 1], [0.0, 0.4, 0.8])
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        with pytest.raises(core.InvalidInputError, match='overflows float64') as info:
            core.angular_velocity([0.0, 5e-324, 1e-323], qs)
        assert info.value.reason == 'overflow'
        np.testing.assert_allclose(core.angular_velocity([0.0, 1e-300, 2e-300], qs)[:, 2],
                                   0.4e300, rtol=1e-12)
        np.testing.assert_array_equal(core.angular_velocity([0.0, 5e-324], [qs[0], qs[0]]),
                                      [[0.0, 0.0, 0.0]])


def test_history_looks_up_by_slerp_and_keeps_its_duration():
    h = core.AttitudeHistory(1.0)
    rng = np.random.default_rng(3)
    qs = random_q(rng, 30)
    stamps = (np.arange(30) * 0.1 * SEC).astype(np.int64)
    order = rng.permutation(30)
    for k in order:                                   # out of order: kept sorted
        h.add(int(stamps[k]), qs[k])
    # only the last second (of the newest stamp) is kept
    assert h.span == (int(stamps[-1]) - SEC, int(stamps[-1]))
    assert len(h) == 11
    np.testing.assert_array_equal(h.at(int(stamps[25])), qs[25])       # exactly a sample
    mid = int(stamps[25]) + SEC // 40
    ref = Slerp([0.0, 1.0], to_scipy(qs[25:27]))([0.25]).as_quat()[0][[3, 0, 1, 2]]
    same_rotation(h.at(mid), ref, 1e-14)
    with pytest.raises(core.ExtrapolationError) as info:
        h.at(int(stamps[-1]) - SEC - 1)
    assert info.value.reason == 'too_old'
    with pytest.raises(core.ExtrapolationError) as info:
        h.at(int(stamps[-1]) + 1)
    assert info.value.reason == 'future'
    h.clear()
    assert len(h) == 0 and h.span is None
    with pytest.raises(core.ExtrapolationError) as info:
        h.at(0)
    assert info.value.reason == 'future'


def test_history_memory_is_bounded():
    h = core.AttitudeHistory(1e6, max_samples=1000)
    for k in range(5000):
        h.add(k, [1.0, 0.0, 0.0, 0.0])
    assert len(h) == 1000 and h.span == (4000, 4999)
    timed = core.AttitudeHistory(1.0)
    for k in range(20000):                           # 20 s at 1 kHz, 1 s kept
        timed.add(k * 10**6, (1.0, 0.0, 0.0, 0.0))
        # the storage too, not only the count: the oldest leave in O(1) and the lists
        # are cut when their dead head outgrows what is kept
        assert len(timed._stamps) <= 2 * len(timed) + 1
    assert len(timed) == 1001 and timed.span == (18999 * 10**6, 19999 * 10**6)
    for bad in (0.0, -1.0, math.inf, math.nan, '1', 10 ** 400, 1e300, 1e11, None, 1j):
        with pytest.raises(core.InvalidInputError):
            core.AttitudeHistory(bad)
    assert core.AttitudeHistory(9e9).duration_ns == 9 * 10**18     # 285 years: int64 holds it
    for bad in (0, -5, 2.5):
        with pytest.raises(core.InvalidInputError):
            core.AttitudeHistory(1.0, max_samples=bad)


BAD_STAMPS = [1.5, -0.5, '5', b'5', 1j, math.nan, math.inf, 10 ** 400, 2 ** 63, -2 ** 63 - 1,
              None, True, np.float64(2.5), np.uint64(2 ** 63), [5]]


@pytest.mark.parametrize('bad', BAD_STAMPS, ids=repr)
def test_history_stamps_are_integer_nanoseconds(bad):
    h = core.AttitudeHistory(1.0)
    h.add(0, (1.0, 0.0, 0.0, 0.0))
    q = core.from_axis_angle([0, 0, 1], 0.1)
    for call in (lambda: h.add(bad, q), lambda: h.at(bad), lambda: h.samples(bad),
                 lambda: h.extend([bad], [q]), lambda: h.extend(np.array([bad]), [q]),
                 lambda: h.extend([[1, 2], [bad]], [q, q])):
        with pytest.raises(core.InvalidInputError) as info:
            call()
        assert info.value.reason in ('bad_stamp', 'wrong_shape')
    assert len(h) == 1 and h.span == (0, 0)


def test_history_takes_integers_and_whole_floats_alike():
    q = core.from_axis_angle([0, 0, 1], 0.1)
    ints, floats = core.AttitudeHistory(10.0), core.AttitudeHistory(10.0)
    ints.add(0, (1.0, 0.0, 0.0, 0.0))
    floats.add(0.0, (1.0, 0.0, 0.0, 0.0))
    ints.add(2 * 10**9, q)
    floats.add(np.float64(2e9), q)
    ints.extend(np.array([3, 4], dtype=np.uint32) * 10**9, [q, q])
    floats.extend([3e9, 4e9], [q, q])
    assert ints.span == floats.span == (0, 4 * 10**9)
    assert type(floats.span[1]) is int
    assert ints.at(10**9).tolist() == floats.at(1e9).tolist()
    assert ints.samples(np.int64(2 * 10**9))[0] == floats.samples(2e9)[0] == 1
    for bad in (True, False):
        with pytest.raises(core.InvalidInputError):
            core.AttitudeHistory(bad)
        with pytest.raises(core.InvalidInputError):
            core.AttitudeHistory(1.0, max_samples=bad)


@pytest.mark.parametrize('max_samples', [7, 10**6])
def test_history_extend_is_add_one_by_one(max_samples):
    rng = np.random.default_rng(8)
    qs = random_q(rng, 3000)
    qs[::7] *= 1.0 + 1e-9                            # some not unit: normalized alike
    stamps = np.cumsum(rng.choice([0, 1, 2, 3], size=3000)) * 10**6
    single = core.AttitudeHistory(0.05, max_samples)
    bulk = core.AttitudeHistory(0.05, max_samples)
    for lo in range(0, 3000, 500):
        for k in range(lo, lo + 500):
            single.add(int(stamps[k]), tuple(qs[k].tolist()) if k % 2 else qs[k])
        bulk.extend(stamps[lo:lo + 500], qs[lo:lo + 500])
        assert single.span == bulk.span and len(single) == len(bulk)
        oldest, newest = single.span
        for t in rng.integers(oldest, newest + 1, size=50).tolist() + [oldest, newest]:
            assert single.at(t).tolist() == bulk.at(t).tolist()      # bit for bit
    with pytest.raises(core.InvalidInputError):
        bulk.extend([int(stamps[-1]) - 1], qs[:1])                  # older than the newest


@pytest.mark.parametrize('max_samples', [5, 10**6])
def test_history_extend_at_answers_as_at_did_meanwhile(max_samples):
    # the row form of at(): query k is asked when the history held count[k] samples (its
    # own kept ones, then the new ones); each answer is at()'s of then, to rounding (the
    # SLERP as arrays), or too old (the oldest kept then is after it: eviction by
    # duration and by max_samples alike)
    rng = np.random.default_rng(11)
    n, before = 400, 150                            # samples in all; before the run
    qs = random_q(rng, n)
    stamps = np.cumsum(rng.choice([0, 1, 2, 5], size=n)) * 10**6 + 10**9
    single = core.AttitudeHistory(0.04, max_samples)
    bulk = core.AttitudeHistory(0.04, max_samples)
    for k in range(before):
        single.add(int(stamps[k]), qs[k])
    bulk.extend(stamps[:before], qs[:before])
    kept = len(bulk)
    queried, count, want, want_oldest = [], [], [], []
    for k in range(before, n):
        single.add(int(stamps[k]), qs[k])
        oldest, newest = single.span
        for t in (int(rng.integers(oldest - 3 * 10**6, newest + 1)), oldest, newest):
            queried.append(t)
            count.append(kept + k + 1 - before)
            want_oldest.append(oldest)
            want.append(single.at(t) if t >= oldest else None)
    q, oldest = bulk.extend_at(stamps[before:], qs[before:], np.array(queried),
                               np.array(count))
    assert oldest.tolist() == want_oldest
    too_old = [w is None for w in want]
    assert any(too_old) and not all(too_old)
    for row, w in zip(q, want):
        if w is not None:
            np.testing.assert_allclose(row, w, rtol=0, atol=1e-15)
    assert bulk.span == single.span and len(bulk) == len(single)
    q, oldest = bulk.extend_at([int(stamps[-1]) + 10**6], qs[:1], np.empty(0, dtype=np.int64),
                               np.empty(0, dtype=np.int64))
    assert q.shape == (0, 4) and oldest.shape == (0,)              # extended all the same
    assert bulk.span[1] == int(stamps[-1]) + 10**6


def test_slerp_at_one_is_q_exactly_on_the_shorter_arc():
    # t = 1 ends at q itself where dot(p, q) >= 0, at -q where the shorter arc ends there
    # (as t = 0 gives p exactly, and as interpolate gives a sample at its own stamp)
    rng = np.random.default_rng(12)
    p = core.normalize(rng.normal(size=(2000, 4)))
    q = core.normalize(rng.normal(size=(2000, 4)))
    out = core.slerp(p, q, 1.0)
    sign = np.where(np.sum(p * q, axis=1) < 0.0, -1.0, 1.0)[:, None]
    np.testing.assert_array_equal(out, sign * q)
    assert (sign < 0).any() and (sign > 0).any()
    np.testing.assert_array_equal(core.slerp(p[0], q[0], np.array([0.0, 1.0])),
                                  [p[0], sign[0, 0] * q[0]])
