"""
The core at the floating-point extremes.

Right answers at any magnitude float64 holds, typed errors (with a reason) for
everything else, never inf or NaN out of valid input.
"""

from decimal import Decimal
from fractions import Fraction
import math
import warnings

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from quat_tools import core
from scipy.spatial.transform import Rotation

SUBNORMAL = 5e-324
MAGNITUDES = [SUBNORMAL, 1e-320, 1e-310, 1e-300, 1e-200, 1e-160, 1e-154, 1e-100, 1.0, 1e100,
              1e154, 1e160, 1e200, 1e300, 1e307, 1.7e308]


@pytest.fixture(autouse=True)
def no_runtime_warnings():
    """Every test here runs with numpy's RuntimeWarnings as errors: no silent inf or NaN."""
    with warnings.catch_warnings():
        warnings.simplefilter('error', RuntimeWarning)
        with np.errstate(over='raise', invalid='raise', divide='raise', under='ignore'):
            yield


def unit_error(q):
    return abs(float(np.linalg.norm(q)) - 1.0)


# 1. axes and angles of any magnitude

@pytest.mark.parametrize('scale', MAGNITUDES)
def test_from_axis_angle_takes_an_axis_of_any_finite_nonzero_norm(scale):
    axis = np.array([0.6, 0.0, 0.8])
    expected = core.from_axis_angle(axis, 1.3)
    got = core.from_axis_angle(axis * scale if scale > 1e-300 else [0.0, 0.0, scale], 1.3)
    if scale <= 1e-300:
        expected = core.from_axis_angle([0.0, 0.0, 1.0], 1.3)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-15)


@pytest.mark.parametrize('angle', [1e-300, 1e-200, 1e-160, 1e-155, 1e-100, 1e-20])
def test_to_axis_angle_of_tiny_rotations(angle):
    q = core.from_axis_angle([0.0, 0.6, 0.8], angle)
    axis, back = core.to_axis_angle(q)
    assert back == pytest.approx(angle, rel=1e-15)
    np.testing.assert_allclose(axis, [0.0, 0.6, 0.8], atol=1e-15)


# 2 and 3. quaternions of any magnitude, subnormal to near the maximum

@pytest.mark.parametrize('scale', MAGNITUDES)
def test_normalize_and_everything_built_on_it_at_any_magnitude(scale):
    u = np.array([0.5, -0.5, 0.5, 0.5])
    q = u * scale if scale >= 1e-300 else np.array([scale, -scale, scale, scale])
    np.testing.assert_allclose(core.normalize(q), u, rtol=0, atol=1e-15)
    np.testing.assert_allclose(core.to_matrix(q), core.to_matrix(u), rtol=0, atol=1e-15)
    np.testing.assert_allclose(core.to_rpy(q), core.to_rpy(u), rtol=0, atol=1e-14)
    np.testing.assert_allclose(core.rotate(q, [1.0, 2.0, 3.0]), core.rotate(u, [1, 2, 3]),
                               rtol=0, atol=1e-14)
    axis, angle = core.to_axis_angle(q)
    np.testing.assert_allclose(core.from_axis_angle(axis, angle), u, atol=1e-15)
    tracker = core.AttitudeTracker()
    np.testing.assert_allclose(tracker.set_attitude(q), u, rtol=0, atol=1e-15)
    np.testing.assert_allclose(tracker.set_attitudes([q, -q])[0], [u, u], rtol=0, atol=1e-15)
    np.testing.assert_allclose(core.AttitudeTracker().apply_increment(q), u, atol=1e-15)


@pytest.mark.parametrize('frame', ['body', 'base'])
@pytest.mark.parametrize('scale', MAGNITUDES + [1e-140, 1e-139, 1e139, 1e140])
def test_an_increment_of_any_magnitude_one_by_one(scale, frame):
    # 1e-140 and 1e140: squares summing to the ends of the range a product is normalized
    # in as it is (1e-280, 1e280); beyond it the increment is scaled first
    u = np.array([0.5, -0.5, 0.5, 0.5])
    q = u * scale if scale >= 1e-300 else np.array([scale, -scale, scale, scale])
    start = core.from_axis_angle([0.3, -1.0, 0.2], 0.8)
    expected = core.multiply(start, u) if frame == 'body' else core.multiply(u, start)
    for given_as in (tuple(q.tolist()), q.tolist(), q):
        t = core.AttitudeTracker(frame, initial=start)
        np.testing.assert_allclose(t.apply_increment(given_as), expected, rtol=0, atol=5e-16)
        assert abs(math.fsum(c * c for c in t.attitude_tuple) - 1.0) < 5e-16


@pytest.mark.parametrize('scale', [1e-300, 1e-100, 1e100, 1e300])
def test_inverse_at_any_magnitude_whose_inverse_is_a_float(scale):
    q = np.array([0.5, -0.5, 0.5, 0.5]) * scale
    inv = core.inverse(q)
    np.testing.assert_allclose(inv * scale, core.conjugate([0.5, -0.5, 0.5, 0.5]), rtol=1e-15)


def test_the_two_reported_cases():
    np.testing.assert_allclose(core.normalize([1e308] * 4), [0.5] * 4, rtol=0, atol=1e-16)
    got = core.normalize([SUBNORMAL, SUBNORMAL, 0.0, 0.0])
    np.testing.assert_allclose(got, [math.sqrt(0.5), math.sqrt(0.5), 0, 0], atol=1e-16)
    m = core.to_matrix([SUBNORMAL, SUBNORMAL, 0.0, 0.0])
    np.testing.assert_allclose(m.T @ m, np.eye(3), atol=1e-15)


def test_the_batch_tracker_normalizes_odd_rows_bit_for_bit_as_the_per_sample_one():
    rows = np.array([[1e308] * 4, [SUBNORMAL, SUBNORMAL, 0, 0], [1e-250, 3e-250, 0, 0],
                     [0.5, 0.5, 0.5, 0.5], [1e250, 0, -1e250, 0]])
    t = core.AttitudeTracker()
    one = np.array([t.set_attitude(r) for r in rows])
    batch, _ = core.AttitudeTracker().set_attitudes(rows)
    np.testing.assert_array_equal(batch, one)
    assert core.AttitudeTracker().accepts(rows).all()
    # held to a tolerance, a norm that is not a float64 is out of it, not "non-finite"
    with pytest.raises(core.InvalidQuaternionError) as err:
        core.AttitudeTracker(norm_tolerance=0.01).set_attitude([1e308] * 4)
    assert err.value.reason == 'norm_out_of_tolerance'
    assert not core.AttitudeTracker(norm_tolerance=0.01).accepts(rows[:2]).any()


# runs of rows of any norm: what a row function does with each row's direction, it does
# with the rows whatever their norms (one row at a time, the fuzz below, could not show
# what a run of them does: compose's running product, make_continuous's dots)

def _unit_run(n=120):
    rng = np.random.default_rng(31)
    steps = core.from_axis_angle(rng.normal(size=(n, 3)), rng.uniform(0.0, 0.3, n))
    return core.compose(steps, start=core.from_axis_angle([0.3, 0.1, -0.9], 2.0))


STAMPS = np.arange(120) * 0.01
ROW_FUNCTIONS = {
    'normalize': core.normalize, 'to_matrix': core.to_matrix, 'to_rpy': core.to_rpy,
    'to_axis_angle': lambda q: np.hstack([x.reshape(len(q), -1)
                                          for x in core.to_axis_angle(q)]),
    'rotate': lambda q: core.rotate(q, [0.3, -1.2, 2.0]),
    'compose': core.compose, 'compose base': lambda q: core.compose(q, frame='base'),
    'compose start': lambda q: core.compose(q[1:], start=q[0]),
    'make_continuous signs': lambda q: np.sign(core.make_continuous(q * (-1.0) ** np.arange(
        len(q))[:, None])) * np.sign(q * (-1.0) ** np.arange(len(q))[:, None]),
    'make_continuous previous': lambda q: np.sign(core.make_continuous(q[1:], previous=-q[0]))
    * np.sign(q[1:]),
    'slerp': lambda q: core.slerp(q[:-1], q[1:], 0.3),
    'interpolate': lambda q: core.interpolate(STAMPS, q, STAMPS[:-1] + 0.004),
    'angular_velocity': lambda q: core.angular_velocity(STAMPS, q),
    'angular_velocity base': lambda q: core.angular_velocity(STAMPS, q, 'base'),
    'set_attitudes': lambda q: core.AttitudeTracker().set_attitudes(q)[0],
    'apply_increments': lambda q: core.AttitudeTracker().apply_increments(q)[0],
    'extend': lambda q: core.AttitudeTracker().extend(q, np.arange(len(q)) % 3 == 0)[0],
    'rpy of a run': lambda q: core.AttitudeTracker().apply_increments(q)[1],
    'history': lambda q: np.array([_history(q).at(int(s * 1e9) + 4_000_000)
                                   for s in STAMPS[:-1]]),
}


def _history(q):
    h = core.AttitudeHistory(10.0)
    h.extend((STAMPS * 1e9).astype(np.int64), q)
    return h


@pytest.mark.parametrize('name', list(ROW_FUNCTIONS))
@pytest.mark.parametrize('norms', ['1e-300', '1e-160', '1e-3', '1.5', '1e3', '1e160', '1e300',
                                   'mixed'])
def test_a_run_of_rows_of_any_norm_gives_the_unit_rows_answer(name, norms):
    unit = _unit_run()
    scale = (10.0 ** np.random.default_rng(32).uniform(-300, 300, len(unit))
             if norms == 'mixed' else np.full(len(unit), float(norms)))
    with np.errstate(under='ignore'):
        rows = unit * scale[:, None]
    want = ROW_FUNCTIONS[name](unit)
    got = ROW_FUNCTIONS[name](rows)
    np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-11)


# 4. complex input is refused everywhere, never truncated

COMPLEX_CALLS = {
    'normalize': lambda: core.normalize([1 + 1j, 0, 0, 0]),
    'to_matrix': lambda: core.to_matrix([1 + 1j, 0, 0, 0]),
    'to_rpy': lambda: core.to_rpy([1 + 1j, 0, 0, 0]),
    'to_axis_angle': lambda: core.to_axis_angle([1 + 1j, 0, 0, 0]),
    'conjugate': lambda: core.conjugate([1 + 1j, 0, 0, 0]),
    'inverse': lambda: core.inverse([1 + 1j, 0, 0, 0]),
    'multiply': lambda: core.multiply([1, 0, 0, 0], [1j, 0, 0, 0]),
    'canonical': lambda: core.canonical([1j, 0, 0, 0]),
    'from_matrix': lambda: core.from_matrix(np.eye(3) + 0j),
    'is_rotation': lambda: core.is_rotation(np.eye(3) * (1 + 0j)),
    'rotate q': lambda: core.rotate([1 + 0j, 0, 0, 0], [1, 0, 0]),
    'rotate v': lambda: core.rotate([1, 0, 0, 0], [1j, 0, 0]),
    'from_axis_angle axis': lambda: core.from_axis_angle([1j, 0, 0], 1.0),
    'from_axis_angle angle': lambda: core.from_axis_angle([1, 0, 0], 1j),
    'from_rpy': lambda: core.from_rpy([1j, 0, 0]),
    'make_continuous': lambda: core.make_continuous([[1j, 0, 0, 0]]),
    'compose': lambda: core.compose([[1j, 0, 0, 0]]),
    'unwrap': lambda: core.unwrap([1j, 0.0]),
    'continuous_rpy': lambda: core.continuous_rpy([[1j, 0, 0]]),
    'tracker set_attitude': lambda: core.AttitudeTracker().set_attitude([1 + 1j, 0, 0, 0]),
    'tracker set_attitude array': lambda: core.AttitudeTracker().set_attitude(
        np.array([1 + 1j, 0, 0, 0])),
    'tracker apply_increment': lambda: core.AttitudeTracker().apply_increment([1j, 0, 0, 0]),
    'tracker integrate': lambda: core.AttitudeTracker().integrate_angular_velocity(
        [1j, 0, 0], 0.1),
    'tracker rotate': lambda: core.AttitudeTracker().rotate([1j, 0, 0]),
    'tracker set_attitudes': lambda: core.AttitudeTracker().set_attitudes([[1j, 0, 0, 0]]),
    'tracker rates': lambda: core.AttitudeTracker.rate_increments([[1j, 0, 0]], [0.1]),
}


@pytest.mark.parametrize('name', list(COMPLEX_CALLS))
def test_complex_input_is_refused(name):
    with pytest.raises(core.QuatToolsError) as err:
        COMPLEX_CALLS[name]()
    assert err.value.reason == 'not_numeric'


@pytest.mark.parametrize('bad', ['1.0', b'1', None, object()])
def test_strings_and_objects_are_refused_with_a_reason(bad):
    for call in (lambda: core.normalize([bad, 0, 0, 1]),
                 lambda: core.AttitudeTracker().set_attitude((bad, 0.0, 0.0, 1.0)),
                 lambda: core.from_axis_angle([1, 0, 0], bad)):
        with pytest.raises(core.QuatToolsError) as err:
            call()
        assert err.value.reason == 'not_numeric'


# a Python integer beyond float64 (10**400) is a number no float64 holds: refused with
# the typed error, never an OverflowError traceback; the state stays as it was

HUGE = 10 ** 400
TRACKER_CALLS = {
    'set_attitude tuple': ('set_attitude', ((HUGE, 0, 0, 0),)),
    'set_attitude list': ('set_attitude', ([HUGE, 0, 0, 0],)),
    'apply_increment tuple': ('apply_increment', ((1.0, 0.0, 0.0, HUGE),)),
    'apply_increment list': ('apply_increment', ([1.0, 0.0, HUGE, 0.0],)),
    'integrate omega': ('integrate_angular_velocity', ((0.0, HUGE, 0.0), 0.1)),
    'integrate dt': ('integrate_angular_velocity', ((0.0, 1.0, 0.0), HUGE)),
    'rotate': ('rotate', ((HUGE, 0.0, 0.0),)),
    'set_attitudes': ('set_attitudes', ([[1.0, 0.0, 0.0, 0.0], [HUGE, 0, 0, 0]],)),
    'unit_quaternion': ('unit_quaternion', ((HUGE, 0, 0, 0),)),
}
HUGE_CALLS = {
    'normalize': lambda: core.normalize([HUGE, 0, 0, 0]),
    'to_matrix': lambda: core.to_matrix([0, HUGE, 0, 0]),
    'rotate q': lambda: core.rotate([HUGE, 0, 0, 0], [1, 0, 0]),
    'rotate v': lambda: core.rotate([1, 0, 0, 0], [HUGE, 0, 0]),
    'from_axis_angle axis': lambda: core.from_axis_angle([HUGE, 0, 0], 1.0),
    'from_axis_angle angle': lambda: core.from_axis_angle([1, 0, 0], HUGE),
    'from_matrix': lambda: core.from_matrix([[HUGE, 0, 0], [0, 1, 0], [0, 0, 1]]),
    'make_continuous': lambda: core.make_continuous([[1, 0, 0, 0], [HUGE, 0, 0, 0]]),
    'unwrap': lambda: core.unwrap([0.0, HUGE]),
}


@pytest.mark.parametrize('name', list(HUGE_CALLS))
def test_an_integer_beyond_float64_is_refused(name):
    with pytest.raises(core.QuatToolsError) as err:
        HUGE_CALLS[name]()
    assert err.value.reason == 'overflow'
    assert 'float64' in str(err.value)


@pytest.mark.parametrize('name', list(TRACKER_CALLS))
def test_an_integer_beyond_float64_is_refused_by_the_tracker(name):
    method, args = TRACKER_CALLS[name]
    t = core.AttitudeTracker(initial=core.from_axis_angle([0, 1, 0], 0.4))
    before = t.attitude_tuple
    with pytest.raises(core.QuatToolsError) as err:
        getattr(t, method)(*args)
    assert err.value.reason == 'overflow'
    assert t.attitude_tuple == before


# 5. streams: a NaN or zero row refuses the whole call, with its index

@pytest.mark.parametrize('call, row', [
    (lambda: core.make_continuous([[1, 0, 0, 0], [np.nan, 0, 0, 0], [-1, 0, 0, 0]]), 1),
    (lambda: core.make_continuous([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0]]), 2),
    (lambda: core.unwrap([0.0, np.nan, 7.0]), 1),
    (lambda: core.unwrap([[0.0, 1.0], [2.0, np.inf]]), 1),
    (lambda: core.continuous_rpy([[0, 0, 0], [0, 0, 0], [np.nan, 0, 0]]), 2),
    (lambda: core.compose([[1, 0, 0, 0], [0, 0, 0, 0]]), 1),
])
def test_a_bad_row_refuses_the_whole_stream_with_its_index(call, row):
    with pytest.raises(core.QuatToolsError, match=f'row {row}|index \\({row},\\)'):
        call()


def test_a_bad_previous_is_refused_too():
    with pytest.raises(core.QuatToolsError, match='previous'):
        core.make_continuous([[1, 0, 0, 0]], previous=[0, 0, 0, 0])
    with pytest.raises(core.QuatToolsError, match='previous'):
        core.unwrap([0.0, 1.0], previous=np.nan)


# 6. overflow is an error, not an inf with a warning

def test_inverse_and_multiply_overflow_raise():
    with pytest.raises(core.InvalidQuaternionError) as err:
        core.inverse([SUBNORMAL, 0.0, 0.0, 0.0])
    assert err.value.reason == 'overflow'
    with pytest.raises(core.InvalidQuaternionError) as err:
        core.multiply([1e300, 0, 0, 0], [1e300, 0, 0, 0])
    assert err.value.reason == 'overflow'
    with pytest.raises(core.InvalidQuaternionError) as err:
        core.multiply([np.nan, 0, 0, 0], [1, 0, 0, 0])
    assert err.value.reason == 'non_finite'
    np.testing.assert_array_equal(core.multiply([1e154, 0, 0, 0], [1e154, 0, 0, 0]),
                                  [1e308, 0, 0, 0])
    with pytest.raises(core.InvalidQuaternionError) as err:
        core.norm([[1.0, 0, 0, 0], [1e308, 1e308, 1e308, 1e308]])   # 2e308: no float64
    assert err.value.reason == 'overflow' and 'index (1,)' in str(err.value)
    np.testing.assert_array_equal(core.norm([[1e308, 0, 0, 0], [SUBNORMAL, 0, 0, 0]]),
                                  [1e308, SUBNORMAL])


def test_an_angle_beyond_float64_is_named_as_such_one_by_one_and_in_rows():
    # a finite rate times a finite dt that overflows: the message says so in both paths
    # (the rows said "angular velocity must be finite" of a finite one)
    tracker = core.AttitudeTracker()
    for call in (lambda: tracker.integrate_angular_velocity((1e200, 0.0, 0.0), 1e200),
                 lambda: tracker.integrate_angular_velocities([[0, 0, 1], [1e200, 0, 0]],
                                                              [0.1, 1e200])):
        with pytest.raises(core.InvalidInputError, match='angular velocity times dt') as err:
            call()
        assert err.value.reason == 'non_finite'
    with pytest.raises(core.InvalidInputError, match='angular velocity of row 1 must be '
                                                     'finite') as err:
        tracker.integrate_angular_velocities([[0, 0, 1], [np.inf, 0, 0]], [0.1, 0.1])
    assert err.value.reason == 'non_finite'
    np.testing.assert_array_equal(tracker.attitude, [1.0, 0.0, 0.0, 0.0])   # nothing changed


# 7. from_axis_angle: every bad input a typed error with its reason

@pytest.mark.parametrize('axis, angle, reason', [
    ([1, 0, 0], 1j, 'not_numeric'), ([1, 0, 0], 'half', 'not_numeric'),
    ([[1, 0, 0], [0, 1, 0]], [1.0, 2.0, 3.0], 'wrong_shape'), ([0, 0, 0], 1.0, 'bad_axis'),
    ([np.inf, 0, 0], 1.0, 'bad_axis'), ([1, 0, 0], np.nan, 'non_finite'),
    ([1, 0], 1.0, 'wrong_shape')])
def test_from_axis_angle_errors(axis, angle, reason):
    with pytest.raises(core.QuatToolsError) as err:
        core.from_axis_angle(axis, angle)
    assert err.value.reason == reason


# 8. from_matrix: the nearest rotation for a matrix within atol

@pytest.mark.parametrize('err', [1e-13, 1e-10, 1e-8, 1e-6, 1.4e-6, 1.6e-6, 9.9e-6, 9e-5,
                                 3e-4, 9e-4])
def test_from_matrix_gives_the_nearest_rotation(err):
    rng = np.random.default_rng(14)
    r = Rotation.random(500, random_state=14).as_matrix()
    e = rng.normal(size=r.shape)
    first = np.abs(np.einsum('nji,njk->nik', r + 1e-9 * e, r + 1e-9 * e) - np.eye(3))
    m = r + (err / first.max(axis=(1, 2)) * 1e-9)[:, None, None] * e   # off by about err
    assert core.is_rotation(m, atol=2e-3).all()
    q = core.from_matrix(m, atol=2e-3)
    u, _, vt = np.linalg.svd(m)                      # orthogonal Procrustes: U V^T
    nearest = core.from_matrix(u @ vt)
    angle = 2.0 * np.arcsin(np.minimum(1.0, np.linalg.norm(
        core.multiply(core.conjugate(nearest), q)[:, 1:], axis=1)))
    assert angle.max() < 1e-12
    np.testing.assert_array_equal(q, core.canonical(q))


def test_a_matrix_gives_the_same_bits_alone_and_in_any_batch():
    # how far a matrix is refined depends on its own error only, never on the others of
    # its batch: the node (one matrix a message) and the bag tool (blocks) agree
    rng = np.random.default_rng(15)
    r = Rotation.random(600, random_state=15).as_matrix()
    off = rng.choice([0.0, 1e-13, 1e-8, 1e-7, 5e-7, 3e-6, 3e-5, 2e-4], size=(600, 1, 1))
    m = r + off * rng.normal(size=r.shape)
    batch = core.from_matrix(m, atol=1e-3)
    alone = np.array([core.from_matrix(x, atol=1e-3) for x in m])
    assert batch.tolist() == alone.tolist()
    order = rng.permutation(600)
    assert core.from_matrix(m[order], atol=1e-3).tolist() == batch[order].tolist()


# hypothesis: magnitudes over the whole float64 range

magnitudes = st.one_of(st.floats(1e-300, 1e300), st.sampled_from(MAGNITUDES))
units = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
    lambda c: 0.1 < math.sqrt(sum(x * x for x in c)))


@settings(max_examples=300, deadline=None)
@given(units, magnitudes)
def test_any_magnitude_gives_the_unit_answer(c, scale):
    u = np.array(c) / np.linalg.norm(c)
    with np.errstate(under='ignore'):
        q = u * scale
    if not np.all((q != 0.0) | (u == 0.0)):
        return                                  # a component underflowed: another q
    # the direction q really has (its entries rounded at that magnitude): q scaled by a
    # power of two, which is exact, into the plain range
    ref = core.normalize(np.ldexp(q, -math.frexp(float(np.abs(q).max()))[1]))
    assert unit_error(core.normalize(q)) < 4e-16
    np.testing.assert_allclose(core.normalize(q), ref, rtol=0, atol=1e-13)
    np.testing.assert_allclose(core.to_matrix(q), core.to_matrix(ref), rtol=0, atol=1e-13)
    np.testing.assert_allclose(core.rotate(q, [1.0, -2.0, 0.5]),
                               core.rotate(ref, [1.0, -2.0, 0.5]), rtol=0, atol=1e-12)
    # the tracker's output continues the identity: flipped below the tie
    continued = -ref if ref[0] < -1e-12 else ref
    np.testing.assert_allclose(core.AttitudeTracker().set_attitude(q), continued, rtol=0,
                               atol=1e-13)
    axis = u[1:] if np.linalg.norm(u[1:]) > 0.05 else np.array([1.0, 0.0, 0.0])
    with np.errstate(under='ignore'):
        scaled_axis = axis * scale
    if np.all((scaled_axis != 0.0) | (axis == 0.0)):
        exact = np.ldexp(scaled_axis, -math.frexp(float(np.abs(scaled_axis).max()))[1])
        np.testing.assert_allclose(core.from_axis_angle(scaled_axis, 0.7),
                                   core.from_axis_angle(exact, 0.7), rtol=0, atol=1e-13)


# every entry point with odd input: a typed error or a finite answer, never another
# exception (a traceback in a node or a tool) and never inf or NaN

ODD = [None, 'abc', b'x', {}, {1: 2}, set(), [], [[]], [[1, 2], [3]], np.datetime64('2020-01-01'),
       [Decimal('1'), 0, 0, 0], [Fraction(1, 2), 0, 0, 0], np.array([True, False, False, False]),
       np.zeros((0, 4)), np.zeros((0,)), np.array(1.0), [[[[1.0]]]], [object()] * 4,
       [10 ** 400, 0, 0, 0], [1, 0, 0, '0'], np.array(['1', '0', '0', '0']), [np.nan] * 4,
       [np.inf, 0, 0, 0], [1e308] * 4, [SUBNORMAL] * 4, np.ones((2, 3, 4)), np.ones((3, 3)),
       np.ones((2, 3, 3)), np.eye(3), np.eye(3) * 1e308, np.full((3, 3), np.nan), [1j, 0, 0, 0],
       1.0, 0, -1, 10 ** 400, 'generator']
I4 = [1.0, 0.0, 0.0, 0.0]
ENTRY_POINTS = {
    'normalize': core.normalize, 'norm': core.norm, 'conjugate': core.conjugate,
    'inverse': core.inverse, 'multiply': lambda a: core.multiply(a, I4),
    'multiply_right': lambda a: core.multiply(I4, a), 'to_matrix': core.to_matrix,
    'from_matrix': core.from_matrix, 'is_rotation': core.is_rotation, 'to_rpy': core.to_rpy,
    'from_rpy': core.from_rpy, 'to_axis_angle': core.to_axis_angle,
    'from_axis_angle': lambda a: core.from_axis_angle(a, 1.0),
    'from_axis_angle_angle': lambda a: core.from_axis_angle([1, 0, 0], a),
    'rotate': lambda a: core.rotate(a, [1, 0, 0]), 'rotate_vector': lambda a: core.rotate(I4, a),
    'canonical': core.canonical, 'make_continuous': core.make_continuous,
    'make_continuous_previous': lambda a: core.make_continuous([I4], previous=a),
    'compose': core.compose, 'compose_start': lambda a: core.compose([I4], start=a),
    'unwrap': core.unwrap, 'continuous_rpy': core.continuous_rpy,
    'slerp': lambda a: core.slerp(a, I4, 0.5), 'slerp_t': lambda a: core.slerp(I4, I4, a),
    'interpolate_at': lambda a: core.interpolate([0.0, 1.0], [I4, I4], a),
    'interpolate_stamps': lambda a: core.interpolate(a, [I4, I4], 0.5),
    'angular_velocity': lambda a: core.angular_velocity(a, [I4, I4]),
    'tracker.set_attitude': lambda a: core.AttitudeTracker().set_attitude(a),
    'tracker.apply_increment': lambda a: core.AttitudeTracker().apply_increment(a),
    'tracker.integrate': lambda a: core.AttitudeTracker().integrate_angular_velocity(a, 0.1),
    'tracker.integrate_dt': lambda a: core.AttitudeTracker().integrate_angular_velocity(
        (0.0, 0.0, 1.0), a),
    'tracker.rotate': lambda a: core.AttitudeTracker().rotate(a),
    'tracker.set_matrix': lambda a: core.AttitudeTracker().set_matrix(a),
    'tracker.set_attitudes': lambda a: core.AttitudeTracker().set_attitudes(a),
    'tracker.apply_increments': lambda a: core.AttitudeTracker().apply_increments(a),
    'tracker.integrate_many': lambda a: core.AttitudeTracker().integrate_angular_velocities(
        a, [0.1]),
    'tracker.integrate_many_dts': lambda a:
        core.AttitudeTracker().integrate_angular_velocities([[0, 0, 1]], a),
    'tracker.extend': lambda a: core.AttitudeTracker().extend(a, True),
    'tracker.accepts': lambda a: core.AttitudeTracker().accepts(a),
    'tracker.reset': lambda a: core.AttitudeTracker().reset(a),
    'tracker.initial': lambda a: core.AttitudeTracker(initial=a).attitude,
    'tracker.unit_quaternion': lambda a: core.AttitudeTracker().unit_quaternion(a),
    'history.add': lambda a: core.AttitudeHistory(1.0).add(0, a),
    'history.add_stamp': lambda a: core.AttitudeHistory(1.0).add(a, I4),
    'history.extend': lambda a: core.AttitudeHistory(1.0).extend([0], a),
    'history.extend_stamps': lambda a: core.AttitudeHistory(1.0).extend(a, [I4]),
    'history.duration': lambda a: core.AttitudeHistory(a).duration_ns,
    'history.max_samples': lambda a: core.AttitudeHistory(1.0, max_samples=a).max_samples,
    'history.at': lambda a: core.AttitudeHistory(1.0).at(a),
    'history.samples': lambda a: core.AttitudeHistory(1.0).samples(a),
    'left_matrix': core.left_matrix, 'right_matrix': core.right_matrix,
    'mean': core.mean, 'mean_weights': lambda a: core.mean([I4, I4, I4, I4], weights=a),
    # settings: a typed error for anything but what they take
    'tracker.increment_frame': lambda a: core.AttitudeTracker(a).increment_frame,
    'tracker.norm_tolerance': lambda a: core.AttitudeTracker(norm_tolerance=a).attitude,
    'tracker.matrix_atol': lambda a: core.AttitudeTracker(matrix_atol=a).attitude,
    'tracker.rpy_restart_angle': lambda a: core.AttitudeTracker(rpy_restart_angle=a).rpy,
    'compose.frame': lambda a: core.compose([I4], frame=a),
    'angular_velocity.frame': lambda a: core.angular_velocity([0, 1], [I4, I4], frame=a),
    'from_matrix.atol': lambda a: core.from_matrix(np.eye(3), atol=a),
    'is_rotation.atol': lambda a: core.is_rotation(np.eye(3), atol=a),
}


def finite_parts(result):
    """Yield the numeric arrays in a result (arrays, tuples of them, numbers)."""
    if isinstance(result, (tuple, list)):
        for part in result:
            yield from finite_parts(part)
    elif result is not None:
        arr = np.asarray(result)
        if arr.dtype.kind in 'iuf':
            yield arr


def finite_numbers(value):
    """Whether value is numbers, all finite (then so must an answer be)."""
    try:
        return bool(np.isfinite(np.asarray(value, dtype=np.float64)).all())
    except (TypeError, ValueError, OverflowError):
        return False


@pytest.mark.parametrize('name', list(ENTRY_POINTS))
def test_odd_inputs_give_a_typed_error_or_a_finite_answer(name):
    # (elementwise functions such as norm and conjugate pass a NaN on as numpy does;
    # the stream functions refuse it, test_a_bad_row_refuses_the_whole_stream...)
    for odd in ODD:
        value = (x for x in range(4)) if isinstance(odd, str) and odd == 'generator' else odd
        try:
            result = ENTRY_POINTS[name](value)
        except core.QuatToolsError:
            continue
        if finite_numbers(odd):
            for arr in finite_parts(result):
                assert np.isfinite(arr).all(), (name, odd, result)
