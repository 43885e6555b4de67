"""
How an attitude stream relates to a reference: clock offset and drift, body and base rotations.

Two recordings of one motion (a robot's estimate and a motion-capture reference, say) share
neither a clock nor a body frame nor a base frame. From the two attitude streams alone:

- ``time_offset``: EST's stamps = REF's + offset. The angular rate norm |w| of each
  stream (from consecutive attitudes: ``core.rates_between``, at the steps' midpoints)
  does not depend on either frame; REF's is taken on a uniform grid (the faster stream's
  rate, at most MAX_GRID_HZ), EST's at the same instants plus a trial offset (linear
  interpolation of its own samples), and the offset is the one of the largest Pearson
  correlation within +-max_offset: first at every grid step (FFT), then refined between
  the neighbours of the best by golden-section search to OFFSET_TOL. Shifting EST's stamps
  by s moves the answer by s exactly (the grid is REF's; only EST's samples move).
  Refused (AlignmentError) without motion to align on (a stream at rest), without a
  clear peak (correlation below LEAST_CORRELATION), or with the peak at the window's edge.
- ``clock_drift``: the offsets of DRIFT_WINDOWS equal parts of the overlap (those with
  motion to align on), and the line through them: the drift (ppm, positive when EST's
  clock runs fast) is its slope.
- ``frame_rotations``: with ``q_ref ~ L q_est R`` (MATH 2.6.3: a base rotation on the
  left, a body rotation on the right), R from the relative rotations over RELATIVE_S,
  which do not depend on L (``q_ref,i* q_ref,j = R* (q_est,i* q_est,j) R``): the rotation
  taking EST's rotation vectors to REF's, by Wahba's problem (the SVD of their weighted
  outer products); then L as the mean (``core.mean``) of ``q_ref (q_est R)*``, or its twist
  about the vertical only (``heading_only``: a 6D stream's heading is relative). Refused
  where the data do not determine R: relative rotations about one axis only (the second
  singular value below LEAST_SPREAD of the first).
"""

import math
from typing import NamedTuple

import numpy as np

from .. import core

MAX_GRID_HZ = 400.0
OFFSET_TOL = 1e-7                 # s: golden-section search down to this
LEAST_CORRELATION = 0.5
LEAST_RATE_SPREAD = 0.02          # rad/s: the standard deviation of |w| below this: at rest
RELATIVE_S = 1.0                  # s between the attitudes of a relative rotation
DRIFT_WINDOWS = 8                 # parts of the overlap whose offsets give the drift
LEAST_SPREAD = 0.05
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


class AlignmentError(ValueError):
    """Data that do not determine what was asked: the reason, with the measure."""


class Offset(NamedTuple):
    """A clock offset (s: EST = REF + offset) and what it rests on."""

    offset_s: float
    correlation: float
    grid_hz: float
    lags_s: np.ndarray             # the coarse search: offsets tried
    curve: np.ndarray              # and their correlations


def rate_norms(stamps_s, q, longest_step=0.5):
    """
    Return (times (M,), |w| (M,)) of an attitude stream: between consecutive attitudes.

    stamps_s (N,) increasing; q (N, 4) unit. Each step's constant rate (rad/s) at the
    step's middle; steps of zero length or longer than longest_step (a gap) left out.
    """
    t = np.asarray(stamps_s, dtype=np.float64)
    dt = np.diff(t)
    keep = (dt > 0.0) & (dt <= longest_step)
    w = core.rates_between(q[:-1][keep], q[1:][keep], dt[keep])
    return (t[:-1][keep] + dt[keep] / 2.0), np.sqrt((w * w).sum(axis=1))


def _median_rate(t):
    steps = np.diff(t)
    steps = steps[steps > 0.0]
    return 1.0 / float(np.median(steps)) if len(steps) else 0.0


def _pearson(a, b):
    a = a - a.mean()
    b = b - b.mean()
    den = math.sqrt(float(np.dot(a, a)) * float(np.dot(b, b)))
    return float(np.dot(a, b)) / den if den > 0.0 else 0.0


def _valid(t, times, step):
    """Return which instants t lie between two samples of times no more than step apart."""
    k = np.searchsorted(times, t)
    inside = (k > 0) & (k < len(times))
    kk = np.clip(k, 1, len(times) - 1)
    return inside & (times[kk] - times[kk - 1] <= step)


def time_offset(ref, est, max_offset=1.0, span=None):
    """
    Return the Offset of est's clock against ref's (see the module docstring).

    ref, est: (stamps_s (N,), q (N, 4)) attitude streams; max_offset (s) the search
    window; span (lo, hi) in REF's seconds: only that part of the overlap (clock_drift).
    """
    t_ref, r_ref = rate_norms(*ref)
    t_est, r_est = rate_norms(*est)
    if len(t_ref) < 10 or len(t_est) < 10:
        raise AlignmentError('too few attitudes to align on (10 steps at least each)')
    grid_hz = min(max(_median_rate(t_ref), _median_rate(t_est)), MAX_GRID_HZ)
    lo = max(t_ref[0], t_est[0] - max_offset) + max_offset
    hi = min(t_ref[-1], t_est[-1] + max_offset) - max_offset
    if span is not None:
        lo, hi = max(lo, span[0]), min(hi, span[1])
    if not hi - lo > 20.0 / grid_hz:
        raise AlignmentError(
            f'the streams do not overlap in time (with --max-offset {max_offset:g} s): REF '
            f'{t_ref[0]:.3f} to {t_ref[-1]:.3f} s, EST {t_est[0]:.3f} to {t_est[-1]:.3f} s')
    grid = lo + np.arange(int((hi - lo) * grid_hz)) / grid_hz
    step_ref = 5.0 / _median_rate(t_ref)
    step_est = 5.0 / _median_rate(t_est)
    a = np.interp(grid, t_ref, r_ref)
    ok_ref = _valid(grid, t_ref, step_ref)
    near = (t_est >= lo - max_offset) & (t_est <= hi + max_offset)
    spread = min(float(np.std(a[ok_ref])) if ok_ref.any() else 0.0,
                 float(np.std(r_est[near])) if near.any() else 0.0)
    if spread < LEAST_RATE_SPREAD:
        raise AlignmentError(f'nothing to align on: the angular rate varies by '
                             f'{spread:.3g} rad/s (std); a stream at rest has no time '
                             f'structure (at least {LEAST_RATE_SPREAD:g} needed)')

    def correlation(offset):
        at = grid + offset
        ok = ok_ref & _valid(at, t_est, step_est)
        if ok.sum() < 10:
            return -1.0
        return _pearson(a[ok], np.interp(at[ok], t_est, r_est))

    # every grid step at once (FFT), on EST taken at the grid instants themselves
    lags = np.arange(-int(max_offset * grid_hz), int(max_offset * grid_hz) + 1)
    ext = lo + (lags[0] + np.arange(len(grid) + len(lags) - 1)) / grid_hz
    b = np.interp(ext, t_est, r_est)
    curve = _sliding_pearson(a, b, len(lags))
    best = int(np.argmax(curve))
    if best in (0, len(lags) - 1):
        raise AlignmentError(f'the correlation peaks at the edge of the window '
                             f'(+-{max_offset:g} s): the offset may lie beyond it (raise '
                             '--max-offset)')
    # refined between the neighbours of the best, on the continuous offset
    left, right = (lags[best] - 1) / grid_hz, (lags[best] + 1) / grid_hz
    x1, x2 = right - _GOLDEN * (right - left), left + _GOLDEN * (right - left)
    f1, f2 = correlation(x1), correlation(x2)
    while right - left > OFFSET_TOL:
        if f1 > f2:
            right, x2, f2 = x2, x1, f1
            x1 = right - _GOLDEN * (right - left)
            f1 = correlation(x1)
        else:
            left, x1, f1 = x1, x2, f2
            x2 = left + _GOLDEN * (right - left)
            f2 = correlation(x2)
    offset = (left + right) / 2.0
    peak = correlation(offset)
    if peak < LEAST_CORRELATION:
        raise AlignmentError(f'no clear correlation peak: the best is {peak:.2f} at '
                             f'{offset:+.4f} s (at least {LEAST_CORRELATION:g} needed); the '
                             'streams may not record one motion')
    return Offset(offset, peak, grid_hz, lags / grid_hz, curve)


def _sliding_pearson(a, b, count):
    """Return the Pearson correlation of a (n,) with b[k:k + n] for k < count, by FFT."""
    n = len(a)
    a = a - a.mean()
    size = 1 << int(math.ceil(math.log2(len(b) + n)))
    cross = np.fft.irfft(np.fft.rfft(b, size) * np.conj(np.fft.rfft(a, size)), size)[:count]
    c1 = np.concatenate([[0.0], np.cumsum(b)])
    c2 = np.concatenate([[0.0], np.cumsum(b * b)])
    k = np.arange(count)
    s1 = c1[k + n] - c1[k]
    s2 = c2[k + n] - c2[k]
    var_b = np.maximum(s2 - s1 * s1 / n, 0.0)
    den = np.sqrt(float(np.dot(a, a)) * var_b)
    return np.where(den > 0.0, cross / np.where(den > 0.0, den, 1.0), -1.0)


def clock_drift(ref, est, max_offset=1.0, windows=DRIFT_WINDOWS):
    """
    Return (offset at the overlap's middle (s), drift (ppm), [(time, Offset)] used).

    The overlap (REF's clock) in ``windows`` equal parts; the offset of each part with
    motion to align on (time_offset; parts at rest are left out), and the line through
    them by least squares: its slope is the drift (positive when EST runs fast),
    its value at the middle the offset. AlignmentError unless parts a third of
    the overlap apart give one.
    """
    t0 = max(ref[0][0], est[0][0]) + max_offset
    t1 = min(ref[0][-1], est[0][-1]) - max_offset
    if not t1 > t0:
        raise AlignmentError('the streams do not overlap in time')
    edges = np.linspace(t0, t1, windows + 1)
    found, reasons = [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        try:
            found.append(((lo + hi) / 2.0, time_offset(ref, est, max_offset, (lo, hi))))
        except AlignmentError as exc:
            reasons.append(str(exc))
    if len(found) < 2 or found[-1][0] - found[0][0] < (t1 - t0) / 3.0:
        raise AlignmentError(f'the drift needs offsets across a third of the overlap; '
                             f'{len(found)} of {windows} parts gave one'
                             + (f' ({reasons[0]})' if reasons else ''))
    times = np.array([t for t, _ in found])
    offsets = np.array([o.offset_s for _, o in found])
    slope, intercept = np.polyfit(times - (t0 + t1) / 2.0, offsets, 1)
    return float(intercept), float(slope * 1e6), found


def rotation_vectors(a, b):
    """Return the rotation vectors (N, 3) of a* b for unit quaternions a, b (N, 4)."""
    return core.rates_between(a, b, np.ones(len(a)))


def body_rotation(q_est, q_ref, stamps_s):
    """
    Return R (4,) with q_ref ~ L q_est R for some L, from relative rotations (see module).

    AlignmentError where the relative rotations turn about one axis only.
    """
    t = np.asarray(stamps_s, dtype=np.float64)
    j = np.searchsorted(t, t + RELATIVE_S)
    keep = j < len(t)
    i, j = np.flatnonzero(keep), j[keep]
    if len(i) < 3:
        raise AlignmentError(f'too short for the body rotation: pairs {RELATIVE_S:g} s apart '
                             'are needed')
    v_est = rotation_vectors(q_est[i], q_est[j])
    v_ref = rotation_vectors(q_ref[i], q_ref[j])
    # Wahba: C maximizing sum v_ref^T C v_est; v_ref = rotate(R*, v_est)
    b = v_ref.T @ v_est
    u, s, vt = np.linalg.svd(b)
    if not s[1] >= LEAST_SPREAD * s[0]:
        raise AlignmentError(
            f'the body rotation is not determined: the streams turned about one axis only '
            f'(the relative rotations spread {s[1] / s[0] if s[0] else 0.0:.3f} off it; '
            f'{LEAST_SPREAD:g} needed)')
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    c = u @ np.diag([1.0, 1.0, d]) @ vt               # the matrix of R*
    return core.from_matrix(c.T)


def base_rotation(q_est, q_ref, heading_only=False):
    """Return L (4,) with q_ref ~ L q_est: the mean of q_ref q_est*, or its twist about z."""
    e = core.multiply(q_ref, core.conjugate(q_est))
    if not heading_only:
        return core.mean(e)
    sign = np.where(e[:, 0] < 0.0, -1.0, 1.0)
    psi = 2.0 * np.arctan2(sign * e[:, 3], sign * e[:, 0])
    centre = math.atan2(float(np.sin(psi).mean()), float(np.cos(psi).mean()))
    angle = centre + float(np.angle(np.exp(1j * (psi - centre))).mean())
    return core.from_axis_angle([0.0, 0.0, 1.0], angle)


def frame_rotations(q_est, q_ref, stamps_s, body=True, base=True, heading_only=False,
                    rounds=3):
    """
    Return (L, R) (4,) each with q_ref ~ L q_est R (identity where not asked for).

    R first (relative rotations), then L given R; with both, ``rounds`` alternations of
    R as the mean of (L q_est)* q_ref and L given R refine them.
    """
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    r = body_rotation(q_est, q_ref, stamps_s) if body else identity
    left = identity
    if base:
        left = base_rotation(core.multiply(q_est, r), q_ref, heading_only)
    if body and base:
        for _ in range(rounds):
            r = core.mean(core.multiply(core.conjugate(core.multiply(left, q_est)), q_ref))
            left = base_rotation(core.multiply(q_est, r), q_ref, heading_only)
    elif body:
        r = core.mean(core.multiply(core.conjugate(q_est), q_ref))
    return left, r
