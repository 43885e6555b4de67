"""attitude_tool on real bags written by rosbags: process, replay, plot, every error path."""

import struct
import subprocess
import sys

from bag_factory import (imu, matrix, quaternion, read_bag, SEC, tumble_records, vector,
                         write_bag)
from helpers import q_of, stamp_ns, tool
import numpy as np
import pytest
from quat_tools import core
from quat_tools.bag import reading
from scipy.spatial.transform import Rotation


@pytest.fixture
def tumble_bag(tmp_path):
    records, truth = tumble_records()
    return write_bag(tmp_path / 'in', records), records, truth


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_process_writes_the_nodes_stream(tmp_path, storage):
    records, truth = tumble_records()
    bag = write_bag(tmp_path / 'in', records, storage=storage)
    out = tmp_path / 'out'
    run = tool('process', bag, out)
    assert run.returncode == 0, run.stderr
    assert reading.storage_of(out) == storage
    data = read_bag(out)
    att = data['/attitude']
    rpy = data['/rpy']
    mats = data['/attitude_matrix']
    vec = data['/vector_rotated']
    n_inc = sum(1 for t, _, _ in records if t == '/increment')
    n_abs = sum(1 for t, _, _ in records if t == '/orientation')
    assert len(att) == len(rpy) == len(mats) == (n_inc - 6) + (n_abs - 6)
    q = np.array([q_of(m) for _, m in att])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    # continuous, but for the one reset at the time jump (the stream restarts there)
    stamps = np.array([stamp_ns(m) for _, m in att])
    restart = np.flatnonzero(np.diff(stamps) < -SEC)
    assert len(restart) == 1
    dots = np.einsum('ij,ij->i', q[1:], q[:-1])
    assert np.all(np.delete(dots, restart) > 0)
    np.testing.assert_allclose(q[restart[0] + 1], core.from_axis_angle([0.3, 1.0, 0.4], 0.12),
                               atol=1e-15)
    same = min(np.abs(q[-1] - truth.attitude).max(), np.abs(q[-1] + truth.attitude).max())
    assert same < 1e-12
    # outputs at the input's bag time, stamped with the input's stamp, in base_frame
    in_times = {bag_ns for t, bag_ns, m in records if t in ('/increment', '/orientation')
                and np.all(np.isfinite(q_of(m))) and np.linalg.norm(q_of(m)) > 0}
    assert {bag_ns for bag_ns, _ in att} == in_times
    assert {m.header.frame_id for _, m in att} == {'world'}
    # rpy runs on continuously; matrices equal scipy's
    r = np.array([[m.vector.x, m.vector.y, m.vector.z] for _, m in rpy])
    np.testing.assert_allclose(core.to_matrix(core.from_rpy(r)), core.to_matrix(q), atol=1e-12)
    first = slice(0, restart[0] + 1)
    np.testing.assert_allclose(r[first], core.continuous_rpy(core.to_rpy(q[first])), atol=1e-9)
    assert np.abs(r).max() > 2 * np.pi
    np.testing.assert_allclose(
        np.reshape(mats[-1][1].data, (3, 3)),
        Rotation.from_quat(q[-1][[1, 2, 3, 0]]).as_matrix(), atol=1e-14)
    assert len(vec) == sum(1 for t, _, m in records if t == '/vector') - 6
    # the summary counts
    assert f'read {len(records)} messages' in run.stdout
    assert 'rejected 18 messages' in run.stdout
    assert '/orientation: non_finite 6' in run.stdout
    assert '/increment: zero_norm 6' in run.stdout
    assert '/vector: foreign_frame 6' in run.stdout
    assert 'time jumps (resets): 1' in run.stdout


def test_process_storage_option_and_parameters(tmp_path):
    start = core.from_axis_angle([0, 0, 1], 0.5)
    inc = core.from_axis_angle([1, 0, 0], 0.3)
    records = [('/increment', k * SEC, quaternion(inc, (k + 1) * SEC)) for k in range(5)]
    bag = write_bag(tmp_path / 'in', records, storage='sqlite3')
    run = tool('process', bag, tmp_path / 'out', '--storage', 'mcap', '-p',
               'increment_frame:=base', '-p', f'initial_attitude:=[{", ".join(map(str, start))}]',
               '-p', 'base_frame:=odom', '-p', 'publish_matrix:=false')
    assert run.returncode == 0, run.stderr
    assert reading.storage_of(tmp_path / 'out') == 'mcap'
    data = read_bag(tmp_path / 'out')
    assert '/attitude_matrix' not in data
    expected = core.compose(np.tile(inc, (5, 1)), start=start, frame='base')
    np.testing.assert_allclose([q_of(m) for _, m in data['/attitude']], expected, atol=1e-14)
    assert data['/attitude'][0][1].header.frame_id == 'odom'


def test_process_topic_mapping_and_matrix_bag_time(tmp_path):
    q = core.from_axis_angle([0.0, 0.6, 0.8], np.pi)            # 180 degrees
    m = core.to_matrix(q)
    records = [('/cam/R', 7 * SEC + 5, matrix(m.T.ravel())),
               ('/gyro', 8 * SEC, imu(8 * SEC, omega=(0, 0, 1.0))),
               ('/gyro', 8 * SEC + SEC // 2, imu(8 * SEC + SEC // 2, omega=(0, 0, 1.0)))]
    bag = write_bag(tmp_path / 'in', records, types={'/cam/R': 'std_msgs/msg/Float64MultiArray',
                                                     '/gyro': 'sensor_msgs/msg/Imu'})
    run = tool('process', bag, tmp_path / 'out', '--rotation-matrix-topic', '/cam/R',
               '--imu-topic', '/gyro', '-p', 'matrix_order:=column_major')
    assert run.returncode == 0, run.stderr
    att = read_bag(tmp_path / 'out')['/attitude']
    assert [stamp_ns(msg) for _, msg in att] == [7 * SEC + 5, 8 * SEC, 8 * SEC + SEC // 2]
    np.testing.assert_allclose(q_of(att[0][1]), q, atol=1e-15)
    np.testing.assert_allclose(
        q_of(att[2][1]), core.multiply(q, core.from_axis_angle([0, 0, 1], 0.5)), atol=1e-15)


def test_bad_messages_are_counted_like_the_node(tmp_path):
    records = [
        ('/orientation', 1, quaternion([0, 0, 0, 0], SEC)),
        ('/orientation', 2, quaternion([2.0, 0, 0, 0], SEC)),
        ('/rotation_matrix', 3, matrix(np.diag([1.0, 1.0, -1.0]).ravel())),
        ('/rotation_matrix', 4, matrix(np.ones(9))),
        ('/rotation_matrix', 5, matrix(np.eye(3).ravel(), dims=((9, 1),))),
        ('/imu', 6, imu(SEC, omega=(np.nan, 0, 0))),
        ('/vector', 7, vector([np.inf, 0, 0], SEC)),
        ('/orientation', 8, quaternion([1.0, 0, 0, 0], 3 * SEC)),
        ('/orientation', 9, quaternion([1.0, 0, 0, 0], int(2.5 * SEC))),      # stale
    ]
    bag = write_bag(tmp_path / 'in', records)
    run = tool('process', bag, tmp_path / 'out')
    assert run.returncode == 0, run.stderr
    for line in ('/orientation: zero_norm 1', '/orientation: norm_out_of_tolerance 1',
                 '/orientation: stale 1', '/rotation_matrix: reflection 1',
                 '/rotation_matrix: not_orthonormal 1', '/rotation_matrix: wrong_layout 1',
                 '/imu: non_finite 1', '/vector: non_finite 1', 'rejected 8 messages'):
        assert line in run.stdout, run.stdout
    assert len(read_bag(tmp_path / 'out')['/attitude']) == 1


def error_line(run):
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2, (run.returncode, run.stderr)
    assert len(lines) == 1 and lines[0].startswith('attitude_tool: error: '), run.stderr
    assert 'Traceback' not in run.stderr
    return lines[0]


def test_missing_path(tmp_path):
    assert 'no such file' in error_line(tool('process', tmp_path / 'nope', tmp_path / 'o'))
    assert not (tmp_path / 'o').exists()


def test_not_a_bag(tmp_path):
    junk = tmp_path / 'junk'
    junk.mkdir()
    (junk / 'notes.txt').write_text('not a bag')
    assert 'a folder without metadata.yaml and without bags in it' in error_line(
        tool('process', junk, tmp_path / 'o'))
    text = tmp_path / 'file.db3'
    text.write_text('this is no sqlite database')
    assert 'not a readable rosbag2 bag' in error_line(tool('process', text, tmp_path / 'o2'))
    assert not (tmp_path / 'o').exists() and not (tmp_path / 'o2').exists()


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_truncated_bag_leaves_no_output(tmp_path, storage):
    records, _ = tumble_records(n=200)
    bag = write_bag(tmp_path / 'in', records, storage=storage)
    data_file = next(f for f in bag.iterdir() if f.suffix in ('.db3', '.mcap'))
    raw = data_file.read_bytes()
    data_file.write_bytes(raw[:len(raw) // 2])
    line = error_line(tool('process', bag, tmp_path / 'out'))
    assert 'corrupt' in line or 'not a readable' in line
    assert not (tmp_path / 'out').exists()
    assert not list(tmp_path.glob('.out.partial-*'))


def test_an_undecodable_record_is_rejected_like_the_node_would(tmp_path):
    import sqlite3
    records = [('/orientation', k, quaternion([1.0, 0, 0, 0], (k + 1) * SEC)) for k in range(5)]
    bag = write_bag(tmp_path / 'in', records)
    db = next(bag.glob('*.db3'))
    con = sqlite3.connect(db)
    con.execute('UPDATE messages SET data = ? WHERE id = 3', (struct.pack('<I', 7),))
    con.commit()
    con.close()
    run = tool('process', bag, tmp_path / 'out')
    assert run.returncode == 0, run.stderr
    assert '/orientation: undecodable 1' in run.stdout
    assert len(read_bag(tmp_path / 'out')['/attitude']) == 4


def test_wrong_message_type_on_a_mapped_topic(tmp_path):
    records = [('/orientation', 1, vector([1, 0, 0], SEC))]
    bag = write_bag(tmp_path / 'in', records,
                    types={'/orientation': 'geometry_msgs/msg/Vector3Stamped'})
    line = error_line(tool('process', bag, tmp_path / 'out'))
    assert 'geometry_msgs/msg/Vector3Stamped' in line and 'QuaternionStamped' in line


def test_existing_output_is_never_overwritten_without_force(tmp_path, tumble_bag):
    bag, _, _ = tumble_bag
    out = tmp_path / 'out'
    out.mkdir()
    (out / 'keep.txt').write_text('precious')
    assert 'exists' in error_line(tool('process', bag, out))
    assert (out / 'keep.txt').read_text() == 'precious'
    run = tool('process', bag, out, '--force', '--quiet')
    assert run.returncode == 0 and run.stdout == ''
    assert '/attitude' in read_bag(out)


def test_bad_parameters(tmp_path, tumble_bag):
    bag, _, _ = tumble_bag
    assert 'unknown parameter' in error_line(tool('process', bag, tmp_path / 'o', '-p',
                                                  'warp_speed:=9'))
    assert 'increment_frame must be one of' in error_line(
        tool('process', bag, tmp_path / 'o', '-p', 'increment_frame:=world'))
    assert 'expected name:=value' in error_line(tool('process', bag, tmp_path / 'o', '-p',
                                                     'oops'))


def test_progress_bar_on_request_and_quiet(tmp_path, tumble_bag):
    bag, records, _ = tumble_bag
    run = tool('process', bag, tmp_path / 'o', '--progress')
    assert run.returncode == 0
    assert f'{len(records)}/{len(records)}' in run.stderr and 'msg' in run.stderr
    quiet = tool('process', bag, tmp_path / 'o2', '--quiet')
    assert quiet.returncode == 0 and quiet.stdout == '' and quiet.stderr == ''


def test_plot_writes_a_readable_png(tmp_path, tumble_bag):
    bag, _, _ = tumble_bag
    png = tmp_path / 'attitude.png'
    run = tool('plot', bag, '-o', png)
    assert run.returncode == 0, run.stderr
    raw = png.read_bytes()
    assert raw[:8] == b'\x89PNG\r\n\x1a\n'
    width, height = struct.unpack('>II', raw[16:24])
    assert (width, height) == (1100, 1000)
    assert len(raw) > 50_000
    assert 'exists' in error_line(tool('plot', bag, '-o', png))
    assert 'no such file' in error_line(tool('plot', tmp_path / 'none', '-o', tmp_path / 'x'))


def test_help_of_every_subcommand():
    for sub in ('process', 'replay', 'plot'):
        run = tool(sub, '--help')
        assert run.returncode == 0 and 'usage: attitude_tool ' + sub in run.stdout


def test_module_entry_point_matches_console_script(tmp_path, tumble_bag):
    bag, _, _ = tumble_bag
    run = subprocess.run([sys.executable, '-m', 'quat_tools.attitude_tool', 'process', str(bag),
                          str(tmp_path / 'o')], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr


def test_a_bag_without_any_input_topic_is_one_line_naming_what_it_has(tmp_path):
    bag = write_bag(tmp_path / 'in', [('/cam/gravity', SEC, vector([0, 0, 1], SEC)),
                                      ('/status', SEC, vector([0, 0, 0], SEC))],
                    types={'/cam/gravity': 'geometry_msgs/msg/Vector3Stamped',
                           '/status': 'geometry_msgs/msg/Vector3Stamped'})
    for args in (('process', bag, tmp_path / 'out'), ('plot', bag, '-o', tmp_path / 'x.png')):
        run = tool(*args)
        assert run.returncode == 2 and 'Traceback' not in run.stderr
        (line,) = run.stderr.strip().splitlines()
        assert 'no message on any input topic' in line
        assert '/cam/gravity (geometry_msgs/msg/Vector3Stamped, 1)' in line
        assert ('none of them gives an attitude (--vector-topic /cam/gravity would only '
                'add to one; attitudes come as ') in line
    assert not (tmp_path / 'out').exists() and not (tmp_path / 'x.png').exists()
    assert [p.name for p in tmp_path.iterdir()] == ['in']
    # vectors alone give no attitude to rotate them by, under either vector_timing
    for timing in ('stamp', 'latest'):
        run = tool('process', bag, tmp_path / 'out', '--vector-topic', '/cam/gravity',
                   '-p', f'vector_timing:={timing}')
        assert run.returncode == 2 and 'Traceback' not in run.stderr
        assert 'no input topic that gives an attitude: it reads /cam/gravity as vector' in \
            run.stderr
        assert not (tmp_path / 'out').exists()


def test_process_applies_the_sensor_frames(tmp_path):
    mount = core.from_axis_angle([0, 0, 1], np.pi / 2)
    records = [('/orientation', SEC, quaternion([1, 0, 0, 0], SEC))]
    records += [('/imu', 2 * SEC + k * 10**7, imu(2 * SEC + k * 10**7, [0.0, 0.0, 0.02]))
                for k in range(101)]                               # 1 s of FRD yaw rate
    bag = write_bag(tmp_path / 'in', records)
    args = ['-p', 'input_convention:=ned_frd', '-p',
            'mounting_rotation:=[%s]' % ', '.join(map(str, mount))]
    for extra, turned in (([], -0.02), (['-p', 'gyro_bias:=[0.0, 0.0, 0.02]'], 0.0)):
        out = tmp_path / f'out{len(extra)}'
        run = tool('process', bag, out, *args, *extra)
        assert run.returncode == 0, run.stderr
        att = [q_of(m) for _, m in read_bag(out)['/attitude']]
        first = core.multiply(core.from_rpy([0, 0, np.pi / 2]), core.conjugate(mount))
        assert min(np.abs(att[0] - first).max(), np.abs(att[0] + first).max()) < 1e-12
        # a positive FRD yaw rate (less its bias) turns the ENU yaw down, about the body z
        np.testing.assert_allclose(core.to_rpy(att[-1])[2] - core.to_rpy(att[1])[2], turned,
                                   atol=1e-12)


def test_a_mapped_topic_that_is_not_in_the_bag_is_one_line(tmp_path, tumble_bag):
    bag, _, _ = tumble_bag
    run = tool('process', bag, tmp_path / 'o', '--imu-topic', '/imu_typo')
    assert run.returncode == 2 and 'Traceback' not in run.stderr
    (line,) = run.stderr.strip().splitlines()
    assert '/imu_typo (--imu-topic) is not in the bag' in line and '/increment' in line
    assert not (tmp_path / 'o').exists()
    # the default topics need not all be there: only a mapping made on purpose must be
    assert tool('process', bag, tmp_path / 'o').returncode == 0


def test_a_file_compressed_mcap_bag_is_read_and_written_back_as_mcap(tmp_path):
    from bag_factory import STORE
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
    writer = Writer(tmp_path / 'in', version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.FILE, CompressionFormat.ZSTD)
    writer.open()
    conn = writer.add_connection('/orientation', 'geometry_msgs/msg/QuaternionStamped',
                                 typestore=STORE)
    q = core.from_axis_angle([0, 0, 1], np.linspace(0, 7, 40))
    for k, x in enumerate(q):
        writer.write(conn, SEC + k, STORE.serialize_cdr(
            quaternion(x, SEC + k), 'geometry_msgs/msg/QuaternionStamped'))
    writer.close()
    assert [f.name for f in (tmp_path / 'in').iterdir() if '.mcap' in f.suffixes] == [
        'in.mcap.zstd']
    run = tool('process', tmp_path / 'in', tmp_path / 'out')
    assert run.returncode == 0, run.stderr
    assert reading.storage_of(tmp_path / 'out') == 'mcap'
    att = [q_of(m) for _, m in read_bag(tmp_path / 'out')['/attitude']]
    np.testing.assert_allclose(att, q, atol=1e-15)             # continuous: as generated
