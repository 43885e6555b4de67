"""
The built-in sample recording: 90 s of a BROAD trial with optical ground truth.

``quat_tools/data/broad_02_excerpt.npz`` (credit and licence in ``quat_tools/data/``) holds
the arrays of the trial; this module loads them and turns them into the messages an IMU
driver publishes (sensor_msgs/Imu without orientation, REP 145's -1; sensor_msgs/
MagneticField in tesla) and the ground truth as geometry_msgs/QuaternionStamped, for
``make demo`` and the tests. Free of ROS (the messages are CDR bytes); writing a bag needs
rosbags (the ``bags`` extra).
"""

from pathlib import Path

import numpy as np

from . import conversions as conv

EXCERPT = Path(__file__).parent / 'data' / 'broad_02_excerpt.npz'
CREDIT = ('BROAD (Laidig, Caruso, Cereatti, Seel, Data 6 (7), 2021; CC-BY-4.0), trial '
          '02_undisturbed_slow_rotation_B')
START_NS = 1_000_000_000_000       # the first sample's stamp (ns): an arbitrary epoch


def load(path=EXCERPT):
    """Return the arrays of a BROAD trial saved as .npz (see quat_tools/data/README.md)."""
    with np.load(path) as data:
        return {key: data[key] for key in data.files}


def stamps_ns(data, start_ns=START_NS):
    """Return the stamp (ns, int64) of every sample: a fixed period from start_ns."""
    period = int(round(1e9 / float(data['sampling_rate'])))
    return start_ns + period * np.arange(len(data['imu_gyr']), dtype=np.int64)


def imu_rows(data, frame_id='imu_link', start_ns=START_NS):
    """Return (stamps, rows (N, L) uint8) of sensor_msgs/Imu: gyro and accelerometer."""
    n = len(data['imu_gyr'])
    values = np.zeros((n, conv.IMU_DOUBLES))
    values[:, 3] = 1.0                            # orientation (x, y, z, w): identity
    values[:, 4] = -1.0                           # REP 145: no orientation
    values[:, 13:16] = data['imu_gyr']
    values[:, 25:28] = data['imu_acc']
    stamps = stamps_ns(data, start_ns)
    return stamps, conv.encode_imu_rows(stamps, frame_id, values)


def magnetic_rows(data, frame_id='imu_link', start_ns=START_NS):
    """Return (stamps, rows) of sensor_msgs/MagneticField in tesla (BROAD's are in uT)."""
    stamps = stamps_ns(data, start_ns)
    return stamps, conv.encode_magnetic_field_rows(stamps, frame_id, data['imu_mag'] * 1e-6)


def messages(data, magnetometer=True, n=None):
    """
    Return (names, raws, times) of the first n samples as a driver publishes them.

    names are the engine's input names ('imu', and 'magnetic_field' after each imu
    message with the magnetometer), raws the CDR bytes, times the stamps (ns), for
    ``AttitudeEngine.feed`` and ``batch.feed_many``; n None: every sample.
    """
    stamps, imu = imu_rows(data)
    n = len(stamps) if n is None else n
    if not magnetometer:
        return ['imu'] * n, [r.tobytes() for r in imu[:n]], stamps[:n].tolist()
    _, mag = magnetic_rows(data)
    names, raws, times = [], [], []
    for k in range(n):
        names += ['imu', 'magnetic_field']
        raws += [imu[k].tobytes(), mag[k].tobytes()]
        times += [int(stamps[k])] * 2
    return names, raws, times


def truth_rows(data, frame_id='world', start_ns=START_NS):
    """Return (stamps, rows) of the ground truth as QuaternionStamped (no NaN samples)."""
    stamps = stamps_ns(data, start_ns)
    keep = np.isfinite(data['opt_quat']).all(axis=1)
    q = data['opt_quat'][keep]
    return stamps[keep], conv.encode_quaternion_stamped_rows(stamps[keep], frame_id, q)


def write_bag(path, data=None, storage='sqlite3', magnetometer=True, truth=True,
              imu_topic='/imu', mag_topic='/magnetic_field', start_ns=START_NS):
    """
    Write the recording as a rosbag2 bag; return its path.

    Topics: ``imu_topic`` (sensor_msgs/Imu), ``mag_topic`` (MagneticField, with
    magnetometer), ``/ground_truth`` (QuaternionStamped, with truth); each message at
    its stamp's bag time, IMU before magnetometer at equal times (a driver publishes the
    IMU message first).
    """
    from .bag.reading import need
    rosbag2 = need('rosbags.rosbag2')
    typesys = need('rosbags.typesys')
    store = typesys.get_typestore(typesys.Stores.ROS2_JAZZY)
    data = load() if data is None else data
    topics = [(imu_topic, 'sensor_msgs/msg/Imu', imu_rows(data, start_ns=start_ns))]
    if magnetometer:
        topics.append((mag_topic, 'sensor_msgs/msg/MagneticField',
                       magnetic_rows(data, start_ns=start_ns)))
    if truth:
        topics.append(('/ground_truth', 'geometry_msgs/msg/QuaternionStamped',
                       truth_rows(data, start_ns=start_ns)))
    plugin = (rosbag2.StoragePlugin.MCAP if storage == 'mcap'
              else rosbag2.StoragePlugin.SQLITE3)
    records = []
    for rank, (topic, _, (stamps, rows)) in enumerate(topics):
        records += [(int(t), rank, topic, row) for t, row in zip(stamps.tolist(), rows)]
    records.sort(key=lambda r: r[:2])
    with rosbag2.Writer(Path(path), version=9, storage_plugin=plugin) as writer:
        conns = {topic: writer.add_connection(topic, msgtype, typestore=store)
                 for topic, msgtype, _ in topics}
        for t, _, topic, row in records:
            writer.write(conns[topic], t, row.tobytes())
    return Path(path)
