"""
Inputs stamped zero are no stamp: the outputs take the receive time, live and offline.

(A drone's EKF odometry in a public recording has every stamp 0.) The node clock live, the
bag time offline; /tf broadcasts one transform per message.
"""

import os
import time

from bag_factory import orientation_msg, read_bag, SEC, write_bag
from helpers import stamp_ns, tool
import numpy as np
import pytest
from quat_tools import core

N = 40
MS = 10**6


def odometry_bag(path, stamp=0):
    qs = core.from_axis_angle([0.2, 1.0, 0.3], 0.05 * np.arange(N))
    records = [('/odom', 5 * SEC + k * 20 * MS, orientation_msg('Odometry', q, stamp, seed=k))
               for k, q in enumerate(qs)]
    return write_bag(path, records, types={'/odom': 'nav_msgs/msg/Odometry'}), records


def test_process_stamps_zero_stamped_odometry_with_the_bag_time(tmp_path):
    bag, records = odometry_bag(tmp_path / 'in')
    bag_times = [t for _, t, _ in records]
    run = tool('process', bag, tmp_path / 'out', '--orientation-topic', '/odom', '-p',
               'publish_tf:=true', '-p', 'publish_imu:=true')
    assert run.returncode == 0, run.stderr
    out = read_bag(tmp_path / 'out')
    assert [stamp_ns(m) for _, m in out['/attitude']] == bag_times
    assert [stamp_ns(m) for _, m in out['/attitude_imu']] == bag_times
    transforms = [m.transforms[0] for _, m in out['/tf']]
    assert len(transforms) == N                               # one per message
    assert [stamp_ns(t) for t in transforms] == bag_times
    run = tool('export', bag, '-o', tmp_path / 'a.csv', '--orientation-topic', '/odom')
    assert run.returncode == 0, run.stderr
    rows = (tmp_path / 'a.csv').read_text().splitlines()[1:]
    assert [int(r.split(',')[0]) for r in rows] == bag_times


def test_a_stamped_recording_keeps_its_stamps(tmp_path):
    bag, records = odometry_bag(tmp_path / 'in', stamp=77 * SEC)
    run = tool('process', bag, tmp_path / 'out', '--orientation-topic', '/odom')
    assert run.returncode == 0, run.stderr
    assert {stamp_ns(m) for _, m in read_bag(tmp_path / 'out')['/attitude']} == \
        {77 * SEC}


@pytest.mark.ros
def test_live_zero_stamps_take_the_node_clock_and_are_counted(start_node, make_client):
    from diagnostic_msgs.msg import DiagnosticArray
    from ros_harness import RELIABLE_ALL
    from quat_tools.ros_types import message_class
    frame = f'body_{os.getpid()}_{time.monotonic_ns()}'
    node = start_node({'orientation_type': 'Odometry', 'publish_tf': 'true',
                       'body_frame': frame})
    client = make_client(node.namespace, inputs=[], outputs=['attitude'])
    seen, diagnostics = [], []
    client.node.create_subscription(message_class('tf2_msgs/msg/TFMessage'), '/tf',
                                    lambda m: seen.extend(m.transforms), RELIABLE_ALL)
    client.node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, 10)
    Odometry = message_class('nav_msgs/msg/Odometry')
    pub = client.node.create_publisher(Odometry, 'orientation', RELIABLE_ALL)
    client.wait_for_node()
    client.spin_until(lambda: pub.get_subscription_count() > 0, what='the odometry input')
    before = time.time_ns()
    for k in range(N):
        msg = Odometry()
        msg.header.frame_id, msg.child_frame_id = 'world', frame
        w, x, y, z = core.from_axis_angle([0, 0, 1], 0.01 * k)
        o = msg.pose.pose.orientation
        o.w, o.x, o.y, o.z = w, x, y, z
        pub.publish(msg)
        time.sleep(0.002)
    attitudes = client.wait_for('attitude', N, timeout=30)
    stamps = [stamp_ns(m) for m in attitudes]
    assert all(before <= s <= time.time_ns() for s in stamps)
    assert stamps == sorted(stamps) and len(set(stamps)) == N
    client.spin_until(lambda: len([t for t in seen if t.child_frame_id == frame]) >= N,
                      what=f'{N} transforms')

    def values():
        for msg in reversed(diagnostics):
            for status in msg.status:
                if node.namespace in status.name:
                    return {kv.key: kv.value for kv in status.values}
        return {}
    client.spin_until(lambda: values().get('orientation zero stamps') == str(N), timeout=10,
                      what='the zero stamps counted')
    assert node.stop() == 0
