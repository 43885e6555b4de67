"""
The outputs of attitude_node, free of ROS: which are on, and their serialized messages.

``OUTPUTS`` lists every output once: its name, its topic (relative, so that namespaces and
remapping work, except ``/tf``, which tf2 requires absolute), its message type, what it is
published for (a new attitude, or a rotated vector), the parameter that switches it, and
its encoders for one message and for a block of rows, side by side. ``OutputPolicy``
applies the parameters: the node publishes the (name, bytes) pairs that ``messages``
returns for an engine Output, and the bag tool stores the rows that ``rows`` returns for a
batch, so both give the same bytes. An output published with only some attitudes names
its rule (``gate``: one class each, its per-message and its row form side by side):
/tf's broadcast rules (``TfGate``: no stamp twice, ``tf_max_rate``), angular velocity's
output before (``RateState``), and the world acceleration's imu input.
"""

from typing import NamedTuple

import numpy as np

from . import conversions as conv, core
from .frames import Frames, OutputConvention


class OutputKind(NamedTuple):
    """One output: its definition (see the module docstring)."""

    name: str
    topic: str
    msgtype: str
    of: str                 # 'attitude' or 'vector': the outputs it is published with
    switch: str             # the bool parameter that turns it on ('' : always on)
    description: str
    encode: object          # encode(output, policy) -> bytes, for one engine Output
    encode_rows: object     # encode_rows(batch, rows, policy, sources) -> (n, L) uint8
    gate: object = None     # which attitude outputs it is published with (None: all)


class Sources(NamedTuple):
    """
    The input messages of a batch's run: ``names[k]``, ``raws[k]`` of message k.

    ``settings``: what the engine decoded them with (offline, orientation_type is the
    bag's).
    """

    names: list
    raws: list
    settings: object


def _tf(o, policy):
    parent, child = policy.tf_frames
    w, x, y, z = o.attitude
    q = (w, -x, -y, -z) if policy.reverse_tf else (w, x, y, z)
    return conv.encode_tf_message(o.stamp_ns, parent, child, q)


def _tf_rows(b, rows, policy, sources):
    parent, child = policy.tf_frames
    q = b.attitude[rows]
    return conv.encode_tf_message_rows(b.stamps[rows], parent, child,
                                       core.conjugate(q) if policy.reverse_tf else q)


def _imu(o, policy):
    out = policy.out
    w, x, y, z = out.attitude(o.attitude)
    head = (x, y, z, w) + out.base_covariance(o.covariance or policy.covariance_values)
    if o.topic == 'imu' and o.source is not None:
        if policy.frames.identity and o.rate_bias is None and not policy.remove_gravity \
                and not out.ned:
            motion = conv.imu_motion_bytes(o.source)     # as received, byte for byte
            if motion is not None:
                return conv.encode_imu_with_motion(o.stamp_ns, policy.body_frame, head,
                                                   motion)
        motion = policy.frames.imu_motion(conv.decode_imu_motion(o.source))
        if o.rate_bias is not None:                      # the fused filter's estimate too
            motion[0:3] -= o.rate_bias
        if policy.remove_gravity:
            motion[12:15] -= core.rotate(core.conjugate(o.attitude), policy.gravity,
                                         assume_unit=True)
        motion = tuple(out.motion(motion).tolist())
    else:
        motion = policy.no_motion_values
    return conv.encode_imu(o.stamp_ns, policy.body_frame, head + motion)


def _imu_rows(b, rows, policy, sources):
    motion = np.broadcast_to(policy.no_motion, (len(rows), 24)).copy()
    index = b.index[rows]
    from_imu = np.array([sources.names[k] == 'imu' for k in index.tolist()], dtype=bool)
    if from_imu.any():
        motion[from_imu] = policy.frames.imu_motion(_motion_rows(sources, index[from_imu]))
        bias = b.rate_bias[rows]
        fused = np.isfinite(bias[:, 0])
        motion[fused, 0:3] -= bias[fused]         # the fused filter's estimate too
        if policy.remove_gravity:
            q = b.attitude[rows][from_imu]
            motion[from_imu, 12:15] -= core.rotate(core.conjugate(q), policy.gravity,
                                                   assume_unit=True)
    cov = b.covariance[rows]
    cov = np.where(np.isfinite(cov[:, :1]), cov, policy.orientation_covariance)
    out = policy.out
    values = conv.imu_values(out.attitude(b.attitude[rows]), out.base_covariance(cov),
                             out.motion(motion))
    return conv.encode_imu_rows(b.stamps[rows], policy.body_frame, values)


def _world(o, policy):
    return conv.encode_vector3_stamped(o.stamp_ns, policy.frame, policy.out.base(
        world_acceleration(o.attitude, conv.decode_imu_motion(o.source)[12:15], policy)))


def _motion_rows(sources, index):
    """Return the motion values (N, 24) (see conv.imu_values) of the Imu messages at index."""
    picked = [sources.raws[k] for k in index.tolist()]
    fits, values = conv.decode_imu_motion_rows(picked)
    for j in np.flatnonzero(~fits):          # another layout: one by one
        values[j] = conv.decode_imu_motion(picked[j])
    return values


def _world_rows(b, rows, policy, sources):
    values = _motion_rows(sources, b.index[rows])
    return conv.encode_vector3_stamped_rows(b.stamps[rows], policy.frame, policy.out.base(
        world_acceleration(b.attitude[rows], values[:, 12:15], policy)))


def world_acceleration(q, acc, policy):
    """
    Return the acceleration in the base frame less gravity: ``R(q) f - g`` (m/s^2).

    q (4,) or (N, 4) the attitude output; acc the Imu's specific force as received (the
    sensor frame of input_convention, (3,) or (N, 3)), taken into the body frame first.
    """
    body = policy.frames.specific_force(acc)
    return core.rotate(q, body, assume_unit=True) - policy.gravity


class TfRule:
    """/tf: the attitudes that TfGate admits (the node clock live, the bag time offline)."""

    @staticmethod
    def admit(policy, out, clock):
        """Return whether the engine Output out is broadcast (and note it)."""
        return policy.gate.admit(out.stamp_ns, clock() if policy.tf_period_ns else 0,
                                 policy.tf_period_ns)

    @staticmethod
    def admit_rows(policy, batch, rows, times_ns, sources):
        """Return the mask of the attitude rows broadcast, time jumps included."""
        mask = np.zeros(len(rows), dtype=bool)
        stamps, times = batch.stamps[rows], np.asarray(times_ns)[rows]
        jumps = np.flatnonzero(batch.jumped[rows]).tolist()
        for lo, hi in zip([0] + jumps, jumps + [len(rows)]):
            if lo in jumps:
                policy.gate.reset()
            mask[lo:hi] = policy.gate.admit_rows(stamps[lo:hi], times[lo:hi],
                                                 policy.tf_period_ns)
        return mask


class RateRule:
    """angular_velocity: the attitudes with an output before them (RateState)."""

    @staticmethod
    def admit(policy, out, clock):
        """Return whether out gets a rate (then in ``policy.rates.current``)."""
        return policy.rates.step(out.stamp_ns, out.attitude)

    @staticmethod
    def admit_rows(policy, batch, rows, times_ns, sources):
        """Return the mask of the rows that get a rate (then in ``policy.rates.block``)."""
        return policy.rates.rows(batch.stamps[rows], batch.attitude[rows], batch.jumped[rows])


class ImuRule:
    """acceleration_world: the attitudes of an imu message (its specific force)."""

    @staticmethod
    def admit(policy, out, clock):
        """Return whether out comes from an imu message."""
        return out.topic == 'imu' and out.source is not None

    @staticmethod
    def admit_rows(policy, batch, rows, times_ns, sources):
        """Return the mask of the rows of imu messages."""
        return np.array([sources.names[k] == 'imu' for k in batch.index[rows].tolist()],
                        dtype=bool)


OUTPUTS = (
    OutputKind('attitude', 'attitude', 'geometry_msgs/msg/QuaternionStamped', 'attitude', '',
               'the attitude: unit, sign-continuous, the input stamp, frame_id base_frame',
               lambda o, p: conv.encode_quaternion_stamped(o.stamp_ns, p.frame,
                                                           p.out.attitude(o.attitude)),
               lambda b, rows, p, s: conv.encode_quaternion_stamped_rows(
                   b.stamps[rows], p.frame, p.out.attitude(b.attitude[rows]))),
    OutputKind('rpy', 'rpy', 'geometry_msgs/msg/Vector3Stamped', 'attitude', 'publish_rpy',
               'continuous multi-turn roll, pitch, yaw (x, y, z) in rad',
               lambda o, p: conv.encode_vector3_stamped(o.stamp_ns, p.frame, p.out.rpy(o.rpy)),
               lambda b, rows, p, s: conv.encode_vector3_stamped_rows(
                   b.stamps[rows], p.frame, p.out.rpy(b.rpy[rows]))),
    OutputKind('attitude_matrix', 'attitude_matrix', 'std_msgs/msg/Float64MultiArray',
               'attitude', 'publish_matrix', 'R row-major, layout rows/cols 3x3, strides 9, 3',
               lambda o, p: conv.encode_matrix_3x3(p.out.matrix(o.matrix)),
               lambda b, rows, p, s: conv.encode_matrix_3x3_rows(p.out.matrix(
                   core.to_matrix(b.attitude[rows], assume_unit=True).reshape(-1, 9)))),
    OutputKind('attitude_imu', 'attitude_imu', 'sensor_msgs/msg/Imu', 'attitude',
               'publish_imu', 'the attitude as an Imu: frame_id body_frame, orientation '
               'covariance diag(orientation_stddev^2), the motion of an imu input',
               _imu, _imu_rows),
    OutputKind('tf', '/tf', 'tf2_msgs/msg/TFMessage', 'attitude', 'publish_tf',
               'one transform base_frame -> body_frame (reverse_tf: body_frame -> '
               'base_frame, inverted), rotation the attitude, translation zero',
               _tf, _tf_rows, gate=TfRule),
    OutputKind('angular_velocity', 'angular_velocity', 'geometry_msgs/msg/Vector3Stamped',
               'attitude', 'publish_angular_velocity',
               'the constant body-frame rate (rad/s) from the attitude output before, '
               'frame_id body_frame; with every attitude output after the first',
               lambda o, p: conv.encode_vector3_stamped(o.stamp_ns, p.body_frame,
                                                        p.out.body(p.rates.current)),
               lambda b, rows, p, s: conv.encode_vector3_stamped_rows(
                   b.stamps[rows], p.body_frame, p.out.body(p.rates.block)), gate=RateRule),
    OutputKind('acceleration_world', 'acceleration_world', 'geometry_msgs/msg/Vector3Stamped',
               'attitude', 'publish_acceleration_world',
               "the imu's specific force in the base frame less gravity (m/s^2), frame_id "
               'base_frame; with every attitude output of an imu message', _world,
               _world_rows, gate=ImuRule),
    OutputKind('vector_rotated', 'vector_rotated', 'geometry_msgs/msg/Vector3Stamped',
               'vector', '', 'the rotated vector, the input stamp, frame_id base_frame',
               lambda o, p: conv.encode_vector3_stamped(o.stamp_ns, p.frame,
                                                        p.out.base(o.vector)),
               lambda b, rows, p, s: conv.encode_vector3_stamped_rows(
                   b.stamps[rows], p.frame, p.out.base(b.vector[rows]))),
)
NAMES = tuple(o.name for o in OUTPUTS)
BY_NAME = {o.name: o for o in OUTPUTS}


class OutputGroup(NamedTuple):
    """Rows of a batch and their outputs: ``parts[p]`` (n, L_p) uint8 goes to ``names[p]``."""

    names: tuple
    rows: np.ndarray        # (n,) indices into the batch
    parts: tuple


class TfGate:
    """
    Which attitudes are broadcast on /tf: never a stamp twice, at most tf_max_rate.

    An attitude is broadcast when its stamp is newer than the last one broadcast (tf2
    listeners warn about repeated data) and, with a rate limit, when at least 1 /
    tf_max_rate has passed since the last broadcast on the clock (the node clock live, the
    bag time offline): the attitude arriving then, the newest, is the one broadcast.
    After a reset or a time jump the next attitude is broadcast whatever its stamp.
    """

    def __init__(self):
        self.reset()

    def reset(self):
        """Forget the last broadcast (after a reset or a time jump)."""
        self.stamp = None
        self.time = None

    def admit(self, stamp_ns, now_ns, period_ns):
        """Return whether to broadcast an attitude of this stamp now (and note it)."""
        if self.stamp is not None and stamp_ns <= self.stamp:
            return False
        if period_ns and self.time is not None and now_ns - self.time < period_ns:
            return False
        self.stamp, self.time = stamp_ns, now_ns
        return True

    def admit_rows(self, stamps, times, period_ns):
        """Return the mask of admit() over rows (stamps and clock times, int64 arrays)."""
        n = len(stamps)
        if n == 0:
            return np.zeros(0, dtype=bool)
        if period_ns:
            return np.fromiter((self.admit(s, t, period_ns)
                                for s, t in zip(stamps.tolist(), times.tolist())),
                               dtype=bool, count=n)
        floor = np.iinfo(np.int64).min if self.stamp is None else self.stamp
        before = np.empty(n, dtype=np.int64)
        before[0] = floor
        before[1:] = np.maximum(np.maximum.accumulate(stamps[:-1]), floor)
        mask = stamps > before
        if mask.any():
            last = int(np.flatnonzero(mask)[-1])
            self.stamp, self.time = int(stamps[last]), int(times[last])
        return mask


class RateState:
    """
    The attitude output before, for the angular_velocity output (core.angular_velocity).

    An attitude output gets a rate when there is one before it (none after a reset or a
    time jump) with an older stamp; ``current`` (one message) and ``block`` (rows) hold
    the rates just computed, for the encoders.
    """

    def __init__(self):
        self.reset()

    def reset(self):
        """Forget the output before (after a reset or a time jump)."""
        self.stamp = None
        self.attitude = None
        self.current = None
        self.block = None

    def step(self, stamp_ns, q):
        """Return whether the output (stamp, q) gets a rate (then in ``current``)."""
        before, self.stamp, previous, self.attitude = self.stamp, stamp_ns, self.attitude, q
        if before is None or stamp_ns <= before:
            return False
        rate = core.rates_between(np.array([previous]), np.array([q]),
                                  np.array([(stamp_ns - before) * 1e-9]))
        self.current = tuple(rate[0].tolist())
        return True

    def rows(self, stamps, attitudes, jumped):
        """Return the mask of rows that get a rate (the rates then in ``block``)."""
        n = len(stamps)
        if n == 0:
            return np.zeros(0, dtype=bool)
        prev_s = np.empty(n, dtype=np.int64)
        prev_q = np.empty((n, 4))
        has = np.ones(n, dtype=bool)
        prev_s[1:], prev_q[1:] = stamps[:-1], attitudes[:-1]
        if self.stamp is None:
            has[0] = False
            prev_s[0], prev_q[0] = 0, attitudes[0]
        else:
            prev_s[0], prev_q[0] = self.stamp, self.attitude
        has &= ~jumped                         # a time jump: no output before it
        mask = has & (stamps > prev_s)
        self.block = core.rates_between(prev_q[mask], attitudes[mask],
                                        (stamps[mask] - prev_s[mask]) * 1e-9)
        self.stamp, self.attitude = int(stamps[-1]), attitudes[-1]
        return mask


class OutputPolicy:
    """
    The outputs that are on, their frames and encodings, under a Settings.

    ``gate``, ``rates``: the TfGate and RateState to continue (the node keeps them when
    parameters change).
    """

    def __init__(self, settings, gate=None, rates=None):
        self.frame = settings.base_frame
        self.body_frame = settings.body_frame
        self.reverse_tf = settings.reverse_tf
        self.tf_frames = ((settings.body_frame, settings.base_frame) if settings.reverse_tf
                          else (settings.base_frame, settings.body_frame))
        self.tf_period_ns = (round(1e9 / settings.tf_max_rate) if settings.tf_max_rate
                             else 0)
        variance = settings.orientation_stddev ** 2
        self.orientation_covariance = np.diag([variance] * 3).ravel()
        no_motion = np.zeros(24)
        no_motion[3] = no_motion[15] = -1.0           # REP 145: not provided
        self.no_motion = no_motion
        # the same as tuples of floats, for one message
        self.no_motion_values = tuple(no_motion.tolist())
        self.covariance_values = tuple(self.orientation_covariance.tolist())
        self.frames = Frames(settings)
        self.out = OutputConvention(settings)
        self.remove_gravity = settings.imu_remove_gravity
        self.gravity = np.array([0.0, 0.0, settings.gravity])
        self.gate = gate or TfGate()
        self.rates = rates or RateState()
        on = [o for o in OUTPUTS if not o.switch or getattr(settings, o.switch)]
        self.of_attitude = tuple(o for o in on if o.of == 'attitude')
        self.of_vector = tuple(o for o in on if o.of == 'vector')

    @property
    def names(self):
        """Return the names of the outputs that are on."""
        return tuple(o.name for o in self.of_attitude + self.of_vector)

    def messages(self, out, clock=None):
        """
        Return [(output name, serialized message)] for one engine Output, in order.

        clock: returns the node clock in ns; read only where tf_max_rate needs it (a read
        costs microseconds).
        """
        if out.vector is not None:
            return [(o.name, o.encode(out, self)) for o in self.of_vector]
        if out.time_jump:
            self.reset()
        return [(o.name, o.encode(out, self)) for o in self.of_attitude
                if o.gate is None or o.gate.admit(self, out, clock)]

    def reset(self):
        """Forget the output state (/tf's last broadcast, the output before): a reset."""
        self.gate.reset()
        self.rates.reset()

    def rows(self, batch, times_ns, sources):
        """
        Return the OutputGroups of a batch (attitude rows, then vector rows).

        times_ns (n,) int64: the clock of each batch row (its input's bag time offline);
        sources: the run's input messages (Sources), for the Imu output's motion.
        """
        groups = []
        for mask, kinds in ((~batch.is_vector, self.of_attitude),
                            (batch.is_vector, self.of_vector)):
            rows = np.flatnonzero(mask)
            if not (len(rows) and kinds):
                continue
            plain = tuple(o for o in kinds if o.gate is None)
            if plain:
                groups.append(OutputGroup(tuple(o.name for o in plain), rows, tuple(
                    o.encode_rows(batch, rows, self, sources) for o in plain)))
            for o in kinds:
                if o.gate is None:
                    continue
                taken = rows[o.gate.admit_rows(self, batch, rows, times_ns, sources)]
                if len(taken):
                    groups.append(OutputGroup((o.name,), taken, (
                        o.encode_rows(batch, taken, self, sources),)))
        return groups
