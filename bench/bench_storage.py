"""
``attitude_tool process`` against rosbags' read-only baseline, whole processes, per storage.

Issue 39's bar: on an IMU bag of 300,000 sensor_msgs/Imu (BROAD's samples repeated, or a
tumble where ../shared is absent) and an orientation bag of 200,000 QuaternionStamped,
each in sqlite3 and in MCAP, alternating, best of --repeat: the baseline, a fresh
interpreter in which rosbags reads and deserializes every message, against a fresh
``attitude_tool process`` with the default outputs (and with ``imu_mode:=fused`` on the
IMU bag), both paying their imports. Ratio = baseline time / process time (goal >= 1.5).
Run with ``make bench``.
"""

import argparse
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
import time

import bench_bags
import bench_fusion

HERE = Path(__file__).resolve().parent
TOOL = Path(sys.executable).with_name('attitude_tool')


def read_only(bag):
    """Run the baseline in a fresh interpreter; return its wall time."""
    start = time.perf_counter()
    subprocess.run([sys.executable, str(Path(__file__)), '--read', str(bag)], check=True)
    return time.perf_counter() - start


def process(bag, out, *params):
    """Run attitude_tool process in a fresh interpreter; return its wall time."""
    start = time.perf_counter()
    subprocess.run([str(TOOL), 'process', str(bag), str(out), '--quiet', '--force',
                    *[a for p in params for a in ('-p', p)]], check=True,
                   stdout=subprocess.DEVNULL)
    took = time.perf_counter() - start
    shutil.rmtree(out)
    return took


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--read', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.read:
        print(bench_bags.read_only(Path(args.read)), 'messages', file=sys.stderr)
        return 0
    work = Path(tempfile.mkdtemp(prefix='quat_tools_storage_'))
    rows = []
    try:
        for storage in ('sqlite3', 'mcap'):
            bags = [('IMU, 300,000', work / f'imu_{storage}', ((), ('imu_mode:=fused',))),
                    ('orientation, 200,000', work / f'o_{storage}', ((),))]
            bench_fusion.imu_bag(bags[0][1], 300_000, storage)
            bench_bags.write_input(bags[1][1], 200_000, storage)
            for what, bag, modes in bags:
                best = {}
                for _ in range(args.repeat):
                    best['read'] = min(best.get('read', 1e9), read_only(bag))
                    for params in modes:
                        took = process(bag, work / 'out', *params)
                        best[params] = min(best.get(params, 1e9), took)
                for params in modes:
                    label = ' '.join(params) or 'defaults'
                    ratio = best['read'] / best[params]
                    rows.append((storage, what, label, best['read'], best[params], ratio))
                    print(f'{storage}, {what}, {label}: read-only {best["read"]:.2f} s, '
                          f'process {best[params]:.2f} s, ratio {ratio:.2f} (goal >= 1.5)',
                          flush=True)
                shutil.rmtree(bag)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print('\n| storage | bag | process | rosbags read-only | `process` | ratio (goal >= 1.5) |')
    print('| --- | --- | --- | --- | --- | --- |')
    for storage, what, label, read, proc, ratio in rows:
        print(f'| {storage} | {what} | {label} | {read:.2f} s | {proc:.2f} s | {ratio:.2f} |')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
