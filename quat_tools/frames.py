"""
Sensor frames: every input converted into the body frame {B} in the ENU base {A} (REP 103).

Free of ROS; used by the engine for one message and by the batch path for arrays, with
the same functions (``core`` broadcasts). The conversions, with quaternions scalar-first:

- ``input_convention`` ``ned_frd``: the input's base is NED and its body FRD. NED to ENU
  is ``(x, y, z) -> (y, x, -z)``, the rotation ``C_A = (0, 1/sqrt2, 1/sqrt2, 0)``; FLU to
  FRD is ``(x, y, z) -> (x, -y, -z)``, ``C_B = (0, 1, 0, 0)``. ``enu_flu``: both identity.
- ``mounting_rotation`` ``M = q_BS``: the sensor frame {S} in the body frame {B} (FLU).
- a tare ``T`` (``~/tare``): a rotation of the base applied to every output.

With ``L = T C_A`` and ``R = C_B M*`` (MATH 2.6.3: right-multiply for the body frame,
left-multiply for the base frame):

- an orientation q (a quaternion, a matrix, an Imu orientation) gives ``L q R``;
- a body-frame increment D gives ``R* D R`` (so that ``L (q D) R = (L q R)(R* D R)``), a
  base-frame one ``L D L*``;
- a gyro rate w (after subtracting ``gyro_bias``, which is in the input's sensor frame)
  gives ``rotate(R*, w)`` in the body frame, ``rotate(L, w)`` in the base frame;
- a body-frame vector v gives ``rotate(C_B*, v)`` (the convention only: a vector is in
  the body frame already, not the sensor's);
- for imu_mode fused (quat_tools.fusion), the gyro rate, the specific force and the
  magnetic field of the sensor go into the body frame as measured vectors:
  ``rotate(R*, w - bias)``, ``rotate(R*, a)``, ``rotate(R*, m)`` (the gyro is the sensor's
  whatever increment_frame says), and the fused attitude, already the body in the ENU
  base, takes the tare only: ``T q``.
- the sensor's calibrations come first, in its own frame (quat_tools.calibration finds
  them): a magnetic field m is ``A (m - b)`` (``magnetometer_matrix``,
  ``magnetometer_offset``), a specific force a is ``M (a - o)`` (``accel_matrix``,
  ``accel_offset``; also what attitude_imu and the gravity removal take, its covariance
  ``M C M^T``). At their defaults (identity, zero) they are not applied at all.
"""

import math

import numpy as np

from . import core
# the component formulas of core, for one message in Python floats (the arrays go through
# core.multiply and core.rotate, which use the same formulas): the same results either way
from .core.floats import hamilton, rotate_vector

IDENTITY = (1.0, 0.0, 0.0, 0.0)
_EYE9 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
NED_TO_ENU = (0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0)
FLU_TO_FRD = (0.0, 1.0, 0.0, 0.0)


class Frames:
    """
    The conversions of one set of parameters and tare (see the module docstring).

    Parameters
    ----------
    settings : quat_tools.parameters.Settings
        The parameters it reads: input_convention, mounting_rotation, gyro_bias,
        increment_frame, and the calibrations (magnetometer_offset, magnetometer_matrix,
        accel_offset, accel_matrix).
    tare : sequence of 4 float
        The tare rotation T, scalar-first (identity: no tare).

    """

    def __init__(self, settings, tare=IDENTITY):
        ned = settings.input_convention == 'ned_frd'
        c_base = NED_TO_ENU if ned else IDENTITY
        self.c_body = np.array(FLU_TO_FRD if ned else IDENTITY)
        mount = core.normalize(settings.mounting_rotation)
        self.tare = np.array(tare, dtype=np.float64)
        self.left = core.multiply(self.tare, c_base)
        self.right = core.multiply(self.c_body, core.conjugate(mount))
        self.bias = np.array(settings.gyro_bias, dtype=np.float64)
        self.body = settings.increment_frame == 'body'
        # the calibrations (None at their defaults): (offset, matrix), the magnetometer's
        # offset in microtesla as the magnetic_field input gives its readings
        self.field_calibration = _calibration(
            np.array(settings.magnetometer_offset) * 1e6, settings.magnetometer_matrix)
        self.force_calibration = _calibration(np.array(settings.accel_offset),
                                              settings.accel_matrix)
        self.identity = (np.array_equal(self.left, IDENTITY)
                         and np.array_equal(self.right, IDENTITY)
                         and not self.bias.any() and self.field_calibration is None
                         and self.force_calibration is None)
        # the same as tuples of floats, for one message
        self._l, self._r = tuple(self.left.tolist()), tuple(self.right.tolist())
        self._lc = tuple(core.conjugate(self.left).tolist())
        self._rc = tuple(core.conjugate(self.right).tolist())
        self._cc = tuple(core.conjugate(self.c_body).tolist())
        self._b = tuple(self.bias.tolist())
        self._t = tuple(self.tare.tolist())

    def attitude(self, q):
        """Return ``L q R`` of orientations q, (4,) or (N, 4)."""
        return core.multiply(core.multiply(self.left, q), self.right)

    def increment(self, d):
        """Return the increments d, (4,) or (N, 4), in the body or base frame."""
        if self.body:
            return core.multiply(core.multiply(core.conjugate(self.right), d), self.right)
        return core.multiply(core.multiply(self.left, d), core.conjugate(self.left))

    def rate(self, w):
        """Return gyro rates w, (3,) or (N, 3), less the bias, in the increment frame."""
        w = np.asarray(w, dtype=np.float64) - self.bias
        turn = core.conjugate(self.right) if self.body else self.left
        return core.rotate(turn, w, assume_unit=True)

    def vector(self, v):
        """Return body-frame vectors v, (3,) or (N, 3), in FLU."""
        return core.rotate(core.conjugate(self.c_body), v, assume_unit=True)

    def measured(self, v):
        """Return a sensor's measured vectors, (3,) or (N, 3), in {B} (the mounting only)."""
        return core.rotate(core.conjugate(self.right), v, assume_unit=True)

    def field(self, v):
        """Return magnetic fields (uT, the sensor's), (3,) or (N, 3), calibrated, in {B}."""
        return self.measured(_calibrated(self.field_calibration, v))

    def specific_force(self, v):
        """Return specific forces (the sensor's), (3,) or (N, 3), calibrated, in {B}."""
        return self.measured(_calibrated(self.force_calibration, v))

    def fused(self, values):
        """Return an Imu's (gyro, specific force) rows, (6,) or (N, 6), in the body frame."""
        values = np.asarray(values, dtype=np.float64)
        turn = core.conjugate(self.right)
        force = _calibrated(self.force_calibration, values[..., 3:])
        return np.concatenate([core.rotate(turn, values[..., :3] - self.bias, assume_unit=True),
                               core.rotate(turn, force, assume_unit=True)], axis=-1)

    def base_covariance(self, c, default):
        """
        Return an absolute input's covariance (9 values, or None: default 3x3) as L C L^T.

        L is the base conversion and tare (``left``): an error about the input's fixed
        axes is one about the output's turned by L; the mounting, on the body's side,
        does not turn it. Works for (9,) and for rows (N, 9), NaN rows taking default.
        """
        m = core.to_matrix(self.left, assume_unit=True)
        if c is None:
            c = default
        c = np.asarray(c, dtype=np.float64)
        if c.ndim == 2 and c.shape[-1] == 9:
            c = np.where(np.isnan(c[:, :1]), default.ravel(), c).reshape(-1, 3, 3)
        c = c.reshape(c.shape[:-1] + (3, 3)) if c.shape[-1] == 9 else c
        return m @ c @ m.T

    def tared(self, q):
        """Return fused attitudes q, (4,) or (N, 4), under the tare: ``T q``."""
        return core.multiply(self.tare, q)

    def tared_one(self, q):
        """Return one fused attitude (a tuple) under the tare, a tuple of floats."""
        return hamilton(self._t, q)

    def imu_motion(self, motion):
        """
        Return an Imu's motion values (see conversions.imu_values), (24,) or (N, 24), in FLU.

        Angular velocity less the bias and linear acceleration (calibrated first, see the
        module docstring) rotated by ``R*`` into the body frame, their covariances
        ``C -> M C M^T`` (M the matrix of ``R*``, after the calibration's for the
        acceleration); a covariance whose element 0 is -1 (REP 145: not provided) is kept
        as it is.
        """
        motion = np.array(motion, dtype=np.float64)
        if self.identity:
            return motion
        turn = core.conjugate(self.right)
        m = core.to_matrix(turn, assume_unit=True)
        out = motion.copy()
        out[..., 0:3] = core.rotate(turn, motion[..., 0:3] - self.bias, assume_unit=True)
        out[..., 12:15] = self.specific_force(motion[..., 12:15])
        calibration = (m if self.force_calibration is None
                       else m @ self.force_calibration[1])
        for at, turned in ((3, m), (15, calibration)):
            cov = motion[..., at:at + 9].reshape(motion.shape[:-1] + (3, 3))
            rotated = (turned @ cov @ turned.T).reshape(motion.shape[:-1] + (9,))
            given = (motion[..., at] != -1.0)[..., None]
            out[..., at:at + 9] = np.where(given, rotated, motion[..., at:at + 9])
        return out

    def convert_one(self, effect, value):
        """Return one input's value (a tuple of floats) converted, as a tuple of floats."""
        if effect == 'attitude':
            return hamilton(hamilton(self._l, value), self._r)
        if effect == 'increment':
            if self.body:
                return hamilton(hamilton(self._rc, value), self._r)
            return hamilton(hamilton(self._l, value), self._lc)
        if effect in ('rate', 'fused'):
            b = self._b
            w = (value[0] - b[0], value[1] - b[1], value[2] - b[2])
            if effect == 'rate':
                return rotate_vector(self._rc if self.body else self._l, w)
            # the gyro (a sensor's: always the body's) and the specific force
            force = _calibrated_one(self.force_calibration, value[3:])
            return rotate_vector(self._rc, w) + rotate_vector(self._rc, force)
        if effect == 'magnetic':
            return rotate_vector(self._rc, _calibrated_one(self.field_calibration, value))
        if effect == 'measured':
            return rotate_vector(self._rc, value)
        return rotate_vector(self._cc, value)

    def convert(self, effect, value):
        """Return an input's values (arrays of rows) converted, by its effect."""
        if effect == 'attitude':
            return self.attitude(value)
        if effect == 'increment':
            return self.increment(value)
        if effect == 'rate':
            return self.rate(value)
        if effect == 'fused':
            return self.fused(value)
        if effect == 'magnetic':
            return self.field(value)
        if effect == 'measured':
            return self.measured(value)
        return self.vector(value)

    def untared(self, q):
        """Return the attitude before the tare of an output q: ``T* q``."""
        return core.multiply(core.conjugate(self.tare), q)


def _calibration(offset, matrix):
    """Return a sensor calibration (offset (3,), matrix (3, 3)), or None at the defaults."""
    if not np.any(offset) and tuple(matrix) == _EYE9:
        return None
    return np.asarray(offset, dtype=np.float64), np.array(matrix, dtype=np.float64).reshape(3, 3)


def _calibrated(calibration, v):
    """Return readings v, (3,) or (N, 3), as ``matrix (v - offset)``; v itself at none."""
    if calibration is None:
        return v
    offset, matrix = calibration
    return (np.asarray(v, dtype=np.float64) - offset) @ matrix.T


def _calibrated_one(calibration, v):
    """Return one reading (3 floats) calibrated, a tuple of floats (the same products)."""
    if calibration is None:
        return v
    return tuple(_calibrated(calibration, v).tolist())


# NED from ENU, (x, y, z) -> (y, x, -z), and FRD from FLU, (x, y, z) -> (x, -y, -z): each its
# own inverse (and transpose)
_P = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_F = np.diag([1.0, -1.0, -1.0])


class OutputConvention:
    """
    The outputs' convention (``output_convention``): REP 103 as computed, or NED / FRD.

    For ``ned_frd`` (PX4, MAVROS): the attitude ``C_A* q C_B`` (the inverse of the input
    conversion; ``C_A``, ``C_B`` as above), so that a level body nose north is the
    identity; its matrix ``P R F``; RPY ``(roll, -pitch, pi/2 - yaw)`` of the continuous
    REP 103 RPY (the same multi-turn angles, in NED's sense); base-frame vectors ``P v``,
    body-frame vectors ``F v``, covariances ``P C P`` and ``F C F``. Each method takes one
    value (a tuple) or rows (arrays), and returns what it took for ``enu_flu``.
    """

    def __init__(self, settings):
        self.ned = settings.output_convention == 'ned_frd'
        self._a = np.array(NED_TO_ENU)
        self._b = np.array(FLU_TO_FRD)

    def attitude(self, q):
        """Return q (w, x, y, z), (4,) or (N, 4), in the outputs' convention."""
        if not self.ned:
            return q
        out = core.multiply(core.multiply(core.conjugate(self._a), q), self._b)
        return tuple(out.tolist()) if isinstance(q, tuple) else out

    def rpy(self, rpy):
        """Return a continuous roll, pitch, yaw (3,) or (N, 3) in the outputs' sense."""
        if not self.ned:
            return rpy
        if isinstance(rpy, tuple):
            return (rpy[0], -rpy[1], math.pi / 2 - rpy[2])
        rpy = np.asarray(rpy)
        return np.stack([rpy[..., 0], -rpy[..., 1], math.pi / 2 - rpy[..., 2]], axis=-1)

    def matrix(self, m):
        """Return R (9 values row-major, or (N, 9)) in the outputs' convention."""
        if not self.ned:
            return m
        out = (_P @ np.asarray(m, dtype=np.float64).reshape(-1, 3, 3) @ _F).reshape(-1, 9)
        return tuple(out[0].tolist()) if isinstance(m, tuple) else out

    def base(self, v):
        """Return base-frame vectors (3,) or (N, 3) in the outputs' base."""
        if not self.ned:
            return v
        out = np.asarray(v, dtype=np.float64)[..., [1, 0, 2]] * [1.0, 1.0, -1.0]
        return tuple(out.tolist()) if isinstance(v, tuple) else out

    def body(self, v):
        """Return body-frame vectors (3,) or (N, 3) in the outputs' body."""
        if not self.ned:
            return v
        out = np.asarray(v, dtype=np.float64) * [1.0, -1.0, -1.0]
        return tuple(out.tolist()) if isinstance(v, tuple) else out

    def base_covariance(self, c):
        """Return covariances (9,) or (N, 9) about the base axes in the outputs' base."""
        return self._turned(c, _P)

    def motion(self, motion):
        """Return an Imu's motion values (24,) or (N, 24) (see imu_motion) in the body."""
        if not self.ned:
            return motion
        out = np.array(motion, dtype=np.float64)
        for at in (0, 12):
            out[..., at:at + 3] = self.body(out[..., at:at + 3])
        for at in (3, 15):
            given = (out[..., at] != -1.0)[..., None]          # REP 145's -1 stays
            out[..., at:at + 9] = np.where(given, self._turned(out[..., at:at + 9], _F),
                                           out[..., at:at + 9])
        return out

    def _turned(self, c, m):
        if not self.ned:
            return c
        out = (m @ np.asarray(c, dtype=np.float64).reshape(-1, 3, 3) @ m).reshape(
            np.shape(c))
        return tuple(out.tolist()) if isinstance(c, tuple) else out


def tare_rotation(q, mode):
    """
    Return the tare T that makes ``T q`` level-heading (yaw 0) or the identity.

    ``mode`` ``yaw``: ``T = Rz(-yaw(q))``, roll and pitch kept; ``full``: ``T = q*``.
    """
    if mode == 'full':
        return core.conjugate(core.normalize(q))
    yaw = float(core.to_rpy(q)[2])
    return core.from_axis_angle([0.0, 0.0, 1.0], -yaw)


class GyroCapture:
    """
    A running ``~/capture_gyro_bias``: gyro rates averaged over a duration.

    The rates are taken as received (in the input's sensor frame), by their stamps.

    ``add(t_ns, omega)`` returns None while collecting and the result once the samples
    span ``duration``: ``(bias (3,) or None, message)``; the bias is None (and the message
    says why) when a per-axis standard deviation exceeds ``max_std``.
    """

    def __init__(self, duration_s, max_std):
        self.duration_ns = int(duration_s * 1e9)
        self.max_std = max_std
        self.samples = []
        self.first = None

    def add(self, t_ns, omega):
        """Collect one rate; return the result when the span is complete, else None."""
        if self.first is None:
            self.first = t_ns
        self.samples.append(tuple(omega))
        if t_ns - self.first < self.duration_ns:
            return None
        rates = np.array(self.samples)
        mean, std = rates.mean(axis=0), rates.std(axis=0)
        span = (t_ns - self.first) * 1e-9
        if std.max() > self.max_std:
            return None, (f'the sensor moved: per-axis std {std.round(6).tolist()} rad/s > '
                          f'bias_capture_max_std {self.max_std:g} over {len(rates)} samples '
                          f'({span:.3f} s); gyro_bias unchanged')
        return mean, (f'gyro_bias = {mean.tolist()} rad/s: the mean of {len(rates)} samples '
                      f'over {span:.3f} s (per-axis std {std.round(6).tolist()})')


class StaticMountings:
    """
    The sensor frames' mountings in the body frame, from static transforms (mounting_from_tf).

    A transform parent -> child (as in a tf2_msgs/TFMessage on /tf_static: the child's
    rotation in the parent, scalar-first) is kept as the child's link to its parent; a
    sensor frame's mounting ``q_BS`` is the product along its links up to body_frame
    (MATH 2.6.3: ``q_BS = q_BP q_PS``), as tf2 chains static transforms. Static means
    static: a link given again with another parent or rotation is refused, the first kept.
    """

    # a rotation given again differs from the first by rounding only within this (both
    # signs of the quaternion are the same rotation)
    SAME = 1e-12

    def __init__(self, body_frame):
        self.body_frame = body_frame
        self.links = {}                 # child: (parent, (w, x, y, z) of child in parent)

    def add(self, parent, child, q):
        """Add one static transform; return None, or why it is refused (a change)."""
        known = self.links.get(child)
        if known is None:
            self.links[child] = (parent, tuple(q))
            return None
        if known[0] == parent and self.same(known[1], q):
            return None
        return (f'the mounting of {child!r} changed: {known[0]} -> {child} was '
                f'{list(known[1])}, now {parent} -> {child} {list(q)}; static transforms '
                'do not change (the first is kept)')

    @classmethod
    def same(cls, p, q):
        """Return whether p and q (4 floats) are the same rotation, to rounding."""
        dot = abs(sum(a * b for a, b in zip(p, q)))
        norms = math.sqrt(sum(a * a for a in p) * sum(b * b for b in q))
        return abs(norms - dot) <= cls.SAME * norms

    def mounting(self, frame):
        """Return q_BS of a sensor frame (4 floats, as given), or None if not known."""
        if frame == self.body_frame:
            return IDENTITY
        q, seen = None, set()
        while frame != self.body_frame:
            if frame in seen or frame not in self.links:
                return None
            seen.add(frame)
            frame, q_link = self.links[frame]
            # one link: the transform's own numbers, as mounting_rotation would give them
            q = q_link if q is None else hamilton(q_link, q)
        return q
