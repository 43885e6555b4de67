"""
The attitude's covariance (attitude_imu's orientation_covariance), propagated.

A Monte Carlo of gyro noise and bias against the published variance; an input's covariance
rotated into the output's base; positive definite and never zero; the fused model; the
node's path (feed + OutputPolicy) against process's (feed_many) throughout.
"""

import math
import warnings

from bag_factory import orientation_msg, STORE
import numpy as np
import pytest
from quat_tools import conversions as conv, core
from quat_tools.batch import feed_many
from quat_tools.covariance import (FLOOR, FUSED_HEADING, FUSED_INCLINATION,
                                   FUSED_INCLINATION_RATE, FUSED_RATE_TAU)
from quat_tools.engine import AttitudeEngine, Rejected
from quat_tools.parameters import Settings
from scipy.spatial.transform import Rotation

SEC = 10**9


def imu_raw(stamp, gyro, acc=(0.0, 0.0, 9.80665), q=(1.0, 0.0, 0.0, 0.0), cov=None):
    w, x, y, z = q
    ocov = list(cov) if cov is not None else [0.0] * 9
    values = [x, y, z, w] + ocov + list(gyro) + [0.0] * 9 + list(acc) + [0.0] * 9
    return conv.encode_imu(stamp, 'imu_link', values)


def covariances_one_by_one(settings, names, raws, times):
    engine = AttitudeEngine(settings)
    out = []
    for name, raw, t in zip(names, raws, times):
        try:
            o = engine.feed(name, raw, lambda t=t: t)
        except Rejected:
            continue
        if o is not None and o.vector is None:
            out.append(o.covariance)
    return np.array(out)


def covariances_in_rows(settings, names, raws, times):
    batch = feed_many(AttitudeEngine(settings), names, raws, times)
    return batch.covariance[~batch.is_vector]


def test_the_published_yaw_variance_is_the_monte_carlo_one_at_1_10_and_100_s():
    """sigma_g^2 t + sigma_b^2 t^2: 500 runs of a static gyro with noise and a bias."""
    sigma_g, sigma_b, hz = 0.002, 0.0005, 20
    settings = Settings(publish_imu=True, gyro_noise_density=sigma_g,
                        gyro_bias_stddev=sigma_b)
    n = 100 * hz
    stamps = [SEC + k * SEC // hz for k in range(n + 1)]
    rng = np.random.default_rng(2026)
    checks = {1: hz, 10: 10 * hz, 100: 100 * hz}
    yaws = {t: [] for t in checks}
    published = None
    for run in range(500):
        bias = rng.normal(0.0, sigma_b, 3)
        rates = bias + rng.normal(0.0, sigma_g * math.sqrt(hz), (n + 1, 3))
        raws = [imu_raw(t, w) for t, w in zip(stamps, rates.tolist())]
        batch = feed_many(AttitudeEngine(settings), ['imu'] * len(raws), raws, stamps)
        for t, k in checks.items():
            yaws[t].append(batch.rpy[k, 2])
        if published is None:
            published = {t: batch.covariance[k, 8] for t, k in checks.items()}
            one = covariances_one_by_one(settings, ['imu'] * len(raws), raws, stamps)
            np.testing.assert_allclose(one, batch.covariance, rtol=1e-12, atol=1e-18)
    for t in checks:
        model = sigma_g ** 2 * t + sigma_b ** 2 * t * t + FLOOR
        assert published[t] == pytest.approx(model, rel=1e-3)     # R stays about I
        assert published[t] == pytest.approx(np.var(yaws[t]), rel=0.10), t


NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


@pytest.mark.parametrize('kind', ['PoseWithCovarianceStamped', 'Odometry'])
@pytest.mark.parametrize('convention', ['enu_flu', 'ned_frd'])
def test_a_pose_covariances_rotation_block_comes_out_as_l_c_lt(kind, convention):
    """The input's base turned into the output's (the mounting leaves it alone)."""
    rng = np.random.default_rng(4)
    a = rng.normal(size=(3, 3))
    block = a @ a.T * 1e-3 + np.eye(3) * 1e-4
    raws = []
    for k in range(40):
        msg = orientation_msg(kind, core.normalize(rng.normal(size=4)), SEC + k, seed=k)
        cov = np.array(msg.pose.covariance).reshape(6, 6)
        cov[3:, 3:] = block
        msg.pose.covariance = cov.ravel()
        raws.append(bytes(STORE.serialize_cdr(msg, type(msg).__msgtype__)))
    l_matrix = NED if convention == 'ned_frd' else np.eye(3)
    expected = (l_matrix @ block @ l_matrix.T + FLOOR * np.eye(3)).ravel()
    for mounting in ([1.0, 0.0, 0.0, 0.0], [0.5, 0.5, -0.5, 0.5]):
        settings = Settings(publish_imu=True, orientation_type=kind,
                            input_convention=convention, mounting_rotation=mounting)
        for get in (covariances_one_by_one, covariances_in_rows):
            got = get(settings, ['orientation'] * 40, raws, [0] * 40)
            assert len(got) == 40
            np.testing.assert_allclose(got, np.tile(expected, (40, 1)), rtol=0, atol=1e-12)


def test_a_zero_covariance_is_unknown_and_orientation_stddev_stands_in():
    msg = orientation_msg('PoseWithCovarianceStamped', [1.0, 0, 0, 0], SEC)
    msg.pose.covariance = np.zeros(36)
    raw = bytes(STORE.serialize_cdr(msg, type(msg).__msgtype__))
    settings = Settings(publish_imu=True, orientation_type='PoseWithCovarianceStamped',
                        orientation_stddev=0.03)
    (got,) = covariances_one_by_one(settings, ['orientation'], [raw], [0])
    np.testing.assert_allclose(got, np.diag([0.03 ** 2 + FLOOR] * 3).ravel(), atol=1e-18)


def test_an_imu_orientation_covariance_is_taken_in_imu_mode_orientation():
    c = np.diag([1e-4, 2e-4, 3e-4])
    c[0, 1] = c[1, 0] = 5e-5
    raws = [imu_raw(SEC + k * 10**7, (0, 0, 0), cov=c.ravel()) for k in range(30)]
    settings = Settings(publish_imu=True, imu_mode='orientation', input_convention='ned_frd')
    for get in (covariances_one_by_one, covariances_in_rows):
        got = get(settings, ['imu'] * 30, raws, [0] * 30)
        np.testing.assert_allclose(got[-1], (NED @ c @ NED.T + FLOOR * np.eye(3)).ravel(),
                                   atol=1e-15)


def test_every_covariance_is_symmetric_positive_definite_and_never_zero():
    """Mixed inputs, turning, resets: the node's path and the rows alike."""
    rng = np.random.default_rng(7)
    names, raws, times = [], [], []
    t = SEC
    for k in range(600):
        t += 5_000_000
        if k % 97 == 50:
            names.append('orientation')
            raws.append(conv.encode_quaternion_stamped(t, '', tuple(core.normalize(
                rng.normal(size=4)).tolist())))
        elif k % 31 == 7:
            names.append('increment')
            raws.append(conv.encode_quaternion_stamped(t, '', tuple(core.from_axis_angle(
                rng.normal(size=3), 0.05).tolist())))
        else:
            names.append('imu')
            raws.append(imu_raw(t if k != 300 else t - 5 * SEC, rng.normal(0, 2, 3)))
        times.append(t)
    settings = Settings(publish_imu=True)
    one = covariances_one_by_one(settings, names, raws, times)
    rows = covariances_in_rows(settings, names, raws, times)
    np.testing.assert_allclose(one, rows, rtol=1e-12, atol=1e-18)
    for c in one.reshape(-1, 3, 3):
        np.testing.assert_allclose(c, c.T, atol=1e-18)
        assert np.linalg.eigvalsh(c).min() > 0.0


@pytest.mark.parametrize('magnetometer', [False, True])
def test_the_fused_model(magnetometer):
    stamps = [SEC + k * 10**7 for k in range(1001)]
    raws = [imu_raw(t, (0.0, 0.0, 0.0)) for t in stamps]
    names = ['imu'] * len(raws)
    settings = Settings(publish_imu=True, imu_mode='fused', use_magnetometer=magnetometer,
                        gyro_noise_density=0.001, gyro_bias_stddev=0.002)
    one = covariances_one_by_one(settings, names, raws, stamps)
    rows = covariances_in_rows(settings, names, raws, stamps)
    np.testing.assert_allclose(one, rows, rtol=1e-12, atol=1e-18)
    incl = FUSED_INCLINATION ** 2 + FLOOR
    t = 10.0
    heading = (FUSED_HEADING ** 2 if magnetometer else 0.001 ** 2 * t + 0.002 ** 2 * t * t) \
        + FLOOR
    np.testing.assert_allclose(one[-1], np.diag([incl, incl, heading]).ravel(), rtol=1e-12)


def test_the_fused_inclination_grows_with_the_rotation_rate_on_both_paths():
    # a level body turning about z at 2 rad/s for 30 s, jittered stamps: the inclination
    # variance is FUSED_INCLINATION^2 + (FUSED_INCLINATION_RATE * y)^2, y the rate norm's
    # low-pass over FUSED_RATE_TAU (10 time constants: y = 2 to exp(-10)); at rest, the floor
    rng = np.random.default_rng(8)
    steps = rng.integers(5_000_000, 15_000_001, 3000)
    stamps = (SEC + np.concatenate([[0], np.cumsum(steps)])).tolist()
    rate = [2.0 if t - stamps[0] < 30 * SEC else 0.0 for t in stamps]
    raws = [imu_raw(t, (0.0, 0.0, w)) for t, w in zip(stamps, rate)]
    settings = Settings(publish_imu=True, imu_mode='fused')
    one = covariances_one_by_one(settings, ['imu'] * len(raws), raws, stamps)
    rows = covariances_in_rows(settings, ['imu'] * len(raws), raws, stamps)
    np.testing.assert_allclose(one, rows, rtol=1e-12, atol=1e-18)
    turning = int(np.searchsorted(stamps, stamps[0] + 30 * SEC)) - 1
    want = FUSED_INCLINATION ** 2 + (FUSED_INCLINATION_RATE * 2.0) ** 2 + FLOOR
    assert one[turning, 0] == pytest.approx(want, rel=1e-4) and one[turning, 4] == one[
        turning, 0]
    # after it stops: the low-pass decays with its time constant from the first still row
    still = stamps[turning + 1:]
    y = 2.0 * np.exp(-(np.array(still) - stamps[turning]) * 1e-9 / FUSED_RATE_TAU)
    np.testing.assert_allclose(one[turning + 1:, 0], FUSED_INCLINATION ** 2 + (
        FUSED_INCLINATION_RATE * y) ** 2 + FLOOR, rtol=1e-9)


@pytest.mark.parametrize('rate', [1e6, 1e60, 1e140])
def test_the_fused_inclination_of_an_absurd_rate_is_a_half_turn_on_both_paths(rate):
    # the inclination's 1 sigma is at most pi (no angle error is more), and a rate the
    # filter still accepts gives that bound, not an overflow to inf (a drawn mangled bag
    # once made it warn and publish inf)
    stamps = [SEC + k * 10**7 for k in range(200)]
    raws = [imu_raw(t, (0.0, 0.0, rate if k >= 100 else 0.0)) for k, t in enumerate(stamps)]
    settings = Settings(publish_imu=True, imu_mode='fused')
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        one = covariances_one_by_one(settings, ['imu'] * len(raws), raws, stamps)
        rows = covariances_in_rows(settings, ['imu'] * len(raws), raws, stamps)
    np.testing.assert_allclose(one, rows, rtol=1e-12, atol=1e-18)
    bound = FUSED_INCLINATION ** 2 + math.pi ** 2 + FLOOR
    assert one[-1, 0] == one[-1, 4] == pytest.approx(bound, rel=1e-12)
    assert np.isfinite(one).all() and one[:, 0].max() <= bound
    # the bound is not reached before the spread is a half turn
    y = np.linspace(0.0, 2.0 * math.pi / FUSED_INCLINATION_RATE, 9)
    from quat_tools.covariance import inclination_variance
    want = FUSED_INCLINATION ** 2 + np.minimum(FUSED_INCLINATION_RATE * y, math.pi) ** 2 + FLOOR
    np.testing.assert_array_equal(inclination_variance(y), want)
    assert inclination_variance(math.pi / FUSED_INCLINATION_RATE * (1 - 1e-9)) < bound


def test_the_fused_covariance_is_near_its_degrees_of_freedom_on_the_excerpt(tmp_path):
    # against BROAD's optical truth, through the real commands: the NEES of the
    # inclination (6D, 2 DoF) within [1, 4], of the total (9D, 3 DoF) within [1.5, 6]
    from helpers import tool
    from quat_tools import sample_data
    bag = sample_data.write_bag(tmp_path / 'bag')
    for magnetometer, dof, low, high in (('false', 2, 1.0, 4.0), ('true', 3, 1.5, 6.0)):
        out = tmp_path / f'est_{magnetometer}'
        run = tool('process', bag, out, '-p', 'imu_mode:=fused', '-p', 'publish_imu:=true',
                   '-p', f'use_magnetometer:={magnetometer}')
        assert run.returncode == 0, run.stderr
        run = tool('compare', out, bag, '--ref-topic', '/ground_truth', '--nees', '--json',
                   tmp_path / 'c.json', '--force', *(['--align-heading'] if dof == 2 else []))
        assert run.returncode == 0, run.stderr
        import json
        got = json.loads((tmp_path / 'c.json').read_text())
        assert got['nees_dof'] == dof and low <= got['nees_mean'] <= high, got


def test_the_imu_output_publishes_it_and_without_publish_imu_nothing_is_computed():
    from quat_tools.outputs import OutputPolicy
    settings = Settings(publish_imu=True)
    engine, policy = AttitudeEngine(settings), OutputPolicy(settings)
    outs = [engine.feed('imu', imu_raw(SEC + k * 10**8, (0.0, 0.0, 0.1)), lambda: 0)
            for k in range(11)]
    msg = STORE.deserialize_cdr(dict(policy.messages(outs[-1]))['attitude_imu'],
                                'sensor_msgs/msg/Imu')
    np.testing.assert_array_equal(msg.orientation_covariance, outs[-1].covariance)
    assert msg.orientation_covariance[8] > msg.orientation_covariance[0] * 0.5 > 0.0
    plain = AttitudeEngine(Settings())
    assert plain.covariance is None
    constant = AttitudeEngine(Settings(publish_imu=True, propagate_covariance=False))
    assert constant.covariance is None                 # the Imu output: diag(stddev^2)
    assert plain.feed('imu', imu_raw(SEC, (0, 0, 0)), lambda: 0).covariance is None


def test_a_reset_makes_the_attitude_relative_again():
    settings = Settings(publish_imu=True, orientation_stddev=0.1)
    engine = AttitudeEngine(settings)
    engine.feed('orientation', conv.encode_quaternion_stamped(SEC, '', (1.0, 0, 0, 0)),
                lambda: 0)
    engine.reset()
    engine.feed('imu', imu_raw(2 * SEC, (0, 0, 0)), lambda: 0)
    out = engine.feed('imu', imu_raw(2 * SEC + 10**7, (0, 0, 0)), lambda: 0)
    assert out.covariance[0] < 1e-6


def test_the_rotation_matters_for_the_bias_term():
    """A body turning about z: a bias about x and y averages out, about z it does not."""
    settings = Settings(publish_imu=True, gyro_noise_density=0.0, gyro_bias_stddev=0.01)
    stamps = [SEC + k * 10**7 for k in range(629)]              # 2 pi rad at 1 rad/s
    raws = [imu_raw(t, (0.0, 0.0, 1.0)) for t in stamps]
    one = covariances_one_by_one(settings, ['imu'] * len(raws), raws, stamps)
    last = one[-1].reshape(3, 3)
    t = (stamps[-1] - stamps[0]) * 1e-9
    assert last[2, 2] == pytest.approx(0.01 ** 2 * t * t, rel=1e-6)
    assert last[0, 0] < 1e-3 * last[2, 2] and last[1, 1] < 1e-3 * last[2, 2]
    # A = sum R dt, against scipy
    r = Rotation.from_rotvec(np.outer((np.array(stamps[1:]) - stamps[0]) * 1e-9, [0, 0, 1]))
    a = (r.as_matrix() * 0.01).sum(axis=0)
    np.testing.assert_allclose(last, 0.01 ** 2 * a @ a.T + FLOOR * np.eye(3), atol=1e-12)


def test_after_a_tare_an_input_covariance_turns_with_the_tare():
    """L = T C_A: a yaw tare turns the error about the fixed axes (L C L^T, not L^T C L)."""
    rng = np.random.default_rng(9)
    a = rng.normal(size=(3, 3))
    block = a @ a.T * 1e-3
    yaw = 0.7

    def pose(stamp):
        msg = orientation_msg('PoseWithCovarianceStamped', core.from_axis_angle(
            [0, 0, 1], yaw), stamp)
        cov = np.zeros((6, 6))
        cov[3:, 3:] = block
        msg.pose.covariance = cov.ravel()
        return bytes(STORE.serialize_cdr(msg, type(msg).__msgtype__))
    for convention in ('enu_flu', 'ned_frd'):
        engine = AttitudeEngine(Settings(publish_imu=True, input_convention=convention,
                                         orientation_type='PoseWithCovarianceStamped'))
        engine.feed('orientation', pose(SEC), lambda: 0)
        tare, _ = engine.tare('yaw')
        out = engine.feed('orientation', pose(2 * SEC), lambda: 0)
        c_a = NED if convention == 'ned_frd' else np.eye(3)
        x, y, z, w = Rotation.from_quat(np.roll(tare, -1)).as_quat()
        left = Rotation.from_quat([x, y, z, w]).as_matrix() @ c_a
        np.testing.assert_allclose(out.covariance, (left @ block @ left.T + FLOOR * np.eye(3))
                                   .ravel(), rtol=0, atol=1e-15)


def test_with_a_bias_random_walk_the_yaw_variance_is_the_monte_carlo_one():
    """sigma_g^2 t + sigma_b^2 t^2 + K^2 t^3 / 3: a static gyro whose bias also wanders."""
    sigma_g, sigma_b, walk, hz = 0.002, 0.0005, 1e-4, 20
    settings = Settings(publish_imu=True, gyro_noise_density=sigma_g,
                        gyro_bias_stddev=sigma_b, gyro_bias_random_walk=walk)
    n = 100 * hz
    stamps = [SEC + k * SEC // hz for k in range(n + 1)]
    rng = np.random.default_rng(36)
    checks = {1: hz, 10: 10 * hz, 100: 100 * hz}
    yaws = {t: [] for t in checks}
    published = None
    for run in range(500):
        bias = rng.normal(0.0, sigma_b, 3) + np.cumsum(
            rng.normal(0.0, walk / math.sqrt(hz), (n + 1, 3)), axis=0)
        rates = bias + rng.normal(0.0, sigma_g * math.sqrt(hz), (n + 1, 3))
        raws = [imu_raw(t, w) for t, w in zip(stamps, rates.tolist())]
        batch = feed_many(AttitudeEngine(settings), ['imu'] * len(raws), raws, stamps)
        for t, k in checks.items():
            yaws[t].append(batch.rpy[k, 2])
        if published is None:
            published = {t: batch.covariance[k, 8] for t, k in checks.items()}
            one = covariances_one_by_one(settings, ['imu'] * len(raws), raws, stamps)
            np.testing.assert_allclose(one, batch.covariance, rtol=1e-12, atol=1e-18)
    for t in checks:
        model = sigma_g ** 2 * t + sigma_b ** 2 * t * t + walk ** 2 * t ** 3 / 3.0 + FLOOR
        assert published[t] == pytest.approx(model, rel=2e-3)     # R stays about I
        assert published[t] == pytest.approx(np.var(yaws[t]), rel=0.10), t
    # the walk's own term is what moves the 100 s figure: without it, far below
    assert sigma_g ** 2 * 100 + sigma_b ** 2 * 100 ** 2 < 0.5 * published[100]


def test_the_random_walk_term_turns_with_the_body_on_both_paths():
    # a body turning about z at 1 rad/s for 20 s: the rows form equals the per-message
    # one, and about the turning axis the term is K^2 t^3 / 3 (the bias about z stays z)
    walk, hz = 2e-3, 50
    settings = Settings(publish_imu=True, gyro_noise_density=0.0, gyro_bias_stddev=0.0,
                        gyro_bias_random_walk=walk)
    n = 20 * hz
    stamps = [SEC + k * SEC // hz for k in range(n + 1)]
    raws = [imu_raw(t, (0.0, 0.0, 1.0)) for t in stamps]
    rows = covariances_in_rows(settings, ['imu'] * len(raws), raws, stamps)
    one = covariances_one_by_one(settings, ['imu'] * len(raws), raws, stamps)
    np.testing.assert_allclose(one, rows, rtol=1e-10, atol=1e-18)
    t = n / hz
    assert rows[-1, 8] == pytest.approx(walk ** 2 * t ** 3 / 3.0 + FLOOR, rel=1e-9)
    # about the horizontal axes the wandering bias turns with the body: far less
    assert rows[-1, 0] < 0.1 * rows[-1, 8]
