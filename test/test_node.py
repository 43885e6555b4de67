"""attitude_node over real DDS: the node is its own process, the test talks to it."""

import re
import signal
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from quat_tools import core
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_harness import (imu_msg, matrix_msg, q_of, quaternion_msg, ROOT, stamp_ns,
                         vector_msg)
from scipy.spatial.transform import Rotation

pytestmark = pytest.mark.ros
SEC = 10**9


def rpy_of(msg):
    return np.array([msg.vector.x, msg.vector.y, msg.vector.z])


def vec_of(msg):
    return np.array([msg.vector.x, msg.vector.y, msg.vector.z])


@pytest.fixture
def node_and_client(start_node, make_client):
    """Start a default node and a matched client."""
    node = start_node()
    client = make_client(node.namespace)
    client.wait_for_node()
    return node, client


def test_orientation_in_continuous_attitude_rpy_and_matrix_out(node_and_client):
    node, c = node_and_client
    rng = np.random.default_rng(40)
    truth = core.from_axis_angle([0.3, -0.4, 1.0], np.linspace(0, 4 * np.pi, 60))
    signs = rng.choice([-1.0, 1.0], size=len(truth))
    for i, (q, s) in enumerate(zip(truth, signs)):
        c.pub['orientation'].publish(quaternion_msg(s * q, ns=(100 + i) * SEC + 7))
    att = c.wait_for('attitude', len(truth))
    rpy = c.wait_for('rpy', len(truth))
    mats = c.wait_for('attitude_matrix', len(truth))
    out = np.array([q_of(m) for m in att])
    # same rotations, continuous sign, unit norm, the input's stamps, base_frame: the
    # truth is itself continuous, so the output is it times the sign of the first row
    # (which is the first input's: nothing to be continuous with yet)
    assert np.all(np.einsum('ij,ij->i', truth[1:], truth[:-1]) > 0)
    expected = truth * signs[0]
    np.testing.assert_allclose(out, expected, atol=1e-15)
    assert np.all(np.einsum('ij,ij->i', out[1:], out[:-1]) > 0)
    assert signs.min() < 0 < signs.max()
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-15)
    assert [stamp_ns(m) for m in att] == [(100 + i) * SEC + 7 for i in range(len(truth))]
    assert {m.header.frame_id for m in att + rpy} == {'world'}
    assert [stamp_ns(m) for m in rpy] == [stamp_ns(m) for m in att]
    # continuous multi-turn rpy equal to the core's
    ref = core.continuous_rpy(core.to_rpy(out))
    np.testing.assert_allclose(np.array([rpy_of(m) for m in rpy]), ref, atol=1e-9)
    # matrices, row-major with a 3x3 layout, equal to scipy's
    m = mats[-1]
    layout = [(d.label, d.size, d.stride) for d in m.layout.dim]
    assert layout == [('rows', 3, 9), ('cols', 3, 3)]
    np.testing.assert_allclose(np.reshape(m.data, (3, 3)),
                               Rotation.from_quat(out[-1][[1, 2, 3, 0]]).as_matrix(),
                               atol=1e-15)
    assert node.stop() == 0


@pytest.mark.parametrize('frame', ['body', 'base'])
def test_increments_compose_in_the_chosen_frame(start_node, make_client, frame):
    start = core.from_axis_angle([1.0, 0.0, 0.0], 0.7)
    node = start_node({'increment_frame': frame,
                       'initial_attitude': '[%s]' % ', '.join(map(str, start))})
    c = make_client(node.namespace)
    c.wait_for_node()
    rng = np.random.default_rng(41)
    inc = core.from_axis_angle(rng.normal(size=(80, 3)), rng.uniform(0.1, 2.5, size=80))
    for i, d in enumerate(inc):
        c.pub['increment'].publish(quaternion_msg(d, ns=SEC + i))
    out = np.array([q_of(m) for m in c.wait_for('attitude', len(inc))])
    np.testing.assert_allclose(out, core.compose(inc, start=start, frame=frame), atol=1e-13)
    # independent oracle: scipy composition in the same order
    r = Rotation.from_quat(start[[1, 2, 3, 0]])
    for d in inc:
        dr = Rotation.from_quat(d[[1, 2, 3, 0]])
        r = r * dr if frame == 'body' else dr * r
    np.testing.assert_allclose(core.to_matrix(out[-1]), r.as_matrix(), atol=1e-12)
    assert node.stop() == 0


def test_rotation_matrices_through_180_degrees(node_and_client):
    node, c = node_and_client
    angles = np.linspace(0.0, 2 * np.pi, 37)               # passes exactly pi
    truth = core.from_axis_angle([0.0, 0.6, 0.8], angles)
    for q in truth:
        c.pub['rotation_matrix'].publish(matrix_msg(core.to_matrix(q).ravel()))
    c.pub['rotation_matrix'].publish(matrix_msg(np.eye(3).ravel(), dims=()))   # empty layout
    out = np.array([q_of(m) for m in c.wait_for('attitude', len(truth) + 1)])
    np.testing.assert_allclose(out[:-1], truth, atol=1e-14)     # continuous: no flip at pi
    np.testing.assert_allclose(out[-1], -np.array([1.0, 0, 0, 0]), atol=1e-14)
    assert node.stop() == 0


def test_column_major_matrices(start_node, make_client):
    node = start_node({'matrix_order': 'column_major'})
    c = make_client(node.namespace)
    c.wait_for_node()
    q = core.from_axis_angle([0.2, 0.1, 1.0], 1.0)
    c.pub['rotation_matrix'].publish(matrix_msg(core.to_matrix(q).T.ravel()))
    np.testing.assert_allclose(q_of(c.wait_for('attitude', 1)[0]), q, atol=1e-15)
    assert node.stop() == 0


def test_matrix_output_is_stamped_with_the_node_clock(node_and_client):
    node, c = node_and_client
    before = c.node.get_clock().now().nanoseconds
    c.pub['rotation_matrix'].publish(matrix_msg(np.eye(3).ravel()))
    msg = c.wait_for('attitude', 1)[0]
    after = c.node.get_clock().now().nanoseconds
    assert before <= stamp_ns(msg) <= after
    assert node.stop() == 0


def test_imu_angular_velocity_integration_and_dt_rules(start_node, make_client):
    node = start_node({'imu_max_dt': 0.5})
    c = make_client(node.namespace)
    c.wait_for_node()
    omega = (0.0, 0.0, 1.0)
    stamps = [10 * SEC + k * SEC // 100 for k in range(101)]     # 100 steps of 10 ms
    for t in stamps:
        c.pub['imu'].publish(imu_msg(omega, ns=t))
    out = c.wait_for('attitude', len(stamps))
    np.testing.assert_allclose(q_of(out[0]), [1.0, 0, 0, 0])         # first sets the time
    np.testing.assert_allclose(q_of(out[-1]), core.from_axis_angle([0, 0, 1], 1.0),
                               atol=1e-14)
    # equal stamp (dt = 0) and a gap over imu_max_dt are rejected; integration resumes
    c.pub['imu'].publish(imu_msg(omega, ns=stamps[-1]))
    c.pub['imu'].publish(imu_msg(omega, ns=stamps[-1] + SEC))
    c.pub['imu'].publish(imu_msg(omega, ns=stamps[-1] + SEC + SEC // 10))
    out = c.wait_for('attitude', len(stamps) + 1)
    np.testing.assert_allclose(q_of(out[-1]), core.from_axis_angle([0, 0, 1], 1.1),
                               atol=1e-14)
    node.wait_for_log('bad_dt')
    assert node.stop() == 0


def test_imu_orientation_mode_and_rep145_no_orientation(start_node, make_client):
    node = start_node({'imu_mode': 'orientation'})
    c = make_client(node.namespace)
    c.wait_for_node()
    q = core.from_axis_angle([1.0, 1.0, 0.0], 2.0)
    c.pub['imu'].publish(imu_msg(q=[1.0, 0, 0, 0], ns=SEC, cov0=-1.0))     # no orientation
    c.pub['imu'].publish(imu_msg(q=q, ns=2 * SEC))
    out = c.wait_for('attitude', 1)
    np.testing.assert_allclose(q_of(out[0]), q, atol=1e-15)
    assert len(out) == 1
    node.wait_for_log('no_orientation')
    assert node.stop() == 0


def test_vectors_are_rotated_into_the_base_frame(start_node, make_client):
    node = start_node({'body_frame': 'imu_link', 'base_frame': 'map'})
    c = make_client(node.namespace)
    c.wait_for_node()
    q = core.from_axis_angle([0.0, 0.0, 1.0], np.pi / 2)
    c.pub['orientation'].publish(quaternion_msg(q, ns=SEC))
    c.wait_for('attitude', 1)
    # at the attitude's stamp: rotated by it (vector_timing stamp)
    c.pub['vector'].publish(vector_msg([1.0, 2.0, 3.0], ns=SEC, frame='camera'))  # foreign
    c.pub['vector'].publish(vector_msg([1.0, 2.0, 3.0], ns=SEC, frame='imu_link'))
    c.pub['vector'].publish(vector_msg([0.0, 0.0, 1.0], ns=SEC, frame=''))
    out = c.wait_for('vector_rotated', 2)
    np.testing.assert_allclose(vec_of(out[0]), [-2.0, 1.0, 3.0], atol=1e-15)
    np.testing.assert_allclose(vec_of(out[1]), [0.0, 0.0, 1.0], atol=1e-15)
    assert [stamp_ns(m) for m in out] == [SEC, SEC]
    assert {m.header.frame_id for m in out} == {'map'}
    assert len(out) == 2
    node.wait_for_log('foreign_frame')
    assert node.stop() == 0


BAD_INPUTS = [
    ('orientation', 'zero_norm', lambda: quaternion_msg([0, 0, 0, 0], ns=SEC)),
    ('orientation', 'non_finite', lambda: quaternion_msg([np.nan, 0, 0, 1], ns=SEC)),
    ('orientation', 'non_finite', lambda: quaternion_msg([np.inf, 0, 0, 1], ns=SEC)),
    ('orientation', 'norm_out_of_tolerance', lambda: quaternion_msg([1.5, 0, 0, 0], ns=SEC)),
    ('increment', 'non_finite', lambda: quaternion_msg([1, -np.inf, 0, 0], ns=SEC)),
    ('increment', 'zero_norm', lambda: quaternion_msg([0, 0, 0, 0], ns=SEC)),
    ('rotation_matrix', 'non_finite', lambda: matrix_msg([np.nan] + [0.0] * 8)),
    ('rotation_matrix', 'not_orthonormal', lambda: matrix_msg(np.full(9, 0.5))),
    ('rotation_matrix', 'reflection', lambda: matrix_msg(np.diag([1.0, 1.0, -1.0]).ravel())),
    ('rotation_matrix', 'wrong_size', lambda: matrix_msg(np.eye(3).ravel()[:8])),
    ('rotation_matrix', 'wrong_size', lambda: matrix_msg(np.eye(4).ravel(), dims=())),
    ('rotation_matrix', 'wrong_layout', lambda: matrix_msg(np.eye(3).ravel(),
                                                           dims=((9, 9),))),
    ('rotation_matrix', 'wrong_layout', lambda: matrix_msg(np.eye(3).ravel(), offset=1)),
    ('imu', 'non_finite', lambda: imu_msg([np.nan, 0, 0], ns=SEC)),
    ('vector', 'non_finite', lambda: vector_msg([np.inf, 0, 0], ns=SEC)),
    ('vector', 'foreign_frame', lambda: vector_msg([1, 0, 0], ns=SEC, frame='odom')),
    ('orientation', 'undecodable', lambda: b'\x00\x01\x00\x00\x07\x00'),   # raw CDR bytes
    ('imu', 'undecodable', lambda: b'\x00\x01\x00\x00' + b'\x00' * 40),
]


def latest_status(c, namespace):
    statuses = [s for msg in c.diagnostics for s in msg.status if namespace in s.name]
    return statuses[-1] if statuses else None


def test_every_bad_input_class_is_rejected_counted_and_survived(node_and_client):
    node, c = node_and_client
    c.diagnostics = []
    c.node.create_subscription(DiagnosticArray, '/diagnostics', c.diagnostics.append, 10)
    good = core.from_axis_angle([0.0, 1.0, 0.0], 0.5)
    for topic, _, make in BAD_INPUTS:
        c.pub[topic].publish(make())
    # sentinels after the bad messages, one per output topic, on the same publishers
    c.pub['imu'].publish(imu_msg([0, 0, 0], ns=SEC))         # sets the imu time reference
    c.pub['orientation'].publish(quaternion_msg(good, ns=2 * SEC))
    c.pub['increment'].publish(quaternion_msg([1, 0, 0, 0], ns=2 * SEC))
    c.pub['rotation_matrix'].publish(matrix_msg(core.to_matrix(good).ravel()))
    att = c.wait_for('attitude', 4)
    # then the vector (topics are not ordered among each other: sent beside the
    # attitudes, it may be taken first); a zero stamp takes the latest attitude (the
    # matrix is stamped by the node clock: beside it, any small stamp would be older than
    # the attitude history)
    c.pub['vector'].publish(vector_msg([1, 0, 0], ns=0))
    vec = c.wait_for('vector_rotated', 1)
    for m in att:
        q = np.array(q_of(m))
        assert np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-15
    np.testing.assert_allclose(vec_of(vec[0]), core.rotate(good, [1, 0, 0]), atol=1e-15)
    expected = {}
    for topic, reason, _ in BAD_INPUTS:
        expected[(topic, reason)] = expected.get((topic, reason), 0) + 1

    def counted():
        status = latest_status(c, node.namespace)
        if status is None:
            return False
        values = {kv.key: kv.value for kv in status.values}
        return values.get('vector received') == '3'

    c.spin_until(counted, timeout=10, what='diagnostics counting every message')
    status = latest_status(c, node.namespace)
    values = {kv.key: kv.value for kv in status.values}
    for (topic, reason), n in expected.items():
        assert values[f'{topic} rejected ({reason})'] == str(n), (topic, reason, values)
    for topic in ('orientation', 'increment', 'rotation_matrix', 'imu', 'vector'):
        received, accepted, rejected = (int(values[f'{topic} {k}'])
                                        for k in ('received', 'accepted', 'rejected'))
        assert received == accepted + rejected
        assert rejected == sum(n for (t, _), n in expected.items() if t == topic)
    assert status.level == status.WARN
    assert values['rotation_matrix last rejection'].startswith('wrong_layout: ')
    assert len(c.received['attitude']) == 4 and len(c.received['vector_rotated']) == 1
    log = node.log
    assert "rejected a message on 'rotation_matrix': not_orthonormal" in log
    assert "rejected a message on 'orientation': norm_out_of_tolerance" in log
    # the node is healthy after all that, and diagnostics go back to OK
    c.pub['increment'].publish(quaternion_msg([1, 0, 0, 0], ns=4 * SEC))
    c.wait_for('attitude', 5)
    c.spin_until(lambda: latest_status(c, node.namespace).level == status.OK, timeout=10,
                 what='diagnostics back to OK')
    assert node.stop() == 0


WARNING = re.compile(r"\[WARN\] \[(\d+\.\d+)\] .*rejected a message on 'orientation': zero_norm"
                     r'.*?(?: \((\d+) more like it since the last warning\))?$', re.M)


def test_warnings_are_throttled_with_a_count(node_and_client):
    from diagnostic_msgs.msg import DiagnosticArray
    from quat_tools.attitude_node import WARN_PERIOD_S
    node, c = node_and_client
    diagnostics = []
    c.node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, 10)

    def rejected():
        for msg in reversed(diagnostics):
            for s in msg.status:
                if node.namespace in s.name:
                    return int({kv.key: kv.value for kv in s.values}['orientation rejected'])
        return 0

    for _ in range(50):
        c.pub['orientation'].publish(quaternion_msg([0, 0, 0, 0], ns=SEC))
    c.spin_until(lambda: rejected() == 50, what='the node counting 50 rejections')
    time.sleep(WARN_PERIOD_S + 0.1)          # the throttle window is a time: let it pass
    c.pub['orientation'].publish(quaternion_msg([0, 0, 0, 0], ns=SEC))
    c.spin_until(lambda: len(WARNING.findall(node.log)) >= 2 and rejected() == 51,
                 what='the warning after the window')
    warnings = [(float(t), int(n or 0)) for t, n in WARNING.findall(node.log)]
    # the first warning of a kind carries no count; at most one warning per window; and
    # every rejection is either warned or counted in the next warning
    assert warnings[0][1] == 0
    assert all(b[0] - a[0] >= 1.0 for a, b in zip(warnings, warnings[1:]))   # README: 1 s
    assert len(warnings) + sum(n for _, n in warnings) == 51
    assert node.stop() == 0


def test_reset_service(node_and_client):
    from std_srvs.srv import Trigger
    node, c = node_and_client
    step = core.from_axis_angle([0, 0, 1], 0.3)
    for i in range(3):
        c.pub['increment'].publish(quaternion_msg(step, ns=SEC + i))
    c.wait_for('attitude', 3)
    client = c.node.create_client(Trigger, f'{node.namespace}/attitude_node/reset')
    c.spin_until(client.service_is_ready, what='the ~/reset service')
    future = client.call_async(Trigger.Request())
    c.spin_until(future.done, what='the reset response')
    assert future.result().success
    assert '[1.0, 0.0, 0.0, 0.0]' in future.result().message
    c.pub['increment'].publish(quaternion_msg(step, ns=SEC))     # older stamp: no stale
    out = c.wait_for('attitude', 4)
    np.testing.assert_allclose(q_of(out[-1]), step, atol=1e-15)
    assert node.stop() == 0


def test_time_jumps_reset_and_stale_messages_are_rejected(node_and_client):
    node, c = node_and_client
    step = core.from_axis_angle([1, 0, 0], 0.2)
    for t in (100.0, 100.5, 101.0):
        c.pub['increment'].publish(quaternion_msg(step, ns=int(t * SEC)))
    c.wait_for('attitude', 3)
    c.pub['increment'].publish(quaternion_msg(step, ns=int(100.2 * SEC)))   # stale: 0.8 s
    c.pub['increment'].publish(quaternion_msg(step, ns=int(10 * SEC)))      # jump: restart
    out = c.wait_for('attitude', 4)
    np.testing.assert_allclose(q_of(out[2]), core.from_axis_angle([1, 0, 0], 0.6),
                               atol=1e-14)
    np.testing.assert_allclose(q_of(out[3]), step, atol=1e-15)   # after the reset
    assert stamp_ns(out[3]) == 10 * SEC
    log = node.wait_for_log('jumped back in time')
    assert "rejected a message on 'increment': stale" in log
    # zero stamps skip the ordering checks; the output takes the node clock (no stamp)
    before = time.time_ns()
    c.pub['increment'].publish(quaternion_msg(step, ns=0))
    out = c.wait_for('attitude', 5)
    assert before <= stamp_ns(out[4]) <= time.time_ns()
    assert node.stop() == 0


def test_sim_time_clock_jump_back_resets(start_node, make_client):
    from rosgraph_msgs.msg import Clock
    node = start_node({'use_sim_time': True})
    c = make_client(node.namespace)
    clock_pub = c.node.create_publisher(Clock, '/clock', 10)
    c.wait_for_node()
    c.spin_until(lambda: clock_pub.get_subscription_count() > 0, what='/clock matching')

    def tick(sec):
        msg = Clock()
        msg.clock.sec = sec
        clock_pub.publish(msg)

    tick(1000)
    step = core.from_axis_angle([0, 1, 0], 0.4)
    c.pub['increment'].publish(quaternion_msg(step, ns=0))
    c.wait_for('attitude', 1)
    tick(5)
    node.wait_for_log('the clock jumped back')
    c.pub['increment'].publish(quaternion_msg(step, ns=0))
    out = c.wait_for('attitude', 2)
    np.testing.assert_allclose(q_of(out[-1]), step, atol=1e-15)
    assert node.stop() == 0


def test_best_effort_publisher_to_reliable_node_warns_with_the_fix(start_node, make_client):
    node = start_node()
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    make_client(node.namespace, qos=best_effort, inputs=['increment'], outputs=[])
    node.wait_for_log('qos_reliability:=best_effort')
    assert node.stop() == 0


def test_best_effort_node_hears_best_effort_publishers(start_node, make_client):
    node = start_node({'qos_reliability': 'best_effort', 'qos_history': 'keep_last',
                       'qos_depth': 50})
    best_effort = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT)
    c = make_client(node.namespace, qos=best_effort, inputs=['increment'],
                    outputs=['attitude'])
    c.wait_for_node()
    c.pub['increment'].publish(quaternion_msg([1, 0, 0, 0], ns=SEC))
    c.wait_for('attitude', 1)
    assert node.stop() == 0


def test_params_file_and_remapping(start_node, make_client, tmp_path):
    text = (ROOT / 'config' / 'attitude_node.yaml').read_text()
    text = text.replace('base_frame: world', 'base_frame: odom')
    text = text.replace('increment_frame: body', 'increment_frame: base')
    params = tmp_path / 'params.yaml'
    params.write_text(text)
    node = start_node(extra_args=['--params-file', str(params), '-r', 'attitude:=attitude_out',
                                  '-r', 'increment:=gyro_delta'])
    assert 'increments in the base frame' in node.log
    c = make_client(node.namespace, inputs=[], outputs=[])
    from geometry_msgs.msg import QuaternionStamped
    pub = c.node.create_publisher(QuaternionStamped, 'gyro_delta', 10)
    got = []
    c.node.create_subscription(QuaternionStamped, 'attitude_out', got.append, 10)
    c.spin_until(lambda: pub.get_subscription_count() > 0, what='remapped matching')
    pub.publish(quaternion_msg([1, 0, 0, 0], ns=SEC))
    c.spin_until(lambda: got, what='remapped output')
    assert got[0].header.frame_id == 'odom'
    assert node.stop() == 0


def test_a_shutdown_between_the_check_and_the_wait_ends_the_spin_cleanly():
    # a signal can shut the context down after spin's context.ok() and before spin_once:
    # a fresh-clone run met it (SIGTERM, exit code 1 and rcl's "context is not valid");
    # here the shutdown comes exactly there, from should_stop
    import rclpy
    from quat_tools.attitude_node import AttitudeNode, spin
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=None)
    node = AttitudeNode(context=context)
    calls = []

    def shut_down_then_go_on():
        calls.append(1)
        if len(calls) == 3:
            rclpy.try_shutdown(context=context)
        return False

    try:
        spin(node, should_stop=shut_down_then_go_on)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert len(calls) == 3


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signals_end_the_node_cleanly(start_node, sig):
    node = start_node()
    assert node.stop(sig) == 0
    assert 'Traceback' not in node.log


def handles_sigterm(pid):
    """Return whether a process catches SIGTERM now (its SigCgt mask in /proc)."""
    with open(f'/proc/{pid}/status') as f:
        caught = next(line for line in f if line.startswith('SigCgt:')).split()[1]
    return bool(int(caught, 16) >> (signal.SIGTERM - 1) & 1)


def test_stopped_many_times_at_any_moment_the_node_always_exits_cleanly():
    # a SIGABRT at shutdown is a crash whatever library raises it: 30 starts, each stopped
    # by SIGINT or SIGTERM at a seeded moment from the program's first line (its handlers,
    # set before the imports: the interpreter catches no SIGTERM of its own) to well
    # after ready; every one exits 0 without a traceback, and its log is kept if not
    import random
    from ros_harness import NodeProcess, unique_namespace
    rng = random.Random(35)
    failures = []
    for k in range(30):
        node = NodeProcess(unique_namespace('stop'), {'imu_max_dt': '1'})
        deadline = time.monotonic() + 120
        while not handles_sigterm(node.proc.pid):
            assert time.monotonic() < deadline and node.proc.poll() is None, node.log
            time.sleep(0.001)
        if k % 3 == 0:
            node.wait_for_log('ready:', timeout=120)
        time.sleep(rng.uniform(0.0, 2.0))
        sig = rng.choice([signal.SIGINT, signal.SIGTERM])
        code = node.stop(sig, timeout=60)
        log = node.log
        if code != 0 or 'Traceback' in log:
            failures.append(f'start {k}, {sig!r}: exit code {code}\n{log}')
    assert not failures, '\n\n'.join(failures)
