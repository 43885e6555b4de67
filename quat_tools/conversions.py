"""
The message boundary: ROS ``x, y, z, w`` to quat_tools ``[w, x, y, z]`` and back.

This is the one place where the component order changes; nothing else in quat_tools
touches a message field of a quaternion. The functions read and write attributes only,
so they serve rclpy messages and rosbags' message objects alike, and import no ROS.
"""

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


def multiarray_layout(msg):
    """Return ``(dims, data_offset)`` of a Float64MultiArray, dims as (size, stride) pairs."""
    return [(d.size, d.stride) for d in msg.layout.dim], msg.layout.data_offset


def matrix_to_multiarray(m, msg, make_dimension):
    """
    Write a 3x3 matrix row-major into a std_msgs/Float64MultiArray and return it.

    Parameters
    ----------
    m : array_like
        Shape (3, 3).
    msg : std_msgs/Float64MultiArray
        Written in place: data, and layout dims rows (size 3, stride 9), cols (3, 3).
    make_dimension : callable
        ``make_dimension(label, size, stride)`` returning a MultiArrayDimension.

    """
    if not msg.layout.dim:
        msg.layout.dim = [make_dimension('rows', 3, 9), make_dimension('cols', 3, 3)]
        msg.layout.data_offset = 0
    msg.data = np.asarray(m, dtype=np.float64).ravel().tolist()
    return msg
