"""
Writing an output rosbag2 with rosbags, many messages per call.

rosbags' public ``Writer.write`` stores one message per call (about 3.4 us each, for
sqlite3 and MCAP alike), which is slower than everything else ``attitude_tool process``
does. ``BagWriter`` keeps rosbags' Writer for everything that makes the bag a bag
(schema, topics, message definitions, QoS, metadata.yaml, the MCAP summary), and stores
the messages themselves in bulk through the Writer's own storage object:

- sqlite3: one ``INSERT ... SELECT`` per block of rows, on the Writer's own connection
  and transaction, cutting each message out of one bound blob (``substr``) at the
  timestamps of a bound JSON array (``json_each``);
- MCAP: whole chunks (message records, message indexes, chunk index) built with numpy,
  in the format rosbags' McapWriter writes, appended to its file and chunk list.

That reaches into rosbags' storage classes (``Sqlite3Writer.cursor``;
``McapWriter.bio``, ``chunk``, ``chunks``, ``channel_stats``, ``message_start_time``,
``message_end_time``) and the Writer's counters (``counts``, ``min_timestamp``,
``max_timestamp``), as in rosbags 0.11. ``bulk_support`` checks for exactly these before
use; where one is missing (another rosbags), every message goes through ``Writer.write``
instead: slower, same bag. The tests read bags written both ways back with rosbags and
require the same messages in the same order.
"""

from collections import defaultdict
from io import BytesIO
import json
import struct

import numpy as np

_BLOCK = 32768        # input rows per bulk statement or per MCAP build step
_CHUNK = 2 ** 20      # MCAP chunk size at which rosbags' McapWriter closes a chunk


def bulk_support(writer):
    """Return 'sqlite3' or 'mcap' when writer's storage can take bulk rows, else None."""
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
    A new rosbag2 bag (rosbags Writer), written in groups of rows.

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
        self._chunk = _McapChunk() if self.kind == 'mcap' else None
        self._statements = {}

    def add(self, names, bag_ns, parts):
        """
        Store rows of messages: for each i, parts[0][i] on names[0], parts[1][i], ...

        Parameters
        ----------
        names : sequence of str
            The output of each part (keys of connections).
        bag_ns : ndarray, shape (n,), int
            The bag timestamp of row i, the same for all its parts.
        parts : sequence of ndarray
            Shape (n, L_p) uint8 each: the serialized messages, one fixed length per part.

        """
        conns = [self.connections[name] for name in names]
        bag_ns = np.asarray(bag_ns, dtype=np.int64)
        n = len(bag_ns)
        if n == 0:
            return
        w = self.writer
        if self.kind is None:
            for i, t in enumerate(bag_ns.tolist()):
                for conn, part in zip(conns, parts):
                    w.write(conn, t, part[i].tobytes())
            return
        for conn in conns:
            w.counts[conn.id] += n
        w.min_timestamp = min(w.min_timestamp, int(bag_ns.min()))
        w.max_timestamp = max(w.max_timestamp, int(bag_ns.max()))
        for lo in range(0, n, _BLOCK):
            block = [p[lo:lo + _BLOCK] for p in parts]
            if self.kind == 'sqlite3':
                self._insert(conns, bag_ns[lo:lo + _BLOCK], block)
            else:
                self._chunk.add(w.storage, conns, bag_ns[lo:lo + _BLOCK], block)

    def flush(self):
        """Store whatever is pending (the last MCAP chunk); call before closing the writer."""
        if self._chunk is not None:
            self._chunk.close(self.writer.storage)

    # -- the bulk ways -----------------------------------------------------------------

    def _insert(self, conns, bag_ns, parts):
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
        blob = np.concatenate(parts, axis=1).tobytes() if len(parts) > 1 else parts[0].tobytes()
        self.writer.storage.cursor.execute(sql, (blob, json.dumps(bag_ns.tolist())))


class _McapChunk:
    """The pending MCAP chunk of BagWriter: message records and their index, as arrays."""

    _HEAD = 1 + 8 + 2 + 4 + 8 + 8     # opcode, length, channel, sequence, log and publish time

    def __init__(self):
        self.records = []             # uint8 arrays, in file order
        self.size = 0
        self.index = defaultdict(list)  # channel id -> [(timestamps, offsets)]
        self.start = None
        self.end = None

    def add(self, storage, conns, bag_ns, parts):
        if self.start is None and storage.chunk.bio.tell():
            # rosbags' pending chunk holds the schema and channel records: they open ours
            self.records.append(np.frombuffer(storage.chunk.bio.getvalue(), dtype=np.uint8))
            self.size = self.records[0].size
            storage.chunk.bio = BytesIO()
        n = len(bag_ns)
        widths = [self._HEAD + p.shape[1] for p in parts]
        group = sum(widths)
        rows = np.empty((n, group), dtype=np.uint8)
        stamps = bag_ns.astype('<u8').view(np.uint8).reshape(n, 8)
        at = 0
        for conn, part, width in zip(conns, parts, widths):
            head = struct.pack('<BQHI', 0x05, width - 9, conn.id, 0)
            rows[:, at:at + 15] = np.frombuffer(head, dtype=np.uint8)
            rows[:, at + 15:at + 23] = stamps
            rows[:, at + 23:at + 31] = stamps
            rows[:, at + 31:at + width] = part
            at += width
        # cut into chunks at the size where rosbags' writer would close one
        lo = 0
        while lo < n:
            room = max(1, -(-(_CHUNK - self.size) // group))
            hi = min(n, lo + room)
            base = self.size + np.arange(hi - lo, dtype=np.uint64) * group
            at = 0
            for conn, width in zip(conns, widths):
                storage.channel_stats[conn.id] += hi - lo
                self.index[conn.id].append((bag_ns[lo:hi], base + at))
                at += width
            self.records.append(rows[lo:hi].reshape(-1))
            self.size += (hi - lo) * group
            first, last = int(bag_ns[lo:hi].min()), int(bag_ns[lo:hi].max())
            self.start = first if self.start is None else min(self.start, first)
            self.end = last if self.end is None else max(self.end, last)
            storage.message_start_time = min(storage.message_start_time, first)
            storage.message_end_time = max(storage.message_end_time, last)
            if self.size > _CHUNK:
                self.close(storage)
            lo = hi

    def close(self, storage):
        """Write the pending chunk, its message indexes and its chunk index entry."""
        if not self.size:
            return
        data = np.concatenate(self.records).tobytes()
        start, end = (self.start, self.end) if self.start is not None else (2**63 - 1, 0)
        bio = storage.bio
        chunk_start = bio.tell()
        head = struct.pack('<QQQI', start, end, len(data), 0) + _string('')
        body_len = len(head) + 8 + len(data)
        bio.write(struct.pack('<BQ', 0x06, body_len) + head + struct.pack('<Q', len(data)))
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
        self.__init__()


def _string(text):
    data = text.encode()
    return struct.pack('<I', len(data)) + data
