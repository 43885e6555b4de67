"""
Offline processing of rosbag2 recordings with exactly the node's rules.

The recorded bytes go to the engine (``batch.feed_many``, the outcome of ``feed``
for each message) exactly as the live node's do, and the outputs are the bytes the node
publishes (``quat_tools.outputs``), so ``process`` gives the stream attitude_node would
have published. Nothing here imports rclpy.
"""

from collections import Counter
from contextlib import contextmanager
from dataclasses import dataclass, field
import os
from pathlib import Path
import shutil
import sqlite3

import numpy as np

from . import reading
from .reading import BagError, DEFAULT_INPUT_TOPICS, STORAGES
from .writer import BagWriter, Rows
from .. import conversions as conv
from ..batch import feed_many
from ..engine import AttitudeEngine
from ..inputs import Ignored, INPUTS
from ..outputs import BY_NAME, OutputPolicy, OUTPUTS, Sources

# in a bag every topic is absolute: the node's relative names under /
OUTPUT_TOPICS = {o.name: '/' + o.topic.lstrip('/') for o in OUTPUTS}


def seconds_text(stamp_ns):
    """Return a stamp in ns as seconds in decimal, exactly (``12.000000345``)."""
    sign = '-' if stamp_ns < 0 else ''
    sec, ns = divmod(abs(int(stamp_ns)), 10**9)
    return f'{sign}{sec}.{ns:09d}'


def _instant(text, start_ns):
    """Return a window bound in bag ns: seconds since the epoch, or '+S' after start_ns."""
    from decimal import Decimal, InvalidOperation
    relative = text.startswith('+')
    try:
        value = Decimal(text[1:] if relative else text)
    except InvalidOperation:
        raise BagError(f'a time must be seconds since the epoch or +SECONDS after the '
                       f"bag's start, got {text!r}") from None
    if not value.is_finite():
        raise BagError(f'a time must be finite, got {text!r}')
    ns = int((value * 10**9).to_integral_value())
    return start_ns + ns if relative else ns


class Window:
    """
    A time window of a run (``--start`` / ``--end``): outputs whose bag time is in it.

    The engine still runs from the bag's start (attitude, continuity, RPY turns, history
    are those of the whole run); only what is written is restricted, so a window is the
    full run's output restricted to ``start <= bag time <= end``, both inclusive. Bounds
    are seconds since the epoch or ``+S`` after the bag's start; None: open.
    """

    def __init__(self, start=None, end=None):
        self.start_text, self.end_text = start, end
        self.start = self.end = None

    @property
    def whole(self):
        """Return whether no bound is set."""
        return self.start_text is None and self.end_text is None

    def resolve(self, reader):
        """Fix the bounds for one bag; BagError if the window misses the bag."""
        first, last = reader.start_time, max(reader.end_time - 1, reader.start_time)
        self.start = None if self.start_text is None else _instant(self.start_text, first)
        self.end = None if self.end_text is None else _instant(self.end_text, first)
        if self.start is not None and self.end is not None and self.start > self.end:
            raise BagError(f'the window ends before it starts: {seconds_text(self.start)} '
                           f'> {seconds_text(self.end)} s')
        lo = first if self.start is None else self.start
        hi = last if self.end is None else self.end
        if hi < first or lo > last:
            raise BagError(f'{reader.path}: the window [{seconds_text(lo)}, '
                           f'{seconds_text(hi)}] s is outside the bag ([{seconds_text(first)}, '
                           f'{seconds_text(last)}] s); nothing written')
        return self

    def require(self, path, kept, total):
        """Raise BagError if the window keeps no attitude (kept of the run's total)."""
        if not kept:
            lo = '-inf' if self.start is None else seconds_text(self.start)
            hi = 'inf' if self.end is None else seconds_text(self.end)
            raise BagError(f'{path}: no attitude in the window [{lo}, {hi}] s of bag time '
                           f'(the run gave {total}, all outside it); nothing written')

    def mask(self, bag_ns):
        """Return which of the bag times (int ns) are in the window, a bool array."""
        t = np.asarray(bag_ns, dtype=np.int64)
        keep = np.ones(t.shape, dtype=bool)
        if self.start is not None:
            keep &= t >= self.start
        if self.end is not None:
            keep &= t <= self.end
        return keep

    def rows(self, rows):
        """Return writer Rows restricted to the window (None when none is left)."""
        keep = self.mask(rows.bag_ns)
        if keep.all():
            return rows
        if not keep.any():
            return None
        return Rows(rows.names, rows.bag_ns[keep], tuple(part[keep] for part in rows.parts),
                    None if rows.rank is None else rows.rank[keep])


@dataclass
class Summary:
    """What a run did: messages read, written, rejected (by topic and reason), time jumps."""

    read: Counter = field(default_factory=Counter)
    written: Counter = field(default_factory=Counter)
    attitudes: int = 0                               # attitude outputs of the whole run
    rejected: dict = field(default_factory=dict)
    ignored: Counter = field(default_factory=Counter)
    time_jumps: int = 0
    fusion: dict = field(default_factory=dict)        # imu_mode fused: the filter's counts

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
        if self.ignored:
            out.append(f'ignored {sum(self.ignored.values())} messages not for this run '
                       f'(a TFMessage without the attitude transform, a magnetometer '
                       f'without use_magnetometer): {counts(self.ignored)}')
        out.append(f'time jumps (resets): {self.time_jumps}')
        if self.fusion:
            out.append('fusion: ' + ', '.join(f'{k} {n}' for k, n in self.fusion.items())
                       + ' (imu samples)')
        return out


def gave_nothing(reader, topics, engine):
    """
    Return the error of a run whose messages gave no attitude: what each input's did, why.

    Per input read: its counts (accepted, rejected by reason, ignored) and the last
    rejection or reason for ignoring, then a topic that a mapping could read instead.
    """
    parts = []
    for name, stats in engine.stats.items():
        if not stats.received:
            continue
        what = [f'{stats.received} read']
        if stats.accepted:
            what.append(f'{stats.accepted} accepted')
        if stats.rejected:
            reasons = ', '.join(f'{r} {n}' for r, n in sorted(stats.by_reason.items()))
            what.append(f'{stats.rejected} rejected ({reasons}; the last: '
                        f'{stats.last_rejection})')
        if stats.ignored:
            what.append(f'{stats.ignored} ignored ({stats.last_ignored})')
        parts.append(f"{topics[name]} as {name}: {', '.join(what)}")
    return (f"{reader.path}: no attitude from the messages read: {'; '.join(parts)}"
            f'{reading.mapping_hint(reader, topics, engine.settings)}; nothing written')


def run(reader, topics, settings, on_batch, progress=None, required=(), prepare=None):
    """
    Feed every message of the mapped input topics, in bag order, to a new engine.

    ``required``: the topics mapped on purpose, which must be in the bag. The engine runs
    with ``settings`` and the orientation_type of the bag's orientation topic.

    Blocks of consecutive messages go to ``batch.feed_many`` together (the
    same outcome as feeding them one by one); on_batch(batch, bag_ns, sources) is called
    for each block, with its messages' bag times (ndarray int64) and the messages
    (outputs.Sources). ``prepare(engine)``, if given, is called before the first message.
    Returns a Summary.
    """
    chosen = reading.input_connections(reader, topics, required, settings)
    if not chosen:
        # (rosbags reads every connection for an empty list: never pass one)
        raise BagError(reading.no_input_message(reader, topics, settings))
    refusal = reading.no_attitude_message(reader, topics, chosen, settings)
    if refusal is not None:
        raise BagError(refusal)
    settings = reading.bag_settings(reader, chosen, topics, settings)
    engine = AttitudeEngine(settings)
    if prepare is not None:
        prepare(engine)
    summary = Summary()
    by_topic = {topic: name for name, topic in topics.items()}
    names = {conn.id: by_topic[conn.topic] for conn in chosen}
    read = Counter()
    name_of = np.array([''] * (max(names) + 1), dtype=object)
    for conn_id, name in names.items():
        name_of[conn_id] = name
    for block in reading.blocks(reader, chosen):
        counts = np.bincount(block.ids, minlength=len(name_of))
        for conn in chosen:
            read[conn.id] += int(counts[conn.id])
            summary.read[conn.topic] += int(counts[conn.id])
        times, raws = block.bag_ns, block.raws
        run_names = name_of[block.ids].tolist()
        batch = feed_many(engine, run_names, raws, times.tolist())
        summary.attitudes += len(batch.index) - int(batch.is_vector.sum())
        on_batch(batch, times, Sources(run_names, raws, settings))
        if progress is not None:
            progress.update(len(block))
    reading.check_counts(reader, {c.id: read[c.id] for c in chosen})
    if not read:
        raise BagError(reading.no_input_message(reader, topics, settings))
    if not summary.attitudes:
        raise BagError(gave_nothing(reader, topics, engine))
    engine.finish()
    for name, stats in engine.stats.items():
        if stats.by_reason:
            summary.rejected[topics[name]] = dict(stats.by_reason)
        if stats.ignored:
            summary.ignored[topics[name]] = stats.ignored
    summary.time_jumps = engine.time_jumps
    if engine.fusion is not None:
        summary.fusion = dict(engine.fusion.counts)
    return summary


def process(in_path, out_path, settings, *, topics=None, storage=None, force=False,
            progress=None, smooth=False, window=None, keep_inputs=False):
    """
    Process a bag like attitude_node would and write its outputs to a new bag.

    Parameters
    ----------
    in_path, out_path : path-like
        The input bag; the output bag (must not exist unless force).
    settings : quat_tools.parameters.Settings
        The node's parameters (frames, increment_frame, tolerances, outputs, ...).
    topics : dict, optional
        {input name: topic} mapped on purpose (each must be in the bag); the other
        inputs keep DEFAULT_INPUT_TOPICS.
    storage : 'sqlite3' or 'mcap', optional
        Output storage; default: as the input.
    force : bool
        Replace an existing output.
    progress : callable, optional
        Called as progress(total); returns an object with update(n) and close().
    smooth : bool
        For imu_mode fused: the attitudes of the imu messages from the filter's offline,
        non-causal variant (forward and backward over the whole run: see
        ``fusion.Fusion.smoothed``), not the live stream. A first pass reads the bag to
        record what the filter is given; the second writes the outputs.
    window : Window, optional
        Write only the outputs in this time window (the run still starts at the bag's
        start).
    keep_inputs : bool
        Also write every input message read, unchanged (its topic, type, bag time and
        bytes; in the window if one is given), each before the outputs it gave: the
        recorded and the processed streams in one bag.

    Returns
    -------
    Summary

    """
    required = set((topics or {}).values())
    topics = {**DEFAULT_INPUT_TOPICS, **(topics or {})}
    _check_output(in_path, out_path, force)
    prepare = _smoothing(in_path, topics, settings, required) if smooth else None
    reader = reading.open_reader(in_path)
    bar = None
    policy = OutputPolicy(settings)
    try:
        window = (window or Window()).resolve(reader)
        bar = progress(reading.message_total(reader, topics)) if progress else None
        names = [o.name for o in OUTPUTS if o.name in policy.names]
        kept = _kept_inputs(reader, topics, required) if keep_inputs else {}
        with output_bag(out_path, storage or reading.storage_of(in_path), names,
                        kept) as sink:
            written = Counter()

            def on_batch(batch, bag_ns, sources):
                # the same serialized messages attitude_node publishes, in its order
                at = bag_ns[batch.index]
                groups = policy.rows(batch, at, sources)
                rows = [Rows(g.names, at[g.rows], g.parts, rank)
                        for g, rank in zip(groups, _ranks(groups))]
                if kept:
                    rows = _with_inputs(_input_rows(bag_ns, sources, topics), rows,
                                        [batch.index[g.rows] for g in groups])
                if not window.whole:
                    rows = _reranked([r for r in (window.rows(r) for r in rows)
                                      if r is not None])
                sink.add(rows)
                for r in rows:
                    for name in r.names:
                        written[OUTPUT_TOPICS.get(name, name)] += len(r.bag_ns)

            summary = run(reader, topics, settings, on_batch, bar, required, prepare)
            window.require(in_path, written[OUTPUT_TOPICS['attitude']], summary.attitudes)
            summary.written = written
            if smooth:
                summary.fusion = prepare.counts
    finally:
        reader.close()
        if bar is not None:
            bar.close()
    return summary


def _smoothing(in_path, topics, settings, required):
    """
    Read the bag once with a recording filter; return the prepare() that replays it smoothed.

    Refused (BagError) unless imu_mode is fused and the imu is the only attitude input
    accepted: the offline filter cannot take another input's attitude in the middle.
    """
    if settings.imu_mode != 'fused':
        raise BagError('--smooth smooths the fused attitude: it needs -p imu_mode:=fused')
    engines = []

    def record(engine):
        engine.fusion.record()
        engines.append(engine)
    reader = reading.open_reader(in_path)
    try:
        run(reader, topics, settings, lambda *args: None, None, required, record)
    finally:
        reader.close()
    (engine,) = engines
    others = {name: engine.stats[name].accepted for name, source in INPUTS.items()
              if name != 'imu' and source.moves(engine.settings)
              and engine.stats[name].accepted}
    if others:
        raise BagError('--smooth fuses the imu (and magnetic_field) input alone; this bag '
                       f'also has accepted attitudes from {others} (map them away or '
                       'process without --smooth)')
    attitudes = engine.fusion.smoothed()

    def replay(new):
        new.fusion.replay(attitudes)
    replay.counts = dict(engine.fusion.counts)
    return replay


def _check_output(in_path, out_path, force):
    """Refuse an output that would overwrite without force, or is / holds / lies in the input."""
    _check_paths(Path(in_path), Path(out_path))
    if Path(out_path).exists() and not force:
        raise BagError(f'{out_path}: exists; not overwritten without --force')


@contextmanager
def output_bag(out_path, storage, names, inputs=None):
    """
    Write a new bag of the given outputs: yield a BagWriter; the bag appears at the end.

    ``inputs``: {topic: msgtype} of input topics written beside them (their rows name
    the topic).

    The bag is written under a temporary name beside out_path and moved into place (an
    existing out_path replaced) when the block ends without an error; on any error or
    interrupt nothing is left. A write that fails is a BagError naming the output.
    """
    rosbag2 = reading.need('rosbags.rosbag2')
    out_path = Path(out_path)
    if storage not in STORAGES:
        raise BagError(f'unknown storage {storage!r}; use one of {list(STORAGES)}')
    partial = out_path.with_name(f'.{out_path.name}.partial-{os.getpid()}')
    shutil.rmtree(partial, ignore_errors=True)
    try:
        store = reading.typestore()
        plugin = (rosbag2.StoragePlugin.MCAP if storage == 'mcap'
                  else rosbag2.StoragePlugin.SQLITE3)
        with rosbag2.Writer(partial, version=9, storage_plugin=plugin) as writer:
            conns = {name: writer.add_connection(OUTPUT_TOPICS[name], BY_NAME[name].msgtype,
                                                 typestore=store) for name in names}
            conns.update({topic: writer.add_connection(topic, msgtype, typestore=store)
                          for topic, msgtype in (inputs or {}).items()})
            sink = BagWriter(writer, conns)
            yield sink
            sink.flush()
        if out_path.exists():
            shutil.rmtree(out_path) if out_path.is_dir() else out_path.unlink()
        _finish(partial, out_path)
    except BaseException as exc:
        shutil.rmtree(partial, ignore_errors=True)
        if isinstance(exc, (OSError, sqlite3.Error)) or type(exc).__name__ == 'WriterError':
            raise BagError(f'{out_path}: cannot write the output bag '
                           f'({reading.reason(exc)})') from None
        raise


@contextmanager
def output_file(out_path, what, suffix=''):
    """
    Yield a temporary path beside out_path to write a file to; it replaces out_path at the end.

    On an error or an interrupt nothing is left; a write that fails (OSError) is a
    BagError naming the output and the cause. suffix: kept at the end of the temporary
    name (a writer that reads the format from it).
    """
    out = Path(out_path)
    partial = out.with_name(f'.{out.name}.partial-{os.getpid()}{suffix}')
    try:
        yield partial
        partial.replace(out)
    except OSError as exc:
        raise BagError(f'{out}: cannot write the {what} ({reading.reason(exc)})') from None
    finally:
        if partial.exists():
            partial.unlink()


def _order(sorting):
    """Return the rank of each row from the order that sorts them (argsort, lexsort)."""
    rank = np.empty(len(sorting), dtype=np.int64)
    rank[sorting] = np.arange(len(sorting))
    return rank


def _split(values, sizes):
    """Return values cut into consecutive pieces of the given sizes."""
    bounds = np.cumsum([0] + list(sizes))
    return [values[lo:hi] for lo, hi in zip(bounds[:-1], bounds[1:])]


def _reranked(rows):
    """Return Rows whose ranks, some of them left out, are made 0..n-1 again in order."""
    if len(rows) < 2:
        return [r._replace(rank=None) for r in rows]
    rank = _order(np.argsort(np.concatenate([r.ranks() for r in rows]), kind='stable'))
    return [r._replace(rank=k) for r, k in zip(rows, _split(rank, [len(r.bag_ns) for r in rows]))]


def in_window(data, window):
    """Return an attitude_stream dict restricted to a (resolved) Window, by bag time."""
    keep = window.mask(data['bag_ns'])
    columns = ('times_s', 'bag_ns', 'stamps_ns', 'attitude', 'rpy')
    out = {**data, **{k: data[k][keep] for k in columns}}
    inputs = {}
    for topic, (times, qs) in data['inputs'].items():
        inside = window.mask(data['t0'] + np.round(times * 1e9).astype(np.int64))
        inputs[topic] = (times[inside], qs[inside])
    out['inputs'] = inputs
    return out


def _kept_inputs(reader, topics, required):
    """
    Return {topic: msgtype} of the input topics to copy (--keep-inputs).

    Refused (BagError) where an input topic is also an output's: one bag cannot hold both.
    """
    kept = {c.topic: c.msgtype for c in reading.input_connections(reader, topics, required)}
    clash = sorted(set(kept) & set(OUTPUT_TOPICS.values()))
    if clash:
        raise BagError(f'--keep-inputs: the input topics {clash} are also output topics; '
                       'map the inputs from other names')
    return kept


def _input_rows(bag_ns, sources, topics):
    """
    Return the input messages of a block as writer Rows (their topics as names).

    One group per topic and length (the rows of a group are of one length); each
    message ranks before every output of the block (outputs rank from 0), in its order.
    """
    n = len(sources.raws)
    keys = [(topics[name], len(raw)) for name, raw in zip(sources.names, sources.raws)]
    rows = []
    for topic, size in sorted(set(keys)):
        at = np.array([k for k in range(n) if keys[k] == (topic, size)], dtype=np.int64)
        data = np.frombuffer(b''.join(bytes(sources.raws[k]) for k in at),
                             dtype=np.uint8).reshape(len(at), size)
        rows.append(Rows((topic,), bag_ns[at], (data,), at))     # rank: message index
    return rows


def _with_inputs(inputs, outputs, messages):
    """
    Return the input and output Rows of a block, ranked together: each message, then its outputs.

    ``inputs`` rank by message index; ``messages[j]`` is the message index of each row of
    ``outputs[j]`` (ranked among the outputs). The ranks become one order 0..n-1.
    """
    groups = inputs + outputs
    message = np.concatenate([g.rank for g in inputs] + list(messages))
    after = np.concatenate([np.full(len(g.rank), -1) for g in inputs]
                           + [g.rank for g in outputs])
    rank = _split(_order(np.lexsort((after, message))), [len(g.bag_ns) for g in groups])
    return [g._replace(rank=k) for g, k in zip(groups, rank)]


def _ranks(groups):
    """
    Return each group's ranks: its rows' places among all, by batch row, then group.

    (A batch row can be in two groups: /tf takes a subset of the attitude rows.)
    """
    rows = np.concatenate([g.rows for g in groups]) if groups else np.empty(0, np.int64)
    which = np.concatenate([np.full(len(g.rows), k) for k, g in enumerate(groups)]) \
        if groups else np.empty(0, np.int64)
    return _split(_order(np.lexsort((which, rows))), [len(g.rows) for g in groups])


def _check_paths(in_path, out_path):
    """Refuse an output that is the input, lies inside it, or holds it."""
    source, target = in_path.resolve(), out_path.resolve()
    if target == source:
        raise BagError(f'{out_path}: the output is the input bag')
    if source in target.parents:
        raise BagError(f'{out_path}: the output would be inside the input bag {in_path}')
    if target in source.parents:
        raise BagError(f'{out_path}: the output would hold the input bag {in_path}')


def _finish(partial, out_path):
    """Move the finished bag into place, its files renamed after the final name."""
    for f in partial.iterdir():
        if f.stem == partial.name:
            f.rename(partial / f'{out_path.name}{f.suffix}')
    meta = partial / 'metadata.yaml'
    if meta.exists():
        meta.write_text(meta.read_text().replace(partial.name, out_path.name))
    partial.rename(out_path)


def attitude_stream(in_path, settings, topics=None, window=None):
    """
    Return the recorded inputs and the node's outputs of a bag, as arrays (for plots).

    Returns
    -------
    dict with 't0' (ns), 'summary', 'inputs' {topic: (times_s, quaternions (N, 4))} of
    recorded absolute attitudes, and 'times_s' (bag time since the start), 'bag_ns' (the
    bag times, ns), 'stamps_ns' (their stamps), 'attitude' (N, 4), 'rpy' (N, 3) of the
    attitude outputs. ``window`` (a Window), if given, is resolved for this bag first
    (BagError if it misses it); the caller restricts what it writes with it.

    """
    required = set((topics or {}).values())
    topics = {**DEFAULT_INPUT_TOPICS, **(topics or {})}
    reader = reading.open_reader(in_path)
    if window is not None:
        try:
            window.resolve(reader)
        except BagError:
            reader.close()
            raise
    times, stamps, att, rpy, bag_times = [], [], [], [], []
    recorded = {}
    t0 = reader.start_time
    # the absolute attitudes as recorded, decoded from the run's own messages
    absolute = {'orientation': INPUTS['orientation'].recorded,
                'imu': lambda raw, _: (None, conv.decode_imu(raw)[2])}

    def on_batch(batch, bag_ns, sources):
        rows = ~batch.is_vector
        stamps.append(batch.stamps[rows])
        times.append((bag_ns[batch.index[rows]] - t0) * 1e-9)
        bag_times.append(bag_ns[batch.index[rows]])
        att.append(batch.attitude[rows])
        rpy.append(batch.rpy[rows])
        for k, name in enumerate(sources.names):
            if name not in absolute:
                continue
            try:
                q = absolute[name](sources.raws[k], sources.settings)[1]
            except (conv.CdrError, Ignored):
                continue                     # counted by the run
            series = recorded.setdefault(topics[name], ([], []))
            series[0].append((int(bag_ns[k]) - t0) * 1e-9)
            series[1].append(q)

    try:
        summary = run(reader, topics, settings, on_batch, required=required)
    finally:
        reader.close()
    return {
        't0': t0, 'summary': summary,
        'inputs': {k: (np.array(v[0]), np.array(v[1], dtype=float).reshape(-1, 4))
                   for k, v in recorded.items()},
        'times_s': np.concatenate(times) if times else np.empty(0),
        'bag_ns': np.concatenate(bag_times) if bag_times else np.empty(0, dtype=np.int64),
        'stamps_ns': np.concatenate(stamps) if stamps else np.empty(0, dtype=np.int64),
        'attitude': np.concatenate(att) if att else np.empty((0, 4)),
        'rpy': np.concatenate(rpy) if rpy else np.empty((0, 3)),
    }
