"""
An accelerometer's offset, scales and misalignment from rests in several orientations.

At rest an accelerometer reads the specific force of gravity alone, of norm g whatever the
orientation; a real one reads ``a = M^-1 f + o`` (o its offset, M^-1 its scales and axis
misalignment). The calibration ``f = M (a - o)`` makes every rest read g: the rests' mean
readings lie on an ellipsoid, fitted as the magnetometer's is (``_ellipsoid``) with the
norm known (standard gravity, or ``gravity``). The rests are found as the fused filter
finds them (VQF's rest detection with the ``fusion_rest_*`` parameters: gyro and
accelerometer within their thresholds of a 0.2 s low-pass for ``fusion_rest_time``), one
mean reading per stretch at rest; stretches whose readings point within
DISTINCT_ANGLE of one another are one pose. Six distinct poses determine offset and scales
(``diagonal``, 6 unknowns: the classic six-position calibration); nine or more also the
misalignment (``full``, a symmetric M, 9 unknowns).
"""

import math
from typing import NamedTuple

import numpy as np

from ._ellipsoid import fit_ellipsoid

DISTINCT_ANGLE = math.radians(10.0)
LEAST_POSES = 6
FULL_POSES = 9


class Rest(NamedTuple):
    """One stretch at rest: its first and last sample, and the mean reading (3,)."""

    first: int
    last: int
    mean: np.ndarray


class AccelerometerFit(NamedTuple):
    """The calibration ``f = matrix (a - offset)``: see the module docstring."""

    offset: np.ndarray
    matrix: np.ndarray
    poses: np.ndarray           # (k, 3) the mean reading of each distinct pose
    rests: int                  # the distinct poses
    fit: str                    # 'diagonal' or 'full'
    residual_rms: float         # of |f| - gravity over the poses (m/s^2)


class TooFewRests(ValueError):
    """Fewer distinct rests than a fit needs (``count`` found)."""

    def __init__(self, count, message):
        super().__init__(message)
        self.count = count


def find_rests(gyro, acc, rate, params):
    """
    Return the stretches at rest (Rest) of gyro (N, 3) rad/s and acc (N, 3) m/s^2.

    rate: Hz; params: VQF's parameters (quat_tools.fusion.Fusion(settings).params): the
    rest detection of the fused filter, sample by sample.
    """
    import vqf                                   # the fusion extra
    gyro = np.ascontiguousarray(gyro, dtype=np.float64)
    acc = np.ascontiguousarray(acc, dtype=np.float64)
    f = vqf.VQF(1.0 / rate, **params)
    rest = np.asarray(f.updateBatch(gyro, acc)['restDetected'], dtype=bool)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], rest.view(np.int8), [0]])))
    return [Rest(int(a), int(b) - 1, acc[a:b].mean(axis=0))
            for a, b in zip(edges[::2], edges[1::2])]


def distinct_poses(rests):
    """Return the mean readings (k, 3) of the distinct poses among rests (by direction)."""
    poses, weights = [], []
    for r in rests:
        n = r.last - r.first + 1
        u = r.mean / np.linalg.norm(r.mean)
        for k, p in enumerate(poses):
            if np.dot(u, p / np.linalg.norm(p)) >= math.cos(DISTINCT_ANGLE):
                poses[k] = (p * weights[k] + r.mean * n) / (weights[k] + n)
                weights[k] += n
                break
        else:
            poses.append(r.mean.copy())
            weights.append(n)
    return np.array(poses).reshape(-1, 3)


def fit_accelerometer(poses, gravity):
    """
    Return the AccelerometerFit of distinct poses (k, 3): each calibrated to |f| = gravity.

    diagonal with 6 to 8 poses, full with 9 or more; TooFewRests below 6.
    """
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    k = len(poses)
    if k < LEAST_POSES:
        raise TooFewRests(k, f'{k} distinct rests found; a calibration needs '
                          f'{LEAST_POSES} (offset and scales) or {FULL_POSES} (and the '
                          'misalignment): hold the IMU still with each axis up and down')
    fit = 'full' if k >= FULL_POSES else 'diagonal'
    e = fit_ellipsoid(poses, fit, norm=gravity, check_coverage=False)
    return AccelerometerFit(e.offset, e.matrix, poses, k, fit, e.residual_rms)
