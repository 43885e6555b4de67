"""
Benchmark of ``attitude_tool noise``: the Allan deviation against allantools, side by side.

1. The same samples (3 hours at 400 Hz of Kalibr's model, allan_variance_ros PR #24's
   values: gyro N 1.888e-4, K 2.557e-6; accelerometer N 2.502e-3, K 6.972e-5; six
   axes), the same averaging times: ``calibration.allan_deviation`` against allantools'
   ``oadev`` one axis at a time, best of a few repeats; ratio = allantools / ours, and
   the largest relative difference; then the fits against the truth.
2. The whole command on a bag of those 4,320,000 Imu messages (written once with the
   bulk writer): its wall time and peak RSS, as a user runs it.

Run with ``make bench`` (allantools is in the test extra).
"""

import argparse
import json
import os
from pathlib import Path
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

try:
    import allantools
except ImportError as exc:
    print(f"bench_calibration: {exc.name} is missing: pip install -e '.[test]'",
          file=sys.stderr)
    sys.exit(2)

from quat_tools import calibration, conversions as conv           # noqa: I100

RATE = 400.0
TRUTH = {'gyro': (1.888e-4, 2.557e-6), 'accel': (2.502e-3, 6.972e-5)}


def samples(seconds, seed=24):
    """Return the gyro's and the accelerometer's (N, 3) of Kalibr's model, by name."""
    rng = np.random.default_rng(seed)
    n, dt = int(seconds * RATE), 1.0 / RATE
    out = {}
    for name, offset in (('gyro', [0.01, -0.02, 0.003]), ('accel', [0.1, 0.2, 9.81])):
        n_density, walk = TRUTH[name]
        out[name] = (rng.normal(size=(n, 3)) * n_density / np.sqrt(dt)
                     + np.cumsum(rng.normal(size=(n, 3)) * walk * np.sqrt(dt), axis=0)
                     + offset)
    return out


def best(function, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return min(times), result


def write_bag(path, data):
    """Write the samples as an Imu bag with the bulk writer; return its path."""
    from rosbags.rosbag2 import Writer
    from quat_tools.bag.reading import typestore
    from quat_tools.bag.writer import BagWriter, Rows
    n = len(data['gyro'])
    stamps = 10**12 + np.round(np.arange(n) * 1e9 / RATE).astype(np.int64)
    with Writer(path, version=9) as writer:
        conn = writer.add_connection('/imu', 'sensor_msgs/msg/Imu', typestore=typestore())
        sink = BagWriter(writer, {'imu': conn})
        for lo in range(0, n, 1 << 18):
            hi = min(n, lo + (1 << 18))
            values = np.zeros((hi - lo, conv.IMU_DOUBLES))
            values[:, 3], values[:, 4] = 1.0, -1.0
            values[:, 13:16], values[:, 25:28] = data['gyro'][lo:hi], data['accel'][lo:hi]
            sink.add([Rows(('imu',), stamps[lo:hi], (conv.encode_imu_rows(
                stamps[lo:hi], 'imu_link', values),))])
        sink.flush()
    return path


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--hours', type=float, default=3.0)
    parser.add_argument('--repeats', type=int, default=2)
    parser.add_argument('--json', help='write the figures to this file')
    args = parser.parse_args(argv)
    data = samples(args.hours * 3600.0)
    n = len(data['gyro'])
    report = {'samples': n, 'rate_hz': RATE}
    print(f'{n} samples at {RATE:g} Hz ({args.hours:g} h), six axes')
    ours_t, curves = best(lambda: {k: calibration.allan_deviation(v, RATE)
                                   for k, v in data.items()}, args.repeats)
    taus = curves['gyro'].tau

    def peer():
        return {k: [allantools.oadev(v[:, a], rate=RATE, data_type='freq', taus=taus)[1]
                    for a in range(3)] for k, v in data.items()}
    peer_t, peer_curves = best(peer, args.repeats)
    worst = max(float(np.max(np.abs(np.array(peer_curves[k][a]) / curves[k].adev[a] - 1)))
                for k in data for a in range(3))
    print(f'{"Allan deviation, 6 axes, " + str(len(taus)) + " taus":<44} ours {ours_t:7.3f} s'
          f'   allantools oadev {peer_t:7.3f} s   ratio {peer_t / ours_t:5.2f}   '
          f'max rel diff {worst:.1e}')
    report.update(allan_s=ours_t, allantools_s=peer_t, ratio=peer_t / ours_t,
                  max_relative_difference=worst)
    for name, (n_true, k_true) in TRUTH.items():
        c = curves[name]
        fits = [calibration.noise_fit(c.tau, c.adev[a], c.edf) for a in range(3)]
        nd = [f.noise_density / n_true for f in fits]
        rw = [None if f.random_walk is None else f.random_walk / k_true for f in fits]
        print(f'{name}: N / truth {np.round(nd, 3).tolist()}, K / truth '
              f'{[None if r is None else round(r, 3) for r in rw]}')
        report[f'{name}_n_over_truth'], report[f'{name}_k_over_truth'] = nd, rw
    with tempfile.TemporaryDirectory(prefix='bench_noise_') as tmp:
        start = time.perf_counter()
        bag = write_bag(Path(tmp) / 'still', data)
        print(f'bag written in {time.perf_counter() - start:.1f} s')
        tool = Path(sys.executable).parent / 'attitude_tool'
        before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        start = time.perf_counter()
        run = subprocess.run([str(tool), 'noise', str(bag), '--json', str(Path(tmp) / 'n.json')],
                             capture_output=True, text=True, env=dict(os.environ))
        wall = time.perf_counter() - start
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        if run.returncode:
            print(run.stderr, file=sys.stderr)
            return 1
        print(f'attitude_tool noise on the bag: {wall:.1f} s, peak RSS {peak / 1024:.0f} MB'
              f'{"" if peak > before else " (or less: an earlier child was larger)"}')
        report.update(command_s=wall, command_peak_rss_mb=peak / 1024)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
