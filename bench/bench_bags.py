"""
Benchmark of ``attitude_tool process`` against rosbags reading the same bag, in one run.

For each storage (sqlite3, MCAP), a bag of N QuaternionStamped messages on /orientation
(random signs, a multi-turn tumble) is written once with rosbags; then, side by side on
that bag, alternating, best of --repeat runs each: the baseline, rosbags alone reading and
deserializing every message, and ``bags.process`` end to end (read, the node's rules,
write /attitude, /rpy, /attitude_matrix to a new bag). Reported in messages per second and
as the ratio process / baseline (goal: at least 0.8). Run with ``make bench``.
"""

import argparse
from pathlib import Path
import shutil
import tempfile
import time

import numpy as np
from quat_tools import bags, core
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
    parser.add_argument('--storage', choices=(*bags.STORAGES, 'both'), default='both')
    parser.add_argument('--repeat', type=int, default=3, help='runs of each side (best)')
    args = parser.parse_args(argv)
    storages = bags.STORAGES if args.storage == 'both' else (args.storage,)
    work = Path(tempfile.mkdtemp(prefix='quat_tools_bench_'))
    try:
        for storage in storages:
            bag = work / f'in_{storage}'
            start = time.perf_counter()
            write_input(bag, args.n, storage)
            print(f'{storage}: wrote a bag of {args.n} orientation messages in '
                  f'{time.perf_counter() - start:.1f} s')
            t_read = t_proc = float('inf')
            for k in range(args.repeat):
                start = time.perf_counter()
                count = read_only(bag)
                t_read = min(t_read, time.perf_counter() - start)
                out = work / f'out_{storage}_{k}'
                start = time.perf_counter()
                summary = bags.process(bag, out)
                t_proc = min(t_proc, time.perf_counter() - start)
                assert count == args.n == sum(summary.read.values())
                assert sum(summary.written.values()) == 3 * args.n
                shutil.rmtree(out)
            print(f'{storage}: rosbags read + deserialize only: {count / t_read:10.0f} msg/s '
                  f'({t_read:.2f} s)')
            print(f'{storage}: attitude_tool process (3 outputs per input): '
                  f'{count / t_proc:10.0f} msg/s ({t_proc:.2f} s)')
            print(f'{storage}: ratio process / read-only: {t_read / t_proc:.2f} '
                  '(goal >= 0.8)')
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == '__main__':
    main()
