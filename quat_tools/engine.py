"""
The input rules of attitude_node, free of ROS: validation, time handling, counting.

The node and the offline bag tools feed the same ``AttitudeEngine`` with plain values
(stamps in integer nanoseconds, quaternions scalar-first ``(w, x, y, z)``), so a live run
and an offline run of the same messages give the same stream, the same rejections and
the same counts. The mathematics is ``quat_tools.core.AttitudeTracker``; this module only
decides what gets to it.

Rules (the node's README section says the same):

- A message is validated completely before anything changes; a bad one raises
  ``Rejected`` (with a ``reason`` key and the evidence) and leaves the state untouched.
- Per input topic, a stamp earlier than the last accepted stamp of that topic by more
  than ``time_jump_threshold`` means the source restarted (a bag loop, a new replay): the
  engine resets (as the ``~/reset`` service does), counts a time jump, then processes
  the message. A stamp earlier by less is stale and rejected. Zero stamps skip these
  checks.
- IMU angular velocity is integrated over dt between consecutive IMU stamps (the node
  clock for zero stamps); the first IMU message after start or reset only sets the time
  reference. ``dt <= 0`` is rejected; ``dt > imu_max_dt`` is rejected and restarts the
  time reference at that message, so integration resumes after a gap.
"""

from collections import Counter
from dataclasses import dataclass, field, fields, replace
import math
from typing import NamedTuple

import numpy as np

from . import conversions as conv, core

INPUTS = ('orientation', 'rotation_matrix', 'increment', 'imu', 'vector')
FRAMES = ('body', 'base')
MATRIX_ORDERS = ('row_major', 'column_major')
IMU_MODES = ('angular_velocity', 'orientation')


@dataclass(frozen=True)
class Settings:
    """The engine's parameters; the same names and defaults as the node's parameters."""

    base_frame: str = 'world'
    body_frame: str = 'base_link'
    increment_frame: str = 'body'
    initial_attitude: tuple = (1.0, 0.0, 0.0, 0.0)
    norm_tolerance: float = 0.01
    matrix_tolerance: float = 1e-5
    matrix_order: str = 'row_major'
    imu_mode: str = 'angular_velocity'
    imu_max_dt: float = 1.0
    time_jump_threshold: float = 1.0

    def problem(self):
        """Return why these settings are invalid, or None when they are valid."""
        for name, choices in (('increment_frame', FRAMES), ('matrix_order', MATRIX_ORDERS),
                              ('imu_mode', IMU_MODES)):
            if getattr(self, name) not in choices:
                return f'{name} must be one of {list(choices)}, got {getattr(self, name)!r}'
        for name in ('norm_tolerance', 'matrix_tolerance'):
            if not 0.0 <= getattr(self, name) <= 1.0:
                return f'{name} must be in [0, 1], got {getattr(self, name)!r}'
        for name in ('imu_max_dt', 'time_jump_threshold'):
            if not 0.0 < getattr(self, name) < float('inf'):
                return f'{name} must be finite and > 0, got {getattr(self, name)!r}'
        for name in ('base_frame', 'body_frame'):
            if not isinstance(getattr(self, name), str):
                return f'{name} must be a string'
        q = self.initial_attitude
        try:
            core.AttitudeTracker(initial=q)
        except (core.QuatToolsError, TypeError) as exc:
            return f'initial_attitude must be 4 finite numbers [w, x, y, z], not all zero: {exc}'
        return None

    @classmethod
    def names(cls):
        """Return the names of all settings."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_values(cls, values):
        """
        Return Settings from {name: value} as parameters give them (other names ignored).

        Numbers are taken as floats (a command line gives ``1`` for ``1.0``) and the
        initial attitude as a tuple; unset names keep their defaults. Not validated: see
        problem(). Raises TypeError or ValueError for values that are not numbers at all.
        """
        kept = {n: v for n, v in values.items() if n in cls.names()}
        for name in ('norm_tolerance', 'matrix_tolerance', 'imu_max_dt',
                     'time_jump_threshold'):
            if name in kept:
                kept[name] = float(kept[name])
        if 'initial_attitude' in kept:
            kept['initial_attitude'] = tuple(float(v) for v in kept['initial_attitude'])
        return cls(**kept)


class Rejected(Exception):
    """A message the engine refused; nothing changed. ``reason`` is a stable count key."""

    def __init__(self, topic, reason, detail):
        super().__init__(f'{topic}: {reason}: {detail}')
        self.topic = topic
        self.reason = reason
        self.detail = detail


@dataclass
class InputStats:
    """Counts of one input topic: received = accepted + rejected."""

    received: int = 0
    accepted: int = 0
    rejected: int = 0
    time_jumps: int = 0
    by_reason: Counter = field(default_factory=Counter)
    last_rejection: str = ''


class Output(NamedTuple):
    """What one accepted message produced: the new attitude, or a rotated vector."""

    topic: str
    stamp_ns: int
    attitude: np.ndarray
    vector: np.ndarray = None
    time_jump: bool = False


class Batch(NamedTuple):
    """
    What a run of messages produced (AttitudeEngine.feed_many), one row per output.

    Row k belongs to message ``index[k]`` of the run (rows in message order); its
    ``stamps[k]`` is the output's stamp. ``is_vector[k]`` tells a rotated vector
    (``vector[k]``, rotated by ``attitude[k]``; ``rpy[k]`` is NaN) from a new attitude
    (``attitude[k]`` and ``rpy[k]``; ``vector[k]`` is NaN).
    """

    index: np.ndarray
    stamps: np.ndarray
    attitude: np.ndarray
    rpy: np.ndarray
    vector: np.ndarray
    is_vector: np.ndarray


def _batch(index, stamps, attitude, rpy=None, vector=None):
    n = len(index)
    nan = np.full((n, 3), np.nan)
    return Batch(np.asarray(index, dtype=np.int64), np.asarray(stamps, dtype=np.int64),
                 np.asarray(attitude, dtype=np.float64).reshape(n, 4),
                 nan if rpy is None else rpy, nan if vector is None else vector,
                 np.full(n, vector is not None))


def _join(pieces, order=False):
    """Concatenate Batch pieces (None for nothing); order: sort the rows by index."""
    pieces = [p for p in pieces if p is not None]
    if len(pieces) == 1:
        return pieces[0]
    if not pieces:
        return _batch([], [], np.empty((0, 4)))
    joined = Batch(*(np.concatenate(column) for column in zip(*pieces)))
    if order:
        joined = Batch(*(column[np.argsort(joined.index, kind='stable')]
                         for column in joined))
    return joined


_NAN3 = (np.nan, np.nan, np.nan)


class _Outputs:
    """The outputs of feed_many as they come: Batches, and rows of single messages."""

    def __init__(self):
        self.pieces = []
        self.loose = []

    def one(self, index, stamp, attitude, rpy, vector):
        """Add the output of one message fed by feed()."""
        self.loose.append((index, stamp, attitude, rpy, vector))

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
            index, stamps, att, rpy, vec = zip(*self.loose)
            m = len(index)
            self.pieces.append(Batch(
                np.array(index, dtype=np.int64), np.array(stamps, dtype=np.int64),
                np.array(att, dtype=np.float64).reshape(m, 4),
                np.array(rpy, dtype=np.float64).reshape(m, 3),
                np.array(vec, dtype=np.float64).reshape(m, 3),
                np.array([v is not _NAN3 for v in vec], dtype=bool)))
            self.loose = []


# Spans shorter than this are fed message by message: below it the arrays cost more.
_MIN_BATCH = 16
_CODES = {name: k for k, name in enumerate(INPUTS)}
_VECTOR = _CODES['vector']
# Vectors with no component beyond this rotate without any intermediate overflow, and
# rates below this integrate over any dt <= imu_max_dt without overflow.
_PLAIN_VECTOR = 1e300
_PLAIN_RATE = 1e150


class AttitudeEngine:
    """
    Validate, order and apply attitude inputs to one AttitudeTracker.

    Parameters
    ----------
    settings : Settings
        The parameters; invalid settings raise ValueError.

    """

    def __init__(self, settings=None):
        self.stats = {topic: InputStats() for topic in INPUTS}
        self.time_jumps = 0
        self.configure(settings or Settings())

    # -- configuration ---------------------------------------------------------------

    def configure(self, settings):
        """Apply new settings at run time; the attitude and continuity are kept."""
        problem = settings.problem()
        if problem:
            raise ValueError(problem)
        options = {'norm_tolerance': settings.norm_tolerance,
                   'matrix_atol': settings.matrix_tolerance}
        if getattr(self, 'tracker', None) is None:
            self.tracker = core.AttitudeTracker(settings.increment_frame,
                                                settings.initial_attitude, **options)
            self._clear_time()
        else:
            self.tracker.configure(settings.increment_frame, settings.initial_attitude,
                                   **options)
        self.settings = settings

    def update(self, **changes):
        """Apply some settings by name (see Settings); raises ValueError when invalid."""
        self.configure(replace(self.settings, **changes))

    # -- state -----------------------------------------------------------------------

    @property
    def attitude(self):
        """Return the current attitude, ndarray (4,), scalar-first (w, x, y, z)."""
        return self.tracker.attitude

    @property
    def rpy(self):
        """Return the continuous multi-turn roll, pitch, yaw of the output stream."""
        return self.tracker.rpy

    @property
    def matrix_entries(self):
        """Return the 9 entries of R, row-major, as Python floats (for serialization)."""
        return self.tracker.matrix_entries

    def reset(self):
        """Return to initial_attitude; clear continuity and all time references."""
        self.tracker.reset()
        self._clear_time()
        return self.tracker.attitude

    def clock_jumped_back(self):
        """Reset because the clock (sim time) jumped back; counted as a time jump."""
        self.time_jumps += 1
        return self.reset()

    def _clear_time(self):
        self._last_stamp = {}
        self._imu_reference = None

    # -- inputs ----------------------------------------------------------------------

    def orientation(self, stamp_ns, q):
        """Apply an absolute attitude q = (w, x, y, z)."""
        return self._process('orientation', stamp_ns,
                             lambda: self._valid(q, 'orientation'),
                             self.tracker.set_attitude)

    def rotation_matrix(self, stamp_ns, data, dims=(), data_offset=0):
        """
        Apply an absolute attitude given as the 9 values of a Float64MultiArray.

        Parameters
        ----------
        stamp_ns : int
            The stamp to use (the node clock or the bag time: the message has no header).
        data : sequence of float
            The 9 entries of R, in ``matrix_order``.
        dims : sequence of (size, stride)
            ``layout.dim``: empty, or two dims of size 3 and 3.
        data_offset : int
            ``layout.data_offset``; must be 0.

        """
        return self._process('rotation_matrix', stamp_ns,
                             lambda: self._matrix(data, dims, data_offset),
                             self.tracker.set_attitude)

    def increment(self, stamp_ns, dq):
        """Compose an incremental rotation dq = (w, x, y, z) in ``increment_frame``."""
        return self._process('increment', stamp_ns,
                             lambda: self._valid(dq, 'increment'),
                             self.tracker.apply_increment)

    def imu(self, stamp_ns, now_ns, orientation, orientation_covariance0, angular_velocity):
        """
        Apply a sensor_msgs/Imu, by ``imu_mode``.

        Parameters
        ----------
        stamp_ns : int
            The header stamp.
        now_ns : int
            The clock to use for dt when the stamp is zero.
        orientation : sequence of 4 float
            (w, x, y, z), used in ``orientation`` mode.
        orientation_covariance0 : float
            ``orientation_covariance[0]``; -1 means "no orientation" (REP 145).
        angular_velocity : sequence of 3 float
            rad/s in the increment frame, used in ``angular_velocity`` mode.

        """
        if self.settings.imu_mode == 'orientation':
            def parse():
                if orientation_covariance0 == -1.0:
                    raise Rejected('imu', 'no_orientation',
                                   'orientation_covariance[0] == -1: the IMU gives no '
                                   'orientation (REP 145); use imu_mode angular_velocity')
                return self._valid(orientation, 'imu orientation')
            return self._process('imu', stamp_ns, parse, self.tracker.set_attitude)

        def parse():
            omega = tuple(float(c) for c in angular_velocity)
            if not all(np.isfinite(omega)):
                raise Rejected('imu', 'non_finite',
                               f'angular velocity has non-finite entries: {list(omega)}')
            return omega

        def apply(omega):
            t = stamp_ns if stamp_ns else now_ns
            ref = self._imu_reference
            if ref is None:
                self._imu_reference = t
                return self.tracker.attitude
            dt = (t - ref) * 1e-9
            if not 0.0 < dt <= self.settings.imu_max_dt:
                if dt > 0.0:
                    self._imu_reference = t      # a gap: integration restarts from here
                raise Rejected('imu', 'bad_dt', f'dt = {dt:.6g} s is not in '
                               f'(0, imu_max_dt = {self.settings.imu_max_dt:g}]')
            if not math.isfinite(math.hypot(*omega) * dt):
                raise Rejected('imu', 'non_finite', f'|angular velocity| * dt overflows '
                               f'float64: {list(omega)}, dt = {dt:.6g} s')
            q = self.tracker.integrate_angular_velocity(omega, dt)
            self._imu_reference = t
            return q
        return self._process('imu', stamp_ns, parse, apply)

    def vector(self, stamp_ns, frame_id, v):
        """Rotate a body-frame vector v = (x, y, z) into the base frame."""
        def parse():
            if frame_id and frame_id != self.settings.body_frame:
                raise Rejected('vector', 'foreign_frame',
                               f'frame_id {frame_id!r} is not body_frame '
                               f'{self.settings.body_frame!r}')
            vec = tuple(float(c) for c in v)
            if not all(np.isfinite(vec)):
                raise Rejected('vector', 'non_finite', f'vector has non-finite entries: '
                               f'{list(vec)}')
            if not math.isfinite(math.hypot(*vec)):
                raise Rejected('vector', 'overflow', f'the length of {list(vec)} overflows '
                               'float64, so its rotation would')
            return vec
        return self._process('vector', stamp_ns, parse, self.tracker.rotate)

    # -- serialized input ------------------------------------------------------------

    def feed(self, name, raw, now):
        """
        Decode a serialized message of input `name` and apply it.

        Parameters
        ----------
        name : str
            One of INPUTS.
        raw : bytes
            The message as CDR (as DDS delivers it, or as a bag stores it).
        now : callable
            Returns the clock in ns: the node clock live, the bag time offline. Used for
            rotation matrices (no header) and for the IMU dt of zero stamps.

        Returns an Output; raises Rejected (undecodable bytes are ``undecodable``).

        """
        try:
            if name == 'orientation':
                stamp, _, q = conv.decode_quaternion_stamped(raw)
                return self.orientation(stamp, q)
            if name == 'increment':
                stamp, _, q = conv.decode_quaternion_stamped(raw)
                return self.increment(stamp, q)
            if name == 'rotation_matrix':
                dims, offset, data = conv.decode_float64_multiarray(raw)
                return self.rotation_matrix(now(), data, dims, offset)
            if name == 'imu':
                stamp, _, q, cov0, omega = conv.decode_imu(raw)
                return self.imu(stamp, now() if not stamp else stamp, q, cov0, omega)
            if name == 'vector':
                stamp, frame, v = conv.decode_vector3_stamped(raw)
                return self.vector(stamp, frame, v)
        except conv.CdrError as exc:
            rejection = Rejected(name, 'undecodable', str(exc))
            self.stats[name].received += 1
            self._count(self.stats[name], rejection)
            raise rejection from None
        raise ValueError(f'unknown input {name!r}; one of {list(INPUTS)}')

    # -- many serialized messages at once --------------------------------------------

    def feed_many(self, names, raws, times_ns):
        """
        Feed a run of serialized messages, in order, with the outcome of feed() for each.

        The same acceptances, rejections, counts, time jumps and state as feeding them
        one by one; the same outputs in the same order and stamps, with attitudes from
        orientations and all rotated vectors equal bit for bit, composed increments and
        gyro rates to rounding (core.AttitudeTracker.extend), RPY to rounding. Messages
        are decoded and applied as arrays wherever they are plainly acceptable
        (well-formed in their input's common layout, valid, in stamp order, no time
        jump, not the first IMU message after a reset); every other message goes through
        feed() at its place.

        Parameters
        ----------
        names : str or sequence of str
            The input (one of INPUTS) of every message, or one name for all.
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
        out = _Outputs()
        if n < _MIN_BATCH:
            self._each(codes, raws, times_ns, 0, n, out)
            return out.batch()
        inputs = []                 # the _Rows of every input present, whole run
        times = np.asarray(times_ns, dtype=np.int64)
        for code in sorted(set(codes.tolist())):
            at = np.flatnonzero(codes == code)
            inputs.append(_Rows(self, INPUTS[code], at, [raws[k] for k in at], times[at]))
        self._span(inputs, codes, raws, times_ns, 0, n, out)
        return out.batch()

    def _each(self, codes, raws, times_ns, lo, hi, out):
        """Feed raws[lo:hi] one by one, their outputs to out (_Outputs)."""
        for k in range(lo, hi):
            t = times_ns[k]
            try:
                o = self.feed(INPUTS[codes[k]], raws[k], lambda: t)
            except Rejected:
                continue
            if o.vector is None:
                out.one(k, o.stamp_ns, o.attitude, self.tracker.rpy, _NAN3)
            else:
                out.one(k, o.stamp_ns, o.attitude, _NAN3, o.vector)

    def _span(self, inputs, codes, raws, times_ns, lo, hi, out):
        """
        Apply raws[lo:hi] as arrays, where plain; feed the other messages one by one.

        inputs are the _Rows (whole run) of the inputs present in the span; the outputs
        go to out (_Outputs), in order.
        """
        cur = lo
        while cur < hi:
            start = [int(np.searchsorted(r.at, cur)) for r in inputs]
            # the first message from cur on that is not plain, looked for in windows
            # growing from cur (so one input's long plain stretch is not scanned again
            # and again while another input stops every stretch early)
            width = 256
            while True:
                limit = min(hi, cur + width)
                end = limit
                for r, i in zip(inputs, start):
                    n = int(np.searchsorted(r.at, limit))
                    j = r.plain_until(i, n)
                    if j < n:
                        end = min(end, int(r.at[j]))
                if end < limit or limit == hi:
                    break
                width *= 4
            if end - cur >= _MIN_BATCH:
                out.add(self._apply(inputs, start, end))
            else:                                 # too short to be worth the arrays
                self._each(codes, raws, times_ns, cur, end, out)
            if end >= hi:
                break
            self._each(codes, raws, times_ns, end, end + 1, out)
            cur = end + 1

    def _apply(self, inputs, start, end):
        """Apply the plain messages of inputs from start (indices) to run position end."""
        ranges = [(r, i, int(np.searchsorted(r.at, end))) for r, i in zip(inputs, start)]
        moving = [(r, i, k) for r, i, k in ranges if r.name != 'vector' and k > i]
        before = self.tracker.attitude
        at = np.empty(0, dtype=np.int64)
        attitudes = np.empty((0, 4))
        pieces = []
        if moving:
            steps = [r.steps(i, k) for r, i, k in moving]
            at = np.concatenate([r.at[i:k] for r, i, k in moving])
            order = np.argsort(at, kind='stable')
            at = at[order]
            rows, absolute, trusted = (np.concatenate(column)[order] for column in zip(*steps))
            attitudes, rpy = self.tracker.extend(rows, absolute, trusted)
            stamps = np.concatenate([r.stamps[i:k] for r, i, k in moving])[order]
            for r, i, k in moving:
                r.accept(i, k)
            pieces.append(_batch(at, stamps, attitudes, rpy))
        for r, i, k in ranges:
            if r.name != 'vector' or k == i:
                continue
            # each vector is rotated by the latest attitude before it (or the one before all)
            latest = np.searchsorted(at, r.at[i:k]) - 1
            q = np.where((latest >= 0)[:, None], attitudes[np.maximum(latest, 0)],
                         before) if len(at) else np.broadcast_to(before, (k - i, 4))
            rotated = core.rotate(q, r.values[i:k], assume_unit=True)
            r.accept(i, k)
            pieces.append(_batch(r.at[i:k], r.stamps[i:k], q, vector=rotated))
        return _join(pieces, order=True)

    def _plain_until(self, name, plain, stamps, lo, n):
        """
        Return the first index in [lo, n) not plain or out of stamp order (n if none).

        The caller has checked what else depends on the state (the IMU time reference).
        """
        last = self._last_stamp.get(name)
        floor = np.iinfo(np.int64).min if last is None else last
        size = 64
        while lo < n:
            hi = min(n, lo + size)
            s = stamps[lo:hi]
            nonzero = s != 0
            latest = np.maximum.accumulate(np.where(nonzero, s, floor))
            before = np.empty_like(latest)
            before[0] = floor
            before[1:] = np.maximum(latest[:-1], floor)
            bad = ~plain[lo:hi] | (nonzero & (s < before))
            if bad.any():
                return lo + int(np.argmax(bad))
            floor = max(floor, int(latest[-1]))
            lo, size = hi, size * 2
        return n

    # -- internals -------------------------------------------------------------------

    def _valid(self, q, what):
        """
        Return q unchanged once the tracker would accept it (else raise as it would).

        The tracker then normalizes q itself: once, as the batch path does.
        """
        self.tracker.unit_quaternion(q, what)
        return q

    def _matrix(self, data, dims, data_offset):
        values = np.asarray(data, dtype=np.float64)
        if values.shape != (9,):
            raise Rejected('rotation_matrix', 'wrong_size',
                           f'expected 9 values of a 3x3 matrix, got {values.size}')
        sizes = [int(size) for size, _ in dims]
        if (sizes and sizes != [3, 3]) or data_offset != 0:
            raise Rejected('rotation_matrix', 'wrong_layout',
                           f'layout must be empty or 3x3 with data_offset 0, got dims '
                           f'{sizes} and data_offset {data_offset}')
        m = values.reshape(3, 3)
        if self.settings.matrix_order == 'column_major':
            m = m.T
        return core.from_matrix(m, atol=self.settings.matrix_tolerance)

    def _process(self, topic, stamp_ns, parse, apply):
        stats = self.stats[topic]
        stats.received += 1
        try:
            value = parse()
            jumped = self._check_order(topic, stamp_ns)
            result = apply(value)
        except (Rejected, core.QuatToolsError) as exc:
            rejection = exc if isinstance(exc, Rejected) else Rejected(topic, exc.reason,
                                                                       str(exc))
            self._count(stats, rejection)
            raise rejection from None
        stats.accepted += 1
        if stamp_ns:
            self._last_stamp[topic] = stamp_ns
        if topic == 'vector':
            return Output(topic, stamp_ns, self.tracker.attitude, result, jumped)
        return Output(topic, stamp_ns, result, None, jumped)

    @staticmethod
    def _count(stats, rejection):
        stats.rejected += 1
        stats.by_reason[rejection.reason] += 1
        stats.last_rejection = f'{rejection.reason}: {rejection.detail}'

    def _check_order(self, topic, stamp_ns):
        """Return True after resetting for a time jump; raise Rejected for a stale stamp."""
        last = self._last_stamp.get(topic)
        if not stamp_ns or last is None or stamp_ns >= last:
            return False
        back = (last - stamp_ns) * 1e-9
        if back > self.settings.time_jump_threshold:
            self.time_jumps += 1
            self.stats[topic].time_jumps += 1
            self.reset()
            return True
        raise Rejected(topic, 'stale', f'stamp is {back:.6g} s older than the last accepted '
                       f'one (time_jump_threshold {self.settings.time_jump_threshold:g} s)')


class _Rows:
    """
    The messages of one input within a span, decoded as arrays, under the engine's rules.

    ``plain`` marks the messages that feed() would accept with nothing but the ordinary
    effect, as far as the message alone tells (layout, values, margins); stamp order and
    the IMU's time reference, which depend on the state, are checked as the span goes.
    """

    def __init__(self, engine, name, at, raws, times_ns):
        # times_ns: ndarray int64, the clock of each message (its bag time offline)
        self.engine, self.name, self.at = engine, name, at
        settings = engine.settings
        self.gyro = name == 'imu' and settings.imu_mode == 'angular_velocity'
        if name == 'vector':
            fits, self.stamps, self.values, frame = conv.decode_vector3_stamped_rows(raws)
            own = frame in ('', settings.body_frame)
            self.plain = fits & own & (np.abs(self.values) < _PLAIN_VECTOR).all(axis=1)
            return
        if name == 'rotation_matrix':
            # no header: stamped with the clock (the bag time offline), as feed() does
            self.stamps = times_ns
            fits, dims, offset, data = conv.decode_float64_multiarray_rows(raws)
            sizes = [int(size) for size, _ in dims]
            if data.shape[1] != 9 or sizes not in ([], [3, 3]) or offset != 0:
                fits[:] = False                  # the per-message path rejects these
            m = data[:, :9].reshape(-1, 3, 3) if fits.any() else np.zeros((len(raws), 3, 3))
            if settings.matrix_order == 'column_major':
                m = m.transpose(0, 2, 1)
            self.plain = fits & core.is_rotation(m, settings.matrix_tolerance)
            self.values = np.zeros((len(raws), 4))
            if self.plain.any():
                self.values[self.plain] = core.from_matrix(m[self.plain],
                                                           atol=settings.matrix_tolerance)
            return
        if name != 'imu':
            fits, self.stamps, self.values = conv.decode_quaternion_stamped_rows(raws)
            self.plain = fits & engine.tracker.accepts(self.values)
            return
        fits, self.stamps, q, cov0, omega = conv.decode_imu_rows(raws)
        if not self.gyro:
            self.values = q
            self.plain = fits & (cov0 != -1.0) & engine.tracker.accepts(q)
            return
        self.values = omega
        # the time of a rate: its stamp, or the clock (the bag time) for a zero stamp
        self.t = np.where(self.stamps != 0, self.stamps, times_ns)
        self.dt = np.empty(len(raws))
        self.dt[0] = np.nan                    # against the time reference: see plain_until
        self.dt[1:] = (self.t[1:] - self.t[:-1]).astype(np.float64) * 1e-9
        self.plain = fits & (np.abs(omega) < _PLAIN_RATE).all(axis=1)
        self.plain[1:] &= (self.dt[1:] > 0.0) & (self.dt[1:] <= settings.imu_max_dt)

    def plain_until(self, i, n):
        """Return the first index in [i, n) of a message not plainly acceptable now (or n)."""
        if i >= n or not self.plain[i]:
            return i
        if self.gyro:
            dt = self._dt_to_reference(i)
            if dt is None or not 0.0 < dt <= self.engine.settings.imu_max_dt:
                return i
        return self.engine._plain_until(self.name, self.plain, self.stamps, i, n)

    def _dt_to_reference(self, i):
        """Return rate i's dt from the engine's IMU time reference (None: no reference)."""
        ref = self.engine._imu_reference
        return None if ref is None else (int(self.t[i]) - ref) * 1e-9

    def steps(self, i, k):
        """
        Return messages i..k-1 (all plain) as AttitudeTracker.extend takes them.

        (rows (m, 4), absolute (m,), trusted (m,)): attitudes as recorded, increments as
        recorded, or the increments of the IMU rates over their dt.
        """
        m = k - i
        if self.gyro:
            dts = self.dt[i:k].copy()
            dts[0] = self._dt_to_reference(i)
            increments = core.AttitudeTracker.rate_increments(self.values[i:k], dts)
            return increments, np.zeros(m, dtype=bool), np.ones(m, dtype=bool)
        absolute = self.name != 'increment'
        return self.values[i:k], np.full(m, absolute), np.zeros(m, dtype=bool)

    def accept(self, i, k):
        """Count messages i..k-1 as accepted and applied, as feed() does."""
        if self.gyro:
            self.engine._imu_reference = int(self.t[k - 1])
        stats = self.engine.stats[self.name]
        stats.received += k - i
        stats.accepted += k - i
        stamps = self.stamps[i:k]
        nonzero = stamps[stamps != 0]
        if len(nonzero):
            self.engine._last_stamp[self.name] = int(nonzero[-1])
