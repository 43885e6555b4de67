"""
The overlapping Allan deviation of sensor samples, and the noise parameters read from it.

IEEE Std 952-1997 (Annex C) and NIST SP 1065 (eq. 11): for N samples y_k at a fixed
period tau_0 and the averaging time tau = m tau_0,

    theta_k = tau_0 * sum_{j < k} (y_j - mean(y)),  k = 0..N      (the integrated signal)
    sigma^2(tau) = sum_{k=0}^{N-2m} (theta_{k+2m} - 2 theta_{k+m} + theta_k)^2
                   / (2 tau^2 (N + 1 - 2m)),

the overlapping estimator (allantools' ``oadev`` of frequency data, the same sums). The
mean is removed before the sum, which changes nothing but the rounding: the second
difference removes any constant rate.

The noise terms add up in the Allan variance, each with its slope on a log-log plot:

    sigma^2(tau) = N^2 / tau  +  (2 ln 2 / pi) B^2  +  K^2 tau / 3

white noise N (the slope -1/2 line, read at tau = 1 s: N is its value there; Kalibr's
``noise_density``, unit/s^0.5 = unit/sqrt(Hz)), bias instability B (the flat part; by
IEEE 952 the curve's minimum / 0.664) and the random walk K (the slope +1/2 line, read
at tau = 3 s; Kalibr's ``random_walk``, unit/s^1.5 = unit/s/sqrt(Hz)). ``noise_fit``
fits the three terms to the curve at once (least squares on the variance, relative to
each point's uncertainty, every term >= 0), which reads the two lines where each
dominates; a term with no averaging time where it is at least half the variance is not
determined by the recording and is reported missing, with the range it would need.
"""

import math
from typing import NamedTuple

import numpy as np

# the minimum of a bias-instability (flicker) curve is 0.664 B: sqrt(2 ln 2 / pi)
FLICKER_FLOOR = math.sqrt(2.0 * math.log(2.0) / math.pi)
# the longest averaging time used: a ninth of the recording (IEEE 952's practice: past
# it, too few independent clusters are left)
LONGEST_FRACTION = 1.0 / 9.0
POINTS_PER_DECADE = 10
# a term is read where it makes at least this share of the fitted variance
DOMINANT = 0.5
# the normal quantile of a two-sided 68.3 % interval (one sigma)
_Z = 1.0
_CHUNK = 1 << 20                      # rows of one pass over the integrated signal


class AllanDeviation(NamedTuple):
    """
    An Allan deviation curve per axis.

    ``tau`` (k,) s; ``adev`` (axes, k), in the samples' unit; ``count`` (k,) the second
    differences summed at each tau (N + 1 - 2m); ``low``, ``high`` (axes, k) the one-sigma
    confidence interval of each point (chi-square with the equivalent degrees of freedom
    ``edf`` (k,) of white noise, NIST SP 1065 eq. 49).
    """

    tau: np.ndarray
    adev: np.ndarray
    count: np.ndarray
    edf: np.ndarray
    low: np.ndarray
    high: np.ndarray


def averaging_factors(n, points_per_decade=POINTS_PER_DECADE, longest=LONGEST_FRACTION):
    """
    Return the cluster sizes m (ints, increasing) for n samples: log-spaced from 1 to n / 9.

    ``points_per_decade`` per factor of ten; duplicates (at small m) removed.
    """
    top = int(n * longest)
    if top < 1:
        return np.empty(0, dtype=np.int64)
    count = max(1, int(math.ceil(math.log10(top) * points_per_decade)) + 1)
    m = np.unique(np.round(np.logspace(0.0, math.log10(top), count)).astype(np.int64))
    return m[(m >= 1) & (m <= top)]


def _chi2_quantile(p, dof):
    """Return the p quantile of chi-square(dof) (Wilson and Hilferty's cube, within 1 %)."""
    z = math.sqrt(2.0) * _erfinv(2.0 * p - 1.0)
    h = 2.0 / (9.0 * dof)
    return dof * np.maximum(1.0 - h + z * np.sqrt(h), 0.0) ** 3


def _erfinv(y):
    """Return erfinv(y) by Newton's method on math.erf (|y| < 1)."""
    x = 0.0
    for _ in range(50):
        step = (math.erf(x) - y) / (2.0 / math.sqrt(math.pi) * math.exp(-x * x))
        x -= step
        if abs(step) < 1e-15:
            break
    return x


def white_edf(n, m):
    """Return the equivalent degrees of freedom of an overlapping ADEV, white noise (N, m)."""
    n, m = float(n), np.asarray(m, dtype=np.float64)
    edf = (3.0 * (n - 1.0) / (2.0 * m) - 2.0 * (n - 2.0) / n) * 4.0 * m * m / (
        4.0 * m * m + 5.0)
    return np.maximum(edf, 1.0)


def allan_deviation(samples, rate, m=None):
    """
    Return the overlapping Allan deviation of each column of samples (AllanDeviation).

    Parameters
    ----------
    samples : array_like, shape (N,) or (N, axes)
        Samples at a fixed period 1 / rate (a rate: rad/s, m/s^2, ...), finite.
    rate : float
        The sampling rate, Hz.
    m : array_like of int, optional
        The cluster sizes (tau = m / rate); default ``averaging_factors(N)``. Sizes with
        fewer than one second difference (2m > N) are left out.

    """
    y = np.asarray(samples, dtype=np.float64)
    y = y.reshape(len(y), -1)
    n = len(y)
    if not (math.isfinite(rate) and rate > 0.0):
        raise ValueError(f'the sampling rate must be finite and > 0, got {rate!r}')
    if not np.isfinite(y).all():
        raise ValueError('the samples must be finite')
    m = averaging_factors(n) if m is None else np.asarray(m, dtype=np.int64)
    m = m[(m >= 1) & (2 * m <= n)]
    period = 1.0 / rate
    adev = np.empty((y.shape[1], len(m)))
    for axis in range(y.shape[1]):
        column = y[:, axis]
        theta = np.empty(n + 1)
        theta[0] = 0.0
        np.cumsum(column - column.mean(), out=theta[1:])
        theta *= period
        for j, size in enumerate(m.tolist()):
            adev[axis, j] = _second_differences(theta, size)
    count = n + 1 - 2 * m
    tau = m / rate
    with np.errstate(divide='ignore', invalid='ignore'):
        adev = np.sqrt(adev / (2.0 * count)) / tau
    edf = white_edf(n, m)
    low = adev * np.sqrt(edf / _chi2_quantile(0.5 + 0.6827 / 2, edf))
    high = adev * np.sqrt(edf / _chi2_quantile(0.5 - 0.6827 / 2, edf))
    return AllanDeviation(tau, adev, count, edf, low, high)


def _second_differences(theta, m):
    """Return sum_k (theta[k+2m] - 2 theta[k+m] + theta[k])^2, in cache-sized chunks."""
    total = 0.0
    count = len(theta) - 2 * m
    buffer = np.empty(min(_CHUNK, count))
    for lo in range(0, count, _CHUNK):
        hi = min(count, lo + _CHUNK)
        d = buffer[:hi - lo]
        np.multiply(theta[lo + m:hi + m], -2.0, out=d)
        d += theta[lo + 2 * m:hi + 2 * m]
        d += theta[lo:hi]
        total += float(np.dot(d, d))
    return total


class NoiseFit(NamedTuple):
    """
    The noise terms of one axis (see the module docstring); None where not determined.

    ``noise_density`` N, ``random_walk`` K, ``bias_instability`` B (the curve's minimum
    / 0.664); ``missing``: for each term not determined, why and what would determine it.
    """

    noise_density: float
    random_walk: float
    bias_instability: float
    missing: tuple


def noise_fit(tau, adev, edf):
    """
    Return the NoiseFit of one Allan deviation curve (tau (k,), adev (k,), edf (k,)).

    The variance model ``a / tau + b + c tau`` (a = N^2, b the flat term, c = K^2 / 3)
    by least squares on ``model / adev^2 - 1`` weighted by sqrt(edf), every coefficient
    >= 0 (the 7 subsets of free terms, the best feasible one). N is determined where a /
    tau is at least DOMINANT of the model at some tau, K likewise for c tau; B is the
    curve's minimum / 0.664 where the minimum lies inside the curve (not at its longest
    tau: the curve still falling there).
    """
    tau, adev, edf = (np.asarray(v, dtype=np.float64) for v in (tau, adev, edf))
    keep = np.isfinite(adev) & (adev > 0.0)
    tau, var, w = tau[keep], adev[keep] ** 2, np.sqrt(edf[keep])
    missing = []
    if len(tau) < 3:
        return NoiseFit(None, None, None, (f'the Allan deviation has {len(tau)} points; a '
                                           'fit needs 3: record longer',))
    basis = np.stack([1.0 / tau, np.ones_like(tau), tau], axis=1) / var[:, None] * w[:, None]
    coef = _nonnegative_lstsq(basis, w)
    model = np.stack([coef[0] / tau, np.full_like(tau, coef[1]), coef[2] * tau], axis=1)
    share = model / model.sum(axis=1, keepdims=True)
    n_density = math.sqrt(coef[0]) if (share[:, 0] >= DOMINANT).any() else None
    random_walk = math.sqrt(3.0 * coef[2]) if (share[:, 2] >= DOMINANT).any() else None
    if n_density is None:
        missing.append(f'noise_density: no averaging time where the white noise (slope '
                       f'-1/2) makes half the variance; the shortest here is {tau[0]:.4g} s '
                       '(record at a higher rate)')
    if random_walk is None:
        missing.append(f'random_walk: no averaging time where the random walk (slope +1/2) '
                       f'makes half the variance; the longest here is {tau[-1]:.4g} s, a '
                       f'ninth of the recording (record longer, hours for a MEMS gyro)')
    low = int(np.argmin(adev[keep]))
    bias = None
    if low < len(tau) - 1:
        bias = float(np.sqrt(var[low])) / FLICKER_FLOOR
    else:
        missing.append(f'bias_instability: the curve still falls at its longest averaging '
                       f'time ({tau[-1]:.4g} s): no minimum yet (record longer)')
    return NoiseFit(n_density, random_walk, bias, tuple(missing))


def _nonnegative_lstsq(a, b):
    """Return x >= 0 minimizing |a x - b| for a (k, 3): the best of the 7 free subsets."""
    best, best_cost = np.zeros(a.shape[1]), float(np.dot(b, b))
    for mask in range(1, 1 << a.shape[1]):
        free = [j for j in range(a.shape[1]) if mask >> j & 1]
        sub, *_ = np.linalg.lstsq(a[:, free], b, rcond=None)
        if (sub < 0.0).any():
            continue
        x = np.zeros(a.shape[1])
        x[free] = sub
        r = a @ x - b
        cost = float(np.dot(r, r))
        if cost < best_cost:
            best, best_cost = x, cost
    return best
