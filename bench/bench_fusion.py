"""
imu_mode fused against the filters robots use, on BROAD's optical ground truth, in one run.

Accuracy: for each BROAD trial in ``../shared/data/broad/`` (absent: the built-in 90 s
excerpt only, and this says so), BROAD's RMSE over the movement samples (6D runs by
inclination, 9D by total error; Laidig et al., Data 2021) of:

- quat_tools ``imu_mode fused``, its defaults, through the engine's batch path (what
  ``attitude_tool process`` runs) on the trial's messages as a driver publishes them;
  6D (no magnetometer) and 9D; and ``--smooth`` (forward and backward) 6D and 9D;
- VQF 2.x with its own defaults (``vqf.VQF.updateBatch``) and offline (``offlineVQF``);
- x-io Fusion (``imufusion``: ENU, gain 0.5, gyroscope range 2000 deg/s, rejections 10 deg
  and 5 s, its gyroscope offset estimator);
- the gyro alone (``imu_mode angular_velocity``), and with the gyro bias of the first 25 s
  at rest subtracted (``gyro_bias``).

Speed: an IMU bag (the trials, or the excerpt, repeated to --n messages), side by side,
best of --repeat: rosbags alone reading and deserializing it, ``process`` gyro-only and
``process`` fused (goals: fused at least the read-only rate, and at least 0.5x gyro-only).

The covariance's cost (``attitude_imu`` on): process and the node's per-message work,
each side by side with the engine's covariance and without it.

Then the live node over DDS (loopback): the highest rate of a ladder at which every Imu
message published gives its attitude, angular_velocity against fused (goal: fused at least
0.8x). Run with ``make bench``; ``--quick`` for a short run.
"""

import argparse
import math
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
import time

from bench_bags import read_only      # rosbags alone reading and deserializing
import numpy as np
from quat_tools import sample_data
from quat_tools.bag import processing
from quat_tools.batch import feed_many
from quat_tools.engine import AttitudeEngine
from quat_tools.parameters import Settings

HERE = Path(__file__).resolve()
BROAD = HERE.parents[1].parent / 'shared' / 'data' / 'broad'
G = 9.80665


def trials():
    """Return [(name, arrays)] of the BROAD trials here, or of the built-in excerpt."""
    files = sorted(BROAD.glob('*.mat')) if BROAD.is_dir() else []
    if not files:
        print(f'{BROAD}: no BROAD trials here; the built-in excerpt only (90 s of trial 02)')
        return [('excerpt_02 (90 s)', sample_data.load())]
    from scipy.io import loadmat                       # bench only, never at run time
    keys = ('imu_gyr', 'imu_acc', 'imu_mag', 'opt_quat', 'movement', 'sampling_rate')
    out = []
    for f in files:
        d = loadmat(f, squeeze_me=True)
        out.append((f.stem, {k: np.asarray(d[k], dtype=np.float64) for k in keys}))
    return out


def broad_rmse(q, data):
    """Return (total, heading, inclination) RMSE in degrees over the movement samples."""
    ref = data['opt_quat']
    ok = (data['movement'] == 1) & np.isfinite(ref).all(axis=1)
    w1, x1, y1, z1 = np.asarray(q)[ok].T
    w2, x2, y2, z2 = ref[ok].T
    ew = w1 * w2 + x1 * x2 + y1 * y2 + z1 * z2            # e = q conj(ref)
    ez = -w1 * z2 - x1 * y2 + y1 * x2 + z1 * w2
    total = 2 * np.arccos(np.clip(np.abs(ew), 0, 1))
    heading = 2 * np.arctan(np.abs(ez / ew))
    incl = 2 * np.arccos(np.clip(np.sqrt(ew * ew + ez * ez), 0, 1))
    return tuple(math.degrees(math.sqrt(np.mean(e * e))) for e in (total, heading, incl))


def ours(data, magnetometer, smooth=False, **params):
    """Return the attitudes of quat_tools' engine over a trial (batch path)."""
    engine = AttitudeEngine(Settings(imu_mode='fused', use_magnetometer=magnetometer,
                                     **params))
    if smooth:
        engine.fusion.record()
    batch = feed_many(engine, *sample_data.messages(data, magnetometer))
    return engine.fusion.smoothed() if smooth else batch.attitude


def gyro_only(data, rest_bias=False):
    bias = [0.0, 0.0, 0.0]
    if rest_bias:
        n = int(25 * data['sampling_rate'])
        bias = data['imu_gyr'][:n].mean(axis=0).tolist()
    engine = AttitudeEngine(Settings(gyro_bias=bias))
    return feed_many(engine, *sample_data.messages(data, False)).attitude


def vqf_runs(data):
    import vqf
    arrays = [np.ascontiguousarray(data[k]) for k in ('imu_gyr', 'imu_acc', 'imu_mag')]
    ts = 1.0 / float(data['sampling_rate'])
    live = vqf.VQF(ts).updateBatch(*arrays)
    offline = vqf.offlineVQF(*arrays, ts)
    return live['quat6D'], live['quat9D'], offline['quat6D'], offline['quat9D']


def fusion_runs(data):
    import imufusion
    fs = float(data['sampling_rate'])
    out = []
    for magnetometer in (False, True):
        ahrs = imufusion.Ahrs()
        s = imufusion.AhrsSettings()
        s.convention, s.gain, s.gyroscope_range = imufusion.CONVENTION_ENU, 0.5, 2000.0
        s.acceleration_rejection, s.magnetic_rejection = 10.0, 10.0
        s.rejection_timeout, s.sample_rate = 5 * fs, fs
        ahrs.set_settings(s)
        bias = imufusion.Bias()
        b = imufusion.BiasSettings()
        b.sample_rate = fs
        bias.set_settings(b)
        gyr, acc, mag = np.degrees(data['imu_gyr']), data['imu_acc'] / G, data['imu_mag']
        q = np.empty((len(gyr), 4))
        for k in range(len(gyr)):
            g = bias.update(np.ascontiguousarray(gyr[k]))
            if magnetometer:
                ahrs.update(g, np.ascontiguousarray(acc[k]), np.ascontiguousarray(mag[k]))
            else:
                ahrs.update_no_magnetometer(g, np.ascontiguousarray(acc[k]))
            q[k] = ahrs.get_quaternion()
        out.append(q)
    return out


COLUMNS = ('quat_tools 6D incl.', 'VQF 6D incl.', 'Fusion 6D incl.', 'gyro incl.',
           'gyro+rest bias incl.', 'quat_tools 9D total', 'VQF 9D total', 'Fusion 9D total',
           'quat_tools --smooth 6D incl.', 'VQF offline 6D incl.',
           'quat_tools --smooth 9D total', 'VQF offline 9D total')


def accuracy(quick):
    """Print the per-trial table (Markdown) and the means; return the rows."""
    rows = []
    print('| trial | ' + ' | '.join(COLUMNS) + ' |')
    print('|' + ' --- |' * (len(COLUMNS) + 1))
    for name, data in trials():
        v6, v9, o6, o9 = vqf_runs(data)
        f6, f9 = fusion_runs(data) if not quick else (v6 * np.nan, v9 * np.nan)
        values = [broad_rmse(ours(data, False), data)[2], broad_rmse(v6, data)[2],
                  broad_rmse(f6, data)[2], broad_rmse(gyro_only(data), data)[2],
                  broad_rmse(gyro_only(data, True), data)[2],
                  broad_rmse(ours(data, True), data)[0], broad_rmse(v9, data)[0],
                  broad_rmse(f9, data)[0],
                  broad_rmse(ours(data, False, smooth=True), data)[2],
                  broad_rmse(o6, data)[2],
                  broad_rmse(ours(data, True, smooth=True), data)[0],
                  broad_rmse(o9, data)[0]]
        rows.append(values)
        print(f'| {name} | ' + ' | '.join(f'{v:.2f}' for v in values) + ' |', flush=True)
    mean = np.mean(rows, axis=0)
    print('| mean | ' + ' | '.join(f'{v:.3f}' for v in mean) + ' |')
    worst = np.max(rows, axis=0)
    print('| max | ' + ' | '.join(f'{v:.2f}' for v in worst) + ' |')
    r = np.array(rows)
    print(f'6D: quat_tools mean {mean[0]:.4f} vs VQF {mean[1]:.4f} (goal <=); trials above '
          f'max(2, 1.5 x VQF): {int((r[:, 0] > np.maximum(2, 1.5 * r[:, 1])).sum())}')
    print(f'9D: quat_tools mean {mean[5]:.4f} vs VQF {mean[6]:.4f} (goal <=); trials above '
          f'max(5, 1.5 x VQF): {int((r[:, 5] > np.maximum(5, 1.5 * r[:, 6])).sum())}')
    print(f'--smooth 6D: quat_tools mean {mean[8]:.4f} vs VQF offline {mean[9]:.4f} '
          '(goal <=)')
    return rows


def imu_bag(path, n, storage='sqlite3'):
    """Write an IMU bag of n messages: the trials' IMU samples, repeated, stamps running on."""
    data = [d for _, d in trials()]
    gyr = np.concatenate([d['imu_gyr'] for d in data])
    acc = np.concatenate([d['imu_acc'] for d in data])
    reps = -(-n // len(gyr))
    arrays = {'imu_gyr': np.tile(gyr, (reps, 1))[:n], 'imu_acc': np.tile(acc, (reps, 1))[:n],
              'imu_mag': np.zeros((n, 3)), 'opt_quat': np.zeros((n, 4)),
              'movement': np.zeros(n), 'sampling_rate': data[0]['sampling_rate']}
    sample_data.write_bag(path, arrays, storage=storage, magnetometer=False, truth=False)


def speed(n, repeat):
    """Print the rates of read-only, process gyro-only and process fused on an IMU bag."""
    work = Path(tempfile.mkdtemp(prefix='quat_tools_fusion_'))
    try:
        for storage in ('sqlite3', 'mcap'):
            bag = work / f'imu_{storage}'
            imu_bag(bag, n, storage)
            best = {}
            for _ in range(repeat):
                for what, settings in (('read', None), ('gyro', Settings()),
                                       ('fused', Settings(imu_mode='fused'))):
                    start = time.perf_counter()
                    if settings is None:
                        count = read_only(bag)
                    else:
                        summary = processing.process(bag, work / 'out', settings)
                        assert sum(summary.read.values()) == n and not summary.rejected
                        shutil.rmtree(work / 'out')
                    best[what] = min(best.get(what, math.inf), time.perf_counter() - start)
            assert count == n
            for what, label in (('read', 'rosbags read + deserialize only'),
                                ('gyro', 'process, imu_mode angular_velocity'),
                                ('fused', 'process, imu_mode fused')):
                print(f'{storage}, {n} Imu: {label}: {n / best[what]:10.0f} msg/s '
                      f'({best[what]:.2f} s)')
            print(f"{storage}: ratio fused / read-only {best['read'] / best['fused']:.2f} "
                  f"(goal >= 1.0), fused / gyro-only {best['gyro'] / best['fused']:.2f} "
                  '(goal >= 0.5)', flush=True)
            shutil.rmtree(bag)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def covariance_cost(n, repeat):
    """
    Print the covariance's cost, side by side with it off (goals: process <= 15%).

    process with publish_imu on an IMU bag, and the node's per-message work in process
    (feed + OutputPolicy.messages), each with the engine's Covariance and without it (the
    engine's covariance set to None: the Imu output then carries orientation_stddev).
    """
    from quat_tools.outputs import OutputPolicy
    work = Path(tempfile.mkdtemp(prefix='quat_tools_cov_'))
    try:
        bag = work / 'imu'
        imu_bag(bag, n)
        settings = Settings(publish_imu=True)
        best = {}
        for _ in range(repeat):
            for on in (True, False):
                def prepare(engine, on=on):
                    if not on:
                        engine.covariance = None
                start = time.perf_counter()
                reader = processing.reading.open_reader(bag)
                try:
                    policy = OutputPolicy(settings)
                    names = [o.name for o in processing.OUTPUTS if o.name in policy.names]
                    with processing.output_bag(work / 'out', 'sqlite3', names) as sink:

                        def on_batch(batch, bag_ns, sources):
                            at = bag_ns[batch.index]
                            groups = policy.rows(batch, at, sources)
                            sink.add([processing.Rows(g.names, at[g.rows], g.parts, rank)
                                      for g, rank in zip(groups, processing._ranks(groups))])
                        processing.run(reader, processing.DEFAULT_INPUT_TOPICS, settings,
                                       on_batch, prepare=prepare)
                finally:
                    reader.close()
                best[('process', on)] = min(best.get(('process', on), math.inf),
                                            time.perf_counter() - start)
                shutil.rmtree(work / 'out')
                data = sample_data.load()
                stamps, rows = sample_data.imu_rows(data)
                raws = [r.tobytes() for r in rows[:5000]]
                engine, policy = AttitudeEngine(settings), OutputPolicy(settings)
                prepare(engine)
                start = time.perf_counter()
                for raw, t in zip(raws, stamps[:5000].tolist()):
                    policy.messages(engine.feed('imu', raw, lambda: t))
                best[('node', on)] = min(best.get(('node', on), math.inf),
                                         (time.perf_counter() - start) / len(raws))
        for what in ('process', 'node'):
            on, off = best[(what, True)], best[(what, False)]
            unit = f'{n / on:.0f} msg/s against {n / off:.0f}' if what == 'process' else \
                f'{on * 1e6:.1f} us/msg against {off * 1e6:.1f}'
            goal = 15 if what == 'process' else 10
            print(f'covariance, {what} (publish_imu): {unit} without it: costs '
                  f'{(on / off - 1) * 100:.1f}% (goal <= {goal}%)', flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)


# -- the live node ----------------------------------------------------------------------

def run_driver(namespace, count, rate):
    """Publish count serialized Imu messages (the excerpt, looped) at rate; then exit."""
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu
    rclpy.init()
    node = rclpy.create_node('fusion_driver', namespace=namespace)
    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                     history=HistoryPolicy.KEEP_ALL, depth=1000)
    pub = node.create_publisher(Imu, 'imu', qos)
    sub_wait = time.monotonic() + 30
    while pub.get_subscription_count() < 1 and time.monotonic() < sub_wait:
        time.sleep(0.05)
    data = sample_data.load()
    period = 1.0 / rate
    _, rows = sample_data.imu_rows(data)
    start = time.monotonic()
    stamps = sample_data.stamps_ns(data)
    step = int(stamps[1] - stamps[0])
    for k in range(count):
        delay = start + k * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        row = bytearray(rows[k % len(rows)].tobytes())
        t = sample_data.START_NS + k * step                 # stamps run on through loops
        row[4:12] = np.array([t // 10**9, t % 10**9], dtype='<u4').tobytes()
        pub.publish(bytes(row))
    time.sleep(2.0)
    node.destroy_node()
    rclpy.shutdown()


def run_receiver(namespace, count, idle):
    """Count attitude messages until count arrived or idle s passed without one; print it."""
    import rclpy
    from geometry_msgs.msg import QuaternionStamped
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    rclpy.init()
    node = rclpy.create_node('fusion_receiver', namespace=namespace)
    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                     history=HistoryPolicy.KEEP_ALL, depth=1000)
    got = [0, time.monotonic()]

    def receive(msg):
        got[0] += 1
        got[1] = time.monotonic()
    node.create_subscription(QuaternionStamped, 'attitude', receive, qos)
    print('ready', flush=True)
    while got[0] < count and time.monotonic() - got[1] < idle:
        rclpy.spin_once(node, timeout_sec=0.1)
    print(got[0], flush=True)
    node.destroy_node()
    rclpy.shutdown()


def measure(mode, rate, seconds, extra=None):
    """Return how many of rate * seconds Imu messages gave an attitude, node in mode."""
    from quat_tools import processes
    namespace = f'/fusion_bench_{mode}_{rate}_{len(extra or {})}'
    count = int(rate * seconds)
    node = subprocess.Popen(processes.node_command(namespace, {
        'imu_mode': mode, 'publish_rpy': 'true', 'publish_matrix': 'true', **(extra or {})}),
        stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, env=processes.loopback_env())
    receiver = subprocess.Popen([sys.executable, str(HERE), '--role', 'receiver', '--ns',
                                 namespace, '--count', str(count)], stdout=subprocess.PIPE,
                                text=True, env=processes.loopback_env())
    try:
        receiver.stdout.readline()                       # ready
        time.sleep(1.5)                                  # the node ready and matched
        driver = subprocess.Popen([sys.executable, str(HERE), '--role', 'driver', '--ns',
                                   namespace, '--count', str(count), '--rate', str(rate)],
                                  env=processes.loopback_env())
        driver.wait(timeout=seconds * 10 + 60)
        received = int(receiver.stdout.readline())
        receiver.wait(timeout=30)
        return received, count
    finally:
        for proc in (receiver, node):
            if proc.poll() is None:
                proc.send_signal(2)
                try:
                    proc.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(5)


def node_rates(rates, seconds):
    """Print the ladders (fused against the gyro alone; the covariance on and off)."""
    imu_on = {'publish_imu': 'true'}
    cases = (('fused', 'fused', None), ('gyro', 'angular_velocity', None),
             ('covariance', 'angular_velocity', imu_on),
             ('constant', 'angular_velocity', dict(imu_on, propagate_covariance='false')))
    best = {}
    for rate in rates:
        for name, mode, extra in cases:
            received, count = measure(mode, rate, seconds, extra)
            ok = received == count
            if ok:
                best[name] = max(best.get(name, 0), rate)
            label = {'fused': '', 'gyro': '', 'covariance': ', attitude_imu',
                     'constant': ', attitude_imu, constant covariance'}[name]
            print(f'node, imu_mode {mode}{label}, {rate} Hz: {received} of {count} '
                  f"attitudes{'' if ok else ' (LOST)'}", flush=True)

    def ratio(a, b):
        return best.get(a, 0) / best[b] if best.get(b) else float('nan')
    print(f"node: highest lossless rate, angular_velocity {best.get('gyro', 0)} Hz, fused "
          f"{best.get('fused', 0)} Hz: ratio {ratio('fused', 'gyro'):.2f} (goal >= 0.8)")
    print(f"node, attitude_imu: propagated covariance {best.get('covariance', 0)} Hz, "
          f"constant {best.get('constant', 0)} Hz: ratio {ratio('covariance', 'constant'):.2f}"
          ' (goal >= 0.9)')


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--quick', action='store_true', help='a short run')
    parser.add_argument('-n', type=int, default=500_000, help='IMU messages for the speed')
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--role', choices=('driver', 'receiver'), help=argparse.SUPPRESS)
    parser.add_argument('--ns', help=argparse.SUPPRESS)
    parser.add_argument('--count', type=int, help=argparse.SUPPRESS)
    parser.add_argument('--rate', type=float, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role == 'driver':
        return run_driver(args.ns, args.count, args.rate)
    if args.role == 'receiver':
        return run_receiver(args.ns, args.count, idle=5.0)
    if args.n < 1 or args.repeat < 1:
        parser.error('-n and --repeat must be >= 1')
    accuracy(args.quick)
    speed(args.n if not args.quick else 50_000, 1 if args.quick else args.repeat)
    covariance_cost(args.n if not args.quick else 50_000, 1 if args.quick else args.repeat)
    node_rates((1000, 2000) if args.quick else (1000, 2000, 3000, 4000, 5000),
               3.0 if args.quick else 5.0)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
