"""
Streams: sign continuity, composition of increments and multi-turn angles.

MATH 2.6.1 (last point: angles of a tumbling body must run on, not be restricted) and
MATH 2.6.3 (right-multiply for body-frame increments, left-multiply for base-frame ones).
"""

import math

import numpy as np

from ._algebra import _safe_norm, as_quaternion, components, normalize
from ._convert import as_vector
from ._kernels import hamilton

TWO_PI = 2.0 * math.pi
IDENTITY = (1.0, 0.0, 0.0, 0.0)


def wrap_difference(a, b, rint):
    """
    Return ``a - b`` folded into [-pi, pi] (floats with ``round``, arrays with ``np.rint``).

    Both rounding functions round half to even, so the scalar tracker and the vectorized
    functions fold exactly alike.
    """
    d = a - b
    return d - TWO_PI * rint(d / TWO_PI)


def rpy_alternative(roll, pitch, yaw):
    """Return the other RPY triple of the same rotation: (r + pi, pi - p, y + pi)."""
    return roll + math.pi, math.pi - pitch, yaw + math.pi


def rpy_distance(triple, reference, rint):
    """Return the squared distance of an RPY triple from a reference, modulo 2 pi each."""
    return sum(wrap_difference(a, b, rint) ** 2 for a, b in zip(triple, reference))


def make_continuous(qs, previous=None):
    """
    Return each row of qs or its negative, so that consecutive rows agree in sign.

    q and -q are the same rotation; a continuous stream keeps ``dot(q_k, q_{k-1}) >= 0``
    instead of forcing w >= 0 (which flips the sign at 180 degrees).

    Parameters
    ----------
    qs : array_like
        Shape (N, 4), scalar-first (w, x, y, z).
    previous : array_like
        Shape (4,), optional; the last output before qs, that row 0 must agree with.

    Returns
    -------
    ndarray, shape (N, 4), a new array (qs is not modified)

    """
    qs = as_quaternion(qs, 'qs')
    if qs.ndim != 2:
        raise ValueError(f'qs: expected shape (N, 4), got {qs.shape}')
    if len(qs) == 0:
        return qs.copy()
    dots = np.einsum('ij,ij->i', qs[1:], qs[:-1])
    flips = np.empty(len(qs), dtype=bool)
    flips[1:] = dots < 0.0
    flips[0] = previous is not None and float(
        np.dot(qs[0], as_quaternion(previous, 'previous'))) < 0.0
    negate = (np.cumsum(flips) & 1).astype(bool)
    return np.where(negate[:, None], -qs, qs)


def _scan(c, mul):
    """
    Inclusive prefix products of the quaternion sequence c under the associative mul.

    Work-efficient parallel prefix: multiply neighbours pairwise, scan the half-length
    sequence, then fill in the even positions; about 2 N products in 2 log2(N) vector steps.

    c : tuple of 4 arrays of shape (n,), components w, x, y, z
    """
    n = len(c[0])
    if n <= 1:
        return c
    m = n // 2
    pairs = mul(tuple(x[0:2 * m:2] for x in c), tuple(x[1:2 * m:2] for x in c))
    sp = _scan(tuple(np.ascontiguousarray(p) for p in pairs), mul)
    out = tuple(np.empty(n) for _ in range(4))
    rest = mul(tuple(s[:(n - 1) // 2] for s in sp), tuple(x[2::2] for x in c))
    for o, x, s, r in zip(out, c, sp, rest):
        o[0] = x[0]
        o[1:2 * m:2] = s
        o[2::2] = r
    return out


def compose(increments, start=None, frame='body'):
    """
    Return the cumulative attitudes of a sequence of incremental rotations (MATH 2.6.3).

    ``frame='body'``: each increment is about the current body frame, ``q_k = q_{k-1} D_k``
    (right-multiply); ``frame='base'``: about the base frame, ``q_k = D_k q_{k-1}``
    (left-multiply). Vectorized with a parallel prefix product, no Python loop over N.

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

    """
    if frame not in ('body', 'base'):
        raise ValueError(f"frame must be 'body' or 'base', got {frame!r}")
    inc = normalize(increments)
    if inc.ndim != 2:
        raise ValueError(f'increments: expected shape (N, 4), got {inc.shape}')
    q0 = np.array(IDENTITY) if start is None else normalize(start)
    if q0.shape != (4,):
        raise ValueError(f'start: expected shape (4,), got {q0.shape}')
    if len(inc) == 0:
        return np.empty((0, 4))
    if frame == 'body':
        prefix = _scan(components(inc), hamilton)
        total = hamilton(tuple(q0), prefix)
    else:
        prefix = _scan(components(inc), lambda a, b: hamilton(b, a))
        total = hamilton(prefix, tuple(q0))
    out = np.stack(np.broadcast_arrays(*total), axis=-1)
    out /= _safe_norm(out)[:, None]
    return make_continuous(out, previous=q0)


def unwrap(angles, previous=None):
    """
    Return angle streams that run on through any number of turns (period 2 pi).

    Each step between consecutive rows is taken as the equivalent one in [-pi, pi].

    Parameters
    ----------
    angles : array_like
        Shape (N, ...), rad; unwrapped along axis 0.
    previous : array_like
        Shape (...), optional; the last output before angles, that row 0 is unwrapped against.

    Returns
    -------
    ndarray, shape (N, ...), equal to angles modulo 2 pi

    """
    a = np.array(angles, dtype=np.float64)
    if a.ndim == 0:
        raise ValueError('angles: expected shape (N, ...), got a scalar')
    if len(a) == 0:
        return a
    d = np.empty_like(a)
    if previous is None:
        d[0] = 0.0
    else:
        d[0] = a[0] - np.asarray(previous, dtype=np.float64)
    d[1:] = a[1:] - a[:-1]
    turns = np.cumsum(np.rint(d / TWO_PI), axis=0)
    return a - TWO_PI * turns


def continuous_rpy(rpy, previous=None):
    """
    Return RPY streams that run on continuously through turns about any axis (MATH 2.6.1).

    Each row is replaced by the equivalent triple, among ``(r + 2 pi a, p + 2 pi b,
    y + 2 pi c)`` and ``(r + pi + 2 pi a, pi - p + 2 pi b, y + pi + 2 pi c)``, closest to
    the previous output row (squared distance; ties keep the first form). A tumble about y
    then gives a pitch that keeps growing instead of folding back at +-pi/2.

    The choice at row k depends only on the form chosen at row k-1 (a two-state chain),
    so it is resolved for all rows at once; the chosen forms are then unwrapped.

    Parameters
    ----------
    rpy : array_like
        Shape (N, 3) = [roll, pitch, yaw] rows, rad.
    previous : array_like
        Shape (3,), optional; the last output before rpy.

    Returns
    -------
    ndarray, shape (N, 3)

    """
    rpy = as_vector(rpy, 'rpy')
    if rpy.ndim != 2:
        raise ValueError(f'rpy: expected shape (N, 3), got {rpy.shape}')
    n = len(rpy)
    if n == 0:
        return rpy.copy()
    first = components(rpy)
    second = rpy_alternative(*first)
    forms = (first, second)

    def shifted(x):
        return tuple(c[:-1] for c in x)

    def later(x):
        return tuple(c[1:] for c in x)

    # choose[s][k] is the form of row k+1 given the form s at row k (True: the second).
    choose = [rpy_distance(later(second), shifted(s), np.rint)
              < rpy_distance(later(first), shifted(s), np.rint) for s in forms]
    constant = np.empty(n, dtype=bool)
    value = np.zeros(n, dtype=bool)
    flip = np.zeros(n, dtype=bool)
    constant[0] = True
    if previous is not None:
        ref = tuple(as_vector(previous, 'previous'))
        value[0] = (rpy_distance(tuple(c[0] for c in second), ref, np.rint)
                    < rpy_distance(tuple(c[0] for c in first), ref, np.rint))
    constant[1:] = choose[0] == choose[1]
    value[1:] = choose[0]
    flip[1:] = ~constant[1:] & choose[0]
    last = np.maximum.accumulate(np.where(constant, np.arange(n), 0))
    parity = np.cumsum(flip)
    use_second = value[last] ^ ((parity - parity[last]) & 1).astype(bool)
    chosen = np.where(use_second[:, None], np.stack(second, axis=-1), rpy)
    return unwrap(chosen, previous)
