"""The mean of attitudes: the eigenvector method, free of the double cover (q and -q)."""

import numpy as np

from ._algebra import as_array, as_quaternion, canonical, normalize
from ._errors import InvalidInputError, InvalidQuaternionError

# the largest eigenvalue must stand this far (relative to the total weight) above the
# second: closer, two attitudes are equally the mean (e.g. two rotations 180 degrees apart)
_GAP = 1e-9


def mean(qs, weights=None):
    """
    Return the mean attitude of quaternions: the eigenvector method (Markley et al. 2007).

    The mean minimizes the weighted sum of squared chordal distances of the rotation
    matrices: it is the unit eigenvector of the largest eigenvalue of
    ``M = sum_k w_k q_k q_k^T`` (each row normalized first). M is the same for q and -q,
    so the signs of the rows do not matter (MATH 2.6.2: both are one rotation); the order
    of the rows does not either.

    Parameters
    ----------
    qs : array_like
        Shape (N, 4), N >= 1, scalar-first (w, x, y, z); rows of any nonzero finite norm
        (each taken as its direction).
    weights : array_like, optional
        Shape (N,), finite, >= 0, not all zero; default: all equal.

    Returns
    -------
    ndarray, shape (4,), unit norm, the canonical sign (w > 0, or the first nonzero of
    x, y, z positive where w == 0).

    Raises
    ------
    InvalidQuaternionError
        A zero or non-finite row (``zero_norm``, ``non_finite``, naming the row), a wrong
        shape or no rows (``wrong_shape``); a mean that is not unique (``ambiguous``: the
        largest eigenvalue of M is double, as for two rotations 180 degrees apart).
    InvalidInputError
        Bad weights (``bad_weights``).

    Examples
    --------
    >>> import numpy as np
    >>> from quat_tools import core
    >>> q = core.from_axis_angle([0.0, 0.0, 1.0], [0.1, 0.3])
    >>> np.round(core.to_axis_angle(core.mean(np.stack([q[0], -q[1]])))[1], 12)
    np.float64(0.2)

    """
    q = as_quaternion(qs, 'qs')
    if q.ndim != 2 or len(q) == 0:
        raise InvalidQuaternionError(f'qs: expected shape (N, 4) with N >= 1, got {q.shape}',
                                     'wrong_shape')
    unit = normalize(q)
    if weights is None:
        w = np.ones(len(q))
    else:
        w = as_array(weights, (), 'weights', InvalidInputError).reshape(-1)
        if w.shape != (len(q),):
            raise InvalidInputError(f'weights: expected shape ({len(q)},), got {w.shape}',
                                    'bad_weights')
        if not (np.isfinite(w).all() and (w >= 0.0).all() and w.max() > 0.0):
            raise InvalidInputError('weights must be finite, >= 0 and not all zero, got '
                                    f'{w.tolist()[:8]}', 'bad_weights')
        w = w / w.max()                              # no sum overflows
    m = np.einsum('k,ki,kj->ij', w / w.sum(), unit, unit)
    values, vectors = np.linalg.eigh(m)             # ascending
    if values[-1] - values[-2] <= _GAP:
        raise InvalidQuaternionError(
            'the mean is not unique: the two largest eigenvalues of sum w q q^T are '
            f'{values[-1]:.12g} and {values[-2]:.12g} (attitudes spread as far as 180 '
            'degrees apart)', 'ambiguous')
    return canonical(normalize(vectors[:, -1]))
