"""Numbers over long runs: 10^7 gyro integrations and 10^7 composed increments."""

import numpy as np
import pytest
from quat_tools import core

N = 10**7
AXIS = np.array([0.36, -0.48, 0.8])          # unit
RATE = 3.0                                   # rad/s
DT = 1e-4                                    # 1000 s of 10 kHz gyro: ~477 turns


def angle_between(p, q):
    """Return the rotation angle from q to p, insensitive to the sign of either."""
    d = abs(float(np.dot(p, q)))
    return 2.0 * np.arccos(min(1.0, d)) if d < 1.0 - 1e-12 else 2.0 * np.linalg.norm(
        core.multiply(core.conjugate(q), p)[1:])


@pytest.mark.parametrize('frame', ['body', 'base'])
def test_ten_million_gyro_integrations_stay_unit_and_on_the_closed_form(frame):
    t = core.AttitudeTracker(frame)
    omega = (AXIS * RATE).tolist()
    integrate = t.integrate_angular_velocity
    worst_norm = 0.0
    for k in range(N):
        q = integrate(omega, DT)
        if k % 1_000_000 == 0:
            worst_norm = max(worst_norm, abs(np.linalg.norm(q) - 1.0))
    q = t.attitude
    worst_norm = max(worst_norm, abs(np.linalg.norm(q) - 1.0))
    assert worst_norm < 1e-12
    assert angle_between(q, core.from_axis_angle(AXIS, RATE * DT * N)) < 1e-8


def test_ten_million_composed_increments_core_and_tracker():
    step = core.from_axis_angle(AXIS, RATE * DT)
    expected = core.from_axis_angle(AXIS, RATE * DT * N)
    out = core.compose(np.broadcast_to(step, (N, 4)))
    assert np.abs(np.linalg.norm(out[::100_000], axis=1) - 1.0).max() < 1e-12
    assert abs(np.linalg.norm(out[-1]) - 1.0) < 1e-12
    assert angle_between(out[-1], expected) < 1e-8
    t = core.AttitudeTracker()
    apply = t.apply_increment
    dq = step.tolist()
    for _ in range(N):
        apply(dq)
    assert abs(np.linalg.norm(t.attitude) - 1.0) < 1e-12
    assert angle_between(t.attitude, expected) < 1e-8
    # the stream is continuous all the way: the tracker and compose agree in sign too
    np.testing.assert_allclose(t.attitude, out[-1], atol=1e-8)
