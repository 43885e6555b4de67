"""
The attitude's covariance, propagated: what attitude_imu's orientation_covariance says.

Free of ROS. The covariance is that of the rotation error about the base frame's fixed axes
(REP 145's orientation_covariance: row-major 3x3, rad^2, x y z of the base), with
``q_true = exp(e) q`` and ``P = E[e e^T]``. ``Covariance`` keeps its state and both forms
side by side: one message (``absolute``, ``rate``, ``fused``, ``value``) and rows
(``rows``), which give the same numbers.

- An absolute attitude (an orientation, a matrix, an Imu orientation) sets ``P`` to its
  own covariance, rotated into the output's base as ``L C L^T`` (L: the input convention's
  base and the tare; the mounting, a rotation of the body, leaves an error about the
  fixed axes as it is): PoseWithCovarianceStamped's and Odometry's rotation block, Imu's
  orientation_covariance, else (or where the message's is zero, REP 145: unknown)
  ``orientation_stddev^2 I``.
- Gyro integration from there adds white rate noise (``gyro_noise_density`` N,
  rad/s/sqrt(Hz)) and an unknown constant bias (``gyro_bias_stddev`` S, rad/s, the same on
  each axis): after t seconds ``P = C + N^2 t I + S^2 A A^T`` with ``A = sum R_k dt_k`` (R_k
  the attitude after step k: a bias b in the body gives the error ``A b``); for a body
  that does not turn, ``A A^T = t^2 I``: ``N^2 t + S^2 t^2`` on each axis. A bias that
  wanders as a random walk (``gyro_bias_random_walk`` K, rad/s^2/sqrt(Hz): b(t) = K W(t))
  adds ``K^2 (t A A^T - A B^T - B A^T + C)`` with ``B = int A du`` and ``C = int A A^T du``
  (the error ``K int (A(t) - A(u)) dW(u)``), summed step by step with R constant over
  each step; for a body that does not turn ``K^2 t^3 / 3`` on each axis. Before any
  absolute input (at start, after a reset) C is zero: the integrated attitude is relative
  to where it started.
- An increment carries no uncertainty of its own: P is kept.
- imu_mode fused: a model of the filter's error fitted to BROAD's ground truth
  (BENCHMARKS.md): about the horizontal axes ``FUSED_INCLINATION`` (0.24 degrees) and
  ``FUSED_INCLINATION_RATE`` (0.09 degrees per rad/s) of the body's rotation rate, low-passed
  over ``FUSED_RATE_TAU`` (3 s, the accelerometer's correction time), in quadrature (that
  term at most a half turn, pi: no angle error is more): the
  inclination error of the fused filter grows with how fast the body turns, not with how
  hard it accelerates (measured); heading with the magnetometer ``FUSED_HEADING`` = 3.2
  degrees; without it the heading is relative and grows as the gyro's from the filter's
  start (or the last absolute input).
- Every value has ``FLOOR`` on the diagonal, so that it is positive definite and never
  zero (REP 145: zero means unknown).
"""

import math

import numpy as np

from . import core

FLOOR = 1e-12                                # rad^2
FUSED_INCLINATION = math.radians(0.24)       # rad, 1 sigma, of a body at rest
FUSED_INCLINATION_RATE = math.radians(0.09)  # rad, 1 sigma, per rad/s of the rate's low-pass
FUSED_RATE_TAU = 3.0                         # s, the low-pass of the rate norm
FUSED_HEADING = math.radians(3.2)            # rad, 1 sigma, with the magnetometer
_EYE = np.eye(3)


class Covariance:
    """
    The covariance of one attitude stream (see the module docstring).

    Parameters
    ----------
    settings : quat_tools.parameters.Settings
        The parameters it reads: gyro_noise_density, gyro_bias_stddev,
        gyro_bias_random_walk, orientation_stddev and, for imu_mode fused,
        use_magnetometer.

    """

    def __init__(self, settings):
        self.noise = settings.gyro_noise_density ** 2
        self.bias = settings.gyro_bias_stddev ** 2
        self.walk = settings.gyro_bias_random_walk ** 2
        self.default = np.eye(3) * settings.orientation_stddev ** 2
        self.heading = None if not settings.use_magnetometer else FUSED_HEADING ** 2
        self.reset()

    def reset(self, base=None):
        """Start afresh from base (3x3, rad^2; None: zero, a relative attitude)."""
        self.base = np.zeros((3, 3)) if base is None else np.array(base, dtype=np.float64)
        self.time = 0.0                     # s integrated since
        self._a = [0.0] * 9                 # sum of R dt since, row-major (floats)
        self._b = np.zeros((3, 3))          # int A du (gyro_bias_random_walk only)
        self._c = np.zeros((3, 3))          # int A A^T du
        self.fused_now = False
        self.spin = None                    # the low-pass of the fused rate norm (rad/s)

    @property
    def a(self):
        """Return the sum of R dt since the last absolute attitude, (3, 3)."""
        return np.array(self._a).reshape(3, 3)

    # -- one message at a time (Python floats: a message costs microseconds) ------------

    def absolute(self, c):
        """Take an absolute attitude of covariance c (3x3, in the output's base)."""
        self.reset(c)

    def rate(self, q, dt):
        """Take a gyro step of dt seconds that ended at attitude q (w, x, y, z)."""
        self.time += dt
        w, x, y, z = q
        a = self._a
        if self.walk:
            self._walk_step(q, dt)
        # R(q) (MATH 2.6.3) times dt, added entry by entry
        xx, yy, zz = x * x, y * y, z * z
        xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
        a[0] += (1.0 - 2.0 * (yy + zz)) * dt
        a[1] += 2.0 * (xy - wz) * dt
        a[2] += 2.0 * (xz + wy) * dt
        a[3] += 2.0 * (xy + wz) * dt
        a[4] += (1.0 - 2.0 * (xx + zz)) * dt
        a[5] += 2.0 * (yz - wx) * dt
        a[6] += 2.0 * (xz - wy) * dt
        a[7] += 2.0 * (yz + wx) * dt
        a[8] += (1.0 - 2.0 * (xx + yy)) * dt
        self.fused_now = False

    def _walk_step(self, q, dt):
        """Add one step of R (constant over dt) to B and C, from A before the step."""
        before = self.a
        r = core.to_matrix(np.asarray(q, dtype=np.float64), assume_unit=True)
        self._b = self._b + before * dt + r * (dt * dt / 2.0)
        cross = before @ r.T
        self._c = (self._c + (before @ before.T) * dt + (cross + cross.T) * (dt * dt / 2.0)
                   + _EYE * (dt ** 3 / 3.0))

    def _walk(self):
        """Return the random walk's covariance now, (3, 3)."""
        a, b = self.a, self._b
        return self.walk * (self.time * (a @ a.T) - a @ b.T - b @ a.T + self._c)

    def fused(self, dt, rate=0.0):
        """
        Take a sample of imu_mode fused, dt s after the one before (None: the first).

        rate: the norm of its angular velocity (rad/s), low-passed over FUSED_RATE_TAU by
        its dt (``y += (1 - exp(-dt / tau)) (rate - y)``; the first sample starts it).
        """
        if dt is not None:
            self.time += dt
        if dt is None or self.spin is None:
            self.spin = rate
        else:
            self.spin += -math.expm1(-dt / FUSED_RATE_TAU) * (rate - self.spin)
        self.fused_now = True

    def value(self):
        """Return the covariance now, 9 floats row-major."""
        if self.fused_now:
            return tuple(_fused(self.base[2, 2], self.time, self, self.spin).tolist())
        a0, a1, a2, a3, a4, a5, a6, a7, a8 = self._a
        s = self.bias
        # S^2 A A^T, symmetric
        p01 = s * (a0 * a3 + a1 * a4 + a2 * a5)
        p02 = s * (a0 * a6 + a1 * a7 + a2 * a8)
        p12 = s * (a3 * a6 + a4 * a7 + a5 * a8)
        d = self.noise * self.time + FLOOR
        b = self.base.ravel().tolist()
        out = (b[0] + d + s * (a0 * a0 + a1 * a1 + a2 * a2), b[1] + p01, b[2] + p02,
               b[3] + p01, b[4] + d + s * (a3 * a3 + a4 * a4 + a5 * a5), b[5] + p12,
               b[6] + p02, b[7] + p12, b[8] + d + s * (a6 * a6 + a7 * a7 + a8 * a8))
        if not self.walk:
            return out
        return tuple((np.array(out) + self._walk().ravel()).tolist())

    # -- rows --------------------------------------------------------------------------

    def rows(self, kind, dts, covs, attitudes, rates=None):
        """
        Return the covariance after each of N rows, (N, 9), as the methods one by one.

        kind (N,) codes: 0 an absolute attitude (its covariance in covs (N, 3, 3)), 1 an
        increment, 2 a gyro step of dts[k] s, 3 a fused sample of dts[k] s (NaN: the first);
        attitudes (N, 4) the attitude after each row; rates (N,) the fused rows' rate norms.
        """
        n = len(kind)
        absolute = kind == 0
        step = np.where((kind == 2) | (kind == 3), np.nan_to_num(dts, nan=0.0), 0.0)
        r = core.to_matrix(attitudes, assume_unit=True) * np.where(kind == 2, step, 0.0)[
            :, None, None]
        # segments start at each absolute row; before the first, the state now goes on
        start = np.maximum.accumulate(np.where(absolute, np.arange(n), -1))
        time_c = np.cumsum(step)
        a_c = np.cumsum(r, axis=0)
        inside = start >= 0
        at = np.maximum(start, 0)
        # the sums from the segment's start (its absolute row adds nothing: dt 0, R 0)
        time = np.where(inside, time_c - time_c[at] + step[at], self.time + time_c)
        a = np.where(inside[:, None, None], a_c - a_c[at] + r[at], self.a + a_c)
        base = np.where(inside[:, None, None], covs[at], self.base)
        p = base + (self.noise * time + FLOOR)[:, None, None] * _EYE + self.bias * np.einsum(
            'kij,klj->kil', a, a)
        if self.walk:
            p = p + self._walk_rows(r, np.where(kind == 2, step, 0.0), a, time, inside, start)
        # the fused model from a fused row on, through the increments after it
        last = np.maximum.accumulate(np.where(kind != 1, np.arange(n), -1))
        fused = np.where(last >= 0, kind[np.maximum(last, 0)] == 3, self.fused_now)
        lowpass = self._rate_rows(kind == 3, dts, rates)
        if fused.any():
            p[fused] = _fused(base[fused, 2, 2], time[fused], self,
                              lowpass[fused]).reshape(-1, 3, 3)
        # the state after the last row
        self.time, self._a, self.base = float(time[-1]), a[-1].ravel().tolist(), base[-1].copy()
        self.fused_now = bool(fused[-1])
        return p.reshape(n, 9)

    def _rate_rows(self, fused, dts, rates):
        """
        Return the rate's low-pass after each row (N,), as fused() one row at a time.

        Over the fused rows (the others hold it), ``y_k = y_{k-1} + g_k (x_k - y_{k-1})``
        with ``g_k = 1 - exp(-dt_k / tau)``, one row at a time: a recurrence, run here in
        Python floats as fused() runs it (the same operations, so the same values; a run
        of rows costs about 0.3 us a row).
        """
        y = self.spin
        out = np.empty(len(fused))
        tau = FUSED_RATE_TAU
        x = [0.0] * len(fused) if rates is None else np.asarray(rates).tolist()
        for k, (on, dt) in enumerate(zip(fused.tolist(), np.asarray(dts).tolist())):
            if on:
                if not math.isfinite(dt) or y is None:
                    y = x[k]
                else:
                    y += -math.expm1(-dt / tau) * (x[k] - y)
            out[k] = math.nan if y is None else y
        self.spin = y
        return out

    def _walk_rows(self, r, step, a, time, inside, start):
        """
        Return the random walk's covariance after each row, (N, 3, 3); B and C go on.

        r (N, 3, 3) R dt of the gyro steps (0 elsewhere), step (N,) their dt, a (N, 3, 3)
        A after each row, time (N,) the time since the segment's start, inside (N,)
        whether a segment (an absolute row) started in these rows, start (N,) where.
        """
        dt = step[:, None, None]
        unit = r / np.where(dt > 0.0, dt, 1.0)             # R of each gyro step
        before = a - r                                      # A before each row
        d_b = before * dt + unit * (dt * dt / 2.0)
        cross = np.einsum('kij,klj->kil', before, unit)
        d_c = (np.einsum('kij,klj->kil', before, before) * dt
               + (cross + cross.transpose(0, 2, 1)) * (dt * dt / 2.0)
               + _EYE * (dt ** 3 / 3.0))
        at = np.maximum(start, 0)
        b_c, c_c = np.cumsum(d_b, axis=0), np.cumsum(d_c, axis=0)
        b = np.where(inside[:, None, None], b_c - b_c[at] + d_b[at], self._b + b_c)
        c = np.where(inside[:, None, None], c_c - c_c[at] + d_c[at], self._c + c_c)
        self._b, self._c = b[-1].copy(), c[-1].copy()
        return self.walk * (time[:, None, None] * np.einsum('kij,klj->kil', a, a)
                            - np.einsum('kij,klj->kil', a, b) - np.einsum('kij,klj->kil', b, a)
                            + c)


def inclination_variance(rate):
    """
    Return the fused model's inclination variance of the rate's low-pass (rad/s), rad^2.

    ``FUSED_INCLINATION^2 + s^2 + FLOOR``, s = FUSED_INCLINATION_RATE * rate at most pi: no
    angle error exceeds a half turn (and a rate the filter still accepts, up to its
    refusal bound, gives that, not an overflow to inf).
    """
    spread = np.minimum(FUSED_INCLINATION_RATE * np.nan_to_num(
        np.asarray(rate, dtype=np.float64)), math.pi)
    return FUSED_INCLINATION ** 2 + spread * spread + FLOOR


def _fused(heading_base, time, cov, rate):
    """Return the fused model's covariance(s) (..., 9): diag(incl^2, incl^2, heading^2)."""
    heading_base, time = np.asarray(heading_base), np.asarray(time)
    if cov.heading is not None:
        heading = np.broadcast_to(cov.heading, time.shape)
    else:
        heading = (heading_base + cov.noise * time + cov.bias * time * time
                   + cov.walk * time ** 3 / 3.0)
    out = np.zeros(time.shape + (9,))
    out[..., 0] = out[..., 4] = inclination_variance(rate)
    out[..., 8] = heading + FLOOR
    return out
