"""Opening rosbag2 bags with rosbags, and reading their input topics in blocks."""

import importlib
from itertools import islice
from pathlib import Path
import sqlite3
import struct

import numpy as np

from ..inputs import INPUTS, orientation_type_of, readers_of

# an input's own absolute topic (/tf_static), else its name under /
DEFAULT_INPUT_TOPICS = {name: i.topic or f'/{name}' for name, i in INPUTS.items()}
STORAGES = ('sqlite3', 'mcap')
# Messages are taken from the reader in blocks of at most READ_BLOCK messages and at most
# READ_BYTES of serialized data (a block always holds at least one message), so the
# memory of a run does not grow with the size of the messages (see doc/tool.md).
READ_BLOCK = 32768
READ_BYTES = 16 * 2**20


class BagError(Exception):
    """A bag that cannot be used: missing, not a bag, corrupt, or of the wrong types."""


class MissingDependency(Exception):
    """An optional package that a command needs is not installed."""


_EXTRAS = {'rosbags': 'bags', 'tqdm': 'bags', 'matplotlib': 'bags', 'rclpy': 'ros',
           'rosgraph_msgs': 'ros'}


def need(module):
    """Import and return a module of an optional extra, or raise MissingDependency."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        top = module.split('.')[0]
        raise MissingDependency(
            f'{top} is not installed ({exc}); install the extra: '
            f"pip install 'quat_tools[{_EXTRAS.get(top, 'bags')}]'") from None


def typestore():
    """Return the rosbags type store of ROS 2 Jazzy."""
    typesys = need('rosbags.typesys')
    return typesys.get_typestore(typesys.Stores.ROS2_JAZZY)


def storage_of(path):
    """Return 'mcap' or 'sqlite3', the storage of the bag at path."""
    path = Path(path)
    files = [path] if path.is_file() else list(path.iterdir())
    # 'x.mcap' and file-compressed 'x.mcap.zstd' alike
    return 'mcap' if any('.mcap' in f.suffixes for f in files) else 'sqlite3'


def open_reader(path):
    """Return an open rosbags Reader, or raise BagError with a one-line reason."""
    reader_class = need('rosbags.rosbag2').Reader
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such file or directory')
    try:
        reader = reader_class(path)
        reader.open()
    except Exception as exc:                      # rosbags raises many kinds for bad files
        raise BagError(f'{path}: not a readable rosbag2 bag ({reason(exc)})') from None
    return reader


def reason(exc):
    """Return an exception as one short line: its type and the first line of its text."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ''
    return f'{type(exc).__name__}: {text}' if text else type(exc).__name__


# Errors that reading or decoding a damaged bag can raise, inside rosbags or beneath it.
CORRUPT = (sqlite3.Error, struct.error, ValueError, KeyError, IndexError, EOFError, OSError,
           OverflowError, AssertionError, TypeError)


def input_connections(reader, topics, required=(), settings=None):
    """
    Return the connections of the mapped topics present in the bag that the run reads.

    topics: {input name: topic}. An input the node would not subscribe to under settings
    (``Input.subscribed``: /tf_static without mounting_from_tf) is not read. Raises
    BagError when a mapped topic has a message type its input does not read, when a topic
    in ``required`` (mapped on purpose, not by default) is not in the bag at all, and
    when one is mapped to an input these settings do not read.
    """
    present = {c.topic for c in reader.connections}
    for name, topic in sorted(topics.items()):
        option = name.replace('_', '-')
        if topic in required and topic not in present:
            raise BagError(f'{reader.path}: {topic} (--{option}-topic) is not in the bag; '
                           f"its topics: {', '.join(sorted(present)) or 'none'}")
        if topic in required and settings is not None and not INPUTS[name].subscribed(
                settings):
            raise BagError(f'{reader.path}: --{option}-topic {topic}: the {name} input is '
                           f'read with {INPUTS[name].needs} only')
    by_topic = {topic: name for name, topic in topics.items()}
    chosen = []
    for conn in reader.connections:
        name = by_topic.get(conn.topic)
        if name is None or (settings is not None and not INPUTS[name].subscribed(settings)):
            continue
        if conn.msgtype not in INPUTS[name].msgtypes:
            raise BagError(f'{reader.path}: topic {conn.topic} has message type '
                           f'{conn.msgtype}; the {name} input reads '
                           f"{' or '.join(INPUTS[name].msgtypes)}")
        chosen.append(conn)
    return chosen


def bag_settings(reader, chosen, topics, settings):
    """
    Return settings with orientation_type set from the bag's orientation connection.

    (Live, orientation_type is a parameter; offline it is the type recorded.) Raises
    BagError if the orientation topic was recorded with more than one type.
    """
    types = {c.msgtype for c in chosen if c.topic == topics['orientation']}
    if len(types) > 1:
        raise BagError(f"{reader.path}: {topics['orientation']} was recorded with several "
                       f"types ({', '.join(sorted(types))}); map one topic of one type")
    if not types:
        return settings
    return settings.replace(orientation_type=orientation_type_of(types.pop()))


def mapping_hint(reader, topics, settings=None):
    """
    Return '; map a topic to an input, e.g. --X-topic T' for a topic that would give attitudes.

    The first topic of the bag (by name) not read already whose type an input that moves
    the attitude reads; else the types the tool reads, if no topic has one; else ''.
    """
    settings = settings or _defaults()
    read = set(topics.values())
    conns = sorted(reader.connections, key=lambda c: c.topic)
    moving = sorted({t for i in INPUTS.values() if i.moves(settings) for t in i.msgtypes})
    for conn in conns:
        usable = [name for name in readers_of(conn.msgtype, conn.topic)
                  if INPUTS[name].moves(settings)]
        if usable and conn.topic not in read:
            option = usable[0].replace('_', '-')
            return f'; map a topic to an input, e.g. --{option}-topic {conn.topic}'
    for conn in conns:
        others = readers_of(conn.msgtype, conn.topic)
        if others and conn.topic not in read:
            option = others[0].replace('_', '-')
            return (f'; none of them gives an attitude (--{option}-topic {conn.topic} would '
                    f"only add to one; attitudes come as {', '.join(moving)})")
    if any(readers_of(c.msgtype, c.topic) for c in conns):
        return ''
    return ('; none of them has a type the tool reads ('
            + ', '.join(sorted({t for i in INPUTS.values() for t in i.msgtypes})) + ')')


def _defaults():
    from ..parameters import Settings
    return Settings()


def contents(reader):
    """Return the bag's topics in words: 'T (type, count), ...' or 'no topics'."""
    conns = sorted(reader.connections, key=lambda c: c.topic)
    return ', '.join(f'{c.topic} ({c.msgtype}, {c.msgcount})' for c in conns) or 'no topics'


def no_input_message(reader, topics, settings=None):
    """Return the error for a bag with no message on any input topic the run reads."""
    wanted = ', '.join(sorted(set(topics.values())))
    unread = [f'{topic} is read with {INPUTS[name].needs} only'
              for name, topic in sorted(topics.items())
              if settings is not None and not INPUTS[name].subscribed(settings)
              and any(c.topic == topic for c in reader.connections)]
    return (f'{reader.path}: no message on any input topic ({wanted})'
            + (f" ({'; '.join(unread)})" if unread else '')
            + f'; the bag has: {contents(reader)}{mapping_hint(reader, topics, settings)}')


def no_attitude_message(reader, topics, chosen, settings):
    """
    Return the error for a run none of whose input topics can give an attitude, or None.

    Vectors, magnetometer samples and static transforms give no attitude of their own.
    """
    by_topic = {topic: name for name, topic in topics.items()}
    names = {c.topic: by_topic[c.topic] for c in chosen}
    if any(INPUTS[name].moves(settings) for name in names.values()):
        return None
    read = ', '.join(f'{topic} as {name}' for topic, name in sorted(names.items()))
    return (f'{reader.path}: no input topic that gives an attitude: it reads {read} (they '
            'only add to an attitude from orientation, rotation_matrix, increment or imu); '
            f'the bag has: {contents(reader)}{mapping_hint(reader, topics, settings)}')


def message_total(reader, topics):
    """Return how many messages the mapped input topics hold (for a progress bar)."""
    wanted = set(topics.values())
    return sum(c.msgcount for c in reader.connections if c.topic in wanted)


def messages(reader, connections):
    """
    Yield (connection, bag_ns, raw) of the given connections, in bag order, like rosbags.

    Unlike ``Reader.messages``, a storage file's connection is matched to the metadata's by
    topic, type and type hash only, not by the offered QoS: rosbag2 has written bags whose
    metadata.yaml and storage file disagree on the QoS, and rosbags then yields nothing for
    that topic. Message-compressed bags are decompressed as rosbags does. ``connections``
    must not be empty (rosbags reads every connection for an empty list).
    """
    if not connections:
        raise ValueError('no connections to read')
    storages = getattr(reader.storage, 'storages', None)
    if storages is None:                      # a bare .db3 / .mcap file: one storage
        yield from reader.messages(connections=connections)
        return
    decompress = None
    if reader.compression_mode == 'message':
        decompress = importlib.import_module('rosbags.rosbag2.reader').zstd.decompress
    for storage in storages:
        mapped = _mapped(storage, connections)
        if not mapped:
            continue
        own = [c for c in storage.connections if c.id in mapped]
        for conn, bag_ns, raw in storage.messages(own, None, None):
            yield mapped[conn.id], bag_ns, (decompress(raw) if decompress else raw)


class MessageBlock:
    """
    Messages read together, in bag order, as ``messages`` yields them one by one.

    ``ids`` (n,) int64 their connections' ids, ``bag_ns`` (n,) int64 their bag times,
    ``raws`` (n,) their serialized bytes; ``connections`` maps an id to its connection.
    """

    def __init__(self, ids, bag_ns, raws, connections):
        self.ids, self.bag_ns, self.raws, self.connections = ids, bag_ns, raws, connections

    def __len__(self):
        return len(self.raws)


# the most rows fetched from a sqlite3 storage at once (fewer for large messages: the
# byte bound holds to one message)
_FETCH = 1024


def blocks(reader, connections):
    """
    Yield the MessageBlocks of the given connections, in bag order, bounded as read_block.

    A bag of sqlite3 files (a folder, uncompressed or message-compressed) is read in bulk:
    rosbags' own query on rosbags' own connection to each file (so the same rows in the
    same order), its rows taken a thousand at a time by the database library, with no
    Python work per message; a bag of MCAP files likewise, chunk by chunk (bag.mcap_bulk);
    anything else (a bare file, a file-compressed bag) through ``messages``. A damaged bag
    is BagError, as read_block says.
    """
    storages = getattr(reader.storage, 'storages', None)
    bulk = storages is not None and reader.compression_mode != 'file'
    sqlite = bulk and all(getattr(s, 'dbconn', None) is not None for s in storages)
    mcap = bulk and not sqlite and all(type(s).__name__ == 'McapReader' for s in storages)
    if mcap:
        try:
            yield from _mcap_blocks(reader, storages, connections)
        except Exception as exc:
            if isinstance(exc, CORRUPT) or type(exc).__name__ == 'Damaged' or (
                    type(exc).__module__.split('.')[0] == 'rosbags'):
                raise BagError(f'{reader.path}: corrupt or truncated bag '
                               f'({reason(exc)})') from None
            raise
        return
    if not sqlite:
        stream = messages(reader, connections)
        while True:
            block = read_block(reader, stream)
            if not block:
                return
            conns, times, raws = zip(*block)
            by_id = {c.id: c for c in conns}
            yield MessageBlock(np.fromiter((c.id for c in conns), dtype=np.int64,
                                           count=len(block)),
                               np.fromiter(times, dtype=np.int64, count=len(block)),
                               list(raws), by_id)
        return
    try:
        yield from _bulk_blocks(reader, storages, connections)
    except Exception as exc:
        if isinstance(exc, CORRUPT) or type(exc).__module__.split('.')[0] in (
                'apsw', 'rosbags'):
            raise BagError(f'{reader.path}: corrupt or truncated bag '
                           f'({reason(exc)})') from None
        raise


def _cursors(storages, connections):
    """Yield (cursor, table, mapped) of each sqlite3 file holding the connections, lazily."""
    for storage in storages:
        mapped = _mapped(storage, connections)
        if not mapped:
            continue
        ids = tuple(mapped)
        query = ('SELECT topics.id,messages.timestamp,messages.data FROM messages JOIN '
                 'topics ON messages.topic_id=topics.id WHERE topics.id IN '
                 f'({",".join("?" for _ in ids)}) ORDER BY timestamp')
        table = np.zeros(max(ids) + 1, dtype=np.int64)     # the file's ids: the reader's
        for own, conn in mapped.items():
            table[own] = conn.id
        yield storage.dbconn.cursor().execute(query, ids), table, mapped


def _bulk_blocks(reader, storages, connections):
    """
    Yield the MessageBlocks of sqlite3 files, filled across the files' boundaries.

    A block ends at the read bound only, never where a file ends, so a bag split into
    files gives the blocks (and so the output) of the same bag in one file.
    """
    decompress = None
    if reader.compression_mode == 'message':
        decompress = importlib.import_module('rosbags.rosbag2.reader').zstd.decompress
    files = _cursors(storages, connections)
    current = next(files, None)
    by_id = {}
    average = READ_BYTES                      # bytes a message, as read so far
    while current is not None:
        ids, times, raws, size = [], [], [], 0
        while current is not None and len(raws) < READ_BLOCK and size < READ_BYTES:
            cursor, table, mapped = current
            # as many as fit in what is left of the byte bound, 1 to _FETCH
            count = int(min(_FETCH, READ_BLOCK - len(raws),
                            max(1, (READ_BYTES - size) // max(average, 1))))
            part = list(islice(cursor, count))
            if not part:
                current = next(files, None)
                continue
            by_id.update((c.id, c) for c in mapped.values())
            own, stamps, data = zip(*part)
            ids.append(table[np.fromiter(own, dtype=np.int64, count=len(part))])
            times.append(np.fromiter(stamps, dtype=np.int64, count=len(part)))
            got = sum(map(len, data))
            raws += [decompress(raw) for raw in data] if decompress is not None else data
            size += got
            average = max(1, got // len(part))
        if not raws:
            return
        yield MessageBlock(np.concatenate(ids), np.concatenate(times), raws, dict(by_id))


def _mcap_blocks(reader, storages, connections):
    """
    Yield the MessageBlocks of MCAP files read in bulk (bag.mcap_bulk), file after file.

    The blocks are cut as read_block cuts the stream of ``messages`` (READ_BLOCK messages,
    or up to the one that reaches READ_BYTES), so they are the same blocks.
    """
    from . import mcap_bulk
    decompress = None
    if reader.compression_mode == 'message':
        decompress = importlib.import_module('rosbags.rosbag2.reader').zstd.decompress
    by_id = {}
    ids, times, raws, size = [], [], [], 0
    for storage in storages:
        mapped = _mapped(storage, connections)
        if not mapped:
            continue
        by_id.update((c.id, c) for c in mapped.values())
        for part_ids, part_times, part_raws in mcap_bulk.segments(storage, mapped, decompress):
            start = 0
            while start < len(part_raws):
                # this segment's messages up to the block's count or byte bound
                room = READ_BLOCK - len(raws)
                lengths = np.fromiter(map(len, part_raws[start:start + room]), dtype=np.int64)
                reached = np.flatnonzero(np.cumsum(lengths) + size >= READ_BYTES)
                take = int(reached[0]) + 1 if len(reached) else len(lengths)
                ids.append(part_ids[start:start + take])
                times.append(part_times[start:start + take])
                raws += part_raws[start:start + take]
                size += int(lengths[:take].sum())
                start += take
                if len(raws) == READ_BLOCK or size >= READ_BYTES:
                    yield MessageBlock(np.concatenate(ids), np.concatenate(times), raws,
                                       dict(by_id))
                    ids, times, raws, size = [], [], [], 0
    if raws:
        yield MessageBlock(np.concatenate(ids), np.concatenate(times), raws, dict(by_id))


def _mapped(storage, connections):
    """Return {storage connection id: the reader's connection} matched as messages does."""
    mapped = {}
    for own in storage.connections:
        conn = next((c for c in connections if c.topic == own.topic
                     and c.msgtype == own.msgtype
                     and (not own.digest or not c.digest or own.digest == c.digest)),
                    None)
        if conn is not None:
            mapped[own.id] = conn
    return mapped


def check_counts(reader, read):
    """
    Raise BagError if fewer messages were read than the bag's metadata counts.

    read: {connection id: messages read}. What was counted but could not be read would
    otherwise be lost without a word.
    """
    short = [f'{c.topic} {read.get(c.id, 0)} of {c.msgcount}' for c in reader.connections
             if c.id in read and read[c.id] < c.msgcount]
    if short:
        raise BagError(f'{reader.path}: read fewer messages than metadata.yaml counts '
                       f"({', '.join(short)}); the storage files miss some")


def _bounded(stream):
    """Return the next messages of a stream, at most READ_BLOCK or READ_BYTES of them."""
    block, size = [], 0
    for record in islice(stream, READ_BLOCK):
        block.append(record)
        size += len(record[2])
        if size >= READ_BYTES:
            break
    return block


def read_block(reader, stream):
    """Return the next messages of a reader's stream; BagError if the bag is damaged."""
    try:
        return _bounded(stream)
    except CORRUPT as exc:
        raise BagError(f'{reader.path}: corrupt or truncated bag ({reason(exc)})') from None
    except Exception as exc:
        if type(exc).__module__.startswith('rosbags'):
            raise BagError(f'{reader.path}: corrupt or truncated bag ({reason(exc)})') from None
        raise


def checked(reader, stream):
    """Yield the records of a stream, read ahead in blocks; a damaged bag is BagError."""
    while True:
        block = read_block(reader, stream)
        if not block:
            return
        yield from block
