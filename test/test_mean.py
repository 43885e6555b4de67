"""core.mean: the attitude mean, against scipy's Rotation.mean, free of the double cover."""

import numpy as np
import pytest
from quat_tools import core
from scipy.spatial.transform import Rotation


def wxyz(r):
    x, y, z, w = r.as_quat().T
    return np.stack([w, x, y, z], axis=-1)


def same_rotation(q, expected, atol=1e-12):
    q, expected = np.asarray(q), np.asarray(expected)
    assert min(np.abs(q - expected).max(), np.abs(q + expected).max()) < atol, (q, expected)


@pytest.mark.parametrize('seed', range(20))
def test_the_mean_is_scipys_for_random_clusters_of_random_signs(seed):
    rng = np.random.default_rng(seed)
    centre = Rotation.random(random_state=seed)
    spread = rng.uniform(0.01, 1.0)
    n = int(rng.integers(2, 60))
    r = Rotation.from_rotvec(rng.normal(0, spread, (n, 3))) * centre
    qs = wxyz(r) * rng.choice([-1.0, 1.0], size=(n, 1)) * rng.uniform(0.5, 3.0, (n, 1))
    weights = rng.uniform(0.1, 2.0, n)
    same_rotation(core.mean(qs), wxyz(r.mean()))
    same_rotation(core.mean(qs, weights=weights), wxyz(r.mean(weights=weights)))


def test_negating_rows_and_reordering_them_change_nothing():
    rng = np.random.default_rng(3)
    r = Rotation.from_rotvec(rng.normal(0, 0.4, (30, 3)))
    qs = wxyz(r)
    base = core.mean(qs)
    for _ in range(10):
        flips = rng.choice([-1.0, 1.0], size=(30, 1))
        order = rng.permutation(30)
        np.testing.assert_allclose(core.mean((qs * flips)[order]), base, atol=1e-12)
    assert base[0] > 0.0                             # the canonical sign


def test_weights_pull_the_mean_and_a_zero_weight_leaves_a_row_out():
    a = core.from_axis_angle([0, 0, 1], 0.0)
    b = core.from_axis_angle([0, 0, 1], 0.6)
    same_rotation(core.mean([a, b], weights=[1.0, 0.0]), a)
    same_rotation(core.mean([a, b], weights=[0.0, 2.0]), b)
    angle = core.to_axis_angle(core.mean([a, b], weights=[3.0, 1.0]))[1]
    assert 0.0 < angle < 0.3


@pytest.mark.parametrize('rows, reason', [
    ([[1, 0, 0, 0], [0, 0, 0, 0]], 'zero_norm'),
    ([[1, 0, 0, 0], [np.nan, 0, 0, 0]], 'non_finite'),
    ([[1, 0, 0, 0], [np.inf, 0, 0, 0]], 'non_finite'),
    (np.zeros((0, 4)), 'wrong_shape'),
    ([1.0, 0.0, 0.0, 0.0], 'wrong_shape'),
    ([[1, 0, 0, 0], [0, 0, 0, 1]], 'ambiguous'),        # 180 degrees apart: no one mean
])
def test_bad_rows_are_refused_with_a_reason(rows, reason):
    with pytest.raises(core.QuatToolsError) as info:
        core.mean(rows)
    assert info.value.reason == reason


@pytest.mark.parametrize('weights', [[1.0], [1.0, -1.0], [0.0, 0.0], [np.nan, 1.0], 'ab'])
def test_bad_weights_are_refused(weights):
    with pytest.raises(core.QuatToolsError) as info:
        core.mean([[1, 0, 0, 0], [0.9, 0.1, 0, 0]], weights=weights)
    assert info.value.reason in ('bad_weights', 'not_numeric', 'wrong_shape')


def test_the_row_named_in_the_error():
    with pytest.raises(core.InvalidQuaternionError, match=r'index \(2,\)'):
        core.mean([[1, 0, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0]])


# -- ~/tare over a window (tare_window) ---------------------------------------------------

def test_a_windowed_tare_is_sqrt_n_less_noisy_than_a_one_sample_tare():
    """Noisy static attitudes: the tared heading's error shrinks by sqrt(N) (within 20%)."""
    from quat_tools import conversions as conv
    from quat_tools.engine import AttitudeEngine
    from quat_tools.parameters import Settings
    rng = np.random.default_rng(26)
    noise, n, truth_yaw = 0.02, 25, 0.7
    errors = {0: [], 1: []}
    for trial in range(200):
        for windowed in (0, 1):
            engine = AttitudeEngine(Settings())
            stamp = 10**9

            def feed():
                nonlocal stamp
                yaw = truth_yaw + rng.normal(0.0, noise)
                q = core.from_axis_angle([0, 0, 1], yaw)
                stamp += 10**7
                return engine.feed('orientation', conv.encode_quaternion_stamped(
                    stamp, '', tuple(q.tolist())), lambda: 0)
            feed()
            if windowed:
                assert engine.tare('yaw', (n - 1) * 0.01) is None
                for _ in range(n):
                    feed()
                tare, _, count = engine.tare_result
                assert count == n and engine.tare_window is None
            else:
                tare, _ = engine.tare('yaw')
            # the heading the tare leaves on the true attitude
            errors[windowed].append(core.to_rpy(core.multiply(
                tare, core.from_axis_angle([0, 0, 1], truth_yaw)))[2])
    ratio = np.std(errors[0]) / np.std(errors[1])
    assert ratio == pytest.approx(np.sqrt(n), rel=0.2)


def test_a_windowed_tare_is_cleared_by_a_reset_and_takes_no_samples_before_it_began():
    from quat_tools import conversions as conv
    from quat_tools.engine import AttitudeEngine
    from quat_tools.parameters import Settings
    engine = AttitudeEngine(Settings())
    for k in range(3):
        engine.feed('orientation', conv.encode_quaternion_stamped(
            10**9 + k, '', tuple(core.from_axis_angle([0, 0, 1], 1.0).tolist())), lambda: 0)
    engine.tare('full', 1.0)
    engine.reset()
    assert engine.tare_window is None and engine.tare_result is None
    engine.tare('full', 0.5)
    for k, yaw in enumerate([0.2, 0.4, 0.6]):
        engine.feed('orientation', conv.encode_quaternion_stamped(
            2 * 10**9 + k * 250_000_000, '', tuple(core.from_axis_angle([0, 0, 1], yaw)
                                                   .tolist())), lambda: 0)
    tare, q, count = engine.tare_result
    assert count == 3                        # the window: 0.5 s of stamps, both ends in
    same_rotation(tare, core.from_axis_angle([0, 0, 1], -0.4))
    same_rotation(q, core.from_axis_angle([0, 0, 1], 0.2))     # 0.6 tared by -0.4
