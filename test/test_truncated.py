"""
Messages cut short or with bytes flipped: rejected whole, never half accepted.

A message is decoded and checked completely, every field any output may read included,
before anything is accepted (``decode`` and ``decode_rows`` alike). These tests cut a valid
message of every input type at every byte, and flip bytes of it, with every output on and
non-identity frames, through the engine one by one, through the batch path, through the
real ``attitude_tool process`` and through the live node over DDS.
"""

from bag_factory import (imu, matrix, orientation_msg, ORIENTATION_MSGTYPES, quaternion,
                         read_bag, SEC, STORE, vector)
from helpers import tool
from hypothesis import given, HealthCheck, Phase, settings as hsettings
from hypothesis import strategies as st
import numpy as np
import pytest
from quat_tools import core
from quat_tools.batch import feed_many
from quat_tools.engine import AttitudeEngine, Ignored, Queued, Rejected
from quat_tools.parameters import Settings

# every output on, a mounted NED sensor with a gyro bias: every field of every input read
ALL_OUT = {'publish_tf': True, 'publish_imu': True, 'publish_angular_velocity': True}
FRAMED = dict(ALL_OUT, input_convention='ned_frd', mounting_rotation=[0.5, 0.5, -0.5, 0.5],
              gyro_bias=[0.01, -0.02, 0.0])
NODE_PARAMS = {k: str(v).lower() if isinstance(v, bool) else str(v).replace(' ', '')
               for k, v in FRAMED.items()}
PARAMS = [f'{k}:={v}' for k, v in NODE_PARAMS.items()]
MS = 10**6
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
    result = feed_many(batched, [topic] * len(raws), raws, [5 * SEC] * len(raws))
    assert batched.stats == single.stats
    assert np.array_equal(batched.attitude, single.attitude)
    assert len(result.index) == len(cuts)


@pytest.mark.parametrize('kind', list(KINDS))
def test_a_block_of_messages_cut_alike_is_rejected(kind):
    """All cut at the same byte (a driver's bug): the block's own layout is no message."""
    topic = KINDS[kind][0]
    whole = len(valid(kind, 0))
    for cut in sorted({whole - 1, whole - 8, whole // 2, 30}):
        single, batched = engine(kind), engine(kind)
        for e in (single, batched):      # an attitude for vectors, a time reference for rates
            first = attitude_first(kind) if topic == 'vector' else valid(kind, 0)
            e.feed('orientation' if topic == 'vector' else topic, first, lambda: 0)
        raws = [valid(kind, k)[:cut] for k in range(1, 61)]
        raws += [valid(kind, k) for k in range(61, 100)]
        result = feed_many(batched, [topic] * len(raws), raws, [5 * SEC] * len(raws))
        assert result.index.tolist() == list(range(60, 99)), (kind, cut)
        assert batched.stats[topic].by_reason.total() == 60, (kind, cut)
        for raw in raws:
            outcome(single, topic, raw)
        assert batched.stats == single.stats


def truncation_bag(path, kind, storage):
    """Write a bag of valid messages of kind, each followed by one cut at the next byte."""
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
    feed_many(batched, [topic] * len(raws), raws, [5 * SEC] * len(raws))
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


def mixed_records(data, orientation_kind):
    """Return valid messages of every input, in bag order, some mangled: (topic, ns, raw)."""
    kinds = [orientation_kind, 'increment', 'Imu', 'Float64MultiArray', 'Vector3Stamped']
    records = []
    for k in range(40):
        kind = kinds[k % len(kinds)]
        raw = valid(kind, k)
        if data.draw(st.integers(0, 3)) == 0:
            raw = mangle(data, raw)
        if raw:                         # an empty record stands for nothing
            records.append((KINDS[kind][0], 2 * SEC + k * MS, raw))
    return records


@hsettings(max_examples=12, deadline=None, derandomize=True,
           phases=[Phase.explicit, Phase.generate],
           suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_process_of_mangled_bags_of_every_input_accounts_for_every_message(
        tmp_path_factory, data):
    """Through processing.process (the bag tool's path), every output drawn on or off."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from quat_tools.bag import processing
    tmp = tmp_path_factory.mktemp('mangled')
    kind = data.draw(st.sampled_from(list(ORIENTATION_MSGTYPES)))
    records = mixed_records(data, kind)
    storage = data.draw(st.sampled_from(['sqlite3', 'mcap']))
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(tmp / 'in', version=9, storage_plugin=plugin) as writer:
        conns = {}
        for topic, bag_ns, raw in records:
            if topic not in conns:
                msgtype = (ORIENTATION_MSGTYPES[kind] if topic == 'orientation'
                           else next(t for n, t, _ in KINDS.values() if n == topic))
                conns[topic] = writer.add_connection(f'/{topic}', msgtype, typestore=STORE)
            writer.write(conns[topic], bag_ns, raw)
    config = dict(FRAMED, **{k: data.draw(st.booleans()) for k in ALL_OUT})
    sent = {}
    for topic, _, _ in records:
        sent[f'/{topic}'] = sent.get(f'/{topic}', 0) + 1
    try:
        summary = processing.process(tmp / 'in', tmp / 'out', Settings(**config))
    except processing.BagError as exc:
        # nothing gave an attitude: every topic read is named with what became of it
        assert 'no attitude from the messages read' in str(exc)
        for topic, n in sent.items():
            assert f'{topic} as {topic[1:]}: {n} read' in str(exc)
        assert not (tmp / 'out').exists()
        return
    assert dict(summary.read) == sent
    out = read_bag(tmp / 'out')
    rejected = {t: sum(r.values()) for t, r in summary.rejected.items()}
    accepted = {t: n - rejected.get(t, 0) - summary.ignored.get(t, 0) for t, n in sent.items()}
    attitudes = sum(accepted.get(f'/{t}', 0)
                    for t in ('orientation', 'increment', 'imu', 'rotation_matrix'))
    assert len(out.get('/attitude', [])) == attitudes
    assert len(out.get('/attitude_imu', [])) == (attitudes if config['publish_imu'] else 0)
    assert len(out.get('/vector_rotated', [])) == accepted.get('/vector', 0)
    for _, m in out.get('/attitude_imu', []):
        assert np.all(np.isfinite([m.angular_velocity.x, m.linear_acceleration.z]))


@pytest.mark.ros
def test_the_live_node_accounts_for_a_mangled_sample_of_every_input(start_node, make_client):
    """A seeded sample of the fuzz over DDS: every output on, framed; received adds up."""
    from diagnostic_msgs.msg import DiagnosticArray
    rng = np.random.default_rng(30)
    node = start_node(NODE_PARAMS)
    client = make_client(node.namespace, outputs=['attitude'])
    diagnostics = []
    client.node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, 10)
    client.wait_for_node()
    sent = {}
    kinds = ['QuaternionStamped', 'increment', 'Imu', 'Float64MultiArray', 'Vector3Stamped']
    for k in range(150):
        kind = kinds[k % len(kinds)]
        raw = bytearray(valid(kind, k))
        if rng.integers(3) == 0:
            raw = raw[:rng.integers(1, len(raw))]
        if rng.integers(3) == 0:
            raw[rng.integers(len(raw))] ^= int(rng.integers(1, 256))
        topic = KINDS[kind][0]
        client.pub[topic].publish(bytes(raw))
        sent[topic] = sent.get(topic, 0) + 1

    def values():
        for msg in reversed(diagnostics):
            for status in msg.status:
                if node.namespace in status.name:
                    return {kv.key: int(kv.value) for kv in status.values
                            if kv.value.lstrip('-').isdigit()}
        return {}

    client.spin_until(lambda: all(values().get(f'{t} received') == n for t, n in sent.items()),
                      timeout=30, what=f'diagnostics counting {sent}')
    v = values()
    for topic in sent:
        assert v[f'{topic} received'] == sum(
            v[f'{topic} {k}'] for k in ('accepted', 'rejected', 'ignored', 'queued'))
    assert node.proc.poll() is None, node.log
    assert node.stop() == 0, node.log
    assert 'Traceback' not in node.log
