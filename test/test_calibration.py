"""
An IMU's numbers from its own recordings: noise, magnetometer and accelerometer calibration.

The estimators on arrays (``quat_tools.calibration``) against closed forms and the peer
library allantools; the commands (``noise``, ``calibrate-magnetometer``,
``calibrate-accelerometer``) through the real console script on bags written by rosbags;
their params files taken by ``attitude_tool --params-file`` (and by the node: the ROS
test at the end); the calibration parameters applied per message and in rows alike.
"""

import json
import math

from bag_factory import STORE
from helpers import tool
import numpy as np
import pytest
from quat_tools import calibration, conversions as conv, sample_data
from quat_tools.batch import feed_many
from quat_tools.engine import AttitudeEngine
from quat_tools.parameters import ParameterError, params_file_values, Settings
from rosbags.rosbag2 import Writer
from scipy.spatial.transform import Rotation

G = 9.80665
# allan_variance_ros PR #24's values (Kalibr's model): gyro, then accelerometer
GYRO_N, GYRO_K = 1.888e-4, 2.557e-6
ACC_N, ACC_K = 2.502e-3, 6.972e-5


def kalibr_samples(seconds, rate, seed, bias=(0.01, -0.02, 0.003)):
    """Return gyro and accelerometer samples (N, 3) of Kalibr's model: white plus a walk."""
    rng = np.random.default_rng(seed)
    n, dt = int(seconds * rate), 1.0 / rate
    gyro = (rng.normal(size=(n, 3)) * GYRO_N / math.sqrt(dt)
            + np.cumsum(rng.normal(size=(n, 3)) * GYRO_K * math.sqrt(dt), axis=0) + bias)
    acc = (rng.normal(size=(n, 3)) * ACC_N / math.sqrt(dt)
           + np.cumsum(rng.normal(size=(n, 3)) * ACC_K * math.sqrt(dt), axis=0)
           + [0.1, 0.2, G])
    return gyro, acc


def write_imu(path, gyro, acc, rate, stamps=None, topic='/imu'):
    n = len(gyro)
    if stamps is None:
        stamps = 10**12 + np.round(np.arange(n) * 1e9 / rate).astype(np.int64)
    values = np.zeros((n, conv.IMU_DOUBLES))
    values[:, 3], values[:, 4] = 1.0, -1.0
    values[:, 13:16], values[:, 25:28] = gyro, acc
    rows = conv.encode_imu_rows(stamps, 'imu_link', values)
    with Writer(path, version=9) as writer:
        conn = writer.add_connection(topic, 'sensor_msgs/msg/Imu', typestore=STORE)
        for t, row in zip(np.asarray(stamps).tolist(), rows):
            writer.write(conn, int(t), row.tobytes())
    return path


def write_field(path, fields, rate=100.0, topic='/magnetic_field'):
    stamps = 10**12 + np.round(np.arange(len(fields)) * 1e9 / rate).astype(np.int64)
    rows = conv.encode_magnetic_field_rows(stamps, 'imu_link', np.asarray(fields))
    with Writer(path, version=9) as writer:
        conn = writer.add_connection(topic, 'sensor_msgs/msg/MagneticField', typestore=STORE)
        for t, row in zip(stamps.tolist(), rows):
            writer.write(conn, t, row.tobytes())
    return path


def one_line(run, *words):
    assert run.returncode == 2 and 'Traceback' not in run.stderr, run.stderr
    (line,) = run.stderr.strip().splitlines()
    for word in words:
        assert word in line, line
    return line


# -- the Allan deviation and the noise fits --------------------------------------------------

def test_the_allan_deviation_is_allantools_oadev_at_the_same_averaging_times():
    import allantools
    gyro, _ = kalibr_samples(600.0, 200.0, seed=1)
    curve = calibration.allan_deviation(gyro, 200.0)
    assert curve.tau[0] == pytest.approx(1 / 200.0) and curve.tau[-1] <= 600.0 / 9 + 1e-9
    for axis in range(3):
        taus, adev, _, ns = allantools.oadev(gyro[:, axis], rate=200.0, data_type='freq',
                                             taus=curve.tau)
        np.testing.assert_array_equal(taus, curve.tau)
        np.testing.assert_allclose(curve.adev[axis], adev, rtol=1e-9)
        np.testing.assert_array_equal(curve.count, ns)
    assert (curve.low < curve.adev).all() and (curve.adev < curve.high).all()


def test_white_noise_reads_its_density_and_a_walk_its_random_walk():
    # one hour at 100 Hz: N to a few percent on every axis; K on the mean over axes (one
    # recording fixes K only to about 20 % per axis: three axes are three draws)
    gyro, acc = kalibr_samples(3600.0, 100.0, seed=7)
    for samples, n, k in ((gyro, GYRO_N, GYRO_K), (acc, ACC_N, ACC_K)):
        curve = calibration.allan_deviation(samples, 100.0)
        fits = [calibration.noise_fit(curve.tau, curve.adev[a], curve.edf) for a in range(3)]
        for f in fits:
            assert f.noise_density == pytest.approx(n, rel=0.05)
        walks = [f.random_walk for f in fits if f.random_walk is not None]
        assert len(walks) >= 2
        assert np.mean(walks) == pytest.approx(k, rel=0.25)


def test_a_term_the_recording_cannot_show_is_missing_with_the_range_it_needs():
    rng = np.random.default_rng(3)
    white = rng.normal(size=(20000, 3)) * 0.01          # pure white noise, 200 s at 100 Hz
    curve = calibration.allan_deviation(white, 100.0)
    fit = calibration.noise_fit(curve.tau, curve.adev[0], curve.edf)
    assert fit.noise_density == pytest.approx(0.01 / math.sqrt(100.0), rel=0.05)
    assert fit.random_walk is None
    assert any('random_walk: no averaging time' in why and 'record longer' in why
               for why in fit.missing)


def test_the_bias_instability_is_the_minimum_over_0_664():
    # a flat curve of known minimum: white noise plus a constant offset changes nothing; a
    # curve with its minimum inside reads it
    tau = np.logspace(-2, 3, 60)
    b = 1e-5
    adev = np.sqrt((1e-4) ** 2 / tau + (2 * math.log(2) / math.pi) * b * b + 1e-12 * tau / 3)
    fit = calibration.noise_fit(tau, adev, np.full(60, 1e4))
    assert fit.bias_instability == pytest.approx(adev.min() / 0.664, rel=1e-3)
    assert fit.noise_density == pytest.approx(1e-4, rel=1e-3)
    assert fit.random_walk == pytest.approx(1e-6, rel=1e-2)


# -- the noise command ----------------------------------------------------------------------

@pytest.fixture(scope='module')
def still_bag(tmp_path_factory):
    gyro, acc = kalibr_samples(1800.0, 100.0, seed=11)
    return write_imu(tmp_path_factory.mktemp('still') / 'bag', gyro, acc, 100.0), gyro, acc


def test_noise_writes_the_figures_kalibr_s_yaml_and_a_params_file(tmp_path, still_bag):
    bag, gyro, acc = still_bag
    out = {k: tmp_path / f'{k}' for k in ('n.json', 'imu.yaml', 'p.yaml', 'allan.png')}
    run = tool('noise', bag, '--json', out['n.json'], '--yaml', out['imu.yaml'], '--params',
               out['p.yaml'], '--plot', out['allan.png'])
    assert run.returncode == 0, run.stderr
    result = json.loads(out['n.json'].read_text())
    for name, n in (('gyro', GYRO_N), ('accel', ACC_N)):
        s = result[name]
        assert set(s) >= {'noise_density', 'random_walk', 'bias_instability', 'mean', 'tau',
                          'adev'}
        assert np.shape(s['adev']) == (3, len(s['tau']))
        assert np.allclose(s['noise_density'], n, rtol=0.05)
    np.testing.assert_allclose(result['gyro']['mean'], gyro.mean(axis=0), atol=1e-4)
    np.testing.assert_allclose(result['accel']['mean'], acc.mean(axis=0), atol=1e-4)
    import yaml
    kalibr = yaml.safe_load(out['imu.yaml'].read_text())
    assert kalibr['rostopic'] == '/imu' and kalibr['update_rate'] == pytest.approx(100.0)
    assert kalibr['gyroscope_noise_density'] == max(result['gyro']['noise_density'])
    assert kalibr['accelerometer_noise_density'] == max(result['accel']['noise_density'])
    assert {'gyroscope_random_walk', 'accelerometer_random_walk'} <= set(kalibr) or \
        '# gyroscope_random_walk: not determined' in out['imu.yaml'].read_text()
    params = params_file_values(out['p.yaml'])
    assert params['gyro_noise_density'] == max(result['gyro']['noise_density'])
    np.testing.assert_allclose(params['gyro_bias'], result['gyro']['mean'])
    assert out['allan.png'].read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    # the params file is one attitude_tool takes as the node does
    process = tool('process', bag, tmp_path / 'out', '--params-file', out['p.yaml'], '-p',
                   'publish_imu:=true')
    assert process.returncode == 0, process.stderr


def test_noise_uses_the_stamps_jitter_and_dropped_samples_but_not_another_rate(tmp_path):
    gyro, acc = kalibr_samples(120.0, 100.0, seed=2)
    n = len(gyro)
    rng = np.random.default_rng(4)
    base = 10**12 + np.arange(n) * 10**7
    jitter = base + rng.integers(-2 * 10**6, 2 * 10**6, n)   # +-20 % of the period
    run = tool('noise', write_imu(tmp_path / 'jitter', gyro, acc, 100.0, jitter), '--json',
               tmp_path / 'j.json')
    assert run.returncode == 0, run.stderr
    rate = json.loads((tmp_path / 'j.json').read_text())['rate_hz']
    assert rate == pytest.approx(100.0, rel=1e-4)
    keep = np.ones(n, dtype=bool)
    keep[rng.choice(np.arange(1, n - 1), 50, replace=False)] = False    # 50 dropped
    run = tool('noise', write_imu(tmp_path / 'dropped', gyro[keep], acc[keep], 100.0,
                                  base[keep]), '--json', tmp_path / 'd.json')
    assert run.returncode == 0, run.stderr
    assert json.loads((tmp_path / 'd.json').read_text())['filled'] == 50
    changed = np.concatenate([base[:n // 2], base[n // 2] + np.arange(n - n // 2) * 5 * 10**6])
    one_line(tool('noise', write_imu(tmp_path / 'rate', gyro, acc, 100.0, changed)),
             'the rate changes')
    back = base.copy()
    back[100] = back[98]
    one_line(tool('noise', write_imu(tmp_path / 'back', gyro, acc, 100.0, back)),
             'the stamps go back or repeat')
    for name in ('jitter', 'dropped'):
        assert (tmp_path / f'{name[0]}.json').exists()


def test_noise_refuses_what_gives_no_figure_in_one_line(tmp_path, still_bag):
    bag = still_bag[0]
    one_line(tool('noise', bag, '--imu-topic', '/nothing'), 'no topic /nothing')
    gyro, acc = kalibr_samples(0.2, 100.0, seed=1)
    out = tmp_path / 'n.json'
    one_line(tool('noise', write_imu(tmp_path / 'short', gyro, acc, 100.0), '--json', out),
             'fewer than 3 averaging times', 'record longer')
    assert not out.exists()
    # NaN and zero samples are skipped and counted
    gyro, acc = kalibr_samples(60.0, 100.0, seed=5)
    gyro[10], acc[20], gyro[30], acc[30] = np.nan, np.inf, 0.0, 0.0
    run = tool('noise', write_imu(tmp_path / 'bad', gyro, acc, 100.0), '--json', out)
    assert run.returncode == 0, run.stderr
    assert json.loads(out.read_text())['skipped'] == {'non_finite': 2, 'zero': 1}


def test_noise_warns_when_the_imu_moved(tmp_path):
    gyro, acc = kalibr_samples(60.0, 100.0, seed=6)
    tilt = Rotation.from_euler('x', np.linspace(0.0, 0.3, len(acc))[:, None])    # 17 deg
    run = tool('noise', write_imu(tmp_path / 'moved', gyro, tilt.apply(acc), 100.0))
    assert run.returncode == 0, run.stderr
    assert 'warning: the IMU moved: the gravity direction' in run.stdout


# -- the magnetometer ----------------------------------------------------------------------

def soft_iron(seed=0):
    """Return (A with det 1, symmetric positive definite; b in tesla) of a distortion."""
    rng = np.random.default_rng(seed)
    r = Rotation.from_euler('xyz', rng.uniform(-0.4, 0.4, 3)).as_matrix()
    scales = rng.uniform(0.7, 1.3, 3)
    a = r @ np.diag(scales / np.prod(scales) ** (1 / 3)) @ r.T
    return a, rng.uniform(-60e-6, 60e-6, 3)


def sphere_points(n, norm, seed=1):
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 3))
    return u / np.linalg.norm(u, axis=1, keepdims=True) * norm


@pytest.mark.parametrize('fit', ['full', 'diagonal', 'sphere'])
def test_a_noise_free_ellipsoid_is_recovered_to_1e6(tmp_path, fit):
    a, b = soft_iron()
    if fit == 'diagonal':
        a = np.diag(np.diag(a)) / np.prod(np.diag(a)) ** (1 / 3)
    if fit == 'sphere':
        a = np.eye(3)
    f = sphere_points(3000, 48e-6)
    readings = f @ np.linalg.inv(a).T + b               # f = A (m - b)
    result = calibration.fit_ellipsoid(readings, fit)
    np.testing.assert_allclose(result.matrix, a, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(result.offset, b, rtol=1e-6, atol=1e-6 * 48e-6)
    assert result.field_norm == pytest.approx(48e-6, rel=1e-6)
    run = tool('calibrate-magnetometer', write_field(tmp_path / 'bag', readings), '--fit', fit,
               '--json', tmp_path / 'm.json', '--params', tmp_path / 'm.yaml', '--plot',
               tmp_path / 'fit.png')
    assert run.returncode == 0, run.stderr
    got = json.loads((tmp_path / 'm.json').read_text())
    assert set(got) >= {'offset', 'matrix', 'field_norm', 'residual_rms', 'coverage',
                        'mag_bias'}
    np.testing.assert_allclose(got['matrix'], a, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(got['offset'], b, atol=1e-6 * 48e-6)
    assert got['mag_bias'] == got['offset'] and got['matlab']['A'] == got['matrix']
    params = params_file_values(tmp_path / 'm.yaml')
    np.testing.assert_allclose(params['magnetometer_matrix'], a.ravel(), atol=1e-6)


def test_readings_of_too_few_directions_are_refused_with_the_measure(tmp_path):
    # a robot that turns on the floor: its field turns about the vertical only
    yaw = np.linspace(0.0, 12 * math.pi, 4000)
    floor = np.stack([30e-6 * np.cos(yaw), 30e-6 * np.sin(yaw), np.full_like(yaw, -35e-6)], 1)
    out = tmp_path / 'm.json'
    line = one_line(tool('calibrate-magnetometer', write_field(tmp_path / 'floor', floor),
                         '--json', out), 'span', 'of the directions', 'needs 0.35')
    assert 'turn the sensor through more directions' in line and not out.exists()
    # a sensor that barely turns (a translation): readings in a cloud, no ellipsoid
    rng = np.random.default_rng(2)
    cloud = np.array([20e-6, 5e-6, -40e-6]) + rng.normal(size=(4000, 3)) * 0.8e-6
    one_line(tool('calibrate-magnetometer', write_field(tmp_path / 'cloud', cloud)),
             'no ellipsoid')
    # the built-in excerpt: its first 90 s turn about one axis mostly
    bag = sample_data.write_bag(tmp_path / 'excerpt')
    one_line(tool('calibrate-magnetometer', bag), 'of the directions')


# -- the accelerometer ---------------------------------------------------------------------

def rest_recording(poses, matrix, offset, rate=100.0, hold=3.0, move=1.0, seed=3):
    """Return gyro, acc (N, 3): the IMU held still in each pose, turned between them."""
    rng = np.random.default_rng(seed)
    inverse = np.linalg.inv(matrix)
    gyro, acc = [], []
    for k, up in enumerate(poses):
        f = np.asarray(up, dtype=float)
        f = f / np.linalg.norm(f) * G
        n = int(hold * rate)
        acc.append(np.tile(inverse @ f + offset, (n, 1)) + rng.normal(size=(n, 3)) * 0.002)
        gyro.append(rng.normal(size=(n, 3)) * 0.001)
        if k + 1 < len(poses):                         # turning: large rates, accelerations
            m = int(move * rate)
            acc.append(rng.normal(size=(m, 3)) * 3.0 + inverse @ f)
            gyro.append(rng.normal(size=(m, 3)) * 0.2 + 1.0)
    return np.concatenate(gyro), np.concatenate(acc)


SIX = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]


@pytest.mark.parametrize('poses', [6, 12])
def test_six_and_twelve_poses_are_recovered_to_1e3(tmp_path, poses):
    offset = np.array([0.08, -0.12, 0.2])
    if poses == 6:
        matrix = np.diag([1.02, 0.97, 1.01])
        directions = SIX
    else:
        r = Rotation.from_euler('xyz', [0.02, -0.01, 0.015]).as_matrix()
        matrix = r @ np.diag([1.02, 0.97, 1.01]) @ r.T
        directions = SIX + Rotation.from_euler('xyz', [[0.7, 0.5, 0], [-0.6, 0.8, 0],
                                                       [2.2, -0.4, 0], [0.3, 2.5, 0],
                                                       [-2.0, 1.0, 0], [1.0, -2.3, 0]]
                                               ).apply([0, 0, 1]).tolist()
    gyro, acc = rest_recording(directions, matrix, offset)
    bag = write_imu(tmp_path / 'bag', gyro, acc, 100.0)
    run = tool('calibrate-accelerometer', bag, '--json', tmp_path / 'a.json', '--params',
               tmp_path / 'a.yaml')
    assert run.returncode == 0, run.stderr
    got = json.loads((tmp_path / 'a.json').read_text())
    assert got['rests'] == poses and got['fit'] == ('diagonal' if poses == 6 else 'full')
    np.testing.assert_allclose(got['offset'], offset, atol=1e-3)
    np.testing.assert_allclose(got['matrix'], matrix, atol=1e-3)
    params = params_file_values(tmp_path / 'a.yaml')
    np.testing.assert_allclose(params['accel_offset'], got['offset'])


def test_five_poses_are_refused_with_the_count(tmp_path):
    gyro, acc = rest_recording(SIX[:5], np.eye(3), np.zeros(3))
    out = tmp_path / 'a.json'
    one_line(tool('calibrate-accelerometer', write_imu(tmp_path / 'bag', gyro, acc, 100.0),
                  '--json', out), '5 distinct rests found', 'needs 6')
    assert not out.exists()


# -- the parameters applied, per message and in rows -----------------------------------------

def imu_raw(stamp, gyro, acc):
    values = [0.0, 0.0, 0.0, 1.0, -1.0] + [0.0] * 8 + list(gyro) + [1e-4] + [0.0] * 8 + \
        list(acc) + [1e-3] + [0.0] * 8
    return conv.encode_imu(stamp, 'imu_link', values)


def test_the_calibrations_apply_in_the_sensor_frame_per_message_and_in_rows():
    a, b = soft_iron(4)
    accel_m = np.diag([1.02, 0.97, 1.01])
    accel_o = np.array([0.05, -0.1, 0.2])
    settings = Settings(imu_mode='fused', use_magnetometer=True, publish_imu=True,
                        magnetometer_offset=b.tolist(), magnetometer_matrix=a.ravel().tolist(),
                        accel_offset=accel_o.tolist(), accel_matrix=accel_m.ravel().tolist(),
                        mounting_rotation=[0.5, 0.5, -0.5, 0.5])
    data = sample_data.load()
    n = 1500
    stamps = sample_data.stamps_ns(data)[:n]
    truth_field = data['imu_mag'][:n] * 1e-6
    truth_acc = data['imu_acc'][:n]
    field = truth_field @ np.linalg.inv(a).T + b          # what the distorted sensor reads
    acc = truth_acc @ np.linalg.inv(accel_m).T + accel_o
    names, raws, times = [], [], []
    for k in range(n):
        names += ['imu', 'magnetic_field']
        raws += [imu_raw(int(stamps[k]), data['imu_gyr'][k], acc[k]),
                 bytes(conv.encode_magnetic_field_rows([stamps[k]], 'imu_link', [field[k]])[0])]
        times += [int(stamps[k])] * 2
    one, many = AttitudeEngine(settings), AttitudeEngine(settings)
    live = []
    for name, raw, t in zip(names, raws, times):
        o = one.feed(name, raw, lambda t=t: t)
        if o is not None:
            live.append(o.attitude)
    batch = feed_many(many, names, raws, times)
    np.testing.assert_allclose(batch.attitude, live, rtol=0, atol=1e-12)
    # the oracle: the same run of the undistorted readings without the calibrations
    plain = Settings(imu_mode='fused', use_magnetometer=True, publish_imu=True,
                     mounting_rotation=[0.5, 0.5, -0.5, 0.5])
    engine, clean = AttitudeEngine(plain), []
    for k in range(n):
        clean.append(engine.feed('imu', imu_raw(int(stamps[k]), data['imu_gyr'][k],
                                                truth_acc[k]), lambda: 0).attitude)
        engine.feed('magnetic_field', bytes(conv.encode_magnetic_field_rows(
            [stamps[k]], 'imu_link', [truth_field[k]])[0]), lambda: 0)
    np.testing.assert_allclose(batch.attitude, clean, rtol=0, atol=1e-9)


def test_the_calibration_parameters_are_refused_where_they_make_no_calibration():
    with pytest.raises(ParameterError, match='positive determinant'):
        Settings(magnetometer_matrix=[1.0, 0, 0, 0, 1.0, 0, 0, 0, -1.0])     # a reflection
    with pytest.raises(ParameterError, match='positive determinant'):
        Settings(accel_matrix=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 0.0])             # singular
    with pytest.raises(ParameterError, match='in \\[-1, 1\\]'):
        Settings(magnetometer_offset=[2.0, 0.0, 0.0])
    Settings(magnetometer_offset=[1.0, -1.0, 0.0])                           # the boundary
    with pytest.raises(ParameterError, match='in \\[0, 1\\]'):
        Settings(gyro_bias_random_walk=-1e-9)


def test_a_params_file_takes_the_node_s_entries_only(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text('/**:\n  ros__parameters:\n    gyro_bias: [0.1, 0.2, 0.3]\n'
                 'other_node:\n  ros__parameters:\n    gyro_bias: [9.0, 9.0, 9.0]\n'
                 '/robot/attitude_node:\n  ros__parameters:\n    publish_imu: true\n')
    assert params_file_values(f) == {'gyro_bias': (0.1, 0.2, 0.3), 'publish_imu': True}
    f.write_text('other_node:\n  ros__parameters:\n    publish_imu: true\n')
    with pytest.raises(ParameterError, match='no entry for attitude_node'):
        params_file_values(f)
    f.write_text('/**: [not, a, mapping')
    with pytest.raises(ParameterError, match='not a params file'):
        params_file_values(f)
    with pytest.raises(ParameterError, match='cannot read'):
        params_file_values(tmp_path / 'missing.yaml')
    run = tool('info', '--help')
    assert run.returncode == 0


@pytest.mark.ros
def test_the_node_takes_the_params_files_the_commands_write(tmp_path, start_node, still_bag):
    # noise's and calibrate-magnetometer's files, as written, through --ros-args
    a, b = soft_iron(5)
    readings = sphere_points(2000, 48e-6) @ np.linalg.inv(a).T + b
    run = tool('calibrate-magnetometer', write_field(tmp_path / 'mag', readings), '--params',
               tmp_path / 'mag.yaml')
    assert run.returncode == 0, run.stderr
    run = tool('noise', still_bag[0], '--params', tmp_path / 'noise.yaml')
    assert run.returncode == 0, run.stderr
    node = start_node(extra_args=['--params-file', str(tmp_path / 'noise.yaml'),
                                  '--params-file', str(tmp_path / 'mag.yaml')])
    assert 'invalid' not in node.log
    assert node.stop() == 0
