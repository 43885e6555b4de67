"""
Hard and soft iron: the ellipsoid a sensor's readings of a constant field lie on.

A magnetometer turned through many directions in a constant field reads points on an
ellipsoid, ``m = A^-1 f + b``: b the hard-iron offset (magnets, magnetized steel fixed to
the sensor), A^-1 the soft-iron distortion (iron that bends the field, the sensor's axis
scales and skews), f the field, of constant norm. The calibration ``f = A (m - b)`` is
found by fitting the quadric ``(m - b)^T Q (m - b) = 1`` to the readings by linear least
squares (the algebraic fit of Li and Griffiths, "Least squares ellipsoid specific fitting",
2004, without the ellipsoid constraint, which readings from many directions satisfy),
then ``A = sqrtm(Q)`` scaled as MATLAB's ``magcal`` scales it: det(A) = 1, so that the
corrected field keeps the readings' volume, and ``field_norm`` is the radius of the
sphere the corrected readings lie on (the geometric mean of the ellipsoid's semi-axes).
With ``norm`` given (the accelerometer: gravity), A is instead scaled to that norm.

``fit``: ``sphere`` (A = I, 4 unknowns), ``diagonal`` (axis scales, 6), ``full`` (a
symmetric A: scales and skew, 9; magcal's ``sym``). Whether the readings determine the
fit at all is decided on the corrected readings: their directions must span
NEEDED_COVERAGE of COVERAGE_CELLS equal cells of the sphere (a robot turning on the floor
spans a great circle, about 0.22), and they must lie on the sphere (an RMS of |f| -
field_norm within LARGEST_RESIDUAL of the norm: a sensor that barely turned gives a
cloud, on which an ellipsoid of any small size fits). Else CoverageError, with the
measure and what would pass.
"""

import math
from typing import NamedTuple

import numpy as np

FITS = ('sphere', 'diagonal', 'full')
# the unknowns of each fit, and the least coverage (share of COVERAGE_CELLS directions
# seen) for which readings determine them
UNKNOWNS = {'sphere': 4, 'diagonal': 6, 'full': 9}
NEEDED_COVERAGE = {'sphere': 0.35, 'diagonal': 0.35, 'full': 0.35}
COVERAGE_CELLS = 100
# readings on an ellipsoid: |f| - field_norm of the corrected ones within this share of
# the norm (RMS); a cloud (a sensor that barely turned) or a disturbed field is not one
LARGEST_RESIDUAL = 0.1


class EllipsoidFit(NamedTuple):
    """
    A fitted calibration ``f = matrix (m - offset)``, and how well it fits.

    ``offset`` (3,), ``matrix`` (3, 3) symmetric positive definite, ``field_norm`` the
    norm of the corrected readings, ``residual_rms`` the RMS of |f| - field_norm over the
    readings, ``coverage`` the share of directions seen, ``fit`` its kind, ``count`` the
    readings used.
    """

    offset: np.ndarray
    matrix: np.ndarray
    field_norm: float
    residual_rms: float
    coverage: float
    fit: str
    count: int


class CoverageError(ValueError):
    """Readings that do not span enough directions to determine the fit (the evidence)."""


def cells(count=COVERAGE_CELLS):
    """Return count nearly equal-area directions (a Fibonacci lattice), (count, 3)."""
    k = np.arange(count) + 0.5
    z = 1.0 - 2.0 * k / count
    phi = math.pi * (1.0 + math.sqrt(5.0)) * k
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def coverage(points, centre=None):
    """
    Return the share of COVERAGE_CELLS directions that points (N, 3) span about centre.

    Each point's direction from the centre (default: the middle of their bounding box)
    falls in the cell of its nearest lattice direction; the share of cells hit.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if not len(p):
        return 0.0
    if centre is None:
        centre = (p.min(axis=0) + p.max(axis=0)) / 2.0
    d = p - centre
    norms = np.linalg.norm(d, axis=1)
    d = d[norms > 0.0] / norms[norms > 0.0, None]
    lattice = cells()
    hit = np.zeros(len(lattice), dtype=bool)
    for lo in range(0, len(d), 1 << 16):
        hit[np.argmax(d[lo:lo + (1 << 16)] @ lattice.T, axis=1)] = True
    return float(hit.mean())


def _check_coverage(share, fit, what):
    if share < NEEDED_COVERAGE[fit]:
        raise CoverageError(
            f'the {what} span {share:.2f} of the directions ({COVERAGE_CELLS} cells); a '
            f'{fit} fit needs {NEEDED_COVERAGE[fit]:.2f}: turn the sensor through more '
            'directions (upside down, on each side), not only about one axis')


def fit_ellipsoid(points, fit='full', norm=None, check_coverage=True):
    """
    Return the EllipsoidFit of readings points (N, 3) (see the module docstring).

    fit: one of FITS. norm: the known norm of the corrected readings (None: det(A) = 1,
    MATLAB's convention). Raises CoverageError when the readings span fewer directions
    than NEEDED_COVERAGE[fit] (with check_coverage), ValueError when there are fewer
    readings than unknowns or the fit is not an ellipsoid.
    """
    if fit not in FITS:
        raise ValueError(f'fit must be one of {list(FITS)}, got {fit!r}')
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(p) < UNKNOWNS[fit]:
        raise ValueError(f'a {fit} fit needs {UNKNOWNS[fit]} readings at least, got {len(p)}')
    if not np.isfinite(p).all():
        raise ValueError('the readings must be finite')
    # scaled about their middle for the conditioning of the least squares
    centre = (p.min(axis=0) + p.max(axis=0)) / 2.0
    scale = float(np.abs(p - centre).max()) or 1.0
    q = (p - centre) / scale
    if check_coverage:                      # a ring (one axis turned) first: no quadric
        _check_coverage(coverage(q, np.zeros(3)), fit, 'readings')
    x, y, z = q[:, 0], q[:, 1], q[:, 2]
    one = np.ones_like(x)
    if fit == 'sphere':
        # x^2 + y^2 + z^2 = 2 b.m + c
        design = np.stack([2 * x, 2 * y, 2 * z, one], axis=1)
        sol, *_ = np.linalg.lstsq(design, x * x + y * y + z * z, rcond=None)
        b = sol[:3]
        radius2 = sol[3] + b @ b
        if not radius2 > 0.0:
            raise ValueError('the readings fit no sphere')
        shape = np.eye(3) / radius2
    else:
        # a x^2 + b y^2 + c z^2 (+ 2 f yz + 2 g xz + 2 h xy) + 2 p x + 2 q y + 2 r z = 1
        columns = [x * x, y * y, z * z]
        if fit == 'full':
            columns += [2 * y * z, 2 * x * z, 2 * x * y]
        columns += [2 * x, 2 * y, 2 * z]
        sol, *_ = np.linalg.lstsq(np.stack(columns, axis=1), one, rcond=None)
        a, bb, c = sol[:3]
        f, g, h = sol[3:6] if fit == 'full' else (0.0, 0.0, 0.0)
        u = sol[-3:]
        m = np.array([[a, h, g], [h, bb, f], [g, f, c]])
        try:
            b = -np.linalg.solve(m, u)
        except np.linalg.LinAlgError:
            raise ValueError('the readings fit no ellipsoid (singular quadric)') from None
        s = 1.0 + b @ m @ b
        shape = m / s
    values, vectors = np.linalg.eigh((shape + shape.T) / 2.0)
    if not (values > 0.0).all():
        raise CoverageError(f'the readings lie on no ellipsoid (the quadric fitted has '
                            f'eigenvalues {np.round(values, 6).tolist()}, not all > 0): the '
                            'sensor barely turned, or turned about one axis only')
    root = (vectors * np.sqrt(values)) @ vectors.T       # |root (m - b)| = 1 on it
    offset = centre + scale * b
    root = root / scale
    if norm is None:
        field_norm = float(np.prod(values) ** (-1.0 / 6.0)) * scale
        matrix = root * field_norm
    else:
        field_norm = float(norm)
        matrix = root * field_norm
    corrected = (p - offset) @ matrix.T
    share = coverage(corrected, np.zeros(3))
    if check_coverage:
        _check_coverage(share, fit, 'corrected readings')
    rms = float(np.sqrt(np.mean((np.linalg.norm(corrected, axis=1) - field_norm) ** 2)))
    if check_coverage and not rms <= LARGEST_RESIDUAL * field_norm:
        raise CoverageError(
            f'the readings lie on no ellipsoid: the corrected norm varies by '
            f'{rms / field_norm:.1%} RMS of its mean (a fit needs at most '
            f'{LARGEST_RESIDUAL:.0%}): the sensor barely turned, or the field was disturbed')
    return EllipsoidFit(offset, matrix, field_norm, rms, share, fit, len(p))
