"""
make demo: attitude_node at work on a built-in tumbling body, no robot needed.

Starts ``attitude_node`` as its own process and, in this process, a source that tumbles a
body four turns about a tilted axis: body-frame increments at 200 Hz, an absolute
orientation of random sign every second, a rotation matrix exactly at 180 and 540
degrees, a body-frame vector at 10 Hz, and now and then a malformed message. It prints
a live summary twice a second, then stops the node with SIGINT and checks its result
against the truth composed here with the core. Then the fused attitude of the built-in
BROAD recording (gyro, accelerometer, magnetometer and optical ground truth), through
``attitude_tool process`` and ``compare``, against the gyro alone.
"""

import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

from . import conversions as conv, core, processes, sample_data

NAMESPACE = '/quat_tools_demo'
BODY_FRAME = 'demo_body'            # the demo's own frame on /tf (absolute, shared)
RATE_HZ = 200
DURATION_S = 6.0
AXIS = np.array([0.2, 0.5, 1.0]) / np.linalg.norm([0.2, 0.5, 1.0])
SPEED = 4.0 * np.pi / 3.0            # rad/s: four turns in six seconds
QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_ALL,
                 depth=1000)


def _quaternion(q, stamp_ns):
    msg = QuaternionStamped()
    conv.ns_to_stamp(stamp_ns, msg.header.stamp)
    conv.quaternion_to_msg(q, msg.quaternion)
    return msg


class Demo:
    """The source, the listener and the printout; attitude_node runs in its own process."""

    def __init__(self, context):
        self.node = rclpy.create_node('demo_source', namespace=NAMESPACE, context=context)
        n = self.node
        self.pub_inc = n.create_publisher(QuaternionStamped, 'increment', QOS)
        self.pub_abs = n.create_publisher(QuaternionStamped, 'orientation', QOS)
        self.pub_mat = n.create_publisher(Float64MultiArray, 'rotation_matrix', QOS)
        self.pub_vec = n.create_publisher(Vector3Stamped, 'vector', QOS)
        self.att, self.rpy, self.vec, self.status = [], [], [], None
        n.create_subscription(QuaternionStamped, 'attitude', self.att.append, QOS)
        n.create_subscription(Vector3Stamped, 'rpy', self.rpy.append, QOS)
        n.create_subscription(Vector3Stamped, 'vector_rotated', self.vec.append, QOS)
        n.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        self.tf = []                 # the demo body's transforms seen on /tf
        try:
            from tf2_msgs.msg import TFMessage
        except ImportError:          # tf2_msgs not built here: the demo runs without /tf
            self.tf = None
        else:
            n.create_subscription(TFMessage, '/tf', self._on_tf, QOS)
        self.truth = core.AttitudeTracker()
        self.rng = np.random.default_rng(7)
        self.sent = {'increment': 0, 'orientation': 0, 'rotation_matrix': 0, 'vector': 0,
                     'malformed': 0}
        self.step = 0
        # stamps from the wall clock, as a driver stamps by its system clock: the matrices
        # (no header) take the node's clock, the same time base
        self.t0 = time.time_ns()
        self.vec_truth = {}        # stamp -> the body x axis in the base frame then

    def _on_tf(self, msg):
        self.tf.extend(t for t in msg.transforms if t.child_frame_id == BODY_FRAME)

    def _on_diagnostics(self, msg):
        for status in msg.status:
            if NAMESPACE in status.name:
                self.status = {kv.key: kv.value for kv in status.values}

    def publish_step(self):
        """One 5 ms step of the tumble, with the extra inputs at their moments."""
        self.step += 1
        k = self.step
        stamp = self.t0 + int(k * 1e9 / RATE_HZ)
        dq = core.from_axis_angle(AXIS, SPEED / RATE_HZ)
        self.truth.apply_increment(dq)
        self.pub_inc.publish(_quaternion(dq, stamp))
        self.sent['increment'] += 1
        angle = SPEED * k / RATE_HZ
        if k % RATE_HZ == 0:                               # absolute, random sign
            sign = self.rng.choice([-1.0, 1.0])
            self.pub_abs.publish(_quaternion(sign * self.truth.attitude, stamp))
            self.sent['orientation'] += 1
        for target in (np.pi, 3 * np.pi):                  # exactly 180 and 540 degrees
            if abs(angle - target) < 0.5 * SPEED / RATE_HZ:
                m = core.to_matrix(core.from_axis_angle(AXIS, target))
                self.pub_mat.publish(conv.encode_matrix_3x3(m.ravel().tolist()))
                self.sent['rotation_matrix'] += 1
        if k % (RATE_HZ // 10) == 0:
            v = Vector3Stamped()
            conv.ns_to_stamp(stamp, v.header.stamp)
            conv.vector_to_msg([1.0, 0.0, 0.0], v.vector)
            self.pub_vec.publish(v)        # at the increment's stamp: rotated by that attitude
            self.vec_truth[stamp] = core.rotate(self.truth.attitude, [1.0, 0.0, 0.0])
            self.sent['vector'] += 1
        if k % 250 == 0:                                   # a malformed message now and then
            self.pub_abs.publish(_quaternion([np.nan, 0.0, 0.0, 1.0], stamp))
            bad = Float64MultiArray()
            bad.data = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0]    # a reflection
            self.pub_mat.publish(bad)
            self.sent['malformed'] += 2

    def summary(self, elapsed):
        """Return one line of live status."""
        q = conv.quaternion_from_msg(self.att[-1].quaternion) if self.att else (1, 0, 0, 0)
        rpy = np.degrees(conv.vector_from_msg(self.rpy[-1].vector)) if self.rpy else [0] * 3
        v = conv.vector_from_msg(self.vec[-1].vector) if self.vec else (1, 0, 0)
        s = self.status or {}
        rejected = sum(int(val) for key, val in s.items() if key.endswith(' rejected'))
        rate = s.get('output rate (Hz)', '-')
        inputs = sum(self.sent.values()) / max(elapsed, 1e-9)
        return (f't={elapsed:4.1f}s in {inputs:3.0f}/s, out {len(self.att):4d} ({rate:>5} Hz)'
                ' | q [' +
                ' '.join(f'{c:+.3f}' for c in q) + '] | rpy [' +
                ' '.join(f'{c:+7.1f}' for c in rpy) + '] deg | body x -> [' +
                ' '.join(f'{c:+.2f}' for c in v) + f'] | rejected {rejected}')


def main():
    """Run the demo; exit code 0 when the node's stream matched the truth."""
    env = processes.loopback_env()
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID')})
    print(f'starting attitude_node in {NAMESPACE} (ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]}, '
          'discovery on localhost only)')
    context = Context()
    rclpy.init(context=context)
    demo = Demo(context)
    params = {'body_frame': BODY_FRAME}
    if demo.tf is not None:
        params.update(publish_tf='true', tf_max_rate=50.0)
    node = subprocess.Popen(processes.node_command(NAMESPACE, params), env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(demo.node)
    ok = False
    try:
        deadline = time.monotonic() + 30.0
        publishers = (demo.pub_inc, demo.pub_abs, demo.pub_mat, demo.pub_vec)
        while not all(p.get_subscription_count() for p in publishers):
            if time.monotonic() > deadline or node.poll() is not None:
                raise RuntimeError('attitude_node did not come up')
            executor.spin_once(timeout_sec=0.05)
        print('connected; tumbling the body 4 turns about (0.2, 0.5, 1.0) for '
              f'{DURATION_S:.0f} s\n')
        start = time.monotonic()
        next_print = 0.5
        while demo.step < DURATION_S * RATE_HZ:
            target = start + demo.step / RATE_HZ
            while time.monotonic() < target:
                executor.spin_once(timeout_sec=max(0.0, target - time.monotonic()))
            demo.publish_step()
            if time.monotonic() - start >= next_print:
                print(demo.summary(time.monotonic() - start), flush=True)
                next_print += 0.5
        expected = demo.sent['increment'] + demo.sent['orientation'] + demo.sent[
            'rotation_matrix']
        deadline = time.monotonic() + 10.0
        while (len(demo.att) < expected or len(demo.vec) < demo.sent['vector']) and \
                time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        settle = time.monotonic() + 1.5                    # one more diagnostics report
        while time.monotonic() < settle:
            executor.spin_once(timeout_sec=0.05)
        ok = report(demo, expected)
    finally:
        code = processes.stop(node)
        executor.shutdown()
        demo.node.destroy_node()
        rclpy.try_shutdown(context=context)
    log = node.stdout.read()
    print(f'\nattitude_node stopped with SIGINT, exit code {code}; its log said:')
    for line in log.strip().splitlines()[:8]:
        print('  ' + line)
    fused_ok = fused_recording()
    return 0 if ok and code == 0 and fused_ok else 1


def fused_recording():
    """
    Fuse the built-in BROAD recording offline and score it against its ground truth.

    The real console script, as a user runs it: process (gyro alone, fused without and
    with the magnetometer) and compare against /ground_truth. Returns whether the fused
    attitude is within 2 degrees and the gyro alone far worse.
    """
    tool = str(Path(sys.executable).parent / 'attitude_tool')
    work = Path(tempfile.mkdtemp(prefix='quat_tools_demo_'))
    print(f'\nthe fused attitude of a recording with optical ground truth: {sample_data.CREDIT}'
          ', 90 s (40 s at rest, then slow rotations), 285.7 Hz')
    try:
        bag = sample_data.write_bag(work / 'broad')
        results = {}
        runs = (('gyro alone (imu_mode angular_velocity)', []),
                ('fused, no magnetometer (heading relative)', ['-p', 'imu_mode:=fused']),
                ('fused with the magnetometer', ['-p', 'imu_mode:=fused', '-p',
                                                 'use_magnetometer:=true']))
        for k, (what, params) in enumerate(runs):
            out = work / f'out{k}'
            subprocess.run([tool, 'process', str(bag), str(out), '--quiet', *params],
                           check=True, env=processes.loopback_env())
            align = ['--align-heading'] if k < 2 else []
            subprocess.run([tool, 'compare', str(out), str(bag), '--ref-topic',
                            '/ground_truth', '--json', str(work / f'{k}.json'), '--quiet',
                            *align], check=True, env=processes.loopback_env())
            results[what] = json.loads((work / f'{k}.json').read_text())
        print(f"  {'':44} {'inclination':>12} {'heading':>9} {'total':>7}  (RMSE, deg)")
        for what, r in results.items():
            print(f"  {what:44} {r['inclination_rmse_deg']:12.2f} {r['heading_rmse_deg']:9.2f}"
                  f" {r['total_rmse_deg']:7.2f}")
        print('  as a user runs it: attitude_tool process BAG OUT -p imu_mode:=fused, then '
              'attitude_tool compare OUT BAG --ref-topic /ground_truth')
        gyro, six, nine = results.values()
        return (nine['total_rmse_deg'] < 2.0 and six['inclination_rmse_deg'] < 1.0
                and gyro['inclination_rmse_deg'] > 3 * six['inclination_rmse_deg'])
    finally:
        shutil.rmtree(work, ignore_errors=True)


def report(demo, expected):
    """Print the final comparison with the truth; return whether everything matched."""
    out = np.array([conv.quaternion_from_msg(m.quaternion) for m in demo.att])
    dots = np.einsum('ij,ij->i', out[1:], out[:-1]) if len(out) > 1 else np.ones(1)
    truth = demo.truth.attitude
    err = min(np.abs(out[-1] - truth).max(), np.abs(out[-1] + truth).max())
    s = demo.status or {}
    print('\nresult')
    print(f"  sent: {demo.sent['increment']} increments, {demo.sent['orientation']} absolute "
          f"orientations (random sign), {demo.sent['rotation_matrix']} matrices at 180 and "
          f"540 degrees, {demo.sent['vector']} vectors, {demo.sent['malformed']} malformed")
    print(f'  attitudes received: {len(out)} of {expected}; sign flips in the stream: '
          f'{int(np.sum(dots < 0))}')
    print(f'  final attitude {np.round(out[-1], 6).tolist()}, truth '
          f'{np.round(truth, 6).tolist()}, max error {err:.1e}')
    print(f'  continuous rpy (deg): {np.degrees(demo.truth.rpy).round(1).tolist()} (truth)')
    errors = [np.abs(np.array(conv.vector_from_msg(m.vector)) - demo.vec_truth.get(
        conv.stamp_to_ns(m.header.stamp), np.nan)).max() for m in demo.vec]
    vec_err = float(np.max(errors)) if errors else np.nan      # NaN: a stamp not sent
    vec_ok = len(demo.vec) == demo.sent['vector'] and vec_err < 1e-9
    print(f"  vectors rotated: {len(demo.vec)} of {demo.sent['vector']}, each by the attitude "
          f'at its own stamp (vector_timing stamp), max error {vec_err:.1e}')
    rejected = {k: v for k, v in s.items() if 'rejected (' in k}
    print(f'  rejected by the node: {rejected or "none reported yet"}')
    tf_ok = True
    if demo.tf is None:
        print('  /tf: tf2_msgs is not installed here (make install builds it); not shown')
    else:
        sent = {tuple(conv.quaternion_from_msg(m.quaternion)) for m in demo.att}
        broadcast = [tuple(conv.quaternion_from_msg(t.transform.rotation)) for t in demo.tf]
        # every transform is one of the attitude outputs, sign and all
        tf_ok = bool(broadcast) and all(q in sent for q in broadcast)
        if broadcast:
            last = demo.tf[-1]
            print(f'  /tf: received {len(demo.tf)} transforms {last.header.frame_id} -> '
                  f'{last.child_frame_id} (publish_tf, tf_max_rate 50 Hz), each one of the '
                  f'attitudes above: {tf_ok}; view them in RViz (Fixed Frame: world, a TF '
                  'display) or Foxglove (3D panel)')
        else:
            print('  /tf: no transform received')
    return (len(out) == expected and not np.any(dots < 0) and err < 1e-9 and tf_ok
            and vec_ok)


if __name__ == '__main__':
    raise SystemExit(main())
