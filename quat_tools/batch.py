"""
The batch path of the engine: a run of serialized messages applied as arrays.

``feed_many(engine, names, raws, times)`` gives exactly the outcome of ``engine.feed`` for
each message in turn: the same acceptances, rejections, counts, time jumps and state; the
same outputs in the same order and stamps, with attitudes from orientations and matrices
and vectors rotated by the latest attitude equal bit for bit, composed increments and gyro
rates to rounding (core.AttitudeTracker.extend), vectors at their stamps (vector_timing
stamp: the SLERP as arrays) and RPY to rounding. Messages are decoded and applied as arrays
wherever they are plainly acceptable (``inputs.Input.decode_rows``: well-formed in their
input's common layout, valid, in stamp order, no time jump, not the first IMU message after
a reset; under stamp timing see _AtStamps); every other message goes through
``engine.feed`` at its place.

The planner reads the engine's state and commits what it applied through the engine's
public interface only (``order``, the StampOrder; ``imu``, the ImuClock; ``accepted_run``,
``tracker``;
for stamp timing ``vectors``, the VectorQueue).
"""

from typing import NamedTuple

import numpy as np

from . import conversions as conv, core
from .engine import MAX_QUEUED
from .inputs import dt_fits, INPUTS, NAMES, PLAIN_VECTOR, Rejected

# Spans shorter than this are fed message by message: below it the arrays cost more.
MIN_BATCH = 16
_CODES = {name: k for k, name in enumerate(NAMES)}
_NAN3 = (np.nan, np.nan, np.nan)
_NAN9 = (np.nan,) * 9


class Batch(NamedTuple):
    """
    What a run of messages produced, one row per output.

    Row k belongs to message ``index[k]`` of the run (rows in message order); its
    ``stamps[k]`` is the output's stamp. ``is_vector[k]`` tells a rotated vector
    (``vector[k]``, rotated by ``attitude[k]``; ``rpy[k]`` is NaN) from a new attitude
    (``attitude[k]`` and ``rpy[k]``; ``vector[k]`` is NaN). ``jumped[k]``: the engine
    reset for a time jump before that output's message (Output.time_jump). ``rate_bias[k]``
    the fused filter's gyro bias estimate then (Output.rate_bias; NaN where none);
    ``covariance[k]`` the attitude's covariance (Output.covariance; NaN where none).
    """

    index: np.ndarray
    stamps: np.ndarray
    attitude: np.ndarray
    rpy: np.ndarray
    vector: np.ndarray
    is_vector: np.ndarray
    jumped: np.ndarray
    rate_bias: np.ndarray
    covariance: np.ndarray


def _batch(index, stamps, attitude, rpy=None, vector=None, rate_bias=None, covariance=None):
    n = len(index)
    nan = np.full((n, 3), np.nan)
    return Batch(np.asarray(index, dtype=np.int64), np.asarray(stamps, dtype=np.int64),
                 np.asarray(attitude, dtype=np.float64).reshape(n, 4),
                 nan if rpy is None else rpy, nan if vector is None else vector,
                 np.full(n, vector is not None), np.zeros(n, dtype=bool),
                 nan if rate_bias is None else rate_bias,
                 np.full((n, 9), np.nan) if covariance is None else covariance)


def _join(pieces, order=False):
    """Concatenate Batch pieces; order: sort the rows by index."""
    if len(pieces) == 1:
        return pieces[0]
    if not pieces:
        return _batch([], [], np.empty((0, 4)))
    joined = Batch(*(np.concatenate(column) for column in zip(*pieces)))
    if order:
        joined = Batch(*(column[np.argsort(joined.index, kind='stable')]
                         for column in joined))
    return joined


class _Outputs:
    """The outputs of feed_many as they come: Batches, and rows of single messages."""

    def __init__(self):
        self.pieces = []
        self.loose = []

    def one(self, index, out):
        """Add the Output of message index, fed by engine.feed()."""
        if out.vector is None:
            self.loose.append((index, out.stamp_ns, out.attitude, out.rpy, _NAN3,
                               out.time_jump, out.rate_bias or _NAN3,
                               out.covariance or _NAN9))
        else:
            self.loose.append((index, out.stamp_ns, out.attitude, _NAN3, out.vector,
                               out.time_jump, _NAN3, _NAN9))

    def add(self, batch):
        """Add a Batch."""
        self._close()
        self.pieces.append(batch)

    def batch(self):
        """Return everything as one Batch, in order."""
        self._close()
        return _join(self.pieces)

    def _close(self):
        if self.loose:
            index, stamps, att, rpy, vec, jumped, bias, cov = zip(*self.loose)
            m = len(index)
            self.pieces.append(Batch(
                np.array(index, dtype=np.int64), np.array(stamps, dtype=np.int64),
                np.array(att, dtype=np.float64).reshape(m, 4),
                np.array(rpy, dtype=np.float64).reshape(m, 3),
                np.array(vec, dtype=np.float64).reshape(m, 3),
                np.array([v is not _NAN3 for v in vec], dtype=bool),
                np.array(jumped, dtype=bool),
                np.array(bias, dtype=np.float64).reshape(m, 3),
                np.array(cov, dtype=np.float64).reshape(m, 9)))
            self.loose = []


def feed_many(engine, names, raws, times_ns):
    """
    Feed a run of serialized messages to engine, in order (see the module docstring).

    Parameters
    ----------
    engine : quat_tools.engine.AttitudeEngine
        The engine whose state the run continues.
    names : str or sequence of str
        The input (one of inputs.NAMES) of every message, or one name for all.
    raws : sequence of bytes
        The messages as CDR.
    times_ns : sequence of int
        The clock for each message (its bag time offline), as feed's ``now``.

    Returns
    -------
    Batch

    """
    n = len(raws)
    if isinstance(names, str):
        codes = np.full(n, _CODES[names])
    else:
        codes = np.fromiter((_CODES[name] for name in names), dtype=np.int64, count=n)
    if engine.mountings is not None and n >= MIN_BATCH:
        cuts = np.flatnonzero(codes == _CODES['tf_static']).tolist()
        if cuts:
            return _between_mountings(engine, codes, raws, times_ns, cuts)
    plan = _Plan(engine, codes, raws, times_ns)
    if (n < MIN_BATCH or engine.tare_window is not None     # a windowed tare: per message
            or not engine.expire_on_input):    # the caller expires vectors: per message
        plan.each(0, n)
    else:
        times = plan.times
        for code in sorted(set(codes.tolist())):
            at = np.flatnonzero(codes == code)
            plan.inputs.append(_Rows(engine, NAMES[code], at, [raws[k] for k in at],
                                     times[at]))
        plan.span(0, n)
    return plan.out.batch()


def _between_mountings(engine, codes, raws, times_ns, cuts):
    """
    Feed a run with static transforms in it (mounting_from_tf): the stretches between.

    Each static transform message is fed at its place, and the stretches between them
    as runs of their own, in which the mountings stay as they are.
    """
    pieces, lo = [], 0
    names = [NAMES[c] for c in codes.tolist()]
    for cut in cuts + [len(raws)]:
        for a, b in ((lo, cut), (cut, min(cut + 1, len(raws)))):
            if b > a:
                part = feed_many(engine, names[a:b], raws[a:b], times_ns[a:b])
                pieces.append(part._replace(index=part.index + a))
        lo = cut + 1
    return _join(pieces)


class _Plan:
    """One feed_many call: the run, the decoded inputs present in it, the outputs."""

    def __init__(self, engine, codes, raws, times_ns):
        self.engine, self.codes, self.raws, self.times_ns = engine, codes, raws, times_ns
        self.times = np.asarray(times_ns, dtype=np.int64)
        self.inputs = []               # the _Rows of every input present, whole run
        self.out = _Outputs()

    def each(self, lo, hi):
        """Feed raws[lo:hi] one by one through engine.feed."""
        engine = self.engine
        feed = engine.feed
        for k in range(lo, hi):
            t = self.times_ns[k]
            try:
                out = feed(NAMES[self.codes[k]], self.raws[k], lambda: t)
            except Rejected:
                out = None
            if out is not None:
                self.out.one(k, out)
            if engine.vectors.released:           # vectors this attitude released
                for out in engine.vectors.take_released():
                    self.out.one(k, out)

    def span(self, lo, hi):
        """Apply raws[lo:hi] as arrays, where plain; feed the other messages one by one."""
        cur = lo
        while cur < hi:
            start = [int(np.searchsorted(r.at, cur)) for r in self.inputs]
            # the first message from cur on that is not plain, looked for in windows
            # growing from cur (so one input's long plain stretch is not scanned again
            # and again while another input stops every stretch early)
            width = 256
            while True:
                limit = min(hi, cur + width)
                end = limit
                for r, i in zip(self.inputs, start):
                    m = int(np.searchsorted(r.at, limit))
                    j = r.plain_until(i, m)
                    if j < m:
                        end = min(end, int(r.at[j]))
                if end < limit or limit == hi:
                    break
                width *= 4
            applied = self.apply(cur, start, end) if end - cur >= MIN_BATCH else None
            if applied is None:                   # too short, or not plain in time order
                self.each(cur, end)
            else:
                self.out.add(applied)
            if end >= hi:
                break
            self.each(end, end + 1)
            cur = end + 1

    def apply(self, cur, start, end):
        """
        Apply the plain messages of the inputs from start (indices) to run position end.

        cur: the run position of the first. Returns a Batch, or None (nothing done) where
        stamp-timed vectors meet what the arrays do not model (see _AtStamps.plan).
        """
        engine = self.engine
        ranges = [(r, i, int(np.searchsorted(r.at, end))) for r, i in zip(self.inputs, start)]
        moving = [(r, i, k) for r, i, k in ranges
                  if r.effect not in ('vector', 'magnetic') and k > i]
        vectors = [(r, i, k) for r, i, k in ranges if r.effect == 'vector' and k > i]
        magnetic = [(r, i, k) for r, i, k in ranges if r.effect == 'magnetic' and k > i]
        if len(moving) > 1 and any(r.effect == 'fused' for r, _, _ in moving):
            return None      # the filter adopts each other attitude in turn: feed() does
        fused = [(r, i, k) for r, i, k in moving if r.effect == 'fused']
        plan = _magnetic_plan(engine, fused, magnetic)
        if plan is None:
            return None      # two magnetometer samples between imu samples: feed() does
        mags, early, late = (None, [], []) if plan is _UNUSED else plan
        at = np.empty(0, dtype=np.int64)
        stamps = np.empty(0, dtype=np.int64)
        if moving:
            at = np.concatenate([r.at[i:k] for r, i, k in moving])
            order = np.argsort(at, kind='stable')
            at = at[order]
            stamps = np.concatenate([r.block.stamps[i:k] for r, i, k in moving])[order]
        timed = None
        if engine.vectors.history is not None:
            timed = _AtStamps.plan(engine, self.times[cur:end], cur, at, stamps, vectors)
            if timed is None:
                return None
        before = engine.tracker.attitude
        attitudes = np.empty((0, 4))
        pieces = []
        for field, stamp in early:           # those before the first imu sample
            engine.fusion.magnetic(field, stamp)
        if moving:
            steps = [r.fused_steps(i, k, mags) if r.effect == 'fused' else r.steps(i, k)
                     for r, i, k in moving]
            if engine.covariance is not None:             # publish_imu (before accept())
                kinds, dts, covs = (np.concatenate(column)[order] for column in zip(
                    *[r.covariance_steps(i, k) for r, i, k in moving]))
            rows, absolute, trusted = (np.concatenate(column)[order] for column in zip(*steps))
            attitudes, rpy = engine.tracker.extend(rows, absolute, trusted)
            for r, i, k in moving:
                r.accept(i, k)
            bias = cov = None
            if engine.covariance is not None:
                if fused:                                 # then the only moving input
                    bias = engine.fusion.row_bias
                cov = engine.covariance.rows(kinds, dts, covs, attitudes)
            # a zero stamp is no stamp: the output takes the clock (the bag time offline)
            out_stamps = np.where(stamps != 0, stamps, self.times[at])
            pieces.append(_batch(at, out_stamps, attitudes, rpy, rate_bias=bias,
                                 covariance=cov))
            if engine.fusion is not None and moving[0][0].effect != 'fused':
                # the filter adopts the last of these attitudes, as feed() leaves it
                engine.fusion.adopt(tuple(engine.frames.untared(attitudes[-1]).tolist()))
        for r, i, k in magnetic:
            if plan is _UNUSED:                         # not used: each one Ignored
                engine.ignored_run(r.name, k - i)
                continue
            for field, stamp in late:                   # after the last imu sample
                engine.fusion.magnetic(field, stamp)
            r.accept(i, k)
        if timed is not None:
            pieces += timed.apply(attitudes[stamps != 0])
        for r, i, k in vectors:
            # vectors without a stamp to take: the latest attitude before each (or the one
            # before all)
            loose = (slice(i, k) if timed is None
                     else i + np.flatnonzero(r.block.stamps[i:k] == 0))
            if not len(r.at[loose]):
                continue
            latest = np.searchsorted(at, r.at[loose]) - 1
            q = np.where((latest >= 0)[:, None], attitudes[np.maximum(latest, 0)],
                         before) if len(at) else np.broadcast_to(before, (len(latest), 4))
            rotated = core.rotate(q, r.block.values[loose], assume_unit=True)
            engine.accepted_run(r.name, r.block.stamps[loose])
            s = r.block.stamps[loose]
            pieces.append(_batch(r.at[loose], np.where(s != 0, s, self.times[r.at[loose]]), q,
                                 vector=rotated))
        return _join(pieces, order=True)


class _Rows:
    """
    The messages of one input in the run, decoded (inputs.Block), under the engine's rules.

    ``block.plain`` marks the messages that feed() would accept with nothing but the
    ordinary effect, as far as the message alone tells; stamp order and the IMU's time
    reference, which depend on the engine's state, are checked as the span goes.
    """

    def __init__(self, engine, name, at, raws, times_ns):
        self.engine, self.name, self.at = engine, name, at
        self.raws = raws
        settings = engine.settings
        source = INPUTS[name]
        self.effect = source.effect(settings)
        block = source.decode_rows(raws, times_ns, settings, engine.tracker)
        if engine.mountings is not None and source.sensor_frame and block.plain.any():
            block = self._mounted(block)
        elif not engine.frames.identity and block.plain.any():
            # the plain rows only: the others go through feed(), which converts them there
            values = block.values.copy()
            values[block.plain] = engine.frames.convert(self.effect, values[block.plain])
            block = block._replace(values=values)
        self.block = block
        self.plain = block.plain
        if self.effect in ('rate', 'fused'):
            t = block.times
            self.dt = np.empty(len(raws))
            self.dt[0] = np.nan                # against the time reference: see plain_until
            self.dt[1:] = (t[1:] - t[:-1]).astype(np.float64) * 1e-9
            self.plain = self.plain.copy()
            self.plain[1:] &= dt_fits(self.dt[1:], settings.imu_max_dt)

    def _mounted(self, block):
        """
        Return block with its plain rows converted by their sensor frames' mountings.

        Under mounting_from_tf (the mountings do not change within the run): rows of a
        frame with no known mounting are not plain (feed() rejects them at their place).
        """
        engine, plain = self.engine, block.plain.copy()
        values = block.values.copy()
        frames_ids = np.array([conv.decode_frame_id(self.raws[k]) if plain[k] else ''
                               for k in range(len(self.raws))], dtype=object)
        for frame in set(frames_ids[plain].tolist()):
            rows = plain & (frames_ids == frame)
            try:
                frames, conversion = engine.sensor_frames(self.name, frame, self.effect)
            except Rejected:
                plain &= ~rows
                continue
            if not frames.identity:
                values[rows] = frames.convert(conversion, values[rows])
        return block._replace(values=values, plain=plain)

    def plain_until(self, i, n):
        """Return the first index in [i, n) of a message not plainly acceptable now (or n)."""
        if i >= n or not self.plain[i]:
            return i
        if self.effect in ('rate', 'fused'):
            dt = self._dt_to_reference(i)
            if dt is None or not dt_fits(dt, self.engine.settings.imu_max_dt):
                return i
        return self._in_order_until(i, n)

    def _in_order_until(self, lo, n):
        """Return the first index in [lo, n) not plain or out of stamp order (n if none)."""
        return self.engine.order.in_order_until(self.name, self.block.stamps, self.plain, lo,
                                                n)

    def _dt_to_reference(self, i):
        """Return rate i's dt from the engine's IMU time reference (None: no reference)."""
        return self.engine.imu.dt_from(int(self.block.times[i]))

    def steps(self, i, k):
        """
        Return messages i..k-1 (all plain) as AttitudeTracker.extend takes them.

        (rows (m, 4), absolute (m,), trusted (m,)): attitudes as recorded, increments as
        recorded, or the increments of the IMU rates over their dt.
        """
        m = k - i
        values = self.block.values[i:k]
        if self.effect == 'rate':
            dts = self.dt[i:k].copy()
            dts[0] = self._dt_to_reference(i)
            increments = core.AttitudeTracker.rate_increments(values, dts)
            return increments, np.zeros(m, dtype=bool), np.ones(m, dtype=bool)
        return values, np.full(m, self.effect == 'attitude'), np.zeros(m, dtype=bool)

    def covariance_steps(self, i, k):
        """
        Return messages i..k-1 (all plain) as Covariance.rows takes them: (kinds, dts, covs).

        kinds: 0 absolute, 1 increment, 2 rate, 3 fused; dts (m,) s of the rates and fused
        samples; covs (m, 3, 3) the absolute attitudes' covariances in the output's base.
        """
        m = k - i
        engine = self.engine
        code = {'attitude': 0, 'increment': 1, 'rate': 2, 'fused': 3}[self.effect]
        dts = np.zeros(m)
        covs = np.zeros((m, 3, 3))
        if code >= 2:
            dts = self.dt[i:k].copy()
            dts[0] = self._dt_to_reference(i)
        elif code == 0:
            given = INPUTS[self.name].covariance_rows(self.raws[i:k], engine.settings)
            covs = engine.frames.base_covariance(given, engine.covariance.default)
        return np.full(m, code), dts, covs

    def fused_steps(self, i, k, mags):
        """
        Return messages i..k-1 (all plain) of imu_mode fused as steps (see steps).

        The filter runs over them (fusion.Fusion.update_rows) with mags (m, 3), the
        magnetometer sample applied right after each (zeros: none; _magnetic_plan).
        """
        engine = self.engine
        dts = self.dt[i:k].copy()
        dts[0] = self._dt_to_reference(i)
        values = self.block.values[i:k]
        q = engine.fusion.update_rows(values[:, :3], values[:, 3:], dts, mags,
                                      self.block.times[i:k])
        if not engine.frames.identity:
            q = engine.frames.tared(q)
        m = k - i
        return q, np.ones(m, dtype=bool), np.ones(m, dtype=bool)

    def accept(self, i, k):
        """Count messages i..k-1 as accepted and applied, as feed() does."""
        reference = (int(self.block.times[k - 1]) if self.effect in ('rate', 'fused')
                     else None)
        self.engine.accepted_run(self.name, self.block.stamps[i:k], reference)


class _AtStamps:
    """
    A span's vectors under vector_timing stamp, as feed() treats each (engine._vector_at).

    Where every message of the span is plain and its attitude samples (the moving outputs
    with a stamp) come in stamp order, none older than the history's newest, the history
    at run position p is the history before the span plus the span's samples before p.
    Then each vector's fate is an index computation: rotated at once (its stamp within
    the history then), ``too_old``, or queued; a queued vector (and each one already
    waiting) is released by the first sample after it at or past its stamp, unless
    vector_timeout expires it first (feed() expires before it takes the message there).
    """

    @classmethod
    def plan(cls, engine, times, cur, at, stamps, vectors):
        """
        Return the plan of the span from run position cur, or None where it is not plain.

        times: the clock of each message of the span; at, stamps: the moving outputs'
        run positions and stamps; vectors: (_Rows, i, k) of the vector inputs in the span.
        """
        self = cls()
        self.engine = engine
        history, pending = engine.vectors.history, engine.vectors.pending
        span = history.span
        nonzero = stamps != 0
        sample_at, sample_stamps = at[nonzero], stamps[nonzero]
        if len(sample_stamps) and (np.any(np.diff(sample_stamps) < 0)
                                   or (span and sample_stamps[0] < span[1])):
            return None                       # samples out of stamp order: per message
        if np.any(np.diff(times) < 0):
            return None                       # a clock going back: expiry per message
        old = np.array([item[0] for item in pending], dtype=np.int64)
        arrived = np.array([item[2] for item in pending], dtype=np.int64)
        if len(arrived) and (np.any(np.diff(arrived) < 0) or arrived[-1] > times[0]):
            return None
        pos, vstamps, values = _stamped_vectors(vectors)
        if len(old) and len(vstamps) and vstamps.min() < old.max():
            return None                       # the stale rule would meet a released one
        waiting_values = np.array([item[1] for item in pending],
                                  dtype=np.float64).reshape(-1, 3)
        if not (np.abs(waiting_values) < PLAIN_VECTOR).all():
            return None                       # one waiting that rotates only one by one
        self.received = len(pos)
        self.sample_at, self.sample_stamps = sample_at, sample_stamps
        # the history at each vector: the samples before it
        n_before = len(history)
        count = n_before + np.searchsorted(sample_at, pos)
        inside = count - 1 - n_before
        newest = np.where(inside >= 0, sample_stamps[np.maximum(inside, 0)]
                          if len(sample_stamps) else 0, span[1] if span else 0)
        direct = (count > 0) & (vstamps <= newest)
        self.direct = pos[direct], vstamps[direct], values[direct], count[direct]
        # the waiting ones: those already waiting (arrived before the span), then the new
        wait = ~direct
        q_pos = np.concatenate([np.full(len(old), cur - 1), pos[wait]])
        q_stamps = np.concatenate([old, vstamps[wait]])
        q_values = np.concatenate([waiting_values, values[wait]])
        q_arrived = np.concatenate([arrived, times[pos[wait] - cur]])
        never = np.iinfo(np.int64).max
        j = np.maximum(np.searchsorted(sample_stamps, q_stamps, side='left'),
                       np.searchsorted(sample_at, q_pos, side='right'))
        release = (np.where(j < len(sample_at), sample_at[np.minimum(j, len(sample_at) - 1)],
                            never) if len(sample_at) else np.full(len(j), never))
        limit = int(engine.settings.vector_timeout * 1e9)
        expiry = cur + np.maximum(np.searchsorted(times, q_arrived + limit, side='right'),
                                  q_pos + 1 - cur)
        released = release < expiry
        expired = ~released & (expiry < cur + len(times))
        leaves = np.where(released, release, np.where(expired, expiry, never))
        # the queue bound: how many wait as each new one arrives (none may be refused)
        new = np.arange(len(old), len(q_pos))
        waiting = new - np.searchsorted(np.sort(leaves), q_pos[new], side='right')
        if np.any(waiting >= MAX_QUEUED):
            return None
        self.queue = q_stamps, q_values, q_arrived
        self.released = released, release[released], n_before + j[released] + 1
        self.expired = expired, expiry
        return self

    def apply(self, attitudes):
        """
        Add the span's samples (their attitudes, (M, 4)) to the history; return Batches.

        The rows of the vectors published at once and of those released; everything is
        counted as feed() counts it (VectorQueue.commit_rows).
        """
        engine = self.engine
        history = engine.vectors.history
        q_stamps, q_values, q_arrived = self.queue
        d_pos, d_stamps, d_values, d_count = self.direct
        released, r_pos, r_count = self.released
        r_stamps, r_values = q_stamps[released], q_values[released]
        queried = np.concatenate([d_stamps, r_stamps])
        if len(queried):
            first, stamps, qs = history.samples(queried.min())
            added = history.extend(self.sample_stamps, attitudes)
            q, oldest = _at(history, np.concatenate([stamps, self.sample_stamps]),
                            np.concatenate([qs, added]), first, queried,
                            np.concatenate([d_count, r_count]))
        else:
            history.extend(self.sample_stamps, attitudes)
            q, oldest = np.empty((0, 4)), np.empty(0, dtype=np.int64)
        ok = oldest <= queried
        places = np.concatenate([d_pos, r_pos])
        rejections = [(int(places[k]), 1, int(k),
                       _too_old(history, int(queried[k]), int(oldest[k])))
                      for k in np.flatnonzero(~ok)]
        expired, expiry = self.expired
        rejections += [(int(expiry[k]), 0, int(k), engine.vectors.expired(int(q_stamps[k])))
                       for k in np.flatnonzero(expired)]
        rejections.sort(key=lambda item: item[:3])   # as feed() meets them
        # one piece: the released rows follow their attitude's row (an earlier piece) and
        # one another in queue order when the batch is put in run order
        values = np.concatenate([d_values, r_values])[ok]
        pieces = [_batch(places[ok], queried[ok], q[ok],
                         vector=core.rotate(q[ok], values, assume_unit=True))] if ok.any() else []
        still = ~released & ~expired
        engine.vectors.commit_rows(
            self.received, queried[ok], [item[3] for item in rejections],
            list(zip(q_stamps[still].tolist(), map(tuple, q_values[still].tolist()),
                     q_arrived[still].tolist())))
        return pieces


_UNUSED = ()


def _magnetic_plan(engine, fused, magnetic):
    """
    Return how a span's magnetometer samples meet its imu samples, as feed() applies them.

    Each corrects the heading right after the imu sample of its time (fusion.Fusion.
    magnetic): after the fused row before it, unless its stamp is after that row's time,
    then after the first row at or after its stamp; updateBatch applies it with that row.
    Returns (mags (m, 3) of the fused rows, [(field, stamp)] to take before the rows,
    [(field, stamp)] after them); _UNUSED where there are none or the magnetometer is not
    used (they are ignored); None where two meet the same row (feed() takes both).
    """
    fusion = engine.fusion
    if not magnetic or fusion is None or not fusion.use_magnetometer:
        return _UNUSED
    (r, i, k), = magnetic
    pos, values, stamps = r.at[i:k], r.block.values[i:k], r.block.stamps[i:k]
    fields = list(zip(map(tuple, values.tolist()), stamps.tolist()))
    if not fused:
        return None, [], fields
    (f, fi, fk), = fused
    at, times = f.at[fi:fk], f.block.times[fi:fk]
    if np.any(np.diff(times) < 0):
        return None
    row = np.searchsorted(at, pos) - 1             # the fused row each one follows
    last = fusion.last_stamp
    before = np.where(row >= 0, times[np.maximum(row, 0)], -1 if last is None else last)
    ahead = (stamps != 0) & (stamps > before) & ((row >= 0) | (last is not None))
    target = row.copy()
    if ahead.any():
        target[ahead] = np.maximum(np.searchsorted(times, stamps[ahead], side='left'),
                                   row[ahead] + 1)
    early, late = target < 0, target >= len(at)
    mid = ~early & ~late
    if len(np.unique(target[mid])) != int(mid.sum()):
        return None
    mags = np.zeros((len(at), 3))
    mags[target[mid]] = values[mid]
    return (mags, [fields[k] for k in np.flatnonzero(early)],
            [fields[k] for k in np.flatnonzero(late)])


def _stamped_vectors(vectors):
    """Return (run positions, stamps, values) of the vectors with a stamp, in run order."""
    if not vectors:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64), np.empty((0, 3))
    take = [i + np.flatnonzero(r.block.stamps[i:k] != 0) for r, i, k in vectors]
    pos = np.concatenate([r.at[t] for (r, _, _), t in zip(vectors, take)])
    order = np.argsort(pos, kind='stable')
    return (pos[order],
            np.concatenate([r.block.stamps[t] for (r, _, _), t in zip(vectors, take)])[order],
            np.concatenate([r.block.values[t] for (r, _, _), t in zip(vectors, take)])[order])


def _too_old(history, stamp, oldest):
    exc = history.too_old(stamp, oldest)
    return Rejected('vector', exc.reason, str(exc))


def _at(history, stamps, qs, first, queried, count):
    """
    Return (the attitudes at the queried stamps, the oldest sample kept then), by SLERP.

    stamps, qs: the samples from history index first on, then the span's; count: how many
    samples (from history index 0) there were when each was asked (the newer ones unseen),
    as AttitudeHistory.at() would have answered then. Rows whose stamp is older than the
    oldest kept are left as they come (the caller rejects them).
    """
    c = count - first                          # in the arrays' indices
    newest = stamps[c - 1]
    keep = np.maximum(np.searchsorted(stamps, newest - history.duration_ns, side='left'),
                      count - history.max_samples - first)
    oldest = stamps[np.maximum(keep, 0)]
    k = np.maximum(np.minimum(np.searchsorted(stamps, queried, side='right'), c) - 1, 0)
    exact = stamps[k] == queried
    nxt = np.minimum(k + 1, len(stamps) - 1)
    between = ~exact & (oldest <= queried)
    out = qs[k].copy()
    if between.any():
        k, nxt, s = k[between], nxt[between], queried[between]
        t = (s - stamps[k]) / (stamps[nxt] - stamps[k])
        out[between] = core.slerp(qs[k], qs[nxt], t)
    return out, oldest
