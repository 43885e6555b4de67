"""
The inputs of attitude_node: one definition per kind, free of ROS.

Each input is one class here, and everything about it is in that class: its name (the
node's relative topic name, the bag tool's default topic), its message type, its decoder
for one serialized message and for a block of them, its checks for one message and, side by
side, the same checks as a row mask for a block, and how an accepted message moves the
tracker (``effect``). ``INPUTS`` lists them; the engine, the node's subscriptions, the bag
tool's topic table and the docs take them from there.

Where a rule is one comparison, it is written once as a function of scalars or arrays
alike (``own_frame``, ``gives_orientation``, ``matrix_layout_fits``, ``dt_fits``), and
both paths call it. The per-message check raises ``Rejected`` (or a core error) with the
evidence; the row mask marks the rows that are *plainly* acceptable, which the batch path
applies as arrays; every other row goes through the per-message check at its place, so a
mask that is too strict costs speed, never a different answer.
"""

import math
from typing import NamedTuple

import numpy as np

from . import conversions as conv, core
from .fusion import FILTER_LIMIT

# Vectors with no component beyond this rotate without any intermediate overflow, and
# rates below this integrate over any dt <= imu_max_dt without overflow (the batch path
# takes rows within these plainly; the per-message check decides the others).
PLAIN_VECTOR = 1e300
PLAIN_RATE = 1e150
# A magnetic field (tesla) with no component beyond this is far inside the filter's limit
# (FILTER_LIMIT, in microtesla) whatever the mounting turns it by.
PLAIN_FIELD = 1e90
# The effects of the inputs that move the attitude (the others: a vector rotated, a
# magnetometer sample, a mounting; they give no attitude of their own).
MOVING = ('attitude', 'increment', 'rate', 'fused')


class Rejected(Exception):
    """A message the engine refused; nothing changed. ``reason`` is a stable count key."""

    def __init__(self, topic, reason, detail):
        super().__init__(f'{topic}: {reason}: {detail}')
        self.topic = topic
        self.reason = reason
        self.detail = detail


class Ignored(Rejected):
    """
    A message that is not for this node (a TFMessage without its transform); nothing changed.

    Counted apart from rejections (``InputStats.ignored``) and not warned about: a /tf
    topic carries every transform of the robot.
    """


class Queued(Rejected):
    """
    A vector newer than every attitude (vector_timing stamp): it waits for a later one.

    Counted as ``InputStats.queued`` until the attitude that passes its stamp releases it
    (then accepted) or vector_timeout expires it (then rejected as ``future``).
    """


class Block(NamedTuple):
    """
    The messages of one input in a block, decoded as arrays.

    ``stamps`` (n,) int64 header stamps (the clock for inputs without a header); ``values``
    (n, k) float64 what the tracker takes (quaternions (w, x, y, z), vectors, rates);
    ``plain`` (n,) bool the rows the message alone shows plainly acceptable; ``times``
    (n,) int64 the time of each row for the IMU dt (its stamp, or the clock if zero).
    """

    stamps: np.ndarray
    values: np.ndarray
    plain: np.ndarray
    times: np.ndarray


# -- the rules written once, for one message and for arrays -------------------------------

def own_frame(frame_id, body_frame):
    """Return whether a vector's frame_id is acceptable: empty or body_frame."""
    return frame_id in ('', body_frame)


def gives_orientation(covariance0):
    """REP 145: orientation_covariance[0] == -1 means the IMU gives no orientation."""
    return covariance0 != -1.0


def matrix_layout_fits(count, sizes, data_offset):
    """Return whether a Float64MultiArray is a 3x3 matrix: 9 values, dims [] or [3, 3]."""
    return count == 9 and list(sizes) in ([], [3, 3]) and data_offset == 0


def known_covariance(c):
    """Return a covariance (9 floats) unless it is None, zero or not finite (unknown)."""
    if c is None or not any(c) or not all(map(math.isfinite, c)):
        return None
    return c


def known_rows(c):
    """Return covariance rows (N, 9) with the unknown ones (zero, not finite) NaN."""
    unknown = ~(c != 0.0).any(axis=1) | ~np.isfinite(c).all(axis=1)
    c[unknown] = np.nan
    return c


def acceleration_fits(norm, max_acc):
    """Return whether a specific force's norm (m/s^2; float or array) is fused: (0, max]."""
    return (norm > 0.0) & (norm <= max_acc)


def dt_fits(dt, max_dt):
    """Return whether a gyro step dt (s; float or array) is integrated: 0 < dt <= max_dt."""
    return (dt > 0.0) & (dt <= max_dt)


# the motion values of an Imu (conversions.imu_values: 24 after the orientation's
# covariance), by field: where each starts and how many
MOTION_FIELDS = (('angular_velocity', 0, 3), ('angular_velocity_covariance', 3, 9),
                 ('linear_acceleration', 12, 3), ('linear_acceleration_covariance', 15, 9))


def copied_motion(settings):
    """
    Return the motion fields of an imu message an output copies or turns (names), or ().

    attitude_imu copies all four (publish_imu); acceleration_world turns the specific
    force (publish_acceleration_world). A value copied to an output is checked first: a
    non-finite one refuses the message (``non_finite``), never published as NaN.
    """
    if settings.publish_imu:
        return tuple(name for name, _, _ in MOTION_FIELDS)
    if settings.publish_acceleration_world:
        return ('linear_acceleration',)
    return ()


def motion_problem(motion, fields):
    """Return the first named field of motion (24 floats) that is not finite, or None."""
    for name, at, size in MOTION_FIELDS:
        if name in fields and not all(map(math.isfinite, motion[at:at + size])):
            return name, list(motion[at:at + size])
    return None


def motion_rows_fit(motion, fields):
    """Return the rows (N,) of motion (N, 24) whose copied fields are all finite."""
    ok = np.ones(len(motion), dtype=bool)
    for name, at, size in MOTION_FIELDS:
        if name in fields:
            ok &= np.isfinite(motion[:, at:at + size]).all(axis=1)
    return ok


# -- the inputs ---------------------------------------------------------------------------

def per_message(n):
    """Return the Block of n messages none of which is plain: feed() takes each alone."""
    zeros = np.zeros(n, dtype=np.int64)
    return Block(zeros, np.zeros((n, 4)), np.zeros(n, dtype=bool), zeros)


class Input:
    """The interface of an input kind (see the module docstring)."""

    name = ''
    msgtype = ''            # the default message type (the node subscribes with it)
    description = ''
    topic = None            # the node's topic if not its relative name (an absolute one)
    latched = False         # the node subscribes transient local (as tf2 does /tf_static)
    # under mounting_from_tf, header.frame_id is the sensor frame whose mounting applies
    # (imu, magnetic_field; a vector in a frame other than body_frame)
    sensor_frame = False
    needs = ''              # the parameters under which its messages are used, if any

    def used(self, settings):
        """
        Return whether the run uses this input's messages under these settings.

        A message of an input not used is Ignored and nothing of it is converted (a
        magnetometer without use_magnetometer, static transforms without mounting_from_tf).
        """
        return True

    def subscribed(self, settings):
        """Return whether the node subscribes to (and the bag tool reads) this input."""
        return True

    def moves(self, settings):
        """Return whether an accepted message moves the attitude (gives an attitude output)."""
        return self.effect(settings) in MOVING

    @property
    def msgtypes(self):
        """Return every message type this input reads (the default first)."""
        return (self.msgtype,)

    def msgtype_for(self, settings):
        """Return the message type the node subscribes with under these settings."""
        return self.msgtype

    def may_read(self, topic):
        """Return whether a topic of a type this input reads may be mapped to it (info)."""
        return True

    def effect(self, settings):
        """Return how an accepted message moves the tracker: attitude, increment, rate, vector."""
        raise NotImplementedError

    def decode(self, raw, settings, tracker, now):
        """
        Decode and check one serialized message; return (stamp_ns, value, time_ns).

        Raises conv.CdrError for bytes that are not a message of this type, Rejected or a
        core.QuatToolsError for a message the rules refuse. value is what the tracker
        takes: a unit quaternion for attitude and increment, a vector, a rate. time_ns is
        the row's time for the IMU dt: its stamp, or the clock ``now()`` if that is zero.
        """
        raise NotImplementedError

    def decode_rows(self, raws, times_ns, settings, tracker):
        """Decode a block of serialized messages; return a Block (see there)."""
        raise NotImplementedError

    def covariance(self, raw, settings):
        """
        Return the covariance an accepted absolute attitude carries (9 floats), or None.

        About the fixed axes of the input's base, rad^2 (quat_tools.covariance); None where
        the message carries none, or a zero one (REP 145: unknown).
        """
        return None

    def covariance_rows(self, raws, settings):
        """Return covariance() of each message, (N, 9), NaN where None."""
        return np.full((len(raws), 9), np.nan)

    def _covariance_rows(self, decoded, raws, settings):
        """Return covariance_rows from decoded (fits, values) rows or None (none carried)."""
        out = np.full((len(raws), 9), np.nan)
        if decoded is not None:
            fits, values = decoded
            out[fits] = values[fits]
            for j in np.flatnonzero(~fits):       # another layout: one by one
                c = self.covariance(raws[j], settings)
                if c is not None:
                    out[j] = c
        return known_rows(out)


class Increment(Input):
    """An incremental rotation, composed in increment_frame."""

    name = 'increment'
    msgtype = 'geometry_msgs/msg/QuaternionStamped'
    description = 'incremental rotation, composed in increment_frame'

    def effect(self, settings):
        return 'increment'

    def decode(self, raw, settings, tracker, now):
        stamp, _, q = conv.decode_quaternion_stamped(raw)
        return stamp, tracker.unit_quaternion(q, self.name), stamp

    def decode_rows(self, raws, times_ns, settings, tracker):
        fits, stamps, values = conv.decode_quaternion_stamped_rows(raws)
        return Block(stamps, values, fits & tracker.accepts(values), stamps)


# The message types an orientation comes in, by the names orientation_type takes: the
# stamped quaternion, the pose types (their pose's orientation), and /tf.
TF_MESSAGE = 'tf2_msgs/msg/TFMessage'
ORIENTATION_TYPES = {t.rsplit('/', 1)[1]: t for t in (*conv.POSE_LAYOUTS, TF_MESSAGE)}


def orientation_type_of(msgtype):
    """Return the orientation_type name of a full message type name, or None."""
    name = msgtype.rsplit('/', 1)[-1]
    return name if ORIENTATION_TYPES.get(name) == msgtype else None


class Orientation(Input):
    """
    An absolute attitude; replaces the state.

    In any of ORIENTATION_TYPES (``settings.orientation_type``): a QuaternionStamped, the
    orientation of a pose (PoseStamped, PoseWithCovarianceStamped, TransformStamped,
    Odometry), or of the transform base_frame -> body_frame in a TFMessage (the last one
    if a message holds several; a message without one is Ignored).
    """

    name = 'orientation'
    msgtype = ORIENTATION_TYPES['QuaternionStamped']
    description = ('absolute attitude; replaces the state (the message type: '
                   'orientation_type)')

    @property
    def msgtypes(self):
        return tuple(ORIENTATION_TYPES.values())

    def msgtype_for(self, settings):
        return ORIENTATION_TYPES[settings.orientation_type]

    def effect(self, settings):
        return 'attitude'

    def decode(self, raw, settings, tracker, now):
        stamp, q = self.recorded(raw, settings)
        return stamp, tracker.unit_quaternion(q, self.name), stamp

    def recorded(self, raw, settings):
        """Return (stamp_ns, (w, x, y, z) as in the message, not yet checked) of one message."""
        msgtype = ORIENTATION_TYPES[settings.orientation_type]
        if msgtype != TF_MESSAGE:
            stamp, _, _, q = conv.decode_orientation(raw, msgtype)
            return stamp, q
        transforms = conv.decode_tf_message(raw)
        frames = (settings.base_frame, settings.body_frame)
        mine = [t for t in transforms if t[1:3] == frames]
        if not mine:
            raise Ignored(self.name, 'other_transforms',
                          f'no {settings.base_frame} -> {settings.body_frame} transform '
                          f'among the {len(transforms)} of the message')
        stamp, _, _, q = mine[-1]
        return stamp, q

    def covariance(self, raw, settings):
        msgtype = ORIENTATION_TYPES[settings.orientation_type]
        if msgtype == TF_MESSAGE:
            return None
        return known_covariance(conv.decode_pose_covariance(raw, msgtype))

    def covariance_rows(self, raws, settings):
        msgtype = ORIENTATION_TYPES[settings.orientation_type]
        decoded = (None if msgtype == TF_MESSAGE
                   else conv.decode_pose_covariance_rows(raws, msgtype))
        return self._covariance_rows(decoded, raws, settings)

    def decode_rows(self, raws, times_ns, settings, tracker):
        msgtype = ORIENTATION_TYPES[settings.orientation_type]
        if msgtype == TF_MESSAGE:
            return per_message(len(raws))
        fits, stamps, values = conv.decode_orientation_rows(raws, msgtype)
        return Block(stamps, values, fits & tracker.accepts(values), stamps)


class RotationMatrix(Input):
    """An absolute attitude as the 9 values of R (Float64MultiArray, no header)."""

    name = 'rotation_matrix'
    msgtype = 'std_msgs/msg/Float64MultiArray'
    description = 'absolute attitude as the 9 values of R, in matrix_order'

    def effect(self, settings):
        return 'attitude'

    def decode(self, raw, settings, tracker, now):
        # more dims than a 3x3 layout or another count than 9 are refused from the length
        # fields (conv.CdrSizeError), before a value is read
        dims, offset, data = conv.decode_float64_multiarray(raw, max_dims=2, size=9)
        sizes = [int(size) for size, _ in dims]
        if not matrix_layout_fits(len(data), sizes, offset):
            raise Rejected(self.name, 'wrong_layout',
                           f'layout must be empty or 3x3 with data_offset 0, got dims '
                           f'{sizes} and data_offset {offset}')
        m = np.array(data, dtype=np.float64).reshape(3, 3)
        if settings.matrix_order == 'column_major':
            m = m.T
        q = core.from_matrix(m, atol=settings.matrix_tolerance)
        # no header: stamped with the clock (the node clock live, the bag time offline)
        t = now()
        return t, tuple(q.tolist()), t

    def decode_rows(self, raws, times_ns, settings, tracker):
        fits, dims, offset, data = conv.decode_float64_multiarray_rows(raws, size=9)
        sizes = [int(size) for size, _ in dims]
        if not matrix_layout_fits(data.shape[1], sizes, offset):
            fits[:] = False                  # the per-message check rejects these
        n = len(raws)
        m = data[:, :9].reshape(-1, 3, 3) if fits.any() else np.zeros((n, 3, 3))
        if settings.matrix_order == 'column_major':
            m = m.transpose(0, 2, 1)
        plain = fits & core.is_rotation(m, settings.matrix_tolerance)
        values = np.zeros((n, 4))
        if plain.any():
            values[plain] = core.from_matrix(m[plain], atol=settings.matrix_tolerance)
        return Block(times_ns, values, plain, times_ns)


class Imu(Input):
    """A sensor_msgs/Imu: its gyro rate, its orientation, or both fused (imu_mode)."""

    name = 'imu'
    msgtype = 'sensor_msgs/msg/Imu'
    sensor_frame = True
    description = ('angular_velocity integrated over the stamps (imu_mode angular_velocity),'
                   ' the orientation as an absolute attitude (imu_mode orientation), or '
                   'the gyro and accelerometer fused (imu_mode fused)')

    def effect(self, settings):
        return {'angular_velocity': 'rate', 'orientation': 'attitude',
                'fused': 'fused'}[settings.imu_mode]

    def decode(self, raw, settings, tracker, now):
        stamp, _, q, cov0, omega, acc = conv.decode_imu(raw)
        copied = copied_motion(settings)
        if copied:
            problem = motion_problem(conv.decode_imu_motion(raw), copied)
            if problem is not None:
                field, values = problem
                raise Rejected(self.name, 'non_finite', f'{field} has non-finite entries '
                               f'(an output copies it): {values}')
        if settings.imu_mode == 'orientation':
            if not gives_orientation(cov0):
                raise Rejected(self.name, 'no_orientation',
                               'orientation_covariance[0] == -1: the IMU gives no '
                               'orientation (REP 145); use imu_mode angular_velocity')
            return stamp, tracker.unit_quaternion(q, 'imu orientation'), stamp
        if not all(map(math.isfinite, omega)):
            raise Rejected(self.name, 'non_finite',
                           f'angular velocity has non-finite entries: {list(omega)}')
        # the time of a rate: its stamp, or the clock for a zero stamp
        t = stamp if stamp else now()
        if settings.imu_mode == 'angular_velocity':
            return stamp, tuple(omega), t
        if not all(map(math.isfinite, acc)):
            raise Rejected(self.name, 'non_finite',
                           f'linear acceleration has non-finite entries: {list(acc)}')
        x, y, z = acc
        norm = math.sqrt(x * x + y * y + z * z) if max(map(abs, acc)) < 1e150 else math.inf
        if not acceleration_fits(norm, settings.fusion_max_acc):
            raise Rejected(self.name, 'bad_acceleration',
                           f'|linear acceleration| = {norm:.6g} m/s^2 is not in (0, '
                           f'fusion_max_acc = {settings.fusion_max_acc:g}]')
        return stamp, tuple(omega) + tuple(acc), t

    def decode_rows(self, raws, times_ns, settings, tracker):
        fits, stamps, q, cov0, omega, acc = conv.decode_imu_rows(raws)
        copied = copied_motion(settings)
        if copied:
            motion_fits, motion = conv.decode_imu_motion_rows(raws)
            fits = fits & motion_fits & motion_rows_fit(motion, copied)
        if settings.imu_mode == 'orientation':
            return Block(stamps, q, fits & gives_orientation(cov0) & tracker.accepts(q),
                         stamps)
        times = np.where(stamps != 0, stamps, times_ns)
        plain = fits & (np.abs(omega) < PLAIN_RATE).all(axis=1)
        if settings.imu_mode == 'angular_velocity':
            return Block(stamps, omega, plain, times)
        x, y, z = acc[:, 0], acc[:, 1], acc[:, 2]
        with np.errstate(over='ignore', invalid='ignore'):
            norms = np.sqrt(x * x + y * y + z * z)
        plain &= (np.abs(acc) < 1e150).all(axis=1) & acceleration_fits(
            norms, settings.fusion_max_acc)
        return Block(stamps, np.concatenate([omega, acc], axis=1), plain, times)

    def covariance(self, raw, settings):
        if settings.imu_mode != 'orientation':
            return None
        return known_covariance(conv.decode_imu_orientation_covariance(raw))

    def covariance_rows(self, raws, settings):
        decoded = (conv.decode_imu_orientation_covariance_rows(raws)
                   if settings.imu_mode == 'orientation' else None)
        return self._covariance_rows(decoded, raws, settings)

    @staticmethod
    def step_problem(omega, dt, max_dt):
        """Return why a rate cannot be integrated over dt (s), as (reason, detail), or None."""
        if not dt_fits(dt, max_dt):
            return 'bad_dt', f'dt = {dt:.6g} s is not in (0, imu_max_dt = {max_dt:g}]'
        if not math.isfinite(math.hypot(*omega) * dt):
            return 'non_finite', (f'|angular velocity| * dt overflows float64: '
                                  f'{list(omega)}, dt = {dt:.6g} s')
        return None


class Vector(Input):
    """A body-frame vector, rotated into the base frame."""

    name = 'vector'
    msgtype = 'geometry_msgs/msg/Vector3Stamped'
    description = ('a body-frame vector, rotated into the base frame; a non-empty frame_id '
                   'other than body_frame is rejected, unless mounting_from_tf gives its '
                   'mounting')
    sensor_frame = True

    def effect(self, settings):
        return 'vector'

    def decode(self, raw, settings, tracker, now):
        stamp, frame, v = conv.decode_vector3_stamped(raw)
        if not (own_frame(frame, settings.body_frame) or settings.mounting_from_tf):
            raise Rejected(self.name, 'foreign_frame', f'frame_id {frame!r} is not '
                           f'body_frame {settings.body_frame!r}')
        if not all(map(math.isfinite, v)):
            raise Rejected(self.name, 'non_finite', f'vector has non-finite entries: '
                           f'{list(v)}')
        if not math.isfinite(math.hypot(*v)):
            raise Rejected(self.name, 'overflow', f'the length of {list(v)} overflows '
                           'float64, so its rotation would')
        return stamp, tuple(v), stamp

    def decode_rows(self, raws, times_ns, settings, tracker):
        fits, stamps, values, frame = conv.decode_vector3_stamped_rows(raws)
        plain = fits & own_frame(frame, settings.body_frame) & (
            np.abs(values) < PLAIN_VECTOR).all(axis=1)
        return Block(stamps, values, plain, stamps)


class MagneticField(Input):
    """A sensor_msgs/MagneticField: the heading of imu_mode fused (use_magnetometer)."""

    name = 'magnetic_field'
    msgtype = 'sensor_msgs/msg/MagneticField'
    sensor_frame = True
    needs = '-p imu_mode:=fused -p use_magnetometer:=true'
    description = ('the magnetic field (tesla, the sensor frame of the imu input): the '
                   'absolute heading of imu_mode fused with use_magnetometer; used by the '
                   'next imu message, no output of its own')

    def effect(self, settings):
        return 'magnetic'

    def used(self, settings):
        return settings.imu_mode == 'fused' and settings.use_magnetometer

    def not_used(self):
        """Return the Ignored of a message when the magnetometer is not used."""
        return Ignored(self.name, 'not_used', 'the magnetometer is used by imu_mode fused '
                       'with use_magnetometer true only')

    def decode(self, raw, settings, tracker, now):
        stamp, _, field = conv.decode_magnetic_field(raw)
        if not self.used(settings):
            raise self.not_used()
        if not all(map(math.isfinite, field)):
            raise Rejected(self.name, 'non_finite',
                           f'magnetic field has non-finite entries: {list(field)}')
        if not any(field):
            raise Rejected(self.name, 'zero_norm', 'magnetic field is zero')
        if not math.hypot(*field) * 1e6 < FILTER_LIMIT:
            raise Rejected(self.name, 'overflow', f'|magnetic field| of {list(field)} T is '
                           f'not below {FILTER_LIMIT:g} uT, the most the filter computes with')
        # microtesla: the filter's thresholds are relative, the numbers of order 50
        return stamp, tuple(f * 1e6 for f in field), stamp

    def decode_rows(self, raws, times_ns, settings, tracker):
        fits, stamps, field = conv.decode_magnetic_field_rows(raws)
        if not self.used(settings):          # all ignored, whatever they hold
            return Block(stamps, field, fits, stamps)
        plain = fits & (field != 0.0).any(axis=1) & (np.abs(field) < PLAIN_FIELD).all(axis=1)
        return Block(stamps, np.where(plain[:, None], field, 0.0) * 1e6, plain, stamps)


class TfStatic(Input):
    """The robot's static transforms: the sensor frames' mountings (mounting_from_tf)."""

    name = 'tf_static'
    msgtype = TF_MESSAGE
    description = ('static transforms (tf2_msgs/TFMessage, transient local as tf2 has them):'
                   ' the mountings of the sensor frames under mounting_from_tf; no output '
                   'of its own')
    topic = '/tf_static'
    latched = True
    needs = '-p mounting_from_tf:=true'

    def used(self, settings):
        return settings.mounting_from_tf

    def subscribed(self, settings):
        return self.used(settings)

    def may_read(self, topic):
        # the dynamic /tf (joint states, odometry) changes: taken for mountings, every
        # change would be refused as mounting_changed; a static tree under another name
        # ends as tf2's does
        return topic.rstrip('/').endswith('tf_static')

    def effect(self, settings):
        return 'mounting'

    def decode(self, raw, settings, tracker, now):
        transforms = conv.decode_tf_message(raw)
        if not settings.mounting_from_tf:
            raise Ignored(self.name, 'not_used', 'static transforms are read under '
                          'mounting_from_tf true only')
        links = []
        for _, parent, child, q in transforms:
            # checked as an attitude is, kept as given (mounting_rotation is normalized
            # where it is used, and so is this)
            tracker.unit_quaternion(q, f'the transform {parent} -> {child}')
            links.append((parent, child, q))
        return max((t[0] for t in transforms), default=0), tuple(links), 0

    def decode_rows(self, raws, times_ns, settings, tracker):
        return per_message(len(raws))


INPUTS = {i.name: i for i in (Orientation(), RotationMatrix(), Increment(), Imu(), Vector(),
                              MagneticField(), TfStatic())}
NAMES = tuple(INPUTS)


def readers_of(msgtype, topic):
    """Return the names of the inputs a topic of msgtype may be mapped to (info, errors)."""
    return [name for name, source in INPUTS.items()
            if msgtype in source.msgtypes and source.may_read(topic)]
