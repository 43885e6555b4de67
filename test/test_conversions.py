"""The message boundary: field order and the CDR codec, against rclpy's and rosbags' own."""

import struct

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import numpy as np
import pytest
from quat_tools import conversions as conv
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import get_typestore, Stores
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

pytestmark = pytest.mark.ros           # rclpy's own serializer is the oracle here
FRAMES = ['', 'a', 'ab', 'abc', 'abcd', 'base_link', 'imu_link_0', 'odom', 'wörld', 'x' * 17]
RNG = np.random.default_rng(60)


def stamped(msg_type, frame, ns):
    msg = msg_type()
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)
    return msg


@pytest.mark.parametrize('frame', FRAMES)
def test_quaternion_stamped_both_ways(frame):
    for _ in range(20):
        q = RNG.normal(size=4)
        ns = int(RNG.integers(0, 2**31 - 1)) * 10**9 + int(RNG.integers(0, 10**9))
        raw = conv.encode_quaternion_stamped(ns, frame, q)
        msg = deserialize_message(raw, QuaternionStamped)
        assert msg.header.frame_id == frame
        assert conv.stamp_to_ns(msg.header.stamp) == ns
        assert conv.quaternion_from_msg(msg.quaternion) == tuple(q)       # x, y, z, w order
        ref = stamped(QuaternionStamped, frame, ns)
        conv.quaternion_to_msg(q, ref.quaternion)
        assert conv.decode_quaternion_stamped(serialize_message(ref)) == (ns, frame, tuple(q))


@pytest.mark.parametrize('frame', FRAMES)
def test_vector3_stamped_both_ways(frame):
    v = tuple(RNG.normal(size=3))
    raw = conv.encode_vector3_stamped(123456789012, frame, v)
    msg = deserialize_message(raw, Vector3Stamped)
    assert (msg.header.frame_id, conv.vector_from_msg(msg.vector)) == (frame, v)
    ref = stamped(Vector3Stamped, frame, 5)
    conv.vector_to_msg(v, ref.vector)
    assert conv.decode_vector3_stamped(serialize_message(ref)) == (5, frame, v)


def test_encoding_is_byte_identical_to_rosbags():
    store = get_typestore(Stores.ROS2_JAZZY)
    t = store.types
    for frame in FRAMES:
        q = RNG.normal(size=4)
        msg = t['geometry_msgs/msg/QuaternionStamped'](
            header=t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](
                sec=7, nanosec=9), frame_id=frame),
            quaternion=t['geometry_msgs/msg/Quaternion'](x=q[1], y=q[2], z=q[3], w=q[0]))
        ours = conv.encode_quaternion_stamped(7 * 10**9 + 9, frame, q)
        assert ours == bytes(store.serialize_cdr(msg, msg.__msgtype__))
    m = RNG.normal(size=9)
    msg = t['std_msgs/msg/Float64MultiArray'](
        layout=t['std_msgs/msg/MultiArrayLayout'](dim=[
            t['std_msgs/msg/MultiArrayDimension'](label='rows', size=3, stride=9),
            t['std_msgs/msg/MultiArrayDimension'](label='cols', size=3, stride=3)],
            data_offset=0), data=m)
    assert conv.encode_matrix_3x3(m) == bytes(store.serialize_cdr(msg, msg.__msgtype__))


def test_matrix_both_ways_and_any_layout_decodes():
    m = RNG.normal(size=9)
    msg = deserialize_message(conv.encode_matrix_3x3(m), Float64MultiArray)
    layout = [(d.label, d.size, d.stride) for d in msg.layout.dim]
    assert layout == [('rows', 3, 9), ('cols', 3, 3)]
    np.testing.assert_array_equal(msg.data, m)
    for labels in ([], ['r'], ['rows', 'cols'], ['a' * 6, '', 'xyz']):
        ref = Float64MultiArray()
        ref.layout.dim = [MultiArrayDimension(label=lab, size=i + 2, stride=i + 5)
                          for i, lab in enumerate(labels)]
        ref.layout.data_offset = len(labels)
        ref.data = RNG.normal(size=len(labels) + 3).tolist()
        dims, offset, data = conv.decode_float64_multiarray(serialize_message(ref))
        assert dims == [(i + 2, i + 5) for i in range(len(labels))]
        assert offset == len(labels) and list(data) == list(ref.data)


def test_imu_decodes_orientation_covariance_and_rate():
    msg = stamped(Imu, 'imu', 42)
    q = RNG.normal(size=4)
    conv.quaternion_to_msg(q, msg.orientation)
    msg.orientation_covariance[0] = -1.0
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = 0.1, -0.2, 0.3
    msg.linear_acceleration.z = 9.81
    stamp, frame, qq, cov0, omega, _ = conv.decode_imu(serialize_message(msg))
    assert (stamp, frame, qq, cov0, omega) == (42, 'imu', tuple(q), -1.0, (0.1, -0.2, 0.3))


def test_big_endian_messages_decode():
    body = struct.pack('>iII', 3, 4, 5) + b'odom\x00' + b'\x00' * 7 + struct.pack(
        '>4d', 0.1, 0.2, 0.3, 0.9)
    assert conv.decode_quaternion_stamped(b'\x00\x00\x00\x00' + body) == (
        3 * 10**9 + 4, 'odom', (0.9, 0.1, 0.2, 0.3))


def test_malformed_bytes_raise_cdr_error_never_anything_else():
    good = conv.encode_quaternion_stamped(10**9, 'base_link', (1.0, 0.0, 0.0, 0.0))
    for n in range(len(good)):
        with pytest.raises(conv.CdrError):
            conv.decode_quaternion_stamped(good[:n])
    for bad in (b'\x01\x01\x00\x00' + good[4:], b'\x00\x07\x00\x00' + good[4:],
                good[:12] + struct.pack('<I', 10**6) + good[16:],
                good[:12] + struct.pack('<I', 0) + good[16:],
                good[:16] + b'\xff\xfe' + good[18:]):
        with pytest.raises(conv.CdrError):
            conv.decode_quaternion_stamped(bad)
    matrix = conv.encode_matrix_3x3(np.eye(3).ravel())
    for n in range(len(matrix)):
        with pytest.raises(conv.CdrError):
            conv.decode_float64_multiarray(matrix[:n])
    huge = matrix[:4] + struct.pack('<I', 2**31) + matrix[8:]
    with pytest.raises(conv.CdrError):
        conv.decode_float64_multiarray(huge)
    with pytest.raises(conv.CdrError):
        conv.decode_imu(serialize_message(Imu())[:100])
