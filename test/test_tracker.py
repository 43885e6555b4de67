"""AttitudeTracker: the stateful stream the node and the offline tools both use."""

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from quat_tools import core
from quat_tools.core._kernels import hamilton
from scipy.spatial.transform import Rotation


def test_body_and_base_increments_follow_the_rule():
    rng = np.random.default_rng(30)
    inc = core.from_axis_angle(rng.normal(size=(200, 3)), rng.uniform(0, 6, 200))
    start = core.from_axis_angle([1.0, 1.0, 0.0], 0.4)
    for frame in ('body', 'base'):
        t = core.AttitudeTracker(increment_frame=frame, initial=start)
        out = np.array([t.apply_increment(d) for d in inc])
        np.testing.assert_allclose(out, core.compose(inc, start=start, frame=frame),
                                   atol=1e-13)
        assert t.increment_frame == frame


def test_through_180_degrees_the_stream_stays_continuous():
    t = core.AttitudeTracker()
    step = core.from_axis_angle([0.0, 0.0, 1.0], 0.05)
    out = np.array([t.apply_increment(step) for _ in range(400)])     # 20 rad, > 3 turns
    dots = np.einsum('ij,ij->i', out[1:], out[:-1])
    assert np.all(dots > 0.99)
    assert out[:, 0].min() < -0.99          # w went negative: not forced to w >= 0
    assert t.rpy[2] == pytest.approx(20.0, abs=1e-9)


def test_absolute_measurements_of_random_sign_are_made_continuous():
    rng = np.random.default_rng(31)
    angles = np.linspace(0, 10, 500)
    truth = core.from_axis_angle([0.2, -1.0, 0.3], angles)
    t = core.AttitudeTracker()
    out = []
    for i, q in enumerate(truth):
        sign = rng.choice([-1.0, 1.0])
        if i % 3 == 0:
            out.append(t.set_matrix(core.to_matrix(q)))
        else:
            out.append(t.set_attitude(sign * q))
    out = np.array(out)
    np.testing.assert_allclose(out, truth * np.sign(out[:, :1] * truth[:, :1] + 1e-300),
                               atol=1e-14)
    assert np.all(np.einsum('ij,ij->i', out[1:], out[:-1]) > 0)


def test_rpy_counts_every_output_whether_read_or_not():
    step = core.from_axis_angle([0.0, 1.0, 0.0], 0.01)
    read_always = core.AttitudeTracker()
    read_once = core.AttitudeTracker()
    for _ in range(10000):                 # 100 rad of pitch, crosses the flush size
        read_always.apply_increment(step)
        read_always.rpy
        read_once.apply_increment(step)
    np.testing.assert_allclose(read_once.rpy, [0.0, 100.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(read_always.rpy, read_once.rpy, atol=1e-9)


def test_gyro_integration_is_exact_for_constant_rate():
    t = core.AttitudeTracker()
    omega = np.array([0.3, -0.2, 1.1])
    dt = 0.001
    for _ in range(5000):
        t.integrate_angular_velocity(omega, dt)
    expected = core.from_axis_angle(omega, np.linalg.norm(omega) * 5.0)
    np.testing.assert_allclose(t.attitude, expected, atol=1e-12)
    before = t.attitude
    np.testing.assert_array_equal(t.integrate_angular_velocity([0, 0, 0], 0.1), before)


def test_gyro_in_base_frame_against_scipy():
    start = core.from_axis_angle([1.0, 0.0, 0.0], 1.0)
    t = core.AttitudeTracker('base', initial=start)
    t.integrate_angular_velocity([0.0, 0.0, 2.0], 0.5)
    ref = Rotation.from_rotvec([0, 0, 1.0]) * Rotation.from_rotvec([1.0, 0, 0])
    np.testing.assert_allclose(core.to_matrix(t.attitude), ref.as_matrix(), atol=1e-15)


def test_rotate_uses_the_current_attitude():
    t = core.AttitudeTracker(initial=core.from_axis_angle([0, 0, 1], np.pi / 2))
    np.testing.assert_allclose(t.rotate([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(t.rotate(np.array([0.0, 0.0, 2.0])), [0.0, 0.0, 2.0],
                               atol=1e-15)


def test_reset_returns_to_initial_and_clears_continuity():
    start = core.from_axis_angle([0, 0, 1], 0.3)
    t = core.AttitudeTracker(initial=start)
    for _ in range(700):
        t.integrate_angular_velocity([0, 0, 1.0], 0.01)
    assert t.rpy[2] == pytest.approx(7.3, abs=1e-9)
    np.testing.assert_allclose(t.reset(), start, atol=1e-16)
    np.testing.assert_allclose(t.rpy, [0.0, 0.0, 0.3], atol=1e-15)
    t.reset([0.0, 0.0, 0.0, 2.0])
    np.testing.assert_allclose(t.attitude, [0, 0, 0, 1.0])


@pytest.mark.parametrize('call, args, error, match', [
    ('set_attitude', ([0, 0, 0, 0],), core.InvalidQuaternionError, 'zero quaternion'),
    ('set_attitude', ([np.nan, 0, 0, 1],), core.InvalidQuaternionError, 'non-finite'),
    ('set_attitude', ([np.inf, 0, 0, 1],), core.InvalidQuaternionError, 'non-finite'),
    ('set_attitude', ([1, 0, 0],), core.InvalidQuaternionError, r'expected shape \(4,\)'),
    ('set_attitude', (np.ones((2, 4)),), core.InvalidQuaternionError, 'expected shape'),
    ('set_attitude', (['a', 0, 0, 1],), core.InvalidQuaternionError, 'not numeric'),
    ('apply_increment', ([0, 0, 0, 0],), core.InvalidQuaternionError, 'zero quaternion'),
    ('set_matrix', (np.diag([1, 1, -1.0]),), core.InvalidRotationError, 'det R'),
    ('set_matrix', (np.ones((3, 3)),), core.InvalidRotationError, 'not orthonormal'),
    ('set_matrix', (np.full((3, 3), np.nan),), core.InvalidRotationError, 'non-finite'),
    ('integrate_angular_velocity', ([0, np.nan, 0], 0.1), ValueError, 'finite'),
    ('integrate_angular_velocity', ([0, 1e308, 1e308], 1e10), ValueError, 'finite'),
    ('integrate_angular_velocity', ([0, 1, 0], 0.0), ValueError, 'dt must be'),
    ('integrate_angular_velocity', ([0, 1, 0], -0.1), ValueError, 'dt must be'),
    ('integrate_angular_velocity', ([0, 1, 0], np.nan), ValueError, 'dt must be'),
    ('integrate_angular_velocity', ([0, 1, 0], np.inf), ValueError, 'dt must be'),
    ('rotate', ([np.nan, 0, 0],), ValueError, 'non-finite'),
])
def test_bad_input_raises_and_leaves_the_state_untouched(call, args, error, match):
    t = core.AttitudeTracker(initial=core.from_axis_angle([1, 2, 3], 1.0))
    t.apply_increment(core.from_axis_angle([0, 1, 0], 0.2))
    before, rpy_before = t.attitude, t.rpy
    with pytest.raises(error, match=match):
        getattr(t, call)(*args)
    np.testing.assert_array_equal(t.attitude, before)
    np.testing.assert_array_equal(t.rpy, rpy_before)


def test_norm_tolerance():
    t = core.AttitudeTracker(norm_tolerance=0.01)
    t.set_attitude([1.005, 0, 0, 0])
    np.testing.assert_array_equal(t.attitude, [1.0, 0, 0, 0])
    with pytest.raises(core.InvalidQuaternionError, match=r'norm 1\.02, off unit by more'):
        t.set_attitude([0, 1.02, 0, 0])
    loose = core.AttitudeTracker()
    np.testing.assert_array_equal(loose.set_attitude([0, 0, 7.0, 0]), [0, 0, 1.0, 0])


def test_constructor_rejections():
    with pytest.raises(ValueError, match="'body' or 'base'"):
        core.AttitudeTracker('world')
    with pytest.raises(core.InvalidQuaternionError, match='initial'):
        core.AttitudeTracker(initial=[0, 0, 0, 0])
    with pytest.raises(ValueError, match='norm_tolerance'):
        core.AttitudeTracker(norm_tolerance=-1.0)


def test_returned_arrays_are_copies():
    t = core.AttitudeTracker()
    q = t.attitude
    q[0] = 5.0
    np.testing.assert_array_equal(t.attitude, [1.0, 0, 0, 0])


def test_matrix_and_matrix_entries_are_r_of_the_attitude():
    rng = np.random.default_rng(33)
    t = core.AttitudeTracker()
    for q in core.normalize(rng.normal(size=(20, 4))):
        t.set_attitude(q)
        np.testing.assert_allclose(t.matrix, Rotation.from_quat(q[[1, 2, 3, 0]]).as_matrix(),
                                   atol=1e-15)
        assert t.matrix_entries == tuple(t.matrix.ravel())
        assert all(type(v) is float for v in t.matrix_entries)


def test_huge_vectors_rotate_without_spurious_overflow():
    q = core.from_axis_angle([1.0, 1.0, 1.0], 2.0)
    v = np.array([1.0e308, -0.8e308, 0.3e308])            # |v| = 1.3e308 < max float64
    expected = core.rotate(q, v / 1e300) * 1e300
    assert np.all(np.isfinite(expected))
    t = core.AttitudeTracker(initial=q)
    np.testing.assert_allclose(t.rotate(v), expected, rtol=1e-14)
    np.testing.assert_allclose(core.rotate(q, v), expected, rtol=1e-14)
    w = np.array([1.7e308, 1.7e308, 1.7e308])     # |w| itself is not a float64
    with pytest.raises(core.InvalidInputError, match='overflows'):
        core.AttitudeTracker(initial=core.from_axis_angle([0, 0, 1], 0.7)).rotate(w)
    with pytest.raises(core.InvalidInputError, match='overflows'):
        core.rotate(core.from_axis_angle([0, 0, 1], 0.7), w)


# -- the one-sample path: tuples of floats in and out, arrays where the caller gives them --

@pytest.mark.parametrize('frame', ['body', 'base'])
def test_tuples_give_tuples_of_floats_and_other_inputs_arrays_of_the_same_values(frame):
    rng = np.random.default_rng(3)
    floats, arrays = core.AttitudeTracker(frame), core.AttitudeTracker(frame)
    for k in range(5000):                          # past one vectorized RPY flush
        kind = k % 5
        if kind == 0:
            x = rng.normal(size=4)
            got, want = floats.set_attitude(tuple(x.tolist())), arrays.set_attitude(x)
        elif kind in (1, 2):
            x = core.from_axis_angle(rng.normal(size=3), 0.3) * 1.001
            got = floats.apply_increment(tuple(x.tolist()))
            want = arrays.apply_increment(list(x))
        elif kind == 3:
            x = rng.normal(size=3)
            got = floats.integrate_angular_velocity(tuple(x.tolist()), 0.01)
            want = arrays.integrate_angular_velocity(x, np.float64(0.01))
        else:
            x = rng.normal(size=3) * 1e3
            got, want = floats.rotate(tuple(x.tolist())), arrays.rotate(x)
        assert type(got) is tuple and all(type(c) is float for c in got)
        assert type(want) is np.ndarray and want.shape == (len(got),)
        assert got == tuple(want.tolist())                      # bit for bit
    assert floats.rpy.tolist() == arrays.rpy.tolist()
    assert floats.attitude.tolist() == arrays.attitude.tolist()
    for read in (floats.rpy_tuple, floats.attitude_tuple):
        assert type(read) is tuple and all(type(c) is float for c in read)
    assert floats.rpy_tuple == tuple(arrays.rpy.tolist())
    assert floats.attitude_tuple == tuple(arrays.attitude.tolist())


def test_an_integer_dt_is_the_float_dt():
    a, b = core.AttitudeTracker(), core.AttitudeTracker()
    for _ in range(3):
        assert a.integrate_angular_velocity((0.3, -1.1, 0.7), 2) == \
            b.integrate_angular_velocity((0.3, -1.1, 0.7), 2.0)


BAD_TUPLES = [
    ('set_attitude', ('1.0', 0.0, 0.0, 1.0), 'not_numeric'),
    ('set_attitude', (1j, 0.0, 0.0, 1.0), 'not_numeric'),
    ('set_attitude', (None, 0.0, 0.0, 1.0), 'not_numeric'),
    ('set_attitude', (math.nan, 0.0, 0.0, 1.0), 'non_finite'),
    ('set_attitude', (0.0, 0.0, 0.0, 0.0), 'zero_norm'),
    ('apply_increment', (b'x', 0.0, 0.0, 1.0), 'not_numeric'),
    ('apply_increment', (1.0, 0.0, 0.0, math.inf), 'non_finite'),
    ('apply_increment', (1.0, 0.0), 'wrong_shape'),
    ('integrate_angular_velocity', ('a', 0.0, 0.0), 'not_numeric'),
    ('integrate_angular_velocity', (0.0, 1j, 0.0), 'not_numeric'),
    ('integrate_angular_velocity', (0.0, math.nan, 0.0), 'non_finite'),
    ('rotate', (1.0, '2', 3.0), 'not_numeric'),
    ('rotate', (1.0, math.inf, 3.0), 'non_finite'),
    ('rotate', (1.0, 2.0), 'wrong_shape'),
]


@pytest.mark.parametrize('method, value, reason', BAD_TUPLES)
def test_bad_tuples_raise_the_typed_error_and_change_nothing(method, value, reason):
    t = core.AttitudeTracker(initial=core.from_axis_angle([0, 1, 0], 0.4))
    before = t.attitude.tolist()
    args = (value, 0.01) if method == 'integrate_angular_velocity' else (value,)
    with pytest.raises(core.QuatToolsError) as info:
        getattr(t, method)(*args)
    assert info.value.reason == reason
    assert t.attitude.tolist() == before


@pytest.mark.parametrize('dt', [0.0, -1.0, math.inf, math.nan, 1e308, '0.1', None, 1j])
def test_bad_dts_raise_with_a_tuple_rate_too(dt):
    t = core.AttitudeTracker()
    with pytest.raises(core.QuatToolsError) as info:
        t.integrate_angular_velocity((0.0, 0.0, 2.0), dt)
    assert info.value.reason in ('bad_dt', 'non_finite')
    assert t.attitude.tolist() == [1.0, 0.0, 0.0, 0.0]


# -- one increment: the kernel's product, normalized, continued (the tracker writes the
# product out on its one-sample path; this holds it to _kernels.hamilton bit for bit, and
# its sign rule to the dot with the previous output, including increments whose w is 0)

parts = st.floats(-2.0, 2.0, allow_subnormal=False)
scalars = st.one_of(parts, st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 1e-13, -1e-13,
                                            1e-12, -1e-12, 2e-12, -2e-12]))


@settings(max_examples=400, deadline=None)
@given(st.tuples(parts, parts, parts, parts), st.tuples(scalars, parts, parts, parts),
       st.sampled_from(['body', 'base']))
def test_one_increment_is_the_kernel_product_normalized_and_continued(start, dq, frame):
    if math.fsum(c * c for c in start) < 1e-6 or math.fsum(c * c for c in dq) < 1e-6:
        return
    t = core.AttitudeTracker(frame, initial=start)
    p = t.attitude_tuple
    w, x, y, z = hamilton(p, dq) if frame == 'body' else hamilton(dq, p)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    out = (w / n, x / n, y / n, z / n)
    if out[0] * p[0] + out[1] * p[1] + out[2] * p[2] + out[3] * p[3] < -1e-12:
        out = tuple(-c for c in out)
    assert t.apply_increment(dq) == out
    for given_as in (list(dq), np.array(dq)):
        other = core.AttitudeTracker(frame, initial=start)
        assert tuple(other.apply_increment(given_as).tolist()) == out
    trusted = core.AttitudeTracker(frame, initial=start, norm_tolerance=0.0)
    assert trusted.apply_increment(dq, assume_unit=True) == out
