"""Property-based checks (hypothesis) of the identities that must hold for every input."""

from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
import numpy as np
from quat_tools import core

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
quaternions = arrays(np.float64, 4, elements=finite).filter(lambda q: np.linalg.norm(q) > 1e-3)
vectors = arrays(np.float64, 3, elements=finite)
angles = st.floats(-1e3, 1e3, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(quaternions, quaternions)
def test_rotation_of_product_is_product_of_rotations(p, q):
    np.testing.assert_allclose(core.to_matrix(core.multiply(p, q)),
                               core.to_matrix(p) @ core.to_matrix(q), atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(quaternions, vectors)
def test_q_v_qstar_equals_r_v(q, v):
    np.testing.assert_allclose(core.rotate(q, v), core.to_matrix(q) @ v,
                               atol=1e-12 * (1 + np.abs(v).max()))


@settings(max_examples=500, deadline=None)
@given(quaternions)
def test_matrix_round_trip_gives_the_same_rotation_with_the_canonical_sign(q):
    u = core.normalize(q)
    back = core.from_matrix(core.to_matrix(u))
    # the same rotation (q or -q: a w below 1e-16 is not in the matrix), canonical sign
    err = min(np.abs(back - u).max(), np.abs(back + u).max())
    assert err < 1e-14
    np.testing.assert_array_equal(back, core.canonical(back))
    np.testing.assert_allclose(core.norm(back), 1.0, atol=1e-15)


@settings(max_examples=300, deadline=None)
@given(quaternions)
@example(np.array([1e-9, 708.0, 0.0, 708.0]))     # found by hypothesis: pitch 1.4e-12 from -pi/2
def test_rpy_round_trip(q):
    u = core.normalize(q)
    rpy = core.to_rpy(u)
    np.testing.assert_allclose(core.to_matrix(core.from_rpy(rpy)), core.to_matrix(u),
                               rtol=0, atol=1e-12)


def test_rpy_round_trip_within_1e_12_of_gimbal_lock_and_beyond():
    worst = 0.0
    for eps in np.logspace(-17, -8, 300):
        for sign in (1.0, -1.0):
            for roll, yaw in ((0.4, -1.1), (2.0, 3.0), (-3.1, 0.2)):
                q = core.from_rpy([roll, sign * (np.pi / 2 - eps), yaw])
                back = core.to_matrix(core.from_rpy(core.to_rpy(q)))
                worst = max(worst, np.abs(back - core.to_matrix(q)).max())
    assert worst < 1e-12


@settings(max_examples=300, deadline=None)
@given(vectors.filter(lambda v: np.linalg.norm(v) > 1e-6), angles)
def test_axis_angle_round_trip_keeps_the_sign(axis, angle):
    q = core.from_axis_angle(axis, angle)
    np.testing.assert_allclose(core.from_axis_angle(*core.to_axis_angle(q)), q, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(arrays(np.float64, (12, 4), elements=finite).filter(
    lambda a: np.all(np.linalg.norm(a, axis=1) > 1e-3)), st.sampled_from(['body', 'base']))
def test_compose_equals_the_tracker(increments, frame):
    t = core.AttitudeTracker(increment_frame=frame)
    seq = np.array([t.apply_increment(d) for d in increments])
    out = core.compose(increments, frame=frame)
    # Row by row the same rotation; the sign may differ only where a step is exactly
    # 180 degrees (dot = 0 up to rounding), where either sign is continuous.
    same = np.abs(out - seq).max(axis=1) < 1e-12
    opposite = np.abs(out + seq).max(axis=1) < 1e-12
    assert np.all(same | opposite)
    for stream in (out, seq):
        dots = np.einsum('ij,ij->i', stream[1:], stream[:-1])
        assert np.all(dots >= -1e-12)
    steps = np.abs(np.einsum('ij,ij->i', seq[1:], seq[:-1]))
    assert np.all(same[1:] | (steps < 1e-9) | ~same[:-1])
