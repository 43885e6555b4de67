"""
Offline processing of rosbag2 recordings with exactly the node's rules.

Bags are read and written with ``rosbags`` (sqlite3 ``.db3`` and MCAP storage, Jazzy
type store). The recorded bytes go to ``AttitudeEngine.feed`` exactly as the live node's
do, and the outputs are the bytes the node publishes (``quat_tools.conversions``), so
``process`` gives the stream attitude_node would have published.
Nothing here imports rclpy.
"""

from collections import Counter
from dataclasses import dataclass, field
from itertools import islice
import os
from pathlib import Path
import shutil
import sqlite3
import struct

import numpy as np

from . import conversions as conv, core
from .bag_writer import BagWriter, Rows
from .engine import AttitudeEngine, INPUTS, Settings

# The node's input names, their default topics in a bag, and their message types.
INPUT_TYPES = {
    'orientation': 'geometry_msgs/msg/QuaternionStamped',
    'rotation_matrix': 'std_msgs/msg/Float64MultiArray',
    'increment': 'geometry_msgs/msg/QuaternionStamped',
    'imu': 'sensor_msgs/msg/Imu',
    'vector': 'geometry_msgs/msg/Vector3Stamped',
}
DEFAULT_INPUT_TOPICS = {name: f'/{name}' for name in INPUTS}
OUTPUT_TYPES = {
    'attitude': 'geometry_msgs/msg/QuaternionStamped',
    'rpy': 'geometry_msgs/msg/Vector3Stamped',
    'attitude_matrix': 'std_msgs/msg/Float64MultiArray',
    'vector_rotated': 'geometry_msgs/msg/Vector3Stamped',
}
OUTPUT_TOPICS = {name: f'/{name}' for name in OUTPUT_TYPES}
STORAGES = ('sqlite3', 'mcap')


class BagError(Exception):
    """A bag that cannot be used: missing, not a bag, corrupt, or of the wrong types."""


def typestore():
    """Return the rosbags type store of ROS 2 Jazzy."""
    from rosbags.typesys import get_typestore, Stores
    return get_typestore(Stores.ROS2_JAZZY)


def storage_of(path):
    """Return 'mcap' or 'sqlite3', the storage of the bag at path."""
    path = Path(path)
    files = [path] if path.is_file() else list(path.iterdir())
    return 'mcap' if any(f.suffix == '.mcap' for f in files) else 'sqlite3'


def open_reader(path):
    """Return an open rosbags Reader, or raise BagError with a one-line reason."""
    from rosbags.rosbag2 import Reader
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such file or directory')
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:                      # rosbags raises many kinds for bad files
        raise BagError(f'{path}: not a readable rosbag2 bag ({_reason(exc)})') from None
    return reader


def _reason(exc):
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ''
    return f'{type(exc).__name__}: {text}' if text else type(exc).__name__


# Errors that reading or decoding a damaged bag can raise, inside rosbags or beneath it.
CORRUPT = (sqlite3.Error, struct.error, ValueError, KeyError, IndexError, EOFError, OSError,
           AssertionError, TypeError)


@dataclass
class Summary:
    """What a run did: messages read, written, rejected (by topic and reason), time jumps."""

    read: Counter = field(default_factory=Counter)
    written: Counter = field(default_factory=Counter)
    rejected: dict = field(default_factory=dict)
    time_jumps: int = 0

    def lines(self):
        """Return the summary as printable lines."""
        def counts(counter):
            return ', '.join(f'{t} {n}' for t, n in sorted(counter.items())) or 'none'
        out = [f'read {sum(self.read.values())} messages: {counts(self.read)}',
               f'wrote {sum(self.written.values())} messages: {counts(self.written)}']
        total = sum(sum(r.values()) for r in self.rejected.values())
        out.append(f'rejected {total} messages' + (':' if total else ''))
        for topic, reasons in sorted(self.rejected.items()):
            for reason, n in sorted(reasons.items()):
                out.append(f'  {topic}: {reason} {n}')
        out.append(f'time jumps (resets): {self.time_jumps}')
        return out


def input_connections(reader, topics):
    """
    Return the connections of the mapped topics present in the bag.

    Raises BagError when a mapped topic has a message type other than the node's.
    """
    by_topic = {topic: name for name, topic in topics.items()}
    chosen = []
    for conn in reader.connections:
        name = by_topic.get(conn.topic)
        if name is None:
            continue
        if conn.msgtype != INPUT_TYPES[name]:
            raise BagError(f'topic {conn.topic} has message type {conn.msgtype}, '
                           f'expected {INPUT_TYPES[name]} for the {name} input')
        chosen.append(conn)
    return chosen


def parse_parameter(text):
    """
    Parse ``name:=value`` as the node's command line would; return (name, value).

    Values: true/false, numbers, ``[a, b, ...]`` lists of numbers, or strings.
    """
    if ':=' not in text:
        raise ValueError(f'expected name:=value, got {text!r}')
    name, raw = text.split(':=', 1)
    raw = raw.strip()
    if raw.lower() in ('true', 'false'):
        return name, raw.lower() == 'true'
    if raw.startswith('[') and raw.endswith(']'):
        return name, [float(v) for v in raw[1:-1].split(',') if v.strip()]
    try:
        return name, float(raw) if any(c in raw for c in '.eE') else int(raw)
    except ValueError:
        return name, raw


PROCESS_PARAMETERS = Settings.names() + ('publish_rpy', 'publish_matrix')


def make_settings(parameters):
    """
    Return (Settings, publish_rpy, publish_matrix) from {name: value}; ValueError if bad.

    The names are those of attitude_node's parameters.
    """
    unknown = sorted(set(parameters) - set(PROCESS_PARAMETERS))
    if unknown:
        raise ValueError(f'unknown parameter(s) {unknown}; known: {list(PROCESS_PARAMETERS)}')
    settings = Settings.from_values(parameters)
    problem = settings.problem()
    if problem:
        raise ValueError(problem)
    return (settings, bool(parameters.get('publish_rpy', True)),
            bool(parameters.get('publish_matrix', True)))


_READ_BLOCK = 32768     # messages taken from the reader at a time


def _read_block(reader, stream):
    """Return the next messages of a reader's stream; BagError if the bag is damaged."""
    try:
        return list(islice(stream, _READ_BLOCK))
    except CORRUPT as exc:
        raise BagError(f'{reader.path}: corrupt or truncated bag ({_reason(exc)})') from None
    except Exception as exc:
        if type(exc).__module__.startswith('rosbags'):
            raise BagError(f'{reader.path}: corrupt or truncated bag ({_reason(exc)})') from None
        raise


def run(reader, topics, engine, on_batch, progress=None):
    """
    Feed every message of the mapped input topics, in bag order, to the engine.

    Blocks of consecutive messages go to ``AttitudeEngine.feed_many`` together (the
    same outcome as feeding them one by one); on_batch(batch, bag_ns) is called for each
    block, with its messages' bag times (ndarray int64). Returns a Summary.
    """
    chosen = input_connections(reader, topics)
    summary = Summary()
    by_topic = {topic: name for name, topic in topics.items()}
    names = {conn.id: by_topic[conn.topic] for conn in chosen}
    stream = reader.messages(connections=chosen)
    while True:
        block = _read_block(reader, stream)
        if not block:
            break
        conns, times, raws = zip(*block)
        ids = Counter(c.id for c in conns)
        for conn in chosen:
            summary.read[conn.topic] += ids[conn.id]
        times = np.fromiter(times, dtype=np.int64, count=len(block))
        batch = engine.feed_many([names[c.id] for c in conns], raws, times.tolist())
        on_batch(batch, times)
        if progress is not None:
            progress.update(len(block))
    for name, stats in engine.stats.items():
        if stats.by_reason:
            summary.rejected[topics[name]] = dict(stats.by_reason)
    summary.time_jumps = engine.time_jumps
    return summary


def message_total(reader, topics):
    """Return how many messages the mapped input topics hold (for a progress bar)."""
    wanted = set(topics.values())
    return sum(c.msgcount for c in reader.connections if c.topic in wanted)


def process(in_path, out_path, *, topics=None, parameters=None, storage=None, force=False,
            progress=None):
    """
    Process a bag like attitude_node would and write its outputs to a new bag.

    Parameters
    ----------
    in_path, out_path : path-like
        The input bag; the output bag (must not exist unless force).
    topics : dict, optional
        {input name: topic}, default DEFAULT_INPUT_TOPICS.
    parameters : dict, optional
        attitude_node parameters by name (frames, increment_frame, tolerances, ...).
    storage : 'sqlite3' or 'mcap', optional
        Output storage; default: as the input.
    force : bool
        Replace an existing output.
    progress : callable, optional
        progress(total) returning an object with update(n) and close().

    Returns
    -------
    Summary

    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    topics = {**DEFAULT_INPUT_TOPICS, **(topics or {})}
    settings, publish_rpy, publish_matrix = make_settings(parameters or {})
    out_path = Path(out_path)
    if out_path.exists() and not force:
        raise BagError(f'{out_path}: exists; not overwritten without --force')
    reader = open_reader(in_path)
    storage = storage or storage_of(in_path)
    if storage not in STORAGES:
        raise BagError(f'unknown storage {storage!r}; use one of {list(STORAGES)}')
    partial = out_path.with_name(f'.{out_path.name}.partial-{os.getpid()}')
    shutil.rmtree(partial, ignore_errors=True)
    bar = progress(message_total(reader, topics)) if progress else None
    try:
        store = typestore()
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        with Writer(partial, version=9, storage_plugin=plugin) as writer:
            conns = {name: writer.add_connection(OUTPUT_TOPICS[name], msgtype, typestore=store)
                     for name, msgtype in OUTPUT_TYPES.items()}
            sink = BagWriter(writer, conns)
            written = Counter()
            frame = settings.base_frame
            attitude_outputs = ('attitude',) + ('rpy',) * publish_rpy + (
                ('attitude_matrix',) * publish_matrix)

            def on_batch(batch, bag_ns):
                # the same serialized messages attitude_node publishes, in its order
                at = bag_ns[batch.index]
                groups = []
                for rows in (~batch.is_vector, batch.is_vector):
                    if not rows.any():
                        continue
                    stamps = batch.stamps[rows]
                    if rows is batch.is_vector:
                        outputs = ('vector_rotated',)
                        parts = [conv.encode_vector3_stamped_rows(stamps, frame,
                                                                  batch.vector[rows])]
                    else:
                        outputs = attitude_outputs
                        parts = [conv.encode_quaternion_stamped_rows(stamps, frame,
                                                                     batch.attitude[rows])]
                        if publish_rpy:
                            parts.append(conv.encode_vector3_stamped_rows(
                                stamps, frame, batch.rpy[rows]))
                        if publish_matrix:
                            m = core.to_matrix(batch.attitude[rows], assume_unit=True)
                            parts.append(conv.encode_matrix_3x3_rows(m.reshape(-1, 9)))
                    groups.append(Rows(outputs, at[rows], parts, np.flatnonzero(rows)))
                    for output in outputs:
                        written[OUTPUT_TOPICS[output]] += int(rows.sum())
                sink.add(groups)

            summary = run(reader, topics, AttitudeEngine(settings), on_batch, bar)
            sink.flush()
            summary.written = written
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    finally:
        reader.close()
        if bar is not None:
            bar.close()
    if out_path.exists():
        shutil.rmtree(out_path) if out_path.is_dir() else out_path.unlink()
    _finish(partial, out_path)
    return summary


def _finish(partial, out_path):
    """Move the finished bag into place, its files renamed after the final name."""
    for f in partial.iterdir():
        if f.stem == partial.name:
            f.rename(partial / f'{out_path.name}{f.suffix}')
    meta = partial / 'metadata.yaml'
    if meta.exists():
        meta.write_text(meta.read_text().replace(partial.name, out_path.name))
    partial.rename(out_path)


def attitude_stream(in_path, topics=None, parameters=None):
    """
    Return the recorded inputs and the node's outputs of a bag, as arrays (for plots).

    Returns
    -------
    dict with 't0' (ns), 'inputs' {topic: (times_s, quaternions (N, 4))} of recorded
    absolute attitudes, and 'times_s', 'attitude' (N, 4), 'rpy' (N, 3) of the outputs.

    """
    topics = {**DEFAULT_INPUT_TOPICS, **(topics or {})}
    settings, _, _ = make_settings(parameters or {})
    reader = open_reader(in_path)
    engine = AttitudeEngine(settings)
    times, att, rpy = [], [], []
    recorded = {}
    t0 = reader.start_time

    def on_batch(batch, bag_ns):
        rows = ~batch.is_vector
        times.append((bag_ns[batch.index[rows]] - t0) * 1e-9)
        att.append(batch.attitude[rows])
        rpy.append(batch.rpy[rows])

    try:
        summary = run(reader, topics, engine, on_batch)
        decoders = {topics['orientation']: conv.decode_quaternion_stamped,
                    topics['imu']: conv.decode_imu}
        absolute = [c for c in reader.connections if c.topic in decoders]
        for conn, bag_ns, raw in reader.messages(connections=absolute):
            try:
                q = decoders[conn.topic](raw)[2]
            except conv.CdrError:
                continue                     # counted as undecodable by the run above
            recorded.setdefault(conn.topic, ([], []))
            recorded[conn.topic][0].append((bag_ns - t0) * 1e-9)
            recorded[conn.topic][1].append(q)
    finally:
        reader.close()
    return {
        't0': t0, 'summary': summary,
        'inputs': {k: (np.array(v[0]), np.array(v[1], dtype=float).reshape(-1, 4))
                   for k, v in recorded.items()},
        'times_s': np.concatenate(times) if times else np.empty(0),
        'attitude': np.concatenate(att) if att else np.empty((0, 4)),
        'rpy': np.concatenate(rpy) if rpy else np.empty((0, 3)),
    }
