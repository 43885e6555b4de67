"""
Hostile input, fuzzed with hypothesis: the live node and ``attitude_tool process``.

Thousands of messages with adversarial fields (NaN, +-Inf, huge and subnormal floats,
zero and near-zero quaternions, matrices of every wrong size and layout, reflections,
stamps out of order, equal, zero, far in the future, jumping back, undecodable bytes),
interleaved with valid ones. The invariants: the node never dies, never publishes a
non-finite or non-unit attitude, never publishes for a rejected message, and its
diagnostics account for every message (received = accepted + rejected = sent).
"""

from bag_factory import imu as bag_imu, matrix as bag_matrix, quaternion as bag_quaternion
from bag_factory import read_bag, vector as bag_vector
from hypothesis import given, HealthCheck, Phase, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from quat_tools import core
from quat_tools.bag import processing
from quat_tools.parameters import Settings

SEC = 10**9
WEIRD = [0.0, -0.0, 5e-324, 1e-310, 1e-160, 1e-9, 1.0, -1.0, 0.5, 1e154, 1e300, -1e308,
         float('nan'), float('inf'), float('-inf')]
floats = st.one_of(st.sampled_from(WEIRD), st.floats(allow_nan=True, allow_infinity=True),
                   st.floats(-2.0, 2.0))


def unit(draw):
    q = np.array(draw(st.lists(st.floats(-1, 1), min_size=4, max_size=4)))
    n = np.linalg.norm(q)
    return (q / n).tolist() if n > 1e-3 else [1.0, 0.0, 0.0, 0.0]


def quaternion_values(draw):
    kind = draw(st.sampled_from(['unit', 'unit', 'weird', 'zero', 'tiny', 'off_norm']))
    if kind == 'unit':
        return unit(draw)
    if kind == 'zero':
        return [0.0, 0.0, 0.0, 0.0]
    if kind == 'tiny':
        return [draw(st.sampled_from([1e-320, 1e-300, 1e-12])), 0.0, 0.0, 0.0]
    if kind == 'off_norm':
        return (np.array(unit(draw)) * draw(st.sampled_from([0.98, 1.02, 3.0]))).tolist()
    return draw(st.lists(floats, min_size=4, max_size=4))


def matrix_values(draw):
    kind = draw(st.sampled_from(['rotation', 'rotation', 'reflection', 'weird', 'size']))
    if kind in ('rotation', 'reflection'):
        m = core.to_matrix(unit(draw))
        if kind == 'reflection':
            m = m @ np.diag([1.0, 1.0, -1.0])
        return m.ravel().tolist(), ((3, 9), (3, 3)) if draw(st.booleans()) else ()
    if kind == 'weird':
        return draw(st.lists(floats, min_size=9, max_size=9)), ((3, 9), (3, 3))
    size = draw(st.sampled_from([0, 1, 8, 10, 12, 16]))
    dims = draw(st.sampled_from([(), ((9, 1),), ((3, 9), (3, 3)), ((4, 4), (4, 1)),
                                 ((3, 9), (3, 3), (1, 1))]))
    return np.eye(4).ravel()[:size].tolist() if size <= 16 else [], dims


class Stamps:
    """Adversarial stamps per topic: in order, equal, zero, back a little or a lot, future."""

    def __init__(self):
        self.last = {}

    def draw(self, draw, topic):
        last = self.last.get(topic, 100 * SEC)
        kind = draw(st.sampled_from(['next', 'next', 'next', 'equal', 'zero', 'back_small',
                                     'back_big', 'future']))
        ns = {'next': last + 10**6, 'equal': last, 'zero': 0, 'back_small': last - SEC // 2,
              'back_big': last - 5 * SEC, 'future': (2**31 - 1) * SEC}[kind]
        ns = max(ns, 0)
        if ns:
            self.last[topic] = ns
        return ns


def draw_message(draw, stamps, make):
    """Draw one (topic, message) with make = the message constructors of one library."""
    topic = draw(st.sampled_from(['orientation', 'increment', 'rotation_matrix', 'imu',
                                  'vector', 'garbage']))
    if topic == 'garbage':
        topic = draw(st.sampled_from(['orientation', 'increment', 'imu', 'vector',
                                      'rotation_matrix']))
        junk = draw(st.binary(min_size=1, max_size=80))   # see RELIABILITY.md: no empty payload
        return topic, junk if draw(st.booleans()) else b'\x00\x01\x00\x00' + junk
    if topic in ('orientation', 'increment'):
        return topic, make['quaternion'](quaternion_values(draw), stamps.draw(draw, topic))
    if topic == 'rotation_matrix':
        values, dims = matrix_values(draw)
        return topic, make['matrix'](values, dims)
    if topic == 'imu':
        omega = draw(st.one_of(st.lists(floats, min_size=3, max_size=3),
                               st.lists(st.floats(-5, 5), min_size=3, max_size=3)))
        cov0 = draw(st.sampled_from([0.0, -1.0, 0.01]))
        return topic, make['imu'](omega, quaternion_values(draw), stamps.draw(draw, topic),
                                  cov0)
    frame = draw(st.sampled_from(['', 'base_link', 'camera']))
    v = draw(st.one_of(st.lists(floats, min_size=3, max_size=3),
                       st.lists(st.floats(-10, 10), min_size=3, max_size=3)))
    return topic, make['vector'](v, stamps.draw(draw, topic), frame)


def live_builders():
    """Return the rclpy message constructors (imported here: the module is ROS-free)."""
    from ros_harness import imu_msg, matrix_msg, quaternion_msg, vector_msg
    return {
        'quaternion': lambda q, ns: quaternion_msg(q, ns=ns),
        'matrix': lambda values, dims: matrix_msg(values, dims=dims),
        'imu': lambda omega, q, ns, cov0: imu_msg(omega, q, ns=ns, cov0=cov0),
        'vector': lambda v, ns, frame: vector_msg(v, ns=ns, frame=frame),
    }


def check_attitudes(quaternions):
    q = np.array(quaternions, dtype=float).reshape(-1, 4)
    assert np.all(np.isfinite(q))
    assert np.all(np.abs(np.linalg.norm(q, axis=1) - 1.0) < 1e-12)


@pytest.fixture
def fuzz_target(start_node, make_client):
    from diagnostic_msgs.msg import DiagnosticArray
    node = start_node()
    client = make_client(node.namespace, outputs=['attitude', 'vector_rotated'])
    client.diagnostics = []
    client.node.create_subscription(DiagnosticArray, '/diagnostics', client.diagnostics.append,
                                    10)
    client.wait_for_node()
    client.sent = dict.fromkeys(client.pub, 0)
    client.stamps = Stamps()
    client.builders = live_builders()
    return node, client


@settings(max_examples=30, deadline=None, phases=[Phase.explicit, Phase.generate],
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                 HealthCheck.data_too_large, HealthCheck.large_base_example])
@given(data=st.data())
@pytest.mark.ros
def test_the_live_node_survives_and_accounts_for_hostile_input(fuzz_target, data):
    node, c = fuzz_target
    # all drawn first: an example hypothesis abandons while drawing has sent nothing
    batch = [draw_message(data.draw, c.stamps, c.builders) for _ in range(100)]
    for topic, msg in batch:
        c.pub[topic].publish(msg)
        c.sent[topic] += 1

    def values():
        for msg in reversed(c.diagnostics):
            for status in msg.status:
                if node.namespace in status.name:
                    return {kv.key: kv.value for kv in status.values}
        return {}

    c.spin_until(lambda: all(values().get(f'{t} received') == str(n)
                             for t, n in c.sent.items()), timeout=30,
                 what=f'diagnostics counting every message sent {c.sent}')
    v = values()
    accepted = {}
    for topic, n in c.sent.items():
        received, acc, rej = (int(v[f'{topic} {k}']) for k in
                              ('received', 'accepted', 'rejected'))
        assert received == n == acc + rej
        reasons = sum(int(val) for key, val in v.items()
                      if key.startswith(f'{topic} rejected ('))
        assert reasons == rej
        accepted[topic] = acc
    n_att = sum(accepted[t] for t in ('orientation', 'increment', 'rotation_matrix', 'imu'))
    c.wait_for('attitude', n_att, timeout=30)
    c.wait_for('vector_rotated', accepted['vector'], timeout=30)
    # nothing for a rejected message: the node's own count of what it published (taken
    # after every message was received) equals what arrived here
    assert int(v['outputs']) == len(c.received['attitude']) == n_att
    assert int(v['vector outputs']) == len(c.received['vector_rotated']) == accepted['vector']
    check_attitudes([(m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z)
                     for m in c.received['attitude']])
    assert np.all(np.isfinite([(m.vector.x, m.vector.y, m.vector.z)
                               for m in c.received['vector_rotated']]))
    assert node.proc.poll() is None, node.log                 # still alive


BAG = {
    'quaternion': lambda q, ns: bag_quaternion(q, ns),
    'matrix': lambda values, dims: bag_matrix(values, dims=dims),
    'imu': lambda omega, q, ns, cov0: bag_imu(ns, omega=omega, q=q, cov0=cov0),
    'vector': lambda v, ns, frame: bag_vector(v, ns, frame),
}


@settings(max_examples=10, deadline=None, phases=[Phase.explicit, Phase.generate],
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                 HealthCheck.data_too_large, HealthCheck.large_base_example])
@given(data=st.data())
def test_process_survives_and_accounts_for_bags_of_hostile_input(tmp_path_factory, data):
    from bag_factory import STORE, TYPES
    tmp = tmp_path_factory.mktemp('fuzz')
    stamps = Stamps()
    records, raw_records, sent = [], [], {}
    for k in range(150):
        topic, msg = draw_message(data.draw, stamps, BAG)
        sent[topic] = sent.get(topic, 0) + 1
        if isinstance(msg, bytes):
            raw_records.append((f'/{topic}', k, msg))
        else:
            records.append((f'/{topic}', k, msg))
    bag = tmp / 'in'
    from rosbags.rosbag2 import StoragePlugin, Writer
    storage = data.draw(st.sampled_from(['sqlite3', 'mcap']))
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(bag, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for topic, bag_ns, msg in sorted(records + raw_records, key=lambda r: r[1]):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, TYPES[topic[1:]], typestore=STORE)
            raw = msg if isinstance(msg, bytes) else STORE.serialize_cdr(msg, TYPES[topic[1:]])
            writer.write(conns[topic], bag_ns, raw)
    # the default frames, or a mounted NED sensor with a gyro bias (every input converted)
    settings = data.draw(st.sampled_from([
        Settings(), Settings(input_convention='ned_frd', gyro_bias=[0.01, -0.02, 0.0],
                             mounting_rotation=[0.5, 0.5, -0.5, 0.5])]))
    summary = processing.process(bag, tmp / 'out', settings)
    assert dict(summary.read) == {f'/{t}': n for t, n in sent.items()}
    rejected = {t: sum(r.values()) for t, r in summary.rejected.items()}
    out = read_bag(tmp / 'out')
    attitudes = out.get('/attitude', [])
    accepted = {t: n - rejected.get(t, 0) for t, n in summary.read.items()}
    n_att = sum(accepted.get(f'/{t}', 0)
                for t in ('orientation', 'increment', 'rotation_matrix', 'imu'))
    assert len(attitudes) == n_att
    assert len(out.get('/vector_rotated', [])) == accepted.get('/vector', 0)
    check_attitudes([(m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z)
                     for _, m in attitudes])
