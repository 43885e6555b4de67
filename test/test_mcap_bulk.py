"""
MCAP files read in bulk (quat_tools.bag.mcap_bulk): rosbags' messages, blocks and errors.

The bulk path must give what rosbags' generator gives through ``reading.messages`` and
``read_block``: the same messages in the same order, cut into the same blocks, on files
as rosbags writes them and as the ``mcap`` library (rosbag2's) writes them: many chunks,
chunks that overlap in time, equal times across chunks, lz4 and zstd chunks with CRCs,
files without a chunk index, split bags, message compression. A damaged chunk is a
one-line BagError, and through the real ``attitude_tool process`` one line and exit 2.
"""

import struct

from bag_factory import quaternion, SEC, STORE, write_bag
from helpers import tool
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer as McapWriter
import numpy as np
import pytest
from quat_tools import core
from quat_tools.bag import mcap_bulk, reading
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

QUAT = 'geometry_msgs/msg/QuaternionStamped'
VEC = 'geometry_msgs/msg/Vector3Stamped'


def records(n=400, seed=0, shuffle=0, ties=False):
    """Return [(topic, bag_ns, raw)] of two topics; shuffle: bag times this far out of order."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        ns = SEC + k * 10_000_000
        if shuffle:
            ns += int(rng.integers(-shuffle, shuffle + 1)) * 10_000_000
        if ties:
            ns = SEC + (k // 7) * 10_000_000            # runs of equal bag times
        q = core.from_axis_angle([0.2, 0.5, 1.0], 0.01 * k)
        out.append(('/orientation', ns, bytes(STORE.serialize_cdr(quaternion(q, ns), QUAT))))
        if k % 3 == 0:
            vec = STORE.types[VEC](header=quaternion(q, ns).header,
                                   vector=STORE.types['geometry_msgs/msg/Vector3'](
                                       x=1.0, y=float(k), z=0.5))
            out.append(('/vector', ns + 1, bytes(STORE.serialize_cdr(vec, VEC))))
    return out


def rosbags_bag(path, recs, compression=None):
    """Write recs with rosbags' MCAP writer, compressed (a CompressionMode) or not."""
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if compression:
        writer.set_compression(compression, CompressionFormat.ZSTD)
    with writer:
        conns = {}
        for topic, ns, raw in recs:
            if topic not in conns:
                conns[topic] = writer.add_connection(
                    topic, QUAT if topic == '/orientation' else VEC, typestore=STORE)
            writer.write(conns[topic], ns, raw)
    return path


def rewritten(path, compression, chunk_size, index=True, crc=True, flush_after=()):
    """
    Rewrite a bag's MCAP file with the mcap library (rosbag2's writer) and return it.

    flush_after: the indexes of the messages after which a chunk ends.
    """
    file = next(path.glob('*.mcap'))
    with file.open('rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        messages = list(reader.iter_messages(log_time_order=False))
    with file.open('wb') as f:
        writer = McapWriter(f, chunk_size=chunk_size, compression=compression,
                            use_chunking=True,
                            index_types=IndexType.ALL if index else IndexType.NONE,
                            repeat_channels=index, repeat_schemas=index,
                            use_statistics=index, use_summary_offsets=index,
                            enable_crcs=crc)
        writer.start(profile=header.profile, library='test')
        ids = {}
        for schema in summary.schemas.values():
            ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
        for channel in summary.channels.values():
            ids[('c', channel.id)] = writer.register_channel(
                channel.topic, channel.message_encoding, ids[channel.schema_id],
                channel.metadata)
        for k, (_, channel, message) in enumerate(messages):
            writer.add_message(ids[('c', channel.id)], message.log_time, message.data,
                               message.publish_time, message.sequence)
            if k in flush_after:
                writer.flush()
        writer.finish()
    return path


def chunks_of(bag):
    """Return the chunk index entries rosbags reads from a bag's (first) MCAP file."""
    reader = reading.open_reader(bag)
    try:
        return list(reader.storage.storages[0].chunks)
    finally:
        reader.close()


def generic(reader, connections):
    """Return the blocks that rosbags' generator gives, as [(id, bag_ns, bytes)] lists."""
    stream = reading.messages(reader, connections)
    out = []
    while True:
        block = reading.read_block(reader, stream)
        if not block:
            return out
        out.append([(c.id, int(t), bytes(r)) for c, t, r in block])


def bulk(reader, connections):
    """Return the blocks of reading.blocks, as generic gives them."""
    return [[(int(i), int(t), bytes(r)) for i, t, r in zip(b.ids, b.bag_ns, b.raws)]
            for b in reading.blocks(reader, connections)]


def both(path, topics=None):
    reader = reading.open_reader(path)
    try:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        assert all(mcap_bulk.indexed(s) or not s.chunks for s in reader.storage.storages)
        return generic(reader, conns), bulk(reader, conns)
    finally:
        reader.close()


@pytest.fixture(params=[(32768, 16 * 2**20), (50, 16 * 2**20), (10**6, 700)],
                ids=['defaults', 'by count', 'by bytes'])
def bounds(request, monkeypatch):
    monkeypatch.setattr(reading, 'READ_BLOCK', request.param[0])
    monkeypatch.setattr(reading, 'READ_BYTES', request.param[1])
    return request.param


CASES = {
    'rosbags': {},
    'out of order': {'shuffle': 30},
    'equal times': {'ties': True},
}


@pytest.mark.parametrize('case', list(CASES))
def test_rosbags_files_give_rosbags_blocks(tmp_path, case, bounds):
    bag = rosbags_bag(tmp_path / 'bag', records(**CASES[case]))
    want, got = both(bag)
    assert sum(map(len, want)) == 534 and got == want


@pytest.mark.parametrize('compression', [CompressionType.NONE, CompressionType.LZ4,
                                         CompressionType.ZSTD])
@pytest.mark.parametrize('case', list(CASES))
def test_many_small_chunks_of_the_mcap_library_give_rosbags_blocks(tmp_path, case,
                                                                   compression, bounds):
    bag = rewritten(rosbags_bag(tmp_path / 'bag', records(**CASES[case])), compression,
                    chunk_size=2000)
    chunks = chunks_of(bag)
    starts = [c.message_start_time for c in chunks]
    assert len(chunks) > 20
    if case == 'out of order':             # chunks whose time ranges overlap
        assert any(b.message_start_time <= a.message_end_time
                   for a, b in zip(chunks, chunks[1:]))
    if case == 'equal times':              # the same time in two chunks
        assert len(set(starts)) < len(starts) or any(
            a.message_end_time == b.message_start_time for a, b in zip(chunks, chunks[1:]))
    want, got = both(bag)
    assert sum(map(len, want)) == 534 and got == want
    only, got_only = both(bag, topics={'/vector'})
    assert got_only == only and {i for block in only for i, _, _ in block} == {2}


def test_a_later_chunk_that_starts_earlier_keeps_rosbags_order(tmp_path):
    # chunk A (first in the file): a message at 5 s; chunk B (after it): 1 s and 5 s.
    # rosbags orders equal times by the chunk's offset: A's 5 s before B's 5 s, so B's
    # 5 s waits for A though B's range starts first.
    recs = records(n=6)
    orientation = [r for r in recs if r[0] == '/orientation']
    vector = [r for r in recs if r[0] == '/vector']
    crafted = [('/orientation', 5 * SEC, orientation[0][2]),
               ('/orientation', SEC, orientation[1][2]), ('/vector', 5 * SEC, vector[0][2])]
    bag = rewritten(rosbags_bag(tmp_path / 'bag', crafted), CompressionType.NONE,
                    chunk_size=10**6, flush_after={0})
    chunks = chunks_of(bag)
    assert [(c.message_start_time, c.message_end_time) for c in chunks] == [
        (5 * SEC, 5 * SEC), (SEC, 5 * SEC)]
    want, got = both(bag)
    assert got == want
    assert [(i, t) for block in got for i, t, _ in block] == [(1, SEC), (1, 5 * SEC), (2, 5 * SEC)]


def test_a_block_ends_at_the_message_that_reaches_the_byte_bound(tmp_path, monkeypatch):
    bag = rosbags_bag(tmp_path / 'bag', records(n=100))
    length = len(records(n=1)[0][2])                  # every orientation message's size
    monkeypatch.setattr(reading, 'READ_BYTES', 7 * length)
    want, got = both(bag, topics={'/orientation'})
    assert [len(b) for b in got] == [len(b) for b in want] == [7] * 14 + [2]
    assert got == want


def test_a_message_record_shorter_than_its_fields_is_an_error(tmp_path):
    bag, file, start, size = chunk_records(tmp_path)
    data = bytearray(file.read_bytes())
    at = start
    while data[at] != mcap_bulk.MESSAGE:
        at += 9 + struct.unpack_from('<Q', data, at + 1)[0]
    length = struct.unpack_from('<Q', data, at + 1)[0]
    # the message's record 21 bytes long, the rest of it an unknown record (skipped)
    data[at + 1:at + 9] = struct.pack('<Q', 21)
    data[at + 30] = 0x7F
    data[at + 31:at + 39] = struct.pack('<Q', length - 21 - 9)
    file.write_bytes(bytes(data))
    assert agree(bag) == 'error'
    reader = reading.open_reader(bag)
    with pytest.raises(reading.BagError, match='shorter than 22 bytes'):
        bulk(reader, list(reader.connections))
    reader.close()


def test_a_file_without_a_chunk_index_is_read_by_rosbags(tmp_path):
    bag = rewritten(rosbags_bag(tmp_path / 'bag', records()), CompressionType.ZSTD,
                    chunk_size=2000, index=False)
    assert not chunks_of(bag)
    want, got = both(bag)
    assert sum(map(len, want)) == 534 and got == want


def test_split_and_message_compressed_bags(tmp_path, bounds):
    recs = records(n=300)
    split = tmp_path / 'split'
    split.mkdir()
    files = []
    for k in range(3):                           # three files of one bag, then one bag
        part = rosbags_bag(tmp_path / f'part{k}', recs[k * 134:(k + 1) * 134])
        file = next(part.glob('*.mcap'))
        files.append(split / f'split_{k}.mcap')
        file.rename(files[-1])
    whole = rosbags_bag(tmp_path / 'whole', recs)
    text = (whole / 'metadata.yaml').read_text().replace(
        '  - whole.mcap', '\n'.join(f'  - split_{k}.mcap' for k in range(3)))
    (split / 'metadata.yaml').write_text(text)
    want, got = both(split)
    assert len(reading.open_reader(split).storage.storages) == 3
    assert sum(map(len, want)) == len(recs) and got == want
    assert [m for block in got for m in block] == [m for block in both(whole)[1] for m in block]
    compressed = rosbags_bag(tmp_path / 'zstd', recs, compression=CompressionMode.MESSAGE)
    want, got = both(compressed)
    assert got == want and [m for b in got for m in b] == [m for b in both(whole)[0] for m in b]


COUNTED = 80                  # the messages of chunk_bag's file


def chunk_bag(tmp_path, compression=CompressionType.NONE, crc=False):
    """Return (bag, its file, its one chunk) of 60 samples (a zero CRC by default)."""
    bag = rewritten(rosbags_bag(tmp_path / 'bag', records(n=60)), compression,
                    chunk_size=10**6, crc=crc)
    return bag, next(bag.glob('*.mcap')), chunks_of(bag)[0]


def chunk_records(tmp_path):
    """Return (bag, its file, the offset and size of its one chunk's records), no CRC."""
    bag, file, chunk = chunk_bag(tmp_path)
    start = chunk.chunk_start_offset + 9 + 40 + len(chunk.compression)
    return bag, file, start, chunk.uncompressed_size


def agree(path):
    """
    Check that the bulk path reads what rosbags reads, or fails where rosbags fails.

    Where rosbags skips what follows a record whose length runs past its chunk (it seeks
    past the end without a word, and check_counts then says the files miss messages),
    the bulk path says so at once: an error against fewer messages than counted.
    Return the bulk path's outcome: 'read' or 'error'.
    """
    first, second = outcome(path)
    if second[0] == 'read':
        assert first == second
    else:
        assert 'corrupt or truncated' in second[1] and '\n' not in second[1]
        assert first[0] == 'error' or len(first[1]) < COUNTED, (first, second)
    return second[0]


def outcome(path):
    """Return ('error', text) or ('read', messages) of one path, generic and bulk."""
    results = []
    for read in (generic, bulk):
        try:
            reader = reading.open_reader(path)
        except reading.BagError as exc:
            results.append(('unopened', str(exc)))
            continue
        try:
            results.append(('read', [m for b in read(reader, list(reader.connections))
                                     for m in b]))
        except reading.BagError as exc:
            results.append(('error', str(exc)))
        finally:
            reader.close()
    return results


def test_damaged_records_are_one_line_errors_as_rosbags_s(tmp_path):
    bag, file, start, size = chunk_records(tmp_path)
    clean = file.read_bytes()
    # every record's length field: too short, past the end, huge
    positions, at = [], 0
    while at < size:
        positions.append(start + at)
        at += 9 + struct.unpack_from('<Q', clean, start + at + 1)[0]
    assert len(positions) > 60
    seen = set()
    for position in positions[::3]:
        for value in (0, 5, 21, size, 2**63, 2**64 - 1):
            data = bytearray(clean)
            data[position + 1:position + 9] = struct.pack('<Q', value)
            file.write_bytes(bytes(data))
            seen.add(agree(bag))
    assert 'error' in seen
    # a time beyond 2^63 ns: refused, not wrapped
    data = bytearray(clean)
    first_message = next(p for p in positions if clean[p] == mcap_bulk.MESSAGE)
    data[first_message + 15:first_message + 23] = struct.pack('<Q', 2**63 + 5)
    file.write_bytes(bytes(data))
    reader = reading.open_reader(bag)
    with pytest.raises(reading.BagError, match='beyond 2\\^63'):
        bulk(reader, list(reader.connections))
    reader.close()


def test_flipped_bytes_in_a_chunk_never_raise_anything_but_bagerror(tmp_path):
    bag, file, start, size = chunk_records(tmp_path)
    clean = file.read_bytes()
    rng = np.random.default_rng(11)
    kinds = set()
    for _ in range(150):
        data = bytearray(clean)
        for at in rng.integers(start, start + size, size=int(rng.integers(1, 6))):
            data[int(at)] = int(rng.integers(0, 256))
        file.write_bytes(bytes(data))
        kinds.add(agree(bag))
    assert kinds == {'read', 'error'}


def test_a_crc_that_does_not_match_is_one_line_and_exit_2(tmp_path):
    bag, file, chunk = chunk_bag(tmp_path, CompressionType.LZ4, crc=True)
    data = bytearray(file.read_bytes())
    data[chunk.chunk_start_offset + 9 + 24] ^= 0xFF              # the chunk's CRC
    file.write_bytes(bytes(data))
    run = tool('process', bag, tmp_path / 'out')
    assert run.returncode == 2 and 'Traceback' not in run.stderr, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and 'corrupt or truncated' in lines[0] and 'checksum' in lines[0]
    assert not (tmp_path / 'out').exists()


def test_process_of_a_bulk_read_bag_is_the_bag_of_one_read_by_rosbags(tmp_path):
    recs = records(n=300, shuffle=5)
    plain = rosbags_bag(tmp_path / 'plain', recs)
    chunked = rewritten(rosbags_bag(tmp_path / 'chunked', recs), CompressionType.ZSTD,
                        chunk_size=3000)
    for bag in (plain, chunked):
        run = tool('process', bag, tmp_path / f'out_{bag.name}', '--storage', 'sqlite3')
        assert run.returncode == 0, run.stderr
    raw = {}
    for name in ('plain', 'chunked'):
        reader = reading.open_reader(tmp_path / f'out_{name}')
        raw[name] = [(c.topic, t, bytes(r)) for c, t, r in
                     reading.messages(reader, list(reader.connections))]
        reader.close()
    assert raw['plain'] == raw['chunked'] and len(raw['plain']) > 600


def test_an_input_bag_of_the_factory_still_reads(tmp_path):
    records_ = [('/orientation', k, quaternion([1.0, 0.0, 0.0, 0.0], (k + 1) * SEC))
                for k in range(5)]
    bag = write_bag(tmp_path / 'in', records_, storage='mcap')
    want, got = both(bag)
    assert got == want and len(got[0]) == 5
