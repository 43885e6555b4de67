"""
RPY that a person reads right: the chain restarts after a jump and after a reset.

A genuine jump of the attitude (an estimator reset to identity, a crash) used to leave the
continuous RPY on a far branch for the rest of the run (a level vehicle reading pitch 360
degrees). Now a step of more than rpy_restart_angle between consecutive attitudes, and a
reset, restart it on the principal branch (pitch in [-pi/2, pi/2], no whole turns of it)
with roll and yaw the nearest to their previous values modulo a full turn; continuous
motion stays continuous through any number of turns. Per message and in batches alike.
"""

import math

import numpy as np
import pytest
from quat_tools import conversions as conv, core
from quat_tools.batch import feed_many
from quat_tools.engine import AttitudeEngine
from quat_tools.parameters import ParameterError, Settings

SEC = 10**9
TWO_PI = 2 * math.pi
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def ry(angle):
    return core.from_axis_angle([0.0, 1.0, 0.0], angle)


def stream(*angles_per_row):
    """Return QuaternionStamped bytes of the attitudes, 10 ms apart."""
    return [conv.encode_quaternion_stamped(SEC + k * 10**7, '', q)
            for k, q in enumerate(angles_per_row)]


def both(settings, raws):
    """Return the RPY rows of feed (one by one) and of feed_many; assert they agree."""
    single, batched = AttitudeEngine(settings), AttitudeEngine(settings)
    one = np.array([single.feed('orientation', raw, lambda: 0).rpy for raw in raws])
    many = feed_many(batched, 'orientation', raws, [0] * len(raws)).rpy
    np.testing.assert_allclose(many, one, rtol=0, atol=1e-12)
    return one


def tumble_then_reset_to_identity():
    """Pitch up through 1.4 turns (0.05 rad a step), then the estimator resets to identity."""
    angles = np.arange(0.0, 1.4 * TWO_PI, 0.05)
    return [ry(a) for a in angles] + [IDENTITY] * 30, angles


def test_an_estimator_reset_reads_level_not_360_degrees_of_pitch():
    qs, angles = tumble_then_reset_to_identity()
    old = both(Settings(rpy_restart_angle=math.pi), stream(*qs))
    new = both(Settings(), stream(*qs))
    k = len(angles)
    # while the tumble is continuous, both run on: pitch grows past 8 rad
    np.testing.assert_allclose(new[:k], old[:k], rtol=0, atol=0)
    np.testing.assert_allclose(new[k - 1], [0.0, angles[-1], 0.0], atol=1e-9)
    # after the jump (144 degrees) the old rule reads a full turn of pitch for good
    np.testing.assert_allclose(old[k:], [[0.0, TWO_PI, 0.0]] * 30, atol=1e-9)
    # the new one reads what the vehicle does: level
    np.testing.assert_allclose(new[k:], [[0.0, 0.0, 0.0]] * 30, atol=1e-12)


def test_roll_and_yaw_keep_their_turns_through_a_restart():
    # three turns of yaw, then a crash flips the vehicle onto its back (roll 180)
    yaw = np.arange(0.0, 3 * TWO_PI + 0.5, 0.05)
    qs = [core.from_axis_angle([0, 0, 1], a) for a in yaw]
    flipped = core.multiply(qs[-1], core.from_axis_angle([1, 0, 0], math.pi))
    rpy = both(Settings(), stream(*qs, flipped, flipped))
    np.testing.assert_allclose(rpy[len(yaw) - 1], [0, 0, yaw[-1]], atol=1e-9)
    roll, pitch, yaw_after = rpy[-1]
    assert abs(pitch) <= math.pi / 2
    np.testing.assert_allclose([abs(roll), yaw_after], [math.pi, yaw[-1]], atol=1e-9)
    back = core.from_rpy(rpy[-1])                 # the same rotation, up to sign
    np.testing.assert_allclose(abs(np.dot(back, flipped)), 1.0, rtol=0, atol=1e-12)


@pytest.mark.parametrize('turns', [2.7, 9.3])
def test_a_real_tumble_through_many_turns_stays_continuous(turns):
    """Small steps never restart: the same RPY as the continuous rule alone."""
    rng = np.random.default_rng(4)
    axis = rng.normal(size=3)
    angles = np.arange(0.0, turns * TWO_PI, 0.04)
    qs = [core.from_axis_angle(axis, a) for a in angles]
    new = both(Settings(), stream(*qs))
    reference = core.continuous_rpy(core.to_rpy(np.array(qs)))
    np.testing.assert_allclose(new, reference, rtol=0, atol=1e-9)
    assert np.abs(np.diff(new, axis=0)).max() < 0.5       # no jump anywhere


def pitched(turns_before, step):
    """Return a tumble about y to 1.5 turns, then one step of `step` rad about y."""
    angles = np.arange(0.0, turns_before * TWO_PI + 1e-9, 0.05)
    return [ry(a) for a in angles] + [ry(angles[-1] + step)], angles[-1]


@pytest.mark.parametrize('path', ['feed', 'feed_many'])
def test_the_threshold_is_more_than_the_angle(path):
    alpha = 1.0
    settings = Settings(rpy_restart_angle=alpha)
    for step, restarts in ((alpha - 1e-9, False), (alpha + 1e-9, True)):
        qs, last = pitched(1.5, step)
        raws = stream(*qs)
        engine = AttitudeEngine(settings)
        if path == 'feed':
            rpy = [engine.feed('orientation', raw, lambda: 0).rpy for raw in raws][-1]
        else:
            rpy = feed_many(engine, 'orientation', raws, [0] * len(raws)).rpy[-1]
        if restarts:        # the principal pitch of Ry(last + step), roll and yaw +-pi
            principal = core.to_rpy(qs[-1])
            assert abs(principal[1]) <= math.pi / 2
            np.testing.assert_allclose([abs(rpy[0]), rpy[1], abs(rpy[2])],
                                       [math.pi, principal[1], math.pi], atol=1e-9)
        else:
            np.testing.assert_allclose(rpy, [0.0, last + step, 0.0], atol=1e-9)


@pytest.mark.parametrize('one_by_one', [True, False])
def test_the_step_is_compared_exactly_at_the_boundary(one_by_one):
    """
    Test a dot of exactly cos(angle / 2): no restart; the next float below it: one.

    Read one by one, the step is decided on the per-sample path; read at the end, in
    the vectorized resolution of the pending outputs.
    """
    alpha = 1.0
    boundary = math.cos(alpha / 2)
    for w, restarts in ((boundary, False), (np.nextafter(boundary, 0.0), True)):
        t = core.AttitudeTracker(rpy_restart_angle=alpha)
        for a in np.arange(0.0, TWO_PI - 0.01, 0.05):          # one turn about y ...
            t.set_attitude(ry(a))
        t.set_attitude([-1.0, 0.0, 0.0, 0.0])                  # ... exactly: pitch 2 pi
        if one_by_one:
            np.testing.assert_allclose(t.rpy, [0.0, TWO_PI, 0.0], atol=1e-12)
        # a step whose dot with the output before is exactly w
        t.set_attitude([-w, 0.0, -math.sqrt(1.0 - w * w), 0.0], assume_unit=True)
        step = 2 * math.acos(w)
        expected = step if restarts else TWO_PI + step
        np.testing.assert_allclose(t.rpy, [0.0, expected, 0.0], atol=1e-12)


def test_a_reset_restarts_on_the_principal_branch_keeping_roll_and_yaw_turns():
    engine = AttitudeEngine(Settings())
    raws = stream(*[core.multiply(core.from_axis_angle([0, 0, 1], a), ry(0.3))
                    for a in np.arange(0.0, 2 * TWO_PI + 1.0, 0.05)])
    last = [engine.feed('orientation', raw, lambda: 0) for raw in raws][-1]
    assert last.rpy[2] > 2 * TWO_PI
    engine.reset()
    out = engine.feed('orientation', conv.encode_quaternion_stamped(0, '', IDENTITY),
                      lambda: 0)
    np.testing.assert_allclose(out.rpy, [0.0, 0.0, 2 * TWO_PI], atol=1e-12)


def test_a_tare_starts_the_rpy_afresh():
    engine = AttitudeEngine(Settings())
    for raw in stream(*[core.from_axis_angle([0, 0, 1], a) for a in np.arange(0, 15, 0.05)]):
        engine.feed('orientation', raw, lambda: 0)
    engine.tare('yaw')
    out = engine.feed('orientation', conv.encode_quaternion_stamped(
        0, '', core.from_axis_angle([0, 0, 1], 14.95)), lambda: 0)
    np.testing.assert_allclose(out.rpy, [0.0, 0.0, 0.0], atol=1e-12)


def test_the_parameter_range():
    for bad in (0.0, -1.0, math.pi + 1e-9, math.nan):
        with pytest.raises(ParameterError, match=r'rpy_restart_angle must be finite and in '
                           r'\(0, 3.14159\]'):
            Settings(rpy_restart_angle=bad)
    assert Settings(rpy_restart_angle=math.pi).rpy_restart_angle == math.pi
    with pytest.raises(core.InvalidInputError):
        core.AttitudeTracker(rpy_restart_angle=0.0)
