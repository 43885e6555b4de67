"""Quaternion algebra of MATH 2.6.1 and the Grassmann matrices of MATH 2.6.4."""

import numpy as np

from ._errors import InvalidQuaternionError
from ._kernels import hamilton


# Rows per block in the batch loops: the temporaries of one block stay in cache instead
# of page-faulting fresh memory for every intermediate of a large batch (2-3x faster).
_BLOCK = 32768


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
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error(f'{name} is not numeric: {exc}', 'not_numeric') from None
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
    ndarray, shape (...)

    """
    q = as_quaternion(q)
    return np.sqrt(np.einsum('...i,...i->...', q, q))


def _safe_norm(q):
    """Return |q| without overflow or underflow for finite entries (rescales only where needed)."""
    n = np.asarray(np.sqrt(np.einsum('...i,...i->...', q, q)))
    odd = ~(np.isfinite(n) & (n > np.sqrt(np.finfo(np.float64).tiny)))
    if np.any(odd):
        scale = np.max(np.abs(q[odd]), axis=-1)
        with np.errstate(invalid='ignore', divide='ignore'):
            n[odd] = scale * np.sqrt(np.sum((q[odd] / scale[..., None]) ** 2, axis=-1))
    return n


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

    """
    q = as_quaternion(q)
    n = _safe_norm(q)
    bad = ~(np.isfinite(n) & (n > 0.0))
    if np.any(bad):
        worst = q[bad][0] if q.ndim > 1 else q
        what = 'zero' if np.all(worst == 0.0) else 'non-finite'
        raise InvalidQuaternionError(
            f'cannot normalize a {what} quaternion: {_where_text(bad)}{worst.tolist()}',
            'zero_norm' if what == 'zero' else 'non_finite')
    return q / n[..., None]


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

    """
    unit = normalize(q)
    n = _safe_norm(as_quaternion(q))
    return conjugate(unit) / n[..., None]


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

    """
    p, q = np.broadcast_arrays(as_quaternion(p, 'p'), as_quaternion(q, 'q'))
    shape = p.shape
    p, q = p.reshape(-1, 4), q.reshape(-1, 4)
    out = np.empty(p.shape)
    for lo in range(0, len(out), _BLOCK):
        block = slice(lo, lo + _BLOCK)
        for i, c in enumerate(hamilton(components(p[block]), components(q[block]))):
            out[block, i] = c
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
