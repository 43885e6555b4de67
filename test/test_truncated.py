"""
Messages cut short or with bytes flipped: rejected whole, never half accepted.

A message is decoded and checked completely, every field any output may read included,
before anything is accepted (``decode`` and ``decode_rows`` alike). These tests cut a valid
message of every input type at every byte, and flip bytes of it, with every output on and
non-identity frames, through the engine one by one, through the batch path, through the
real ``attitude_tool process`` and through the live node over DDS.
"""

from bag_factory import (imu, matrix, orientation_msg, ORIENTATION_MSGTYPES, quaternion,
                         read_bag, SEC, STORE, vector, write_bag)
from helpers import tool
from hypothesis import given, HealthCheck, Phase, settings as hsettings
from hypothesis import strategies as st
import numpy as np
import pytest
from quat_tools import core
from quat_tools.engine import AttitudeEngine, Ignored, Queued, Rejected
from quat_tools.parameters import Settings

# every output on, a mounted NED sensor with a gyro bias: every field of every input read
ALL_OUT = dict(publish_tf=True, publish_imu=True, publish_angular_velocity=True)
FRAMED = dict(ALL_OUT, input_convention='ned_frd', mounting_rotation=[0.5, 0.5, -0.5, 0.5],
              gyro_bias=[0.01, -0.02, 0.0])
NODE_PARAMS = {k: str(v).lower() if isinstance(v, bool) else str(v).replace(' ', '')
               for k, v in FRAMED.items()}
PARAMS = [f'{k}:={v}' for k, v in NODE_PARAMS.items()]
CDR_REASONS = {'undecodable', 'oversized', 'wrong_size', 'wrong_layout'}

# kind -> (topic, message type, orientation_type)
KINDS = {**{kind: ('orientation', msgtype, kind)
            for kind, msgtype in ORIENTATION_MSGTYPES.items()},
         'increment': ('increment', 'geometry_msgs/msg/QuaternionStamped', None),
         'Imu': ('imu', 'sensor_msgs/msg/Imu', None),
         'Float64MultiArray': ('rotation_matrix', 'std_msgs/msg/Float64MultiArray', None),
         'Vector3Stamped': ('vector', 'geometry_msgs/msg/Vector3Stamped', None)}


def valid(kind, k):
    """Return the k-th valid message of kind (stamp (k + 1) * 10 ms), serialized."""
    ns = SEC + (k + 1) * 10_000_000
    q = core.from_axis_angle([0.3, 1.0, 0.4], 0.05 * k)
    topic, msgtype, _ = KINDS[kind]
    if kind in ORIENTATION_MSGTYPES:
        msg = orientation_msg(kind, q, ns, seed=k)
    elif kind == 'increment':
        msg = quaternion(core.from_axis_angle([0.0, 0.0, 1.0], 0.01), ns)
    elif kind == 'Imu':
        msg = imu(ns, omega=(0.1, -0.2, 0.3), q=q)
        msg.linear_acceleration.z = 9.81
        msg.angular_velocity_covariance[:] = np.arange(1.0, 10.0) * 1e-4
        msg.linear_acceleration_covariance[:] = np.arange(1.0, 10.0) * 1e-3
    elif kind == 'Float64MultiArray':
        msg = matrix(core.to_matrix(q).ravel())
    else:
        msg = vector([1.0, 2.0, 3.0], ns, 'base_link')
    return bytes(STORE.serialize_cdr(msg, msgtype))


def engine(kind, **extra):
    _, _, orientation_type = KINDS[kind]
    config = dict(FRAMED, **extra)
    if orientation_type:
        config['orientation_type'] = orientation_type
    if kind == 'Vector3Stamped':        # each by the latest attitude: none waits
        config['vector_timing'] = 'latest'
    return AttitudeEngine(Settings(**config))


def attitude_first(kind):
    """Return the serialized orientation that gives vectors an attitude (for Vector3Stamped)."""
    return bytes(STORE.serialize_cdr(quaternion([1.0, 0.0, 0.0, 0.0], SEC),
                                     'geometry_msgs/msg/QuaternionStamped'))


def outcome(e, topic, raw):
    try:
        return e.feed(topic, raw, lambda: 5 * SEC)
    except (Ignored, Queued):
        raise
    except Rejected as exc:
        return exc


@pytest.mark.parametrize('kind', list(KINDS))
def test_every_truncation_is_rejected_one_by_one_and_in_a_block(kind):
    """Cut at every byte: undecodable (or a size reason), the state untouched, both paths."""
    topic = KINDS[kind][0]
    raws, cuts = [], []
    for k in range(len(valid(kind, 0))):
        whole = valid(kind, 2 * k)
        raws += [whole, valid(kind, 2 * k + 1)[:k]]
        cuts.append(k)
    single, batched = engine(kind), engine(kind)
    if topic == 'vector':
        for e in (single, batched):
            e.feed('orientation', attitude_first(kind), lambda: 0)
    before = None
    for j, raw in enumerate(raws):
        out = outcome(single, topic, raw)
        if j % 2:
            assert isinstance(out, Rejected), (kind, len(raw))
            assert out.reason in CDR_REASONS, (kind, len(raw), out)
            assert np.array_equal(single.attitude, before)
        else:
            assert not isinstance(out, Rejected), (kind, out)
        before = single.attitude
    stats = single.stats[topic]
    assert stats.rejected == len(cuts) and stats.accepted == len(cuts)
    result = batched.feed_many([topic] * len(raws), raws, [5 * SEC] * len(raws))
    assert batched.stats == single.stats
    assert np.array_equal(batched.attitude, single.attitude)
    assert len(result.index) == len(cuts)


def truncation_bag(path, kind, storage):
    """A bag of valid messages of kind, each followed by one cut at the next byte."""
    topic = KINDS[kind][0]
    records = []
    if topic == 'vector':
        records.append(('/orientation', SEC, attitude_first(kind)))
    n = len(valid(kind, 0))
    for k in range(n):
        records.append((f'/{topic}', 2 * SEC + 2 * k, valid(kind, 2 * k)))
        records.append((f'/{topic}', 2 * SEC + 2 * k + 1, valid(kind, 2 * k + 1)[:k]))
    from rosbags.rosbag2 import StoragePlugin, Writer
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    types = {f'/{topic}': KINDS[kind][1], '/orientation': KINDS[kind][1]
             if topic == 'orientation' else 'geometry_msgs/msg/QuaternionStamped'}
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for name, bag_ns, raw in records:
            if name not in conns:
                conns[name] = writer.add_connection(name, types[name], typestore=STORE)
            writer.write(conns[name], bag_ns, raw)
    return n


def rejected_lines(stdout):
    """Return {(topic, reason): count} of attitude_tool process's summary."""
    out = {}
    for line in stdout.splitlines():
        if line.startswith('  /') and ': ' in line:
            topic, rest = line.strip().split(': ', 1)
            reason, count = rest.rsplit(' ', 1)
            out[(topic, reason)] = int(count)
    return out


@pytest.mark.parametrize('kind', list(KINDS))
def test_process_rejects_every_truncation_of_every_type(tmp_path, kind):
    """The acceptance: exit 0, no traceback, every cut message rejected, the others out."""
    topic = KINDS[kind][0]
    storage = 'mcap' if len(kind) % 2 else 'sqlite3'
    n = truncation_bag(tmp_path / 'in', kind, storage)
    params = sum((['-p', p] for p in PARAMS), [])
    if topic == 'vector':
        params += ['-p', 'vector_timing:=latest']
    run = tool('process', tmp_path / 'in', tmp_path / 'out', '--quiet', *params)
    assert run.returncode == 0, run.stderr
    assert 'Traceback' not in run.stderr
    run = tool('process', tmp_path / 'in', tmp_path / 'out2', *params)
    assert run.returncode == 0, run.stderr
    reasons = rejected_lines(run.stdout)
    assert sum(reasons.values()) == n, run.stdout
    assert {t for t, _ in reasons} == {f'/{topic}'}
    assert {r for _, r in reasons} <= CDR_REASONS
    out = read_bag(tmp_path / 'out')
    if topic == 'vector':
        assert len(out['/vector_rotated']) == n
    else:
        assert len(out['/attitude']) == len(out['/attitude_imu']) == n
        assert len(out['/tf']) == n
        assert len(out['/angular_velocity']) == n - 1


def mangle(data, raw):
    raw = bytearray(raw)
    for _ in range(data.draw(st.integers(1, 4))):
        edit = data.draw(st.sampled_from(['flip', 'cut', 'cut_flip']))
        if edit in ('flip', 'cut_flip') and raw:
            at = data.draw(st.integers(0, len(raw) - 1))
            raw[at] ^= data.draw(st.integers(1, 255))
        if edit in ('cut', 'cut_flip') and raw:
            raw = raw[:data.draw(st.integers(0, len(raw) - 1))]
    return bytes(raw)


@pytest.mark.parametrize('kind', list(KINDS))
@hsettings(max_examples=25, deadline=None, derandomize=True,
           phases=[Phase.explicit, Phase.generate])
@given(data=st.data())
def test_flipped_and_cut_bytes_never_raise_and_account(kind, data):
    """Flips and cuts with every output switch drawn: outcomes of feed == feed_many."""
    topic = KINDS[kind][0]
    switches = {k: data.draw(st.booleans()) for k in ALL_OUT}
    raws = [valid(kind, k) for k in range(12)]
    for k in data.draw(st.lists(st.integers(0, 11), min_size=1, max_size=6)):
        raws[k] = mangle(data, raws[k])
    single, batched = engine(kind, **switches), engine(kind, **switches)
    if topic == 'vector':
        for e in (single, batched):
            e.feed('orientation', attitude_first(kind), lambda: 0)
    for raw in raws:
        try:
            outcome(single, topic, raw)
        except (Ignored, Queued):
            pass
    batched.feed_many([topic] * len(raws), raws, [5 * SEC] * len(raws))
    assert batched.stats == single.stats
    stats = single.stats[topic]
    assert stats.received == stats.accepted + stats.rejected + stats.ignored + stats.queued
    assert np.array_equal(batched.attitude, single.attitude)


@pytest.mark.ros
def test_the_live_node_with_every_output_keeps_running_through_truncated_imu(
        start_node, make_client):
    """Truncated Imu messages among valid ones: rejected, the valid ones published, exit 0."""
    node = start_node(NODE_PARAMS)
    client = make_client(node.namespace, outputs=['attitude', 'attitude_imu'])
    client.wait_for_node()
    n = 40
    for k in range(n):
        client.pub['imu'].publish(valid('Imu', 2 * k))
        cut = valid('Imu', 2 * k + 1)
        client.pub['imu'].publish(cut[:len(cut) - 1 - 7 * k])   # never empty (ENVIRONMENT)
    client.wait_for('attitude', n, timeout=30)
    client.wait_for('attitude_imu', n, timeout=30)
    assert node.proc.poll() is None, node.log
    assert node.stop() == 0, node.log
    assert 'Traceback' not in node.log
    assert node.log.count('undecodable') >= 1
