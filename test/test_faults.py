"""Faults: publishers that die and come back or share a topic; the node killed mid-stream."""

import signal
import subprocess
import sys
import tempfile
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from quat_tools import core
from ros_harness import deadline_in, ROOT, ros_env

pytestmark = pytest.mark.ros
SEC = 10**9
SCRIPT = str(ROOT / 'test' / 'publisher_script.py')


def publisher(ns, count, start_ns, rate=200.0, step_ns=5_000_000, name='fault_publisher'):
    env = ros_env()
    env['PYTHONPATH'] = str(ROOT / 'test')
    # its output goes to a file, not a pipe nobody reads while it runs (a full pipe blocks
    # the writer); finish() shows it when the publisher fails
    log = tempfile.TemporaryFile(mode='w+')
    proc = subprocess.Popen([sys.executable, SCRIPT, '--ns', ns, '--count', str(count),
                             '--start-ns', str(start_ns), '--rate', str(rate),
                             '--step-ns', str(step_ns), '--name', name],
                            env=env, stdout=log, stderr=subprocess.STDOUT, text=True)
    proc.log = log
    return proc


def finish(proc, client, timeout=200):
    """Spin until the publisher exits (its own waits total at most 140 s plus its sending)."""
    deadline = deadline_in(timeout)
    while proc.poll() is None and time.monotonic() < deadline:
        client.executor.spin_once(timeout_sec=0.05)
    if proc.poll() is None:
        proc.kill()
        proc.wait(10)
    proc.log.seek(0)
    output = proc.log.read()
    proc.log.close()
    assert proc.returncode == 0, f'the publisher, exit {proc.returncode}:\n{output}'


def quats(client):
    return np.array([(m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z)
                     for m in client.received['attitude']])


def yaw_stream(n, step=0.01):
    return core.from_axis_angle([0.0, 0.0, 1.0], step * np.arange(1, n + 1))


def test_a_publisher_that_dies_and_comes_back(start_node, make_client):
    node = start_node()
    c = make_client(node.namespace, inputs=[], outputs=['attitude'])
    c.wait_for_node()                   # its subscription matched before anything is sent
    first = publisher(node.namespace, 100, 10 * SEC)
    finish(first, c)
    c.wait_for('attitude', 100)
    second = publisher(node.namespace, 100, 10 * SEC + 100 * 5_000_000)   # carries on
    finish(second, c)
    c.wait_for('attitude', 200)
    np.testing.assert_allclose(quats(c), yaw_stream(200), atol=1e-13)
    assert node.proc.poll() is None
    assert node.stop() == 0


def test_two_publishers_on_one_topic(start_node, make_client):
    # The two processes interleave as their start-up and the scheduler let them: from
    # fully interleaved to one after the other. A threshold above the whole span of the
    # stamps (2 s) makes every late one stale, never a time jump, whatever the order; the
    # checks below hold for every interleaving, against the node's own counts.
    node = start_node({'time_jump_threshold': 10.0})
    c = make_client(node.namespace, inputs=[], outputs=['attitude'])
    # its subscription matched before anything is sent (on a loaded machine, a fresh-clone
    # CI run once matched it after 200 attitudes had gone out)
    c.wait_for_node()
    diagnostics = []
    c.node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, 10)
    # interleaved stamps from two sources: whatever arrives late is stale, and counted
    a = publisher(node.namespace, 200, 20 * SEC, step_ns=10_000_000, name='publisher_a')
    b = publisher(node.namespace, 200, 20 * SEC + 5_000_000, step_ns=10_000_000,
                  name='publisher_b')
    finish(a, c)
    finish(b, c)

    def counts():
        for msg in reversed(diagnostics):
            for s in msg.status:
                if node.namespace in s.name:
                    v = {kv.key: kv.value for kv in s.values}
                    return tuple(int(v[key]) for key in (
                        'increment received', 'increment accepted', 'increment rejected',
                        'outputs', 'time jumps')) + (int(v.get(
                            'increment rejected (stale)', 0)),)
        return (0,) * 6

    c.spin_until(lambda: counts()[0] == 400, timeout=60, what='400 increments counted')
    received, accepted, rejected, outputs, jumps, stale = counts()
    assert accepted + rejected == received == 400
    assert stale == rejected and jumps == 0
    c.wait_for('attitude', accepted)
    # the node's own count of what it published, taken after all 400 were received
    assert outputs == len(c.received['attitude']) == accepted
    q = quats(c)
    np.testing.assert_allclose(q, yaw_stream(accepted), atol=1e-12)    # no step lost
    assert node.stop() == 0


def test_the_node_killed_and_restarted_mid_stream(start_node, make_client):
    node = start_node()
    ns = node.namespace
    c = make_client(ns, inputs=[], outputs=['attitude'])
    source = publisher(ns, 2000, 30 * SEC, rate=200.0)      # 10 s of increments
    c.wait_for('attitude', 100, timeout=30)
    node.proc.send_signal(signal.SIGKILL)                    # no clean shutdown at all
    node.proc.wait(10)
    restarted = start_node(namespace=ns)
    assert 'at attitude [1.0, 0.0, 0.0, 0.0]' in restarted.log
    diagnostics = []
    c.node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, 10)
    finish(source, c)

    def accepted():
        for msg in reversed(diagnostics):
            for status in msg.status:
                if ns in status.name:
                    v = {kv.key: kv.value for kv in status.values}
                    return int(v['increment accepted']), int(v['outputs'])
        return None

    # the restarted node's own count, settled: everything it accepted it published
    c.spin_until(lambda: accepted() is not None and accepted()[0] == accepted()[1] > 100,
                 timeout=60, what="the restarted node's diagnostics")
    n = accepted()[0]
    c.spin_until(lambda: np.abs(quats(c)[-1] - yaw_stream(n)[-1]).max() < 1e-12, timeout=30,
                 what='the last output of the restarted node')
    # it composed exactly what it received from initial_attitude (the test client may
    # have matched its publisher a little after it started, and the killed node's
    # in-flight outputs are lost: both leave gaps the stream shows as jumps)
    q = quats(c)
    jumps = np.flatnonzero(np.abs(np.diff(q, axis=0)).max(axis=1) > 0.05) + 1
    after = q[jumps[-1]:]
    assert len(after) > 50
    step = yaw_stream(1)[0]
    np.testing.assert_allclose(after[1:], core.multiply(after[:-1], step), atol=1e-12)
    assert np.all(np.einsum('ij,ij->i', after[1:], after[:-1]) > 0)
    assert restarted.stop() == 0
