"""
Conversions between unit quaternions and rotation matrices, axis-angle and RPY.

MATH 2.6.2 (R(q) and its inverse), 2.6.3 (vector rotation) and 2.6.4 (Euler parameters).
"""

import numpy as np

from ._algebra import (_BLOCK, _PLAIN_SQUARES, _scaled, _where_text, as_array, as_quaternion,
                       as_real, canonical, check_setting, components, map_rows, normalize,
                       unit_rows)
from ._backend import kernels
from ._errors import InvalidInputError, InvalidRotationError
from ._kernels import euler_parameters, hamilton, rotate_vector, rotation_matrix, rpy_angles


def as_matrix(m):
    """Return m as a float64 array of shape (..., 3, 3), or raise InvalidRotationError."""
    return as_array(m, (3, 3), 'rotation matrix', InvalidRotationError)


def as_vector(v, name='vector'):
    """Return v as a float64 array of shape (..., 3), or raise InvalidInputError."""
    return as_array(v, (3,), name, InvalidInputError)


def to_matrix(q, assume_unit=False):
    """
    Return the rotation matrix R(q) of MATH 2.6.2 (normalizes q first).

    The entries are those of MATH 2.6.2 (see ``_kernels.rotation_matrix``).

    Parameters
    ----------
    q : array_like
        Shape (..., 4), scalar-first (w, x, y, z); nonzero and finite.
    assume_unit : bool
        Skip the normalization: q is unit already (a stream's output). The entries are
        then those AttitudeTracker.matrix gives for the same q, bit for bit.

    Returns
    -------
    ndarray, shape (..., 3, 3), with ``A_P = R B_P`` (R is the attitude of {B} in {A})

    Examples
    --------
    >>> from quat_tools import core
    >>> core.to_matrix([0.0, 0.0, 0.0, 1.0])               # 180 degrees about z
    array([[-1.,  0.,  0.],
           [ 0., -1.,  0.],
           [ 0.,  0.,  1.]])

    """
    q = as_quaternion(q)
    compiled = kernels(q.size // 4)
    if compiled is not None:                  # the same operations, one loop
        out = np.empty((q.size // 4, 9))
        if compiled.matrix(compiled.rows_ok(q.reshape(-1, 4)), not assume_unit,
                           *_PLAIN_SQUARES, out) < 0:
            return out.reshape(q.shape[:-1] + (3, 3))
    # normalized block by block, as the entries (elementwise: any layout alike)
    rows, first = (q.reshape(-1, 4), None) if assume_unit else unit_rows(q)
    return map_rows(rotation_matrix, [rows], 9, first).reshape(q.shape[:-1] + (3, 3))


def _k_weights():
    """
    Weights W (16, 9) with K.flat = W @ R.flat + I.flat, where K = 4 q q^T.

    Row k of K is ``4 q_k q``; its diagonal holds 4 w^2, 4 x^2, 4 y^2, 4 z^2 = the four
    ``1 +- r11 +- r22 +- r33`` of MATH 2.6.2, and the off-diagonal terms are the sums and
    differences of r_ij used by the source's sgn() rules.
    """
    def r(i, j):
        return 3 * (i - 1) + (j - 1)
    terms = {
        (0, 0): ((1, 1, 1), (2, 2, 1), (3, 3, 1)),
        (1, 1): ((1, 1, 1), (2, 2, -1), (3, 3, -1)),
        (2, 2): ((1, 1, -1), (2, 2, 1), (3, 3, -1)),
        (3, 3): ((1, 1, -1), (2, 2, -1), (3, 3, 1)),
        (0, 1): ((3, 2, 1), (2, 3, -1)),
        (0, 2): ((1, 3, 1), (3, 1, -1)),
        (0, 3): ((2, 1, 1), (1, 2, -1)),
        (1, 2): ((1, 2, 1), (2, 1, 1)),
        (1, 3): ((1, 3, 1), (3, 1, 1)),
        (2, 3): ((2, 3, 1), (3, 2, 1)),
    }
    weights = np.zeros((16, 9))
    for (a, b), entries in terms.items():
        for i, j, sign in entries:
            weights[4 * a + b, r(i, j)] += sign
            if a != b:
                weights[4 * b + a, r(i, j)] += sign
    return weights


_K_WEIGHTS = _k_weights()
# The same plus the nine entries of R itself, to get them contiguous in the same pass.
_K_WEIGHTS_AND_ENTRIES = np.vstack([_K_WEIGHTS, np.eye(9)])


def _measure_rotation(entries, finite, err, det):
    """
    Fill finite, err = max |R^T R - I| and det R for one block of matrices.

    Parameters
    ----------
    entries : ndarray
        Shape (9, n), the entries r11, r12, ..., r33, each row contiguous.
    finite, err, det : ndarray
        Shape (n,), written in place.

    """
    np.logical_and.reduce(np.isfinite(entries), axis=0, out=finite)
    err[:] = 0.0
    for j, k in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)):
        g = entries[j] * entries[k]
        g += entries[3 + j] * entries[3 + k]
        g += entries[6 + j] * entries[6 + k]
        if j == k:
            g -= 1.0
        np.maximum(err, np.abs(g, out=g), out=err)
    r11, r12, r13, r21, r22, r23, r31, r32, r33 = entries
    det[:] = (r11 * (r22 * r33 - r23 * r32) - r12 * (r21 * r33 - r23 * r31)
              + r13 * (r21 * r32 - r22 * r31))


def _raise_if_invalid(finite, err, det, shape, atol):
    """Raise InvalidRotationError, with the evidence, for the first failing check."""
    def fail(bad, reason, text):
        bad = bad.reshape(shape)
        i = tuple(np.argwhere(bad)[0]) if bad.ndim else ()
        raise InvalidRotationError(f'{_where_text(bad)}{text(i)}', reason)

    if not finite.all():
        fail(~finite, 'non_finite',
             lambda i: 'rotation matrix has non-finite entries (NaN or Inf)')
    if not (err <= atol).all():
        e = err.reshape(shape)
        fail(~(err <= atol), 'not_orthonormal', lambda i: (
            f'matrix is not orthonormal: max |R^T R - I| = {e[i]:.1e} > atol {atol:g}'))
    if not (det > 0.0).all():
        d = det.reshape(shape)
        fail(~(det > 0.0), 'reflection', lambda i: (
            f'matrix is not a proper rotation: det R = {d[i]:.6g} <= 0 (a reflection)'))


# A matrix whose max |R^T R - I| = e is above this is refined to the nearest rotation:
# Shepperd's method on it gives a rotation up to about 1.4 e away from the nearest one,
# so below this it is within 1e-13 already.
_REFINE_ABOVE = 1e-14


def _pivot_rows(k_flat, out, err=None, atol=None):
    """
    Write the normalized pivot row of K = 4 q q^T for one block (Shepperd's method).

    Parameters
    ----------
    k_flat : ndarray
        Shape (16, n), the entries of K without the identity, each row contiguous.
    out : ndarray
        Shape (n, 4), written in place: unit, pivot component (hence w if it is nonzero
        and large) positive; the sign is made canonical by the caller.
    err : ndarray
        Shape (n,), optional: max |R^T R - I| of each matrix. Those above _REFINE_ABOVE
        and within atol are refined to the nearest rotation (_refine) before the rows
        are written.
    atol : float
        The tolerance of from_matrix on max |R^T R - I| (with err).

    """
    n = k_flat.shape[1]
    for i in (0, 5, 10, 15):
        k_flat[i] += 1.0
    d0, d1, d2, d3 = k_flat[0], k_flat[5], k_flat[10], k_flat[15]
    pivot = (d1 > d0).astype(np.intp)
    best = np.maximum(d0, d1)
    pivot[d2 > best] = 2
    np.maximum(best, d2, out=best)
    pivot[d3 > best] = 3
    pivot *= 4 * n
    pivot += np.arange(n)
    w, x, y, z = row = np.take(k_flat, pivot + _COMPONENT_OFFSETS[:, :1] * n)
    scale = w * w
    scale += x * x
    scale += y * y
    scale += z * z
    np.sqrt(scale, out=scale)
    np.divide(np.where(w < 0.0, -1.0, 1.0), scale, out=scale)
    off = None if err is None else (err > _REFINE_ABOVE) & (err <= atol)
    if off is None or not off.any():
        np.multiply(row.T, scale[:, None], out=out)   # normalized and laid out in one pass
        return
    row *= scale
    if off.all():
        row = _refine(k_flat, row, err)
    else:
        at = np.flatnonzero(off)
        row[:, at] = _refine(k_flat[:, at], row[:, at], err[at])
    out[...] = row.T


_COMPONENT_OFFSETS = np.arange(4)[:, None]


def _refine(k, c, err):
    """
    Refine the pivot rows c (4, m) of K (k: 16 rows (m,)) to the nearest rotation; (4, m).

    The nearest rotation to M in the Frobenius norm (the polar factor, orthogonal
    Procrustes) maximizes tr(R^T M) = q^T K q - 1 over unit q: its quaternion is the
    dominant eigenvector of the symmetric K (Bar-Itzhack's method). Shepperd's pivot row
    is one power step from a unit vector; each further step ``q <- K q / |K q|`` shrinks
    the error by about e / 4 (the ratio of K's two largest eigenvalues), so one step is
    enough below e = 1.5e-6 and two below 1e-4 for 1e-12 rad; beyond, steps go on until q
    stops moving. Each row takes the steps its own e asks for, so a matrix gives the same
    bits whatever else is in its batch.
    """
    c = _power_step(k, c)                                  # every row: one step
    more = np.flatnonzero(err > 1.5e-6)                    # these a second
    if len(more):
        c[:, more] = _power_step(k[:, more], c[:, more])
        far = np.flatnonzero(err > 1e-4)                   # and these until they stop
        if len(far):
            c[:, far] = _converged(k[:, far], c[:, far])
    c *= np.where(c[0] < 0.0, -1.0, 1.0)
    return c


def _power_step(k, c):
    """
    Return K c / |K c| for the 16 rows of K and c (4, m), column by column.

    Written out elementwise, in place (einsum's sums differ in the last bits where m is
    1), so a column's result does not depend on the others.
    """
    new = np.empty_like(c)
    term = np.empty(c.shape[1])
    for a in range(4):
        np.multiply(k[4 * a], c[0], out=new[a])
        for b in (1, 2, 3):
            new[a] += np.multiply(k[4 * a + b], c[b], out=term)
    scale = new[0] * new[0]
    for b in (1, 2, 3):
        scale += np.multiply(new[b], new[b], out=term)
    np.sqrt(scale, out=scale)
    new *= np.divide(1.0, scale, out=scale)
    return new


def _converged(k, c):
    """Take power steps on each column of c until it moves by at most 1e-15 (or 98)."""
    active = np.arange(c.shape[1])
    for _ in range(98):
        new = _power_step(k[:, active], c[:, active])
        moving = np.abs(new - c[:, active]).max(axis=0) > 1e-15
        c[:, active] = new
        active = active[moving]
        if not len(active):
            break
    return c


def from_matrix(m, *, atol=1e-6, assume_valid=False):
    """
    Return the canonical unit quaternion of a rotation matrix (MATH 2.6.2, R to q).

    Every case of the source is covered, including trace = -1 (rotations by pi) and its
    neighbourhood, with Shepperd's method (the numerical note of MATH 2.6.2): with
    ``K = 4 q q^T`` built from sums and differences of the entries of R, the row of K with
    the largest diagonal entry is ``4 q_k q`` for the largest |q_k|, so normalizing that row
    gives q to a few ulp, without the cancellation of the sgn(r32 - r23) form near pi.
    A matrix accepted within atol but not orthonormal to rounding gives the nearest
    rotation (its polar factor; to 1e-12 rad for atol up to 1e-4, found as the dominant
    eigenvector of K); with assume_valid the matrix is taken as orthonormal.

    Parameters
    ----------
    m : array_like
        Shape (..., 3, 3), with ``A_P = R B_P``.
    atol : float
        The tolerance on ``max |R^T R - I|``.
    assume_valid : bool
        Skip the finiteness, orthonormality and determinant checks.

    Returns
    -------
    ndarray, shape (..., 4), scalar-first (w, x, y, z), unit norm, canonical sign
    (w > 0; when w == 0 the first nonzero of x, y, z positive)

    Raises
    ------
    InvalidRotationError
        Wrong shape; unless assume_valid: non-finite entries, ``max |R^T R - I| > atol``,
        ``det R <= 0``. The message carries the measured value.

    Examples
    --------
    >>> import numpy as np
    >>> from quat_tools import core
    >>> core.from_matrix(np.diag([-1.0, -1.0, 1.0]))       # trace -1: 180 degrees
    array([0., 0., 0., 1.])

    """
    m = as_matrix(m)
    atol = check_setting(atol, 'atol')
    batch = m.shape[:-2]
    flat = m.reshape(-1, 9)
    n = flat.shape[0]
    out = np.empty((n, 4))
    weights = _K_WEIGHTS if assume_valid else _K_WEIGHTS_AND_ENTRIES
    if not assume_valid:
        finite, err, det = np.empty(n, dtype=bool), np.empty(n), np.empty(n)
    with np.errstate(all='ignore'):          # NaN / Inf input is reported after the loop
        for lo in range(0, n, _BLOCK):
            hi = min(lo + _BLOCK, n)
            k_flat = weights @ flat[lo:hi].T     # (16 [+ 9], block), rows contiguous
            if not assume_valid:
                _measure_rotation(k_flat[16:], finite[lo:hi], err[lo:hi], det[lo:hi])
            # not orthonormal to rounding (and no worse than atol: others raise below):
            # the nearest rotation
            _pivot_rows(k_flat[:16], out[lo:hi], None if assume_valid else err[lo:hi],
                        atol)
    if not assume_valid:
        _raise_if_invalid(finite, err, det, batch, atol)
    zero_w = out[:, 0] == 0.0
    if zero_w.any():
        out[zero_w] = canonical(out[zero_w])
    return out.reshape(batch + (4,))


def is_rotation(m, atol=1e-6):
    """
    Return which matrices from_matrix(m, atol=atol) accepts: ndarray of bool, shape (...).

    The same checks, computed the same way: finite entries, ``max |R^T R - I| <= atol``
    and ``det R > 0``.

    Parameters
    ----------
    m : array_like
        Shape (..., 3, 3).
    atol : float
        The tolerance on ``max |R^T R - I|``.

    """
    m = as_matrix(m)
    atol = check_setting(atol, 'atol')
    flat = m.reshape(-1, 9)
    n = flat.shape[0]
    finite, err, det = np.empty(n, dtype=bool), np.empty(n), np.empty(n)
    with np.errstate(all='ignore'):
        _measure_rotation(np.ascontiguousarray(flat.T), finite, err, det)
    return (finite & (err <= atol) & (det > 0.0)).reshape(m.shape[:-2])


def from_axis_angle(axis, angle):
    """
    Return the Euler parameters ``(cos(t/2), k sin(t/2))`` (MATH 2.6.2, 2.6.4).

    Any real angle is kept as given (multi-turn): ``angle + 2 pi`` gives ``-q``; the sign is
    not canonicalized, so a continuous angle gives a continuous quaternion.

    Parameters
    ----------
    axis : array_like
        Shape (..., 3); normalized here; zero or non-finite is an error.
    angle : array_like
        Shape (...), rad; broadcast with the axis batch shape.

    Returns
    -------
    ndarray, shape (..., 4), scalar-first (w, x, y, z), unit norm

    Examples
    --------
    >>> import numpy as np
    >>> from quat_tools import core
    >>> core.from_axis_angle([0, 0, 2], np.pi / 2).round(12)
    array([0.70710678, 0.        , 0.        , 0.70710678])
    >>> core.from_axis_angle([0, 0, 1], np.pi / 2 + 2 * np.pi).round(12)   # a turn more: -q
    array([-0.70710678, -0.        , -0.        , -0.70710678])

    """
    axis = as_vector(axis, 'axis')
    angle = as_real(angle, 'rotation angle', InvalidRotationError)
    # the direction of any finite nonzero axis, however small or large its norm
    unit, _ = _scaled(axis)
    length = np.sqrt(np.einsum('...i,...i->...', unit, unit))
    bad = ~(np.isfinite(length) & (length > 0.0))
    if np.any(bad):
        first = np.atleast_2d(axis)[np.atleast_1d(bad)][0] if axis.ndim > 1 else axis
        raise InvalidRotationError(
            f'{_where_text(bad)}rotation axis must be finite and nonzero, got '
            f'{first.tolist()}', 'bad_axis')
    if not np.all(np.isfinite(angle)):
        raise InvalidRotationError('rotation angle must be finite', 'non_finite')
    try:
        np.broadcast_shapes(length.shape, angle.shape)
    except ValueError:
        raise InvalidRotationError(f'axis of shape {axis.shape} and angle of shape '
                                   f'{angle.shape} do not broadcast', 'wrong_shape') from None
    params = euler_parameters(components(unit), length, angle, np.sin, np.cos)
    return np.stack(np.broadcast_arrays(*params), axis=-1)


def to_axis_angle(q):
    """
    Return ``(axis, angle)`` with angle = 2 atan2(|e|, w) in [0, 2 pi] (MATH 2.6.2).

    ``from_axis_angle(*to_axis_angle(q))`` gives back the normalized q with its sign. The
    axis is (1, 0, 0) when e = 0.

    Parameters
    ----------
    q : array_like
        Shape (..., 4), scalar-first (w, x, y, z); nonzero and finite.

    Returns
    -------
    axis : ndarray, shape (..., 3), unit
    angle : ndarray, shape (...), rad, in [0, 2 pi]

    """
    q = normalize(q)
    vec = q[..., 1:]
    s = np.hypot(np.hypot(vec[..., 0], vec[..., 1]), vec[..., 2])    # no underflow
    angle = 2.0 * np.arctan2(s, q[..., 0])
    safe = np.where(s > 0.0, s, 1.0)
    axis = np.where((s > 0.0)[..., None], vec / safe[..., None], [1.0, 0.0, 0.0])
    return axis, angle


def to_rpy(q):
    """
    Return ROS roll, pitch, yaw (REP 103: fixed axes X, Y, Z, ``R = Rz Ry Rx``).

    Parameters
    ----------
    q : array_like
        Shape (..., 4), scalar-first (w, x, y, z); nonzero and finite.

    Returns
    -------
    ndarray, shape (..., 3) = [roll, pitch, yaw] in rad; roll and yaw in (-pi, pi], pitch
    in [-pi/2, pi/2]. At gimbal lock (pitch within about 2e-13 of +-pi/2) roll is 0 and yaw
    takes the rest; ``from_rpy(to_rpy(q))`` is the rotation of q to 1e-12 everywhere.

    Examples
    --------
    >>> from quat_tools import core
    >>> core.to_rpy(core.from_rpy([0.1, 0.2, 0.3]))
    array([0.1, 0.2, 0.3])

    """
    angles = rpy_angles(components(normalize(q)), np.arctan2, np.hypot, np.where)
    return np.stack(np.broadcast_arrays(*angles), axis=-1)


def from_rpy(rpy):
    """
    Return ``qz(yaw) qy(pitch) qx(roll)``, the quaternion of ``R = Rz Ry Rx`` (REP 103).

    Like from_axis_angle, the sign follows the angles (not canonicalized): a continuous,
    multi-turn RPY stream gives a continuous quaternion stream.

    Parameters
    ----------
    rpy : array_like
        Shape (..., 3) = [roll, pitch, yaw] in rad, any real values.

    Returns
    -------
    ndarray, shape (..., 4), scalar-first (w, x, y, z), unit norm

    """
    rpy = as_vector(rpy, 'rpy')
    if not np.all(np.isfinite(rpy)):
        raise InvalidRotationError('roll, pitch and yaw must be finite', 'non_finite')
    roll, pitch, yaw = components(rpy)
    zero = np.zeros_like(roll)
    one = np.ones_like(roll)
    qx = euler_parameters((one, zero, zero), one, roll, np.sin, np.cos)
    qy = euler_parameters((zero, one, zero), one, pitch, np.sin, np.cos)
    qz = euler_parameters((zero, zero, one), one, yaw, np.sin, np.cos)
    return np.stack(hamilton(hamilton(qz, qy), qx), axis=-1)


def rotate(q, v, assume_unit=False):
    """
    Return ``q (0, v) q*`` (MATH 2.6.3), equal to ``to_matrix(q) @ v``; normalizes q.

    Parameters
    ----------
    q : array_like
        Shape (..., 4), scalar-first (w, x, y, z); nonzero and finite.
    v : array_like
        Shape (..., 3), in the body frame {B}; broadcast with q.
    assume_unit : bool
        Skip the normalization: q is unit already (a stream's output). The result is
        then AttitudeTracker.rotate's for the same q and v, bit for bit.

    Returns
    -------
    ndarray, shape (..., 3), the same vector in the base frame {A}

    Examples
    --------
    >>> import numpy as np
    >>> from quat_tools import core
    >>> q = core.from_axis_angle([0, 0, 1], np.pi / 2)     # body x points along base y
    >>> core.rotate(q, [1.0, 0.0, 0.0]).round(12)
    array([0., 1., 0.])

    """
    q = as_quaternion(q)
    v = as_vector(v)
    try:
        batch = np.broadcast_shapes(q.shape[:-1], v.shape[:-1])
    except ValueError:
        batch = None
    # q is normalized block by block with the rotation where it is not broadcast (a
    # bad q is refused first, as by normalize before anything else)
    finite = bool(np.all(np.isfinite(v)))
    fused = not assume_unit and batch == q.shape[:-1] and finite
    if not (assume_unit or fused):
        q = normalize(q)
    if not finite:
        raise InvalidInputError('vector has non-finite entries (NaN or Inf)', 'non_finite')
    if batch is None:
        raise InvalidInputError(f'q of shape {q.shape} and v of shape {v.shape} do not '
                                'broadcast', 'wrong_shape')
    rows, first = unit_rows(q) if fused else (np.broadcast_to(q, batch + (4,)).reshape(-1, 4),
                                              None)
    v = np.broadcast_to(v, batch + (3,)).reshape(-1, 3)
    compiled = kernels(len(v))
    out = None
    if compiled is not None:                  # the same operations, one loop
        out = np.empty(v.shape)
        if compiled.rotated(compiled.rows_ok(rows), compiled.rows_ok(v), fused,
                            *_PLAIN_SQUARES, out) >= 0:
            out = None
    if out is None:
        out = map_rows(rotate_vector, [rows, v], 3, first)
    with np.errstate(over='ignore', invalid='ignore'):
        bad = None if np.isfinite(out).all() else ~np.isfinite(out).all(axis=-1)
        if bad is not None:
            q = (normalize(q) if fused else q).reshape(-1, 4)
            # an intermediate overflowed: rotate the directions, then scale back
            scale = np.abs(v[bad]).max(axis=-1, keepdims=True)
            out[bad] = np.stack(rotate_vector(components(q[bad]), components(v[bad] / scale)),
                                axis=-1) * scale
    if bad is not None and not np.all(np.isfinite(out)):
        raise InvalidInputError('the rotated vector overflows float64', 'overflow')
    return out.reshape(batch + (3,))
