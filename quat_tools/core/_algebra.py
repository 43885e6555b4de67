"""Quaternion algebra of MATH 2.6.1 and the Grassmann matrices of MATH 2.6.4."""

import math

import numpy as np

from ._errors import InvalidInputError, InvalidQuaternionError
from ._kernels import hamilton


# Rows per block in the batch loops: the temporaries of one block stay in cache instead
# of page-faulting fresh memory for every intermediate of a large batch (2-3x faster).
_BLOCK = 32768


def as_real(value, name, error):
    """
    Return value as a float64 array, or raise `error` (reason ``not_numeric``).

    Integers and floats are taken; complex numbers are refused (numpy would drop the
    imaginary part with only a warning), and so are booleans, strings and other objects;
    an integer beyond the float64 range is refused with reason ``overflow``.
    """
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise error(f'{name} is not numeric: {exc}', 'not_numeric') from None
    kind = arr.dtype.kind
    if kind in 'iuf':
        return arr.astype(np.float64, copy=False)
    if kind == 'c':
        raise error(f'{name} is complex ({arr.dtype}); only real numbers are taken',
                    'not_numeric')
    if kind == 'O':
        refused = (complex, bool, np.bool_, np.complexfloating, str, bytes)
        if any(v is None or isinstance(v, refused) for v in arr.reshape(-1).tolist()):
            raise error(f'{name} is not a real number: {arr.reshape(-1).tolist()[:4]}',
                        'not_numeric')
        try:
            return arr.astype(np.float64)
        except OverflowError:                  # a Python int beyond the float64 range
            raise error(f'{name} holds a number beyond the float64 range: '
                        f'{_shown(arr.reshape(-1).tolist()[:4])}', 'overflow') from None
        except (TypeError, ValueError) as exc:
            raise error(f'{name} is not numeric: {exc}', 'not_numeric') from None
    raise error(f'{name} is not numeric: dtype {arr.dtype}', 'not_numeric')


def check_frame(frame, name='frame'):
    """Return frame if it is 'body' or 'base', else raise InvalidInputError (bad_frame)."""
    if not (isinstance(frame, str) and frame in ('body', 'base')):
        raise InvalidInputError(f"{name} must be 'body' or 'base', got {frame!r}", 'bad_frame')
    return frame


def check_setting(value, name, low=0.0, high=math.inf, low_open=False):
    """
    Return a numeric setting as a float, or raise InvalidInputError (``bad_tolerance``).

    The value must be a real number (not a bool) in [low, high] ((low, high] with
    low_open); NaN is not.
    """
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_))
    if ok:
        try:
            value = float(value)
        except OverflowError:                  # an int beyond float64
            ok = False
    if not (ok and (low < value if low_open else low <= value) and value <= high):
        span = f"{'(' if low_open else '['}{low:g}, {high:g}]"
        raise InvalidInputError(f'{name} must be a number in {span}, got {_repr(value)}',
                                'bad_tolerance')
    return value


def _huge(v):
    return isinstance(v, int) and v.bit_length() > 64


def _repr(value):
    """Return repr(value) for an error message, an integer too long to print named by size."""
    return f'<an integer of {value.bit_length()} bits>' if _huge(value) else repr(value)


def _shown(values):
    """Return values for an error message, with integers too long to print named by size."""
    return [_repr(v) if _huge(v) else v for v in values]


def as_array(value, tail, name, error):
    """
    Return value as a float64 array whose shape ends in `tail`, or raise `error`.

    Parameters
    ----------
    value : array_like
        The input.
    tail : tuple of int
        The trailing shape required, e.g. (4,) or (3, 3).
    name : str
        What to call the argument in the error message.
    error : type
        The QuatToolsError subclass to raise.

    """
    arr = as_real(value, name, error)
    if arr.ndim < len(tail) or arr.shape[arr.ndim - len(tail):] != tail:
        dims = ', '.join(map(str, tail))
        raise error(f'{name}: expected shape (..., {dims}), got {arr.shape}', 'wrong_shape')
    return arr


def as_quaternion(q, name='quaternion'):
    """
    Return q as a float64 array of shape (..., 4), or raise InvalidQuaternionError.

    Parameters
    ----------
    q : array_like
        Shape (..., 4), scalar-first (w, x, y, z).
    name : str
        What to call the argument in the error message.

    """
    return as_array(q, (4,), name, InvalidQuaternionError)


def _kernels_for(rows):
    """Return the compiled kernels for a batch of rows, or None (see core._backend)."""
    from ._backend import kernels            # (_backend imports nothing of the core)
    return kernels(rows)


def rows_of(a, width):
    """
    Return a as rows, shape (m, width), without changing its memory layout, or None.

    A C-contiguous array or one of two dimensions is a view; any other layout gives
    None (its reshape would be a copy in another layout, and einsum's sums of squares
    round by layout: the callers then take the whole array at once, as before).
    """
    if a.ndim == 2 or a.flags.c_contiguous:
        return a.reshape(-1, width)
    return None


def map_rows(kernel, arrays, width, first=None):
    """
    Return the rows kernel(*components) of row-aligned arrays, computed block by block.

    The blocks of _BLOCK rows keep every temporary of the kernel in cache; each row is
    computed with the same operations as on the whole array, so the result is the same
    bit for bit.

    Parameters
    ----------
    kernel : callable
        Takes one component tuple per array, returns `width` component arrays.
    arrays : sequence of ndarray
        Shape (m, k) each, the same m (broadcast views are fine).
    width : int
        The number of components the kernel returns.
    first : callable, optional
        Gives the components of each block of the first array (a normalization).

    """
    m = len(arrays[0])
    out = np.empty((m, width))
    for lo in range(0, m, _BLOCK):
        block = slice(lo, lo + _BLOCK)
        parts = [components(a[block]) for a in arrays[first is not None:]]
        if first is not None:
            parts.insert(0, first(arrays[0][block]))
        with np.errstate(over='ignore', invalid='ignore', under='ignore'):
            for i, c in enumerate(kernel(*parts)):
                out[block, i] = c
    return out


def components(a):
    """
    Split an array of shape (..., n) into its n components, each contiguous.

    One transposing copy makes every later elementwise operation run on contiguous memory,
    which is about three times faster than on the strided views for large batches.
    """
    return tuple(np.ascontiguousarray(np.moveaxis(a, -1, 0)))


def _where_text(bad):
    """Describe where a batch check failed, for error messages."""
    if bad.ndim == 0:
        return ''
    first = tuple(int(i) for i in np.argwhere(bad)[0])
    return f'{int(bad.sum())} of {bad.size} entries, first at index {first}: '


def norm(q):
    """
    Return the norm |q| = sqrt(w^2 + x^2 + y^2 + z^2) of MATH 2.6.1.

    Parameters
    ----------
    q : array_like
        Shape (..., 4), scalar-first (w, x, y, z).

    Returns
    -------
    ndarray, shape (...); NaN where q has a NaN (elementwise, as numpy)

    Raises
    ------
    InvalidQuaternionError
        ``overflow`` where q is finite but its norm is beyond float64 (``[1e308] * 4``;
        ``normalize`` still finds its direction).

    """
    q = as_quaternion(q)
    n = _safe_norm(q)
    with np.errstate(invalid='ignore'):
        beyond = np.isinf(n) & np.isfinite(q).all(axis=-1)
    if np.any(beyond):
        first = q[beyond][0] if np.ndim(beyond) else q
        raise InvalidQuaternionError(f'the norm overflows float64: {_where_text(beyond)}'
                                     f'{first.tolist()}', 'overflow')
    return n


# Where the sum of squares lies in this range, it neither overflowed nor lost digits to
# underflow, and sqrt of it is the norm; elsewhere the rows are first divided by their
# largest |component| (exactly representable in every case a finite row can be).
_PLAIN_SQUARES = (1e-290, 1e290)


def _scaled(q):
    """
    Return (q / s, s) for arrays (..., n), so that q / s has a plain norm.

    s is the largest |entry| of each row where the squares would under- or overflow, and
    1 elsewhere.
    """
    with np.errstate(over='ignore', under='ignore', invalid='ignore'):
        n2 = np.asarray(np.einsum('...i,...i->...', q, q))
        odd = ~((n2 > _PLAIN_SQUARES[0]) & (n2 < _PLAIN_SQUARES[1]))
    scale = np.ones(n2.shape)
    if not np.any(odd):
        return q, scale
    big = np.max(np.abs(q[odd]), axis=-1)
    usable = (big > 0.0) & np.isfinite(big)
    scale[odd] = np.where(usable, big, 1.0)
    return q / scale[..., None], scale


def _safe_norm(q):
    """Return |q| without spurious overflow or underflow (inf only where |q| is not a float)."""
    u, scale = _scaled(q)
    with np.errstate(over='ignore'):
        return np.sqrt(np.einsum('...i,...i->...', u, u)) * scale


def normalize(q):
    """
    Return q / |q|.

    Parameters
    ----------
    q : array_like
        Shape (..., 4), scalar-first (w, x, y, z).

    Returns
    -------
    ndarray, shape (..., 4), unit norm, same sign as q

    Raises
    ------
    InvalidQuaternionError
        For a wrong shape, and for a zero or non-finite quaternion (no direction to keep).

    Examples
    --------
    >>> from quat_tools import core
    >>> core.normalize([2.0, 0.0, 0.0, 0.0])
    array([1., 0., 0., 0.])
    >>> core.normalize([1e308, 1e308, 1e308, 1e308])       # its norm is no float64
    array([0.5, 0.5, 0.5, 0.5])

    """
    q = as_quaternion(q)
    rows = rows_of(q, 4)
    if rows is None:                          # a layout that has no view as rows
        return _normalized(q, q)
    compiled = _kernels_for(len(rows))
    if compiled is not None:                  # the same operations, one loop
        out = np.empty(rows.shape)
        if compiled.unit(compiled.rows_ok(rows), *_PLAIN_SQUARES, out) < 0:
            return out.reshape(q.shape)
    out = np.empty(rows.shape)
    for lo in range(0, len(rows), _BLOCK):    # in cache, row by row as on the whole
        out[lo:lo + _BLOCK] = _normalized(rows[lo:lo + _BLOCK], q)
    return out.reshape(q.shape)


def unit_rows(q):
    """
    Return (rows, first) for map_rows: q's rows and the normalization of each block.

    Bit for bit the components of ``normalize(q).reshape(-1, 4)``, block by block (first
    is None where q's layout has no view as rows: its rows are then normalized at once).
    """
    rows = rows_of(q, 4)
    if rows is None:
        return normalize(q).reshape(-1, 4), None
    return rows, lambda block: _unit_components(block, q)


def _plain_norms(q):
    """Return |q| of rows q where every row's squares are plain (_scaled keeps it), or None."""
    n2 = np.asarray(np.einsum('...i,...i->...', q, q))
    if np.all(n2 > _PLAIN_SQUARES[0]) and np.all(n2 < _PLAIN_SQUARES[1]):
        return np.sqrt(n2)
    return None


def _unit_components(q, whole):
    """Return the components of _normalized(q, whole), bit for bit, for rows q."""
    n = _plain_norms(q)
    if n is not None:                         # _normalized divides such rows by n
        return tuple(np.divide(c, n, out=c) for c in components(q))
    return components(_normalized(q, whole))


def _normalized(q, whole):
    """Return q / |q| for rows q, or raise for the first bad row of `whole` (q's array)."""
    n = _plain_norms(q)
    if n is not None:
        return q / n[..., None]               # what _scaled leaves as it is, at once
    u, _ = _scaled(q)
    n = np.sqrt(np.einsum('...i,...i->...', u, u))
    bad = ~(np.isfinite(n) & (n > 0.0))
    if np.any(bad):
        if whole is not q:                    # the message counts the whole array's rows
            return _normalized(whole, whole)
        worst = q[bad][0] if q.ndim > 1 else q
        what = 'zero' if np.all(worst == 0.0) else 'non-finite'
        raise InvalidQuaternionError(
            f'cannot normalize a {what} quaternion: {_where_text(bad)}{worst.tolist()}',
            'zero_norm' if what == 'zero' else 'non_finite')
    return u / n[..., None]


def conjugate(q):
    """
    Return q* = (w, -x, -y, -z), the quaternion conjugate of MATH 2.6.1.

    Parameters
    ----------
    q : array_like
        Shape (..., 4), scalar-first (w, x, y, z).

    """
    out = np.array(as_quaternion(q), dtype=np.float64, copy=True)
    out[..., 1:] *= -1.0
    return out


def inverse(q):
    """
    Return q^-1 = q* / |q|^2, so that q q^-1 = 1.

    Parameters
    ----------
    q : array_like
        Shape (..., 4), scalar-first (w, x, y, z); nonzero and finite.

    Examples
    --------
    >>> from quat_tools import core
    >>> core.inverse([0.0, 0.0, 0.0, 2.0])
    array([ 0. , -0. , -0. , -0.5])

    """
    q = as_quaternion(q)
    unit = normalize(q)
    u, scale = _scaled(q)
    m = np.sqrt(np.einsum('...i,...i->...', u, u))       # |q| = scale * m
    with np.errstate(over='ignore', under='ignore', divide='ignore'):
        out = conjugate(unit) / scale[..., None] / m[..., None]
    _check_finite(out, 'the inverse', q)
    return out


def _check_finite(out, what, given):
    """Raise InvalidQuaternionError (overflow) where a result of finite input is not finite."""
    bad = ~np.isfinite(out).all(axis=-1)
    if np.any(bad):
        given = np.asarray(given)
        first = given[bad][0] if np.ndim(bad) else given
        raise InvalidQuaternionError(f'{what} overflows float64: {_where_text(bad)}'
                                     f'{first.tolist()}', 'overflow')


def _check_input_finite(q, name):
    bad = ~np.isfinite(q).all(axis=-1)
    if np.any(bad):
        raise InvalidQuaternionError(
            f'{name} has non-finite entries: {_where_text(bad)}'
            f'{q[bad][0].tolist() if q.ndim > 1 else q.tolist()}', 'non_finite')


def multiply(p, q):
    """
    Return the Hamilton product of p and q, MATH 2.6.1 (any quaternions, not only unit).

    For unit quaternions ``R(p q) = R(p) R(q)`` (MATH 2.6.3).

    Parameters
    ----------
    p : array_like
        Shape (..., 4), scalar-first (w, x, y, z); broadcast together.
    q : array_like
        Shape (..., 4), scalar-first (w, x, y, z); broadcast together.

    Returns
    -------
    ndarray, shape (..., 4)

    Examples
    --------
    >>> from quat_tools import core
    >>> core.multiply([0, 1, 0, 0], [0, 0, 1, 0])          # i j = k
    array([0., 0., 0., 1.])

    """
    p, q = as_quaternion(p, 'p'), as_quaternion(q, 'q')
    try:
        p, q = np.broadcast_arrays(p, q)
    except ValueError:
        raise InvalidQuaternionError(f'p and q do not broadcast: shapes {p.shape} and '
                                     f'{q.shape}', 'wrong_shape') from None
    shape = p.shape
    p, q = p.reshape(-1, 4), q.reshape(-1, 4)
    out = np.empty(p.shape)
    with np.errstate(over='ignore', invalid='ignore'):
        for lo in range(0, len(out), _BLOCK):
            block = slice(lo, lo + _BLOCK)
            for i, c in enumerate(hamilton(components(p[block]), components(q[block]))):
                out[block, i] = c
    if not np.isfinite(out).all():
        _check_input_finite(p, 'p')
        _check_input_finite(q, 'q')
        _check_finite(out, 'the product', p)
    return out.reshape(shape)


def left_matrix(p):
    """
    Return the 4x4 matrix A(p) such that ``multiply(p, q) == A(p) @ q``.

    This is the Grassmann-product matrix A of MATH 2.6.4; for a unit p, A^T A = I.

    Parameters
    ----------
    p : array_like
        Shape (..., 4), scalar-first (w, x, y, z).

    Returns
    -------
    ndarray, shape (..., 4, 4)

    """
    w, x, y, z = components(as_quaternion(p, 'p'))
    return _stack_rows(((w, -x, -y, -z), (x, w, -z, y), (y, z, w, -x), (z, -y, x, w)))


def right_matrix(q):
    """
    Return the 4x4 matrix B(q) such that ``multiply(p, q) == B(q) @ p``.

    Parameters
    ----------
    q : array_like
        Shape (..., 4), scalar-first (w, x, y, z).

    Returns
    -------
    ndarray, shape (..., 4, 4)

    """
    w, x, y, z = components(as_quaternion(q, 'q'))
    return _stack_rows(((w, -x, -y, -z), (x, w, z, -y), (y, -z, w, x), (z, y, -x, w)))


def _stack_rows(rows):
    """Stack 4 rows of 4 component arrays into matrices of shape (..., 4, 4)."""
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def canonical(q):
    """
    Return q or -q, whichever has the canonical sign (the same rotation either way).

    The canonical sign: ``w > 0``, or when ``w == 0`` the first nonzero of x, y, z positive.
    Use it for one-off conversions only; streams stay continuous instead (make_continuous).

    Parameters
    ----------
    q : array_like
        Shape (..., 4), scalar-first (w, x, y, z).

    """
    q = as_quaternion(q)
    first = np.argmax(q != 0.0, axis=-1)
    lead = np.take_along_axis(q, first[..., None], axis=-1)
    return np.where(lead < 0.0, -q, q)
