"""
Test harness: attitude_node as a real process, a test node talking to it over real DDS.

Every wait is bounded and waits for an event (matching, a message, a log line), not for
a sleep; every bound is PATIENCE times the one a test names, so that a slow or loaded
machine makes a test wait longer, never fail (a wait that is met ends at once). Every
process started here is stopped here, by its pid.
"""

import itertools
import os
from pathlib import Path
import signal
import subprocess
import tempfile
import time

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from helpers import BIN, q_of, ROOT, ros_env, stamp_ns  # noqa: F401 (re-exported for ROS tests)
from quat_tools.inputs import INPUTS as INPUT_KINDS
from quat_tools.outputs import OUTPUTS as OUTPUT_KINDS
from quat_tools.parameters import Settings
from quat_tools.ros_types import message_class
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

OUTPUT_TOPICS = {o.name: o.topic for o in OUTPUT_KINDS}
# how many times longer than a test names every wait may last (QUAT_TOOLS_TEST_PATIENCE)
PATIENCE = float(os.environ.get('QUAT_TOOLS_TEST_PATIENCE', '4'))


RELIABLE_ALL = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_ALL, depth=1000)
_counter = itertools.count()


def deadline_in(timeout):
    """Return the monotonic deadline of a wait of timeout seconds, times PATIENCE."""
    return time.monotonic() + timeout * PATIENCE


def unique_namespace(prefix='t'):
    """Return a namespace no other test of this run uses."""
    return f'/{prefix}{os.getpid()}_{next(_counter)}'


class NodeProcess:
    """attitude_node started through its console script, with ``--ros-args``."""

    def __init__(self, namespace, params=None, extra_args=(), executable=None):
        self.namespace = namespace
        self.log_path = Path(tempfile.mkstemp(prefix='attitude_node_', suffix='.log')[1])
        args = [str(executable or BIN / 'attitude_node'), '--ros-args',
                '-r', f'__ns:={namespace}']
        for name, value in (params or {}).items():
            args += ['-p', f'{name}:={value}']
        args += list(extra_args)
        self._log = open(self.log_path, 'w')
        self.proc = subprocess.Popen(args, stdout=self._log, stderr=subprocess.STDOUT,
                                     env=ros_env(), cwd=ROOT)

    @property
    def log(self):
        """Return everything the node printed so far."""
        return self.log_path.read_text()

    def wait_for_log(self, text, timeout=30.0):
        """Wait until the node's output contains text; return the output."""
        deadline = deadline_in(timeout)
        while time.monotonic() < deadline:
            out = self.log
            if text in out:
                return out
            if self.proc.poll() is not None:
                raise AssertionError(f'node exited ({self.proc.returncode}) before {text!r}:'
                                     f'\n{out}')
            time.sleep(0.05)
        raise AssertionError(f'timed out waiting for {text!r} in the node log:\n{self.log}')

    def stop(self, sig=signal.SIGINT, timeout=15.0):
        """Send sig to the node and return its exit code (kill it if it does not exit)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout * PATIENCE)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
                raise AssertionError(f'node ignored {sig!r}:\n{self.log}')
        self._log.close()
        return self.proc.returncode

    def kill(self):
        """Kill the node if it still runs (used by fixtures after a failure)."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)
        self._log.close()


class Client:
    """A test node in this process: publishers to the node's inputs, outputs recorded."""

    INPUTS = {name: message_class(i.msgtype) for name, i in INPUT_KINDS.items()}
    OUTPUTS = {o.name: message_class(o.msgtype) for o in OUTPUT_KINDS}

    def __init__(self, context, namespace, qos=RELIABLE_ALL, inputs=None, outputs=None):
        self.node = rclpy.create_node(f'client{next(_counter)}', namespace=namespace,
                                      context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        # by default every input the node subscribes to under its default parameters
        if inputs is None:
            inputs = [n for n, i in INPUT_KINDS.items() if i.subscribed(Settings())]
        self.pub = {name: self.node.create_publisher(
            self.INPUTS[name], INPUT_KINDS[name].topic or name, qos) for name in inputs}
        self.received = {name: [] for name in (self.OUTPUTS if outputs is None else outputs)}
        self._subs = [self.node.create_subscription(
            self.OUTPUTS[name], OUTPUT_TOPICS[name], self.received[name].append, qos)
            for name in self.received]

    def spin_until(self, condition, timeout=15.0, what='condition'):
        """Spin until condition() holds; fail after timeout seconds (times PATIENCE)."""
        deadline = deadline_in(timeout)
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f'timed out waiting for {what}')
            self.executor.spin_once(timeout_sec=0.05)

    def wait_for_node(self, timeout=30.0):
        """Wait until every publisher and subscription here is matched with the node."""
        self.spin_until(
            lambda: all(p.get_subscription_count() > 0 for p in self.pub.values())
            and all(s.get_publisher_count() > 0 for s in self._subs),
            timeout, 'DDS matching with attitude_node')

    def wait_for(self, topic, count, timeout=15.0):
        """Wait until count messages have arrived on an output topic; return them all."""
        self.spin_until(lambda: len(self.received[topic]) >= count, timeout,
                        f'{count} messages on {topic} (have {len(self.received[topic])})')
        return self.received[topic]

    def publish_all(self, name, messages, timeout=30.0):
        """
        Publish messages on input name in turn, each one again where DDS refused it.

        A reliable keep-all writer of Fast DDS holds at most 5000 samples not yet
        acknowledged; past that its write waits 100 ms for room, then fails with
        "cannot publish data" and the sample is not sent (ros2/rmw_fastrtps#338). A
        burst larger than that, to a node that takes its messages slower, is then sent
        again from the refused one on, until timeout seconds have passed.
        """
        publish = self.pub[name].publish
        deadline = deadline_in(timeout)
        for m in messages:
            while True:
                try:
                    publish(m)
                    break
                except Exception as exc:     # rclpy's RCLError (its module is private)
                    if 'cannot publish data' not in str(exc) or time.monotonic() > deadline:
                        raise
                    time.sleep(0.01)

    def destroy(self):
        """Destroy the test node."""
        self.executor.remove_node(self.node)
        self.executor.shutdown()
        self.node.destroy_node()


def stamp(msg, ns):
    """Set header.stamp of msg to ns nanoseconds and return msg."""
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), 10**9)
    return msg


def quaternion_msg(q, ns=0, frame=''):
    """Return a QuaternionStamped of q = (w, x, y, z)."""
    msg = QuaternionStamped()
    msg.header.frame_id = frame
    msg.quaternion.w, msg.quaternion.x, msg.quaternion.y, msg.quaternion.z = map(float, q)
    return stamp(msg, ns)


def vector_msg(v, ns=0, frame=''):
    """Return a Vector3Stamped of v."""
    msg = Vector3Stamped()
    msg.header.frame_id = frame
    msg.vector.x, msg.vector.y, msg.vector.z = map(float, v)
    return stamp(msg, ns)


def matrix_msg(values, dims=((3, 9), (3, 3)), offset=0):
    """Return a Float64MultiArray of the given values and layout."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride)
                      for label, (size, stride) in zip(('rows', 'cols', 'extra'), dims)]
    msg.layout.data_offset = offset
    msg.data = [float(v) for v in values]
    return msg


def imu_msg(omega=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0), ns=0, cov0=0.0):
    """Return an Imu with angular velocity omega and orientation q = (w, x, y, z)."""
    msg = Imu()
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = map(float, omega)
    msg.orientation.w, msg.orientation.x, msg.orientation.y, msg.orientation.z = map(float, q)
    msg.orientation_covariance[0] = float(cov0)
    return stamp(msg, ns)


def diagnostics_values(seen, namespace):
    """Return {key: value} of the node's newest status among DiagnosticArray messages seen."""
    for msg in reversed(seen):
        for status in msg.status:
            if status.hardware_id.startswith(namespace):
                return {kv.key: kv.value for kv in status.values}
    return {}
