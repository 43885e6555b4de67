"""Quaternion algebra of MATH 2.6.1 and the Grassmann matrices of MATH 2.6.4."""

import numpy as np
import pytest

from quat_tools import core

ONE = np.array([1.0, 0.0, 0.0, 0.0])
UNIT_I = np.array([0.0, 1.0, 0.0, 0.0])
UNIT_J = np.array([0.0, 0.0, 1.0, 0.0])
UNIT_K = np.array([0.0, 0.0, 0.0, 1.0])


def random_quaternions(rng, n, unit=True):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True) if unit else q


def test_seed_identities_of_the_imaginary_units():
    m = core.multiply
    for unit in (UNIT_I, UNIT_J, UNIT_K):
        np.testing.assert_array_equal(m(unit, unit), -ONE)
    np.testing.assert_array_equal(m(m(UNIT_I, UNIT_J), UNIT_K), -ONE)
    np.testing.assert_array_equal(m(UNIT_I, UNIT_J), UNIT_K)
    np.testing.assert_array_equal(m(UNIT_J, UNIT_I), -UNIT_K)
    np.testing.assert_array_equal(m(UNIT_J, UNIT_K), UNIT_I)
    np.testing.assert_array_equal(m(UNIT_K, UNIT_J), -UNIT_I)
    np.testing.assert_array_equal(m(UNIT_K, UNIT_I), UNIT_J)
    np.testing.assert_array_equal(m(UNIT_I, UNIT_K), -UNIT_J)


def test_product_matches_the_source_formula_written_out():
    rng = np.random.default_rng(1)
    for p, q in zip(random_quaternions(rng, 50, False), random_quaternions(rng, 50, False)):
        eta, e1, e2, e3 = p
        xi, d1, d2, d3 = q
        expected = [
            eta * xi - e1 * d1 - e2 * d2 - e3 * d3,
            eta * d1 + e1 * xi + e2 * d3 - e3 * d2,
            eta * d2 - e1 * d3 + e2 * xi + e3 * d1,
            eta * d3 + e1 * d2 - e2 * d1 + e3 * xi,
        ]
        np.testing.assert_allclose(core.multiply(p, q), expected, rtol=0, atol=1e-14)


def test_grassmann_form_and_left_right_matrices():
    rng = np.random.default_rng(2)
    p = random_quaternions(rng, 100, False)
    q = random_quaternions(rng, 100, False)
    pq = core.multiply(p, q)
    np.testing.assert_allclose(np.einsum('nij,nj->ni', core.left_matrix(p), q), pq,
                               atol=1e-14)
    np.testing.assert_allclose(np.einsum('nij,nj->ni', core.right_matrix(q), p), pq,
                               atol=1e-14)
    # (eta xi - e.d, eta d + xi e + e x d), MATH 2.6.4
    eta, e, xi, d = p[:, 0], p[:, 1:], q[:, 0], q[:, 1:]
    grassmann = np.concatenate([
        (eta * xi - np.einsum('ni,ni->n', e, d))[:, None],
        eta[:, None] * d + xi[:, None] * e + np.cross(e, d)], axis=1)
    np.testing.assert_allclose(pq, grassmann, atol=1e-14)


def test_left_matrix_is_the_sources_matrix_a_and_orthogonal_for_unit_q():
    eta, e1, e2, e3 = 0.1, 0.2, 0.3, 0.4
    expected = [[eta, -e1, -e2, -e3], [e1, eta, -e3, e2], [e2, e3, eta, -e1],
                [e3, -e2, e1, eta]]
    np.testing.assert_array_equal(core.left_matrix([eta, e1, e2, e3]), expected)
    units = random_quaternions(np.random.default_rng(3), 200)
    a = core.left_matrix(units)
    np.testing.assert_allclose(np.einsum('nji,njk->nik', a, a),
                               np.broadcast_to(np.eye(4), a.shape), atol=1e-14)
    # so the product of two elements of U stays in U
    np.testing.assert_allclose(core.norm(core.multiply(units, units[::-1])), 1.0, atol=1e-14)


def test_product_is_not_commutative_but_associative():
    rng = np.random.default_rng(4)
    p, q, r = random_quaternions(rng, 3)
    assert not np.allclose(core.multiply(p, q), core.multiply(q, p))
    np.testing.assert_allclose(core.multiply(core.multiply(p, q), r),
                               core.multiply(p, core.multiply(q, r)), atol=1e-15)


def test_conjugate_norm_inverse():
    q = np.array([1.0, -2.0, 3.0, -4.0])
    np.testing.assert_array_equal(core.conjugate(q), [1.0, 2.0, -3.0, 4.0])
    assert core.norm(q) == pytest.approx(np.sqrt(30.0), rel=1e-15)
    assert core.norm(np.ones((2, 5, 4))).shape == (2, 5)
    np.testing.assert_allclose(core.multiply(q, core.inverse(q)), ONE, atol=1e-15)
    np.testing.assert_allclose(core.multiply(core.inverse(q), q), ONE, atol=1e-15)
    np.testing.assert_allclose(core.normalize(q), q / np.sqrt(30.0), rtol=1e-15)


def test_normalize_is_robust_to_huge_and_subnormal_components():
    np.testing.assert_allclose(core.normalize([1e300, 1e300, 0.0, 0.0]),
                               [np.sqrt(0.5), np.sqrt(0.5), 0, 0], rtol=1e-15)
    np.testing.assert_allclose(core.normalize([0.0, 0.0, 5e-324, 0.0]), [0, 0, 1.0, 0])


@pytest.mark.parametrize('bad, match', [
    ([0.0, 0.0, 0.0, 0.0], 'zero quaternion'),
    ([np.nan, 0.0, 0.0, 1.0], 'non-finite'),
    ([np.inf, 0.0, 0.0, 1.0], 'non-finite'),
])
def test_normalize_rejects_zero_and_non_finite(bad, match):
    with pytest.raises(core.InvalidQuaternionError, match=match):
        core.normalize(bad)
    with pytest.raises(core.InvalidQuaternionError, match=match):
        core.inverse(bad)


def test_batch_errors_say_how_many_and_where():
    batch = np.tile(ONE, (5, 1))
    batch[3] = 0.0
    match = r'1 of 5 entries, first at index \(3,\)'
    with pytest.raises(core.InvalidQuaternionError, match=match):
        core.normalize(batch)


@pytest.mark.parametrize('shape', [(3,), (2, 5), ()])
def test_wrong_shapes_are_rejected_with_the_shape(shape):
    with pytest.raises(core.InvalidQuaternionError, match=r'expected shape \(\.\.\., 4\)'):
        core.multiply(np.ones(shape), ONE)
    with pytest.raises(core.InvalidQuaternionError, match='expected shape'):
        core.normalize(np.ones(shape))


def test_non_numeric_input_is_rejected():
    with pytest.raises(core.InvalidQuaternionError, match='not numeric'):
        core.normalize(['a', 'b', 'c', 'd'])


def test_inputs_are_never_modified():
    rng = np.random.default_rng(5)
    p = random_quaternions(rng, 10, False)
    q = random_quaternions(rng, 10, False)
    p0, q0 = p.copy(), q.copy()
    core.multiply(p, q)
    core.conjugate(p)
    core.normalize(p)
    core.inverse(q)
    core.canonical(q)
    np.testing.assert_array_equal(p, p0)
    np.testing.assert_array_equal(q, q0)


def test_broadcasting_over_leading_dimensions():
    rng = np.random.default_rng(6)
    p = random_quaternions(rng, 6).reshape(2, 3, 4)
    q = random_quaternions(rng, 1)[0]
    out = core.multiply(p, q)
    assert out.shape == (2, 3, 4)
    np.testing.assert_allclose(out[1, 2], core.multiply(p[1, 2], q), atol=1e-15)
    assert core.left_matrix(p).shape == (2, 3, 4, 4)


def test_canonical_sign_rule():
    np.testing.assert_array_equal(core.canonical([-0.5, 0.5, 0.5, 0.5]), [0.5, -0.5, -0.5, -0.5])
    np.testing.assert_array_equal(core.canonical([0.0, -1.0, 0.0, 0.0]), [-0.0, 1.0, -0.0, -0.0])
    np.testing.assert_array_equal(core.canonical([0.0, 0.0, -0.6, 0.8]), [-0.0, -0.0, 0.6, -0.8])
    np.testing.assert_array_equal(core.canonical([0.0, 0.0, 0.6, -0.8]), [0.0, 0.0, 0.6, -0.8])
