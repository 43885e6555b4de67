"""
The engine of attitude_node, free of ROS: stamp order, time jumps, IMU time, counts.

The node and the offline bag tools feed the same ``AttitudeEngine`` with the serialized
messages they receive or read, so a live run and an offline run of the same messages give
the same stream, the same rejections and the same counts. What each input is and which of
its messages are acceptable is ``quat_tools.inputs``; the parameters are
``quat_tools.parameters``; the mathematics is ``quat_tools.core.AttitudeTracker``. This
module keeps the state between messages and decides in which order things happen:

- A message is decoded and checked completely before anything changes; a bad one raises
  ``Rejected`` (with a ``reason`` key and the evidence) and leaves the state untouched.
- Per input topic, a stamp earlier than the last accepted stamp of that topic by more
  than ``time_jump_threshold`` means the source restarted (a bag loop, a new replay): the
  engine resets (as the ``~/reset`` service does), counts a time jump, then processes
  the message. A stamp earlier by that much or less is stale and rejected. Zero stamps skip
  these checks and never become a topic's last stamp.
- IMU angular velocity is integrated over dt between consecutive IMU times (the stamp,
  or the clock for zero stamps); the first IMU message after start or reset only sets the
  time reference. ``dt <= 0`` is rejected; ``dt > imu_max_dt`` is rejected and restarts
  the time reference at that message, so integration resumes after a gap.

The rules with state are one class each, their per-message and their row forms side by
side: ``StampOrder`` (each input's last stamp; stale or a time jump), ``ImuClock`` (the
IMU time reference and the dt window) and ``VectorQueue`` (vector_timing stamp: the
attitudes by stamp and the vectors waiting for one); ``InputStats.count`` writes every
count. ``quat_tools.batch.feed_many(engine, ...)`` gives the outcome of ``feed`` for a whole run
of messages, with arrays where it can, through the row forms of these rules (the engine
never imports batch).
"""

from collections import Counter, deque
from dataclasses import dataclass, field
import math
from typing import NamedTuple

import numpy as np

from . import conversions as conv, core
from .core.floats import rotate_floats
from .covariance import Covariance
from .frames import Frames, GyroCapture, IDENTITY, StaticMountings, tare_rotation
from .fusion import Fusion
from .inputs import Ignored, INPUTS, NAMES, own_frame, PLAIN_VECTOR, Queued, Rejected
from .parameters import Settings

__all__ = ['AttitudeEngine', 'Ignored', 'InputStats', 'Output', 'Queued', 'Rejected',
           'Settings']

# vectors waiting for a later attitude (vector_timing stamp) at the most; more: rejected
MAX_QUEUED = 1000


class StampOrder:
    """
    The order of each input's stamps: the last accepted nonzero stamp of every input.

    A stamp earlier than its input's last one by more than ``time_jump_threshold`` is a
    time jump (the source restarted), by that much or less stale; a zero stamp is neither
    and never becomes the last stamp. ``verdict`` decides one message, ``in_order_until``
    the rows of a batch; ``commit`` and ``commit_rows`` record what was accepted.
    """

    def __init__(self):
        self.last = {}

    def clear(self):
        """Forget every last stamp (a reset: whatever comes next is in order)."""
        self.last = {}

    def last_stamp(self, name):
        """Return the last accepted nonzero stamp of an input (ns), or None."""
        return self.last.get(name)

    def verdict(self, name, stamp_ns):
        """Return None for a stamp in order, else how far (s) it is behind the last one."""
        last = self.last.get(name)
        if not stamp_ns or last is None or stamp_ns >= last:
            return None
        return (last - stamp_ns) * 1e-9

    @staticmethod
    def jumped(back_s, threshold_s):
        """Return whether a stamp back_s seconds behind the last one is a time jump."""
        return back_s > threshold_s

    def in_order_until(self, name, stamps, plain, lo, n):
        """
        Return the first index in [lo, n) not plain or out of stamp order (n if none).

        The rows form of verdict: a row is in order where its nonzero stamp is not
        earlier than the latest before it (the last accepted one first); zero stamps skip.
        """
        last = self.last.get(name)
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

    def commit(self, name, stamp_ns):
        """Record an accepted stamp of input name (a zero stamp is not recorded)."""
        if stamp_ns:
            self.last[name] = stamp_ns

    def commit_rows(self, name, stamps):
        """Record accepted rows' stamps (ndarray, in order): the last nonzero one counts."""
        nonzero = stamps[stamps != 0]
        if len(nonzero):
            self.last[name] = int(nonzero[-1])
        return len(stamps) - len(nonzero)

    def commit_newest(self, name, stamp_ns):
        """Record a stamp accepted out of arrival order (a released vector): the newest."""
        self.last[name] = max(stamp_ns, self.last.get(name, stamp_ns))


def _covariance_settings(settings):
    """Return the settings that restart the covariance when they change."""
    return (settings.publish_imu, settings.propagate_covariance, settings.gyro_noise_density,
            settings.gyro_bias_stddev, settings.gyro_bias_random_walk,
            settings.orientation_stddev, settings.use_magnetometer)


def _fusion_settings(settings):
    """Return the settings that make a new filter when they change (imu_mode, fusion_*)."""
    return (settings.imu_mode, settings.use_magnetometer, settings.magnetic_declination) + \
        tuple(v for k, v in sorted(settings.as_dict().items()) if k.startswith('fusion_'))


@dataclass
class InputStats:
    """
    Counts of one input topic: received = accepted + rejected + ignored + queued.

    ``ignored``: messages not for this node (inputs.Ignored: a TFMessage without the
    base_frame -> body_frame transform), neither accepted nor rejected. ``queued``: vectors
    waiting now for a later attitude (vector_timing stamp).
    """

    received: int = 0
    accepted: int = 0
    rejected: int = 0
    ignored: int = 0
    queued: int = 0
    time_jumps: int = 0
    zero_stamps: int = 0            # accepted, stamped zero: the outputs take the clock
    by_reason: Counter = field(default_factory=Counter)
    last_rejection: str = ''
    last_ignored: str = ''          # why the last ignored message was not for this run

    def count(self, received=0, accepted=0, ignored=0, queued=0, zero=0, rejections=(),
              ignoring=None):
        """
        Add to the counts: every count of an input is written here, by both paths.

        received: messages that arrived; accepted, ignored, queued: their outcomes (queued
        negative for waiting vectors that left the queue); zero: accepted ones stamped
        zero; rejections: the Rejected of the others (and of waiting vectors refused), in
        the order they happened (the last one is ``last_rejection``); ignoring: the
        Ignored of the ignored ones (then ``last_ignored``).
        """
        if ignoring is not None:
            self.last_ignored = f'{ignoring.reason}: {ignoring.detail}'
        self.received += received
        self.accepted += accepted
        self.ignored += ignored
        self.queued += queued
        self.zero_stamps += zero
        for rejection in rejections:
            self.rejected += 1
            self.by_reason[rejection.reason] += 1
            self.last_rejection = f'{rejection.reason}: {rejection.detail}'


class Output(NamedTuple):
    """
    What one accepted message produced: a new attitude, or a rotated vector.

    For a new attitude: ``attitude`` (w, x, y, z), ``rpy`` its continuous roll, pitch,
    yaw and ``matrix`` the 9 entries of R row-major, tuples of Python floats (one message
    is handled without numpy); ``vector`` is None. For a vector: ``vector`` the rotated
    vector, a tuple of 3 Python floats whatever the vector_timing, and ``attitude`` the
    attitude that rotated it; ``rpy`` and ``matrix`` are None. ``time_jump``: the engine
    reset before this message. ``source``: the serialized input message, for an attitude
    from an ``imu`` message (the Imu output copies its motion), else None. ``rate_bias``:
    under imu_mode fused, the filter's gyro bias estimate then (body frame, rad/s; the Imu
    output's angular velocity is less it), else None. ``covariance``: with publish_imu,
    the attitude's covariance then (9 floats, quat_tools.covariance), else None.
    """

    topic: str
    stamp_ns: int
    attitude: tuple
    vector: np.ndarray = None
    time_jump: bool = False
    rpy: tuple = None
    matrix: tuple = None
    source: bytes = None
    rate_bias: tuple = None
    covariance: tuple = None


class ImuClock:
    """
    The IMU time reference: each gyro sample integrates over dt from the sample before.

    The first sample after a start or reset only sets the reference. A dt outside
    (0, imu_max_dt], or a rate whose angle over it overflows, is refused, and a refused
    sample changes no state: the stream goes on from the last accepted sample, so one
    sample stamped far ahead stops nothing. A real gap (the clock went on, or the sensor
    paused) is told from such a sample by the next one agreeing with it: a sample beyond
    imu_max_dt of the reference that lies within (0, imu_max_dt] of the last sample
    refused beyond it integrates from that one (the gap itself is never integrated).
    The clock remembers only that refused sample's time (``gap``) for this.
    ``step`` decides one sample, ``accept`` records an accepted one, ``dt_from`` gives
    the first dt of a batch's rows (the rest are between the rows themselves).
    """

    def __init__(self):
        self.reference = None           # ns, or None before the first sample
        self.gap = None                 # ns of the last sample refused beyond imu_max_dt

    def clear(self):
        """Forget the reference (a reset: the next sample only sets it)."""
        self.reference = self.gap = None

    def dt_from(self, t_ns):
        """Return the dt (s) from the reference to t_ns, or None without a reference."""
        return None if self.reference is None else (t_ns - self.reference) * 1e-9

    def step(self, name, omega, t_ns, imu_max_dt):
        """Return the dt (s) of a gyro sample at t_ns, or None; raise Rejected (see above)."""
        dt = self.dt_from(t_ns)
        if dt is None:
            return None
        rule = INPUTS[name].step_problem
        problem = rule(omega, dt, imu_max_dt)
        if problem is None:
            return dt
        if dt > imu_max_dt:
            if self.gap is not None:
                after_gap = (t_ns - self.gap) * 1e-9
                if rule(omega, after_gap, imu_max_dt) is None:
                    return after_gap        # the clock went on: from the sample after it
            self.gap = t_ns
        raise Rejected(name, *problem)

    def accept(self, t_ns):
        """Record an accepted sample at t_ns: the reference of the next one."""
        self.reference = t_ns
        self.gap = None


class VectorQueue:
    """
    The vectors of vector_timing stamp, each rotated by the attitude at its own stamp.

    The attitudes by stamp (``history``, a core.AttitudeHistory) and the vectors that wait
    for a later attitude (``pending``: (stamp, value, arrival ns) in arrival order, at most
    MAX_QUEUED). Per message: ``at`` rotates or queues a vector, ``release`` publishes the
    waiting ones an attitude has passed, ``expire`` refuses those that waited longer than
    vector_timeout, ``finish`` those left at the input's end. The same rules for a span of
    rows (the batch path): ``plan_rows`` decides each vector's fate as index arithmetic,
    ``apply_rows`` carries the plan out and counts it.
    """

    def __init__(self, stats, order):
        self.stats = stats              # the vector input's InputStats
        self.order = order              # the engine's StampOrder
        self.history = None
        self.timeout_s = 0.0
        self.pending = deque()
        self.released = []              # vector Outputs a later attitude released

    # -- one message -----------------------------------------------------------------

    def at(self, name, stamp, value, jumped, now):
        """Rotate a vector by the attitude at its stamp; queue it if none is that new yet."""
        span = self.history.span
        if span is None or stamp > span[1]:
            if len(self.pending) >= MAX_QUEUED:
                raise Rejected(name, 'queue_full', f'{MAX_QUEUED} vectors already wait for '
                               'a later attitude')
            self.pending.append((stamp, value, now() if now else 0))
            raise Queued(name, 'queued', 'newer than the newest attitude: waits for a later '
                         f'one (vector_timeout {self.timeout_s:g} s)')
        try:
            return self.rotated_at(stamp, value, jumped)
        except core.QuatToolsError as exc:       # older than the history; an overflow
            raise _rejected(name, exc) from None

    def rotated_at(self, stamp, value, jumped=False):
        """Return the vector Output of value rotated by the attitude at stamp (history)."""
        q = tuple(self.history.at(stamp).tolist())
        return Output('vector', stamp, q, rotate_floats(q, value), jumped)

    def release(self, stamp):
        """Publish the waiting vectors the attitude at stamp has passed (in arrival order)."""
        kept = deque()
        for item in self.pending:
            s, value, _ = item
            if s > stamp:
                kept.append(item)
                continue
            try:
                out = self.rotated_at(s, value)
            except core.QuatToolsError as exc:   # a history shorter than the wait
                self._unqueue(_rejected('vector', exc))
                continue
            self.stats.count(queued=-1, accepted=1)
            self.released.append(out)
            self.order.commit_newest('vector', s)
        self.pending = kept

    def expire(self, now_ns):
        """Reject the vectors that waited longer than vector_timeout (``future``); return them."""
        limit = int(self.timeout_s * 1e9)
        expired = []
        while self.pending and now_ns - self.pending[0][2] > limit:
            expired.append(self._unqueue(self._expired(self.pending.popleft()[0])))
        return expired

    def finish(self):
        """
        End of the input (a bag's end): reject the vectors still waiting as ``future``.

        No attitude at or after their stamps will come; the live node's vector_timeout
        rejects them the same way.
        """
        self.drop('future', 'the input ended before an attitude at or after its stamp')

    def take_released(self):
        """Return the vector Outputs released since the last call, and forget them."""
        released, self.released = self.released, []
        return released

    def drop(self, reason, detail):
        """Reject every waiting vector with reason (a reset, a setting changed, the end)."""
        while self.pending:
            self.pending.popleft()
            self._unqueue(Rejected('vector', reason, detail))

    def _expired(self, stamp):
        """Return the Rejected of a waiting vector (stamp ns) that vector_timeout expired."""
        return Rejected('vector', 'future', f'stamp {stamp}: no attitude at or after it '
                        f'within vector_timeout ({self.timeout_s:g} s)')

    def _unqueue(self, rejection):
        """Count a waiting vector as rejected (rejection, a Rejected); return it."""
        self.stats.count(queued=-1, rejections=[rejection])
        return rejection

    # -- a span of rows (the batch path) ---------------------------------------------

    def plan_rows(self, times, cur, samples, vectors):
        """
        Return how a span's vectors fare, as the per-message rules decide; None if not plain.

        Where every attitude sample of the span (a moving output with a stamp) comes in
        stamp order, none older than the history's newest, the history at run position p
        is the history before the span plus the span's samples before p. Then each
        vector's fate is an index computation: rotated at once (its stamp within the
        history then), ``too_old``, or queued; a queued vector (and each one already
        waiting) is released by the first sample after it at or past its stamp, unless
        vector_timeout expires it first (a message expires before it is taken), and the
        queue never holds MAX_QUEUED. Elsewhere (samples out of stamp order, a clock going
        back, a waiting vector that only the per-message path rotates, a full queue) None.

        Parameters
        ----------
        times : ndarray
            Shape (m,) int64, the clock of each message of the span (ns).
        cur : int
            The run position of the span's first message.
        samples : tuple of ndarray
            (run positions, stamps) of the span's moving outputs, in run order; zero
            stamps (no sample) included.
        vectors : tuple of ndarray
            (run positions, stamps, values (k, 3)) of the span's vectors, in run order;
            those stamped zero (rotated by the latest attitude) included.

        """
        history, pending = self.history, self.pending
        span = history.span
        at, stamps = samples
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
        stamped = vectors[1] != 0
        pos, vstamps, values = (v[stamped] for v in vectors)
        if len(old) and len(vstamps) and vstamps.min() < old.max():
            return None                       # the stale rule would meet a released one
        waiting_values = np.array([item[1] for item in pending],
                                  dtype=np.float64).reshape(-1, 3)
        if not (np.abs(waiting_values) < PLAIN_VECTOR).all():
            return None                       # one waiting that rotates only one by one
        # the history at each vector: the samples before it
        n_before = len(history)
        count = n_before + np.searchsorted(sample_at, pos)
        inside = count - 1 - n_before
        newest = np.where(inside >= 0, sample_stamps[np.maximum(inside, 0)]
                          if len(sample_stamps) else 0, span[1] if span else 0)
        direct = (count > 0) & (vstamps <= newest)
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
        limit = int(self.timeout_s * 1e9)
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
        return _RowPlan(nonzero, sample_stamps, len(pos),
                        (pos[direct], vstamps[direct], values[direct], count[direct]),
                        (q_stamps, q_values, q_arrived),
                        (released, release[released], n_before + j[released] + 1),
                        (expired, expiry))

    def apply_rows(self, plan, attitudes):
        """
        Carry out a plan_rows plan with the span's moving outputs' attitudes, (M, 4).

        Adds the samples to the history and counts everything as the per-message path
        does. Returns (run positions, stamps, attitudes, rotated vectors) of the vectors
        published, at once or released, in the order a Batch puts them.
        """
        history = self.history
        q_stamps, q_values, q_arrived = plan.queue
        d_pos, d_stamps, d_values, d_count = plan.direct
        released, r_pos, r_count = plan.released
        queried = np.concatenate([d_stamps, q_stamps[released]])
        q, oldest = history.extend_at(plan.sample_stamps, attitudes[plan.nonzero], queried,
                                      np.concatenate([d_count, r_count]))
        ok = oldest <= queried
        places = np.concatenate([d_pos, r_pos])
        rejections = [(int(places[k]), 1, int(k),
                       _rejected('vector', history.too_old(int(queried[k]), int(oldest[k]))))
                      for k in np.flatnonzero(~ok)]
        expired, expiry = plan.expired
        rejections += [(int(expiry[k]), 0, int(k), self._expired(int(q_stamps[k])))
                       for k in np.flatnonzero(expired)]
        rejections.sort(key=lambda item: item[:3])   # as the messages meet them
        still = ~released & ~expired
        pending = list(zip(q_stamps[still].tolist(), map(tuple, q_values[still].tolist()),
                           q_arrived[still].tolist()))
        self.stats.count(received=plan.received, accepted=int(ok.sum()),
                         queued=len(pending) - len(self.pending),
                         rejections=[item[3] for item in rejections])
        self.pending = deque(pending)
        if ok.any():
            self.order.commit_newest('vector', int(np.max(queried[ok])))
        values = np.concatenate([d_values, q_values[released]])[ok]
        return (places[ok], queried[ok], q[ok],
                core.rotate(q[ok], values, assume_unit=True))


class _RowPlan(NamedTuple):
    """A span's vectors as VectorQueue.plan_rows decided them (see there)."""

    nonzero: np.ndarray             # the moving outputs that are samples (a stamp)
    sample_stamps: np.ndarray
    received: int                   # vectors with a stamp that arrive in the span
    direct: tuple                   # (positions, stamps, values, history count) at once
    queue: tuple                    # (stamps, values, arrivals): waiting before, then new
    released: tuple                 # (mask over queue, positions, history count)
    expired: tuple                  # (mask over queue, run position of the expiry)


def _rejected(name, exc):
    """Return the Rejected of input name for an error with a reason (core, CDR)."""
    return Rejected(name, exc.reason, str(exc))


class AttitudeEngine:
    """
    Validate, order and apply attitude inputs to one AttitudeTracker.

    Parameters
    ----------
    settings : Settings
        The parameters (quat_tools.parameters.Settings; already validated).
    expire_on_input : bool
        Whether each message first expires the vectors that waited longer than
        vector_timeout by ``now`` (offline: the bag time is the data's own clock). The
        live node passes False and calls expire() itself once every message it has
        received is processed, so that a backlog (inputs received but not processed
        yet) never expires a vector whose attitude is in it.

    """

    def __init__(self, settings=None, expire_on_input=True):
        self.expire_on_input = expire_on_input
        self.order = StampOrder()       # each input's last accepted stamp
        self.imu = ImuClock()           # the IMU time reference
        self.stats = {name: InputStats() for name in NAMES}
        self.vectors = VectorQueue(self.stats['vector'], self.order)   # vector_timing stamp
        self.time_jumps = 0
        self.tracker = None
        self.tare_quaternion = IDENTITY
        self.capture = None             # a running gyro bias capture (GyroCapture)
        self.tare_window = None         # a running windowed ~/tare: (mode, ns, samples)
        self.tare_result = None         # its result, (T, attitude, samples), for its caller
        self.capture_result = None      # its result, for whoever started it to take
        self.fusion = None              # the filter of imu_mode fused (fusion.Fusion)
        self.covariance = None          # the attitude's covariance, with publish_imu
        self.configure(settings or Settings())

    # -- configuration ---------------------------------------------------------------

    def configure(self, settings):
        """Apply new settings at run time; the attitude and continuity are kept."""
        options = {'norm_tolerance': settings.norm_tolerance,
                   'matrix_atol': settings.matrix_tolerance,
                   'rpy_restart_angle': settings.rpy_restart_angle}
        if self.tracker is None:
            self.tracker = core.AttitudeTracker(settings.increment_frame,
                                                settings.initial_attitude, **options)
            self._clear_time()
        else:
            self.tracker.configure(settings.increment_frame, settings.initial_attitude,
                                   **options)
        old = getattr(self, 'settings', None)
        self.settings = settings
        self.vectors.timeout_s = settings.vector_timeout
        self._set_tare(self.tare_quaternion)
        if old is None or (settings.vector_timing, settings.attitude_history) != (
                old.vector_timing, old.attitude_history):
            self.vectors.drop('reset', 'vector_timing or attitude_history changed')
            self.vectors.history = (core.AttitudeHistory(settings.attitude_history)
                                    if settings.vector_timing == 'stamp' else None)
        if old is None or _covariance_settings(settings) != _covariance_settings(old):
            self.covariance = (Covariance(settings) if settings.publish_imu
                               and settings.propagate_covariance else None)
        if old is None or (settings.mounting_from_tf, settings.body_frame) != (
                old.mounting_from_tf, old.body_frame):
            self.mountings = (StaticMountings(settings.body_frame)
                              if settings.mounting_from_tf else None)
        if old is None or _fusion_settings(settings) != _fusion_settings(old):
            # a new filter (it levels afresh at its first sample), or none
            self.fusion = Fusion(settings) if settings.imu_mode == 'fused' else None
            self.imu.clear()

    # -- state -----------------------------------------------------------------------

    @property
    def attitude(self):
        """Return the current attitude, ndarray (4,), scalar-first (w, x, y, z)."""
        return self.tracker.attitude

    def reset(self):
        """
        Return to initial_attitude; clear continuity, all time references and the tare.

        The continuous RPY goes on from the new attitude as after a jump (principal branch,
        roll and yaw the nearest to their values before, rpy_restart_angle).
        """
        self.tracker.reset(keep_turns=True)
        self._clear_time()
        if self.fusion is not None:
            self.fusion.reset()
        if self.covariance is not None:
            self.covariance.reset()
        self.vectors.drop('reset', 'the engine reset (a time jump or ~/reset)')
        self.tare_window = None
        if self.vectors.history is not None:
            self.vectors.history.clear()
        if self.tare_quaternion != IDENTITY:
            self._set_tare(IDENTITY)
        return self.tracker.attitude

    def tare(self, mode, window_s=0.0):
        """
        Tare the outputs: from now on every output is ``T q``.

        q is the attitude without a tare; T is chosen so that the output now has zero yaw
        (``yaw``) or is the identity (``full``): of the attitude now, or with window_s > 0
        of the mean (core.mean) of the attitudes of the next window_s seconds (by their
        stamps; then this returns None, and ``tare_result`` holds the result when the
        window is complete, the tare applied at that output).

        The RPY chain restarts at the tared attitude; returns (T, the new attitude).
        """
        if window_s > 0.0:
            self.tare_window = (mode, int(window_s * 1e9), [])
            self.tare_result = None
            return None
        return self._tare_with(self.frames.untared(self.tracker.attitude), mode)

    def _tare_with(self, reference, mode):
        """Tare so that the untared attitude reference comes out level (yaw) or as I."""
        untared = self.frames.untared(self.tracker.attitude)
        tare = tare_rotation(reference, mode)
        self._set_tare(tuple(tare.tolist()))
        self.tracker.reset(core.multiply(tare, untared))
        return tare, self.tracker.attitude

    def _collect_tare(self, stamp):
        """Add the attitude now to a windowed tare; tare once its stamps span the window."""
        mode, span, samples = self.tare_window
        samples.append((stamp, self.frames.untared(self.tracker.attitude)))
        if samples[-1][0] - samples[0][0] >= span:
            self.tare_window = None
            reference = core.mean(np.array([q for _, q in samples]))
            self.tare_result = self._tare_with(reference, mode) + (len(samples),)

    def start_capture(self, duration_s, max_std):
        """Start collecting gyro rates for a bias (see frames.GyroCapture)."""
        self.capture = GyroCapture(duration_s, max_std)
        self.capture_result = None

    def take_capture_result(self):
        """Return the result of the last capture, (bias or None, message), and clear it."""
        result, self.capture_result = self.capture_result, None
        return result

    def clock_jumped_back(self):
        """Reset because the clock (sim time) jumped back; counted as a time jump."""
        self.time_jumps += 1
        return self.reset()

    def _set_tare(self, tare):
        """Make tare (a tuple of 4 floats) the tare; the frames follow it."""
        self.tare_quaternion = tare
        self.frames = Frames(self.settings, tare)
        self._mounted_frames = {}           # sensor frame: its Frames (mounting_from_tf)

    # -- mountings from static transforms (mounting_from_tf) ---------------------------

    def _mount(self, name, links):
        """Take a TFMessage's static transforms; refuse (Rejected) a changed one by name."""
        refused = [why for why in (self.mountings.add(*link) for link in links) if why]
        self._mounted_frames = {}
        if refused:
            raise Rejected(name, 'mounting_changed', '; '.join(refused))

    def sensor_frames(self, name, frame, effect):
        """
        Return (Frames, conversion) of a message of input name in the frame frame_id.

        Under mounting_from_tf: its mounting is the static transforms' (StaticMountings)
        in place of mounting_rotation; a frame whose mounting is not known yet is Rejected
        as ``no_mounting``, never taken with the identity. A vector in body_frame (or
        with no frame_id) is the body's, as without mounting_from_tf; one in a sensor
        frame is a measured vector of that sensor. Both paths (feed, feed_many) ask here.
        """
        if effect == 'vector':
            if own_frame(frame, self.settings.body_frame):
                return self.frames, effect
            effect = 'measured'
        frames = self._mounted_frames.get(frame)
        if frames is None:
            mounting = self.mountings.mounting(frame) if frame else None
            if mounting is None:
                raise Rejected(name, 'no_mounting', (
                    f'no static transform gives the mounting of frame_id {frame!r} in '
                    f'body_frame {self.settings.body_frame!r} yet (mounting_from_tf)'
                    if frame else 'an empty frame_id has no mounting (mounting_from_tf)'))
            frames = Frames(self.settings.replace(mounting_rotation=mounting),
                            self.tare_quaternion)
            self._mounted_frames[frame] = frames
        return frames, effect

    def _clear_time(self):
        self.order.clear()
        self.imu.clear()

    # -- the vector queue (vector_timing stamp) --------------------------------------

    def expire(self, now_ns):
        """Reject the vectors that waited longer than vector_timeout; return them."""
        return self.vectors.expire(now_ns)

    def finish(self):
        """End of the input (a bag's end): the vectors still waiting are rejected."""
        self.vectors.finish()

    def take_released(self):
        """Return the vector Outputs released since the last call, and forget them."""
        return self.vectors.take_released()

    # -- serialized input ------------------------------------------------------------

    def feed(self, name, raw, now):
        """
        Decode a serialized message of input `name` and apply it.

        Parameters
        ----------
        name : str
            One of quat_tools.inputs.NAMES.
        raw : bytes
            The message as CDR (as DDS delivers it, or as a bag stores it).
        now : callable
            Returns the clock in ns: the node clock live, the bag time offline. Used for
            rotation matrices (no header) and for the IMU dt of zero stamps.

        Returns
        -------
        Output or None
            None for an accepted message that gives none of its own (a magnetometer
            sample: the next imu message uses it).

        Raises
        ------
        Rejected
            For a refused message (undecodable bytes are ``undecodable``); its subclass
            Ignored for a message that is not for this node (counted apart).

        """
        source = INPUTS.get(name)
        if source is None:
            raise KeyError(f'unknown input {name!r}; one of {list(NAMES)}')
        stats = self.stats[name]
        if self.vectors.pending and self.expire_on_input:
            self.expire(now())
        try:
            stamp, value, t = source.decode(raw, self.settings, self.tracker, now)
            effect = source.effect(self.settings)
            # static transforms are not a stream in time: their stamps order nothing
            jumped = effect != 'mounting' and self._check_order(name, stamp)
            out = self._apply(name, effect, stamp, value, t, jumped, raw, now)
        except conv.CdrError as exc:           # undecodable, or too large for the input
            rejection = _rejected(name, exc)
        except Ignored as exc:
            stats.count(received=1, ignored=1, ignoring=exc)
            raise
        except Queued:
            stats.count(received=1, queued=1)
            raise
        except Rejected as exc:
            rejection = exc
        except core.QuatToolsError as exc:
            rejection = _rejected(name, exc)
        else:
            stats.count(received=1, accepted=1, zero=0 if stamp else 1)
            self.order.commit(name, stamp)
            return out
        stats.count(received=1, rejections=(rejection,))
        try:
            raise rejection from None
        finally:
            # no cycle rejection -> traceback -> this frame -> rejection: the frame holds
            # the message, which would then live until the cyclic garbage collector ran
            del rejection

    # -- internals -------------------------------------------------------------------

    def _apply(self, name, effect, stamp, value, t, jumped, raw=None, now=None):
        tracker = self.tracker
        received = value
        if effect == 'mounting':
            self._mount(name, value)
            return None
        frames, conversion = self.frames, effect
        if self.mountings is not None and INPUTS[name].sensor_frame:
            frames, conversion = self.sensor_frames(name, conv.decode_frame_id(raw), effect)
        if not frames.identity:
            value = frames.convert_one(conversion, value)
        if effect == 'vector':
            if self.vectors.history is not None and stamp:
                return self.vectors.at(name, stamp, value, jumped, now)
            return Output(name, stamp or now(), tracker.attitude_tuple,
                          rotate_floats(tracker.attitude_tuple, value), jumped)
        if effect == 'magnetic':
            self.fusion.magnetic(value, stamp)
            return None
        cov = self.covariance
        if effect == 'attitude':
            tracker.set_attitude(value, assume_unit=True)
            self._adopt()
            if cov is not None:
                cov.absolute(self.frames.base_covariance(
                    INPUTS[name].covariance(raw, self.settings), cov.default))
        elif effect == 'increment':
            tracker.apply_increment(value, assume_unit=True)
            self._adopt()
        else:
            if effect == 'fused':
                self._fuse(name, value, t)
            else:
                self._integrate(name, value, t)
            if self.capture is not None:          # accepted rates only, as received
                self.capture_result = self.capture.add(t, received[:3])
                if self.capture_result is not None:
                    self.capture = None
        if self.tare_window is not None and stamp:
            self._collect_tare(stamp)
        if self.vectors.history is not None and stamp:
            self.vectors.history.add(stamp, tracker.attitude_tuple)
            if self.vectors.pending:
                self.vectors.release(stamp)
        bias = self.fusion.bias if effect == 'fused' and cov is not None else None
        return Output(name, stamp or now(), tracker.attitude_tuple, None, jumped,
                      tracker.rpy_tuple,
                      tracker.matrix_entries, raw if name == 'imu' else None, bias,
                      cov.value() if cov is not None else None)

    def _fuse(self, name, value, t):
        """Update the filter with one gyro and accelerometer sample; set the attitude."""
        dt = self.imu.step(name, value[:3], t, self.settings.imu_max_dt)
        problem = self.fusion.refusal(value[:3], dt)
        if problem is not None:
            raise Rejected(name, *problem)
        q = self.fusion.update(value[:3], value[3:], dt, t)
        self.imu.accept(t)
        if self.covariance is not None:
            x, y, z = value[:3]
            self.covariance.fused(dt, math.sqrt(x * x + y * y + z * z))
        self.tracker.set_attitude(q if self.frames.identity else self.frames.tared_one(q),
                                  assume_unit=True)

    def _adopt(self):
        """Under imu_mode fused, make the attitude another input set the filter's."""
        if self.fusion is not None:
            self.fusion.adopt(tuple(self.frames.untared(self.tracker.attitude).tolist()))

    def _integrate(self, name, omega, t):
        """Integrate a rate from the IMU time reference to t (ns), or start the reference."""
        dt = self.imu.step(name, omega, t, self.settings.imu_max_dt)
        if dt is None:
            self.imu.accept(t)
            return                           # the first rate only sets the time
        self.tracker.integrate_angular_velocity(omega, dt)
        self.imu.accept(t)
        if self.covariance is not None:
            self.covariance.rate(self.tracker.attitude_tuple, dt)

    def _check_order(self, name, stamp_ns):
        """Return True after resetting for a time jump; raise Rejected for a stale stamp."""
        back = self.order.verdict(name, stamp_ns)
        if back is None:
            return False
        if self.order.jumped(back, self.settings.time_jump_threshold):
            self.time_jumps += 1
            self.stats[name].time_jumps += 1
            self.reset()
            return True
        raise Rejected(name, 'stale', f'stamp is {back:.6g} s older than the last accepted '
                       f'one (time_jump_threshold {self.settings.time_jump_threshold:g} s)')
