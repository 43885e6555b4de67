"""
AttitudeTracker: one attitude, updated one sample at a time, published as a continuous stream.

The per-sample paths work on Python floats with the shared kernels (no array overhead),
so a live node and an offline tool that both feed a tracker get identical results.
"""

import math

import numpy as np

from ._convert import from_matrix, to_rpy
from ._errors import InvalidInputError, InvalidQuaternionError
from ._kernels import euler_parameters, hamilton, rotate_vector, rotation_matrix, rpy_angles
from ._streams import (continuous_rpy, IDENTITY, rpy_alternative, rpy_distance,
                       wrap_difference)

_FLUSH = 4096  # pending RPY samples resolved in one vectorized step at the most


def _floats(value, size, what, error):
    """Return value as a tuple of `size` Python floats, or raise `error`."""
    if isinstance(value, np.ndarray):
        if value.shape != (size,):
            raise error(f'{what}: expected shape ({size},), got {value.shape}', 'wrong_shape')
        value = value.tolist()
    try:
        out = tuple(float(c) for c in value)
    except (TypeError, ValueError) as exc:
        raise error(f'{what} is not numeric: {exc}', 'not_numeric') from None
    if len(out) != size:
        raise error(f'{what}: expected shape ({size},), got ({len(out)},)', 'wrong_shape')
    return out


def _unit(q, what, tol):
    """Validate and normalize an input quaternion; a tuple of 4 floats."""
    w, x, y, z = _floats(q, 4, what, InvalidQuaternionError)
    n = math.hypot(w, x, y, z)
    if not (0.0 < n < math.inf):
        kind = 'zero' if n == 0.0 else 'non-finite'
        raise InvalidQuaternionError(f'{what} is a {kind} quaternion: {[w, x, y, z]}',
                                     'zero_norm' if n == 0.0 else 'non_finite')
    if tol is not None and abs(n - 1.0) > tol:
        raise InvalidQuaternionError(
            f'{what} has norm {n:.6g}, off unit by more than the tolerance {tol:g}',
            'norm_out_of_tolerance')
    return (w / n, x / n, y / n, z / n)


def _scalar_where(cond, a, b):
    return a if cond else b


def _scalar_rpy(q):
    return rpy_angles(q, math.atan2, math.hypot, _scalar_where)


class AttitudeTracker:
    """
    The attitude of the body {B} in the base {A}, one stream, whatever moves it.

    Absolute measurements (``set_attitude``, ``set_matrix``) replace the state; increments
    (``apply_increment``, ``integrate_angular_velocity``) compose onto it: right-multiply
    when ``increment_frame='body'``, left-multiply when ``'base'`` (MATH 2.6.3). Every
    update returns the new attitude, unit norm and sign-continuous with the previous
    output (``dot >= 0``; never the canonical w >= 0). Bad input raises and leaves the
    state untouched.

    Parameters
    ----------
    increment_frame : 'body'
        'body' or 'base'.
    initial : array_like
        Shape (4,), scalar-first (w, x, y, z), optional (identity).
    norm_tolerance : float
        Optional; input quaternions with ``| |q| - 1 |`` above it are rejected (default None:
        any nonzero finite norm is normalized).
    matrix_atol : float
        The tolerance of ``set_matrix`` on ``max |R^T R - I|``.

    """

    def __init__(self, increment_frame='body', initial=None, *, norm_tolerance=None,
                 matrix_atol=1e-6):
        self.configure(increment_frame, initial, norm_tolerance=norm_tolerance,
                       matrix_atol=matrix_atol)
        self.reset()

    def configure(self, increment_frame='body', initial=None, *, norm_tolerance=None,
                  matrix_atol=1e-6):
        """
        Change the settings (the constructor's parameters) and keep the current state.

        Invalid settings raise ValueError and change nothing.
        """
        if increment_frame not in ('body', 'base'):
            raise ValueError(
                f"increment_frame must be 'body' or 'base', got {increment_frame!r}")
        if norm_tolerance is not None and not norm_tolerance >= 0.0:
            raise ValueError(f'norm_tolerance must be >= 0, got {norm_tolerance!r}')
        if not matrix_atol >= 0.0:
            raise ValueError(f'matrix_atol must be >= 0, got {matrix_atol!r}')
        # the initial attitude is normalized, never refused for its norm
        start = IDENTITY if initial is None else _unit(initial, 'initial', None)
        self._body = increment_frame == 'body'
        self._norm_tolerance = norm_tolerance
        self._matrix_atol = matrix_atol
        self._initial = start

    @property
    def increment_frame(self):
        """Return the frame increments are expressed in: 'body' or 'base'."""
        return 'body' if self._body else 'base'

    @property
    def attitude(self):
        """Return the current attitude, ndarray (4,), scalar-first (w, x, y, z), unit norm."""
        return np.array(self._q)

    @property
    def matrix(self):
        """Return R of the current attitude, ndarray (3, 3), with A_P = R B_P (MATH 2.6.2)."""
        return np.array(rotation_matrix(self._q)).reshape(3, 3)

    @property
    def matrix_entries(self):
        """Return the 9 entries r11, r12, ..., r33 of R, row-major, as Python floats."""
        return rotation_matrix(self._q)

    @property
    def rpy(self):
        """
        Continuous multi-turn roll, pitch, yaw of the output stream, ndarray (3,), rad.

        Every output since the last reset counts, whether rpy was read in between or not.
        """
        pending = self._pending
        if len(pending) == 1:
            self._rpy = self._rpy_step(pending[0])
        elif pending:
            self._flush()
        pending.clear()
        return np.array(self._rpy)

    def reset(self, q=None):
        """
        Go back to the initial attitude (or to q), clearing all continuity state.

        Returns the new attitude, ndarray (4,).
        """
        start = self._initial if q is None else _unit(q, 'reset attitude', None)
        self._q = start
        self._rpy = None
        self._pending = [start]
        return np.array(start)

    def set_attitude(self, q):
        """Replace the state by an absolute attitude q, shape (4,), (w, x, y, z)."""
        return self._emit(_unit(q, 'attitude', self._norm_tolerance))

    def set_matrix(self, m):
        """
        Replace the state by the attitude of a rotation matrix, shape (3, 3), A_P = R B_P.

        Raises InvalidRotationError for a bad matrix (see core.from_matrix).
        """
        return self._emit(tuple(from_matrix(m, atol=self._matrix_atol).tolist()))

    def apply_increment(self, dq):
        """Compose an incremental rotation dq, shape (4,), in the increment frame."""
        return self._compose(_unit(dq, 'increment', self._norm_tolerance))

    def integrate_angular_velocity(self, omega, dt):
        """
        Integrate an angular velocity omega (rad/s, shape (3,), increment frame) over dt.

        Exact for omega constant over dt: the increment is
        ``from_axis_angle(omega / |omega|, |omega| dt)``; dt must be finite and > 0.
        """
        w = _floats(omega, 3, 'angular velocity', InvalidInputError)
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise InvalidInputError(f'dt is not a number: {dt!r}', 'bad_dt') from None
        if not (0.0 < dt < math.inf):
            raise InvalidInputError(f'dt must be finite and > 0, got {dt!r}', 'bad_dt')
        rate = math.hypot(*w)
        angle = rate * dt
        if not math.isfinite(angle):
            raise InvalidInputError(f'angular velocity must be finite, got {list(w)}',
                                    'non_finite')
        if rate == 0.0:
            return self._emit(self._q)
        return self._compose(euler_parameters(w, rate, angle, math.sin, math.cos))

    def rotate(self, v):
        """Rotate a body-frame vector v, shape (3,), into the base frame: A_P = R B_P."""
        vec = _floats(v, 3, 'vector', InvalidInputError)
        if not all(map(math.isfinite, vec)):
            raise InvalidInputError(f'vector has non-finite entries: {list(vec)}', 'non_finite')
        out = rotate_vector(self._q, vec)
        if not all(map(math.isfinite, out)):
            # an intermediate overflowed: rotate the direction, then scale back
            scale = max(map(abs, vec))
            out = [c * scale for c in rotate_vector(self._q, [c / scale for c in vec])]
            if not all(map(math.isfinite, out)):
                raise InvalidInputError(f'the rotated vector overflows float64: {list(vec)}',
                                        'overflow')
        return np.array(out)

    def unit_quaternion(self, q, what='quaternion'):
        """
        Return q validated as set_attitude would take it: a tuple of 4 floats, unit norm.

        Raises InvalidQuaternionError (with ``reason``) exactly where set_attitude would.
        """
        return _unit(q, what, self._norm_tolerance)

    # -- internals -----------------------------------------------------------------------

    def _compose(self, dq):
        q = hamilton(self._q, dq) if self._body else hamilton(dq, self._q)
        n = math.hypot(*q)
        return self._emit((q[0] / n, q[1] / n, q[2] / n, q[3] / n))

    def _emit(self, q):
        p = self._q
        if q[0] * p[0] + q[1] * p[1] + q[2] * p[2] + q[3] * p[3] < 0.0:
            q = (-q[0], -q[1], -q[2], -q[3])
        self._q = q
        pending = self._pending
        pending.append(q)
        if len(pending) >= _FLUSH:
            self._flush()
            pending.clear()
        return np.array(q)

    def _rpy_step(self, q):
        """Continuous RPY of one new sample: the same rule as core.continuous_rpy."""
        first = _scalar_rpy(q)
        prev = self._rpy
        if prev is None:
            return first
        second = rpy_alternative(*first)
        if rpy_distance(second, prev, round) < rpy_distance(first, prev, round):
            first = second
        return tuple(p + wrap_difference(a, p, round) for a, p in zip(first, prev))

    def _flush(self):
        angles = to_rpy(np.array(self._pending))
        self._rpy = tuple(continuous_rpy(angles, previous=self._rpy)[-1].tolist())
