"""Real rosbag2 bags for the tests, written with rosbags (sqlite3 and MCAP)."""

from pathlib import Path

import numpy as np
from quat_tools import core
from quat_tools.inputs import INPUTS
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
SEC = 10**9
TYPES = {name: source.msgtype for name, source in INPUTS.items()}


def header(ns, frame=''):
    sec, nanosec = divmod(int(ns), SEC)
    return T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
        sec=sec, nanosec=nanosec), frame_id=frame)


def quaternion(q, ns, frame=''):
    """Return a QuaternionStamped of q = (w, x, y, z)."""
    w, x, y, z = map(float, q)
    return T['geometry_msgs/msg/QuaternionStamped'](
        header=header(ns, frame), quaternion=T['geometry_msgs/msg/Quaternion'](
            x=x, y=y, z=z, w=w))


def vector(v, ns, frame=''):
    """Return a Vector3Stamped."""
    x, y, z = map(float, v)
    return T['geometry_msgs/msg/Vector3Stamped'](
        header=header(ns, frame), vector=T['geometry_msgs/msg/Vector3'](x=x, y=y, z=z))


def matrix(values, dims=((3, 9), (3, 3))):
    """Return a Float64MultiArray."""
    dim = [T['std_msgs/msg/MultiArrayDimension'](label=lab, size=s, stride=st)
           for lab, (s, st) in zip(('rows', 'cols'), dims)]
    return T['std_msgs/msg/Float64MultiArray'](
        layout=T['std_msgs/msg/MultiArrayLayout'](dim=dim, data_offset=0),
        data=np.asarray(values, dtype=np.float64))


def imu(ns, omega=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0), cov0=0.0, frame=''):
    """Return an Imu."""
    w, x, y, z = map(float, q)
    cov = np.zeros(9)
    cov[0] = cov0
    v3 = T['geometry_msgs/msg/Vector3']
    return T['sensor_msgs/msg/Imu'](
        header=header(ns, frame),
        orientation=T['geometry_msgs/msg/Quaternion'](x=x, y=y, z=z, w=w),
        orientation_covariance=cov, angular_velocity=v3(*map(float, omega)),
        angular_velocity_covariance=np.zeros(9), linear_acceleration=v3(0.0, 0.0, 0.0),
        linear_acceleration_covariance=np.zeros(9))


def write_bag(path, records, storage='sqlite3', types=None):
    """Write records [(topic, bag_ns, msg)] to a new bag; return its path."""
    types = dict(types or {})
    for topic, _, _ in records:
        name = topic.rsplit('/', 1)[-1]
        if topic not in types and name in TYPES:
            types[topic] = TYPES[name]
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    path = Path(path)
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for topic, bag_ns, msg in records:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, types[topic], typestore=STORE)
            writer.write(conns[topic], int(bag_ns), STORE.serialize_cdr(msg, types[topic]))
    return path


def read_bag(path):
    """Return {topic: [(bag_ns, msg)]} of a bag."""
    out = {}
    with Reader(path) as reader:
        for conn, bag_ns, raw in reader.messages():
            out.setdefault(conn.topic, []).append(
                (bag_ns, STORE.deserialize_cdr(raw, conn.msgtype)))
    return out


def raw_bag(path):
    """Return {topic: [(bag_ns, bytes)]} of a bag, the bytes as written."""
    out = {}
    with Reader(path) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, bytes(raw)))
    return out


def tumble_records(seed=3, n=300, period_ns=10_000_000, jump=True, bad=True, prefix=''):
    """
    Return the records of a multi-turn tumble and what they should give.

    Body-frame increments at 100 Hz (several turns), an absolute orientation of random sign
    every 25 steps, IMU rates (nonzero stamps) interleaved, vectors, a few malformed
    messages and (with jump) a restart of the stamps half way, as a bag loop would.
    """
    rng = np.random.default_rng(seed)
    axis = np.array([0.3, 1.0, 0.4])
    step = 0.12                                     # rad per increment: ~5.7 turns in 300
    records = []
    truth = core.AttitudeTracker()
    t0 = 50 * SEC
    for k in range(n):
        segment = 1 if jump and k >= n // 2 else 0
        stamp = t0 + (k - segment * n // 2) * period_ns + segment * 0
        if jump and k == n // 2:
            truth.reset()
        bag_ns = 1000 * SEC + k * period_ns
        dq = core.from_axis_angle(axis, step)
        truth.apply_increment(dq)
        records.append(('/increment', bag_ns, quaternion(dq, stamp)))
        if k % 25 == 12:
            sign = rng.choice([-1.0, 1.0])
            records.append(('/orientation', bag_ns + 1_000_000,
                            quaternion(sign * truth.attitude, stamp + 1)))
        if k % 10 == 5:
            records.append(('/vector', bag_ns + 2_000_000, vector([1.0, 0.0, 0.0], stamp + 2)))
        if bad and k % 50 == 30:
            records.append(('/orientation', bag_ns + 3_000_000,
                            quaternion([np.nan, 0.0, 0.0, 1.0], stamp + 3)))
            records.append(('/increment', bag_ns + 3_000_000,
                            quaternion([0.0, 0.0, 0.0, 0.0], stamp + 3)))
            records.append(('/vector', bag_ns + 3_000_000,
                            vector([1.0, 0.0, 0.0], stamp + 3, frame='elsewhere')))
    if prefix:
        records = [(prefix + topic, bag_ns, msg) for topic, bag_ns, msg in records]
    return records, truth


def tf_static(links, ns=0):
    """Return a TFMessage of static transforms [(parent, child, q = (w, x, y, z))]."""
    return T['tf2_msgs/msg/TFMessage'](transforms=[_transform(q, ns, parent, child)
                                                   for parent, child, q in links])


def _pose(q, position=(0.0, 0.0, 0.0)):
    w, x, y, z = map(float, q)
    return T['geometry_msgs/msg/Pose'](
        position=T['geometry_msgs/msg/Point'](*map(float, position)),
        orientation=T['geometry_msgs/msg/Quaternion'](x=x, y=y, z=z, w=w))


def _transform(q, ns, frame, child, translation=(0.0, 0.0, 0.0)):
    w, x, y, z = map(float, q)
    return T['geometry_msgs/msg/TransformStamped'](
        header=header(ns, frame), child_frame_id=child,
        transform=T['geometry_msgs/msg/Transform'](
            translation=T['geometry_msgs/msg/Vector3'](*map(float, translation)),
            rotation=T['geometry_msgs/msg/Quaternion'](x=x, y=y, z=z, w=w)))


ORIENTATION_MSGTYPES = {
    'QuaternionStamped': 'geometry_msgs/msg/QuaternionStamped',
    'PoseStamped': 'geometry_msgs/msg/PoseStamped',
    'PoseWithCovarianceStamped': 'geometry_msgs/msg/PoseWithCovarianceStamped',
    'TransformStamped': 'geometry_msgs/msg/TransformStamped',
    'Odometry': 'nav_msgs/msg/Odometry',
    'TFMessage': 'tf2_msgs/msg/TFMessage',
}


def orientation_msg(kind, q, ns, frame='world', child='base_link', seed=0, others=2):
    """
    Return a message of type kind (ORIENTATION_MSGTYPES) that carries the attitude q.

    The other fields (positions, covariances, twists) hold random values; a TFMessage holds
    the transform frame -> child among ``others`` transforms of other frames.
    """
    rng = np.random.default_rng(seed)
    position = rng.normal(size=3) * 10
    if kind == 'QuaternionStamped':
        return quaternion(q, ns, frame)
    if kind == 'PoseStamped':
        return T['geometry_msgs/msg/PoseStamped'](header=header(ns, frame),
                                                  pose=_pose(q, position))
    covariance = T['geometry_msgs/msg/PoseWithCovariance'](
        pose=_pose(q, position), covariance=rng.normal(size=36))
    if kind == 'PoseWithCovarianceStamped':
        return T['geometry_msgs/msg/PoseWithCovarianceStamped'](header=header(ns, frame),
                                                                pose=covariance)
    if kind == 'TransformStamped':
        return _transform(q, ns, frame, child, position)
    if kind == 'Odometry':
        v3 = T['geometry_msgs/msg/Vector3']
        twist = T['geometry_msgs/msg/TwistWithCovariance'](
            twist=T['geometry_msgs/msg/Twist'](linear=v3(*rng.normal(size=3)),
                                               angular=v3(*rng.normal(size=3))),
            covariance=rng.normal(size=36))
        return T['nav_msgs/msg/Odometry'](header=header(ns, frame), child_frame_id=child,
                                          pose=covariance, twist=twist)
    assert kind == 'TFMessage', kind
    transforms = [_transform(core.normalize(rng.normal(size=4)), ns + k, f'other_{k}',
                             f'link_{k}') for k in range(others)]
    transforms.insert(others // 2, _transform(q, ns, frame, child, position))
    return T['tf2_msgs/msg/TFMessage'](transforms=transforms)
