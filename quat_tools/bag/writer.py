"""
Writing an output rosbag2 with rosbags, many messages per call.

rosbags' public ``Writer.write`` stores one message per call (about 3.4 us each, for
sqlite3 and MCAP alike), which is slower than everything else ``attitude_tool process``
does. ``BagWriter`` keeps rosbags' Writer for everything that makes the bag a bag
(schema, topics, message definitions, QoS, metadata.yaml, the MCAP summary), and stores
the messages themselves in bulk through the Writer's own storage object:

- sqlite3: one ``INSERT ... SELECT`` per block of rows of one layout, on the Writer's own
  connection and transaction, cutting each message out of one bound blob (``substr``)
  at the timestamps of a bound JSON array (``json_each``);
- MCAP: whole chunks (message records, message indexes, chunk index) built with numpy,
  in the format rosbags' McapWriter writes, appended to its file and chunk list.

That reaches into rosbags' storage classes (``Sqlite3Writer.cursor``;
``McapWriter.bio``, ``chunk``, ``chunks``, ``channel_stats``, ``message_start_time``,
``message_end_time``, ``compression``) and the Writer's counters (``counts``,
``min_timestamp``, ``max_timestamp``), as in rosbags 0.11. ``bulk_support`` checks for
exactly these before use; where one is missing (another rosbags), every message goes
through ``Writer.write`` instead: slower, the same bag. The tests read bags written both
ways back with rosbags and with the mcap library and require the same messages in the
same order.
"""

from collections import defaultdict
from io import BytesIO
import json
import struct
from typing import NamedTuple

import numpy as np

_BLOCK = 32768        # rows per bulk statement or per MCAP build step
_CHUNK = 2 ** 20      # MCAP chunk size at which rosbags' McapWriter closes a chunk
_HEAD = 1 + 8 + 2 + 4 + 8 + 8   # MCAP message record: opcode, length, channel, sequence,
#                                 log time, publish time; then the data


class Rows(NamedTuple):
    """
    Rows of messages of one layout: row i is parts[0][i] on names[0], parts[1][i], ...

    bag_ns (n,) int: the bag time of row i, the same for all its parts. parts: arrays
    (n, L_p) uint8, the serialized messages, one length per part. rank (n,) int: where
    each row goes among all rows of one ``BagWriter.add`` call (None: in this order).
    """

    names: tuple
    bag_ns: np.ndarray
    parts: tuple
    rank: np.ndarray = None

    def ranks(self):
        """Return the rank of every row (its position when rank is None)."""
        return np.arange(len(self.bag_ns)) if self.rank is None else self.rank


# The rosbags releases whose storage internals the bulk paths are written and tested for.
BULK_ROSBAGS = ((0, 11), (0, 12))


def rosbags_version():
    """Return the installed rosbags version as a tuple of ints ((0,) if unknown)."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        text = version('rosbags')
    except PackageNotFoundError:
        return (0,)
    parts = []
    for piece in text.split('.'):
        digits = ''.join(c for c in piece if c.isdigit())
        if not digits:
            break
        parts.append(int(digits))
    return tuple(parts)


def bulk_support(writer):
    """
    Return 'sqlite3' or 'mcap' when writer's storage can take bulk rows, else None.

    Only for the rosbags releases in BULK_ROSBAGS, and only where the internals named in
    the module docstring are all there.
    """
    if not BULK_ROSBAGS[0] <= rosbags_version()[:2] < BULK_ROSBAGS[1]:
        return None
    if not all(hasattr(writer, a) for a in ('counts', 'min_timestamp', 'max_timestamp')):
        return None
    storage = writer.storage
    kind = type(storage).__name__
    if kind == 'Sqlite3Writer' and hasattr(storage, 'cursor'):
        try:
            storage.cursor.execute("SELECT count(*) FROM json_each('[1]')").fetchone()
        except Exception:                  # an sqlite3 without JSON functions
            return None
        return 'sqlite3'
    mcap = ('bio', 'chunk', 'chunks', 'channel_stats', 'message_start_time',
            'message_end_time', 'compression')
    if kind == 'McapWriter' and all(hasattr(storage, a) for a in mcap):
        if storage.compression == '' and hasattr(storage.chunk, 'bio'):
            return 'mcap'
    return None


class BagWriter:
    """
    A new rosbag2 bag (rosbags Writer), written in rows.

    Parameters
    ----------
    writer : rosbags.rosbag2.Writer
        Open, with its connections added; BagWriter stores messages into it and leaves
        closing it to the caller (after ``flush``).
    connections : dict
        {name: rosbags Connection} of the writer.
    bulk : bool
        Use the bulk paths where bulk_support finds them (default); False: every message
        through ``Writer.write``.

    """

    def __init__(self, writer, connections, bulk=True):
        self.writer = writer
        self.connections = connections
        self.kind = bulk_support(writer) if bulk else None
        self._chunk = _McapChunk(writer.storage) if self.kind == 'mcap' else None
        self._statements = {}

    def add(self, groups):
        """
        Store the rows of several groups (Rows), interleaved by their ranks.

        Bag order is kept: the messages of a row follow each other, the rows follow
        their ranks, and a reader gives them back in that order.
        """
        groups = [g for g in groups if len(g.bag_ns)]
        if not groups:
            return
        if len(groups) == 1:
            groups = [groups[0]._replace(rank=None)]
        if self.kind is None:
            self._one_by_one(groups)
            return
        w = self.writer
        for g in groups:
            for name in g.names:
                w.counts[self.connections[name].id] += len(g.bag_ns)
            w.min_timestamp = min(w.min_timestamp, int(np.min(g.bag_ns)))
            w.max_timestamp = max(w.max_timestamp, int(np.max(g.bag_ns)))
        if self.kind == 'mcap':
            self._chunk.add(self, groups)
        elif len(groups) == 1:
            self._insert_group(groups[0], slice(None))
        else:
            # rosbag2 readers order by timestamp, then row id (the order of insertion):
            # rows of different times come back in time order whichever statement stored
            # them, and rows of one time in the order they were stored. So the k-th row
            # of every time (by rank) is stored in the k-th pass ("layer"), each group's
            # rows of a pass in one bulk statement.
            for _, rows in _layers(groups):
                for g, take in zip(groups, rows):
                    if len(take):
                        self._insert_group(g, take)

    def flush(self):
        """Store whatever is pending (the last MCAP chunk); call before closing the writer."""
        if self._chunk is not None:
            self._chunk.close()

    # -- the ways of storing -----------------------------------------------------------

    def _one_by_one(self, groups):
        for name, t, data in _in_order(groups):
            self.writer.write(self.connections[name], t, data)

    def _insert_group(self, g, take):
        """Store rows ``take`` (indices or a slice) of group g in bulk statements."""
        bag_ns, parts = g.bag_ns[take], [p[take] for p in g.parts]
        for lo in range(0, len(bag_ns), _BLOCK):
            self._insert(g.names, bag_ns[lo:lo + _BLOCK], [p[lo:lo + _BLOCK] for p in parts])

    def _insert(self, names, bag_ns, parts):
        conns = [self.connections[name] for name in names]
        sizes = tuple(p.shape[1] for p in parts)
        key = (tuple(c.id for c in conns), sizes)
        sql = self._statements.get(key)
        if sql is None:
            offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).tolist()
            table = ', '.join(f'({c.id}, {o}, {s})' for c, o, s in zip(conns, offsets, sizes))
            # CROSS JOIN keeps json_each the outer loop: rows come out in order i, part.
            sql = ('INSERT INTO messages (topic_id, timestamp, data) '
                   f'SELECT p.column1, t.value, substr(?1, t.key * {sum(sizes)} '
                   '+ p.column2 + 1, p.column3) '
                   f'FROM json_each(?2) AS t CROSS JOIN (VALUES {table}) AS p')
            self._statements[key] = sql
        blob = (np.concatenate(parts, axis=1) if len(parts) > 1 else parts[0]).tobytes()
        self.writer.storage.cursor.execute(sql, (blob, json.dumps(bag_ns.tolist())))


def _layers(groups):
    """
    Yield (layer, [row indices of each group]) for layer 0, 1, ...

    A row's layer is its position among all rows of its bag time, by rank: storing layer
    after layer gives every time's rows in rank order (see BagWriter.add).
    """
    times = np.concatenate([np.asarray(g.bag_ns, dtype=np.int64) for g in groups])
    ranks = np.concatenate([g.ranks() for g in groups])
    order = np.lexsort((ranks, times))
    sorted_times = times[order]
    positions = np.arange(len(order))
    start = np.ones(len(order), dtype=bool)
    start[1:] = sorted_times[1:] != sorted_times[:-1]
    layer = np.empty(len(order), dtype=np.int64)
    layer[order] = positions - np.maximum.accumulate(np.where(start, positions, 0))
    bounds = np.cumsum([0] + [len(g.bag_ns) for g in groups])
    per_group = [layer[lo:hi] for lo, hi in zip(bounds[:-1], bounds[1:])]
    for k in range(int(layer.max()) + 1 if len(layer) else 0):
        yield k, [np.flatnonzero(g == k) for g in per_group]


def _in_order(groups):
    """Yield (name, bag_ns, bytes) of every message of the groups, in order."""
    rows = []
    for g in groups:
        for i, (r, t) in enumerate(zip(g.ranks().tolist(), g.bag_ns.tolist())):
            for j, (name, part) in enumerate(zip(g.names, g.parts)):
                rows.append((r, j, name, t, part[i].tobytes()))
    rows.sort(key=lambda row: row[:2])
    for _, _, name, t, data in rows:
        yield name, t, data


class _McapChunk:
    """The pending MCAP chunk of a BagWriter: message records and their index, as arrays."""

    def __init__(self, storage):
        self.storage = storage
        self._clear()

    def _clear(self):
        self.records = []               # uint8 arrays, in file order
        self.size = 0
        self.index = defaultdict(list)  # channel id -> [(timestamps, offsets in chunk)]
        self.start = None
        self.end = None

    def add(self, bag, groups):
        storage = self.storage
        if not self.records and storage.chunk.bio.tell():
            # rosbags' pending chunk holds the schema and channel records: they open ours
            self.records.append(np.frombuffer(storage.chunk.bio.getvalue(), dtype=np.uint8))
            self.size = self.records[0].size
            storage.chunk.bio = BytesIO()
        n = sum(len(g.bag_ns) for g in groups)
        for lo in range(0, n, _BLOCK):
            self._add_block(bag, groups, lo, min(n, lo + _BLOCK))

    def _add_block(self, bag, groups, lo, hi):
        """Add the rows of ranks lo..hi-1 (all groups together), in rank order."""
        laid = []                       # per group: (rows in the block, ranks - lo, records)
        width = np.zeros(hi - lo, dtype=np.int64)
        for g in groups:
            rank = g.ranks()
            take = np.flatnonzero((rank >= lo) & (rank < hi))
            if not len(take):
                continue
            records, offsets = _records(bag, g, take)
            width[rank[take] - lo] = records.shape[1]
            laid.append((g, take, rank[take] - lo, records, offsets))
        start = np.cumsum(width) - width     # byte offset of every row in the block
        if len(laid) == 1:                   # the rows are in rank order already
            data = laid[0][3].reshape(-1)
        else:
            data = np.empty(int(width.sum()), dtype=np.uint8)
            for _, _, at, records, _ in laid:
                data[start[at][:, None] + np.arange(records.shape[1])] = records
        # cut into chunks at the size where rosbags' writer would close one
        ends = start + width
        first = 0
        while first < len(width):
            room = _CHUNK - self.size + start[first]
            last = max(first + 1, int(np.searchsorted(ends, room, side='right')) + 1)
            last = min(last, len(width))
            base = self.size - start[first]       # chunk offset = block offset + base
            for g, take, at, _, offsets in laid:
                inside = (at >= first) & (at < last)
                if not inside.any():
                    continue
                t = np.asarray(g.bag_ns)[take[inside]]
                for name, off in zip(g.names, offsets):
                    cid = bag.connections[name].id
                    self.storage.channel_stats[cid] += int(inside.sum())
                    self.index[cid].append((t, base + start[at[inside]] + off))
                self._times(t)
            piece = data[start[first]:ends[last - 1]]
            self.records.append(piece)
            self.size += piece.size
            if self.size > _CHUNK:
                self.close()
            first = last

    def _times(self, t):
        first, last = int(t.min()), int(t.max())
        self.start = first if self.start is None else min(self.start, first)
        self.end = last if self.end is None else max(self.end, last)
        self.storage.message_start_time = min(self.storage.message_start_time, first)
        self.storage.message_end_time = max(self.storage.message_end_time, last)

    def close(self):
        """Write the pending chunk, its message indexes and its chunk index entry."""
        if not self.size:
            return
        storage = self.storage
        data = np.concatenate(self.records).tobytes()
        start, end = (self.start, self.end) if self.start is not None else (2**63 - 1, 0)
        bio = storage.bio
        chunk_start = bio.tell()
        head = struct.pack('<QQQI', start, end, len(data), 0) + _string('')
        bio.write(struct.pack('<BQ', 0x06, len(head) + 8 + len(data)) + head
                  + struct.pack('<Q', len(data)))
        bio.write(data)
        chunk_end = bio.tell()
        offsets = []
        for cid, pieces in self.index.items():
            offsets.append((cid, bio.tell()))
            pairs = np.empty((sum(len(t) for t, _ in pieces), 2), dtype='<u8')
            pairs[:, 0] = np.concatenate([t for t, _ in pieces])
            pairs[:, 1] = np.concatenate([o for _, o in pieces])
            bio.write(struct.pack('<BQHI', 0x07, 2 + 4 + pairs.nbytes, cid, pairs.nbytes))
            bio.write(pairs.tobytes())
        entry = BytesIO()
        entry.write(struct.pack('<QQQQI', start, end, chunk_start, chunk_end - chunk_start,
                                10 * len(offsets)))
        for cid, offset in offsets:
            entry.write(struct.pack('<HQ', cid, offset))
        entry.write(struct.pack('<Q', bio.tell() - chunk_end) + _string('')
                    + struct.pack('<QQ', len(data), len(data)))
        storage.chunks.append(entry)
        self._clear()


def _records(bag, group, take):
    """
    Return the MCAP message records of rows `take` of a group, (m, W) uint8, and offsets.

    Row i holds one record per part; offsets are where each part's record starts.
    """
    n = len(take)
    stamps = np.asarray(group.bag_ns)[take].astype('<u8').view(np.uint8).reshape(n, 8)
    widths = [_HEAD + p.shape[1] for p in group.parts]
    rows = np.empty((n, sum(widths)), dtype=np.uint8)
    offsets = []
    at = 0
    for name, part, width in zip(group.names, group.parts, widths):
        cid = bag.connections[name].id
        head = struct.pack('<BQHI', 0x05, width - 9, cid, 0)
        rows[:, at:at + 15] = np.frombuffer(head, dtype=np.uint8)
        rows[:, at + 15:at + 23] = stamps
        rows[:, at + 23:at + 31] = stamps
        rows[:, at + 31:at + width] = part[take]
        offsets.append(at)
        at += width
    return rows, offsets


def _string(text):
    data = text.encode()
    return struct.pack('<I', len(data)) + data
