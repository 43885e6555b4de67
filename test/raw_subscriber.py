"""
A bare rclpy raw subscriber with attitude_node's QoS and executor, the flood test's baseline.

The same QoS (reliable, keep-all, depth 1000) and the same executor loop as the node
(EventsExecutor driven by spin_once, quat_tools.attitude_node.spin), and nothing else.
Prints ``received N`` on stdout after every message; stops on SIGINT or SIGTERM.
"""

import argparse
import sys

from quat_tools.attitude_node import spin
import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray


def main():
    """Subscribe raw to --topic in --ns and count what arrives."""
    p = argparse.ArgumentParser()
    p.add_argument('--ns', required=True)
    p.add_argument('--topic', default='rotation_matrix')
    args = p.parse_args()
    rclpy.init()
    node = rclpy.create_node('raw_subscriber', namespace=args.ns)
    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_ALL,
                     depth=1000, durability=DurabilityPolicy.VOLATILE)
    count = [0]

    def on_message(raw):
        count[0] += 1
        print(f'received {count[0]}', flush=True)

    node.create_subscription(Float64MultiArray, args.topic, on_message, qos, raw=True)
    print('ready', flush=True)
    try:
        spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
