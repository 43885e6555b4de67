"""
Blocks of rows and fast paths for common inputs: neither may change a result or an error.

The core's batch loops run in blocks of rows (_algebra._BLOCK) and the tracker takes the
common kinds of per-sample input on fast paths. Each batch function is held bit for bit
to itself computed as one block (the block size patched above the input's length), on
inputs that put ties, sign changes and bad rows at the block boundaries; each kind of
per-sample input to the result of a tuple of floats.
"""

import numpy as np
import pytest
from quat_tools import core
from quat_tools.core import _algebra, _streams
from quat_tools.core._streams import TIE

BLOCK = _algebra._BLOCK


@pytest.fixture
def one_block(monkeypatch):
    """Return a function that calls f with the batch loops in a single block."""
    def call(f, *args, **kwargs):
        with monkeypatch.context() as m:
            m.setattr(_algebra, '_BLOCK', 1 << 40)
            m.setattr(_streams, '_BLOCK', 1 << 40)
            return f(*args, **kwargs)
    return call


def boundary_stream(n=2 * BLOCK + 7):
    """Return a stream with random signs, ties and negations at the block boundaries."""
    rng = np.random.default_rng(8)
    q = core.compose(core.from_axis_angle(rng.normal(size=(n, 3)), 0.3))
    q *= np.where(rng.random(n) < 0.5, -1.0, 1.0)[:, None]
    for b in (BLOCK, 2 * BLOCK):
        q[b - 1] = [1.0, 0.0, 0.0, 0.0]
        q[b] = [0.0, 0.0, 0.0, 1.0]             # a 180 degree step across the boundary: a tie
        q[b + 1] = [0.0, 0.0, 0.0, -1.0]        # then a negation right after it
        q[b + 3] = -q[b + 2]
    return q


def reference_continuous(q, previous=None):
    """Apply the rule row by row in Python floats: negate below -TIE, keep a tie."""
    out, prev = [], None if previous is None else list(previous)
    for row in q.tolist():
        if prev is not None and sum(a * b for a, b in zip(row, prev)) < -TIE:
            row = [-c for c in row]
        out.append(row)
        prev = row
    return np.array(out)


@pytest.mark.parametrize('previous', [None, (0.0, 1.0, 0.0, 0.0), (-1.0, 0.0, 0.0, 0.0)])
def test_make_continuous_across_blocks(one_block, previous):
    q = boundary_stream()
    got = core.make_continuous(q, previous)
    assert np.array_equal(got, one_block(core.make_continuous, q, previous))
    # the dots of these unit rows round alike in both sums: the rule itself, row by row
    assert np.array_equal(got, reference_continuous(q, previous))
    b = BLOCK
    assert got[b].tolist() == q[b].tolist()                 # the tie kept as given
    assert got[b + 1].tolist() == (-q[b + 1]).tolist()      # the negation after it


def test_make_continuous_of_rows_of_any_norm_across_blocks(one_block):
    q = boundary_stream() * np.resize([1e-160, 3.0, 1e160, 0.5], 2 * BLOCK + 7)[:, None]
    got = core.make_continuous(q)
    assert np.array_equal(got, one_block(core.make_continuous, q))
    assert np.array_equal(np.sign(got), np.sign(core.make_continuous(core.normalize(q))))


@pytest.mark.parametrize('frame', ['body', 'base'])
def test_compose_and_extend_across_blocks(one_block, frame):
    rng = np.random.default_rng(9)
    inc = core.from_axis_angle(rng.normal(size=(3 * BLOCK, 3)), 1.7)   # many sign changes
    assert np.array_equal(core.compose(inc, frame=frame),
                          one_block(core.compose, inc, frame=frame))
    absolute = rng.random(len(inc)) < 0.01
    a, b = core.AttitudeTracker(frame), core.AttitudeTracker(frame)
    for x, y in zip(a.extend(inc, absolute), one_block(b.extend, inc, absolute)):
        assert np.array_equal(x, y)


def layouts(q):
    return {'C rows': q, 'F rows': np.asfortranarray(q), 'strided': q[::2],
            'reordered columns': q[:, [3, 0, 1, 2]], '3-d': q[:BLOCK + 4].reshape(2, -1, 4),
            'transposed 3-d': q[:BLOCK + 4].reshape(2, -1, 4).transpose(1, 0, 2)}


@pytest.mark.parametrize('layout', list(layouts(np.zeros((2 * BLOCK + 8, 4)))))
def test_normalize_to_matrix_rotate_across_blocks(one_block, layout):
    rng = np.random.default_rng(10)
    norms = np.resize([1.0, 1e-170, 1e170, 7.0], 2 * BLOCK + 8)[:, None]
    base = rng.normal(size=(2 * BLOCK + 8, 4)) * norms
    q = layouts(base)[layout]
    v = rng.normal(size=q.shape[:-1] + (3,)) * 1e300             # some rotations overflow
    for f in (core.normalize, core.to_matrix):
        assert np.array_equal(f(q), one_block(f, q))
    unit = core.normalize(q)
    assert np.array_equal(core.to_matrix(unit, assume_unit=True),
                          one_block(core.to_matrix, unit, assume_unit=True))
    with np.errstate(over='ignore'):
        v = np.clip(v, -1e307, 1e307)
    for args in ((q, v / 1e300), (q, v / 1e300 * 1e8), (q[..., :1, :], v / 1e300)):
        assert np.array_equal(core.rotate(*args), one_block(core.rotate, *args))
    # the rotation equals the matrix's, to rounding
    np.testing.assert_allclose(core.rotate(q, v / 1e300),
                               np.einsum('...ij,...j->...i', core.to_matrix(q), v / 1e300),
                               atol=1e-12 * np.abs(v / 1e300).max())


def test_a_bad_row_after_the_first_block_is_named_by_its_index():
    q = np.tile([1.0, 0.0, 0.0, 0.0], (2 * BLOCK + 3, 1))
    q[BLOCK + 5] = 0.0
    for f in (core.normalize, core.to_matrix, lambda q: core.rotate(q, [1.0, 0.0, 0.0])):
        where = rf'first at index \({BLOCK + 5},\)'
        with pytest.raises(core.InvalidQuaternionError, match=where) as err:
            f(q)
        assert err.value.reason == 'zero_norm'
    q[BLOCK + 5] = [np.nan, 0.0, 0.0, 0.0]
    with pytest.raises(core.InvalidQuaternionError, match=rf'row {BLOCK + 5} is non-finite'):
        core.make_continuous(q)


def test_rotate_refuses_a_bad_quaternion_before_a_bad_vector():
    # q's normalization comes first, as before the rotation was fused with it
    q, v = np.array([[0.0, 0.0, 0.0, 0.0]] * 3), np.array([[np.nan, 0.0, 0.0]] * 3)
    with pytest.raises(core.InvalidQuaternionError) as err:
        core.rotate(q, v)
    assert err.value.reason == 'zero_norm'
    with pytest.raises(core.InvalidQuaternionError):
        core.rotate(q, np.ones((4, 3)))                      # and before the shapes
    with pytest.raises(core.InvalidInputError) as err:
        core.rotate(np.ones((3, 4)), v)
    assert err.value.reason == 'non_finite'


KINDS = {
    'ndarray row': lambda r: np.array(r),
    'list of floats': list,
    'tuple of numpy float64': lambda r: tuple(np.float64(c) for c in r),
    'list of numpy float64': lambda r: [np.float64(c) for c in r],
    'float32 ndarray row': lambda r: np.array(r, dtype=np.float32),
    'tuple of ints': lambda r: tuple(int(c) for c in r),
    'mixed tuple': lambda r: (float(r[0]), np.float64(r[1])) + tuple(r[2:]),
}


@pytest.mark.parametrize('kind', list(KINDS))
@pytest.mark.parametrize('tolerance', [None, 1e-6])
def test_every_kind_of_sample_gives_the_tuple_result(kind, tolerance):
    make = KINDS[kind]
    rng = np.random.default_rng(12)
    ints = kind == 'tuple of ints'
    qs = rng.integers(-3, 4, size=(50, 4)) if ints else core.normalize(rng.normal(size=(50, 4)))
    qs = [r for r in qs.tolist() if any(r)]
    incs = core.from_axis_angle(rng.normal(size=(50, 3)), 0.2).tolist()
    rates = (rng.integers(-3, 4, size=(50, 3)) if ints else rng.normal(size=(50, 3))).tolist()
    floats = core.AttitudeTracker(norm_tolerance=None if ints else tolerance)
    other = core.AttitudeTracker(norm_tolerance=None if ints else tolerance)
    for q, dq, w in zip(qs, incs, rates):
        # the reference: the same values as Python floats (float32 rounded first)
        same = [tuple(float(c) for c in make(x)) for x in (q, dq, w)]
        pairs = [(floats.set_attitude(same[0]), other.set_attitude(make(q))),
                 (floats.apply_increment(same[1]) if not ints else floats.rotate(same[2]),
                  other.apply_increment(make(dq)) if not ints else other.rotate(make(w))),
                 (floats.integrate_angular_velocity(same[2], 0.01),
                  other.integrate_angular_velocity(make(w), 0.01)),
                 (floats.rotate(same[2]), other.rotate(make(w)))]
        for want, got in pairs:
            assert isinstance(want, tuple) and type(got) is (
                tuple if type(make(q)) is tuple else np.ndarray)
            assert tuple(np.asarray(got).tolist()) == want          # bit for bit
    assert floats.rpy_tuple == other.rpy_tuple


BAD = [
    ([1.0, float('nan'), 0.0, 0.0], 'non_finite'),
    ((np.float64(1.0), np.float64('inf'), np.float64(0.0), np.float64(0.0)), 'non_finite'),
    (np.zeros(4), 'zero_norm'),
    ([0.0, 0.0, 0.0, 0.0], 'zero_norm'),
    ([1.0, 0.0, 0.0], 'wrong_shape'),
    (np.ones(5), 'wrong_shape'),
    (['1.0', '0.0', '0.0', '0.0'], 'not_numeric'),
    ((1.0, '0', 0.0, 0.0), 'not_numeric'),
    (np.array([1, 0, 0, 0], dtype=complex), 'not_numeric'),
    ((np.float64(1.0), 0.0, 0.0, 2 ** 2000), 'overflow'),
    ((), 'wrong_shape'),
]


@pytest.mark.parametrize('value,reason', BAD)
@pytest.mark.parametrize('method', ['set_attitude', 'apply_increment'])
def test_bad_samples_of_every_kind_are_refused_with_their_reason(value, reason, method):
    t = core.AttitudeTracker()
    before = t.attitude_tuple
    with pytest.raises(core.InvalidQuaternionError) as err:
        getattr(t, method)(value)
    assert err.value.reason == reason
    assert t.attitude_tuple == before


@pytest.mark.parametrize('omega,dt,reason', [
    (np.array([np.nan, 0.0, 0.0]), 0.01, 'non_finite'),
    ([1.0, 0.0], 0.01, 'wrong_shape'),
    (np.array([1.0, 0.0]), 'x', 'bad_dt'),              # a dt that is no number: first
    (np.array([1.0, 0.0]), -1.0, 'wrong_shape'),        # its range: after the rate
    ((np.float64(1.0), 0.0, 0.0), 0.0, 'bad_dt'),
    (['a', 'b', 'c'], 0.01, 'not_numeric'),
])
def test_bad_rates_of_every_kind_are_refused_with_their_reason(omega, dt, reason):
    with pytest.raises(core.InvalidInputError) as err:
        core.AttitudeTracker().integrate_angular_velocity(omega, dt)
    assert err.value.reason == reason
