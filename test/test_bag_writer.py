"""Bulk bag writing and the batch process, against rosbags' own writer and the node's rules."""

from bag_factory import imu, quaternion, SEC, tumble_records, vector, write_bag
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
import numpy as np
import pytest
from quat_tools import conversions as conv, core
from quat_tools.bag import processing, reading, writer as bag_writer
from quat_tools.engine import AttitudeEngine, Rejected
from quat_tools.outputs import OUTPUTS
from quat_tools.parameters import Settings
from rosbags.rosbag2 import Reader, StoragePlugin, Writer

STORAGES = ['sqlite3', 'mcap']


def contents(path):
    """Return every message of a bag as (topic, bag_ns, bytes) in read order, and metadata."""
    with Reader(path) as reader:
        messages = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
        meta = (sorted((c.topic, c.msgtype, c.msgcount) for c in reader.connections),
                reader.start_time, reader.duration, reader.message_count)
    return messages, meta


def mcap_contents(path):
    """Read an MCAP bag with the independent mcap library (indexes, then a linear scan)."""
    (file,) = path.glob('*.mcap')
    with open(file, 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        indexed = [(ch.topic, m.log_time, m.data) for _, ch, m in
                   reader.iter_messages(log_time_order=False)]
    with open(file, 'rb') as f:
        kinds = [type(r).__name__ for r in StreamReader(f, validate_crcs=True).records]
    return summary, indexed, kinds


def open_writer(path, storage, names=None):
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    writer = Writer(path, version=9, storage_plugin=plugin)
    writer.open()
    conns = {o.name: writer.add_connection(processing.OUTPUT_TOPICS[o.name], o.msgtype,
                                           typestore=reading.typestore())
             for o in OUTPUTS if names is None or o.name in names}
    return writer, conns


def calls(rng):
    """Return arguments of BagWriter.add: single groups and interleaved ones, some sizes."""
    out = []
    t = 5 * SEC
    for n, mixed in ((1, False), (7000, False), (3, False), (40000, True), (1, True),
                     (5000, 'shared'), (25000, False)):
        steps = rng.integers(1, 3, n) if mixed != 'shared' else rng.integers(0, 2, n)
        bag_ns = t + np.cumsum(steps) * 1000              # 'shared': repeated times
        t = int(bag_ns[-1]) + 1000
        q = rng.normal(size=(n, 4))
        vectors = rng.random(n) < 0.3 if mixed else np.full(n, n % 2 == 1)
        groups = []
        for rows in (~vectors, vectors):
            if not rows.any():
                continue
            if rows is vectors:
                names = ('vector_rotated',)
                parts = (conv.encode_vector3_stamped_rows(bag_ns[rows], 'world',
                                                          q[rows, :3]),)
            else:
                names = ('attitude', 'rpy', 'attitude_matrix')
                parts = (conv.encode_quaternion_stamped_rows(bag_ns[rows], 'world', q[rows]),
                         conv.encode_vector3_stamped_rows(bag_ns[rows], 'world', q[rows, 1:]),
                         conv.encode_matrix_3x3_rows(np.tile(q[rows], 3)[:, :9]))
            groups.append(bag_writer.Rows(names, bag_ns[rows], parts, np.flatnonzero(rows)))
        out.append(groups)
    return out


@pytest.mark.parametrize('storage', STORAGES)
def test_the_bulk_paths_are_in_use_with_the_installed_rosbags(tmp_path, storage):
    writer, _ = open_writer(tmp_path / 'b', storage)
    try:
        assert bag_writer.bulk_support(writer) == storage
    finally:
        writer.close()


@pytest.mark.parametrize('storage', STORAGES)
def test_bulk_writing_gives_the_bag_rosbags_writes_message_by_message(tmp_path, storage):
    adds = calls(np.random.default_rng(0))
    for name, bulk in (('bulk', True), ('plain', False)):
        writer, conns = open_writer(tmp_path / name, storage)
        sink = bag_writer.BagWriter(writer, conns, bulk=bulk)
        assert (sink.kind is not None) == bulk
        for groups in adds:
            sink.add(groups)
        sink.flush()
        writer.close()
    bulk, plain = contents(tmp_path / 'bulk'), contents(tmp_path / 'plain')
    assert len(bulk[0]) == sum(len(g.bag_ns) * len(g.names) for a in adds for g in a) > 1e5
    assert bulk == plain                       # the same messages, order and metadata
    if storage == 'mcap':
        summary, indexed, kinds = mcap_contents(tmp_path / 'bulk')
        ref_summary, ref_indexed, ref_kinds = mcap_contents(tmp_path / 'plain')
        assert indexed == ref_indexed
        assert summary.statistics == ref_summary.statistics
        assert len(summary.chunk_indexes) > 5
        assert kinds.count('Message') == len(bulk[0])
        assert kinds[-1] == 'Footer'


def test_every_mcap_message_index_entry_points_at_its_message(tmp_path):
    """Readers that seek by the MessageIndex (not by decoding whole chunks) find each one."""
    import struct
    from mcap.records import Chunk, MessageIndex
    writer, conns = open_writer(tmp_path / 'bulk', 'mcap')
    sink = bag_writer.BagWriter(writer, conns)
    assert sink.kind == 'mcap'
    for groups in calls(np.random.default_rng(1)):
        sink.add(groups)
    sink.flush()
    writer.close()
    (file,) = (tmp_path / 'bulk').glob('*.mcap')
    with open(file, 'rb') as f:
        records = list(StreamReader(f, validate_crcs=True, emit_chunks=True).records)
    chunk, checked = None, 0
    for record in records:
        if isinstance(record, Chunk):
            assert record.compression == ''
            chunk = record.data
        elif isinstance(record, MessageIndex):
            for log_time, offset in record.records:
                opcode, length, channel, _, time = struct.unpack_from('<BQHIQ', chunk, offset)
                assert (opcode, channel, time) == (0x05, record.channel_id, log_time)
                assert offset + 9 + length <= len(chunk)
                checked += 1
    assert checked == sum(len(g.bag_ns) * len(g.names) for a in calls(
        np.random.default_rng(1)) for g in a)


def reference_process(in_path, out_path, storage, parameters):
    """Apply the node's rules message by message and write message by message."""
    settings = Settings(**parameters)
    engine = AttitudeEngine(settings)
    frame = settings.base_frame
    # the outputs a node with these parameters publishes, named here, not from the table
    names = ['attitude', 'vector_rotated'] + ['rpy'] * settings.publish_rpy + [
        'attitude_matrix'] * settings.publish_matrix
    writer, conns = open_writer(out_path, storage, names)
    with Reader(in_path) as reader:
        chosen = reading.input_connections(reader, reading.DEFAULT_INPUT_TOPICS)
        name = {c.id: c.topic.lstrip('/') for c in chosen}
        for conn, bag_ns, raw in reader.messages(connections=chosen):
            try:
                outs = [engine.feed(name[conn.id], raw, lambda: bag_ns)]
            except Rejected:
                outs = []
            # vector_timing stamp: the vectors waiting for this attitude, after it
            for out in outs + engine.take_released():
                if out.vector is not None:
                    writer.write(conns['vector_rotated'], bag_ns,
                                 conv.encode_vector3_stamped(out.stamp_ns, frame, out.vector))
                    continue
                writer.write(conns['attitude'], bag_ns,
                             conv.encode_quaternion_stamped(out.stamp_ns, frame, out.attitude))
                if settings.publish_rpy:
                    writer.write(conns['rpy'], bag_ns,
                                 conv.encode_vector3_stamped(out.stamp_ns, frame, out.rpy))
                if settings.publish_matrix:
                    writer.write(conns['attitude_matrix'], bag_ns,
                                 conv.encode_matrix_3x3(out.matrix))
    engine.finish()                           # the vectors still waiting: rejected
    writer.close()
    return engine


def imu_records(rng, t0, n):
    """Return IMU rates at 1 kHz with vectors and orientations among them, and trouble."""
    records = []
    for k in range(n):
        t = t0 + k * 10**6
        stamp = t
        if k % 401 == 200:
            stamp = 0                                          # the bag time gives dt
        elif k % 577 == 300:
            stamp = t + 3 * SEC                                # a gap: bad_dt, restart
        omega = rng.normal(size=3) if k % 613 != 100 else [np.nan, 0.0, 0.0]
        q = core.from_axis_angle([0.0, 0.0, 1.0], 0.001 * k)
        records.append(('/imu', t, imu(stamp, omega, q, -1.0 if k % 997 == 5 else 0.0)))
        if k % 4 == 1:
            records.append(('/vector', t + 1, vector(rng.normal(size=3), t + 1)))
        if k % 50 == 25:
            records.append(('/orientation', t + 2, quaternion(q, t + 2)))
    return records


@pytest.mark.parametrize('parameters', [
    {}, {'imu_mode': 'orientation', 'increment_frame': 'base', 'base_frame': 'odom'},
    {'publish_rpy': False}, {'publish_matrix': False, 'publish_rpy': False},
    {'vector_timing': 'latest'}])
@pytest.mark.parametrize('storage', STORAGES)
def test_process_gives_what_the_node_rules_give_message_by_message(tmp_path, storage,
                                                                   parameters):
    records, _ = tumble_records()
    rng = np.random.default_rng(7)
    # a long run of orientations of random sign, with rejects and a stale stamp inside
    t = 2000 * SEC
    for k in range(3000):
        q = rng.normal(size=4) if k % 97 else [0.0, 0.0, 0.0, 0.0]
        stamp = t + k * 10**6 - (SEC // 2 if k % 541 == 0 else 0)
        records.append(('/orientation', t + k * 10**6, quaternion(q / np.linalg.norm(q)
                                                                  if k % 97 else q, stamp)))
    records += imu_records(rng, 3000 * SEC, 3000)
    bag = write_bag(tmp_path / 'in', records, storage=storage)
    engine = reference_process(bag, tmp_path / 'ref', storage, parameters)
    summary = processing.process(bag, tmp_path / 'out', Settings(**parameters))
    got, got_meta = contents(tmp_path / 'out')
    ref, ref_meta = contents(tmp_path / 'ref')
    assert got_meta == ref_meta
    assert [m[:2] for m in got] == [m[:2] for m in ref]
    doubles = {'/attitude': 4, '/rpy': 3, '/attitude_matrix': 9, '/vector_rotated': 3}
    for (topic, _, a), (_, _, b) in zip(got, ref):
        k = 8 * doubles[topic]
        assert a[:-k] == b[:-k]                               # headers and layouts
        # increments compose as a prefix product within a run: equal to rounding
        np.testing.assert_allclose(np.frombuffer(a[-k:]), np.frombuffer(b[-k:]), rtol=0,
                                   atol=1e-12)
    orientation_outputs = [(a, b) for (topic, t, a), (_, _, b) in zip(got, ref)
                           if topic == '/attitude' and 2000 * SEC <= t < 3000 * SEC]
    assert len(orientation_outputs) > 2900
    assert all(a == b for a, b in orientation_outputs)      # orientations: bit for bit
    rejected = {topic: dict(reasons) for topic, reasons in summary.rejected.items()}
    assert rejected == {f'/{name}': dict(stats.by_reason)
                        for name, stats in engine.stats.items() if stats.by_reason}
    assert rejected['/orientation']['stale'] == 5
    # the tumble's bag loop; in orientation mode each Imu stamped 3 s ahead is an attitude,
    # and the one after it a jump back (k % 577 == 300)
    gaps = len(range(300, 3000, 577))
    jumps = 1 + (gaps if parameters.get('imu_mode') == 'orientation' else 0)
    assert summary.time_jumps == engine.time_jumps == jumps
    reasons = ({'no_orientation'} if parameters.get('imu_mode') == 'orientation'
               else {'bad_dt', 'non_finite'})
    assert reasons <= set(rejected['/imu'])
    if parameters.get('imu_mode') != 'orientation':
        # each sample stamped 3 s ahead alone is refused: the stream goes on from the one
        # before it (imu_records: k % 577 == 300)
        assert rejected['/imu']['bad_dt'] == gaps
    assert summary.read['/imu'] == 3000
