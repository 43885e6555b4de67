"""
Sensor frames and calibration through the engine.

The definitions of README's "Sensor frames" with their closed forms and against scipy;
the batch path with the same frames is in test_batch.py.
"""

import math

from bag_factory import imu as bag_imu, matrix as bag_matrix, STORE
import numpy as np
import pytest
from quat_tools import conversions as conv, core
from quat_tools.engine import AttitudeEngine, Rejected
from quat_tools.frames import GyroCapture
from quat_tools.parameters import ParameterError, Settings
from scipy.spatial.transform import Rotation

SEC = 10**9
PI = math.pi
NED = {'input_convention': 'ned_frd'}


def orientation(q, ns=SEC):
    return conv.encode_quaternion_stamped(ns, '', q)


def imu(ns, omega):
    return bytes(STORE.serialize_cdr(bag_imu(ns, omega), 'sensor_msgs/msg/Imu'))


def feed(engine, name, raws, times=None):
    """Feed raws one by one; return the outputs."""
    times = times or [SEC] * len(raws)
    return [engine.feed(name, raw, lambda t=t: t) for raw, t in zip(raws, times)]


def same_rotation(q, expected, atol=1e-12):
    q, expected = np.asarray(q), np.asarray(expected)
    assert min(np.abs(q - expected).max(), np.abs(q + expected).max()) < atol, (q, expected)


def rates(omega, seconds, hz=100, t0=SEC):
    """IMU messages of a constant rate: (raws, stamps)."""
    stamps = [t0 + k * SEC // hz for k in range(int(seconds * hz) + 1)]
    return [imu(t, omega) for t in stamps], stamps


# -- input_convention ned_frd --------------------------------------------------------------

def test_nose_north_level_is_yaw_plus_90_in_enu():
    (out,) = feed(AttitudeEngine(Settings(**NED)), 'orientation', [orientation([1, 0, 0, 0])])
    same_rotation(out.attitude, core.from_rpy([0.0, 0.0, PI / 2]))
    np.testing.assert_allclose(out.rpy, [0.0, 0.0, PI / 2], atol=1e-12)


def test_nose_east_is_ned_yaw_90_and_enu_yaw_0():
    ned_east = core.from_rpy([0.0, 0.0, PI / 2])         # yaw 90 deg in NED: east
    (out,) = feed(AttitudeEngine(Settings(**NED)), 'orientation', [orientation(ned_east)])
    same_rotation(out.attitude, [1, 0, 0, 0])


def test_a_positive_frd_yaw_rate_decreases_the_enu_yaw():
    raws, stamps = rates([0.0, 0.0, 0.1], 1.0)
    out = feed(AttitudeEngine(Settings(**NED)), 'imu', raws, stamps)
    np.testing.assert_allclose(out[-1].rpy, [0.0, 0.0, -0.1], atol=1e-12)


def test_the_conventions_against_scipy():
    rng = np.random.default_rng(13)
    r_en = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]])   # NED -> ENU
    d = np.diag([1.0, -1.0, -1.0])                          # FLU <-> FRD
    for q in core.from_axis_angle(rng.normal(size=(20, 3)), rng.uniform(0, 6, 20)):
        (out,) = feed(AttitudeEngine(Settings(**NED)), 'orientation', [orientation(q)])
        expected = r_en @ Rotation.from_quat(q[[1, 2, 3, 0]]).as_matrix() @ d
        np.testing.assert_allclose(core.to_matrix(out.attitude), expected, atol=1e-12)


def test_body_vectors_are_converted_frd_to_flu():
    engine = AttitudeEngine(Settings(**NED, vector_timing='latest'))     # no attitude yet
    out = engine.feed('vector', conv.encode_vector3_stamped(SEC, '', [1.0, 2.0, 3.0]),
                      lambda: SEC)
    np.testing.assert_allclose(out.vector, [1.0, -2.0, -3.0], atol=1e-15)


# -- mounting_rotation ---------------------------------------------------------------------

Z90 = core.from_axis_angle([0, 0, 1], PI / 2)


def test_a_mounted_sensor_orientation_gives_the_body_attitude():
    engine = AttitudeEngine(Settings(mounting_rotation=Z90.tolist()))
    # the sensor, turned 90 deg about z in the body, reads 90 deg: the body is level
    (out,) = feed(engine, 'orientation', [orientation(Z90)])
    same_rotation(out.attitude, [1, 0, 0, 0])


def test_a_mounted_gyro_rate_turns_the_body_about_the_rotated_axis():
    engine = AttitudeEngine(Settings(mounting_rotation=Z90.tolist()))
    raws, stamps = rates([0.5, 0.0, 0.0], 1.0)             # about the sensor's x
    out = feed(engine, 'imu', raws, stamps)
    same_rotation(out[-1].attitude, core.from_axis_angle([0, 1, 0], 0.5))  # body y


def test_mounting_leaves_base_frame_increments_alone():
    dq = core.from_axis_angle([0.3, 0.2, 1.0], 0.4)
    raws = [orientation(dq, SEC + k) for k in range(5)]
    mounted = feed(AttitudeEngine(Settings(mounting_rotation=Z90.tolist(),
                                           increment_frame='base')), 'increment', raws)
    plain = feed(AttitudeEngine(Settings(increment_frame='base')), 'increment', raws)
    np.testing.assert_allclose([o.attitude for o in mounted], [o.attitude for o in plain],
                               atol=1e-15)


def test_body_increments_are_conjugated_into_the_body():
    dq = core.from_axis_angle([1.0, 0.0, 0.0], 0.3)
    (out,) = feed(AttitudeEngine(Settings(mounting_rotation=Z90.tolist())), 'increment',
                  [orientation(dq)])
    same_rotation(out.attitude, core.from_axis_angle([0, 1, 0], 0.3))


def test_convention_then_mounting_composed_against_scipy():
    rng = np.random.default_rng(14)
    mount = core.from_axis_angle(rng.normal(size=3), 1.1)
    engine = AttitudeEngine(Settings(mounting_rotation=mount.tolist(), **NED))
    r_en = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]])
    d = np.diag([1.0, -1.0, -1.0])
    r_bs = core.to_matrix(mount)
    for q in core.from_axis_angle(rng.normal(size=(10, 3)), rng.uniform(0, 6, 10)):
        (out,) = feed(engine, 'orientation', [orientation(q)])
        expected = r_en @ core.to_matrix(q) @ d @ r_bs.T
        np.testing.assert_allclose(core.to_matrix(out.attitude), expected, atol=1e-12)
    # a matrix and an Imu orientation are orientations too
    q = core.from_axis_angle([0.1, 0.7, 0.2], 2.0)
    raw = bytes(STORE.serialize_cdr(bag_matrix(core.to_matrix(q).ravel()),
                                    'std_msgs/msg/Float64MultiArray'))
    out = engine.feed('rotation_matrix', raw, lambda: 5 * SEC)
    np.testing.assert_allclose(core.to_matrix(out.attitude),
                               r_en @ core.to_matrix(q) @ d @ r_bs.T, atol=1e-12)


# -- gyro_bias and its capture -------------------------------------------------------------

def test_a_bias_of_0_01_rad_s_is_removed_over_60_s_of_rest():
    raws, stamps = rates([0.0, 0.0, 0.01], 60.0)
    with_bias = feed(AttitudeEngine(Settings(gyro_bias=[0.0, 0.0, 0.01])), 'imu', raws,
                     stamps)
    without = feed(AttitudeEngine(Settings()), 'imu', raws, stamps)
    assert abs(with_bias[-1].rpy[2]) < 1e-6
    assert without[-1].rpy[2] == pytest.approx(0.6, abs=1e-9)


def test_the_bias_is_in_the_sensor_frame_of_the_convention():
    raws, stamps = rates([0.0, 0.0, 0.02], 10.0)              # FRD: a bias about down
    out = feed(AttitudeEngine(Settings(gyro_bias=[0.0, 0.0, 0.02], **NED)), 'imu', raws,
               stamps)
    np.testing.assert_allclose(out[-1].rpy, [0.0, 0.0, 0.0], atol=1e-9)      # unmoved
    moved = feed(AttitudeEngine(Settings(**NED)), 'imu', raws, stamps)
    np.testing.assert_allclose(moved[-1].rpy, [0.0, 0.0, -0.2], atol=1e-9)


def test_a_capture_at_rest_gives_the_mean_and_a_moving_sensor_fails():
    rng = np.random.default_rng(15)
    capture = GyroCapture(2.0, 0.02)
    result = None
    for k in range(250):
        result = capture.add(SEC + k * SEC // 100, [0.01, -0.02, 0.005] + 1e-3 *
                             rng.normal(size=3))
        if result is not None:
            break
    bias, message = result
    assert k == 200                                         # 2.0 s of stamps
    np.testing.assert_allclose(bias, [0.01, -0.02, 0.005], atol=5e-4)
    assert 'mean of 201 samples' in message
    moving = GyroCapture(1.0, 0.02)
    for k in range(101):
        result = moving.add(SEC + k * SEC // 100, [0.0, 0.0, 0.5 * math.sin(k / 10)])
    assert result[0] is None and 'the sensor moved' in result[1]


def test_a_capture_through_the_engine_sees_the_raw_rates_and_integration_goes_on():
    engine = AttitudeEngine(Settings(gyro_bias=[0.0, 0.0, 0.001]))
    engine.start_capture(1.0, 0.02)
    raws, stamps = rates([0.0, 0.0, 0.01], 1.5)
    out = feed(engine, 'imu', raws, stamps)
    bias, _ = engine.take_capture_result()
    np.testing.assert_allclose(bias, [0.0, 0.0, 0.01], atol=1e-15)
    assert engine.capture is None and engine.take_capture_result() is None
    np.testing.assert_allclose(out[-1].rpy[2], 0.009 * 1.5, atol=1e-9)   # the old bias


# -- tare ----------------------------------------------------------------------------------

def test_tare_yaw_keeps_roll_and_pitch_then_motion_continues_from_it():
    engine = AttitudeEngine(Settings())
    feed(engine, 'orientation', [orientation(core.from_rpy([0.2, -0.3, 1.4]))])
    _, now = engine.tare('yaw')
    np.testing.assert_allclose(core.to_rpy(now), [0.2, -0.3, 0.0], atol=1e-12)
    # the next orientation is tared too, and so is a body increment from it
    later = core.from_rpy([0.2, -0.3, 1.9])
    (out,) = feed(engine, 'orientation', [orientation(later, 2 * SEC)])
    np.testing.assert_allclose(out.rpy, [0.2, -0.3, 0.5], atol=1e-12)
    dq = core.from_axis_angle([0, 0, 1], 0.1)
    (out,) = feed(engine, 'increment', [orientation(dq, 3 * SEC)])
    same_rotation(out.attitude, core.multiply(core.from_rpy([0.2, -0.3, 0.5]), dq))


def test_tare_full_makes_the_output_the_identity_and_reset_clears_it():
    start = core.from_axis_angle([1, 0, 0], 0.5)
    engine = AttitudeEngine(Settings(initial_attitude=start.tolist()))
    q = core.from_rpy([0.7, 0.1, -2.0])
    feed(engine, 'orientation', [orientation(q)])
    engine.tare('full')
    (out,) = feed(engine, 'orientation', [orientation(q, 2 * SEC)])
    same_rotation(out.attitude, [1, 0, 0, 0])
    np.testing.assert_allclose(out.rpy, [0, 0, 0], atol=1e-12)
    engine.reset()
    assert engine.tare_quaternion == (1.0, 0.0, 0.0, 0.0)
    same_rotation(engine.attitude, start)
    (out,) = feed(engine, 'orientation', [orientation(q, 3 * SEC)])
    same_rotation(out.attitude, q)


# -- both paths and the parameters ---------------------------------------------------------

@pytest.mark.parametrize('values, match', [
    ({'mounting_rotation': [0, 0, 0, 0]}, 'mounting_rotation must be 4 finite numbers, not'),
    ({'mounting_rotation': [1, 0, 0]}, 'mounting_rotation must be a list of 4 numbers'),
    ({'gyro_bias': [0.0, math.nan, 0.0]}, 'gyro_bias must be 3 finite numbers'),
    ({'gyro_bias': [0.0, 0.0]}, 'gyro_bias must be a list of 3 numbers'),
    ({'bias_capture_duration': -1.0}, 'bias_capture_duration must be finite and in'),
    ({'input_convention': 'nwu'}, 'input_convention must be one of'),
])
def test_invalid_frame_parameters_are_refused(values, match):
    with pytest.raises(ParameterError, match=match):
        Settings(**values)


def test_a_rejected_input_is_not_converted():
    engine = AttitudeEngine(Settings(**NED))
    with pytest.raises(Rejected) as err:
        engine.feed('orientation', orientation([0, 0, 0, 0]), lambda: SEC)
    assert err.value.reason == 'zero_norm'


@pytest.mark.parametrize('increment_frame', ['body', 'base'])
def test_one_message_and_arrays_convert_to_the_same_bits(increment_frame):
    from quat_tools.frames import Frames
    frames = Frames(Settings(input_convention='ned_frd', increment_frame=increment_frame,
                             mounting_rotation=[0.5, 0.5, -0.5, 0.3],
                             gyro_bias=[0.1, 0.0, 0.2]), tare=Z90.tolist())
    rng = np.random.default_rng(17)
    for effect, values in (('attitude', rng.normal(size=(50, 4))),
                           ('increment', rng.normal(size=(50, 4))),
                           ('rate', rng.normal(size=(50, 3))),
                           ('vector', rng.normal(size=(50, 3)))):
        rows = frames.convert(effect, values)
        one = [frames.convert_one(effect, tuple(v)) for v in values.tolist()]
        np.testing.assert_array_equal(rows, one)


def test_a_capture_takes_accepted_rates_only():
    engine = AttitudeEngine(Settings())
    engine.start_capture(0.1, 0.02)
    raws, stamps = rates([0.0, 0.0, 0.01], 0.2)
    # a repeated stamp (bad_dt) with a wild rate: rejected, so not part of the capture
    raws.insert(5, imu(stamps[4], [0.0, 0.0, 50.0]))
    stamps.insert(5, stamps[4])
    for raw, t in zip(raws, stamps):
        try:
            engine.feed('imu', raw, lambda t=t: t)
        except Rejected as rejection:
            assert rejection.reason == 'bad_dt'
        if engine.capture_result is not None:
            break
    bias, message = engine.take_capture_result()
    np.testing.assert_allclose(bias, [0.0, 0.0, 0.01], atol=1e-15)
    assert 'mean of 11 samples' in message
