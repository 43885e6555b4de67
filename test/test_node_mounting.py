"""mounting_from_tf live over real DDS: /tf_static transient local, late, changed, vectors."""

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TransformStamped
import numpy as np
import pytest
from quat_tools import core
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from ros_harness import diagnostics_values, imu_msg, q_of, vector_msg
from scipy.spatial.transform import Rotation

pytestmark = pytest.mark.ros
SEC, MS = 10**9, 10**6
T0 = 20 * SEC
MOUNT = (0.7071067811865476, 0.0, 0.0, 0.7071067811865476)
STATIC = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                    depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def static_message(links):
    from tf2_msgs.msg import TFMessage
    msg = TFMessage()
    for parent, child, q in links:
        t = TransformStamped()
        t.header.frame_id, t.child_frame_id = parent, child
        r = t.transform.rotation
        r.w, r.x, r.y, r.z = map(float, q)
        msg.transforms.append(t)
    return msg


def imu_in(frame, q, ns):
    msg = imu_msg(q=q, ns=ns)
    msg.header.frame_id = frame
    return msg


def test_mountings_from_tf_static_live(start_node, make_client):
    from tf2_msgs.msg import TFMessage
    node = start_node({'mounting_from_tf': True, 'imu_mode': 'orientation',
                       'vector_timing': 'latest'})
    c = make_client(node.namespace, inputs=['imu', 'vector'],
                    outputs=['attitude', 'vector_rotated'])
    seen = []
    c.node.create_subscription(DiagnosticArray, '/diagnostics', seen.append, 10)
    c.wait_for_node()

    def values():
        return diagnostics_values(seen, node.namespace)
    q_imu = core.from_axis_angle([0.2, 0.5, -0.7], 1.3)
    # before any static transform: no_mounting, nothing published
    for k in range(3):
        c.pub['imu'].publish(imu_in('imu_link', q_imu, T0 + k * MS))
    c.spin_until(lambda: values().get('imu rejected (no_mounting)') == '3', timeout=15,
                 what='three imu messages rejected as no_mounting')
    assert c.received['attitude'] == []
    node.wait_for_log("rejected a message on 'imu': no_mounting: no static transform gives "
                      "the mounting of frame_id 'imu_link' in body_frame 'base_link'")
    # the static transform, latched: from then on the imu's mounting is known
    static = c.node.create_publisher(TFMessage, '/tf_static', STATIC)
    static.publish(static_message([('base_link', 'imu_link', MOUNT)]))
    c.spin_until(lambda: values().get('tf_static accepted') == '1', timeout=15,
                 what='the static transform to arrive')
    c.pub['imu'].publish(imu_in('imu_link', q_imu, T0 + 10 * MS))
    out = c.wait_for('attitude', 1)
    want = Rotation.from_quat(np.asarray(q_imu)[[1, 2, 3, 0]]) * Rotation.from_quat(
        np.asarray(MOUNT)[[1, 2, 3, 0]]).inv()
    got = Rotation.from_quat(np.asarray(q_of(out[0]))[[1, 2, 3, 0]])
    assert got.approx_equal(want, atol=1e-12)
    # a vector in the sensor frame: turned by the mounting, then by the attitude
    c.pub['vector'].publish(vector_msg([1.0, 2.0, 3.0], T0 + 11 * MS, frame='imu_link'))
    rotated = c.wait_for('vector_rotated', 1)[0].vector
    np.testing.assert_allclose([rotated.x, rotated.y, rotated.z],
                               (want * Rotation.from_quat(np.asarray(MOUNT)[[1, 2, 3, 0]])
                                ).apply([1.0, 2.0, 3.0]), atol=1e-12)
    # a changed mounting is refused by name; the first stays
    other = core.from_axis_angle([0.0, 0.0, 1.0], 0.2)
    static.publish(static_message([('base_link', 'imu_link', other)]))
    node.wait_for_log("rejected a message on 'tf_static': mounting_changed: the mounting "
                      "of 'imu_link' changed")
    c.pub['imu'].publish(imu_in('imu_link', q_imu, T0 + 20 * MS))
    out = c.wait_for('attitude', 2)
    assert Rotation.from_quat(np.asarray(q_of(out[1]))[[1, 2, 3, 0]]).approx_equal(
        want, atol=1e-12)
    assert node.stop() == 0


def test_a_transform_published_before_the_node_starts_arrives(start_node, make_client,
                                                              ros_context):
    # transient local, as tf2: a robot_state_publisher that ran first is heard
    import rclpy
    from tf2_msgs.msg import TFMessage
    from ros_harness import unique_namespace
    namespace = unique_namespace('mount')
    publisher_node = rclpy.create_node('early_static', context=ros_context)
    try:
        static = publisher_node.create_publisher(TFMessage, '/tf_static', STATIC)
        static.publish(static_message([('base_link', f'{namespace[1:]}_imu', MOUNT)]))
        node = start_node({'mounting_from_tf': True, 'imu_mode': 'orientation'},
                          namespace=namespace)
        c = make_client(node.namespace, inputs=['imu'], outputs=['attitude'])
        seen = []
        c.node.create_subscription(DiagnosticArray, '/diagnostics', seen.append, 10)
        c.wait_for_node()
        c.spin_until(lambda: diagnostics_values(seen, namespace).get('tf_static accepted')
                     == '1', timeout=20, what='the early static transform')
        c.pub['imu'].publish(imu_in(f'{namespace[1:]}_imu', (1.0, 0.0, 0.0, 0.0), T0))
        out = c.wait_for('attitude', 1, timeout=20)
        # a level sensor reading the identity: the body is the mounting undone, q_BS*
        np.testing.assert_allclose(np.abs(np.dot(q_of(out[0]), core.conjugate(MOUNT))), 1.0,
                                   atol=1e-12)
        assert node.stop() == 0
    finally:
        publisher_node.destroy_node()


def test_a_late_transform_live_as_process_gives_it(tmp_path, start_node, make_client):
    # a recording whose /tf_static comes after a second of imu messages, replayed into the
    # node at its recorded timing: the same no_mounting messages and the same stream
    import subprocess
    from bag_factory import imu, read_bag, tf_static, write_bag
    from ros_harness import BIN, ros_env, unique_namespace
    ns = unique_namespace('latemount')
    frame = f'{ns[1:]}_imu'
    rng = np.random.default_rng(5)
    records = []
    for k in range(120):
        t = T0 + k * 10 * MS + (300 * MS if k >= 60 else 0)      # a gap around the transform
        q = core.from_axis_angle(rng.normal(size=3), rng.uniform(0, 3))
        records.append((f'{ns}/imu', t, imu(t, q=q, frame=frame)))
    records.insert(60, ('/tf_static', T0 + 59 * 10 * MS + 150 * MS,
                        tf_static([('base_link', frame, MOUNT)])))
    bag = write_bag(tmp_path / 'bag', records)
    params = ['-p', 'mounting_from_tf:=true', '-p', 'imu_mode:=orientation']
    tool = str(BIN / 'attitude_tool')
    run = subprocess.run([tool, 'process', str(bag), str(tmp_path / 'offline'), '--imu-topic',
                          f'{ns}/imu', *params], capture_output=True, text=True, timeout=300,
                         env=ros_env())
    assert run.returncode == 0, run.stderr
    assert 'no_mounting 60' in run.stdout + run.stderr
    offline = [m for _, m in read_bag(tmp_path / 'offline')['/attitude']]
    assert len(offline) == 60
    node = start_node({'mounting_from_tf': True, 'imu_mode': 'orientation'}, namespace=ns)
    c = make_client(ns, inputs=[], outputs=['attitude'])
    seen = []
    c.node.create_subscription(DiagnosticArray, '/diagnostics', seen.append, 10)
    c.wait_for_node()
    proc = subprocess.Popen([tool, 'replay', str(bag), '--rate', '1', '--wait-subscribers',
                             '30'], env=ros_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    c.spin_until(lambda: proc.poll() is not None, 60, 'the replay to finish')
    assert proc.returncode == 0, proc.communicate()[1]
    live = c.wait_for('attitude', 60)
    c.spin_until(lambda: diagnostics_values(seen, ns).get('imu rejected (no_mounting)')
                 == '60', timeout=15, what='the 60 imu messages before the transform')
    assert [m.header.stamp.sec * SEC + m.header.stamp.nanosec for m in live] == [
        m.header.stamp.sec * SEC + m.header.stamp.nanosec for m in offline]
    # per message live, in arrays offline: the mounting's product to rounding
    np.testing.assert_allclose([q_of(m) for m in live], [q_of(m) for m in offline],
                               rtol=0, atol=1e-15)
    assert node.stop() == 0
