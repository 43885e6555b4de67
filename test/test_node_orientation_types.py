"""
attitude_node with each orientation_type over real DDS, and the same messages offline.

The messages are built once (rosbags' serialization), published live as rclpy messages of
the real type and written to a bag for attitude_tool process: both give the same stream.
"""

from bag_factory import orientation_msg, ORIENTATION_MSGTYPES, read_bag, SEC, STORE, write_bag
from diagnostic_msgs.msg import DiagnosticArray
from helpers import tool
import numpy as np
import pytest
from quat_tools import core
from quat_tools.ros_types import message_class
from rclpy.serialization import deserialize_message
from ros_harness import q_of, RELIABLE_ALL, stamp_ns

pytestmark = pytest.mark.ros


def messages(kind, n=12):
    """Return [(stamp_ns, serialized)] of a tumble in kind, random signs, some other tfs."""
    rng = np.random.default_rng(11)
    qs = core.from_axis_angle([1.0, 0.4, 0.2], 0.4 * np.arange(n))
    qs = qs * rng.choice([-1.0, 1.0], size=(n, 1))
    out = []
    for k, q in enumerate(qs):
        ns = 30 * SEC + k * 10**7
        frame = 'map' if kind == 'TFMessage' and k % 4 == 3 else 'world'   # ignored ones
        msg = orientation_msg(kind, q, ns, frame=frame, seed=k)
        out.append((ns, bytes(STORE.serialize_cdr(msg, ORIENTATION_MSGTYPES[kind]))))
    return out


def diagnostics_of(client, node):
    seen = []
    client.node.create_subscription(DiagnosticArray, '/diagnostics', seen.append, 10)

    def mine():
        for msg in seen:
            for status in msg.status:
                if status.hardware_id.startswith(node.namespace):
                    return {kv.key: kv.value for kv in status.values}
        return None
    return mine


@pytest.mark.parametrize('kind', list(ORIENTATION_MSGTYPES))
def test_each_orientation_type_live_equals_offline(tmp_path, start_node, make_client, kind):
    node = start_node({'orientation_type': kind})
    c = make_client(node.namespace, inputs=['vector'], outputs=['attitude'])
    cls = message_class(ORIENTATION_MSGTYPES[kind])
    pub = c.node.create_publisher(cls, 'orientation', RELIABLE_ALL)
    c.pub['orientation'] = pub
    c.wait_for_node()
    sent = messages(kind)
    for _, raw in sent:
        pub.publish(deserialize_message(raw, cls))
    expected = len(sent) - (3 if kind == 'TFMessage' else 0)
    live = c.wait_for('attitude', expected)
    diagnostics = diagnostics_of(c, node)
    c.spin_until(lambda: (diagnostics() or {}).get('orientation received') == str(len(sent)),
                 what='diagnostics counting every message')
    values = diagnostics()
    assert values['orientation accepted'] == str(expected)
    assert values['orientation ignored'] == str(len(sent) - expected)
    assert values['orientation rejected'] == '0'
    assert node.stop() == 0

    topic = '/tf' if kind == 'TFMessage' else '/odom'
    records = [(topic, SEC + k, STORE.deserialize_cdr(raw, ORIENTATION_MSGTYPES[kind]))
               for k, (_, raw) in enumerate(sent)]
    bag = write_bag(tmp_path / 'in', records, types={topic: ORIENTATION_MSGTYPES[kind]})
    run = tool('process', bag, tmp_path / 'out', '--orientation-topic', topic)
    assert run.returncode == 0, run.stderr
    offline = [m for _, m in read_bag(tmp_path / 'out')['/attitude']]
    assert [stamp_ns(m) for m in live] == [stamp_ns(m) for m in offline]
    np.testing.assert_array_equal([q_of(m) for m in live],
                                  [(m.quaternion.w, m.quaternion.x, m.quaternion.y,
                                    m.quaternion.z) for m in offline])
    # sign-continuous
    q = np.array([q_of(m) for m in live])
    assert (np.sum(q[1:] * q[:-1], axis=1) > 0).all()


def test_orientation_type_is_read_only_and_checked(start_node):
    node = start_node({'orientation_type': 'Pose'}, ready=False)
    assert node.proc.wait(30) == 2
    assert "orientation_type must be one of ['QuaternionStamped'" in node.log
    assert 'Traceback' not in node.log
