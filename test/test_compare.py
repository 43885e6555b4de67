"""
attitude_tool compare: BROAD's error definitions against an independent computation.

The expected errors are computed here with scipy (its Rotation and Slerp), from the
definitions: e = q_est * conj(q_ref), total 2 acos|e_w|, heading 2 atan|e_z / e_w|,
inclination 2 acos sqrt(e_w^2 + e_z^2); through the real console script on real bags.
"""

import json
import math

from bag_factory import orientation_msg, quaternion, SEC, write_bag
from helpers import tool
import numpy as np
import pytest
from quat_tools.bag import compare
from scipy.spatial.transform import Rotation, Slerp

MS = 10**6


def wxyz(r):
    x, y, z, w = r.as_quat().T
    return np.stack([w, x, y, z], axis=-1)


def expected(est, ref):
    """Return (total, heading, inclination) in degrees, from scipy's rotations."""
    x, y, z, w = (est * ref.inv()).as_quat().T
    total = 2 * np.arccos(np.minimum(np.abs(w), 1.0))
    heading = 2 * np.arctan(np.abs(z / w))
    incl = 2 * np.arccos(np.minimum(np.sqrt(w * w + z * z), 1.0))
    return [np.degrees(e) for e in (total, heading, incl)]


def streams(n=400, seed=3):
    rng = np.random.default_rng(seed)
    times = np.arange(n) * 0.01
    ref = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.05, (n, 3)), axis=0))
    noise = Rotation.from_rotvec(rng.normal(0, 0.02, (n, 3)))
    return times, ref, noise * ref


def test_the_errors_equal_the_definitions_at_the_reference_stamps():
    times, ref, est = streams()
    stamps = (SEC + times * 1e9).astype(np.int64)
    result = compare.compare((stamps, wxyz(est)), (stamps, wxyz(ref)))
    want = expected(est, ref)
    for key, e in zip(compare.KEYS, want):
        np.testing.assert_allclose(np.degrees(result['errors'][key]), e, rtol=0, atol=1e-9)
        assert result[f'{key}_rmse_deg'] == pytest.approx(math.sqrt(np.mean(e * e)),
                                                          abs=1e-9)
        assert result[f'{key}_max_deg'] == pytest.approx(e.max(), abs=1e-9)
    assert result['count'] == len(times)


def test_the_reference_is_interpolated_by_slerp_and_the_outside_left_out():
    times, ref, est = streams()
    ref_stamps = (SEC + times * 1e9).astype(np.int64)
    est_times = np.arange(-0.05, 4.2, 0.0037)           # some before and after the reference
    est_rot = Rotation.from_rotvec(np.random.default_rng(4).normal(0, 1, (len(est_times), 3)))
    est_stamps = (SEC + est_times * 1e9).astype(np.int64)
    result = compare.compare((est_stamps, wxyz(est_rot)), (ref_stamps, wxyz(ref)))
    inside = (est_stamps >= ref_stamps[0]) & (est_stamps <= ref_stamps[-1])
    assert result['count'] == inside.sum() and np.array_equal(result['stamps'],
                                                              est_stamps[inside])
    slerp = Slerp(ref_stamps * 1e-9, ref)(est_stamps[inside] * 1e-9)
    for key, e in zip(compare.KEYS, expected(est_rot[inside], slerp)):
        np.testing.assert_allclose(np.degrees(result['errors'][key]), e, rtol=0, atol=1e-9)


def test_a_constant_two_degree_inclination_offset_reads_two_degrees_inclination():
    times, ref, _ = streams()
    stamps = (SEC + times * 1e9).astype(np.int64)
    for axis in ([1, 0, 0], [0, 1, 0], [1, 1, 0]):
        tilt = Rotation.from_rotvec(np.radians(2.0) * np.array(axis) / np.linalg.norm(axis))
        result = compare.compare((stamps, wxyz(tilt * ref)), (stamps, wxyz(ref)))
        assert result['inclination_rmse_deg'] == pytest.approx(2.0, abs=1e-9)
        assert result['heading_rmse_deg'] == pytest.approx(0.0, abs=1e-9)
        assert result['total_rmse_deg'] == pytest.approx(2.0, abs=1e-9)


def test_align_heading_removes_a_constant_heading_offset():
    times, ref, est = streams()
    stamps = (SEC + times * 1e9).astype(np.int64)
    turned = Rotation.from_euler('z', np.radians(-150.0)) * est    # across +-180 with noise
    plain = compare.compare((stamps, wxyz(est)), (stamps, wxyz(ref)))
    aligned = compare.compare((stamps, wxyz(turned)), (stamps, wxyz(ref)), align_heading=True)
    assert aligned['heading_offset_deg'] == pytest.approx(-150.0, abs=0.5)
    assert aligned['heading_rmse_deg'] <= plain['heading_rmse_deg'] + 1e-6
    assert aligned['inclination_rmse_deg'] == pytest.approx(plain['inclination_rmse_deg'],
                                                            abs=1e-9)
    # the offset found is the least-squares one: a small change of it does worse
    e = compare.errors
    for delta in (-0.2, 0.2):
        r = Rotation.from_euler('z', -np.radians(aligned['heading_offset_deg'] + delta))
        heading = e(wxyz(r * turned), wxyz(ref))[1]
        assert math.degrees(math.sqrt(np.mean(heading ** 2))) > aligned['heading_rmse_deg']


def test_estimates_in_a_gap_of_the_reference_are_left_out():
    times, ref, est = streams()
    stamps = (SEC + times * 1e9).astype(np.int64)
    keep = (times < 1.0) | (times > 1.5)              # the reference lost the markers
    result = compare.compare((stamps, wxyz(est)), (stamps[keep], wxyz(ref[keep])))
    assert result['count'] == keep.sum()
    wide = compare.compare((stamps, wxyz(est)), (stamps[keep], wxyz(ref[keep])), max_gap_s=1.0)
    assert wide['count'] == len(stamps)


def bags(tmp_path, est_kind='QuaternionStamped', ref_kind='Odometry'):
    times, ref, est = streams(200)
    est_records = [('/attitude', SEC + k * 10 * MS, orientation_msg(est_kind, q, SEC + k * 10
                                                                    * MS))
                   for k, q in enumerate(wxyz(est))]
    ref_records = [('/truth', SEC + k * 10 * MS, orientation_msg(ref_kind, q, SEC + k * 10 * MS
                                                                 + 2 * MS, seed=k))
                   for k, q in enumerate(wxyz(ref))]
    types = {'/attitude': f'geometry_msgs/msg/{est_kind}', '/truth': {
        'Odometry': 'nav_msgs/msg/Odometry', 'TFMessage': 'tf2_msgs/msg/TFMessage'}.get(
            ref_kind, f'geometry_msgs/msg/{ref_kind}')}
    write_bag(tmp_path / 'est', est_records, types=types)
    write_bag(tmp_path / 'ref', ref_records, types=types)
    return est, ref


@pytest.mark.parametrize('ref_kind', ['Odometry', 'TFMessage', 'PoseStamped'])
def test_the_console_script_writes_json_csv_and_plot(tmp_path, ref_kind):
    est, ref = bags(tmp_path, ref_kind=ref_kind)
    run = tool('compare', tmp_path / 'est', tmp_path / 'ref', '--ref-topic', '/truth',
               '--time-offset', '-0.002', '--json', tmp_path / 'out.json', '-o',
               tmp_path / 'out.csv', '--plot', tmp_path / 'out.png')
    assert run.returncode == 0, run.stderr
    summary = json.loads((tmp_path / 'out.json').read_text())
    assert set(summary) >= {'total_rmse_deg', 'heading_rmse_deg', 'inclination_rmse_deg',
                            'count', 'total_max_deg', 'heading_max_deg',
                            'inclination_max_deg'}
    assert summary['count'] == 200
    want = expected(est, ref)
    assert summary['total_rmse_deg'] == pytest.approx(math.sqrt(np.mean(want[0] ** 2)),
                                                      abs=1e-9)
    rows = (tmp_path / 'out.csv').read_text().splitlines()
    assert rows[0] == 'stamp_ns,total_deg,heading_deg,inclination_deg' and len(rows) == 201
    np.testing.assert_allclose([float(r.split(',')[3]) for r in rows[1:]], want[2],
                               rtol=0, atol=1e-9)
    assert (tmp_path / 'out.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert f"total        RMSE {summary['total_rmse_deg']:.4f} deg" in run.stdout
    again = tool('compare', tmp_path / 'est', tmp_path / 'ref', '--ref-topic', '/truth',
                 '--json', tmp_path / 'out.json')
    assert again.returncode == 2 and 'not overwritten without --force' in again.stderr


def test_expected_failures_are_one_line_and_exit_code_2(tmp_path):
    bags(tmp_path)
    cases = [
        (['--ref-topic', '/nothing'], 'no topic /nothing'),
        (['--ref-topic', '/truth', '--time-offset', '100'], 'no estimate stamp within'),
        (['--topic', '/attitude', '--ref-topic', '/truth', '--frames', 'a', 'b'], None),
    ]
    for extra, text in cases:
        run = tool('compare', tmp_path / 'est', tmp_path / 'ref', *extra)
        if text is None:                   # the frames are for TFMessage topics only
            assert run.returncode == 0, run.stderr
            continue
        assert run.returncode == 2, run.stderr
        assert text in run.stderr and len(run.stderr.strip().splitlines()) == 1
        assert 'Traceback' not in run.stderr
    write_bag(tmp_path / 'vec', [('/vector', SEC, quaternion([1, 0, 0, 0], SEC))],
              types={'/vector': 'geometry_msgs/msg/QuaternionStamped'})
    run = tool('compare', tmp_path / 'est', tmp_path / 'missing')
    assert run.returncode == 2 and 'no such file' in run.stderr
