"""A separate publisher process for the fault tests: body-frame increments at a fixed rate."""

import argparse
import time

from quat_tools import core
import rclpy
from rclpy.duration import Duration
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from ros_harness import quaternion_msg


def main():
    """Publish --count increments of --step rad about z at --rate Hz, then exit."""
    p = argparse.ArgumentParser()
    p.add_argument('--ns', required=True)
    p.add_argument('--count', type=int, required=True)
    p.add_argument('--rate', type=float, default=200.0)
    p.add_argument('--start-ns', type=int, required=True)
    p.add_argument('--step-ns', type=int, default=5_000_000)
    p.add_argument('--step', type=float, default=0.01)
    p.add_argument('--name', default='fault_publisher')
    args = p.parse_args()
    began = time.monotonic()

    def say(what):
        # each phase on stdout with its time, so a test that times out can say where
        print(f'{time.monotonic() - began:.2f} s: {what}', flush=True)

    from geometry_msgs.msg import QuaternionStamped
    rclpy.init()
    node = rclpy.create_node(args.name, namespace=args.ns)
    say('node created')
    # reliable keep-last, as most drivers publish: a reader killed without a goodbye
    # cannot make this writer block (keep-all would hold history for it until its lease
    # expired); the node's keep-all reader still gets every sample while it lives
    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                     history=HistoryPolicy.KEEP_LAST, depth=100)
    pub = node.create_publisher(QuaternionStamped, 'increment', qos)
    deadline = time.monotonic() + 120
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    say(f'{pub.get_subscription_count()} subscription(s) matched')
    dq = core.from_axis_angle([0.0, 0.0, 1.0], args.step)
    start = time.monotonic()
    for k in range(args.count):
        while time.monotonic() < start + k / args.rate:
            time.sleep(0.0005)
        pub.publish(quaternion_msg(dq, ns=args.start_ns + k * args.step_ns))
    say(f'{args.count} published')
    say(f'all acknowledged: {pub.wait_for_all_acked(Duration(seconds=20))}')
    node.destroy_node()
    rclpy.try_shutdown()
    say('shut down')


if __name__ == '__main__':
    main()
