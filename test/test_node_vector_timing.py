"""vector_timing stamp live over real DDS: exact at the vector's stamp, waits, expires."""

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from quat_tools import core
from ros_harness import quaternion_msg, stamp_ns, vector_msg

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
