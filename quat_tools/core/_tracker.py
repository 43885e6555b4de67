"""
AttitudeTracker: one attitude, updated one sample at a time, published as a continuous stream.

The per-sample paths work on Python floats with the shared kernels (no array overhead;
the Hamilton product is written out in ``AttitudeTracker._emit``, the hottest path), so
a live node and an offline tool that both feed a tracker get identical results.
"""

import math
import struct

import numpy as np

from ._algebra import as_array, as_quaternion, as_real, check_frame, check_setting, components
from ._backend import kernels
from ._convert import from_matrix
from ._errors import InvalidInputError, InvalidQuaternionError
from ._kernels import euler_parameters, hamilton, rotation_matrix, rpy_angles
from ._rpy import rpy_chain, rpy_chain_step
from ._samples import (_acceptable, _as_floats, _checked, _checked_rows, _cos, _dt, _HIGH,
                       _LONGEST_DT, _LOW, _PRODUCT, _PRODUCT_HIGH, _PRODUCT_LOW, _row_norms, _sin,
                       _sqrt, _unit, _unit_rows, _vector, rotate_floats)
from ._streams import _continuous, _prefix, compose, IDENTITY, TIE

# the outputs whose RPY is not yet resolved are kept as packed doubles, a record of
# _ONE bytes each (struct packing a tuple is the cheapest append there is, and numpy
# reads the buffer without a copy); they are resolved RPY_BLOCK outputs at a time, in
# one vectorized step (a block of _FLUSH bytes)
RPY_BLOCK = 4096
_RECORD = struct.Struct('4d')
_PACK, _UNPACK, _ONE = _RECORD.pack, _RECORD.unpack, _RECORD.size
_FLUSH = _ONE * RPY_BLOCK


def _restarting(mul):
    """
    Return the product of (restart, w, x, y, z) elements under mul: b restarts where set.

    ``(f, a) * (g, b) = (max(f, g), b if g else mul(a, b))`` is associative, so a prefix
    product of it composes increments onto the latest absolute attitude (a segmented
    scan). Works on floats (short sequences) and on arrays.
    """
    def product(a, b):
        h = mul(a[1:], b[1:])
        g = b[0]
        if isinstance(g, float):
            return (max(a[0], g),) + (tuple(b[1:]) if g else tuple(h))
        keep = g > 0.0
        return (np.maximum(a[0], g),) + tuple(np.where(keep, bv, hv)
                                              for bv, hv in zip(b[1:], h))
    return product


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
    output (``dot >= 0``, a tie at 180 degrees kept as computed; never the canonical
    w >= 0). Bad input raises and leaves the state untouched.

    One sample at a time the work is done in Python floats: a tuple in (a quaternion,
    a rate, a vector) gives a tuple of Python floats out, without numpy; any other input
    (ndarray, list) gives an ndarray of the same values, bit for bit.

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
    rpy_restart_angle : float
        Optional, rad in (0, pi]: where consecutive outputs are more than this apart
        (``dot < cos(angle / 2)``: an estimator reset, a crash), the continuous RPY
        restarts on the principal branch (pitch in [-pi/2, pi/2], no whole turns of it)
        with roll and yaw the nearest to their previous values modulo a full turn, instead
        of running on along a far branch (``core.rpy_chain``'s ``restart``). Default None:
        never (pi: never either, no step is larger).

    Examples
    --------
    >>> import numpy as np
    >>> from quat_tools import core
    >>> tracker = core.AttitudeTracker()
    >>> for _ in range(8):                                 # two turns about z, 90 deg a step
    ...     q = tracker.integrate_angular_velocity([0.0, 0.0, np.pi / 2], 1.0)
    >>> tracker.attitude.round(12)                         # back at +1: continuous
    array([ 1.,  0.,  0., -0.])
    >>> tracker.rpy.round(12)                              # yaw has run on: 4 pi
    array([ 0.        ,  0.        , 12.56637061])

    """

    def __init__(self, increment_frame='body', initial=None, *, norm_tolerance=None,
                 matrix_atol=1e-6, rpy_restart_angle=None):
        self._pending = bytearray()
        self.configure(increment_frame, initial, norm_tolerance=norm_tolerance,
                       matrix_atol=matrix_atol, rpy_restart_angle=rpy_restart_angle)
        self.reset()

    def configure(self, increment_frame='body', initial=None, *, norm_tolerance=None,
                  matrix_atol=1e-6, rpy_restart_angle=None):
        """
        Change the settings (the constructor's parameters) and keep the current state.

        Invalid settings raise InvalidInputError (a ValueError) and change nothing.
        """
        check_frame(increment_frame, 'increment_frame')
        if norm_tolerance is not None:
            norm_tolerance = check_setting(norm_tolerance, 'norm_tolerance')
        matrix_atol = check_setting(matrix_atol, 'matrix_atol')
        if rpy_restart_angle is not None:
            rpy_restart_angle = check_setting(rpy_restart_angle, 'rpy_restart_angle', 0.0,
                                              math.pi, low_open=True)
        # the initial attitude is normalized, never refused for its norm
        start = IDENTITY if initial is None else _unit(initial, 'initial', None)
        # the composition of MATH 2.6.3: q dq (body frame) or dq q (base frame)
        self._body = increment_frame == 'body'
        self._norm_tolerance = norm_tolerance
        self._matrix_atol = matrix_atol
        self._initial = start
        # a restart where the dot of consecutive outputs is below this (-1: never)
        self._restart_dot = (-1.0 if rpy_restart_angle is None or rpy_restart_angle >= math.pi
                             else math.cos(rpy_restart_angle / 2.0))

    @property
    def increment_frame(self):
        """Return the frame increments are expressed in: 'body' or 'base'."""
        return 'body' if self._body else 'base'

    @property
    def attitude(self):
        """Return the current attitude, ndarray (4,), scalar-first (w, x, y, z), unit norm."""
        return np.array(self._q)

    @property
    def attitude_tuple(self):
        """Return the current attitude as a tuple of 4 Python floats (no numpy)."""
        return self._q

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
        self._settle()
        return np.array(self._rpy)

    @property
    def rpy_tuple(self):
        """Return ``rpy`` as a tuple of 3 Python floats (no numpy)."""
        self._settle()
        return self._rpy

    def reset(self, q=None, *, keep_turns=False):
        """
        Go back to the initial attitude (or to q), clearing all continuity state.

        With ``keep_turns`` the RPY chain goes on instead, restarting at the new attitude
        as after a jump (see rpy_restart_angle): the principal branch, with roll and yaw
        the nearest to their values before the reset modulo a full turn.

        Returns the new attitude, ndarray (4,).
        """
        start = self._initial if q is None else _unit(q, 'reset attitude', None)
        if keep_turns:
            self._settle()
        else:
            self._rpy = None
            self._rpy_state = None        # see core.rpy_chain
            self._resolved = start        # the last output whose RPY is resolved
        self._restart = True              # the next RPY row (if a chain goes on) restarts
        self._q = start
        self._pending = bytearray(_PACK(*start))
        return np.array(start)

    def set_attitude(self, q, assume_unit=False):
        """
        Replace the state by an absolute attitude q, shape (4,), (w, x, y, z).

        q is validated and normalized (norm_tolerance); with ``assume_unit`` it is taken
        as it is: a unit quaternion that unit_quaternion returned, so that a caller that
        validated first does not pay twice. Returns the new attitude: a tuple of 4 Python
        floats for a tuple q (the one-sample path stays in floats), else ndarray (4,).
        """
        out = self._emit(_checked(q, 'attitude', self._norm_tolerance, assume_unit),
                         unit=assume_unit)
        return out if type(q) is tuple else np.array(out)

    def set_matrix(self, m):
        """
        Replace the state by the attitude of a rotation matrix, shape (3, 3), A_P = R B_P.

        Raises InvalidRotationError for a bad matrix (see core.from_matrix).
        """
        return np.array(self._emit(tuple(from_matrix(m, atol=self._matrix_atol).tolist()),
                                   unit=True))

    def apply_increment(self, dq, assume_unit=False):
        """
        Compose an incremental rotation dq, shape (4,), in the increment frame.

        Validated and normalized as set_attitude's q; returns the new attitude as
        set_attitude does (a tuple for a tuple dq, else ndarray).
        """
        # 4 floats are composed as they are and validated only if the product is refused
        # (for a unit attitude |q dq| = |dq|), unless their norm is held to a tolerance;
        # the other common kinds are made 4 floats first
        if assume_unit or self._norm_tolerance is None:
            tup = type(dq) is tuple
            out = self._emit(dq if tup and dq and type(dq[0]) is float else
                             _as_floats(dq, 4, 'increment', InvalidQuaternionError), True)
            if out is not None:
                return out if tup else np.array(out)
        # _checked's direction has squares within _SQUARES: the product is never refused
        tol = None if assume_unit else self._norm_tolerance
        out = self._emit(_checked(dq, 'increment', tol), True)
        return out if type(dq) is tuple else np.array(out)

    def set_attitudes(self, qs):
        """
        Apply set_attitude to each row of qs in turn, vectorized; return the new outputs.

        The attitudes are those set_attitude would give row by row, bit for bit
        (normalization and signs are the same operations); the RPY stream is the same
        continuous rule (``core.rpy_chain``), vectorized. All rows are validated first: a
        bad row raises InvalidQuaternionError (naming the row) and nothing changes.

        Parameters
        ----------
        qs : array_like
            Shape (N, 4), scalar-first (w, x, y, z).

        Returns
        -------
        (attitudes, rpy): ndarray (N, 4) unit and sign-continuous with the previous output,
        and ndarray (N, 3), their continuous multi-turn roll, pitch, yaw

        """
        return self.extend(qs, True)

    def apply_increments(self, dqs):
        """
        Apply apply_increment to each row of dqs in turn, vectorized; return the outputs.

        Composition is ``core.compose`` (a prefix product normalized once at the end)
        where apply_increment normalizes after every step, so the two agree to rounding
        (about 1e-16 per step), not bit for bit. Validation as in set_attitudes.

        Parameters
        ----------
        dqs : array_like
            Shape (N, 4), scalar-first (w, x, y, z), in the increment frame.

        Returns
        -------
        (attitudes, rpy) as set_attitudes

        """
        return self.extend(dqs, False)

    def integrate_angular_velocities(self, omegas, dts):
        """
        Apply integrate_angular_velocity to each (omega, dt) in turn, vectorized.

        The increments are rate_increments(omegas, dts), composed as in apply_increments
        (to rounding). A bad row raises InvalidInputError (naming it); nothing changes.

        Parameters
        ----------
        omegas : array_like
            Shape (N, 3), rad/s, in the increment frame.
        dts : array_like
            Shape (N,), s, each finite and > 0.

        Returns
        -------
        (attitudes, rpy) as set_attitudes

        """
        increments = self.rate_increments(omegas, dts)
        return self.extend(increments, False, trusted=True)

    @staticmethod
    def rate_increments(omegas, dts):
        """
        Return the increments of constant angular velocities over dts, ndarray (N, 4).

        Row k is integrate_angular_velocity's increment for (omegas[k], dts[k]): the
        Euler parameters of the axis omega / |omega| and the angle |omega| dt (MATH 2.6.2);
        (1, 0, 0, 0) for a zero rate. Raises InvalidInputError for the first bad row.
        """
        w = as_array(omegas, (3,), 'angular velocity', InvalidInputError)
        try:
            dts = as_real(dts, 'dts', InvalidInputError)
        except InvalidInputError as exc:      # the reason integrate_angular_velocity gives
            if exc.reason != 'not_numeric':
                raise
            raise InvalidInputError(str(exc), 'bad_dt') from None
        if w.ndim != 2 or dts.shape != w.shape[:1]:
            raise InvalidInputError(f'expected omegas (N, 3) and dts (N,), got {w.shape} '
                                    f'and {dts.shape}', 'wrong_shape')
        c = components(w)
        with np.errstate(over='ignore', invalid='ignore'):
            rate = np.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
            huge = rate == math.inf                 # the squares overflowed, not omega
            rate[huge] = np.hypot(np.hypot(c[0][huge], c[1][huge]), c[2][huge])
            angle = rate * dts
        bad = ~((dts > 0.0) & (dts < math.inf) & np.isfinite(angle))
        if bad.any():
            k = int(np.argmax(bad))
            if not 0.0 < dts[k] < math.inf:
                raise InvalidInputError(f'dt of row {k} must be finite and > 0, got '
                                        f'{dts[k]!r}', 'bad_dt')
            if np.isfinite(w[k]).all():             # the angle overflows, not omega
                raise InvalidInputError(f'angular velocity times dt of row {k} is not finite: '
                                        f'{w[k].tolist()}, dt {dts[k]!r}', 'non_finite')
            raise InvalidInputError(f'angular velocity of row {k} must be finite, got '
                                    f'{w[k].tolist()}', 'non_finite')
        # a zero rate gives angle 0: the increment (1, 0, 0, 0), as the per-sample path
        return np.stack(euler_parameters(c, np.where(rate > 0.0, rate, 1.0), angle, np.sin,
                                         np.cos), axis=-1)

    def extend(self, rows, absolute, trusted=False):
        """
        Apply a sequence of absolute attitudes and increments in turn, vectorized.

        Row k is applied as set_attitude (where ``absolute[k]``) or as apply_increment:
        an attitude restarts the composition, an increment composes onto whatever came
        before (MATH 2.6.3), as a segmented prefix product. Attitudes come out bit for bit
        as set_attitude's; composed rows agree with the per-sample path to rounding.

        Parameters
        ----------
        rows : array_like
            Shape (N, 4), scalar-first (w, x, y, z).
        absolute : bool or array_like of bool
            Shape (N,) or one value for all rows: which rows are attitudes.
        trusted : bool or array_like of bool
            Rows that are unit by construction (rate_increments): normalized, but not held
            to norm_tolerance. Every other row is validated first, as the per-sample
            methods do; a bad row raises InvalidQuaternionError and nothing changes.

        Returns
        -------
        (attitudes, rpy) as set_attitudes

        """
        qs = as_quaternion(rows, 'rows')
        absolute = np.broadcast_to(np.asarray(absolute, dtype=bool), qs.shape[:1])
        what = 'attitude' if absolute.all() else 'increment' if not absolute.any() else 'row'
        compiled = kernels(len(qs), sequential=True)
        if compiled is not None:              # the per-sample rule, one loop (_compiled)
            direction, divisor = _checked_rows(qs, what, self._norm_tolerance, trusted)
            direction = np.stack(direction, axis=-1)
            # increments as _checked gives them, attitudes normalized as _emit does
            rows = np.where(absolute[:, None], direction / divisor[:, None], direction)
            out = np.empty((len(qs), 4))
            if compiled.chain(rows, np.ascontiguousarray(absolute), np.array(self._q),
                              self._body, TIE, *_PRODUCT, out) < 0:
                return self._emit_rows(out)
        c = _unit_rows(qs, what, self._norm_tolerance, trusted)
        if absolute.all():
            return self._emit_rows(_continuous(c, self._q))
        if not absolute.any():
            return self._emit_rows(compose(np.stack(c, axis=-1), self._q,
                                           self.increment_frame))
        # (restart, w, x, y, z) elements; the current attitude is the first
        seq = (np.concatenate([[0.0], absolute]),) + tuple(
            np.concatenate([[s], x]) for s, x in zip(self._q, c))
        mul = _restarting(hamilton if self._body else (lambda a, b: hamilton(b, a)))
        prefix = tuple(x[1:] for x in _prefix(seq, mul, (0.0,) + IDENTITY)[1:])
        w, x, y, z = prefix
        scale = np.sqrt(w * w + x * x + y * y + z * z)
        np.divide(1.0, scale, out=scale)
        scale[absolute] = 1.0                  # attitudes as given: bit for bit
        return self._emit_rows(_continuous(prefix, self._q, scale, given=absolute))

    def integrate_angular_velocity(self, omega, dt):
        """
        Integrate an angular velocity omega (rad/s, shape (3,), increment frame) over dt.

        Exact for omega constant over dt: the increment is
        ``from_axis_angle(omega / |omega|, |omega| dt)``; dt must be finite and > 0.
        Returns the new attitude as set_attitude does (a tuple for a tuple omega, else
        ndarray).
        """
        kind = type(omega)
        if type(dt) is float:
            w = omega
            if kind is not tuple or (omega and type(omega[0]) is not float):
                try:                           # the other common kinds: made 3 floats
                    w = _as_floats(omega, 3, 'angular velocity', InvalidInputError)
                except InvalidInputError:      # _integrate_otherwise says why, dt first
                    w = None
            try:
                x, y, z = w
                r2 = x * x + y * y + z * z
            except (TypeError, ValueError, OverflowError):  # _vector says why
                r2 = None
            # the common case: a rate and an angle far from under- and overflow, and
            # _kernels.euler_parameters written out (as _integrate_otherwise calls it)
            if type(r2) is float and _LOW < r2 < _HIGH and 0.0 < dt < _LONGEST_DT:
                rate = _sqrt(r2)
                half = 0.5 * (rate * dt)
                s = _sin(half) / rate
                out = self._emit((_cos(half), x * s, y * s, z * s), True)
                return out if kind is tuple else np.array(out)
        out = self._integrate_otherwise(omega, dt)
        return out if kind is tuple else np.array(out)

    def _integrate_otherwise(self, omega, dt):
        """
        integrate_angular_velocity of inputs to convert, refusals, zero rates, extremes.

        The new attitude, a tuple of floats; for the common case the same operations as
        integrate_angular_velocity's inline ones (test_tracker holds them equal).
        """
        dt = _dt(dt)
        w = x, y, z = _vector(omega, 'angular velocity')
        if not (0.0 < dt < math.inf):
            raise InvalidInputError(f'dt must be finite and > 0, got {dt!r}', 'bad_dt')
        r2 = x * x + y * y + z * z
        rate = _sqrt(r2) if _LOW < r2 < _HIGH else math.hypot(x, y, z)
        angle = rate * dt
        if not math.isfinite(angle):
            raise InvalidInputError(f'angular velocity times dt is not finite: {list(w)}, dt '
                                    f'{dt!r}', 'non_finite')
        if rate == 0.0:
            return self._emit(self._q, unit=True)
        return self._emit(euler_parameters(w, rate, angle, _sin, _cos), True)

    def rotate(self, v):
        """
        Rotate a body-frame vector v, shape (3,), into the base frame: A_P = R B_P.

        Returns a tuple of 3 Python floats for a tuple v, else ndarray (3,).
        """
        out = rotate_floats(self._q, _vector(v, 'vector'))     # _vector: tuples as they are
        return out if type(v) is tuple else np.array(out)

    def unit_quaternion(self, q, what='quaternion'):
        """
        Return q validated as set_attitude would take it: a tuple of 4 floats, unit norm.

        Raises InvalidQuaternionError (with ``reason``) exactly where set_attitude would.
        """
        return _unit(q, what, self._norm_tolerance)

    def accepts(self, qs):
        """
        Return which rows of qs (N, 4) unit_quaternion would accept: a bool array (N,).

        The same test (norm and tolerance), as arrays; nothing changes.
        """
        return _acceptable(_row_norms(qs, 'quaternion')[2], self._norm_tolerance)

    # -- internals -----------------------------------------------------------------------

    def _emit(self, q, increment=False, unit=False):
        """
        Make q, or the attitude composed with the increment q, the new output; return it.

        increment: q is an increment in the increment frame, composed onto the attitude
        (MATH 2.6.3: ``attitude q`` body, ``q attitude`` base) by the Hamilton product
        written out: ``_kernels.hamilton``'s operations, inline because a call costs a
        tenth of this method's time (test_tracker holds the two equal bit for bit).
        Returns None and changes nothing where q is not 4 numbers whose product is 4
        floats with squares summing to within _PRODUCT: the caller validates q then
        (for a unit attitude ``|attitude q| = |q|``, so only a bad q is refused).

        Else the result is normalized as ``_normalized`` does (the batch paths'
        operations), taken as it is if ``unit`` (q: 4 floats; otherwise with squares
        summing to within _SQUARES, see _checked), made sign-continuous with the previous
        output (flipped where their dot is below -TIE) and recorded for the RPY stream.
        """
        p = self._q
        if increment:
            try:
                if self._body:
                    (a, b, c, d), (e, f, g, h) = p, q
                else:
                    (a, b, c, d), (e, f, g, h) = q, p
                w = a * e - b * f - c * g - d * h
                x = a * f + b * e + c * h - d * g
                y = a * g - b * h + c * e + d * f
                z = a * h + b * g - c * f + d * e
                n2 = w * w + x * x + y * y + z * z
            except (TypeError, ValueError, OverflowError):
                return None                    # not 4 numbers: the caller says why
            if type(n2) is not float or not _PRODUCT_LOW < n2 < _PRODUCT_HIGH:
                return None
        else:
            w, x, y, z = q
            n2 = None if unit else w * w + x * x + y * y + z * z
        if n2 is not None:
            n = _sqrt(n2)
            w, x, y, z = w / n, x / n, y / n, z / n
        # the dot of the normalized product with the attitude p is q's w |p|^2 / |q| up
        # to rounding (about 1e-15): for an increment with w >= 0 never below -TIE, so
        # the dot is computed only where it can decide
        if (not increment or q[0] < 0.0) and w * p[0] + x * p[1] + y * p[2] + z * p[3] < -TIE:
            w, x, y, z = -w, -x, -y, -z
        q = self._q = (w, x, y, z)
        pending = self._pending
        pending += _PACK(w, x, y, z)
        if len(pending) >= _FLUSH:
            self._flush()
        return q

    def _emit_rows(self, attitudes):
        """Make the sign-continuous rows (n, 4) the latest outputs; (attitudes, rpy)."""
        if not len(attitudes):
            return attitudes, np.empty((0, 3))
        self._settle()
        rpy = self._rpy_stream(tuple(attitudes.T))
        self._q = tuple(attitudes[-1].tolist())
        return attitudes, rpy

    def _settle(self):
        """Resolve the RPY of the outputs not yet resolved (pending)."""
        pending = self._pending
        if len(pending) == _ONE:
            q = _UNPACK(pending)
            p = self._resolved
            restart = self._restart or (
                q[0] * p[0] + q[1] * p[1] + q[2] * p[2] + q[3] * p[3] < self._restart_dot)
            self._rpy, self._rpy_state = rpy_chain_step(_scalar_rpy(q), self._rpy_state,
                                                        restart)
            self._resolved, self._restart = q, False
            del pending[:]
        elif pending:
            self._flush()

    def _flush(self):
        """Resolve the RPY of all pending outputs, vectorized, and clear them."""
        # a copy, not a view: the buffer is cleared and refilled right after
        flat = np.frombuffer(self._pending, dtype=np.float64).copy()
        del self._pending[:]
        self._rpy_stream(components(flat.reshape(-1, 4)))

    def _rpy_stream(self, c):
        """Continue the RPY chain through the outputs c (components); their RPY (n, 3)."""
        restart = None
        if self._restart_dot > -1.0 or self._restart:
            dots = np.empty(len(c[0]))
            p = self._resolved
            dots[0] = c[0][0] * p[0] + c[1][0] * p[1] + c[2][0] * p[2] + c[3][0] * p[3]
            dots[1:] = (c[0][1:] * c[0][:-1] + c[1][1:] * c[1][:-1] + c[2][1:] * c[2][:-1]
                        + c[3][1:] * c[3][:-1])
            restart = dots < self._restart_dot
            restart[0] |= self._restart
        rpy, self._rpy_state = rpy_chain(rpy_angles(c, np.arctan2, np.hypot, np.where),
                                         self._rpy_state, restart)
        self._rpy = tuple(rpy[-1].tolist())
        self._resolved = tuple(float(x[-1]) for x in c)
        self._restart = False
        return rpy
