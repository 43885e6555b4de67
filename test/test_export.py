"""attitude_tool export (CSV) and resample (fixed rate by SLERP), against the core."""

import csv

from bag_factory import quaternion, read_bag, SEC, tumble_records, write_bag
from helpers import tool
import numpy as np
import pytest
from quat_tools import core
from quat_tools.bag.export import CSV_HEADER

AXIS = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
OMEGA = 1.7                                   # rad/s


def rows(path):
    with open(path, newline='') as f:
        return list(csv.reader(f))


def test_export_gives_process_stream_with_rates(tmp_path):
    records, _ = tumble_records()                        # bad messages and a time jump
    bag = write_bag(tmp_path / 'bag', records)
    assert tool('process', bag, tmp_path / 'out').returncode == 0
    out = read_bag(tmp_path / 'out')
    run = tool('export', bag, '-o', tmp_path / 'a.csv')
    assert run.returncode == 0, run.stderr
    table = rows(tmp_path / 'a.csv')
    assert tuple(table[0]) == CSV_HEADER
    body = table[1:]
    assert len(body) == len(out['/attitude']) == len(out['/rpy'])
    stamps = [int(r[0]) for r in body]
    q = np.array([[float(v) for v in r[1:5]] for r in body])
    rpy = np.array([[float(v) for v in r[5:8]] for r in body])
    att = out['/attitude']
    assert stamps == [m.header.stamp.sec * SEC + m.header.stamp.nanosec for _, m in att]
    np.testing.assert_array_equal(q, [[m.quaternion.w, m.quaternion.x, m.quaternion.y,
                                       m.quaternion.z] for _, m in att])     # repr: exact
    np.testing.assert_allclose(rpy, [[m.vector.x, m.vector.y, m.vector.z]
                                     for _, m in out['/rpy']], rtol=0, atol=1e-12)
    assert body[0][8:] == ['', '', '']
    jumps = [k for k in range(1, len(stamps)) if stamps[k] <= stamps[k - 1]]
    assert jumps and all(body[k][8:] == ['', '', ''] for k in jumps)
    k = next(k for k in range(1, len(stamps)) if k not in jumps)
    expected = core.angular_velocity(np.array(stamps[k - 1:k + 1]) * 1e-9, q[k - 1:k + 1])
    np.testing.assert_allclose([float(v) for v in body[k][8:]], expected[0], atol=1e-9)
    deg = tool('export', bag, '-o', tmp_path / 'd.csv', '--degrees')
    assert deg.returncode == 0
    d = rows(tmp_path / 'd.csv')[1:]
    np.testing.assert_allclose([float(v) for v in d[k][5:11]],
                               np.degrees([float(v) for v in body[k][5:11]]), rtol=1e-15)
    again = tool('export', bag, '-o', tmp_path / 'a.csv')
    assert again.returncode == 2 and 'not overwritten without --force' in again.stderr


def turning_bag(path, jump=False):
    """Orientations of a body turning at OMEGA about AXIS, 100 Hz, random signs."""
    rng = np.random.default_rng(5)
    records = []
    for k in range(300):
        t = 10 * SEC + k * 10**7
        stamp = t - (3 * SEC if jump and k >= 150 else 0)
        q = core.from_axis_angle(AXIS, OMEGA * (stamp - 10 * SEC) * 1e-9)
        records.append(('/orientation', t, quaternion(q * rng.choice([-1, 1]), stamp)))
    return write_bag(path, records)


@pytest.mark.parametrize('rate', [37.0, 250.0])
def test_resample_is_exact_for_a_constant_rate(tmp_path, rate):
    bag = turning_bag(tmp_path / 'bag')
    run = tool('resample', bag, tmp_path / 'out', '--rate', rate)
    assert run.returncode == 0, run.stderr
    out = read_bag(tmp_path / 'out')
    assert sorted(out) == ['/attitude', '/rpy']
    att = out['/attitude']
    period = 1e9 / rate
    n = int(2.99 * rate) + 1
    assert len(att) == n
    stamps = np.array([m.header.stamp.sec * SEC + m.header.stamp.nanosec for _, m in att])
    np.testing.assert_array_equal(stamps, 10 * SEC + np.round(np.arange(n) * period))
    assert [t for t, _ in att] == stamps.tolist()                  # at its own bag time
    q = np.array([[m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z]
                  for _, m in att])
    truth = core.from_axis_angle(AXIS, OMEGA * (stamps - 10 * SEC) * 1e-9)
    np.testing.assert_allclose(np.abs(np.sum(q * truth, axis=1)), 1.0, rtol=0, atol=1e-12)
    assert (np.sum(q[1:] * q[:-1], axis=1) > 0).all()             # sign-continuous
    rpy = np.array([[m.vector.x, m.vector.y, m.vector.z] for _, m in out['/rpy']])
    np.testing.assert_allclose(rpy, core.continuous_rpy(core.to_rpy(q)), atol=1e-9)


def test_resample_restarts_at_a_time_jump_and_refuses_bad_rates(tmp_path):
    bag = turning_bag(tmp_path / 'bag', jump=True)
    run = tool('resample', bag, tmp_path / 'out', '--rate', 10)
    assert run.returncode == 0, run.stderr
    att = read_bag(tmp_path / 'out')['/attitude']
    stamps = [m.header.stamp.sec * SEC + m.header.stamp.nanosec for _, m in att]
    # two runs, each from its first stamp on, in the stream's order in the bag
    assert stamps == [10 * SEC + k * 10**8 for k in range(15)] + \
        [10 * SEC + 15 * 10**8 - 3 * SEC + k * 10**8 for k in range(15)]
    bag_times = [t for t, _ in att]
    assert bag_times == sorted(bag_times)
    for bad in ('0', '-5', 'inf', 'x'):
        r = tool('resample', bag, tmp_path / 'o2', '--rate', bad)
        assert r.returncode == 2 and 'Traceback' not in r.stderr


def test_a_bag_of_increments_only_exports_resamples_and_plots(tmp_path):
    """No absolute attitude recorded (nothing on orientation or imu): still the stream."""
    records = [('/increment', SEC + k * 10**7, quaternion(core.from_axis_angle(
        [0, 0, 1], 0.01), SEC + k * 10**7)) for k in range(30)]
    bag = write_bag(tmp_path / 'bag', records)
    for args in (['export', bag, '-o', tmp_path / 'a.csv'],
                 ['resample', bag, tmp_path / 'r', '--rate', 50],
                 ['plot', bag, '-o', tmp_path / 'p.png']):
        run = tool(*args)
        assert run.returncode == 0 and 'Traceback' not in run.stderr, (args, run.stderr)
    assert len(rows(tmp_path / 'a.csv')) == 31
    assert len(read_bag(tmp_path / 'r')['/attitude']) == 15


def test_export_tum_is_the_stream_to_every_digit(tmp_path):
    # TUM (evo's trajectory format): "stamp tx ty tz qx qy qz qw", the stamp in seconds
    # written exactly, the quaternion with all its digits: read back, it is process's
    records, _ = tumble_records()
    bag = write_bag(tmp_path / 'bag', records)
    assert tool('process', bag, tmp_path / 'out').returncode == 0
    att = read_bag(tmp_path / 'out')['/attitude']
    run = tool('export', bag, '-o', tmp_path / 'a.tum', '--format', 'tum')
    assert run.returncode == 0, run.stderr
    lines = (tmp_path / 'a.tum').read_text().splitlines()
    assert lines[0] == '# timestamp tx ty tz qx qy qz qw'
    body = [line.split(' ') for line in lines[1:]]
    assert len(body) == len(att) and all(len(r) == 8 for r in body)
    sec = [r[0].split('.') for r in body]
    assert all(len(frac) == 9 for _, frac in sec)
    assert [int(s) * SEC + int(frac) for s, frac in sec] == [
        m.header.stamp.sec * SEC + m.header.stamp.nanosec for _, m in att]
    assert {tuple(r[1:4]) for r in body} == {('0', '0', '0')}
    np.testing.assert_array_equal([[float(v) for v in r[4:]] for r in body],
                                  [[m.quaternion.x, m.quaternion.y, m.quaternion.z,
                                    m.quaternion.w] for _, m in att])
    # a numpy reader of the format (as evo's) gets the same numbers
    table = np.loadtxt(tmp_path / 'a.tum', comments='#')
    np.testing.assert_array_equal(table[:, 4:], [[float(v) for v in r[4:]] for r in body])
    bad = tool('export', bag, '-o', tmp_path / 'b.tum', '--format', 'kitti')
    assert bad.returncode == 2 and 'invalid choice' in bad.stderr
