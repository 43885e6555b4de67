"""Conversions of MATH 2.6.2 to 2.6.4 against the seed's own formulas and scipy as oracle."""

import numpy as np
import pytest
from quat_tools import core
from scipy.spatial.transform import Rotation


def scipy_quat(q):
    """Reorder to scipy, which is scalar-last: [x, y, z, w]."""
    return np.asarray(q)[..., [1, 2, 3, 0]]


def from_scipy(q_xyzw):
    return np.asarray(q_xyzw)[..., [3, 0, 1, 2]]


def same_rotation(a, b, atol):
    """Assert a == b or a == -b, row by row."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    err = np.minimum(np.abs(a - b).max(axis=-1), np.abs(a + b).max(axis=-1))
    assert err.max() <= atol, f'max error {err.max():.3g} > {atol:g}'


@pytest.fixture
def rotations():
    return Rotation.random(2000, random_state=11)


def seed_matrix(q):
    """R(q) exactly as printed in MATH 2.6.2 (the 2(eta^2 + e^2) - 1 diagonal)."""
    eta, e1, e2, e3 = q
    return np.array([
        [2 * (eta**2 + e1**2) - 1, 2 * (e1 * e2 - eta * e3), 2 * (e1 * e3 + eta * e2)],
        [2 * (e1 * e2 + eta * e3), 2 * (eta**2 + e2**2) - 1, 2 * (e2 * e3 - eta * e1)],
        [2 * (e1 * e3 - eta * e2), 2 * (e2 * e3 + eta * e1), 2 * (eta**2 + e3**2) - 1],
    ])


def seed_from_matrix(r):
    """Return q from R with the source's sgn() cases of MATH 2.6.2 (with its typos corrected)."""
    r11, r22, r33 = r[0, 0], r[1, 1], r[2, 2]
    tr = r11 + r22 + r33
    root = np.sqrt(np.maximum(0.0, np.array([
        tr + 1, r11 - r22 - r33 + 1, r22 - r33 - r11 + 1, r33 - r11 - r22 + 1]))) / 2
    if tr > -1 + 1e-9:
        s = np.sign([1.0, r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
        return s * root
    if abs(r11 + 1) > 1e-9:   # r11 != -1: pivot on eps1
        return np.array([0.0, root[1], np.sign(r[0, 1]) * root[2], np.sign(r[0, 2]) * root[3]])
    if abs(r22 + 1) > 1e-9:   # the same around eps2
        return np.array([0.0, np.sign(r[0, 1]) * root[1], root[2], np.sign(r[1, 2]) * root[3]])
    return np.array([0.0, np.sign(r[0, 2]) * root[1], np.sign(r[1, 2]) * root[2], root[3]])


def test_to_matrix_is_the_seed_formula_and_scipys(rotations):
    q = from_scipy(rotations.as_quat())
    m = core.to_matrix(q)
    np.testing.assert_allclose(m, rotations.as_matrix(), atol=1e-15)
    for qi, mi in zip(q[:50], m[:50]):
        np.testing.assert_allclose(mi, seed_matrix(qi), atol=1e-15)


def test_to_matrix_normalizes_first():
    q = np.array([2.0, 0.0, 0.0, 2.0])
    np.testing.assert_allclose(core.to_matrix(q), Rotation.from_euler('z', 90, True).as_matrix(),
                               atol=1e-15)


def test_products_are_rotation_products(rotations):
    q = from_scipy(rotations.as_quat())
    p = q[::-1]
    np.testing.assert_allclose(core.to_matrix(core.multiply(p, q)),
                               core.to_matrix(p) @ core.to_matrix(q), atol=1e-14)


def test_from_matrix_matches_scipy_and_is_canonical(rotations):
    q = core.from_matrix(rotations.as_matrix())
    ref = from_scipy(rotations.as_quat(canonical=True))
    np.testing.assert_allclose(q, ref, atol=3e-16 * 4)
    assert np.all(q[:, 0] > 0)
    np.testing.assert_allclose(core.norm(q), 1.0, atol=3e-16)


def test_from_matrix_agrees_with_every_branch_of_the_source():
    rng = np.random.default_rng(12)
    axes = rng.normal(size=(300, 3))
    angles = np.concatenate([rng.uniform(0, 2 * np.pi, 200), np.full(100, np.pi)])
    cases = [core.to_matrix(core.from_axis_angle(a, t)) for a, t in zip(axes, angles)]
    # the seed's r11 = -1 sub-cases: rotations by pi about axes with eps1 = 0
    cases += [core.to_matrix(core.from_axis_angle([0.0, 0.6, 0.8], np.pi)),
              core.to_matrix(core.from_axis_angle([0.0, 0.0, 1.0], np.pi)),
              core.to_matrix(core.from_axis_angle([0.0, -0.6, 0.8], np.pi)), np.eye(3)]
    for r in cases:
        same_rotation(core.from_matrix(r), seed_from_matrix(r), 1e-7)
        np.testing.assert_allclose(core.to_matrix(core.from_matrix(r)), r, atol=1e-15)


@pytest.mark.parametrize('axis', [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, -2, 3],
                                  [0, -0.6, 0.8], [-1, -1, -1]])
def test_from_matrix_at_exactly_180_degrees(axis):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    r = 2.0 * np.outer(k, k) - np.eye(3)       # R = 2 e e^T - I, eta = 0 (MATH 2.6.2)
    q = core.from_matrix(r)
    assert abs(q[0]) < 1e-15
    same_rotation(q, np.concatenate([[0.0], k]), 2e-16 * 4)
    # canonical: first nonzero of x, y, z positive when w == 0
    first = q[1:][np.abs(q[1:]) > 1e-12][0]
    assert first > 0
    np.testing.assert_allclose(core.to_matrix(q), r, atol=1e-15)


@pytest.mark.parametrize('k', range(1, 16))
def test_from_matrix_near_180_degrees(k):
    rng = np.random.default_rng(100 + k)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = np.pi - 10.0 ** -k
    expected = np.concatenate([[np.cos(angle / 2)], axis * np.sin(angle / 2)])
    r = Rotation.from_rotvec(axis * angle).as_matrix()
    q = core.from_matrix(r)
    np.testing.assert_allclose(q, expected, rtol=0, atol=1e-14)
    np.testing.assert_allclose(core.to_matrix(q), r, atol=1e-15)


@pytest.mark.parametrize('angle', [0.0, 1e-300, 1e-15, 1e-10, 1e-6, 1e-3])
def test_from_matrix_tiny_angles_and_identity(angle):
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    r = Rotation.from_rotvec(axis * angle).as_matrix()
    q = core.from_matrix(r)
    expected = np.concatenate([[np.cos(angle / 2)], axis * np.sin(angle / 2)])
    np.testing.assert_allclose(q, expected, rtol=1e-15, atol=0)


def test_from_matrix_identity_is_exactly_one():
    np.testing.assert_array_equal(core.from_matrix(np.eye(3)), [1.0, 0.0, 0.0, 0.0])


def test_from_matrix_batch_shapes():
    rot = Rotation.random(24, random_state=3)
    m = rot.as_matrix().reshape(2, 3, 4, 3, 3)
    q = core.from_matrix(m)
    assert q.shape == (2, 3, 4, 4)
    np.testing.assert_allclose(q.reshape(-1, 4), core.from_matrix(rot.as_matrix()), atol=0)
    assert core.from_matrix(np.empty((0, 3, 3))).shape == (0, 4)


def test_from_matrix_within_atol_gives_a_unit_quaternion():
    r = Rotation.from_euler('xyz', [0.3, -1.2, 2.0]).as_matrix()
    noisy = r + np.random.default_rng(5).uniform(-2e-7, 2e-7, size=(3, 3))
    q = core.from_matrix(noisy)
    assert core.norm(q) == pytest.approx(1.0, abs=1e-15)
    same_rotation(q, core.from_matrix(r), 1e-6)


@pytest.mark.parametrize('matrix, match', [
    (np.ones((3, 4)), r'expected shape \(\.\.\., 3, 3\), got \(3, 4\)'),
    (np.ones(9), r'expected shape \(\.\.\., 3, 3\), got \(9,\)'),
    (np.diag([1.0, 1.0, np.nan]), 'non-finite'),
    (np.diag([1.0, np.inf, 1.0]), 'non-finite'),
    (np.diag([1.0, 1.0, 1.032]), r'not orthonormal: max \|R\^T R - I\| = 6\.5e-02 > atol 1e-06'),
    (np.diag([1.0, 1.0, -1.0]), r'det R = -1 <= 0'),
    (-np.eye(3), r'det R = -1 <= 0'),
    (np.zeros((3, 3)), 'not orthonormal'),
])
def test_from_matrix_rejections_carry_the_evidence(matrix, match):
    with pytest.raises(core.InvalidRotationError, match=match):
        core.from_matrix(matrix)


def test_from_matrix_atol_is_honoured_and_assume_valid_skips_checks():
    r = np.diag([1.0, 1.0, 1.0 + 1e-5])
    with pytest.raises(core.InvalidRotationError, match='atol 1e-06'):
        core.from_matrix(r)
    core.from_matrix(r, atol=1e-4)
    core.from_matrix(np.diag([1.0, 1.0, 1.5]), assume_valid=True)
    with pytest.raises(core.InvalidRotationError, match='expected shape'):
        core.from_matrix(np.ones((2, 2)), assume_valid=True)


def test_from_matrix_batch_error_names_the_index():
    m = np.tile(np.eye(3), (4, 1, 1))
    m[2, 0, 0] = -1.0
    with pytest.raises(core.InvalidRotationError, match=r'first at index \(2,\)'):
        core.from_matrix(m)


def test_from_axis_angle_euler_parameters_and_multi_turn():
    q = core.from_axis_angle([0.0, 0.0, 2.0], np.pi / 2)
    np.testing.assert_allclose(q, [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], atol=1e-16)
    rng = np.random.default_rng(7)
    axes = rng.normal(size=(100, 3))
    angles = rng.uniform(-20, 20, size=100)
    q = core.from_axis_angle(axes, angles)
    np.testing.assert_allclose(core.from_axis_angle(axes, angles + 2 * np.pi), -q, atol=1e-14)
    np.testing.assert_allclose(core.from_axis_angle(axes, angles + 4 * np.pi), q, atol=1e-13)
    ref = Rotation.from_rotvec(axes / np.linalg.norm(axes, axis=1)[:, None] * angles[:, None])
    same_rotation(q, from_scipy(ref.as_quat()), 1e-14)


@pytest.mark.parametrize('axis, angle, match', [
    ([0.0, 0.0, 0.0], 1.0, 'finite and nonzero'),
    ([np.nan, 0.0, 1.0], 1.0, 'finite and nonzero'),
    ([1.0, 0.0, 0.0], np.inf, 'angle must be finite'),
    ([1.0, 0.0], 1.0, r'expected shape \(\.\.\., 3\)'),
])
def test_from_axis_angle_rejections(axis, angle, match):
    with pytest.raises(ValueError, match=match):
        core.from_axis_angle(axis, angle)


def test_to_axis_angle_round_trip_keeps_the_sign():
    rng = np.random.default_rng(8)
    q = rng.normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    axis, angle = core.to_axis_angle(q)
    assert np.all((angle >= 0) & (angle <= 2 * np.pi))
    np.testing.assert_allclose(np.linalg.norm(axis, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(core.from_axis_angle(axis, angle), q, atol=1e-14)


def test_to_axis_angle_of_identity_and_minus_identity():
    axis, angle = core.to_axis_angle([1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(axis, [1.0, 0.0, 0.0])
    assert angle == 0.0
    axis, angle = core.to_axis_angle([-1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(axis, [1.0, 0.0, 0.0])
    assert angle == pytest.approx(2 * np.pi)


def test_rpy_matches_scipy_extrinsic_xyz(rotations):
    q = from_scipy(rotations.as_quat())
    rpy = core.to_rpy(q)
    np.testing.assert_allclose(rpy, rotations.as_euler('xyz'), atol=1e-12)
    assert np.all(np.abs(rpy[:, 1]) <= np.pi / 2)
    assert np.all((rpy[:, [0, 2]] > -np.pi) & (rpy[:, [0, 2]] <= np.pi))
    same_rotation(core.from_rpy(rpy), q, 1e-14)
    np.testing.assert_allclose(
        core.to_matrix(core.from_rpy(rpy)),
        Rotation.from_euler('xyz', rpy).as_matrix(), atol=1e-14)


def test_rpy_is_rz_ry_rx():
    roll, pitch, yaw = 0.3, -0.7, 2.5
    rx = Rotation.from_euler('x', roll).as_matrix()
    ry = Rotation.from_euler('y', pitch).as_matrix()
    rz = Rotation.from_euler('z', yaw).as_matrix()
    np.testing.assert_allclose(core.to_matrix(core.from_rpy([roll, pitch, yaw])), rz @ ry @ rx,
                               atol=1e-15)
    np.testing.assert_allclose(core.to_rpy(core.from_rpy([roll, pitch, yaw])),
                               [roll, pitch, yaw], atol=1e-15)


@pytest.mark.parametrize('pitch', [np.pi / 2, -np.pi / 2, np.pi / 2 - 1e-9, -np.pi / 2 + 1e-12])
def test_rpy_near_gimbal_lock_still_reconstructs_the_rotation(pitch):
    q = core.from_rpy([0.4, pitch, -1.1])
    rpy = core.to_rpy(q)
    assert rpy[1] == pytest.approx(pitch, abs=1e-8)
    np.testing.assert_allclose(core.to_matrix(core.from_rpy(rpy)), core.to_matrix(q),
                               atol=1e-12)


def test_rpy_range_endpoint_is_pi_not_minus_pi():
    rpy = core.to_rpy(core.from_rpy([np.pi, 0.0, np.pi]))
    assert rpy[0] == pytest.approx(np.pi) and rpy[2] == pytest.approx(np.pi)
    assert rpy[0] > 0 and rpy[2] > 0


@pytest.mark.parametrize('q, expected', [
    ((0.0, 0.0, 0.0, 1.0), (0.0, 0.0, np.pi)), ((0.0, 0.0, 0.0, -1.0), (0.0, 0.0, np.pi)),
    ((0.0, 1.0, 0.0, 0.0), (np.pi, 0.0, 0.0)), ((0.0, -1.0, 0.0, 0.0), (np.pi, 0.0, 0.0))])
def test_an_exact_half_turn_is_plus_pi_batch_and_one_by_one(q, expected):
    # the folds' boundaries: an angle computed as exactly pi stays, exactly -pi is pi
    # (roll and yaw in (-pi, pi]); the array path and the tracker's one-float path alike
    assert tuple(core.to_rpy(q).tolist()) == expected
    assert tuple(core.to_rpy(np.array([q] * 3)).tolist()[1]) == expected
    assert core.AttitudeTracker(initial=q).rpy_tuple == expected


def test_rotate_is_q_v_qstar_and_r_v(rotations):
    q = from_scipy(rotations.as_quat())
    v = np.random.default_rng(9).normal(size=(len(q), 3))
    out = core.rotate(q, v)
    np.testing.assert_allclose(out, rotations.apply(v), atol=1e-14)
    np.testing.assert_allclose(out, np.einsum('nij,nj->ni', core.to_matrix(q), v), atol=1e-14)
    pure = np.concatenate([np.zeros((len(v), 1)), v], axis=1)
    qvq = core.multiply(core.multiply(q, pure), core.conjugate(q))
    np.testing.assert_allclose(qvq[:, 0], 0.0, atol=1e-14)
    np.testing.assert_allclose(qvq[:, 1:], out, atol=1e-14)


def test_rotate_broadcasts_and_normalizes():
    q = np.array([0.0, 0.0, 0.0, 3.0])                  # 180 degrees about z, not unit
    v = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 1.0]])
    np.testing.assert_allclose(core.rotate(q, v), [[-1, 0, 0], [0, -2, 1]], atol=1e-15)
    with pytest.raises(ValueError, match='non-finite'):
        core.rotate(q, [np.nan, 0.0, 0.0])
    with pytest.raises(core.InvalidQuaternionError, match='zero'):
        core.rotate([0.0, 0.0, 0.0, 0.0], v)
