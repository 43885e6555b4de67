"""
The message boundary: ROS ``x, y, z, w`` to quat_tools ``[w, x, y, z]`` and back.

This is the one place where the component order changes; nothing else in quat_tools
touches a message field of a quaternion. Two kinds of function: those on message objects
read and write attributes only, so they serve rclpy messages and rosbags' message objects
alike; those on serialized messages (CDR bytes, below) serve the node's raw subscriptions
and publishers and the bag tools. Nothing here imports ROS.
"""

import functools
import struct

import numpy as np

NS_PER_S = 1_000_000_000


def quaternion_from_msg(q):
    """Return (w, x, y, z) of a geometry_msgs/Quaternion (fields x, y, z, w)."""
    return (q.w, q.x, q.y, q.z)


def quaternion_to_msg(q, msg):
    """Write q = (w, x, y, z) into a geometry_msgs/Quaternion and return it."""
    msg.w, msg.x, msg.y, msg.z = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    return msg


def vector_from_msg(v):
    """Return (x, y, z) of a geometry_msgs/Vector3."""
    return (v.x, v.y, v.z)


def vector_to_msg(v, msg):
    """Write v = (x, y, z) into a geometry_msgs/Vector3 and return it."""
    msg.x, msg.y, msg.z = float(v[0]), float(v[1]), float(v[2])
    return msg


def stamp_to_ns(stamp):
    """Return a builtin_interfaces/Time as integer nanoseconds."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def ns_to_stamp(ns, stamp):
    """Write integer nanoseconds into a builtin_interfaces/Time and return it."""
    stamp.sec, stamp.nanosec = divmod(int(ns), NS_PER_S)
    return stamp


# -- serialized messages (CDR) -----------------------------------------------------------
#
# attitude_node takes and publishes its messages serialized: decoding and encoding these
# fixed-layout types with struct is several times cheaper than rclpy's conversion of a
# message object, and the bag tools read and write the same bytes. XCDR1 plain CDR as
# ROS 2 uses it: a 4-byte encapsulation header (0x0001 little-endian, 0x0000 big-endian),
# then the fields, each aligned to its size relative to the end of that header.

_ENCAPSULATION_LE = b'\x00\x01\x00\x00'


class CdrError(ValueError):
    """Bytes that are not a well-formed serialized message of the expected type."""

    reason = 'undecodable'


class CdrSizeError(CdrError):
    """
    A message whose length fields declare more than its input can hold.

    Raised from the length fields alone, before any value is decoded, so that refusing a
    message costs the same whatever its payload. ``reason`` is the count key
    (``wrong_size``, ``wrong_layout``, ``oversized``).
    """

    def __init__(self, reason, detail):
        super().__init__(detail)
        self.reason = reason


# The longest frame_id taken (bytes of UTF-8): ROS frame names are short; a longer one is
# refused as oversized from its length field, before it is read.
MAX_FRAME_ID = 1024


def _align(pos, size):
    return (pos + size - 1) // size * size


def _endian(raw):
    if len(raw) < 4 or raw[0] != 0 or raw[1] > 1:
        raise CdrError('not a CDR message (bad encapsulation header)')
    return '<' if raw[1] == 1 else '>'


def _string(raw, e, pos):
    """Read a CDR string at body position pos; return (text, position after it)."""
    try:
        (n,) = struct.unpack_from(e + 'I', raw, 4 + pos)
    except struct.error:
        raise CdrError('truncated message') from None
    start = 4 + pos + 4
    if n > MAX_FRAME_ID + 1:
        raise CdrSizeError('oversized', f'a string of {n - 1} bytes, more than the '
                           f'{MAX_FRAME_ID} a frame_id may have')
    if n < 1 or start + n > len(raw) or raw[start + n - 1] != 0:
        raise CdrError('truncated or malformed string')
    try:
        text = bytes(raw[start:start + n - 1]).decode('utf-8')
    except UnicodeDecodeError:
        raise CdrError('string is not UTF-8') from None
    return text, pos + 4 + n


def _header(raw, e):
    """Read a std_msgs/Header; return (stamp_ns, frame_id, position after it)."""
    try:
        sec, nanosec = struct.unpack_from(e + 'iI', raw, 4)
    except struct.error:
        raise CdrError('truncated message') from None
    frame, pos = _string(raw, e, 8)
    return sec * NS_PER_S + nanosec, frame, pos


def _doubles(raw, e, pos, count):
    """Read count float64 at body position pos (8-aligned); return (values, next pos)."""
    pos = _align(pos, 8)
    try:
        return struct.unpack_from(f'{e}{count}d', raw, 4 + pos), pos + 8 * count
    except struct.error:
        raise CdrError('truncated message') from None


def decode_quaternion_stamped(raw):
    """Return (stamp_ns, frame_id, (w, x, y, z)) of a serialized QuaternionStamped."""
    e = _endian(raw)
    stamp, frame, pos = _header(raw, e)
    (x, y, z, w), _ = _doubles(raw, e, pos, 4)
    return stamp, frame, (w, x, y, z)


def xyzw(q):
    """Return quaternions (..., 4) scalar-first as ROS and TUM order them: x, y, z, w."""
    return np.asarray(q, dtype=np.float64)[..., [1, 2, 3, 0]]


def decode_frame_id(raw):
    """Return the header.frame_id of a serialized message that starts with a Header."""
    return _header(raw, _endian(raw))[1]


def decode_vector3_stamped(raw):
    """Return (stamp_ns, frame_id, (x, y, z)) of a serialized Vector3Stamped."""
    e = _endian(raw)
    stamp, frame, pos = _header(raw, e)
    vec, _ = _doubles(raw, e, pos, 3)
    return stamp, frame, vec


# sensor_msgs/Imu after its header: orientation (4), orientation_covariance (9),
# angular_velocity (3), its covariance (9), linear_acceleration (3), its covariance (9)
IMU_DOUBLES = 4 + 9 + 3 + 9 + 3 + 9


def decode_imu(raw):
    """
    Return (stamp_ns, frame_id, orientation, its covariance[0], gyro, accelerometer).

    Of a serialized sensor_msgs/Imu: the orientation (w, x, y, z), angular_velocity and
    linear_acceleration (x, y, z). The whole message is read, every field an output may
    copy included (its motion: see imu_values): a message cut short anywhere raises
    CdrError, never half accepted.
    """
    e = _endian(raw)
    stamp, frame, pos = _header(raw, e)
    values, _ = _doubles(raw, e, pos, IMU_DOUBLES)
    x, y, z, w = values[:4]
    return stamp, frame, (w, x, y, z), values[4], values[13:16], values[25:28]


# sensor_msgs/MagneticField after its header: magnetic_field (3), its covariance (9)
MAGNETIC_DOUBLES = 3 + 9


def decode_imu_orientation_covariance(raw):
    """Return the orientation_covariance (9 floats) of a serialized sensor_msgs/Imu."""
    e = _endian(raw)
    _, _, pos = _header(raw, e)
    values, _ = _doubles(raw, e, pos, IMU_DOUBLES)
    return values[4:13]


def decode_imu_orientation_covariance_rows(raws):
    """Return (fits, orientation_covariance (N, 9)) of serialized sensor_msgs/Imu."""
    fits, _, values, _ = _stamped_rows(raws, IMU_DOUBLES)
    return fits, values[:, 4:13]


def decode_magnetic_field(raw):
    """
    Return (stamp_ns, frame_id, (x, y, z) in tesla) of a serialized sensor_msgs/MagneticField.

    The whole message is read (its covariance too): one cut short raises CdrError.
    """
    e = _endian(raw)
    stamp, frame, pos = _header(raw, e)
    values, _ = _doubles(raw, e, pos, MAGNETIC_DOUBLES)
    return stamp, frame, values[:3]


# The orientations of the pose types, as (doubles after the header, index of the
# orientation's x among them, whether a child_frame_id string comes first):
# PoseStamped: position, orientation; PoseWithCovarianceStamped: pose, covariance[36];
# TransformStamped: child_frame_id, translation, rotation; Odometry: child_frame_id,
# pose with covariance, twist with covariance (6 + 36).
POSE_LAYOUTS = {
    'geometry_msgs/msg/QuaternionStamped': (4, 0, False),
    'geometry_msgs/msg/PoseStamped': (7, 3, False),
    'geometry_msgs/msg/PoseWithCovarianceStamped': (7 + 36, 3, False),
    'geometry_msgs/msg/TransformStamped': (7, 3, True),
    'nav_msgs/msg/Odometry': (7 + 36 + 6 + 36, 3, True),
}


def decode_orientation(raw, msgtype):
    """
    Return (stamp_ns, frame_id, child_frame_id, (w, x, y, z)) of a serialized pose message.

    msgtype is one of POSE_LAYOUTS (child_frame_id is '' for the types without one).
    """
    count, at, child = POSE_LAYOUTS[msgtype]
    e = _endian(raw)
    stamp, frame, pos = _header(raw, e)
    child_frame = ''
    if child:
        child_frame, pos = _string(raw, e, _align(pos, 4))
    values, _ = _doubles(raw, e, pos, count)
    x, y, z, w = values[at:at + 4]
    return stamp, frame, child_frame, (w, x, y, z)


def decode_pose_covariance(raw, msgtype):
    """
    Return the 3x3 rotation block (9 floats, row-major) of a pose's 6x6 covariance, or None.

    Of a serialized PoseWithCovarianceStamped or Odometry (the pose's covariance: x, y, z,
    then rotation about X, Y, Z); None for the other types of POSE_LAYOUTS.
    """
    count, at, child = POSE_LAYOUTS[msgtype]
    if count < 7 + 36:
        return None
    e = _endian(raw)
    _, _, pos = _header(raw, e)
    if child:
        _, pos = _string(raw, e, _align(pos, 4))
    values, _ = _doubles(raw, e, pos, count)
    return tuple(values[7 + 6 * r + c] for r in (3, 4, 5) for c in (3, 4, 5))


def decode_tf_message(raw):
    """
    Return [(stamp_ns, frame_id, child_frame_id, (w, x, y, z))] of a serialized TFMessage.

    Every transform of the message, in order. A sequence length that more transforms
    than the message can hold is refused (CdrSizeError ``oversized``) before any is read.
    """
    e = _endian(raw)
    try:
        (n,) = struct.unpack_from(e + 'I', raw, 4)
    except struct.error:
        raise CdrError('truncated message') from None
    # a transform is at least 8 (stamp) + 4 + 1 (frame_id) + 4 + 1 (child) + 56 bytes
    if 8 + 74 * n > len(raw):
        raise CdrSizeError('oversized', f'{n} transforms declared, more than the '
                           f'{len(raw)} bytes of the message can hold')
    pos = 4
    out = []
    for _ in range(n):
        pos = _align(pos, 4)
        try:
            sec, nanosec = struct.unpack_from(e + 'iI', raw, 4 + pos)
        except struct.error:
            raise CdrError('truncated message') from None
        frame, pos = _string(raw, e, pos + 8)
        pos = _align(pos, 4)
        child, pos = _string(raw, e, pos)
        (_, _, _, x, y, z, w), pos = _doubles(raw, e, pos, 7)
        out.append((sec * NS_PER_S + nanosec, frame, child, (w, x, y, z)))
    return out


def _multiarray_layout(raw, max_dims=None, size=None):
    """
    Return (endian, dims, data_offset, count, where the data start) of a multiarray.

    With max_dims, a layout of more dims is refused from its count, and with size, data of
    another count (CdrSizeError), whether the message holds what it declares or not.
    """
    e = _endian(raw)
    try:
        (count,) = struct.unpack_from(e + 'I', raw, 4)
        if max_dims is not None and count > max_dims:
            raise CdrSizeError('wrong_layout', f'layout has {count} dims; a 3x3 matrix has '
                               f'none or {max_dims}')
        pos = 4
        dims = []
        for _ in range(count):
            if 4 + pos + 12 > len(raw):
                raise CdrError('truncated message')
            _, pos = _string(raw, e, pos)
            pos = _align(pos, 4)
            dims.append(struct.unpack_from(e + 'II', raw, 4 + pos))
            pos += 8
        (offset, n) = struct.unpack_from(e + 'II', raw, 4 + pos)
        pos += 8
    except struct.error:
        raise CdrError('truncated message') from None
    if size is not None and n != size:
        raise CdrSizeError('wrong_size', f'expected {size} values, got {n}')
    if 4 + _align(pos, 8) + 8 * n > len(raw):
        raise CdrError('truncated message')
    return e, dims, offset, n, pos


def decode_float64_multiarray(raw, max_dims=None, size=None):
    """
    Return (dims as (size, stride) pairs, data_offset, data) of a Float64MultiArray.

    With max_dims or size, a message of more dims or of another number of values is
    refused from its length fields (CdrSizeError ``wrong_layout`` / ``wrong_size``),
    before a value is decoded.
    """
    e, dims, offset, n, pos = _multiarray_layout(raw, max_dims, size)
    data, _ = _doubles(raw, e, pos, n)
    return dims, offset, data


@functools.lru_cache(maxsize=256)
def _stamped_struct(frame_id, doubles):
    """Return (struct, frame text) of a header with this frame_id, then `doubles` float64."""
    text = frame_id.encode('utf-8') + b'\x00'
    pad = _align(12 + len(text), 8) - (12 + len(text))
    return struct.Struct(f'<4siII{len(text)}s{pad}x{doubles}d'), text


def encode_quaternion_stamped(stamp_ns, frame_id, q):
    """Return a serialized QuaternionStamped of q = (w, x, y, z) (little-endian CDR)."""
    packer, text = _stamped_struct(frame_id, 4)
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    return packer.pack(_ENCAPSULATION_LE, sec, nanosec, len(text), text,
                       q[1], q[2], q[3], q[0])


def encode_vector3_stamped(stamp_ns, frame_id, v):
    """Return a serialized Vector3Stamped of v = (x, y, z) (little-endian CDR)."""
    packer, text = _stamped_struct(frame_id, 3)
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    return packer.pack(_ENCAPSULATION_LE, sec, nanosec, len(text), text, v[0], v[1], v[2])


@functools.lru_cache(maxsize=256)
def _tf_struct(frame_id, child_frame_id):
    """Return (struct, frame text, child text) of a TFMessage holding one transform."""
    frame = frame_id.encode('utf-8') + b'\x00'
    child = child_frame_id.encode('utf-8') + b'\x00'
    pos = 16 + len(frame)                        # body position after frame_id
    pad1 = _align(pos, 4) - pos
    pos += pad1 + 4 + len(child)
    pad2 = _align(pos, 8) - pos
    return struct.Struct(f'<4sIiII{len(frame)}s{pad1}xI{len(child)}s{pad2}x7d'), frame, child


def encode_tf_message(stamp_ns, frame_id, child_frame_id, q):
    """
    Return a serialized tf2_msgs/TFMessage of one transform (little-endian CDR).

    frame_id -> child_frame_id, rotation q = (w, x, y, z), translation zero.
    """
    packer, frame, child = _tf_struct(frame_id, child_frame_id)
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    return packer.pack(_ENCAPSULATION_LE, 1, sec, nanosec, len(frame), frame, len(child),
                       child, 0.0, 0.0, 0.0, q[1], q[2], q[3], q[0])


def encode_tf_message_rows(stamps_ns, frame_id, child_frame_id, q):
    """Return rows (N, L) uint8: encode_tf_message of each q (N, 4) (w, x, y, z)."""
    packer, _, _ = _tf_struct(frame_id, child_frame_id)
    q = np.asarray(q, dtype=np.float64)
    n = len(q)
    head = np.frombuffer(encode_tf_message(0, frame_id, child_frame_id, (1.0, 0, 0, 0)),
                         dtype=np.uint8)
    out = np.empty((n, packer.size), dtype=np.uint8)
    out[:] = head
    sec, nanosec = np.divmod(np.asarray(stamps_ns, dtype=np.int64), NS_PER_S)
    out[:, 8:12] = sec.astype('<i4').view(np.uint8).reshape(n, 4)
    out[:, 12:16] = nanosec.astype('<u4').view(np.uint8).reshape(n, 4)
    out[:, -32:] = np.ascontiguousarray(q[:, [1, 2, 3, 0]], dtype='<f8').view(
        np.uint8).reshape(n, 32)
    return out


def encode_imu(stamp_ns, frame_id, values):
    """
    Return a serialized sensor_msgs/Imu (little-endian CDR).

    values: the IMU_DOUBLES float64 after the header, orientation as (x, y, z, w) as on
    the wire (see imu_values).
    """
    packer, text = _stamped_struct(frame_id, IMU_DOUBLES)
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    return packer.pack(_ENCAPSULATION_LE, sec, nanosec, len(text), text, *values)


def imu_values(q, orientation_covariance, motion):
    """
    Return the IMU_DOUBLES values of an Imu: q = (w, x, y, z), 9 covariance entries, motion.

    Works for one message (sequences) and for rows (arrays (N, 4), (N, 9), (N, 24)); motion
    is angular_velocity, its covariance, linear_acceleration, its covariance (24 values).
    """
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([q[..., [1, 2, 3, 0]],
                           np.broadcast_to(orientation_covariance, q.shape[:-1] + (9,)),
                           np.broadcast_to(motion, q.shape[:-1] + (24,))], axis=-1)


def encode_imu_rows(stamps_ns, frame_id, values):
    """Return rows (N, L) uint8: encode_imu of each row of values (N, IMU_DOUBLES)."""
    return _stamped_records(stamps_ns, frame_id, np.asarray(values, dtype=np.float64))


def encode_imu_with_motion(stamp_ns, frame_id, head, motion):
    """
    Return a serialized Imu of 13 values (orientation x, y, z, w, its covariance), then motion.

    motion: the 192 bytes (24 float64, little-endian) of imu_motion_bytes, as received.
    """
    packer, text = _stamped_struct(frame_id, 13)
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    return packer.pack(_ENCAPSULATION_LE, sec, nanosec, len(text), text, *head) + motion


def imu_motion_bytes(raw):
    """
    Return the 192 bytes of a serialized Imu's motion (see imu_values), or None.

    None for a big-endian message (its bytes are not those of the little-endian output).
    Raises CdrError for bytes that are no Imu.
    """
    e = _endian(raw)
    _, _, pos = _header(raw, e)
    start = 4 + _align(pos, 8) + 8 * 13
    if start + 192 > len(raw):
        raise CdrError('truncated message')
    return bytes(raw[start:start + 192]) if e == '<' else None


def decode_imu_motion(raw):
    """Return the 24 values after orientation_covariance of a serialized Imu (see imu_values)."""
    e = _endian(raw)
    _, _, pos = _header(raw, e)
    values, _ = _doubles(raw, e, pos, IMU_DOUBLES)
    return values[13:]


# layout rows (3, stride 9), cols (3, stride 3), data_offset 0, then 9 float64
_MATRIX = struct.Struct('<4sI I5s3xII I5s3xII I I 4x 9d')
_MATRIX_LAYOUT = (_ENCAPSULATION_LE, 2, 5, b'rows\x00', 3, 9, 5, b'cols\x00', 3, 3, 0, 9)


def encode_matrix_3x3(m):
    """Return a serialized Float64MultiArray of a 3x3 matrix, row-major, 3x3 layout."""
    return _MATRIX.pack(*_MATRIX_LAYOUT, *m)


# -- serialized messages in bulk (numpy) ---------------------------------------------------
#
# A recording holds many messages of one layout: the same encapsulation, the same frame_id,
# hence the same length and the same field offsets. These functions decode and encode
# such rows all at once; a record whose layout differs from the first well-formed one is
# reported as not fitting, for the per-message functions above to handle. For records that
# fit, the values are exactly those of the per-message functions.

def _first_layout(raws, layout):
    """Return (record, layout(record)) of the first well-formed of raws[:16], or None."""
    for ref in raws[:16]:
        try:
            return ref, layout(ref)
        except CdrError:
            continue
    return None


def _same_layout(raws, ref, key):
    """
    Return (indices, rows) of the records of raws that have ref's layout.

    That is, its length and its bytes at the positions key (what fixes the layout);
    rows (m, len(ref)) uint8 are those records.
    """
    n = len(raws)
    lengths = np.fromiter(map(len, raws), dtype=np.int64, count=n)
    same = np.flatnonzero(lengths == len(ref))
    data = b''.join(raws) if len(same) == n else b''.join([raws[i] for i in same])
    rows = np.frombuffer(data, dtype=np.uint8).reshape(len(same), len(ref))
    match = (rows[:, key] == np.frombuffer(ref, dtype=np.uint8)[key]).all(axis=1)
    return same[match], rows[match]


def _stamped_rows(raws, count, child=False):
    """
    Decode rows of a 'header [+ child_frame_id] + count float64' message.

    Returns (fits, stamps, values, frame): fits is a bool mask (N,); stamps int64 (N,) and
    values float64 (N, count) hold the decoded fields where fits is True (zeros
    elsewhere); frame is the frame_id they share (and, with child, the child_frame_id
    too: both strings are part of the layout).
    """
    n = len(raws)
    fits = np.zeros(n, dtype=bool)
    stamps = np.zeros(n, dtype=np.int64)
    values = np.zeros((n, count))

    def layout(raw):
        e = _endian(raw)
        _, frame, pos = _header(raw, e)
        if child:
            _, pos = _string(raw, e, _align(pos, 4))
        _doubles(raw, e, pos, count)
        return e, frame, pos

    first = _first_layout(raws, layout)
    if first is None:
        return fits, stamps, values, ''
    ref, (e, frame, pos) = first
    at = 4 + _align(pos, 8)
    # encapsulation, the string lengths and texts
    chosen, rows = _same_layout(raws, ref, np.r_[0:4, 12:4 + pos])
    fits[chosen] = True
    sec = np.ascontiguousarray(rows[:, 4:8]).view(e + 'i4')[:, 0].astype(np.int64)
    nanosec = np.ascontiguousarray(rows[:, 8:12]).view(e + 'u4')[:, 0].astype(np.int64)
    stamps[chosen] = sec * NS_PER_S + nanosec
    values[chosen] = np.ascontiguousarray(rows[:, at:at + 8 * count]).view(e + 'f8')
    return fits, stamps, values, frame


def decode_quaternion_stamped_rows(raws):
    """
    Decode many serialized QuaternionStamped at once (see _stamped_rows).

    Returns (fits (N,) bool, stamps_ns (N,) int64, quaternions (N, 4) as (w, x, y, z)).
    """
    fits, stamps, xyzw, _ = _stamped_rows(raws, 4)
    return fits, stamps, xyzw[:, [3, 0, 1, 2]]


def decode_vector3_stamped_rows(raws):
    """
    Decode many serialized Vector3Stamped at once (see _stamped_rows).

    Returns (fits (N,) bool, stamps_ns (N,) int64, vectors (N, 3), frame_id of the fits).
    """
    return _stamped_rows(raws, 3)


def _stamped_records(stamps_ns, frame_id, values):
    """Return rows (N, L) uint8 of 'header + float64 values', as _stamped_struct packs."""
    packer, text = _stamped_struct(frame_id, values.shape[1])
    n = len(values)
    size = packer.size
    at = size - 8 * values.shape[1]
    out = np.zeros((n, size), dtype=np.uint8)
    sec, nanosec = np.divmod(np.asarray(stamps_ns, dtype=np.int64), NS_PER_S)
    out[:, 0:4] = np.frombuffer(_ENCAPSULATION_LE, dtype=np.uint8)
    out[:, 4:8] = sec.astype('<i4').view(np.uint8).reshape(n, 4)
    out[:, 8:12] = nanosec.astype('<u4').view(np.uint8).reshape(n, 4)
    out[:, 12:16] = np.frombuffer(struct.pack('<I', len(text)), dtype=np.uint8)
    out[:, 16:16 + len(text)] = np.frombuffer(text, dtype=np.uint8)
    out[:, at:] = np.ascontiguousarray(values, dtype='<f8').view(np.uint8).reshape(n, -1)
    return out


def encode_quaternion_stamped_rows(stamps_ns, frame_id, q):
    """Return rows (N, L) uint8: encode_quaternion_stamped of each q (N, 4) (w, x, y, z)."""
    return _stamped_records(stamps_ns, frame_id, np.asarray(q)[:, [1, 2, 3, 0]])


def encode_vector3_stamped_rows(stamps_ns, frame_id, v):
    """Return rows (N, L) uint8: encode_vector3_stamped of each v (N, 3)."""
    return _stamped_records(stamps_ns, frame_id, np.asarray(v))


def encode_magnetic_field_rows(stamps_ns, frame_id, field, covariance=None):
    """Return rows (N, L) uint8 of sensor_msgs/MagneticField: field (N, 3) tesla."""
    field = np.asarray(field, dtype=np.float64)
    cov = np.zeros((len(field), 9)) if covariance is None else np.broadcast_to(
        covariance, (len(field), 9))
    return _stamped_records(stamps_ns, frame_id, np.concatenate([field, cov], axis=1))


def encode_matrix_3x3_rows(m):
    """Return rows (N, L) uint8: encode_matrix_3x3 of each row of m (N, 9), row-major."""
    m = np.asarray(m, dtype='<f8')
    head = np.frombuffer(_MATRIX.pack(*_MATRIX_LAYOUT, *([0.0] * 9))[:-72], dtype=np.uint8)
    out = np.empty((len(m), _MATRIX.size), dtype=np.uint8)
    out[:, :len(head)] = head
    out[:, len(head):] = np.ascontiguousarray(m).view(np.uint8).reshape(len(m), 72)
    return out


def decode_orientation_rows(raws, msgtype):
    """
    Decode many serialized pose messages of one type at once (see _stamped_rows).

    Returns (fits (N,) bool, stamps_ns (N,) int64, orientations (N, 4) as (w, x, y, z)):
    the records that fit share the first one's layout (with its frame_id and, for the
    types with one, its child_frame_id).
    """
    count, at, child = POSE_LAYOUTS[msgtype]
    fits, stamps, values, _ = _stamped_rows(raws, count, child)
    return fits, stamps, values[:, [at + 3, at, at + 1, at + 2]]


def decode_pose_covariance_rows(raws, msgtype):
    """Return (fits, rotation blocks (N, 9)) of poses as decode_pose_covariance, or None."""
    count, at, child = POSE_LAYOUTS[msgtype]
    if count < 7 + 36:
        return None
    fits, _, values, _ = _stamped_rows(raws, count, child)
    take = [7 + 6 * r + c for r in (3, 4, 5) for c in (3, 4, 5)]
    return fits, values[:, take]


def decode_imu_rows(raws):
    """
    Decode many serialized sensor_msgs/Imu at once (see _stamped_rows).

    Returns (fits, stamps_ns, orientations (N, 4) as (w, x, y, z),
    orientation_covariance[0] (N,), angular velocities (N, 3), linear accelerations
    (N, 3)). A record fits only when it holds the whole message (as decode_imu reads it).
    """
    fits, stamps, values, _ = _stamped_rows(raws, IMU_DOUBLES)
    return (fits, stamps, values[:, [3, 0, 1, 2]], values[:, 4], values[:, 13:16],
            values[:, 25:28])


def decode_magnetic_field_rows(raws):
    """
    Decode many serialized sensor_msgs/MagneticField at once (see _stamped_rows).

    Returns (fits (N,) bool, stamps_ns (N,) int64, fields (N, 3) in tesla).
    """
    fits, stamps, values, _ = _stamped_rows(raws, MAGNETIC_DOUBLES)
    return fits, stamps, values[:, :3]


def decode_imu_motion_rows(raws):
    """Return (fits (N,) bool, the 24 motion values of each (N, 24)) of serialized Imus."""
    fits, _, values, _ = _stamped_rows(raws, IMU_DOUBLES)
    return fits, values[:, 13:]


def decode_float64_multiarray_rows(raws, size=None):
    """
    Decode many serialized Float64MultiArray of one layout at once.

    Returns (fits (N,) bool, dims, data_offset, data (N, n)): the records that fit have
    the layout of the first well-formed one (the same bytes up to the data, so the same
    dims, data_offset and count n), and data holds their values (zeros elsewhere). With
    size, a first layout of another count fits nothing, and nothing is decoded.
    """
    n = len(raws)
    fits = np.zeros(n, dtype=bool)
    first = _first_layout(raws, _multiarray_layout)
    if first is None or (size is not None and first[1][3] != size):
        return fits, [], 0, np.zeros((n, size or 0))
    ref, (e, dims, offset, count, pos) = first
    at = 4 + _align(pos, 8)
    values = np.zeros((n, count))
    chosen, rows = _same_layout(raws, ref, np.s_[:at])
    fits[chosen] = True
    values[chosen] = np.ascontiguousarray(rows[:, at:at + 8 * count]).view(e + 'f8')
    return fits, dims, offset, values
