"""
Soak and load: attitude_node under mixed input for a bounded time, checked and measured.

attitude_node runs as its own process; this process publishes, over DDS on loopback,
body-frame increments at 1 kHz, IMU angular velocity at 1 kHz, vectors at 200 Hz and an
absolute orientation of random sign every second: 1000 ticks a second of --seconds
(default 60), paced by the clock where this process keeps up (a slow or loaded machine
takes longer and sends the same messages), then stops by itself. The outputs are taken by
a second node spun in its own thread, so that the latency is the node's and DDS's, not
this publisher's. Checked: zero loss on the reliable keep-all path, every output finite and
unit-norm, every attitude equal (1e-9) to the same inputs applied offline by the core in
the node's own processing order (read back from the output stamps, which are the
inputs' stamps, unique by construction), and resident memory growth after warm-up under
5 MB. Reported: CPU use of the node, output latency (median, p99). Exit code 0 when every
check passed. Run with ``make soak``; ``make test`` runs a 5-second version.
"""

import argparse
import json
import os
import subprocess
import threading
import time

import numpy as np

RSS_LIMIT_MB = 5.0


def _rss_mb(pid):
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    return float('nan')


def _cpu_s(pid):
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def run(seconds, namespace):
    """Run the soak; return the report dict."""
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu

    from quat_tools import conversions as conv, core, processes

    env = processes.loopback_env(domain_id=75)
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID')})
    node_proc = subprocess.Popen(processes.node_command(namespace), env=env,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node('soak_source', namespace=namespace, context=context)
    sink = rclpy.create_node('soak_sink', namespace=namespace, context=context)
    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_ALL,
                     depth=1000)
    pub = {'increment': node.create_publisher(QuaternionStamped, 'increment', qos),
           'imu': node.create_publisher(Imu, 'imu', qos),
           'vector': node.create_publisher(Vector3Stamped, 'vector', qos),
           'orientation': node.create_publisher(QuaternionStamped, 'orientation', qos)}
    attitudes, vectors = [], []

    def on_attitude(raw):
        attitudes.append((time.time_ns(), conv.decode_quaternion_stamped(raw)))

    def on_vector(raw):
        vectors.append(conv.decode_vector3_stamped(raw))

    subs = [sink.create_subscription(QuaternionStamped, 'attitude', on_attitude, qos, raw=True),
            sink.create_subscription(Vector3Stamped, 'vector_rotated', on_vector, qos,
                                     raw=True)]
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(sink)
    done = threading.Event()

    def take_outputs():
        while not done.is_set() and context.ok():
            executor.spin_once(timeout_sec=0.05)

    taker = threading.Thread(target=take_outputs, name='soak_sink', daemon=True)
    taker.start()
    imu_template = Imu()
    rng = np.random.default_rng(11)
    sent = {}            # stamp -> (topic, payload)
    counts = dict.fromkeys(pub, 0)
    rss, report = [], {}
    try:
        deadline = time.monotonic() + 120
        while not (all(p.get_subscription_count() for p in pub.values())
                   and all(s.get_publisher_count() for s in subs)):
            if time.monotonic() > deadline or node_proc.poll() is not None:
                raise RuntimeError('attitude_node did not come up')
            time.sleep(0.05)
        pid = node_proc.pid
        cpu0, wall0 = _cpu_s(pid), time.monotonic()
        last_stamp = 0
        omega = (0.3, -0.2, 0.9)
        dq = core.from_axis_angle([0.1, 0.7, 0.2], 0.002)

        def stamp():
            nonlocal last_stamp
            last_stamp = max(last_stamp + 1, time.time_ns())
            return last_stamp

        start = time.monotonic()
        next_rss = start
        for tick in range(int(round(seconds * 1000))):
            ahead = start + tick * 1e-3 - time.monotonic()
            if ahead > 0:
                time.sleep(ahead)
            if tick % 5 == 1:
                # stamped between the last tick's attitudes and this tick's: it waits for
                # this tick's increment (vector_timing stamp), or is rotated at its stamp
                # if that came first (topics are not ordered among one another)
                s = stamp()
                pub['vector'].publish(conv.encode_vector3_stamped(s, '', (1.0, 0.0, 0.0)))
                counts['vector'] += 1
            s = stamp()
            pub['increment'].publish(conv.encode_quaternion_stamped(s, '', dq))
            sent[s] = ('increment', dq)
            s = stamp()
            msg = imu_template
            conv.ns_to_stamp(s, msg.header.stamp)
            conv.vector_to_msg(omega, msg.angular_velocity)
            pub['imu'].publish(msg)
            sent[s] = ('imu', omega)
            counts['increment'] += 1
            counts['imu'] += 1
            if tick % 1000 == 500:
                q = core.normalize(rng.normal(size=4)) * rng.choice([-1.0, 1.0])
                s = stamp()
                pub['orientation'].publish(conv.encode_quaternion_stamped(s, '', q))
                sent[s] = ('orientation', q)
                counts['orientation'] += 1
            if time.monotonic() >= next_rss:
                rss.append((time.monotonic() - start, _rss_mb(pid)))
                next_rss += 1.0
        report['send_seconds'] = time.monotonic() - start
        expected = counts['increment'] + counts['imu'] + counts['orientation']
        # every output is waited for, however slow the machine (a bound only for a node
        # that lost them: then the report says what is missing)
        drain = time.monotonic() + 300
        while (len(attitudes) < expected or len(vectors) < counts['vector']) and \
                time.monotonic() < drain and node_proc.poll() is None:
            time.sleep(0.05)
        cpu = (_cpu_s(pid) - cpu0) / (time.monotonic() - wall0)
        rss.append((time.monotonic() - start, _rss_mb(pid)))
        report.update(check(list(attitudes), list(vectors), sent, counts, expected, rss,
                            seconds))
        report['cpu_percent_of_one_core'] = 100.0 * cpu
    finally:
        code = processes.stop(node_proc)
        done.set()
        taker.join(10)
        executor.shutdown()
        sink.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    report['node_exit_code'] = code
    report['ok'] = report.get('ok', False) and code == 0
    return report


def check(attitudes, vectors, sent, counts, expected, rss, seconds):
    """Compare the node's outputs with the inputs applied offline; return the report."""
    from quat_tools import core
    q = np.array([out[2] for _, out in attitudes]).reshape(-1, 4)
    stamps = [out[0] for _, out in attitudes]
    finite_unit = bool(np.all(np.isfinite(q)) and np.all(
        np.abs(np.linalg.norm(q, axis=1) - 1.0) < 1e-12)) if len(q) else False
    # the node's processing order is the order of the output stamps
    offline = core.AttitudeTracker()
    imu_ref = None
    worst = 0.0
    for stamp, got in zip(stamps, q):
        topic, payload = sent[stamp]
        if topic == 'increment':
            want = offline.apply_increment(payload)
        elif topic == 'orientation':
            want = offline.set_attitude(payload)
        else:
            want = offline.attitude if imu_ref is None else \
                offline.integrate_angular_velocity(payload, (stamp - imu_ref) * 1e-9)
            imu_ref = stamp
        worst = max(worst, float(np.abs(want - got).max()))
    latency = np.array([(t - out[0]) * 1e-6 for t, out in attitudes])
    warm = [m for t, m in rss if t >= 0.2 * seconds]
    growth = (warm[-1] - warm[0]) if len(warm) >= 2 else float('nan')
    report = {
        'seconds': seconds, 'sent': counts, 'attitudes_expected': expected,
        'attitudes_received': len(attitudes), 'vectors_received': len(vectors),
        'lost': expected - len(attitudes) + counts['vector'] - len(vectors),
        'all_finite_unit': finite_unit, 'max_error_vs_offline': worst,
        'latency_ms_median': float(np.median(latency)) if latency.size else None,
        'latency_ms_p99': float(np.percentile(latency, 99)) if latency.size else None,
        'rss_mb_after_warmup': warm[0] if warm else None, 'rss_mb_end': warm[-1] if warm
        else None, 'rss_growth_mb': growth,
    }
    report['ok'] = bool(report['lost'] == 0 and finite_unit and worst <= 1e-9
                        and growth < RSS_LIMIT_MB)
    return report


def main(argv=None):
    """Run the soak, print the report; exit code 0 when every check passed."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--seconds', type=float, default=60.0)
    parser.add_argument('--json', help='also write the report to this file')
    args = parser.parse_args(argv)
    report = run(args.seconds, f'/soak{os.getpid()}')
    for key, value in report.items():
        print(f'{key:28} {value}')
    print('SOAK PASSED' if report['ok'] else 'SOAK FAILED')
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(report, f, indent=2)
    return 0 if report['ok'] else 1


if __name__ == '__main__':
    raise SystemExit(main())
