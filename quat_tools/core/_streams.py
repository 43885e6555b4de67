"""
Quaternion streams: sign continuity and the composition of increments.

MATH 2.6.1 (q and -q are one rotation: a stream keeps its sign continuous) and MATH 2.6.3
(right-multiply for body-frame increments, left-multiply for base-frame ones). The
multi-turn angles are in ``_rpy``.
"""

import math

import numpy as np

from ._algebra import _BLOCK, _where_text, as_quaternion, check_frame, components, normalize
from ._backend import kernels
from ._errors import InvalidQuaternionError
from ._kernels import hamilton

IDENTITY = (1.0, 0.0, 0.0, 0.0)


def _reject_bad_rows(a, name, error, zero=False):
    """
    Raise `error` naming the first row of a stream that is not finite (or zero, if zero).

    A stream function decides every row from the row before: one NaN row would corrupt
    all that follows, so the whole call is refused, with the row's index.
    """
    if a.size == 0:
        return
    rows = a.reshape(len(a), -1)
    bad = ~np.isfinite(rows).all(axis=1)
    if zero:
        bad |= ~(rows != 0.0).any(axis=1)
    if bad.any():
        k = int(np.argmax(bad))
        kind = 'non-finite' if not np.isfinite(rows[k]).all() else 'zero'
        raise error(f'{name}: row {k} is {kind}: {rows[k].tolist()} '
                    f'({_where_text(bad)}the stream is refused whole)',
                    'non_finite' if kind == 'non-finite' else 'zero_norm')


def make_continuous(qs, previous=None):
    """
    Return each row of qs or its negative, so that consecutive rows agree in sign.

    q and -q are the same rotation; a continuous stream keeps ``dot(q_k, q_{k-1}) >= 0``
    instead of forcing w >= 0 (which flips the sign at 180 degrees). A row at a tie
    (``|dot| <= TIE``, a step of 180 degrees) is kept as given.

    Parameters
    ----------
    qs : array_like
        Shape (N, 4), scalar-first (w, x, y, z), nonzero rows of any norm (the signs are
        decided on their directions).
    previous : array_like
        Shape (4,), optional; the last output before qs, that row 0 must agree with.

    Returns
    -------
    ndarray, shape (N, 4), a new array (qs is not modified): each row as given or negated

    Examples
    --------
    >>> from quat_tools import core
    >>> core.make_continuous([[1.0, 0.0, 0.0, 0.0], [-0.9, 0.1, 0.0, 0.0]])
    array([[ 1. ,  0. ,  0. ,  0. ],
           [ 0.9, -0.1, -0. , -0. ]])

    """
    qs = as_quaternion(qs, 'qs')
    if qs.ndim != 2:
        raise InvalidQuaternionError(f'qs: expected shape (N, 4), got {qs.shape}',
                                     'wrong_shape')
    if previous is not None:
        previous = as_quaternion(previous, 'previous')
        if previous.shape != (4,):
            raise InvalidQuaternionError(f'previous: expected shape (4,), got '
                                         f'{previous.shape}', 'wrong_shape')
    qs = np.ascontiguousarray(qs)
    decide = None
    # rows near unit norm are finite and nonzero: the one test of the common case
    if not (_near_unit(qs) and (previous is None or _near_unit(previous))):
        _reject_bad_rows(qs, 'qs', InvalidQuaternionError, zero=True)
        if previous is not None:
            _reject_bad_rows(previous[None], 'previous', InvalidQuaternionError, zero=True)
        # the dots are held to TIE as for unit rows: decided on the directions (of rows of
        # norm 1e-160 every dot was a tie, of 1e160 they overflowed); rows as given
        decide = normalize(qs)
        previous = None if previous is None else normalize(previous)
    if previous is not None:
        previous = tuple(previous.tolist())
    compiled = kernels(len(qs))
    if compiled is not None:                  # the same rule, one loop (_compiled.signs)
        out = np.empty(qs.shape)
        compiled.signs(qs if decide is None else decide, qs,
                       np.array(previous if previous is not None else (0.0,) * 4),
                       previous is not None, TIE, out)
        return out
    return _continuous(qs, previous, decide=decide).reshape(qs.shape)


def _near_unit(q):
    """Return whether every row of q has a squared norm within _NEAR_UNIT of 1 (NaN: not)."""
    with np.errstate(over='ignore', invalid='ignore'):
        off = np.atleast_1d(np.einsum('...i,...i->...', q, q))
        off -= 1.0
        np.abs(off, out=off)
        return bool(np.all(off <= _NEAR_UNIT))


# make_continuous decides on the rows as given where their squared norms are within this
# of 1 (the dots then differ from the directions' by a millionth of TIE at most)
_NEAR_UNIT = 1e-6


# Consecutive outputs at |dot| <= TIE are a step of 180 degrees (to 1e-12): there q and -q
# are equally near the previous output, and the dot's sign is rounding noise. Such a tie
# keeps the candidate as it is (an input as given, a product as computed), never flips,
# so every path that computes the candidate to rounding takes the same sign.
TIE = 1e-12


def _continuous(c, previous=None, scale=None, given=True, decide=None):
    """
    Return a sign-continuous stream (see make_continuous) as rows, ndarray (n, 4).

    Parameters
    ----------
    c : tuple of 4 ndarray, or ndarray
        Shape (n,) each, the components w, x, y, z; or the rows, shape (n, 4).
    previous : tuple of 4 float, optional
        The last output before the stream (as ``decide``, where that is given).
    scale : ndarray, optional
        Shape (n,), a positive factor applied to every row on the way (a normalization).
    given : bool or ndarray of bool
        Shape (n,) or one value: rows that are candidates as given (inputs); the others
        are raw products of a chain (compose), whose candidate carries the sign chosen
        for the row before.
    decide : tuple of 4 ndarray, or ndarray, optional
        The rows whose dots decide the signs, if not c (make_continuous: c's directions).

    """
    # The rule of AttitudeTracker, row by row: a candidate is negated when its dot with
    # the output before it is below -TIE. With d_k = dot(row k, row k-1) as given, that
    # output is row k-1 times its sign s_{k-1}, so s_k = -s_{k-1} if d_k < -TIE and
    # s_{k-1} if d_k > TIE; at a tie, +1 for a row as given and s_{k-1} for a product
    # (its candidate is s_{k-1} times the row). Vectorized as parities of the negative
    # dots counted from the last restart (a tie of a row as given), in blocks of rows
    # that stay in cache; each block carries on from the sign of the row before it.
    rows = isinstance(c, np.ndarray)
    n = len(c) if rows else len(c[0])
    decide = c if decide is None else decide
    products_only = np.ndim(given) == 0 and not given
    out = np.empty((n, 4))
    carry = 1.0                               # the sign of the row before the block
    for lo in range(0, n, _BLOCK):
        hi = min(n, lo + _BLOCK)
        first = max(lo - 1, 0)                # the block with the row before it
        w, x, y, z = components(decide[first:hi]) if rows else (v[first:hi] for v in decide)
        m = hi - lo
        dots = np.empty(m)
        k = 1 - (lo - first)                  # the first row whose row before is in the slice
        dots[k:] = w[1:] * w[:-1]
        dots[k:] += x[1:] * x[:-1]
        dots[k:] += y[1:] * y[:-1]
        dots[k:] += z[1:] * z[:-1]
        if scale is not None:
            dots[k:] *= scale[lo + k:hi] * scale[lo + k - 1:hi - 1]
        if k:                                 # row 0 of the stream
            dots[0] = (w[0] * previous[0] + x[0] * previous[1] + y[0] * previous[2]
                       + z[0] * previous[3]) if previous is not None else 0.0
            if scale is not None:
                dots[0] *= scale[0]
        negatives = np.cumsum(dots < -TIE, dtype=np.int64)
        sign = 1.0 - 2.0 * (negatives & 1)
        restarts = None
        if not products_only:
            given_rows = given if np.ndim(given) == 0 else given[lo:hi]
            restarts = (np.abs(dots) <= TIE) & given_rows
        if k and previous is None and not products_only:
            restarts[0] = True
        if restarts is not None and restarts.any():
            restart = np.maximum.accumulate(np.where(restarts, np.arange(m), -1))
            after = restart >= 0              # the rows from the block's first restart
            before = negatives[np.maximum(restart, 0)]
            sign[after] = 1.0 - 2.0 * ((negatives[after] - before[after]) & 1)
            sign[~after] *= carry
        else:
            sign *= carry
        carry = float(sign[-1])
        if scale is not None:
            sign *= scale[lo:hi]
        block = c[lo:hi] if rows else None
        for j in range(4):                    # written in place: no stack of the columns
            np.multiply(block[:, j] if rows else c[j][lo:hi], sign, out=out[lo:hi, j])
    return out


def _prefix(c, mul, identity=IDENTITY):
    """
    Return the inclusive prefix products of a quaternion sequence under an associative mul.

    The sequence is cut into L lanes of B consecutive elements (L about 8 sqrt(N)); the B
    steps within the lanes run as one loop vectorized across all lanes, the L lane totals
    are prefixed the same way (recursively), and each lane is then multiplied by the total
    of the lanes before it: about 2 N products, in O(sqrt(N)) vector steps.

    Parameters
    ----------
    c : tuple of 4 ndarray
        Shape (n,) each, the components w, x, y, z.
    mul : callable
        ``mul(a, b)`` for component tuples: the product of a followed by b.
    identity : tuple of float
        The identity element of mul, one value per component (pads the last lane).

    """
    n = len(c[0])
    if n <= 1024:
        rows = list(zip(*(x.tolist() for x in c)))
        for i in range(1, n):
            rows[i] = mul(rows[i - 1], rows[i])
        return tuple(np.array(x, dtype=np.float64).reshape(n) for x in zip(*rows))
    lanes = int(8 * math.sqrt(n))
    steps = -(-n // lanes)
    pad = lanes * steps - n
    grid = []
    for x, one in zip(c, identity):
        padded = np.concatenate([x, np.full(pad, one)]) if pad else x
        grid.append(np.ascontiguousarray(padded.reshape(lanes, steps).T))   # (steps, lanes)
    for t in range(1, steps):
        for g, v in zip(grid, mul(tuple(g[t - 1] for g in grid), tuple(g[t] for g in grid))):
            g[t] = v
    totals = _prefix(tuple(g[-1] for g in grid), mul, identity)
    offsets = tuple(tot[:-1] for tot in totals)
    rows = max(1, _BLOCK // lanes)
    for lo in range(0, steps, rows):          # lane 0 has nothing before it
        block = tuple(g[lo:lo + rows, 1:] for g in grid)
        for g, v in zip(block, mul(offsets, block)):
            g[...] = v
    return tuple(g.T.reshape(-1)[:n] for g in grid)


# compose's bound on the increments it takes as they are (see there)
_NORM_PRODUCT = 64.0


def compose(increments, start=None, frame='body'):
    """
    Return the cumulative attitudes of a sequence of incremental rotations (MATH 2.6.3).

    ``frame='body'``: each increment is about the current body frame, ``q_k = q_{k-1} D_k``
    (right-multiply); ``frame='base'``: about the base frame, ``q_k = D_k q_{k-1}``
    (left-multiply). Vectorized with a lane-parallel prefix product, no Python loop over N.

    Parameters
    ----------
    increments : array_like
        Shape (N, 4), scalar-first (w, x, y, z); normalized here.
    start : array_like
        Shape (4,), optional; the attitude before the first increment (default: identity).
    frame : 'body'
        'body' or 'base'.

    Returns
    -------
    ndarray, shape (N, 4), unit norm, sign-continuous, row 0 continuous with start

    Examples
    --------
    >>> import numpy as np
    >>> from quat_tools import core
    >>> quarter = core.from_axis_angle([0, 0, 1], np.pi / 2)
    >>> core.compose([quarter] * 4)[-1].round(12)          # a full turn: -1, not +1
    array([-1.,  0.,  0.,  0.])

    """
    check_frame(frame)
    inc = as_quaternion(increments, 'increments')
    if inc.ndim != 2:
        raise InvalidQuaternionError(f'increments: expected shape (N, 4), got {inc.shape}',
                                     'wrong_shape')
    q0 = IDENTITY if start is None else tuple(normalize(start).tolist())
    if len(q0) != 4:
        raise InvalidQuaternionError(f'start: expected shape (4,), got {np.shape(start)}',
                                     'wrong_shape')
    compiled = kernels(len(inc), sequential=True)
    if compiled is not None:                  # the per-sample rule, one loop (_compiled)
        out = np.empty((len(inc), 4))
        slack = min(0.5, _NORM_PRODUCT / max(len(inc), 1))
        if compiled.compose_chain(compiled.rows_ok(inc), np.array(q0), frame == 'body',
                                  slack, TIE, out) < 0:
            return out
        inc = normalize(inc)                  # (raises for a bad row, as below)
        if compiled.compose_chain(compiled.rows_ok(inc), np.array(q0), frame == 'body',
                                  slack, TIE, out) < 0:
            return out
    c = components(inc)
    with np.errstate(over='ignore'):          # a huge row: normalized below
        n2 = c[0] * c[0] + c[1] * c[1] + c[2] * c[2] + c[3] * c[3]
    # the rows are composed as they are and the products normalized once at the end, so
    # the running product of their norms must stay far inside float64: squared norms
    # within 1 +- slack keep it within e^+-64 (the common case: unit rows to rounding);
    # else every row is normalized first (which rescales huge and tiny rows, and raises
    # for bad ones: NaN, inf and zero rows fail this test too)
    slack = min(0.5, _NORM_PRODUCT / max(len(n2), 1))
    if not np.all((n2 > 1.0 - slack) & (n2 < 1.0 + slack)):
        c = components(normalize(inc))
    # The start is the first element of the sequence: its prefix products are the attitudes.
    c = tuple(np.concatenate([[s], x]) for s, x in zip(q0, c))
    mul = hamilton if frame == 'body' else (lambda a, b: hamilton(b, a))
    prefix = tuple(x[1:] for x in _prefix(c, mul))
    w, x, y, z = prefix
    inv_norm = w * w + x * x + y * y + z * z
    np.sqrt(inv_norm, out=inv_norm)
    np.divide(1.0, inv_norm, out=inv_norm)
    return _continuous(prefix, q0, inv_norm, given=False)
