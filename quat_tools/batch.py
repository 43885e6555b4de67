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
a reset; under stamp timing see VectorQueue.plan_rows); every other message goes through
``engine.feed`` at its place.

The planner decides no outcome of its own: it reads and commits the engine's state through
the row forms of its rules, side by side with their per-message forms (``order``, the
StampOrder; ``imu``, the ImuClock; ``stats``, the InputStats counts; ``tracker``; for stamp
timing ``vectors``, the VectorQueue's plan_rows / apply_rows).
"""

from typing import NamedTuple

import numpy as np

from . import conversions as conv, core
from .fusion import PLAIN_GYRO
from .inputs import dt_fits, INPUTS, NAMES, Rejected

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
        stamp-timed vectors meet what the arrays do not model (VectorQueue.plan_rows).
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
            timed = engine.vectors.plan_rows(self.times[cur:end], cur, (at, stamps),
                                             _vector_rows(vectors))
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
                kinds, dts, covs, rates = (np.concatenate(column)[order] for column in zip(
                    *[r.covariance_steps(i, k) for r, i, k in moving]))
            rows, absolute, trusted = (np.concatenate(column)[order] for column in zip(*steps))
            attitudes, rpy = engine.tracker.extend(rows, absolute, trusted)
            for r, i, k in moving:
                r.accept(i, k)
            bias = cov = None
            if engine.covariance is not None:
                if fused:                                 # then the only moving input
                    bias = engine.fusion.row_bias
                cov = engine.covariance.rows(kinds, dts, covs, attitudes, rates)
            # a zero stamp is no stamp: the output takes the clock (the bag time offline)
            out_stamps = np.where(stamps != 0, stamps, self.times[at])
            pieces.append(_batch(at, out_stamps, attitudes, rpy, rate_bias=bias,
                                 covariance=cov))
            if engine.fusion is not None and moving[0][0].effect != 'fused':
                # the filter adopts the last of these attitudes, as feed() leaves it
                engine.fusion.adopt(tuple(engine.frames.untared(attitudes[-1]).tolist()))
        for r, i, k in magnetic:
            if plan is _UNUSED:                         # not used: each one Ignored
                engine.stats[r.name].count(received=k - i, ignored=k - i,
                                           ignoring=INPUTS[r.name].not_used())
                continue
            for field, stamp in late:                   # after the last imu sample
                engine.fusion.magnetic(field, stamp)
            r.accept(i, k)
        if timed is not None:
            places, at_stamps, q, rotated = engine.vectors.apply_rows(timed, attitudes)
            if len(places):
                pieces.append(_batch(places, at_stamps, q, vector=rotated))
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
            s = r.block.stamps[loose]
            _accepted(engine, r.name, s)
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
        if not source.used(settings):
            pass                               # ignored, whatever they hold: not converted
        elif engine.mountings is not None and source.sensor_frame and block.plain.any():
            block = self._mounted(block)
        elif not engine.frames.identity and block.plain.any():
            # the plain rows only: the others go through feed(), which converts them there
            values = block.values.copy()
            values[block.plain] = engine.frames.convert(self.effect, values[block.plain])
            block = block._replace(values=values)
        self.block = block
        self.plain = block.plain
        if self.effect == 'fused':             # the rates the filter takes (Fusion.refusal)
            self.plain = self.plain & (np.abs(block.values[:, :3]) < PLAIN_GYRO).all(axis=1)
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
        samples; covs (m, 3, 3) the absolute attitudes' covariances in the output's base;
        rates (m,) the fused samples' rate norms (the body's gyro), else 0.
        """
        m = k - i
        engine = self.engine
        code = {'attitude': 0, 'increment': 1, 'rate': 2, 'fused': 3}[self.effect]
        dts = np.zeros(m)
        covs = np.zeros((m, 3, 3))
        rates = np.zeros(m)
        if code >= 2:
            dts = self.dt[i:k].copy()
            dts[0] = self._dt_to_reference(i)
        elif code == 0:
            given = INPUTS[self.name].covariance_rows(self.raws[i:k], engine.settings)
            covs = engine.frames.base_covariance(given, engine.covariance.default)
        if code == 3:
            x, y, z = (np.ascontiguousarray(self.block.values[i:k, j]) for j in range(3))
            rates = np.sqrt(x * x + y * y + z * z)
        return np.full(m, code), dts, covs, rates

    def fused_steps(self, i, k, mags):
        """
        Return messages i..k-1 (all plain) of imu_mode fused as steps (see steps).

        The filter runs over them (fusion.Fusion.update_rows) with mags (m, 3), the
        magnetometer sample applied right after each (zeros: none; Fusion.magnetic_rows).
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
        _accepted(self.engine, self.name, self.block.stamps[i:k])
        if self.effect in ('rate', 'fused'):
            self.engine.imu.accept(int(self.block.times[k - 1]))


def _accepted(engine, name, stamps):
    """Count rows of input name (their stamps, ndarray) accepted and applied, as feed()."""
    n = len(stamps)
    zero = engine.order.commit_rows(name, stamps)
    engine.stats[name].count(received=n, accepted=n, zero=zero)


_UNUSED = ()


def _magnetic_plan(engine, fused, magnetic):
    """
    Return how a span's magnetometer samples meet its imu samples (Fusion.magnetic_rows).

    _UNUSED where there are none or the magnetometer is not used (they are ignored).
    """
    fusion = engine.fusion
    if not magnetic or fusion is None or not fusion.use_magnetometer:
        return _UNUSED
    (r, i, k), = magnetic
    at = times = None
    if fused:
        (f, fi, fk), = fused
        at, times = f.at[fi:fk], f.block.times[fi:fk]
    return fusion.magnetic_rows(r.at[i:k], r.block.values[i:k], r.block.stamps[i:k], at,
                                times)


def _vector_rows(vectors):
    """Return (run positions, stamps, values) of the span's vectors, in run order."""
    if not vectors:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64), np.empty((0, 3))
    pos = np.concatenate([r.at[i:k] for r, i, k in vectors])
    order = np.argsort(pos, kind='stable')
    return (pos[order], np.concatenate([r.block.stamps[i:k] for r, i, k in vectors])[order],
            np.concatenate([r.block.values[i:k] for r, i, k in vectors])[order])
