"""
The MCAP files of a rosbag2 bag read in bulk: chunks decompressed whole, records cut with numpy.

rosbags opens the file (magic, header, footer, summary, chunk index: its ``McapReader``,
as for every other read) and this module takes the place of its per-message generator
only. Each chunk is read and decompressed with rosbags' own ``decompress`` (the same size
and CRC checks), its records walked with one length read each, and the channels, log
times and payloads of its message records taken with numpy: no Python object per record
but the payload's bytes. The order is rosbags': by log time, then by the chunk's offset in
the file, then by the record's place in its chunk (rosbags merges the chunks, each sorted
stably by time). As there, a message outside its chunk's time range is left out and a
chunk that the index counts none of the channels in is not read. A file without a chunk
index is read by rosbags' own generator.

A damaged chunk (a record whose length runs past the chunk's end, a message record
shorter than its fixed fields, a time beyond 2^63 ns) is ``Damaged``, which the caller
turns into its one-line error; the memory held is the chunks whose time ranges overlap
(one, for a file rosbag2 wrote).
"""

import struct

import numpy as np
from rosbags.rosbag2.storage_mcap import decompress as chunk_decompress

MESSAGE = 0x05                       # the opcode of a Message record
_FIXED = 22                          # channel id, sequence, log time, publish time
_SEGMENT = 1024                      # messages a segment, from rosbags' own generator
_TIME_LIMIT = np.uint64(2**63)
_U64 = struct.Struct('<Q').unpack_from
_U32 = struct.Struct('<I').unpack_from


class Damaged(Exception):
    """A chunk that cannot be read as MCAP."""


def indexed(storage):
    """Say whether a storage file is an MCAP file that rosbags found a chunk index in."""
    return (type(storage).__name__ == 'McapReader' and getattr(storage, 'bio', None) is not None
            and bool(getattr(storage, 'chunks', None)))


def segments(storage, mapped, decompress):
    """
    Yield (ids, bag_ns, raws) of one MCAP file's messages, in rosbags' order.

    mapped: {the file's channel id: the reader's connection} of the channels wanted;
    ids are the reader's connection ids (int64), bag_ns the log times (int64), raws the
    payloads (bytes).
    """
    table = np.full(2**16, -1, dtype=np.int64)
    for own, conn in mapped.items():
        table[own] = conn.id
    if not indexed(storage):
        yield from _scanned(storage, mapped, decompress)
        return
    chunks = sorted((c for c in storage.chunks
                     if any(c.channel_count.get(own, 0) for own in mapped)),
                    key=lambda c: (c.message_start_time, c.chunk_start_offset))
    pending = None                   # (times, offsets, ranks, ids, raws), sorted
    for chunk in chunks:
        if pending is not None:
            # what sorts before this chunk's first possible message goes now
            times, offsets = pending[0], pending[1]
            ready = int(np.count_nonzero(
                (times < chunk.message_start_time)
                | ((times == chunk.message_start_time)
                   & (offsets < chunk.chunk_start_offset))))
            if ready:
                yield pending[3][:ready], pending[0][:ready], pending[4][:ready]
                pending = tuple(part[ready:] for part in pending)
        got = _chunk_messages(storage, chunk, table, decompress)
        pending = got if pending is None or not len(pending[0]) else _merge(pending, got)
    if pending is not None and len(pending[0]):
        yield pending[3], pending[0], pending[4]


def _merge(first, second):
    """Return two sorted (times, offsets, ranks, ids, raws) merged in the same order."""
    times, offsets, ranks, ids = (np.concatenate(pair) for pair in zip(first[:4], second[:4]))
    raws = first[4] + second[4]
    order = np.lexsort((ranks, offsets, times))
    return (times[order], offsets[order], ranks[order], ids[order],
            [raws[k] for k in order.tolist()])


def _exact(bio, size):
    data = bio.read(size)
    if len(data) != size:
        raise Damaged(f'truncated chunk: {size} bytes expected, {len(data)} read')
    return data


def _chunk_messages(storage, chunk, table, decompress):
    """Return one chunk's wanted messages as (times, offsets, ranks, ids, raws), sorted."""
    bio = storage.bio
    start = chunk.chunk_start_offset
    bio.seek(start + 9 + 24)
    crc = _U32(_exact(bio, 4))[0]
    bio.seek(start + 9 + 40 + len(chunk.compression))
    data = chunk_decompress(_exact(bio, chunk.compressed_size), chunk.compression,
                            chunk.uncompressed_size, crc)
    starts = []
    append = starts.append
    position, end = 0, len(data)
    while position < end:
        if position + 9 > end:
            raise Damaged(f'a record header past the end of the chunk at {start}')
        if data[position] == MESSAGE:
            append(position)
        position += 9 + _U64(data, position + 1)[0]
    if position != end:
        raise Damaged(f'a record past the end of the chunk at {start}')
    at = np.array(starts, dtype=np.int64)
    raw = np.frombuffer(data, dtype=np.uint8)
    sizes = _field(raw, at + 1, '<u8')
    if len(at) and int(sizes.min()) < _FIXED:
        raise Damaged(f'a message record shorter than {_FIXED} bytes in the chunk at {start}')
    ids = table[_field(raw, at + 9, '<u2').astype(np.int64)]
    times = _field(raw, at + 15, '<u8')
    if len(at) and times.max() >= _TIME_LIMIT:
        raise Damaged(f'a message time beyond 2^63 ns in the chunk at {start}')
    keep = ((ids >= 0) & (times >= np.uint64(chunk.message_start_time))
            & (times < np.uint64(chunk.message_end_time + 1)))
    at, ids, times = at[keep], ids[keep], times[keep].astype(np.int64)
    ends = (at + 9 + sizes[keep].astype(np.int64)).tolist()
    order = np.argsort(times, kind='stable')
    begins = (at + 9 + _FIXED).tolist()
    raws = [data[begins[k]:ends[k]] for k in order.tolist()]
    if decompress is not None:
        raws = [decompress(r) for r in raws]
    n = len(order)
    return (times[order], np.full(n, start, dtype=np.int64), np.arange(n, dtype=np.int64),
            ids[order], raws)


def _field(raw, at, dtype):
    """Return the little-endian fields of one dtype at the byte offsets at."""
    width = np.dtype(dtype).itemsize
    return np.ascontiguousarray(raw[at[:, None] + np.arange(width)]).view(dtype).ravel()


def _scanned(storage, mapped, decompress):
    """Yield the segments of a file without a chunk index, from rosbags' generator."""
    own = [c for c in storage.connections if c.id in mapped]
    ids, times, raws = [], [], []
    for conn, bag_ns, raw in storage.messages(own, None, None):
        ids.append(mapped[conn.id].id)
        times.append(bag_ns)
        raws.append(decompress(raw) if decompress is not None else raw)
        if len(raws) == _SEGMENT:
            yield np.array(ids, dtype=np.int64), np.array(times, dtype=np.int64), raws
            ids, times, raws = [], [], []
    if raws:
        yield np.array(ids, dtype=np.int64), np.array(times, dtype=np.int64), raws
