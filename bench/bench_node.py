"""
Benchmark of attitude_node against a bare rclpy relay, over real DDS, in one run.

Three processes per measurement: the target (attitude_node, or the relay: subscribe
``orientation``, publish the same three messages with no mathematics, same executor and
QoS), a driver publishing ``orientation`` and a receiver of ``attitude`` (also subscribed
to ``rpy`` and ``attitude_matrix``, so every publish has a reader). In the ``+vectors``
cases the driver also sends a vector after every fifth orientation, stamped after it
(under vector_timing stamp, the default, it waits for the next orientation), the relays
pass it on to ``vector_rotated`` and the receiver counts those too. Every message
carries its publish time (wall clock, ns) in ``header.stamp``; both targets copy the stamp
to the output, so the receiver measures publish-to-receipt latency. Reliable, keep-all on
every end. All traffic stays on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).

Run with ``make bench``; ``--quick`` for a short run.
"""

import argparse
import json
import os
from pathlib import Path
import re
import subprocess
import sys
import time

import numpy as np
from quat_tools import processes

HERE = Path(__file__).resolve()


def _qos():
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_ALL,
                      depth=1000)


# -- roles, each in its own process ------------------------------------------------------

def run_relay(namespace, raw=False, tf_imu=False, vectors=False):
    """
    Relay orientation to attitude, rpy and attitude_matrix with no mathematics.

    With raw, take and publish serialized messages (as attitude_node does): the input
    bytes go out on attitude, fixed pre-serialized bytes on rpy and attitude_matrix, and
    with tf_imu also on /tf and attitude_imu (the publishes of the node with publish_tf
    and publish_imu). With vectors, also vector to vector_rotated (the node's vector
    output).
    """
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from quat_tools.attitude_node import spin
    rclpy.init()
    node = rclpy.create_node('relay', namespace=namespace)
    qos = _qos()
    pub_q = node.create_publisher(QuaternionStamped, 'attitude', qos)
    pub_r = node.create_publisher(Vector3Stamped, 'rpy', qos)
    pub_m = node.create_publisher(Float64MultiArray, 'attitude_matrix', qos)
    rpy = Vector3Stamped()
    mat = Float64MultiArray()
    mat.layout.dim = [MultiArrayDimension(label='rows', size=3, stride=9),
                      MultiArrayDimension(label='cols', size=3, stride=3)]

    def relay(msg):
        pub_q.publish(msg)
        rpy.header = msg.header
        pub_r.publish(rpy)
        mat.data = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        pub_m.publish(mat)

    if raw:
        from quat_tools import conversions as conv
        rpy_raw = conv.encode_vector3_stamped(0, '', (0.0, 0.0, 0.0))
        mat_raw = conv.encode_matrix_3x3([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])

        def relay(msg):                                     # noqa: F811
            pub_q.publish(msg)
            pub_r.publish(rpy_raw)
            pub_m.publish(mat_raw)

        if tf_imu:
            from sensor_msgs.msg import Imu
            from tf2_msgs.msg import TFMessage
            pub_t = node.create_publisher(TFMessage, '/tf', qos)
            pub_i = node.create_publisher(Imu, 'attitude_imu', qos)
            tf_raw = conv.encode_tf_message(0, 'world', 'base_link', (1.0, 0.0, 0.0, 0.0))
            imu_raw = conv.encode_imu(0, 'base_link', [0.0] * conv.IMU_DOUBLES)

            def relay(msg):                                 # noqa: F811
                pub_q.publish(msg)
                pub_r.publish(rpy_raw)
                pub_m.publish(mat_raw)
                pub_t.publish(tf_raw)
                pub_i.publish(imu_raw)

    node.create_subscription(QuaternionStamped, 'orientation', relay, qos, raw=raw)
    if vectors:                             # the vectors' bytes as they come
        pub_v = node.create_publisher(Vector3Stamped, 'vector_rotated', qos)
        node.create_subscription(Vector3Stamped, 'vector', pub_v.publish, qos, raw=raw)
    print('ready:', flush=True)
    try:
        spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def run_receiver(namespace, count, idle, tf_imu=False, vectors=False):
    """
    Receive attitude until count messages or idle seconds without one; print JSON.

    With vectors, also vector_rotated: count is then attitudes and vectors together.
    """
    from geometry_msgs.msg import QuaternionStamped
    import rclpy
    from rclpy.experimental import EventsExecutor
    rclpy.init()
    node = rclpy.create_node('receiver', namespace=namespace)
    latency = []
    arrival = []

    attitudes = []

    def receive(msg):
        now = time.time_ns()
        arrival.append(now)
        latency.append(now - (msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec))
        if vectors:
            q = msg.quaternion
            attitudes.append((msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec,
                              q.w, q.x, q.y, q.z))

    from geometry_msgs.msg import Vector3Stamped
    from std_msgs.msg import Float64MultiArray
    sub = node.create_subscription(QuaternionStamped, 'attitude', receive, _qos())
    # the other two outputs have a real reader too, so both targets pay for all publishes
    extra = [node.create_subscription(Vector3Stamped, 'rpy', lambda m: None, _qos()),
             node.create_subscription(Float64MultiArray, 'attitude_matrix', lambda m: None,
                                      _qos())]
    if tf_imu:
        from sensor_msgs.msg import Imu
        from tf2_msgs.msg import TFMessage
        extra += [node.create_subscription(TFMessage, '/tf', lambda m: None, _qos()),
                  node.create_subscription(Imu, 'attitude_imu', lambda m: None, _qos())]
    rotated = []
    if vectors:
        extra.append(node.create_subscription(Vector3Stamped, 'vector_rotated',
                                              rotated.append, _qos()))
    executor = EventsExecutor()
    executor.add_node(node)
    while sub.get_publisher_count() == 0 or any(s.get_publisher_count() == 0 for s in extra):
        executor.spin_once(timeout_sec=0.05)
    print('ready:', flush=True)
    last, seen = time.monotonic(), 0
    while len(latency) + len(rotated) < count and time.monotonic() - last < idle:
        executor.spin_once(timeout_sec=0.05)
        if len(latency) + len(rotated) != seen:
            last, seen = time.monotonic(), len(latency) + len(rotated)
    span = (arrival[-1] - (arrival[0] - latency[0])) * 1e-9 if arrival else 0.0
    print(json.dumps({'received': len(latency) + len(rotated), 'latency_ns': latency,
                      'span_s': span, 'vectors': len(rotated),
                      'vector_error': vector_error(attitudes, rotated)}), flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


def vector_error(attitudes, rotated):
    """
    Return the largest error of the rotated vectors against the attitude at their stamps.

    The oracle is scipy's Slerp over the attitude outputs received (every one, in stamp
    order): each rotated (1, 0, 0) must be that attitude's image of it. None without
    vectors.
    """
    if not rotated:
        return None
    from scipy.spatial.transform import Rotation, Slerp
    attitudes.sort()
    t0 = attitudes[0][0]             # times from the first, so that ns survive in floats
    a = np.array([(t - t0, *q) for t, *q in attitudes])
    slerp = Slerp(a[:, 0], Rotation.from_quat(a[:, [2, 3, 4, 1]]))
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec - t0
                       for m in rotated], dtype=float)
    got = np.array([[m.vector.x, m.vector.y, m.vector.z] for m in rotated])
    want = slerp(stamps).apply([1.0, 0.0, 0.0])
    return float(np.max(np.linalg.norm(got - want, axis=1)))


def vector_after(i, count):
    """Return whether the driver sends a vector after orientation i (one in VECTOR_EVERY)."""
    return i % VECTOR_EVERY == 0 and i < count - 1      # the last message: an orientation


VECTOR_EVERY = 5                 # as in bench_bags' mixed recording: 1 kHz and 200 Hz


def run_driver(namespace, count, rate, vectors=False):
    """
    Publish count orientation messages at rate Hz (0: as fast as possible).

    With vectors, also a vector after every VECTOR_EVERY-th orientation, stamped after
    it: under vector_timing stamp it waits for the next orientation, as a sensor's
    vector newer than the newest attitude does.
    """
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    import rclpy
    rclpy.init()
    node = rclpy.create_node('driver', namespace=namespace)
    pub = node.create_publisher(QuaternionStamped, 'orientation', _qos())
    pub_v = node.create_publisher(Vector3Stamped, 'vector', _qos()) if vectors else None
    while pub.get_subscription_count() == 0 or (
            vectors and pub_v.get_subscription_count() == 0):
        time.sleep(0.01)
    time.sleep(0.2)            # let the receiver's matching with the target settle too
    msg = QuaternionStamped()
    vec = Vector3Stamped()
    vec.vector.x = 1.0
    sent = count
    q = np.random.default_rng(0).normal(size=(count, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    start = time.perf_counter()
    period = 1.0 / rate if rate else 0.0
    for i in range(count):
        if period:
            # sleep, not spin, until the message is due: the driver's CPU is not taken
            # from the target (2 cores for 3 processes); a late wake-up is caught up by
            # the next messages, so the mean rate is the rate asked for
            late = start + i * period - time.perf_counter()
            if late > 0.0:
                time.sleep(late)
        msg.quaternion.w, msg.quaternion.x, msg.quaternion.y, msg.quaternion.z = q[i]
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(time.time_ns(), 10**9)
        pub.publish(msg)
        if vectors and vector_after(i, count):
            vec.header.stamp.sec, vec.header.stamp.nanosec = divmod(time.time_ns(), 10**9)
            pub_v.publish(vec)
            sent += 1
    elapsed = time.perf_counter() - start
    from rclpy.duration import Duration
    # keep the writers alive until reliable delivery is complete
    acked = pub.wait_for_all_acked(Duration(seconds=60)) and (
        not vectors or pub_v.wait_for_all_acked(Duration(seconds=60)))
    print(json.dumps({'sent': sent, 'seconds': elapsed, 'acked': acked}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


# -- orchestration -----------------------------------------------------------------------

def _start(args, log=None):
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=log or subprocess.DEVNULL,
                            env=processes.loopback_env(domain_id=74), text=True)


def _wait_ready(proc, timeout=30.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line.startswith('ready:'):
            return
        if not line and proc.poll() is not None:
            raise RuntimeError(f'process {proc.args} exited before it was ready')
        if 'ready:' in line:
            return
    raise RuntimeError(f'{proc.args} not ready in {timeout} s')


def _cpu_seconds(pid):
    """Return the CPU time (user + system) a process has used so far, in seconds."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def measure(target, count, rate, idle=3.0):
    """Run one measurement against target ('node' or 'relay'); return a result dict."""
    label = re.sub(r'\W+', '_', target)
    namespace = f'/bench{os.getpid()}_{label}_{int(rate)}_{count}'
    me = [sys.executable, str(HERE)]
    tf_imu = target.endswith('+tf+imu')
    vectors = target.endswith('+vectors')
    extra = ['--tf-imu'] if tf_imu else ['--vectors'] if vectors else []
    expected = count + sum(vector_after(i, count) for i in range(count)) if vectors else count
    if target.startswith('node'):
        params = {'publish_rpy': 'true', 'publish_matrix': 'true'}
        if tf_imu:
            params.update(publish_tf='true', publish_imu='true')
        target_proc = _start(processes.node_command(namespace, params),
                             log=subprocess.STDOUT)
    else:
        role = 'raw_relay' if target.startswith('raw relay') else 'relay'
        target_proc = _start(me + ['--role', role, '--ns', namespace, *extra])
    try:
        _wait_ready(target_proc)
        receiver = _start(me + ['--role', 'receiver', '--ns', namespace, '--count',
                                str(expected), '--idle', str(idle), *extra])
        driver = _start(me + ['--role', 'driver', '--ns', namespace, '--count', str(count),
                              '--rate', str(rate), *extra])
        _wait_ready(receiver)
        cpu_ready = _cpu_seconds(target_proc.pid)     # the receiver has matched
        sent = json.loads(driver.communicate(timeout=600)[0].strip().splitlines()[-1])
        got = json.loads(receiver.communicate(timeout=600)[0].strip().splitlines()[-1])
        # the target's CPU from the receiver's matching to the end: its work on the
        # messages, and its idle spin and the driver's discovery meanwhile (small beside
        # it in a run of 2 s; a larger share of the short runs of --quick)
        cpu = _cpu_seconds(target_proc.pid) - cpu_ready
    finally:
        processes.stop(target_proc)
    lat = np.array(got['latency_ns']) * 1e-6
    return {
        'target': target, 'rate_hz': rate, 'sent': sent['sent'], 'received': got['received'],
        'lost': sent['sent'] - got['received'], 'send_rate_hz': sent['sent'] / sent['seconds'],
        'latency_ms_median': float(np.median(lat)) if lat.size else None,
        'latency_ms_p99': float(np.percentile(lat, 99)) if lat.size else None,
        'latency_ms_last': float(lat[-1]) if lat.size else None,
        'throughput_hz': got['received'] / got['span_s'] if got['span_s'] else None,
        'cpu_us_per_message': cpu / sent['sent'] * 1e6,
        'vectors': got['vectors'], 'vector_error': got['vector_error'],
    }


def vector_bursts(results, runs=3):
    """
    Run the burst of 10,000 orientations and 2,000 vectors against the node runs times.

    The first run is the one of the targets' bursts (in results); each run prints the
    vectors lost (rejected) and the largest error of those rotated against the attitude
    at their stamps (vector_error).
    """
    done = [x for x in results
            if x['target'] == 'node+vectors' and x['case'] == 'burst 10000']
    for run in range(runs - len(done)):
        r = measure('node+vectors', 10000, 0.0)
        results.append({**r, 'case': 'burst 10000'})
        done.append(r)
    for k, r in enumerate(done, 1):
        offered = r['sent'] - 10000
        print(f'  burst with vectors, run {k}: {offered - r["vectors"]} of {offered} '
              'vectors lost, every one rotated by the attitude at its stamp to '
              f'{r["vector_error"]:.1e} (scipy Slerp over the attitude outputs)')


def kept_up(result):
    """Return whether a paced run lost nothing and kept up (median < 10 ms, p99 < 100 ms)."""
    return (result['lost'] == 0 and result['latency_ms_median'] is not None
            and result['latency_ms_median'] < 10.0 and result['latency_ms_p99'] < 100.0)


def highest_rates(targets, rates, seconds, results, steps=2, report=print):
    """
    Return {target: the highest paced rate kept up}, the targets measured side by side.

    At each rate of the ladder every target still keeping up is measured in turn (so a
    change of the machine's load falls on all of them alike); then ``steps`` bisections
    between each target's last rate kept up and its first one missed (to 1/4 of a step).
    """
    best = dict.fromkeys(targets, 0)
    missed = {}

    def run(target, rate):
        r = measure(target, int(rate * seconds), rate)
        results.append({**r, 'case': f'paced {rate} Hz'})
        ok = kept_up(r)
        report(f"  {target:17} at {rate:5d} Hz (offered {r['send_rate_hz']:6.0f}): lost "
               f"{r['lost']:5d}, latency median {_ms(r['latency_ms_median'])} ms, p99 "
               f"{_ms(r['latency_ms_p99'])} ms, last {_ms(r['latency_ms_last'], 1)} ms, "
               f"target CPU {r['cpu_us_per_message']:.0f} us/msg"
               f"{'' if ok else '  <- fell behind'}")
        if ok:
            best[target] = rate
        else:
            missed[target] = rate
        return ok

    for rate in rates:
        for target in targets:
            if target not in missed:
                run(target, rate)
        if len(missed) == len(targets):
            break
    for _ in range(steps):
        for target in targets:
            if target in missed:
                middle = (best[target] + missed[target]) // 2
                if best[target] < middle < missed[target]:
                    run(target, middle)
    return best


def _ms(value, digits=2):
    return 'n/a' if value is None else f'{value:.{digits}f}'


def main(argv=None):
    """Run the comparisons and print a table (JSON with --json)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--role', choices=['relay', 'raw_relay', 'receiver', 'driver'])
    parser.add_argument('--ns', default='/bench')
    parser.add_argument('--count', type=int, default=10000)
    parser.add_argument('--rate', type=float, default=0.0)
    parser.add_argument('--idle', type=float, default=3.0)
    parser.add_argument('--quick', action='store_true', help='fewer and shorter runs')
    parser.add_argument('--json', help='also write the results to this file')
    parser.add_argument('--vector-bursts', action='store_true',
                        help='only the three bursts of orientations and vectors')
    parser.add_argument('--tf-imu', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--vectors', action='store_true', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role in ('relay', 'raw_relay'):
        return run_relay(args.ns, raw=args.role == 'raw_relay', tf_imu=args.tf_imu,
                         vectors=args.vectors)
    if args.role == 'receiver':
        return run_receiver(args.ns, args.count, args.idle, args.tf_imu, args.vectors)
    if args.role == 'driver':
        return run_driver(args.ns, args.count, args.rate, args.vectors)
    if args.vector_bursts:
        vector_bursts([])
        return 0

    seconds = 1.0 if args.quick else 2.0
    rates = [1000, 3000, 5000] if args.quick else [1000, 2000, 3000, 4000, 5000, 6000, 7000,
                                                   8000, 10000]
    results = []
    targets = ('relay', 'raw relay', 'node', 'raw relay+tf+imu', 'node+tf+imu',
               'relay+vectors', 'raw relay+vectors', 'node+vectors')
    print('attitude_node vs bare relays (same publishes, no mathematics), reliable keep_all;')
    print('relay: rclpy message objects; raw relay: serialized messages, as the node uses')
    for target in targets:
        r = measure(target, 10000, 0.0)
        results.append({**r, 'case': 'burst 10000'})
        print(f"  burst of 10000 as fast as possible -> {target:16}: received {r['received']}, "
              f"lost {r['lost']}, offered {r['send_rate_hz']:.0f} msg/s, delivered "
              f"{r['throughput_hz']:.0f} msg/s (first publish to last receipt)")
    vector_bursts(results)
    # each baseline side by side with its node target, the pairs one after the other
    best = {}
    for group in (('relay', 'raw relay', 'node'), ('raw relay+tf+imu', 'node+tf+imu'),
                  ('relay+vectors', 'raw relay+vectors', 'node+vectors')):
        best.update(highest_rates(group, rates, seconds, results))
    burst = {x['target']: x['throughput_hz'] for x in results if x['case'] == 'burst 10000'}
    ratio = {}
    for base, mine in (('relay', 'node'), ('raw relay', 'node'),
                       ('raw relay+tf+imu', 'node+tf+imu'),
                       ('relay+vectors', 'node+vectors'), ('raw relay+vectors', 'node+vectors')):
        ratio[f'{mine} / {base}'] = r = best[mine] / best[base] if best[base] else float('nan')
        print(f'{mine} against the {base}: highest rate kept up with zero loss {best[base]} '
              f'Hz vs {best[mine]} Hz, ratio {r:.2f} (goal >= 0.8); burst delivery '
              f'{burst[base]:.0f} vs {burst[mine]:.0f} msg/s, ratio '
              f'{burst[mine] / burst[base]:.2f}')
    for target in targets:
        r = next(x for x in results if x['target'] == target and x['rate_hz'] == 1000)
        print(f"latency at 1 kHz, {target:16}: median {r['latency_ms_median']:.3f} ms, p99 "
              f"{r['latency_ms_p99']:.3f} ms")
    for target in targets:
        r = next((x for x in results if x['target'] == target and x['rate_hz'] == 3000), None)
        if r is not None:
            print(f'CPU of the target per message at 3 kHz, {target:16}: '
                  f"{r['cpu_us_per_message']:.0f} us")
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'results': results, 'best': best, 'ratio': ratio, 'burst': burst}, f,
                      indent=2)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
