"""vector_timing stamp live over real DDS: exact at the vector's stamp, waits, expires."""

import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from quat_tools import core
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from ros_harness import deadline_in, diagnostics_values, quaternion_msg, stamp_ns, vector_msg

pytestmark = pytest.mark.ros
SEC, MS = 10**9, 10**6
OMEGA = 1.5
T0 = 50 * SEC


def q_at(ns):
    return core.from_axis_angle([0.0, 0.0, 1.0], OMEGA * (ns - T0) * 1e-9)


def test_vectors_at_their_stamps_live(start_node, make_client):
    node = start_node({'vector_timing': 'stamp', 'vector_timeout': 0.2})
    c = make_client(node.namespace, inputs=['orientation', 'vector'],
                    outputs=['vector_rotated'])
    seen = []
    c.node.create_subscription(DiagnosticArray, '/diagnostics', seen.append, 10)
    c.wait_for_node()
    for k in range(20):
        t = T0 + k * 10 * MS
        c.pub['orientation'].publish(quaternion_msg(q_at(t), t))
        c.pub['vector'].publish(vector_msg([1.0, 0.0, 0.0], t + 7 * MS))
    out = c.wait_for('vector_rotated', 19)
    for m in out:
        s = stamp_ns(m)
        np.testing.assert_allclose([m.vector.x, m.vector.y, m.vector.z],
                                   core.rotate(q_at(s), [1.0, 0.0, 0.0]), atol=1e-9)
    assert [stamp_ns(m) for m in out] == [T0 + k * 10 * MS + 7 * MS for k in range(19)]

    def values():
        for msg in seen:
            for status in msg.status:
                if status.hardware_id.startswith(node.namespace):
                    return {kv.key: kv.value for kv in status.values}
        return {}
    # the last vector has no later attitude: rejected as future after vector_timeout
    c.spin_until(lambda: values().get('vector rejected (future)') == '1', timeout=10,
                 what='the last vector to expire')
    v = values()
    counts = (v['vector received'], v['vector accepted'], v['vector queued'])
    assert counts == ('20', '19', '0')
    assert len(c.received['vector_rotated']) == 19
    assert node.stop() == 0
    assert "rejected a message on 'vector': future" in node.log


def test_no_vector_lost_to_a_backlog(start_node, make_client):
    # The vectors are sent first, then a burst of orientations that takes the node much
    # longer than vector_timeout to work through (and the client much less to send):
    # each vector waits for an orientation that was received but is behind that backlog.
    # Judged only once what was received is processed, none is rejected but the last
    # one, newer than every orientation; each is rotated by the attitude at its stamp.
    count, every = 8000, 10
    node = start_node({'vector_timing': 'stamp', 'vector_timeout': 0.6,
                       'attitude_history': 60.0, 'publish_rpy': True, 'publish_matrix': True,
                       'qos_depth': 2 * count})
    # queues deep enough for the whole burst: this client does not spin while it sends
    deep = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_ALL, depth=2 * count)
    c = make_client(node.namespace, qos=deep, inputs=['orientation', 'vector'],
                    outputs=['vector_rotated'])
    seen = []
    c.node.create_subscription(DiagnosticArray, '/diagnostics', seen.append, 10)
    c.wait_for_node()
    vector_stamps = [T0 + k * MS + MS // 2 for k in range(0, count - 1, every)]
    # serialized beforehand, so that sending takes this client a fraction of the timeout
    vectors = [serialize_message(vector_msg([1.0, 0.0, 0.0], t))
               for t in vector_stamps + [T0 + count * MS]]
    orientations = [serialize_message(quaternion_msg(q_at(T0 + k * MS), T0 + k * MS))
                    for k in range(count)]
    c.publish_all('vector', vectors)
    # more than DDS holds unacknowledged: a refused write (the node 5000 behind) is sent
    # again, so the node stays behind until the last one is sent
    c.publish_all('orientation', orientations)

    def values():
        return diagnostics_values(seen, node.namespace)

    def settled():
        v = values()
        return (v.get('vector received') == str(len(vectors))
                and v.get('orientation accepted') == str(count)
                and v.get('vector queued') == '0')
    c.spin_until(settled, timeout=60, what='every vector to be rotated or rejected')
    v = values()
    assert (v['vector accepted'], v['vector rejected'], v['vector rejected (future)']) == (
        str(len(vector_stamps)), '1', '1')
    out = c.wait_for('vector_rotated', len(vector_stamps), timeout=30)
    assert sorted(stamp_ns(m) for m in out) == vector_stamps
    for m in out:
        np.testing.assert_allclose([m.vector.x, m.vector.y, m.vector.z],
                                   core.rotate(q_at(stamp_ns(m)), [1.0, 0.0, 0.0]),
                                   atol=1e-9)
    assert node.stop() == 0


def test_no_vector_lost_to_a_backlog_under_a_wait_set_executor():
    # rclpy's own executors take a ready timer before the waiting messages: the node,
    # composed into one, drains what was received before it judges the timeout
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from quat_tools.attitude_node import AttitudeNode
    from rclpy.parameter import Parameter
    count, every = 2000, 10
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=None)
    executor = SingleThreadedExecutor(context=context)
    made = []
    try:
        params = {'vector_timing': 'stamp', 'vector_timeout': 0.05, 'qos_depth': 2 * count,
                  'attitude_history': 60.0}
        node = AttitudeNode(context=context, namespace='/wait_set_backlog',
                            parameter_overrides=[Parameter(k, value=v)
                                                 for k, v in params.items()])
        client = rclpy.create_node('backlog_client', namespace='/wait_set_backlog',
                                   context=context)
        made += [node, client]
        deep = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_ALL, depth=2 * count)
        from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
        pub_q = client.create_publisher(QuaternionStamped, 'orientation', deep)
        pub_v = client.create_publisher(Vector3Stamped, 'vector', deep)
        rotated = []
        client.create_subscription(Vector3Stamped, 'vector_rotated', rotated.append, deep)
        executor.add_node(node)
        executor.add_node(client)
        while pub_q.get_subscription_count() == 0 or pub_v.get_subscription_count() == 0:
            executor.spin_once(timeout_sec=0.05)
        stamps = [T0 + k * MS + MS // 2 for k in range(0, count - 1, every)]
        for t in stamps:
            pub_v.publish(vector_msg([1.0, 0.0, 0.0], t))
        for k in range(count):
            pub_q.publish(quaternion_msg(q_at(T0 + k * MS), T0 + k * MS))
        stats = node._engine.stats
        deadline = deadline_in(60)
        while (stats['orientation'].accepted < count or stats['vector'].queued
               or len(rotated) < stats['vector'].accepted):
            assert time.monotonic() < deadline, 'the burst was not worked through in 60 s'
            executor.spin_once(timeout_sec=0.05)
        assert (stats['vector'].accepted, stats['vector'].rejected) == (len(stamps), 0)
        assert sorted(stamp_ns(m) for m in rotated) == stamps
    finally:
        executor.shutdown()
        for made_node in made:
            made_node.destroy_node()
        rclpy.try_shutdown(context=context)
