"""A flood of oversized messages into the live node: it rejects each, in bounded memory."""

from pathlib import Path
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from ros_harness import q_of, quaternion_msg, RELIABLE_ALL, ROOT, ros_env
from std_msgs.msg import Float64MultiArray

pytestmark = pytest.mark.ros
MB = 2**20


def rss(pid):
    """Return the resident memory of a process in bytes."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) * 1024
    raise AssertionError(f'no VmRSS for {pid}')


def test_a_flood_of_oversized_matrices_is_rejected_in_bounded_memory(start_node, make_client):
    node = start_node()
    ns = node.namespace
    raw = subprocess.Popen([sys.executable, str(ROOT / 'test' / 'raw_subscriber.py'), '--ns',
                            ns], stdout=subprocess.PIPE, text=True, env=ros_env())
    try:
        assert raw.stdout.readline().strip() == 'ready'
        c = make_client(ns, inputs=['orientation'], outputs=['attitude'])
        flood = c.node.create_publisher(Float64MultiArray, 'rotation_matrix', RELIABLE_ALL)
        diagnostics = []
        c.node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, 10)
        c.wait_for_node()
        c.spin_until(lambda: flood.get_subscription_count() == 2, timeout=30,
                     what='the node and the raw subscriber matched')

        def rejected():
            for msg in reversed(diagnostics):
                for s in msg.status:
                    if ns in s.name:
                        v = {kv.key: kv.value for kv in s.values}
                        return int(v.get('rotation_matrix rejected (wrong_size)', 0))
            return 0

        time.sleep(1.0)                            # both settled after start-up
        before = {'node': rss(node.proc.pid), 'raw': rss(raw.pid)}
        peak = dict(before)
        msg = Float64MultiArray()
        msg.data = np.zeros(10**6).tolist()        # 8 MB each
        for _ in range(40):
            flood.publish(msg)
            c.executor.spin_once(timeout_sec=0.05)
            peak = {'node': max(peak['node'], rss(node.proc.pid)),
                    'raw': max(peak['raw'], rss(raw.pid))}
        c.spin_until(lambda: rejected() == 40, timeout=120, what='40 rejections counted')
        for _ in range(20):                         # the end of the flood, sampled
            peak = {'node': max(peak['node'], rss(node.proc.pid)),
                    'raw': max(peak['raw'], rss(raw.pid))}
            c.executor.spin_once(timeout_sec=0.05)
        growth = {k: peak[k] - before[k] for k in peak}
        # the node's growth is the DDS layer's (what the bare subscriber grows) plus little
        assert growth['node'] <= growth['raw'] + 30 * MB, (growth, before, peak)
        # and it still works
        c.pub['orientation'].publish(quaternion_msg([0.0, 1.0, 0.0, 0.0], ns=10**9))
        np.testing.assert_allclose(q_of(c.wait_for('attitude', 1)[0]), [0, 1, 0, 0])
        assert node.proc.poll() is None
        print(f'RSS growth: node {growth["node"] / MB:.1f} MB, bare raw subscriber '
              f'{growth["raw"] / MB:.1f} MB')
    finally:
        raw.send_signal(signal.SIGINT)
        try:
            raw.wait(15)
        except subprocess.TimeoutExpired:
            raw.kill()
            raw.wait(5)
    assert node.stop() == 0
