"""
Benchmark of ``attitude_tool process`` against rosbags reading the same bag, in one run.

For each storage (sqlite3, MCAP), a bag of N QuaternionStamped messages on /orientation
(random signs, a multi-turn tumble) is written once with rosbags; then, side by side on
that bag, alternating, best of --repeat runs each: the baseline, rosbags alone reading and
deserializing every message, and ``processing.process`` end to end (read, the node's rules,
write /attitude, /rpy, /attitude_matrix to a new bag). Reported in messages per second and
as the ratio process / baseline (goal: at least 0.8). The same then for a mixed recording
of N messages (IMU rates at 1 kHz, vectors at 200 Hz, orientations at 10 Hz, interleaved
as a recorder stores them, each vector stamped 1 ns after an IMU message, so that under
vector_timing stamp (the default) it waits for the next one), with vectors at their own
bag times and at IMU bag times, with vector_timing latest, and with /tf and attitude_imu
switched on; two bags through ``--jobs 1`` and ``--jobs 2``; and the peak memory of
process on mixed bags of N / 4 and N messages. Run with ``make bench``.
"""

import argparse
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np
from quat_tools import core
from quat_tools.bag import many, processing, reading
from quat_tools.parameters import Settings
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores


def write_input(path, n, storage):
    """Write the benchmark bag: n orientation messages at 1 kHz."""
    store = get_typestore(Stores.ROS2_JAZZY)
    t = store.types
    q = core.from_axis_angle([0.2, 0.5, 1.0], np.linspace(0, 60, n))
    q *= np.random.default_rng(0).choice([-1.0, 1.0], size=n)[:, None]
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    msgtype = 'geometry_msgs/msg/QuaternionStamped'
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conn = writer.add_connection('/orientation', msgtype, typestore=store)
        for i, (w, x, y, z) in enumerate(q.tolist()):
            ns = 10**9 + i * 10**6
            msg = t[msgtype](header=t['std_msgs/msg/Header'](
                stamp=t['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9),
                frame_id='imu_link'), quaternion=t['geometry_msgs/msg/Quaternion'](
                    x=x, y=y, z=z, w=w))
            writer.write(conn, ns, store.serialize_cdr(msg, msgtype))


def write_mixed(path, n, storage, shared=False):
    """
    Write a recording of n messages: IMU at 1 kHz, vectors at 200 Hz, orientation 10 Hz.

    shared: the vectors' bag times coincide with IMU bag times (as in converted datasets
    and simulation recordings); otherwise they are 1 ns later.
    """
    store = get_typestore(Stores.ROS2_JAZZY)
    t = store.types
    rng = np.random.default_rng(1)
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    v3 = t['geometry_msgs/msg/Vector3']

    def header(ns, frame):
        return t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](
            sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)

    types = {'/imu': 'sensor_msgs/msg/Imu', '/vector': 'geometry_msgs/msg/Vector3Stamped',
             '/orientation': 'geometry_msgs/msg/QuaternionStamped'}
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = {topic: writer.add_connection(topic, msgtype, typestore=store)
                 for topic, msgtype in types.items()}
        count, k = 0, 0
        while count < n:
            ns = 10**9 + k * 10**6
            omega = rng.normal(size=3)
            msg = t['sensor_msgs/msg/Imu'](
                header=header(ns, 'imu_link'),
                orientation=t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=np.full(9, -1.0), angular_velocity=v3(*omega),
                angular_velocity_covariance=np.zeros(9), linear_acceleration=v3(0.0, 0.0, 9.81),
                linear_acceleration_covariance=np.zeros(9))
            writer.write(conns['/imu'], ns, store.serialize_cdr(msg, types['/imu']))
            count += 1
            if k % 5 == 0 and count < n:
                msg = t['geometry_msgs/msg/Vector3Stamped'](
                    header=header(ns + 1, ''), vector=v3(*rng.normal(size=3)))
                writer.write(conns['/vector'], ns if shared else ns + 1,
                             store.serialize_cdr(msg, types['/vector']))
                count += 1
            if k % 100 == 50 and count < n:
                w, x, y, z = core.from_axis_angle(rng.normal(size=3), rng.uniform(0, 3))
                msg = t['geometry_msgs/msg/QuaternionStamped'](
                    header=header(ns + 2, 'cam'),
                    quaternion=t['geometry_msgs/msg/Quaternion'](x=x, y=y, z=z, w=w))
                writer.write(conns['/orientation'], ns + 2,
                             store.serialize_cdr(msg, types['/orientation']))
                count += 1
            k += 1


def read_only(path):
    """Return the number of messages rosbags reads and deserializes."""
    store = get_typestore(Stores.ROS2_JAZZY)
    count = 0
    with Reader(path) as reader:
        for conn, _, raw in reader.messages():
            store.deserialize_cdr(raw, conn.msgtype)
            count += 1
    return count


def main(argv=None):
    """Write the bags, run both sides, print messages per second and the ratios."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('-n', type=int, default=10**6, help='messages (default 1e6)')
    parser.add_argument('--storage', choices=(*reading.STORAGES, 'both'), default='both')
    parser.add_argument('--repeat', type=int, default=3, help='runs of each side (best)')
    parser.add_argument('--cluster', action='store_true',
                        help='only the many bags: --jobs against --scheduler')
    args = parser.parse_args(argv)
    storages = reading.STORAGES if args.storage == 'both' else (args.storage,)
    work = Path(tempfile.mkdtemp(prefix='quat_tools_bench_'))
    if args.cluster:
        try:
            bench_cluster(work, storages[0], args.repeat)
        finally:
            shutil.rmtree(work, ignore_errors=True)
        return
    try:
        plain, tf_imu = Settings(), Settings(publish_tf=True, publish_imu=True)
        latest = Settings(vector_timing='latest')
        cases = [(storage, 'orientation', write_input, plain) for storage in storages]
        cases += [(storage, 'mixed', write_mixed, plain) for storage in storages]
        cases += [(storage, 'mixed, vector_timing latest', write_mixed, latest)
                  for storage in storages]
        cases += [(storage, 'mixed, shared times',
                   lambda p, n, s: write_mixed(p, n, s, shared=True), plain)
                  for storage in storages]
        cases += [(storage, 'mixed, /tf and attitude_imu on', write_mixed, tf_imu)
                  for storage in storages]
        for storage, what, write, settings in cases:
            bag = work / (f'in_{storage}_' + re.sub(r'\W+', '_', what))
            start = time.perf_counter()
            write(bag, args.n, storage)
            name = f'{storage}, {what}'
            print(f'{name}: wrote a bag of {args.n} messages in '
                  f'{time.perf_counter() - start:.1f} s')
            t_read = t_proc = float('inf')
            for k in range(args.repeat):
                start = time.perf_counter()
                count = read_only(bag)
                t_read = min(t_read, time.perf_counter() - start)
                out = work / f'out_{k}'
                start = time.perf_counter()
                summary = processing.process(bag, out, settings)
                t_proc = min(t_proc, time.perf_counter() - start)
                assert count == args.n == sum(summary.read.values())
                assert not summary.rejected or what.startswith('mixed')
                shutil.rmtree(out)
            written = sum(summary.written.values())
            print(f'{name}: rosbags read + deserialize only: {count / t_read:10.0f} msg/s '
                  f'({t_read:.2f} s)')
            print(f'{name}: attitude_tool process ({written} outputs): '
                  f'{count / t_proc:10.0f} msg/s ({t_proc:.2f} s)')
            print(f'{name}: ratio process / read-only: {t_read / t_proc:.2f} (goal >= 0.8)')
        bench_jobs(work, work / f'in_{storages[0]}_orientation', args.repeat)
        bench_cluster(work, storages[0], args.repeat)
        bench_memory(work, args.n, storages[0])
    finally:
        shutil.rmtree(work, ignore_errors=True)


def bench_jobs(work, bag, repeat):
    """Two copies of a bag through process_many with --jobs 1 and --jobs 2 (goal 1.4x)."""
    folder = work / 'two_bags'
    folder.mkdir()
    for name in ('first', 'second'):
        shutil.copytree(bag, folder / name)
    pairs = many.plan(many.expand([folder]), work / 'many_out')
    (work / 'many_out').mkdir()
    best = {}
    for _ in range(repeat):
        for jobs in (1, 2):
            start = time.perf_counter()
            outcomes = many.process_many(pairs, Settings(), jobs=jobs)
            best[jobs] = min(best.get(jobs, float('inf')), time.perf_counter() - start)
            assert not any(o.error for o in outcomes)
            shutil.rmtree(work / 'many_out')
            (work / 'many_out').mkdir()
    total = sum(o.read for o in outcomes)
    for jobs, seconds in best.items():
        print(f'two bags ({total} messages): process --jobs {jobs}: {seconds:.2f} s')
    print(f'two bags: ratio --jobs 2 / --jobs 1: {best[1] / best[2]:.2f} (goal >= 1.4 on 2 '
          f'cores; {os.cpu_count()} here)')


def bench_cluster(work, storage, repeat, bags=8, n=250_000):
    """
    Process 8 bags of 2.5e5 messages with --jobs 1, --jobs 2 and on a dask cluster.

    The cluster: --scheduler with two dask workers on loopback (one thread each). Goals:
    the cluster >= 0.9x --jobs 2, --jobs 2 >= 1.4x --jobs 1.
    """
    import json
    import subprocess
    import sys
    folder = work / 'fleet'
    folder.mkdir()
    write_input(folder / 'bag0', n, storage)
    for k in range(1, bags):
        shutil.copytree(folder / 'bag0', folder / f'bag{k}')
    dask = str(Path(sys.executable).parent / 'dask')
    file = work / 'scheduler.json'
    procs = [subprocess.Popen([dask, 'scheduler', '--host', '127.0.0.1', '--port', '0',
                               '--scheduler-file', str(file), '--no-dashboard'],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(0.2)
        address = json.loads(file.read_text())['address']
        procs += [subprocess.Popen([dask, 'worker', '--scheduler-file', str(file),
                                    '--nthreads', '1', '--no-nanny', '--host', '127.0.0.1',
                                    '--no-dashboard'], stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL) for _ in range(2)]
        from distributed import Client
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        out = work / 'fleet_out'
        pairs = many.plan(many.expand([folder]), out)
        best = {}
        for _ in range(repeat):
            for side, kwargs in (('--jobs 1', {'jobs': 1}), ('--jobs 2', {'jobs': 2}),
                                 ('--scheduler', {'scheduler': address})):
                out.mkdir()
                start = time.perf_counter()
                outcomes = many.process_many(pairs, Settings(), **kwargs)
                best[side] = min(best.get(side, float('inf')), time.perf_counter() - start)
                assert not any(o.error for o in outcomes), outcomes
                shutil.rmtree(out)
        for side, seconds in best.items():
            print(f'{bags} bags of {n} messages: process {side}: {seconds:.2f} s')
        print(f'{bags} bags: ratio --scheduler (2 dask workers) / --jobs 2: '
              f"{best['--jobs 2'] / best['--scheduler']:.2f} (goal >= 0.9); --jobs 2 / "
              f"--jobs 1: {best['--jobs 1'] / best['--jobs 2']:.2f} (goal >= 1.4; "
              f'{os.cpu_count()} cores here)')
    finally:
        for proc in procs:                        # by pid, the ones started here
            proc.terminate()
        for proc in procs:
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()


MEASURE = """
import resource, sys
from quat_tools.bag import processing
from quat_tools.parameters import Settings
processing.process(sys.argv[1], sys.argv[2], Settings())
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def bench_memory(work, n, storage):
    """Peak memory of process (vector_timing stamp) on mixed bags of n / 4 and n messages."""
    peaks = {}
    for size in (n // 4, n):
        bag = work / f'memory_{size}'
        write_mixed(bag, size, storage)
        run = subprocess.run([sys.executable, '-c', MEASURE, str(bag), str(work / 'mem_out')],
                             capture_output=True, text=True, check=True)
        peaks[size] = int(run.stdout.split()[-1]) / 1024
        shutil.rmtree(work / 'mem_out')
        shutil.rmtree(bag)
        print(f'{storage}, mixed, {size} messages: process peak memory {peaks[size]:.0f} MiB')
    print(f'{storage}, mixed: peak memory {n} / {n // 4} messages: '
          f'{peaks[n] / peaks[n // 4]:.2f} (goal: no growth with the bag, about 1)')


if __name__ == '__main__':
    main()
