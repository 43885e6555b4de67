"""
Benchmark of quat_tools.core against scipy.spatial.transform.Rotation, side by side.

Each case runs both on the same data in the same process, takes the best of several
repeats (the least disturbed run on a shared machine) and prints the ratio to its
baseline; absolute times on these machines are noise, the ratios are what to read.
Run with ``make bench``.
"""

import argparse
import json
import platform
import time

import numpy as np
from quat_tools import core
from scipy.spatial.transform import Rotation


def best_time(func, repeats):
    """Return the least wall time of func() over repeats runs, in seconds."""
    best = float('inf')
    for _ in range(repeats):
        start = time.perf_counter()
        func()
        best = min(best, time.perf_counter() - start)
    return best


def per_call(func, args, repeats):
    """Return the least time of one call func(a) over the sequence args, in microseconds."""
    def run():
        for a in args:
            func(a)
    return best_time(run, repeats) / len(args) * 1e6


def main(argv=None):
    """Run every case and print a table of times and ratios (JSON with --json)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('-n', type=int, default=10**6, help='batch size (default 1e6)')
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--json', help='also write the results to this file')
    args = parser.parse_args(argv)
    n, reps = args.n, args.repeats

    rot_a = Rotation.random(n, random_state=1)
    rot_b = Rotation.random(n, random_state=2)
    matrices = rot_a.as_matrix()
    qa = rot_a.as_quat()[:, [3, 0, 1, 2]]
    qb = rot_b.as_quat()[:, [3, 0, 1, 2]]
    small = core.from_axis_angle(np.random.default_rng(3).normal(size=(n, 3)), 0.01)
    rows = []

    def case(name, ours, base, base_name, goal, goal_text):
        t_ours = best_time(ours, reps)
        t_base = best_time(base, reps)
        ratio = t_ours / t_base
        rows.append({'case': name, 'ours_s': t_ours, 'baseline': base_name,
                     'baseline_s': t_base, 'ratio': ratio, 'goal': goal_text,
                     'met': bool(goal(ratio))})

    case('from_matrix (validating)', lambda: core.from_matrix(matrices),
         lambda: Rotation.from_matrix(matrices, assume_valid=True),
         'scipy from_matrix(assume_valid=True)', lambda r: r <= 3.0, '<= 3x')
    case('from_matrix(assume_valid=True)',
         lambda: core.from_matrix(matrices, assume_valid=True),
         lambda: Rotation.from_matrix(matrices, assume_valid=True),
         'scipy from_matrix(assume_valid=True)', lambda r: r <= 1.5, '<= 1.5x')
    case('multiply', lambda: core.multiply(qa, qb), lambda: rot_a * rot_b,
         'scipy Rotation * Rotation', lambda r: r <= 0.1, '>= 10x faster (ratio <= 0.1)')
    case('compose (body)', lambda: core.compose(small), lambda: core.multiply(small, qb),
         'core.multiply of n independent pairs', lambda r: r <= 5.0, '<= 5x')

    sample_q = list(qa[:2000])
    sample_v = list(np.random.default_rng(4).normal(size=(2000, 3)))
    tracker = core.AttitudeTracker()
    scipy_rot = Rotation.from_quat(rot_a.as_quat()[0])
    calls = [
        ('AttitudeTracker.set_attitude', tracker.set_attitude, sample_q,
         'scipy Rotation.from_quat', lambda q: Rotation.from_quat(q)),
        ('AttitudeTracker.apply_increment', tracker.apply_increment, list(small[:2000]),
         'scipy Rotation * Rotation', lambda q: scipy_rot * scipy_rot),
        ('AttitudeTracker.rotate', tracker.rotate, sample_v,
         'scipy Rotation.apply', scipy_rot.apply),
        ('AttitudeTracker.rpy (read after each update)', lambda q: (
            tracker.apply_increment(q), tracker.rpy), list(small[:2000]),
         'scipy Rotation.as_euler', lambda q: scipy_rot.as_euler('xyz')),
    ]
    for name, func, data, base_name, base in calls:
        us = per_call(func, data, reps)
        base_us = per_call(base, data, reps)
        goal = 'no goal' if 'rpy' in name else '<= 3 us per call'
        rows.append({'case': name, 'ours_s': us * 1e-6, 'baseline': base_name,
                     'baseline_s': base_us * 1e-6, 'ratio': us / base_us, 'goal': goal,
                     'met': None if 'rpy' in name else bool(us <= 3.0)})

    print(f'quat_tools core benchmark: n = {n}, best of {reps}, numpy {np.__version__}, '
          f'python {platform.python_version()}, {platform.machine()}')
    print(f"{'case':46} {'ours':>10} {'baseline':>10} {'ratio':>7}  goal")
    for r in rows:
        unit, scale = ('us', 1e6) if 'Tracker' in r['case'] else ('ms', 1e3)
        met = {True: 'met', False: 'NOT MET', None: ''}[r['met']]
        print(f"{r['case']:46} {r['ours_s'] * scale:8.2f}{unit} "
              f"{r['baseline_s'] * scale:8.2f}{unit} {r['ratio']:7.3f}  {r['goal']} {met}"
              f"   [baseline: {r['baseline']}]")
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(rows, f, indent=2)


if __name__ == '__main__':
    main()
