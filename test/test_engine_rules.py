"""
The engine's rules, one case each, per message (feed) and through the batch (feed_many).

Every case puts one message among 40 plainly acceptable ones of the same input, so that
feed_many takes the run as arrays and must find the case message itself (its row mask);
both paths must give the case's outcome, and the same outcome for every other message.
Boundaries are tested at the exact value the docs name, and one step beyond.
"""

import math

from bag_factory import imu as imu_msg, matrix as matrix_msg, STORE
import numpy as np
import pytest
from quat_tools import conversions as conv, core
from quat_tools.batch import feed_many, MIN_BATCH
from quat_tools.engine import AttitudeEngine, Rejected
from quat_tools.parameters import Settings

SEC = 10**9
N, CASE = 40, 20
T0 = 100 * SEC
DT = 10_000_000                      # 10 ms between messages


def stamp(k):
    return T0 + k * DT


def quaternion(q, ns, frame=''):
    return conv.encode_quaternion_stamped(ns, frame, q)


def vector(v, ns, frame=''):
    return conv.encode_vector3_stamped(ns, frame, v)


def matrix(values, dims=((3, 9), (3, 3))):
    msg = matrix_msg(np.asarray(values, dtype=float).ravel(), dims)
    return bytes(STORE.serialize_cdr(msg, 'std_msgs/msg/Float64MultiArray'))


def imu(ns, omega=(0.0, 0.0, 0.3), q=(1.0, 0.0, 0.0, 0.0), cov0=0.0):
    return bytes(STORE.serialize_cdr(imu_msg(ns, omega, q, cov0), 'sensor_msgs/msg/Imu'))


def plain(name, k):
    """Return message k of a plainly acceptable run of an input."""
    if name in ('orientation', 'increment'):
        return quaternion(core.from_axis_angle([0.1, 0.2, 1.0], 0.05 * k), stamp(k))
    if name == 'rotation_matrix':
        return matrix(core.to_matrix(core.from_axis_angle([1.0, 0.0, 0.2], 0.05 * k)))
    if name == 'imu':
        return imu(stamp(k))
    return vector([1.0, 2.0, 3.0], stamp(k))


def both_paths(settings, name, raws, times=None):
    """
    Feed raws one by one and with feed_many; assert both agree; return the outcomes.

    The outcomes: per message, None (accepted) or the rejection reason; and the two
    engines and the batch. A run of vectors holds no attitude: it is taken with
    vector_timing latest (with stamp every vector would wait; test_vector_timing.py and
    test_batch.py take that).
    """
    if name == 'vector':
        settings = settings.replace(vector_timing='latest')
    times = times or [stamp(k) for k in range(len(raws))]
    single, batched = AttitudeEngine(settings), AttitudeEngine(settings)
    outcomes, outputs = [], []
    for raw, t in zip(raws, times):
        try:
            out = single.feed(name, raw, lambda: t)
        except Rejected as rejection:
            outcomes.append(rejection.reason)
            continue
        outcomes.append(None)
        outputs.append(out)
    batch = feed_many(batched, name, raws, times)
    assert list(batch.index) == [k for k, o in enumerate(outcomes) if o is None]
    assert batched.stats == single.stats
    assert batched.time_jumps == single.time_jumps
    assert batched.order.last_stamp(name) == single.order.last_stamp(name)
    assert batched.imu.reference == single.imu.reference
    assert list(batch.stamps) == [o.stamp_ns for o in outputs]
    np.testing.assert_allclose(batch.attitude, [o.attitude for o in outputs], rtol=0,
                               atol=1e-13)
    return outcomes, single, batched, batch


def case(name, raw, settings=None, expected=None, times=None):
    """Run the case message among plain ones; assert its outcome; return both_paths'."""
    raws = [plain(name, k) for k in range(N)]
    raws[CASE] = raw
    assert N - CASE - 1 >= MIN_BATCH            # the plain stretches are batched
    result = both_paths(settings or Settings(), name, raws, times)
    outcomes = result[0]
    assert outcomes[CASE] == expected
    assert outcomes[:CASE] + outcomes[CASE + 1:] == [None] * (N - 1)
    return result


UNIT = core.from_axis_angle([0.0, 1.0, 0.0], 0.3)
REJECTED = [
    ('orientation', quaternion([0.0, 0.0, 0.0, 0.0], stamp(CASE)), 'zero_norm'),
    ('orientation', quaternion([math.nan, 0.0, 0.0, 1.0], stamp(CASE)), 'non_finite'),
    ('orientation', quaternion(1.5 * UNIT, stamp(CASE)), 'norm_out_of_tolerance'),
    ('increment', quaternion([0.0, 0.0, 0.0, 0.0], stamp(CASE)), 'zero_norm'),
    ('increment', quaternion([math.inf, 0.0, 0.0, 1.0], stamp(CASE)), 'non_finite'),
    ('increment', quaternion(0.98 * UNIT, stamp(CASE)), 'norm_out_of_tolerance'),
    ('rotation_matrix', matrix(np.diag([1.0, 1.0, 1.001])), 'not_orthonormal'),
    ('rotation_matrix', matrix(np.diag([1.0, 1.0, -1.0])), 'reflection'),
    ('rotation_matrix', matrix(np.eye(3).ravel()[:8], dims=((8, 1),)), 'wrong_size'),
    ('rotation_matrix', matrix(np.eye(3), dims=((9, 1),)), 'wrong_layout'),
    ('rotation_matrix', matrix([math.nan] + [0.0] * 8), 'non_finite'),
    ('rotation_matrix', b'\x00\x01\x00\x00\x02', 'undecodable'),
    ('imu', imu(stamp(CASE), omega=(math.nan, 0.0, 0.0)), 'non_finite'),
    ('imu', imu(stamp(CASE - 1)), 'bad_dt'),                      # dt = 0
    ('vector', vector([1.0, 0.0, 0.0], stamp(CASE), 'camera'), 'foreign_frame'),
    ('vector', vector([math.nan, 0.0, 0.0], stamp(CASE)), 'non_finite'),
    ('vector', vector([1.7e308, 1.7e308, 0.0], stamp(CASE)), 'overflow'),
    ('vector', b'\x00\x01\x00\x00', 'undecodable'),
]


@pytest.mark.parametrize('name, raw, reason', REJECTED,
                         ids=[f'{n}-{r}' for n, _, r in REJECTED])
def test_each_rejection_reason_per_message_and_in_a_batch(name, raw, reason):
    _, single, _, _ = case(name, raw, expected=reason)
    assert dict(single.stats[name].by_reason) == {reason: 1}
    assert single.stats[name].last_rejection.startswith(f'{reason}: ')


def test_a_string_without_its_terminator_is_undecodable():
    raw = bytearray(quaternion(UNIT, stamp(CASE), 'imu'))
    assert raw[16:20] == b'imu\x00'                   # length 4 at 12, then the text
    raw[19] = ord('x')
    case('orientation', bytes(raw), expected='undecodable')


def test_norm_exactly_at_the_tolerance_is_accepted_and_one_step_beyond_rejected():
    q = quaternion([1.5, 0.0, 0.0, 0.0], stamp(CASE))   # | |q| - 1 | = 0.5 exactly
    _, _, _, batch = case('orientation', q, Settings(norm_tolerance=0.5), expected=None)
    np.testing.assert_array_equal(batch.attitude[CASE], [1.0, 0.0, 0.0, 0.0])
    case('orientation', q, Settings(norm_tolerance=math.nextafter(0.5, 0.0)),
         expected='norm_out_of_tolerance')


def test_matrix_tolerance_is_the_largest_deviation_accepted():
    m = np.diag([1.0, 1.0, 1.0 + 1e-6])                 # max |R^T R - I| about 2e-6
    case('rotation_matrix', matrix(m), Settings(matrix_tolerance=3e-6), expected=None)
    case('rotation_matrix', matrix(m), Settings(matrix_tolerance=1e-6),
         expected='not_orthonormal')


@pytest.mark.parametrize('name', ['orientation', 'increment', 'imu', 'vector'])
def test_a_stamp_older_by_exactly_the_threshold_is_stale_and_by_more_a_time_jump(name):
    settings = Settings(time_jump_threshold=1.0)
    older = stamp(CASE - 1) - SEC                       # back by exactly 1.0 s
    raw = {'orientation': quaternion(UNIT, older), 'increment': quaternion(UNIT, older),
           'imu': imu(older), 'vector': vector([1.0, 0.0, 0.0], older)}[name]
    case(name, raw, settings, expected='stale')
    raws = [plain(name, k) for k in range(N)]
    raws[CASE] = {'orientation': quaternion(UNIT, older - 1),
                  'increment': quaternion(UNIT, older - 1), 'imu': imu(older - 1),
                  'vector': vector([1.0, 0.0, 0.0], older - 1)}[name]
    outcomes, single, _, _ = both_paths(settings, name, raws)
    assert single.time_jumps == single.stats[name].time_jumps == 1
    # the jumped message is accepted, the ones after it are in order after it; for the
    # IMU the reset made it the time reference, and the next dt is beyond imu_max_dt
    after = ['bad_dt'] if name == 'imu' else [None]
    assert outcomes[CASE:] == [None] + after + [None] * (N - CASE - 2)


def test_a_time_jump_resets_to_the_initial_attitude_before_the_message():
    start = core.from_axis_angle([1.0, 0.0, 0.0], 0.4)
    settings = Settings(initial_attitude=start.tolist())
    dq = core.from_axis_angle([0.0, 0.0, 1.0], 0.1)
    raws = [quaternion(dq, stamp(k)) for k in range(N)]
    raws[CASE] = quaternion(dq, stamp(0) - 5 * SEC)
    outcomes, single, _, batch = both_paths(settings, 'increment', raws)
    assert outcomes == [None] * N and single.time_jumps == 1
    # the stream restarts from the initial attitude at the jumped message
    np.testing.assert_allclose(batch.attitude[CASE], core.multiply(start, dq), atol=1e-15)


def test_zero_stamps_skip_the_order_rules_and_never_become_the_last_stamp():
    raws = [plain('orientation', k) for k in range(N)]
    raws[CASE] = quaternion(UNIT, 0)
    raws[CASE + 1] = quaternion(UNIT, stamp(CASE - 1) - SEC // 2)    # stale against CASE-1
    outcomes, single, _, _ = both_paths(Settings(), 'orientation', raws)
    assert outcomes[CASE] is None and outcomes[CASE + 1] == 'stale'
    assert outcomes.count('stale') == 1 and single.order.last_stamp('orientation') == stamp(N - 1)


def test_imu_the_first_rate_sets_the_time_and_dt_exactly_imu_max_dt_integrates():
    settings = Settings(imu_max_dt=0.5)
    omega = (0.0, 0.0, 0.3)
    times = [stamp(k) for k in range(N)]
    times[CASE:] = [t + SEC // 2 - DT for t in times[CASE:]]        # dt 0.5 s exactly
    raws = [imu(t, omega) for t in times]
    outcomes, _, _, batch = both_paths(settings, 'imu', raws, times)
    assert outcomes == [None] * N
    np.testing.assert_array_equal(batch.attitude[0], [1.0, 0.0, 0.0, 0.0])  # the reference
    total = (times[-1] - times[0]) * 1e-9
    np.testing.assert_allclose(batch.attitude[-1], core.from_axis_angle(omega, 0.3 * total),
                               atol=1e-14)


def test_imu_a_gap_beyond_imu_max_dt_is_rejected_and_restarts_the_time_reference():
    settings = Settings(imu_max_dt=0.5)
    omega = (0.0, 0.0, 0.3)
    times = [stamp(k) for k in range(N)]
    times[CASE:] = [t + SEC // 2 - DT + 1 for t in times[CASE:]]    # dt 0.5 s + 1 ns
    outcomes, _, _, batch = both_paths(settings, 'imu', [imu(t, omega) for t in times],
                                       times)
    assert outcomes[CASE] == 'bad_dt' and outcomes.count('bad_dt') == 1
    # integration resumes from the gap message: the gap itself is never integrated
    turned = ((times[CASE - 1] - times[0]) + (times[-1] - times[CASE])) * 1e-9
    np.testing.assert_allclose(batch.attitude[-1], core.from_axis_angle(omega, 0.3 * turned),
                               atol=1e-14)


def test_imu_zero_stamps_take_the_clock_for_dt():
    omega = (0.0, 0.0, 0.3)
    times = [stamp(k) for k in range(N)]
    raws = [imu(0 if k == CASE else t, omega) for k, t in enumerate(times)]
    outcomes, single, _, batch = both_paths(Settings(), 'imu', raws, times)
    # a zero stamp is no stamp: the output is stamped with the clock (the bag time)
    assert outcomes == [None] * N and batch.stamps[CASE] == times[CASE]
    assert single.stats['imu'].zero_stamps == 1
    np.testing.assert_allclose(batch.attitude[-1], core.from_axis_angle(
        omega, 0.3 * (times[-1] - times[0]) * 1e-9), atol=1e-14)
    assert single.imu.reference == times[-1]


def test_rep_145_an_imu_without_orientation_is_refused_in_orientation_mode():
    settings = Settings(imu_mode='orientation')
    case('imu', imu(stamp(CASE), q=UNIT, cov0=-1.0), settings, expected='no_orientation')
    # any other covariance is an orientation; in angular_velocity mode -1 does not matter
    case('imu', imu(stamp(CASE), q=UNIT, cov0=-0.5), settings, expected=None)
    case('imu', imu(stamp(CASE), cov0=-1.0), Settings(), expected=None)


def test_a_vector_in_body_frame_or_without_frame_is_rotated():
    for frame in ('', 'base_link'):
        _, _, _, batch = case('vector', vector([0.0, 1e301, 0.0], stamp(CASE), frame))
        np.testing.assert_array_equal(batch.vector[CASE], [0.0, 1e301, 0.0])
    case('vector', vector([0.0, 1.0, 0.0], stamp(CASE), 'cam'), Settings(body_frame='cam'))


# -- a message is refused from its length fields, whatever it holds ----------------------

def declared(count, values=(), dims=0):
    """Return a Float64MultiArray declaring `count` values and `dims` dims, holding `values`."""
    import struct
    body = struct.pack('<I', dims) + b''.join(
        struct.pack('<I', 2) + b'r\x00' + b'\x00\x00' + struct.pack('<II', 3, 3)
        for _ in range(min(dims, 4)))
    body += struct.pack('<II', 0, count)
    body += b'\x00' * (-(len(body)) % 8)
    return b'\x00\x01\x00\x00' + body + struct.pack(f'<{len(values)}d', *values)


def test_a_matrix_declaring_another_count_is_wrong_size_without_its_values():
    # declares a million values and holds nine: refused from the count, not 'undecodable'
    case('rotation_matrix', declared(10**6, [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]),
         expected='wrong_size')
    case('rotation_matrix', declared(10**6), expected='wrong_size')


def test_a_matrix_declaring_too_many_dims_is_wrong_layout_without_reading_them():
    case('rotation_matrix', declared(9, dims=10**6), expected='wrong_layout')


@pytest.mark.parametrize('name', ['orientation', 'increment', 'vector'])
def test_a_frame_id_of_megabytes_is_oversized(name):
    huge = 'x' * 2**20
    raw = (vector([1.0, 0.0, 0.0], stamp(CASE), huge) if name == 'vector'
           else quaternion(UNIT, stamp(CASE), huge))
    case(name, raw, expected='oversized')
    # declared but not there: refused from the length field all the same
    case(name, raw[:64], expected='oversized')
    # the longest frame_id taken
    longest = 'f' * conv.MAX_FRAME_ID
    settings = Settings(body_frame=longest)
    ok = (vector([1.0, 0.0, 0.0], stamp(CASE), longest) if name == 'vector'
          else quaternion(UNIT, stamp(CASE), longest))
    case(name, ok, settings, expected=None)


# -- the IMU clock: a refused sample changes nothing; a real gap is the next one agreeing -

def imu_full(ns, omega=(0.0, 0.0, 0.3), acc=(0.0, 0.0, 9.80665), frame='', motion=None):
    """Return an Imu with every field given (motion: the 24 values after the orientation's)."""
    if motion is None:
        motion = [*omega] + [0.0] * 9 + [*acc] + [0.0] * 9
    return conv.encode_imu(ns, frame, conv.imu_values((1.0, 0.0, 0.0, 0.0), [0.0] * 9,
                                                      motion))


@pytest.mark.parametrize('mode', ['angular_velocity', 'fused'])
def test_one_imu_stamped_far_ahead_is_refused_and_the_stream_goes_on(mode):
    # the 11th of 40 stamped 5 s ahead: it alone is refused; the next integrates from the
    # 10th over 2 periods, and every later one as before (the fuzz's 'future' stamp)
    settings = Settings(imu_mode=mode)
    times = [stamp(k) for k in range(N)]
    raws = [imu_full(t) for t in times]
    raws[CASE] = imu_full(times[CASE] + 5 * SEC)
    outcomes, single, batched, batch = both_paths(settings, 'imu', raws, times)
    assert outcomes == [None] * CASE + ['bad_dt'] + [None] * (N - CASE - 1)
    assert single.stats['imu'].last_rejection == ('bad_dt: dt = 5.01 s is not in (0, '
                                                  'imu_max_dt = 1]')
    assert single.imu.reference == batched.imu.reference == stamp(N - 1)
    if mode == 'angular_velocity':
        # the whole span is integrated: nothing lost but the one sample
        np.testing.assert_allclose(batch.attitude[-1], core.from_axis_angle(
            (0.0, 0.0, 1.0), 0.3 * (times[-1] - times[0]) * 1e-9), atol=1e-14)


def test_a_stamp_far_ahead_then_the_stream_again_in_a_flood_is_never_stuck():
    # one stamp at the end of time among many: as the live fuzz flood had it
    times = [stamp(k) for k in range(3 * N)]
    raws = [imu_full(t) for t in times]
    for k in (5, 30, 31, 77):
        raws[k] = imu_full((2**31 - 1) * SEC)
    outcomes, single, _, _ = both_paths(Settings(), 'imu', raws, times)
    assert [k for k, o in enumerate(outcomes) if o] == [5, 30, 31, 77]
    assert single.stats['imu'].accepted == 3 * N - 4


def test_a_real_gap_is_told_by_the_next_sample_agreeing_with_the_refused_one():
    # dt 2 s > imu_max_dt: the sample after the gap is refused; the one after it lies
    # 10 ms from it and 2.01 s from the reference: it integrates over those 10 ms
    settings = Settings(imu_max_dt=1.0)
    omega = (0.0, 0.0, 0.3)
    times = [stamp(k) for k in range(N)]
    times[CASE:] = [t + 2 * SEC for t in times[CASE:]]
    outcomes, single, _, batch = both_paths(settings, 'imu', [imu_full(t, omega)
                                                              for t in times], times)
    assert outcomes == [None] * CASE + ['bad_dt'] + [None] * (N - CASE - 1)
    turned = ((times[CASE - 1] - times[0]) + (times[-1] - times[CASE])) * 1e-9
    np.testing.assert_allclose(batch.attitude[-1], core.from_axis_angle(omega, 0.3 * turned),
                               atol=1e-14)
    # the agreeing sample must lie within imu_max_dt of the refused one: at exactly
    # imu_max_dt it agrees, one nanosecond beyond it does not (and is the new candidate)
    for after, expected in ((SEC, None), (SEC + 1, 'bad_dt')):
        times = [stamp(k) for k in range(N)]
        times[CASE] += 5 * SEC
        times[CASE + 1:] = [times[CASE] + after + (k - CASE - 1) * DT
                            for k in range(CASE + 1, N)]
        outcomes, _, _, _ = both_paths(settings, 'imu', [imu_full(t, omega) for t in times],
                                       times)
        assert outcomes[CASE:CASE + 3] == ['bad_dt', expected, None], after


# -- the fused filter refuses what it cannot compute with, before it sees it -------------

def test_a_gyro_rate_the_filter_cannot_compute_with_is_refused_and_the_filter_goes_on():
    settings = Settings(imu_mode='fused')
    # the norm of the rate scaled to the filter's period (dt / period = 1 here) must be
    # below fusion.FILTER_LIMIT = 1e150: 1e150 / sqrt(2) per axis is the boundary
    from quat_tools.fusion import FILTER_LIMIT
    at = FILTER_LIMIT / math.sqrt(2.0)
    for omega, expected in (((1e300, 1e300, 0.0), 'non_finite'),
                            ((math.nextafter(at, 2 * at), at, 0.0), 'non_finite'),
                            ((1e140, 1e140, 0.0), None)):
        raws = [imu_full(stamp(k)) for k in range(N)]
        raws[CASE] = imu_full(stamp(CASE), omega)
        outcomes, single, _, batch = both_paths(settings, 'imu', raws)
        assert outcomes == [None] * CASE + [expected] + [None] * (N - CASE - 1), omega
        assert np.isfinite(batch.attitude).all() and np.isfinite(batch.rpy).all()
        if expected is None:
            continue
        # refused: the stream is that of the run without the message, bit for bit, and
        # the filter's state holds NaN only where VQF marks a filter not started yet
        _, without, _, plain = both_paths(settings, 'imu', raws[:CASE] + raws[CASE + 1:])
        np.testing.assert_array_equal(batch.attitude, plain.attitude)
        for key, value in single.fusion._filter.state.items():
            np.testing.assert_array_equal(np.isnan(np.asarray(value, dtype=float)), np.isnan(
                np.asarray(without.fusion._filter.state[key], dtype=float)), err_msg=key)


def test_a_magnetic_field_the_filter_cannot_compute_with_is_refused():
    from quat_tools.fusion import FILTER_LIMIT
    settings = Settings(imu_mode='fused', use_magnetometer=True)
    # the largest field (tesla) whose norm in microtesla is below the limit, and the next
    largest = 1e144
    while largest * 1e6 >= FILTER_LIMIT:
        largest = math.nextafter(largest, 0.0)
    beyond = math.nextafter(largest, math.inf)
    for field, expected in (((1e308, 0.0, 0.0), 'overflow'), ((beyond, 0.0, 0.0), 'overflow'),
                            ((largest, 0.0, 0.0), None), ((2e-5, 0.0, -4e-5), None)):
        engine = AttitudeEngine(settings)
        engine.feed('imu', imu_full(stamp(0)), lambda: stamp(0))
        raw = conv.encode_magnetic_field_rows(np.array([stamp(0)]), '',
                                              np.array([field]))[0].tobytes()
        try:
            engine.feed('magnetic_field', raw, lambda: stamp(0))
            outcome = None
        except Rejected as exc:
            outcome = exc.reason
        assert outcome == expected, field


# -- a value the run does not use is not converted; one it copies is checked first -------

NAN, INF = math.nan, math.inf


def motion_with(field, value):
    motion = [0.0, 0.0, 0.3] + [0.0] * 9 + [0.0, 0.0, 9.80665] + [0.0] * 9
    at = {'angular_velocity': 0, 'angular_velocity_covariance': 3,
          'linear_acceleration': 12, 'linear_acceleration_covariance': 15}[field]
    motion[at + 1] = value
    return motion


@pytest.mark.parametrize('field', ['angular_velocity_covariance', 'linear_acceleration',
                                   'linear_acceleration_covariance'])
@pytest.mark.parametrize('value', [NAN, INF, -INF])
@pytest.mark.parametrize('mode', ['angular_velocity', 'orientation', 'fused'])
def test_a_non_finite_value_attitude_imu_copies_is_refused_with_publish_imu(
        field, value, mode):
    raw = imu_full(stamp(CASE), motion=motion_with(field, value))
    on = Settings(imu_mode=mode, publish_imu=True, gyro_bias=[0.001, 0.0, 0.0])
    raws = [imu_full(stamp(k)) for k in range(N)]
    raws[CASE] = raw
    outcomes, single, _, _ = both_paths(on, 'imu', raws)
    assert outcomes == [None] * CASE + ['non_finite'] + [None] * (N - CASE - 1)
    assert single.stats['imu'].last_rejection.startswith(f'non_finite: {field} has non-finite')
    # without an output that copies it, the value is not used: accepted (unless the mode
    # itself uses the specific force: fused)
    off = Settings(imu_mode=mode, gyro_bias=[0.001, 0.0, 0.0])
    expected = 'non_finite' if (mode == 'fused' and field == 'linear_acceleration') else None
    outcomes, _, _, _ = both_paths(off, 'imu', raws)
    assert outcomes[CASE] == expected


def test_acceleration_world_checks_the_specific_force_it_turns():
    raws = [imu_full(stamp(k)) for k in range(N)]
    raws[CASE] = imu_full(stamp(CASE), motion=motion_with('linear_acceleration', -INF))
    on = Settings(publish_acceleration_world=True)
    outcomes, _, _, _ = both_paths(on, 'imu', raws)
    assert outcomes[CASE] == 'non_finite'
    raws[CASE] = imu_full(stamp(CASE), motion=motion_with('linear_acceleration_covariance',
                                                          NAN))
    outcomes, _, _, _ = both_paths(on, 'imu', raws)
    assert outcomes[CASE] is None                 # the covariance is not published there


def test_a_magnetometer_not_used_is_ignored_whatever_it_holds_under_mounting_from_tf():
    from quat_tools.batch import feed_many
    settings = Settings(mounting_from_tf=True, imu_mode='fused')
    mount = conv.encode_tf_message(0, 'base_link', 'imu_link', (0.0, 1.0, 0.0, 0.0))
    fields = np.tile([2e-5, 0.0, -4e-5], (N, 1))
    fields[CASE] = [0.0, NAN, 0.0]
    fields[CASE + 1] = [1e308, 0.0, 0.0]
    raws = [mount] + [bytes(r) for r in conv.encode_magnetic_field_rows(
        np.array([stamp(k) for k in range(N)]), 'imu_link', fields)]
    names = ['tf_static'] + ['magnetic_field'] * N
    single, batched = AttitudeEngine(settings), AttitudeEngine(settings)
    for name, raw in zip(names, raws):
        try:
            single.feed(name, raw, lambda: stamp(0))
        except Rejected as exc:
            assert exc.reason == 'not_used'
    with np.errstate(over='raise', invalid='raise', divide='raise'):
        feed_many(batched, names, raws, [stamp(0)] * (N + 1))
    assert single.stats == batched.stats
    assert single.stats['magnetic_field'].ignored == N
