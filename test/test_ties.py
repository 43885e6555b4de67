"""
Ties and thresholds of the streams, at their exact boundaries, per sample and in a batch.

The README states them: a sign is kept as given at ``|dot| <= 1e-12`` (a step of 180
degrees) and flipped below ``-1e-12``; a product at a tie carries the sign of the row
before (it does not restart like an input); the RPY chain keeps the first form when the
two are equally near, and row by row and batch decide the same everywhere.
"""

import itertools
import math

import numpy as np
import pytest
from quat_tools import conversions as conv, core
from quat_tools.batch import feed_many
from quat_tools.core._rpy import FORM_TIE, rpy_alternative
from quat_tools.core._streams import TIE
from quat_tools.engine import AttitudeEngine
from quat_tools.parameters import Settings

PI = math.pi
GRID = np.array(list(itertools.product(*[[k * PI / 4 for k in range(-4, 5)]] * 3)))


def tracker_rows(qs, method='set_attitude'):
    t = core.AttitudeTracker()
    out, rpy = [], []
    for q in qs:
        out.append(getattr(t, method)(q))
        rpy.append(t.rpy)
    return np.array(out), np.array(rpy)


def tracker_batch(qs, method='set_attitudes'):
    return getattr(core.AttitudeTracker(), method)(qs)


# -- the sign tie: |dot| <= TIE keeps the candidate, below -TIE it flips ----------------

def test_the_sign_tie_threshold_is_1e_12():
    assert TIE == 1e-12


@pytest.mark.parametrize('dot, flipped', [(-1e-12, False), (-2e-12, True), (0.0, False),
                                          (1e-12, False), (-0.5, True)])
def test_an_input_at_the_tie_is_kept_as_given_and_beyond_it_flipped(dot, flipped):
    q = np.array([dot, math.sqrt(1.0 - dot * dot), 0.0, 0.0])   # dot with the identity
    start = np.array([1.0, 0.0, 0.0, 0.0])
    expected = -q if flipped else q

    def check(got):
        # atol far below |dot|: the sign of w is checked, not only that of x
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-15)

    check(core.AttitudeTracker().set_attitude(q))
    check(core.AttitudeTracker().set_attitudes([q])[0][0])
    check(core.AttitudeTracker().extend([q], True)[0][0])
    check(core.make_continuous([q], previous=start)[0])
    check(core.make_continuous([start, q])[1])


def test_a_product_at_a_tie_carries_the_sign_of_the_row_before():
    # body increments: dot(q D, q) is D's w. A flip (w < 0), then an exact half turn
    # (w = 0: a tie), then a small step: the tie keeps the flipped sign it carries
    steps = [core.from_axis_angle([0.0, 0.0, 1.0], 4.0), np.array([0.0, 1.0, 0.0, 0.0]),
             core.from_axis_angle([1.0, 0.0, 0.0], 0.1)]
    one, _ = tracker_rows(steps, 'apply_increment')
    batch, _ = tracker_batch(steps, 'apply_increments')
    composed = core.compose(steps)
    assert np.dot(one[1], one[0]) == pytest.approx(0.0, abs=1e-15)    # the tie
    np.testing.assert_allclose(batch, one, rtol=0, atol=1e-15)         # signs included
    np.testing.assert_allclose(composed, one, rtol=0, atol=1e-15)
    # the raw product chain is flipped once before the tie, so the tie row is negated
    raw = [steps[0]]
    for d in steps[1:]:
        raw.append(core.multiply(raw[-1], d))
    np.testing.assert_allclose(one[1], -raw[1], atol=1e-15)


def test_a_product_and_an_input_at_a_tie_interleaved_agree_in_a_batch():
    rows = [core.from_axis_angle([0.0, 0.0, 1.0], 3.0), np.array([0.0, 1.0, 0.0, 0.0]),
            -core.from_axis_angle([0.0, 1.0, 0.0], 0.2), np.array([0.0, 0.0, 0.0, 1.0])]
    absolute = [False, False, True, False]
    t = core.AttitudeTracker()
    one = [t.set_attitude(q) if a else t.apply_increment(q) for q, a in zip(rows, absolute)]
    batch, _ = core.AttitudeTracker().extend(rows, absolute)
    np.testing.assert_allclose(batch, one, rtol=0, atol=1e-15)


# -- the RPY forms: ties keep the first, row by row and batch alike ----------------------

def test_the_form_tie_margin():
    assert FORM_TIE == 1e-9


def test_the_reported_divergence_is_gone():
    a, b = core.from_rpy([-PI, 0.0, 0.0]), core.from_rpy([-3 * PI / 4, -3 * PI / 4, PI / 2])
    qs = np.array([a, b] * 10)
    _, one = tracker_rows(qs)
    _, batch = tracker_batch(qs)
    np.testing.assert_allclose(batch, one, rtol=0, atol=1e-12)


def test_row_by_row_and_batch_agree_on_the_pi_over_4_grid():
    q = core.from_rpy(GRID)
    rng = np.random.default_rng(16)
    for _ in range(300):
        seq = q[rng.integers(0, len(q), 12)]
        _, one = tracker_rows(seq)
        for cut in (1, 5, 12):
            t = core.AttitudeTracker()
            batch = np.concatenate([t.set_attitudes(seq[i:i + cut])[1]
                                    for i in range(0, len(seq), cut)])
            np.testing.assert_allclose(batch, one, rtol=0, atol=1e-12)


def test_row_by_row_and_batch_agree_on_random_pairs():
    rng = np.random.default_rng(17)
    for _ in range(200):
        pair = core.from_axis_angle(rng.normal(size=(2, 3)), rng.uniform(0, 2 * PI, 2))
        seq = pair[rng.integers(0, 2, 16)]
        _, one = tracker_rows(seq)
        _, batch = tracker_batch(seq)
        np.testing.assert_allclose(batch, one, rtol=0, atol=1e-12)


def test_feed_and_feed_many_publish_the_same_rpy_on_the_grid():
    rng = np.random.default_rng(18)
    q = core.from_rpy(GRID[rng.integers(0, len(GRID), 400)])
    raws = [conv.encode_quaternion_stamped(10**9 + k, '', x) for k, x in enumerate(q)]
    single, batched = AttitudeEngine(Settings()), AttitudeEngine(Settings())
    one = np.array([single.feed('orientation', raw, lambda: 0).rpy for raw in raws])
    batch = feed_many(batched, 'orientation', raws, [0] * len(raws))
    np.testing.assert_allclose(batch.rpy, one, rtol=0, atol=1e-12)


def test_at_an_exact_tie_the_first_form_is_kept():
    # pairs of grid rotations whose second row's two forms are equally near the first's
    q = core.from_rpy(GRID)
    first = core.to_rpy(q)
    ties = 0
    for i, j in itertools.product(range(0, len(q), 7), range(0, len(q), 11)):
        ref, cand = first[i], first[j]
        second = np.array(rpy_alternative(*cand))

        def dist(x):
            d = (x - ref + PI) % (2 * PI) - PI
            return float(np.sum(d * d))
        if abs(dist(second) - dist(cand)) > 1e-12:
            continue
        ties += 1
        for rpy in (tracker_rows(q[[i, j]])[1][1], tracker_batch(q[[i, j]])[1][1]):
            # the output is the first form, up to whole turns of each angle
            turns = (rpy - cand) / (2 * PI)
            np.testing.assert_allclose(turns, np.round(turns), atol=1e-12)
    assert ties > 20


@pytest.mark.parametrize('method', ['set_attitude', 'apply_increment'])
def test_a_norm_exactly_at_the_tolerance_is_taken_per_sample_and_in_a_batch(method):
    q = [1.5, 0.0, 0.0, 0.0]                           # | |q| - 1 | = 0.5 exactly
    batch = {'set_attitude': 'set_attitudes', 'apply_increment': 'apply_increments'}[method]
    np.testing.assert_array_equal(
        getattr(core.AttitudeTracker(norm_tolerance=0.5), method)(q), [1.0, 0.0, 0.0, 0.0])
    rows, _ = getattr(core.AttitudeTracker(norm_tolerance=0.5), batch)([q])
    np.testing.assert_array_equal(rows, [[1.0, 0.0, 0.0, 0.0]])
    assert core.AttitudeTracker(norm_tolerance=0.5).accepts([q]).tolist() == [True]
    below = math.nextafter(0.5, 0.0)
    with pytest.raises(core.InvalidQuaternionError, match='off unit by more than'):
        getattr(core.AttitudeTracker(norm_tolerance=below), method)(q)
    with pytest.raises(core.InvalidQuaternionError, match='off unit by more than'):
        getattr(core.AttitudeTracker(norm_tolerance=below), batch)([q])
    assert core.AttitudeTracker(norm_tolerance=below).accepts([q]).tolist() == [False]
