"""
Attitudes between samples: SLERP, interpolation of a sampled stream, angular velocity.

For unit quaternions the rotation carrying p to q is ``r = p* q`` (MATH 2.6.1: the
conjugate is the inverse of a unit quaternion; MATH 2.6.3: right-multiply for the body
frame). Written as Euler parameters ``r = (cos(phi), sin(phi) k)`` (MATH 2.6.2) it turns by
``2 phi`` about k, and the fraction t of it is ``(cos(t phi), sin(t phi) k)``. With the
shorter arc (``phi`` in [0, pi/2]: q negated where ``dot(p, q) < 0``), ``slerp(p, q, t) =
p (cos(t phi), sin(t phi) k)``. ``phi = atan2(|r_v|, r_w)`` and ``sin(t phi) / sin(phi)``
(with its limit t for ``phi -> 0``) keep it accurate for nearly equal inputs, where
``acos`` of the dot loses half the digits.
"""

import bisect
import math

import numpy as np

from ._algebra import (_repr, as_quaternion, as_real, check_frame, components, conjugate,
                       multiply, normalize)
from ._errors import InvalidInputError, QuatToolsError
from ._kernels import hamilton

# below this half-angle sin(t phi) / sin(phi) is taken as t (their difference is below
# phi^2 / 6 relatively, under 1e-17 here)
_SMALL = 1e-8
# a quaternion with | |q|^2 - 1 | at most this is unit to rounding: taken as it is
_UNIT_N2 = 4.5e-16


_INT64 = (-2 ** 63, 2 ** 63 - 1)
# the longest history, s: its span in ns is an int64 (9.2e18 ns, 292 years)
_LONGEST = 9e9


def _bad_stamp(value, what):
    return InvalidInputError(f'{what} must be integer nanoseconds within int64, got '
                             f'{_repr(value)}', 'bad_stamp')


def _stamp(value, what='stamp'):
    """
    Return a stamp as a Python int (ns), or raise InvalidInputError (``bad_stamp``).

    Integers within int64 are taken, and floats that are whole numbers (2e9); a fraction
    of a nanosecond, a bool, a string, NaN or inf is refused (never truncated).
    """
    if type(value) is int and _INT64[0] <= value <= _INT64[1]:
        return value                           # the common case: a ROS stamp
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer,
                                                                     np.floating)):
        raise _bad_stamp(value, what)
    if isinstance(value, (float, np.floating)) and not (math.isfinite(value)
                                                        and value == math.floor(value)):
        raise _bad_stamp(value, what)
    stamp = int(value)
    if not _INT64[0] <= stamp <= _INT64[1]:
        raise _bad_stamp(value, what)
    return stamp


def _stamps_ns(values):
    """Return stamps (ns) as an int64 array, each as _stamp takes it, or raise."""
    try:
        arr = np.asarray(values)
    except (TypeError, ValueError) as exc:     # ragged lists and the like
        raise InvalidInputError(f'stamps are not an array of numbers: {exc}',
                                'bad_stamp') from None
    kind = arr.dtype.kind
    if kind == 'u' and not (arr.size and arr.max() > _INT64[1]):
        kind = 'i'
    elif kind == 'f':
        with np.errstate(invalid='ignore'):
            whole = (np.floor(arr) == arr) & (arr >= -2.0 ** 63) & (arr < 2.0 ** 63)
        kind = 'i' if whole.all() else 'O'     # 'O': _stamp names the first bad one
    if kind == 'i':
        return arr.astype(np.int64, copy=False)
    if kind in 'uO':
        flat = arr.reshape(-1).tolist()
        return np.array([_stamp(v, f'stamp {k}') for k, v in enumerate(flat)],
                        dtype=np.int64).reshape(arr.shape)
    raise InvalidInputError(f'stamps must be integer nanoseconds, got dtype {arr.dtype}',
                            'bad_stamp')


class ExtrapolationError(QuatToolsError):
    """
    A time outside the samples: no extrapolation (as tf2's "extrapolation" errors).

    ``reason``: ``too_old`` (before the first sample, or older than a history keeps) or
    ``future`` (after the last sample).
    """


def _unit(q, name):
    """
    Return q normalized, rows that are unit to rounding kept bit for bit.

    (So that slerp at t = 0 and interpolate at a sample's stamp give back the caller's
    unit quaternion exactly, not its renormalization.)
    """
    q = as_quaternion(q, name)
    unit = normalize(q)
    w, x, y, z = components(q)
    with np.errstate(over='ignore', under='ignore'):    # huge or tiny: not unit, normalized
        n2 = w * w + x * x + y * y + z * z   # in this order: AttitudeHistory.add's test
    return np.where((np.abs(n2 - 1.0) <= _UNIT_N2)[..., None], q, unit)


def _fraction_scale(phi, t):
    """Return sin(t phi) / sin(phi), with its limit t where phi is tiny (arrays)."""
    small = phi < _SMALL
    safe = np.where(small, 1.0, phi)
    return np.where(small, t, np.sin(t * safe) / np.sin(safe))


def slerp(p, q, t):
    """
    Return the spherical linear interpolation from p (t = 0) to q (t = 1).

    Along the shorter arc (q and -q are the same rotation); the result has p's sign.
    Broadcasts p (..., 4), q (..., 4) and t (...).

    Parameters
    ----------
    p, q : array_like
        Shape (..., 4), scalar-first (w, x, y, z); normalized first.
    t : array_like
        Fractions, finite; 0 gives p exactly, 1 gives q exactly (-q where the shorter
        arc ends there), values outside [0, 1] extrapolate along the same great circle.

    Returns
    -------
    ndarray, shape (..., 4), unit norm

    Examples
    --------
    >>> import numpy as np
    >>> from quat_tools import core
    >>> q = core.from_axis_angle([0.0, 0.0, 1.0], np.pi / 2)
    >>> core.slerp([1.0, 0.0, 0.0, 0.0], q, 0.5).round(12)     # half of 90 deg about z
    array([0.92387953, 0.        , 0.        , 0.38268343])
    >>> core.slerp([1.0, 0.0, 0.0, 0.0], -q, 0.5).round(12)    # -q: the same, shorter arc
    array([0.92387953, 0.        , 0.        , 0.38268343])

    """
    p = _unit(p, 'p')
    q = _unit(q, 'q')
    t = as_real(t, 't', InvalidInputError)
    if not np.all(np.isfinite(t)):
        raise InvalidInputError(f't must be finite, got {t}', 'non_finite')
    try:
        shape = np.broadcast_shapes(p.shape[:-1], q.shape[:-1], t.shape)
    except ValueError:
        raise InvalidInputError(f'p {p.shape}, q {q.shape} and t {t.shape} do not '
                                'broadcast', 'wrong_shape') from None
    r = multiply(conjugate(p), q)
    longer = r[..., :1] < 0.0                            # dot(p, q) < 0
    r = np.where(longer, -r, r)                          # the shorter arc
    w, x, y, z = components(r)
    n = np.sqrt(x * x + y * y + z * z)
    phi = np.arctan2(n, w)
    tb = np.broadcast_to(t, shape)
    scale = _fraction_scale(phi, tb)
    # (cos(t phi), sin(t phi) k) with k = r_v / |r_v| = r_v / sin(phi)
    step = np.stack([np.cos(tb * phi), scale * x, scale * y, scale * z], axis=-1)
    out = multiply(p, step)
    # the ends exactly: p at t = 0, and at t = 1 q on the shorter arc (-q where that
    # ends there), as interpolate gives a sample at its own stamp
    end = np.broadcast_to(np.where(longer, -q, q), shape + (4,))
    out = np.where((tb == 1.0)[..., None], end, out)
    return np.where((tb == 0.0)[..., None], np.broadcast_to(p, shape + (4,)), out)


def _stamps(stamps, n):
    s = as_real(stamps, 'stamps', InvalidInputError)
    if s.ndim != 1 or len(s) != n:
        raise InvalidInputError(f'stamps: expected shape ({n},), got {s.shape}',
                                'wrong_shape')
    if not np.all(np.isfinite(s)):
        raise InvalidInputError('stamps must be finite', 'non_finite')
    if n > 1 and np.any(np.diff(s) < 0):
        k = int(np.argmax(np.diff(s) < 0))
        raise InvalidInputError(f'stamps must be non-decreasing: stamps[{k + 1}] = '
                                f'{s[k + 1]!r} < stamps[{k}] = {s[k]!r}', 'not_sorted')
    return s


def interpolate(stamps, qs, at):
    """
    Return the attitude of a sampled stream at the times ``at``, by SLERP.

    Between the two samples around a time (the shorter arc from the earlier one); a time
    equal to a sample's stamp gives that sample exactly (the last of equal stamps).

    Parameters
    ----------
    stamps : array_like
        Shape (N,), float seconds, non-decreasing.
    qs : array_like
        Shape (N, 4), scalar-first; normalized first.
    at : array_like
        Shape (M,) or a scalar, float seconds within [stamps[0], stamps[-1]].

    Returns
    -------
    ndarray, shape (M, 4) (or (4,) for a scalar ``at``)

    Raises
    ------
    ExtrapolationError
        For a time before the first stamp (``too_old``) or after the last (``future``).

    Examples
    --------
    >>> import numpy as np
    >>> from quat_tools import core
    >>> qs = core.from_axis_angle([0, 0, 1], [0.0, 1.0])
    >>> float(core.to_axis_angle(core.interpolate([0.0, 2.0], qs, 0.5))[1].round(12))
    0.25

    """
    qs = _unit(qs, 'qs')
    if qs.ndim != 2:
        raise InvalidInputError(f'qs: expected shape (N, 4), got {qs.shape}', 'wrong_shape')
    s = _stamps(stamps, len(qs))
    a = as_real(at, 'at', InvalidInputError)
    scalar = a.ndim == 0
    a = a.reshape(-1)
    if not np.all(np.isfinite(a)):
        raise InvalidInputError('at must be finite', 'non_finite')
    if len(s) == 0:
        raise ExtrapolationError('no samples to interpolate', 'future')
    if len(a) and a.min() < s[0]:
        raise ExtrapolationError(f'time {a.min()!r} is before the first sample at '
                                 f'{s[0]!r} (extrapolation into the past)', 'too_old')
    if len(a) and a.max() > s[-1]:
        raise ExtrapolationError(f'time {a.max()!r} is after the last sample at '
                                 f'{s[-1]!r} (extrapolation into the future)', 'future')
    k = np.clip(np.searchsorted(s, a, side='right') - 1, 0, len(s) - 1)
    exact = s[k] == a
    nxt = np.minimum(k + 1, len(s) - 1)
    span = s[nxt] - s[k]
    t = np.where(exact | (span <= 0), 0.0, (a - s[k]) / np.where(span > 0, span, 1.0))
    out = slerp(qs[k], qs[nxt], t)
    out[exact] = qs[k[exact]]
    return out[0] if scalar else out


def angular_velocity(stamps, qs, frame='body'):
    """
    Return the constant angular velocity that carries each sample to the next, rad/s.

    ``frame='body'``: w in the body frame, ``q_{k+1} = q_k exp(w dt / 2)``; ``'base'``:
    in the base frame, ``q_{k+1} = exp(w dt / 2) q_k`` (MATH 2.6.3). Along the shorter
    arc; exact for a rotation at a constant rate (the inverse of
    AttitudeTracker.integrate_angular_velocity).

    Parameters
    ----------
    stamps : array_like
        Shape (N,), float seconds, strictly increasing.
    qs : array_like
        Shape (N, 4), scalar-first; normalized first.
    frame : str
        'body' or 'base'.

    Returns
    -------
    ndarray, shape (N-1, 3)

    Examples
    --------
    >>> import numpy as np
    >>> from quat_tools import core
    >>> qs = core.from_axis_angle([0, 0, 1], [0.0, 0.5, 1.0])
    >>> core.angular_velocity([0.0, 0.25, 0.5], qs).round(12)
    array([[0., 0., 2.],
           [0., 0., 2.]])

    """
    check_frame(frame)
    qs = normalize(as_quaternion(qs, 'qs'))
    if qs.ndim != 2:
        raise InvalidInputError(f'qs: expected shape (N, 4), got {qs.shape}', 'wrong_shape')
    s = _stamps(stamps, len(qs))
    dt = np.diff(s)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        raise InvalidInputError(f'stamps must increase: dt = {dt[k]!r} s at {k}', 'bad_dt')
    with np.errstate(over='ignore'):
        rates = rates_between(qs[:-1], qs[1:], dt, frame)
    bad = ~np.isfinite(rates).all(axis=-1)
    if bad.any():                     # a turn over a dt of a few subnormals
        k = int(np.argmax(bad))
        raise InvalidInputError(f'the angular velocity overflows float64: dt = {dt[k]!r} s '
                                f'at {k}', 'overflow')
    return rates


def rates_between(a, b, dt, frame='body'):
    """
    Return the constant angular velocity carrying unit quaternions a to b in dt, (N, 3).

    The rows of angular_velocity, for given pairs: a, b (N, 4) unit, dt (N,) > 0 seconds.
    """
    r = multiply(conjugate(a), b) if check_frame(frame) == 'body' else multiply(b, conjugate(a))
    r = np.where(r[:, :1] < 0.0, -r, r)
    w, x, y, z = components(r)
    n = np.sqrt(x * x + y * y + z * z)
    small = n < _SMALL
    # rotation angle 2 atan2(|r_v|, r_w) about r_v / |r_v|; its limit 2 / r_w at 0
    factor = np.where(small, 2.0 / np.maximum(w, 1e-300),
                      2.0 * np.arctan2(n, w) / np.where(small, 1.0, n))
    # (the vector times the factor, then divided by dt: a zero vector stays zero at any dt)
    return np.stack([x, y, z], axis=-1) * factor[:, None] / dt[:, None]


def _slerp_floats(p, q, t):
    """Return slerp of one pair of unit quaternions, tuples of floats (AttitudeHistory)."""
    pc = (p[0], -p[1], -p[2], -p[3])
    w, x, y, z = hamilton(pc, q)
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    phi = math.atan2(n, w)
    scale = t if phi < _SMALL else math.sin(t * phi) / math.sin(phi)
    return hamilton(p, (math.cos(t * phi), scale * x, scale * y, scale * z))


class AttitudeHistory:
    """
    The last ``duration`` seconds of (stamp, attitude) samples, looked up by SLERP.

    Stamps are integer nanoseconds (as everywhere in the engine). Samples may arrive out
    of stamp order (they are kept sorted); the history keeps what lies within
    ``duration`` of the newest stamp and at most ``max_samples`` samples, so its memory is
    bounded.

    Parameters
    ----------
    duration : float
        Seconds, > 0.
    max_samples : int
        The most samples kept (the oldest go first).

    Examples
    --------
    >>> from quat_tools import core
    >>> h = core.AttitudeHistory(10.0)
    >>> h.add(0, [1.0, 0.0, 0.0, 0.0])
    >>> h.add(2_000_000_000, core.from_axis_angle([0, 0, 1], 1.0))
    >>> float(core.to_axis_angle(h.at(500_000_000))[1].round(12))
    0.25

    """

    def __init__(self, duration, max_samples=1_000_000):
        if not (isinstance(duration, (int, float)) and not isinstance(duration, bool)
                and 0 < duration <= _LONGEST):
            raise InvalidInputError(f'duration must be a number of seconds in (0, '
                                    f'{_LONGEST:g}], got {_repr(duration)}', 'bad_duration')
        if not (isinstance(max_samples, int) and not isinstance(max_samples, bool)
                and max_samples >= 1):
            raise InvalidInputError(f'max_samples must be an integer >= 1, got '
                                    f'{max_samples!r}', 'bad_size')
        self.duration_ns = int(round(duration * 1e9))
        self.max_samples = max_samples
        self.clear()

    # The samples kept are _stamps[_first:] and _qs[_first:] (stamp order): the oldest
    # leave by moving _first, and the lists are cut only when that dead head is longer
    # than the rest (so a sample costs O(1) amortized, not a shift of the whole history).

    def __len__(self):
        return len(self._stamps) - self._first

    def clear(self):
        """Forget every sample."""
        self._stamps = []
        self._qs = []
        self._first = 0

    @property
    def span(self):
        """Return (oldest, newest) stamp in ns, or None when empty."""
        return (self._stamps[self._first], self._stamps[-1]) if len(self) else None

    def add(self, stamp_ns, q):
        """Add a sample: an integer stamp (ns) and a quaternion (normalized)."""
        stamp_ns = _stamp(stamp_ns)
        if type(q) is tuple and len(q) == 4 and type(q[0]) is float \
                and abs(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3] - 1.0) <= _UNIT_N2:
            pass                               # 4 floats, unit to rounding: kept as they are
        else:
            q = _unit(q, 'q')
            if q.shape != (4,):
                raise InvalidInputError(f'q: expected shape (4,), got {q.shape}',
                                        'wrong_shape')
            q = tuple(q.tolist())
        stamps = self._stamps
        if not len(self) or stamp_ns >= stamps[-1]:
            stamps.append(stamp_ns)
            self._qs.append(q)
        else:
            k = bisect.bisect_right(stamps, stamp_ns, self._first)
            stamps.insert(k, stamp_ns)
            self._qs.insert(k, q)
        self._evict()

    def extend(self, stamps_ns, qs):
        """
        Add samples in bulk: stamps (ns, non-decreasing, none older than the newest kept).

        The same as add() for each in turn; qs (N, 4) unit to rounding (normalized here).
        Returns the samples' quaternions as kept, (N, 4).
        """
        stamps_ns = _stamps_ns(stamps_ns)
        if stamps_ns.ndim != 1:
            raise InvalidInputError(f'stamps: expected shape (N,), got {stamps_ns.shape}',
                                    'wrong_shape')
        if not len(stamps_ns):
            return np.empty((0, 4))
        stamps = self._stamps
        if np.any(np.diff(stamps_ns) < 0) or (len(self) and int(stamps_ns[0]) < stamps[-1]):
            raise InvalidInputError('extend: stamps must be non-decreasing and not older '
                                    'than the newest sample', 'not_sorted')
        qs = _unit(qs, 'qs').reshape(-1, 4)
        # those that the newest would evict at once are not stored at all
        cut = max(int(np.searchsorted(stamps_ns, stamps_ns[-1] - self.duration_ns)),
                  len(stamps_ns) - self.max_samples)
        stamps.extend(stamps_ns[cut:].tolist())
        self._qs.extend(map(tuple, qs[cut:].tolist()))
        self._evict()
        return qs

    def _evict(self):
        """Drop what is older than duration before the newest, and beyond max_samples."""
        stamps = self._stamps
        first = max(self._first, len(stamps) - self.max_samples)
        if stamps[first] < stamps[-1] - self.duration_ns:
            first = bisect.bisect_left(stamps, stamps[-1] - self.duration_ns, first)
        if first > len(stamps) - first:         # the dead head outgrew the samples kept
            del stamps[:first]
            del self._qs[:first]
            first = 0
        self._first = first

    def extend_at(self, stamps_ns, qs, queried, count):
        """
        Add samples as extend() does; return what at() answered meanwhile, as arrays.

        Query k is asked when the history held its first ``count[k]`` samples (those kept
        now, then the new ones): the answer is the at() of then, the same eviction and
        SLERP, for the whole run of samples and queries at once (the batch path of
        vector_timing stamp).

        Parameters
        ----------
        stamps_ns, qs : array_like
            The new samples, as for extend().
        queried : ndarray
            Shape (K,) int64, the stamps asked (ns).
        count : ndarray
            Shape (K,) int, >= 1: how many samples the history held at each query.

        Returns
        -------
        (ndarray (K, 4), ndarray (K,) int64)
            The attitude at each queried stamp, and the oldest stamp kept then. A query
            older than that oldest one is not answered (its row is a sample as it comes:
            reject it with ``too_old``); a query is never newer than the newest sample then.

        """
        if not len(queried):
            self.extend(stamps_ns, qs)
            return np.empty((0, 4)), np.empty(0, dtype=np.int64)
        first, old_stamps, old_qs = self.samples(int(queried.min()))
        added = self.extend(stamps_ns, qs)
        stamps = np.concatenate([old_stamps, np.asarray(stamps_ns, dtype=np.int64)])
        qs = np.concatenate([old_qs, added])
        c = count - first                          # in the arrays' indices
        newest = stamps[c - 1]
        keep = np.maximum(np.searchsorted(stamps, newest - self.duration_ns, side='left'),
                          count - self.max_samples - first)
        oldest = stamps[np.maximum(keep, 0)]
        k = np.maximum(np.minimum(np.searchsorted(stamps, queried, side='right'), c) - 1, 0)
        exact = stamps[k] == queried
        nxt = np.minimum(k + 1, len(stamps) - 1)
        between = ~exact & (oldest <= queried)
        out = qs[k].copy()
        if between.any():
            k, nxt, s = k[between], nxt[between], queried[between]
            t = (s - stamps[k]) / (stamps[nxt] - stamps[k])
            out[between] = slerp(qs[k], qs[nxt], t)
        return out, oldest

    def samples(self, since_ns):
        """
        Return (first, stamps, qs): the samples from the last one at or before since_ns on.

        (All of them if none is that old.) ``first`` is the index of the first one returned
        among the samples kept; stamps (M,) int64, qs (M, 4).
        """
        lo = self._first
        at = max(bisect.bisect_right(self._stamps, _stamp(since_ns), lo) - 1, lo)
        return (at - lo, np.array(self._stamps[at:], dtype=np.int64),
                np.array(self._qs[at:], dtype=np.float64).reshape(-1, 4))

    def too_old(self, stamp_ns, oldest_ns):
        """Return the ExtrapolationError of a stamp before the oldest sample kept then."""
        return ExtrapolationError(
            f'stamp {stamp_ns} is {(oldest_ns - stamp_ns) * 1e-9:.6g} s before the oldest '
            f'attitude kept ({oldest_ns}; the history keeps {self.duration_ns * 1e-9:g} s)',
            'too_old')

    def at(self, stamp_ns):
        """
        Return the attitude at a stamp (ns), ndarray (4,), by SLERP between its samples.

        A stamp equal to a sample's gives that sample exactly (the last of equal stamps).
        Raises ExtrapolationError: ``too_old`` before the oldest sample kept, ``future``
        after the newest (or with no sample yet).
        """
        stamp_ns = _stamp(stamp_ns)
        stamps = self._stamps
        if not len(self):
            raise ExtrapolationError('no attitude yet', 'future')
        if stamp_ns < stamps[self._first]:
            raise self.too_old(stamp_ns, stamps[self._first])
        if stamp_ns > stamps[-1]:
            raise ExtrapolationError(
                f'stamp {stamp_ns} is {(stamp_ns - stamps[-1]) * 1e-9:.6g} s after the '
                f'newest attitude ({stamps[-1]})', 'future')
        k = bisect.bisect_right(stamps, stamp_ns) - 1
        if stamps[k] == stamp_ns:
            return np.array(self._qs[k])
        t = (stamp_ns - stamps[k]) / (stamps[k + 1] - stamps[k])
        return np.array(_slerp_floats(self._qs[k], self._qs[k + 1], t))
