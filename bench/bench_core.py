"""
Benchmark of quat_tools.core against scipy.spatial.transform.Rotation, side by side.

The tracker's one-sample calls are timed against a plain-Python Hamilton product of four
floats (the cost of the arithmetic itself), in the same run.

Each case runs both on the same data in the same process (the one-sample cases taking
turns with their baseline), takes the best of several repeats of each (the least
disturbed run on a shared machine) and prints the ratio to its baseline; absolute times
on these machines are noise, the ratios are what to read.
Run with ``make bench``.
"""

import argparse
import json
import platform
import time

import numpy as np
from quat_tools import core
from quat_tools.attitude_tool import _count as _jobs   # an integer >= 1, for argparse
from quat_tools.core._tracker import RPY_BLOCK
from scipy.spatial.transform import Rotation


def best_times(funcs, repeats):
    """
    Return the least wall time of each of funcs() over repeats rounds, in seconds.

    The funcs take turns within each round, so a moment of load on the shared machine
    falls on all of them alike rather than on whichever ran then.
    """
    best = [float('inf')] * len(funcs)
    for _ in range(repeats):
        for k, func in enumerate(funcs):
            start = time.perf_counter()
            func()
            best[k] = min(best[k], time.perf_counter() - start)
    return best


def calls(func, args, dt=None):
    """Return a function that calls func(a), or func(a, dt), for each a of args."""
    # a loop as a caller writes it (a wrapper for the dt would be timed with the call)
    if dt is None:
        def run():
            for a in args:
                func(a)
    else:
        def run():
            for a in args:
                func(a, dt)
    return run


def main(argv=None):
    """Run every case and print a table of times and ratios (JSON with --json)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('-n', type=_jobs, default=10**6, help='batch size (default 1e6)')
    parser.add_argument('--repeats', type=_jobs, default=5)
    parser.add_argument('--json', help='also write the results to this file')
    args = parser.parse_args(argv)
    n, reps = args.n, args.repeats
    if args.json:
        try:                          # before minutes of timing, not after
            out = open(args.json, 'w')
        except OSError as exc:
            parser.error(f'--json: cannot write {args.json}: {exc.strerror}')

    rot_a = Rotation.random(n, random_state=1)
    rot_b = Rotation.random(n, random_state=2)
    matrices = rot_a.as_matrix()
    qa = rot_a.as_quat()[:, [3, 0, 1, 2]]
    qb = rot_b.as_quat()[:, [3, 0, 1, 2]]
    small = core.from_axis_angle(np.random.default_rng(3).normal(size=(n, 3)), 0.01)
    rows = []

    def case(name, ours, base, base_name, goal, goal_text):
        # the batch cases one after the other (taking turns, each would meet the other's
        # memory: the cache and the pages a 10^6-row case leaves behind are part of it)
        (t_ours,), (t_base,) = best_times([ours], reps), best_times([base], reps)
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
    # within atol 1e-5 but off by about 1e-6: from_matrix refines to the nearest
    # rotation first (polar factor); against itself on exact rotations (the plain path)
    off = matrices + 1e-7 * np.random.default_rng(5).normal(size=matrices.shape)
    case('from_matrix, matrices off by ~1e-6 (nearest rotation)',
         lambda: core.from_matrix(off, atol=1e-5), lambda: core.from_matrix(matrices),
         'core.from_matrix of exact rotations', lambda r: r <= 1.3, '<= 1.3x')
    case('multiply', lambda: core.multiply(qa, qb), lambda: rot_a * rot_b,
         'scipy Rotation * Rotation', lambda r: r <= 0.1, '>= 10x faster (ratio <= 0.1)')
    case('compose (body)', lambda: core.compose(small), lambda: core.multiply(small, qb),
         'core.multiply of n independent pairs', lambda r: r <= 5.0, '<= 5x')

    # one sample at a time, as the node feeds the tracker: tuples of Python floats. The
    # tracker resolves the continuous RPY of its outputs in blocks (_tracker.RPY_BLOCK):
    # every timed run is two whole blocks, so each includes the same share of that work
    # (with runs shorter than a block, the best of them was one that resolved none)
    m = 2 * RPY_BLOCK
    sample_q = [tuple(q) for q in np.resize(qa, (m, 4)).tolist()]
    sample_inc = [tuple(q) for q in np.resize(small, (m, 4)).tolist()]
    sample_v = [tuple(v) for v in np.random.default_rng(4).normal(size=(m, 3)).tolist()]
    sample_w = [tuple(v) for v in np.random.default_rng(6).normal(size=(m, 3)).tolist()]
    tracker = core.AttitudeTracker()
    scipy_rot = Rotation.from_quat(rot_a.as_quat()[0])

    def hamilton(q):
        # the named baseline: a plain-Python Hamilton product of four floats
        aw, ax, ay, az = q
        return (aw * aw - ax * ax - ay * ay - az * az, aw * ax + ax * aw + ay * az - az * ay,
                aw * ay - ax * az + ay * aw + az * ax, aw * az + ax * ay - ay * ax + az * aw)

    one_sample = [
        ('AttitudeTracker.set_attitude', calls(tracker.set_attitude, sample_q)),
        ('AttitudeTracker.apply_increment', calls(tracker.apply_increment, sample_inc)),
        ('AttitudeTracker.integrate_angular_velocity',
         calls(tracker.integrate_angular_velocity, sample_w, 0.001)),
        ('AttitudeTracker.rotate', calls(tracker.rotate, sample_v)),
    ]
    # the one-sample cases take turns with their baseline (no memory to share; a moment of
    # load falls on both)
    for name, run in one_sample:
        us, base_us = (t / m * 1e6 for t in best_times([run, calls(hamilton, sample_q)], reps))
        rows.append({'case': name, 'ours_s': us * 1e-6,
                     'baseline': 'plain-Python Hamilton product of 4 floats',
                     'baseline_s': base_us * 1e-6, 'ratio': us / base_us,
                     'goal': '<= 1.0 us per call', 'met': bool(us <= 1.0)})
    us, base_us = (t / len(sample_inc) * 1e6 for t in best_times(
        [calls(lambda q: (tracker.apply_increment(q), tracker.rpy), sample_inc),
         calls(lambda q: scipy_rot.as_euler('xyz'), sample_inc)], reps))
    rows.append({'case': 'AttitudeTracker.rpy (read after each update)', 'ours_s': us * 1e-6,
                 'baseline': 'scipy Rotation.as_euler', 'baseline_s': base_us * 1e-6,
                 'ratio': us / base_us, 'goal': 'no goal', 'met': None})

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
        with out:
            json.dump(rows, out, indent=2)


if __name__ == '__main__':
    main()
