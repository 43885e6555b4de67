"""
compare --align: the clock offset and drift, the body and base rotations, from the streams.

The built-in BROAD excerpt fused by ``process`` against its optical ground truth, the
estimate shifted in time, its clock stretched and its frames turned by known amounts
(written as TUM files, as evo reads them): each recovered against what the unturned,
unshifted run gives; the same reference as a bag and as a TUM file; the NEES of a
synthetic stream whose errors are drawn from its own covariance; every refusal in one
line. Through the real console script.
"""

import json
import math

from bag_factory import STORE
from helpers import tool
import numpy as np
import pytest
from quat_tools import core, sample_data
from quat_tools.bag import compare
from rosbags.rosbag2 import Writer

SEC = 10**9


@pytest.fixture(scope='module')
def fused(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('align')
    bag = sample_data.write_bag(tmp / 'bag')
    run = tool('process', bag, tmp / 'est', '-p', 'imu_mode:=fused', '-p',
               'use_magnetometer:=true', '-p', 'publish_imu:=true')
    assert run.returncode == 0, run.stderr
    stamps, q = compare.read_attitudes(tmp / 'est', '/attitude')
    return tmp, bag, stamps, q


def write_tum(path, stamps, q):
    """Write (stamps ns, q (N, 4) w x y z) as TUM lines, the stamps exactly."""
    with open(path, 'w') as f:
        f.write('# timestamp tx ty tz qx qy qz qw\n')
        for s, (w, x, y, z) in zip(np.asarray(stamps).tolist(), np.asarray(q).tolist()):
            sec, ns = divmod(int(s), SEC)
            f.write(f'{sec}.{ns:09d} 0 0 0 {x!r} {y!r} {z!r} {w!r}\n')
    return path


def compared(tmp, est, ref, *args):
    out = tmp / 'c.json'
    run = tool('compare', est, ref, '--ref-topic', '/ground_truth', '--json', out, '--force',
               *args)
    assert run.returncode == 0, run.stderr
    return json.loads(out.read_text()), run.stdout


def angle_deg(a, b):
    d = core.multiply(np.asarray(a), core.conjugate(np.asarray(b)))
    return math.degrees(2.0 * math.atan2(float(np.linalg.norm(d[1:])), abs(float(d[0]))))


@pytest.mark.parametrize('shift_s, base_deg, body_deg',
                         [(0.25, 30.0, 20.0), (-0.4, 12.0, 30.0)])
def test_a_shifted_and_turned_estimate_is_aligned_as_the_plain_one(
        fused, shift_s, base_deg, body_deg):
    tmp, bag, stamps, q = fused
    plain, _ = compared(tmp, write_tum(tmp / 'plain.tum', stamps, q), bag, '--align', 'all')
    assert abs(plain['time_offset_s']) < 0.010
    left = core.from_axis_angle([0.3, -0.5, 1.0], math.radians(base_deg))
    right = core.from_axis_angle([1.0, 0.4, -0.2], math.radians(body_deg))
    turned = core.multiply(core.multiply(left, q), right)
    got, lines = compared(tmp, write_tum(tmp / 'turned.tum', stamps + int(shift_s * SEC),
                                         turned), bag, '--align', 'time,body,base')
    assert abs(got['time_offset_s'] - plain['time_offset_s'] - shift_s) < 0.001
    # q_ref ~ L' (L q R) R': L' = L_plain L*, R' = R* R_plain
    want_base = core.multiply(np.array(plain['base_rotation']), core.conjugate(left))
    want_body = core.multiply(core.conjugate(right), np.array(plain['body_rotation']))
    assert angle_deg(got['base_rotation'], want_base) < 0.2
    assert angle_deg(got['body_rotation'], want_body) < 0.2
    assert angle_deg(got['base_rotation'], core.conjugate(left)) < 1.0      # the truth, near
    for key in ('total', 'heading', 'inclination'):
        assert got[f'{key}_rmse_deg'] == pytest.approx(plain[f'{key}_rmse_deg'], abs=0.05)
    assert 'clock: EST = REF + ' in lines and 'body rotation [w, x, y, z]' in lines


def test_a_drift_of_100_ppm_is_recovered(fused):
    tmp, bag, stamps, q = fused
    for ppm in (0.0, 100.0):
        stretched = stamps[0] + np.round((stamps - stamps[0]) * (1.0 + ppm * 1e-6)).astype(
            np.int64) + SEC // 5
        got, lines = compared(tmp, write_tum(tmp / 'drift.tum', stretched, q), bag,
                              '--align', 'time,drift')
        assert got['drift_ppm'] == pytest.approx(ppm, abs=20.0)
        assert 'drift' in lines


def test_a_6d_stream_aligns_its_base_about_the_vertical_only(fused):
    tmp, bag, stamps, q = fused
    yaw = core.from_axis_angle([0.0, 0.0, 1.0], 1.2)
    got, _ = compared(tmp, write_tum(tmp / 'yawed.tum', stamps, core.multiply(yaw, q)), bag,
                      '--align', 'base', '--align-heading')
    base = np.array(got['base_rotation'])
    assert abs(base[1]) < 1e-12 and abs(base[2]) < 1e-12          # about z only
    assert angle_deg(base, core.conjugate(yaw)) < 0.5


def test_a_reference_as_a_tum_file_gives_the_bag_s_numbers(fused):
    tmp, bag, stamps, q = fused
    ref_stamps, ref_q = compare.read_attitudes(bag, '/ground_truth')
    write_tum(tmp / 'ref.tum', ref_stamps, ref_q)
    got = compare.read_attitudes(tmp / 'ref.tum', None)
    np.testing.assert_array_equal(got[0], ref_stamps)             # to the nanosecond
    from_bag, _ = compared(tmp, tmp / 'est', bag)
    out = tmp / 'f.json'
    run = tool('compare', tmp / 'est', tmp / 'ref.tum', '--json', out)
    assert run.returncode == 0, run.stderr
    from_file = json.loads(out.read_text())
    for key in ('total', 'heading', 'inclination'):
        assert from_file[f'{key}_rmse_deg'] == pytest.approx(from_bag[f'{key}_rmse_deg'],
                                                             rel=1e-9, abs=1e-12)
    # this package's CSV export (its header, stamp_ns then w, x, y, z) is one as well
    from quat_tools.bag.export import CSV_HEADER
    rows = [','.join(CSV_HEADER)] + [f'{s},{w!r},{x!r},{y!r},{z!r},0,0,0,,,'
                                     for s, (w, x, y, z) in zip(ref_stamps.tolist(),
                                                                ref_q.tolist())]
    (tmp / 'gt.csv').write_text('\n'.join(rows) + '\n')
    run = tool('compare', tmp / 'est', tmp / 'gt.csv', '--json', out, '--force')
    assert run.returncode == 0, run.stderr
    from_csv = json.loads(out.read_text())
    assert from_csv == from_file


def test_a_tum_stamp_is_read_exactly(tmp_path):
    path = tmp_path / 't.tum'
    path.write_text('1700000000.123456789 0 0 0 0 0 0 1\n1700000000.123456790 0 0 0 0 0 0 1\n')
    stamps, _ = compare.read_attitudes(path, None)
    assert stamps.tolist() == [1700000000123456789, 1700000000123456790]
    path.write_text('1700000000.1234567891 0 0 0 0 0 0 1\n')
    run = tool('compare', path, path)
    assert run.returncode == 2 and 'not whole nanoseconds' in run.stderr


# -- the NEES ------------------------------------------------------------------------------

def nees_bag(path, scale, seed=5, n=4000, rate=100.0):
    """
    Write an estimate whose errors are drawn from its published covariance, and the truth.

    q_ref = exp(e) q_est with e ~ N(0, P) in the base frame; the bag holds /attitude (the
    estimate), /attitude_imu (its covariance P times scale) and /ground_truth.
    """
    rng = np.random.default_rng(seed)
    t = SEC + np.round(np.arange(n) * SEC / rate).astype(np.int64)
    truth = core.from_axis_angle([0.2, 1.0, 0.4], 0.4 * np.arange(n) / rate)
    axes = core.to_matrix(core.from_axis_angle([1.0, 0.5, -0.3], 0.7))
    p = axes @ np.diag(np.radians([1.0, 2.0, 4.0]) ** 2) @ axes.T
    e = rng.multivariate_normal(np.zeros(3), p, n)
    angle = np.linalg.norm(e, axis=1)
    q_err = core.from_axis_angle(e, angle)                     # exp(e), base frame
    est = core.multiply(core.conjugate(q_err), truth)          # q_est = exp(-e) q_ref
    with Writer(path, version=9) as writer:
        from quat_tools import conversions as conv
        c_att = writer.add_connection('/attitude', 'geometry_msgs/msg/QuaternionStamped',
                                      typestore=STORE)
        c_imu = writer.add_connection('/attitude_imu', 'sensor_msgs/msg/Imu', typestore=STORE)
        c_gt = writer.add_connection('/ground_truth', 'geometry_msgs/msg/QuaternionStamped',
                                     typestore=STORE)
        no_motion = [0.0, 0.0, 0.0, -1.0] + [0.0] * 11 + [-1.0] + [0.0] * 8
        for k in range(n):
            s = int(t[k])
            writer.write(c_att, s, conv.encode_quaternion_stamped(s, 'world', est[k]))
            w, x, y, z = est[k]
            values = [x, y, z, w] + (p * scale).ravel().tolist() + no_motion
            writer.write(c_imu, s, conv.encode_imu(s, 'base_link', values))
            writer.write(c_gt, s, conv.encode_quaternion_stamped(s, 'world', truth[k]))
    return path


@pytest.mark.parametrize('heading', [False, True])
def test_the_nees_of_errors_drawn_from_the_covariance_is_its_degrees_of_freedom(tmp_path,
                                                                                heading):
    dof = 2 if heading else 3
    means = {}
    for scale in (1.0, 4.0):
        bag = nees_bag(tmp_path / f'n{scale:g}', scale)
        out = tmp_path / f'n{scale:g}.json'
        run = tool('compare', bag, bag, '--ref-topic', '/ground_truth', '--nees', '--json',
                   out, *(['--align-heading'] if heading else []))
        assert run.returncode == 0, run.stderr
        got = json.loads(out.read_text())
        assert got['nees_dof'] == dof and got['nees_count'] == 4000
        means[scale] = got['nees_mean']
        assert 'NEES mean' in run.stdout
    assert means[1.0] == pytest.approx(dof, rel=0.10)
    assert means[1.0] / means[4.0] == pytest.approx(4.0, rel=1e-6)
    assert json.loads((tmp_path / 'n1.json').read_text())['nees_within_95'] == pytest.approx(
        0.95, abs=0.02)


# -- refusals ------------------------------------------------------------------------------

def one_line(run, *words):
    assert run.returncode == 2 and 'Traceback' not in run.stderr, run.stderr
    (line,) = run.stderr.strip().splitlines()
    for word in words:
        assert word in line, line


def test_what_the_data_do_not_determine_is_refused_in_one_line(fused, tmp_path):
    tmp, bag, stamps, q = fused
    far = write_tum(tmp_path / 'far.tum', stamps + 1000 * SEC, q)
    one_line(tool('compare', far, bag, '--ref-topic', '/ground_truth', '--align', 'time'),
             'do not overlap')
    still = write_tum(tmp_path / 'still.tum', stamps, np.tile([1.0, 0, 0, 0], (len(q), 1)))
    one_line(tool('compare', still, still, '--align', 'time'), 'nothing to align on')
    spin = core.from_axis_angle([0.0, 0.0, 1.0], np.linspace(0.0, 30.0, 3000))
    t = SEC + np.arange(3000) * 10**7
    one_axis = write_tum(tmp_path / 'spin.tum', t, spin)
    one_line(tool('compare', one_axis, one_axis, '--align', 'body'),
             'the body rotation is not determined', 'one axis')
    one_line(tool('compare', write_tum(tmp_path / 'p.tum', stamps, q), bag, '--ref-topic',
                  '/ground_truth', '--nees'), '--nees needs the estimate as a bag')
    run = tool('compare', bag, bag, '--align', 'time,sideways')
    assert run.returncode == 2 and 'takes time, drift, body, base' in run.stderr


def test_an_unknown_covariance_is_refused_for_the_nees(tmp_path):
    bag = nees_bag(tmp_path / 'bag', 1.0, n=50)
    from quat_tools import conversions as conv
    with Writer(tmp_path / 'unknown', version=9) as writer:
        c_att = writer.add_connection('/attitude', 'geometry_msgs/msg/QuaternionStamped',
                                      typestore=STORE)
        c_imu = writer.add_connection('/attitude_imu', 'sensor_msgs/msg/Imu', typestore=STORE)
        for k in range(50):
            s = SEC + k * 10**7
            writer.write(c_att, s, conv.encode_quaternion_stamped(s, 'world', (1, 0, 0, 0)))
            values = [0, 0, 0, 1.0, -1.0] + [0.0] * 8 + [0.0] * 24
            writer.write(c_imu, s, conv.encode_imu(s, 'base_link', values))
    one_line(tool('compare', tmp_path / 'unknown', bag, '--ref-topic', '/ground_truth',
                  '--nees'), 'REP 145')
