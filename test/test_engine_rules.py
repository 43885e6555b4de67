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
