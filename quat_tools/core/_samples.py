"""
One sample as the tracker takes it: conversion to Python floats, validation, normalization.

Each rule exists here once, in its per-sample form (tuples of floats) beside its row form
(arrays of components, ``_row_norms``, ``_unit_rows``), with the same operations in both,
so that a quaternion gives the same bits one at a time and in a batch.
"""

import math

import numpy as np

from ._algebra import _repr, _shown, as_quaternion, components
from ._errors import InvalidInputError, InvalidQuaternionError
from ._kernels import rotate_vector

_F64 = np.dtype(np.float64)


def _as_floats(value, size, what, error):
    """
    Return value as a tuple of `size` Python floats (as _floats), the common kinds first.

    An ndarray row of float64 and a list or tuple of floats or numpy float64 scalars (what
    ``for q in array:`` gives) take a few hundred nanoseconds; everything else goes
    through _floats and its checks, with its errors.
    """
    kind = type(value)
    if kind is np.ndarray:
        if (value.dtype is _F64 or value.dtype == _F64) and value.shape == (size,):
            return tuple(value.tolist())
    elif (kind is tuple or kind is list) and len(value) == size:
        # written out for the two sizes the tracker takes (a loop costs twice as much)
        if size == 4:
            a, b, c, d = value
            first = type(a)
            if type(b) is first and type(c) is first and type(d) is first:
                if first is float:
                    return (a, b, c, d)
                if first is _NP_FLOAT:
                    return (float(a), float(b), float(c), float(d))
        elif size == 3:
            a, b, c = value
            first = type(a)
            if type(b) is first and type(c) is first:
                if first is float:
                    return (a, b, c)
                if first is _NP_FLOAT:
                    return (float(a), float(b), float(c))
    return _floats(value, size, what, error)


_NP_FLOAT = np.float64


def _floats(value, size, what, error):
    """Return value as a tuple of `size` Python floats, or raise `error`."""
    if type(value) is np.ndarray:
        if value.shape != (size,):
            raise error(f'{what}: expected shape ({size},), got {value.shape}', 'wrong_shape')
        if value.dtype == np.float64:
            return tuple(value.tolist())
        if value.dtype.kind not in 'iuf':
            raise error(f'{what} is not real numbers: dtype {value.dtype}', 'not_numeric')
        value = value.tolist()
    try:
        out = tuple(map(float, value))
    except OverflowError:                      # a Python int beyond the float64 range
        raise error(f'{what} holds a number beyond the float64 range: '
                    f'{_shown(list(value))}', 'overflow') from None
    except (TypeError, ValueError) as exc:
        raise error(f'{what} is not numeric: {exc}', 'not_numeric') from None
    if len(out) != size:
        raise error(f'{what}: expected shape ({size},), got ({len(out)},)', 'wrong_shape')
    if any(isinstance(c, (str, bytes)) for c in value):
        raise error(f'{what} is not numeric: {list(value)}', 'not_numeric')
    return out


# Within this range of |q|^2 the norm is sqrt(w^2 + x^2 + y^2 + z^2), the same operations
# in the per-sample and the batch paths (so both normalize bit for bit alike); outside it,
# where the squares would overflow or lose digits, both divide by the largest |component|
# first (_unit_scaled, one row at a time in Python floats in both paths).
_SQUARES = _LOW, _HIGH = (1e-200, 1e200)


# a product of a unit attitude and an increment whose squares sum to within this range is
# normalized as it is: its components' squares neither overflow nor lose digits that
# matter (every increment _checked passes is well inside)
_PRODUCT = _PRODUCT_LOW, _PRODUCT_HIGH = (1e-280, 1e280)


# below this dt (s) and |omega|^2 < _SQUARES[1], |omega| dt / 2 cannot overflow
_LONGEST_DT = 1e100


_sqrt, _sin, _cos = math.sqrt, math.sin, math.cos


def _vector(v, what):
    """Return v as (x, y, z) Python floats, all finite, or raise InvalidInputError."""
    if type(v) is tuple and len(v) == 3 and type(v[0]) is float and type(v[1]) is float \
            and type(v[2]) is float:
        x, y, z = v
    else:
        x, y, z = _as_floats(v, 3, what, InvalidInputError)
    # 0 * c is 0 for every finite c and NaN for NaN and +-inf
    if x * 0.0 + y * 0.0 + z * 0.0 != 0.0:
        raise InvalidInputError(f'{what} has non-finite entries: {[x, y, z]}', 'non_finite')
    return x, y, z


def rotate_floats(q, vec):
    """
    Return q (0, vec) q* (MATH 2.6.3) for a unit q and a finite vec, tuples of floats.

    Where an intermediate overflows, the direction is rotated and scaled back; raises
    InvalidInputError (``overflow``) when the rotated vector itself is not a float64.
    """
    out = rotate_vector(q, vec)
    if out[0] * 0.0 + out[1] * 0.0 + out[2] * 0.0 != 0.0:
        scale = max(map(abs, vec))
        out = tuple(c * scale for c in rotate_vector(q, [c / scale for c in vec]))
        if not all(map(math.isfinite, out)):
            raise InvalidInputError(f'the rotated vector overflows float64: {list(vec)}',
                                    'overflow')
    return out


def _dt(dt):
    """Return a time step as a float, or raise InvalidInputError (``bad_dt``)."""
    if type(dt) is not float:
        try:
            if isinstance(dt, (str, bytes)):
                raise TypeError(dt)
            dt = float(dt)
        except OverflowError:
            raise InvalidInputError(f'dt is beyond the float64 range: {_repr(dt)}',
                                    'overflow') from None
        except (TypeError, ValueError):
            raise InvalidInputError(f'dt is not a number: {dt!r}', 'bad_dt') from None
    return dt


def _out_of_tolerance(n, what, tol):
    return InvalidQuaternionError(
        f'{what} has norm {n:.6g}, off unit by more than the tolerance {tol:g}',
        'norm_out_of_tolerance')


def _unit_scaled(c, what, tol):
    """
    Return (direction, m, |q|) of a quaternion whose squares under- or overflow.

    The direction is the components divided by the largest |component| (so any finite
    nonzero quaternion has one, subnormal and near the float64 maximum alike; its squares
    sum to between 1 and 4), m its length: direction / m is the unit quaternion. |q| may
    be inf (the norm itself not a float64: then out of any tolerance) or 0 (likewise).
    """
    if not all(map(math.isfinite, c)):
        raise InvalidQuaternionError(f'{what} is a non-finite quaternion: {list(c)}',
                                     'non_finite')
    s = max(map(abs, c))
    if s == 0.0:
        raise InvalidQuaternionError(f'{what} is a zero quaternion: {list(c)}', 'zero_norm')
    u = (c[0] / s, c[1] / s, c[2] / s, c[3] / s)
    m = _sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2] + u[3] * u[3])
    n = s * m
    if tol is not None and not abs(n - 1.0) <= tol:
        raise _out_of_tolerance(n, what, tol)
    return u, m, n


def _checked(q, what, tol, assume_unit=False):
    """
    Validate an input quaternion; return 4 floats of its direction, not yet unit.

    In the common case that is q itself (its squares sum to within _SQUARES); else the
    components divided by the largest |component| (see _unit_scaled). Either way
    ``_normalized`` of the result is the unit quaternion, computed by the same
    operations as the batch paths (``_row_norms``). Raises InvalidQuaternionError
    (with ``reason``) for what is not a nonzero finite quaternion within tol.

    assume_unit: q is taken as it is (only made a tuple of floats), for a caller that
    validated it first (AttitudeTracker.unit_quaternion).
    """
    if assume_unit:
        return q if type(q) is tuple else _as_floats(q, 4, what, InvalidQuaternionError)
    if type(q) is not tuple or len(q) != 4 or type(q[0]) is not float:
        q = _as_floats(q, 4, what, InvalidQuaternionError)
    w, x, y, z = q
    try:
        n2 = w * w + x * x + y * y + z * z    # the common case: 4 floats, no conversion
    except (TypeError, OverflowError):         # not numbers or not floats: _floats says why
        n2 = None
    if type(n2) is not float:
        q = w, x, y, z = _floats(q, 4, what, InvalidQuaternionError)
        n2 = w * w + x * x + y * y + z * z
    if _LOW < n2 < _HIGH:
        if tol is not None and abs(_sqrt(n2) - 1.0) > tol:
            raise _out_of_tolerance(_sqrt(n2), what, tol)
        return q
    return _unit_scaled((w, x, y, z), what, tol)[0]


def _normalized(q):
    """Return q / |q| for 4 floats whose squares sum to within _SQUARES."""
    w, x, y, z = q
    n = _sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


def _unit(q, what, tol):
    """Validate and normalize an input quaternion; a tuple of 4 floats."""
    return _normalized(_checked(q, what, tol))


def _row_norms(qs, what):
    """
    Return (components, divisors, norms) of rows of quaternions, as _unit computes them.

    components / divisors are the unit rows; norms the |q| that tolerances are held to.
    Rows whose squares under- or overflow (or that are not finite or zero) are taken one
    by one as _unit_scaled takes them: their components are replaced by the scaled ones.
    """
    qs = as_quaternion(qs, what)
    if qs.ndim != 2:
        raise InvalidQuaternionError(f'{what}: expected shape (N, 4), got {qs.shape}',
                                     'wrong_shape')
    c = components(qs)
    w, x, y, z = c
    with np.errstate(over='ignore', under='ignore', invalid='ignore'):
        n2 = w * w + x * x + y * y + z * z
    plain = (n2 > _SQUARES[0]) & (n2 < _SQUARES[1])
    n = np.sqrt(n2, out=n2)
    if plain.all():
        return c, n, n
    divisor, norms = n.copy(), n.copy()
    for k in np.flatnonzero(~plain).tolist():
        row = (float(w[k]), float(x[k]), float(y[k]), float(z[k]))
        try:
            direction, divisor[k], norms[k] = _unit_scaled(row, what, None)
        except InvalidQuaternionError:
            norms[k] = math.nan if not all(map(math.isfinite, row)) else 0.0
            continue
        for comp, value in zip(c, direction):
            comp[k] = value
    return c, divisor, norms


def _acceptable(n, tol):
    """Which norms n (from _row_norms) _unit accepts: finite inputs, nonzero, within tol."""
    good = (n > 0.0) & ~np.isnan(n)
    if tol is not None:
        good &= np.abs(n - 1.0) <= tol
    return good


def _unit_rows(qs, what, tol, trusted=False):
    """
    Validate and normalize rows of quaternions as _unit does each; components (4 arrays).

    Raises InvalidQuaternionError for the first bad row (its index in the message); rows
    marked trusted are only checked for a usable norm, not against tol.
    """
    (w, x, y, z), divisor = _checked_rows(qs, what, tol, trusted)
    return w / divisor, x / divisor, y / divisor, z / divisor


def _checked_rows(qs, what, tol, trusted=False):
    """
    Validate rows as _unit_rows does; return (directions (4 arrays), divisors (N,)).

    A direction is what _checked gives for its row (the row itself where its squares are
    plain), the divisor its norm: the rows' form of the per-sample path.
    """
    qs = as_quaternion(qs, what)
    c, divisor, n = _row_norms(qs, what)
    good = _acceptable(n, tol) | (np.asarray(trusted) & _acceptable(n, None))
    if not good.all():
        k = int(np.argmin(good))
        trust = np.broadcast_to(np.asarray(trusted, dtype=bool), n.shape)
        _unit(qs[k], f'{what} row {k}', None if trust[k] else tol)   # raises as it would
    return c, divisor
