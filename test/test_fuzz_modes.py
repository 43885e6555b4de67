"""
Mangled recordings through every newer input and mode, by the real console script.

Seeded and bounded: each case takes a stretch of the built-in BROAD recording (imu and
magnetometer), adds static transforms, orientations and vectors, mangles a random share
of the messages (non-finite, huge and subnormal values in any field, covariances, stamps
far ahead, behind, zero or equal, truncated and random bytes, frames without a mounting)
and runs ``attitude_tool process`` in a mode drawn from imu_mode fused (with and without
the magnetometer, ``mounting_from_tf``, ``publish_imu``, ``publish_acceleration_world``,
``gyro_bias``), angular_velocity and orientation, with ``--smooth``, windows and
``--keep-inputs``. Invariants: exit code 0, or 2 with one line; no traceback and no numpy
warning on stderr; nothing left behind after a refusal; every output finite (REP 145's -1
aside), every attitude unit; the counts add up (read = accepted + rejected + ignored); the
batch path gives the per-message path's outcome for every message.

A new input or mode belongs in MODES and in ``recording`` from its first day.
"""

import math

from bag_factory import raw_bag, STORE
from helpers import tool
import numpy as np
import pytest
from quat_tools import conversions as conv, sample_data
from quat_tools.batch import feed_many
from quat_tools.engine import AttitudeEngine, Rejected
from quat_tools.parameters import Settings
from rosbags.rosbag2 import StoragePlugin, Writer

SEEDS = range(24)
WEIRD = [math.nan, math.inf, -math.inf, 1e308, -1e300, 1e200, 1e150, 1e-320, 0.0, -0.0]
TYPES = {'/imu': 'sensor_msgs/msg/Imu', '/magnetic_field': 'sensor_msgs/msg/MagneticField',
         '/tf_static': 'tf2_msgs/msg/TFMessage', '/vector': 'geometry_msgs/msg/Vector3Stamped',
         '/orientation': 'geometry_msgs/msg/QuaternionStamped'}
MOUNT = (0.5, 0.5, -0.5, 0.5)
MODES = [
    {'imu_mode': 'fused'},
    {'imu_mode': 'fused', 'use_magnetometer': True, 'publish_imu': True},
    {'imu_mode': 'fused', 'use_magnetometer': True, 'mounting_from_tf': True,
     'publish_acceleration_world': True},
    {'imu_mode': 'fused', 'mounting_from_tf': True, 'publish_imu': True,
     'gyro_bias': [0.01, -0.02, 0.0]},
    {'imu_mode': 'angular_velocity', 'publish_imu': True, 'gyro_bias': [0.01, 0.0, 0.0]},
    {'imu_mode': 'angular_velocity', 'mounting_from_tf': True, 'publish_imu': True,
     'publish_acceleration_world': True, 'imu_remove_gravity': True},
    {'imu_mode': 'orientation', 'publish_imu': True, 'output_convention': 'ned_frd'},
    {'imu_mode': 'fused', 'use_magnetometer': True, 'publish_tf': True,
     'publish_angular_velocity': True, 'vector_timing': 'latest'},
]


def mangle_values(rng, values, share):
    values = list(values)
    for k in range(len(values)):
        if rng.random() < share:
            values[k] = float(rng.choice(WEIRD))
    return values


def mangle_stamp(rng, stamp, last):
    kind = rng.choice(['ahead', 'end_of_time', 'back', 'far_back', 'zero', 'equal'])
    return {'ahead': stamp + 5 * 10**9, 'end_of_time': (2**31 - 1) * 10**9,
            'back': stamp - 5 * 10**8, 'far_back': max(stamp - 50 * 10**9, 1),
            'zero': 0, 'equal': last}[kind]


def mangle_bytes(rng, raw):
    kind = rng.choice(['truncate', 'random', 'flip'])
    if kind == 'truncate':
        return raw[:int(rng.integers(1, max(2, len(raw))))]
    if kind == 'random':
        return bytes(rng.integers(0, 256, int(rng.integers(4, 120)), dtype=np.uint8))
    out = bytearray(raw)
    out[int(rng.integers(0, len(out)))] ^= 0xFF
    return bytes(out)


def recording(seed, n=600):
    """Return (records [(topic, bag_ns, raw)], mangled count) of one case."""
    rng = np.random.default_rng(seed)
    data = sample_data.load()
    start = int(rng.integers(0, len(data['imu_gyr']) - n))
    stamps = sample_data.stamps_ns(data)[start:start + n]
    gyro, acc = data['imu_gyr'][start:start + n], data['imu_acc'][start:start + n]
    mag = data['imu_mag'][start:start + n] * 1e-6
    share = float(rng.choice([0.02, 0.1, 0.3]))
    records, mangled = [], 0
    frame = 'imu_link'
    records.append(('/tf_static', int(stamps[0]) - 10, conv.encode_tf_message(
        0, 'base_link', frame, MOUNT)))
    last = {}
    for k in range(n):
        t = int(stamps[k])
        for topic in ('/imu', '/magnetic_field') + (('/vector',) if k % 7 == 3 else ()) + (
                ('/orientation',) if k % 150 == 75 else ()):
            stamp, bad = t, rng.random() < share
            if topic == '/imu':
                values = [0.0, 0.0, 0.0, 1.0, -1.0] + [0.0] * 8 + list(gyro[k]) + \
                    [1e-4] + [0.0] * 8 + list(acc[k]) + [1e-3] + [0.0] * 8
            elif topic == '/magnetic_field':
                values = list(mag[k]) + [1e-12] + [0.0] * 8
            elif topic == '/vector':
                values = [1.0, 2.0, 3.0]
            else:
                values = list(data['opt_quat'][start + k])
                if not np.isfinite(values).all():
                    values = [1.0, 0.0, 0.0, 0.0]
            what = rng.integers(0, 5) if bad else -1
            if what in (0, 1):
                values = mangle_values(rng, values, 0.3)
            elif what == 2:
                stamp = mangle_stamp(rng, t, last.get(topic, t))
            frame_id = frame if not (bad and what == 3) else rng.choice(['', 'elsewhere'])
            if topic == '/imu':
                raw = conv.encode_imu(stamp, frame_id, values)
            elif topic == '/magnetic_field':
                raw = bytes(conv.encode_magnetic_field_rows(
                    [stamp], frame_id, [values[:3]], np.array([values[3:]]))[0])
            elif topic == '/vector':
                raw = conv.encode_vector3_stamped(stamp, frame_id, values)
            else:
                raw = conv.encode_quaternion_stamped(stamp, 'world', values)
            if bad and what == 4:
                raw = mangle_bytes(rng, raw)
            mangled += bad
            last[topic] = stamp
            records.append((topic, t + len(records) % 3, raw))
        if k == n // 2 and rng.random() < 0.5:        # static transforms again: changed
            records.append(('/tf_static', t, conv.encode_tf_message(
                0, 'base_link', frame, mangle_values(rng, MOUNT, 0.5))))
    return records, mangled


def write(path, records, storage):
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for topic, bag_ns, raw in sorted(records, key=lambda r: r[1]):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, TYPES[topic], typestore=STORE)
            writer.write(conns[topic], bag_ns, raw)
    return path


def check_finite(out):
    for topic, rows in out.items():
        for _, msg in rows:
            if topic == '/attitude':
                q = np.array([msg.quaternion.w, msg.quaternion.x, msg.quaternion.y,
                              msg.quaternion.z])
                assert np.isfinite(q).all() and abs(np.linalg.norm(q) - 1.0) < 1e-12
            elif topic in ('/rpy', '/vector_rotated', '/angular_velocity',
                           '/acceleration_world'):
                assert np.isfinite([msg.vector.x, msg.vector.y, msg.vector.z]).all(), topic
            elif topic == '/attitude_imu':
                values = np.concatenate([
                    [msg.orientation.x, msg.orientation.y, msg.orientation.z,
                     msg.orientation.w], msg.orientation_covariance,
                    [msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z],
                    msg.angular_velocity_covariance,
                    [msg.linear_acceleration.x, msg.linear_acceleration.y,
                     msg.linear_acceleration.z], msg.linear_acceleration_covariance])
                assert np.isfinite(values).all(), values
            elif topic == '/attitude_matrix':
                assert np.isfinite(msg.data).all()


@pytest.mark.parametrize('seed', SEEDS)
def test_a_mangled_recording_in_a_drawn_mode(tmp_path, seed):
    rng = np.random.default_rng(1000 + seed)
    records, mangled = recording(seed)
    assert mangled > 0
    bag = write(tmp_path / 'in', records, ['sqlite3', 'mcap'][seed % 2])
    mode = MODES[seed % len(MODES)]
    args = [arg for name, value in mode.items() for arg in (
        '-p', f'{name}:={str(value).lower() if isinstance(value, bool) else value}')]
    options = []
    if mode['imu_mode'] == 'fused' and rng.random() < 0.4:
        options.append('--smooth')
    if rng.random() < 0.4:
        options += ['--start', f'+{rng.uniform(0, 3):.3f}', '--end', f'+{rng.uniform(3, 7):.3f}']
    if rng.random() < 0.4:
        options.append('--keep-inputs')
    out = tmp_path / 'out'
    run = tool('process', bag, out, *args, *options)
    assert 'Traceback' not in run.stderr and 'Warning' not in run.stderr, run.stderr
    assert run.returncode in (0, 2), run.stderr
    if run.returncode == 2:
        assert len(run.stderr.strip().splitlines()) == 1, run.stderr
        assert not out.exists()
        return
    types = {'/attitude': 'geometry_msgs/msg/QuaternionStamped',
             '/attitude_imu': 'sensor_msgs/msg/Imu',
             '/attitude_matrix': 'std_msgs/msg/Float64MultiArray'}
    got = {topic: [(t, STORE.deserialize_cdr(raw, types.get(
        topic, 'geometry_msgs/msg/Vector3Stamped'))) for t, raw in rows]
        for topic, rows in raw_bag(out).items() if topic not in TYPES and topic != '/tf'}
    check_finite(got)
    summary = run.stdout
    assert 'read ' in summary and 'wrote ' in summary
    # the batch path and the per-message path agree on every message's outcome
    settings = Settings(**mode)
    names = {'/imu': 'imu', '/magnetic_field': 'magnetic_field', '/tf_static': 'tf_static',
             '/vector': 'vector', '/orientation': 'orientation'}
    if not settings.mounting_from_tf:
        records = [r for r in records if r[0] != '/tf_static']
    ordered = sorted(records, key=lambda r: r[1])
    run_names = [names[t] for t, _, _ in ordered]
    raws = [raw for _, _, raw in ordered]
    times = [t for _, t, _ in ordered]
    one, many = AttitudeEngine(settings), AttitudeEngine(settings)
    attitudes = []
    with np.errstate(over='raise', invalid='raise', divide='raise'):
        for name, raw, t in zip(run_names, raws, times):
            try:
                o = one.feed(name, raw, lambda t=t: t)
            except Rejected:
                continue
            if o is not None and o.vector is None:
                attitudes.append(o.attitude)
        batch = feed_many(many, run_names, raws, times)
    assert one.stats == many.stats
    for name, stats in one.stats.items():
        assert stats.received == stats.accepted + stats.rejected + stats.ignored + stats.queued
    rows = batch.attitude[~batch.is_vector]
    assert len(rows) == len(attitudes)
    np.testing.assert_allclose(rows, np.array(attitudes).reshape(-1, 4), rtol=0, atol=1e-9)


# -- the live node, fed the same mangled messages raw over DDS --------------------------

def param_text(value):
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, list):
        return '[' + ', '.join(repr(float(v)) for v in value) + ']'
    return str(value)


@pytest.mark.ros
@pytest.mark.parametrize('mode', [1, 2, 3],
                         ids=['fused_mag_imu', 'fused_mag_mounting', 'fused_mounting_bias'])
def test_the_live_node_takes_mangled_raw_messages_of_the_newer_inputs(
        start_node, make_client, mode):
    # the node in a newer mode, fed a mangled recording as raw bytes (the messages a
    # driver could send, and bytes no driver would): it stays up, prints no traceback,
    # publishes only finite attitudes, and its diagnostics account for every message
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from ros_harness import diagnostics_values, RELIABLE_ALL
    settings = MODES[mode]
    records, _ = recording(40 + mode, n=400)
    records = [r for r in records if len(r[2]) > 0]     # no empty payload (RELIABILITY.md)
    node = start_node({k: param_text(v) for k, v in settings.items()})
    client = make_client(node.namespace, inputs=[], outputs=['attitude', 'rpy'])
    latched = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST, depth=100,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    from ros_harness import Client
    pubs = {topic: client.node.create_publisher(
        Client.INPUTS[topic[1:]], topic if topic == '/tf_static' else topic[1:],
        latched if topic == '/tf_static' else RELIABLE_ALL) for topic in TYPES}
    seen = []
    client.node.create_subscription(DiagnosticArray, '/diagnostics', seen.append, 10)
    client.spin_until(lambda: all(p.get_subscription_count() for t, p in pubs.items()
                                  if t != '/tf_static' or settings.get('mounting_from_tf')),
                      timeout=30, what='the node subscribed to every input')
    sent = {}
    for topic, _, raw in sorted(records, key=lambda r: r[1]):
        if topic == '/tf_static' and not settings.get('mounting_from_tf'):
            continue
        pubs[topic].publish(raw)
        sent[topic[1:]] = sent.get(topic[1:], 0) + 1
        client.executor.spin_once(timeout_sec=0)

    def counted():
        values = diagnostics_values(seen, node.namespace)
        return all(values.get(f'{name} received') == str(n) for name, n in sent.items())
    try:
        client.spin_until(counted, timeout=60, what=f'diagnostics counting {sent}')
    except AssertionError as exc:
        raise AssertionError(f'{exc}; the node counted '
                             f'{diagnostics_values(seen, node.namespace)}\n{node.log}') from None
    values = diagnostics_values(seen, node.namespace)
    for name, n in sent.items():
        parts = [int(values.get(f'{name} {k}', 0))
                 for k in ('accepted', 'rejected', 'ignored', 'queued')]
        assert sum(parts) == n, (name, values)
    outputs = int(values['outputs'])
    client.wait_for('attitude', outputs, timeout=30)
    q = np.array([(m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z)
                  for m in client.received['attitude']])
    assert len(q) == outputs > 0
    assert np.isfinite(q).all() and np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    client.wait_for('rpy', outputs, timeout=30)
    assert np.isfinite([(m.vector.x, m.vector.y, m.vector.z)
                        for m in client.received['rpy']]).all()
    assert node.proc.poll() is None, node.log
    assert node.stop() == 0
    assert 'Traceback' not in node.log and 'Warning:' not in node.log, node.log
