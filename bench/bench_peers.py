"""
Benchmark of quat_tools.core against the peer libraries, side by side in one run.

The peers (numpy-quaternion, quaternionic, scipy) are bench-only dependencies (the
``bench`` extra); quat_tools never imports them at run time. Each operation runs on the
same 10^6 rows for every library, each library's inputs built beforehand in its own
types (a peer is not charged for a conversion), best of several repeats; the ratio is
peer time / quat_tools time: above 1 means quat_tools is faster. A second table times
AttitudeTracker's per-sample calls with each kind of input a caller has, against the
tuple-of-floats path, in turns within each round. Run with ``make bench``.
"""

import argparse
import json
import platform
import sys

import numpy as np
from quat_tools import core
from quat_tools.attitude_tool import _count as _jobs   # an integer >= 1, for argparse

try:
    import quaternion
    import quaternionic
    from scipy.spatial.transform import Rotation, Slerp
except ImportError as exc:                    # the one line for a missing bench extra
    print(f"bench_peers: {exc.name} is missing: pip install -e '.[bench]'", file=sys.stderr)
    sys.exit(2)

from bench_core import best_times, calls                 # noqa: I100 (after the guard)


def peer_cases(n):
    """
    Return [(operation, ours, [(peer name, peer function), ...], goal)], inputs built.

    The goal is the least peer/ours ratio wanted (None: shown, no goal).
    """
    rng = np.random.default_rng(1)
    rot = Rotation.random(n, random_state=1)
    q = np.ascontiguousarray(rot.as_quat()[:, [3, 0, 1, 2]])
    inc = core.from_axis_angle(rng.normal(size=(n, 3)), 0.01)
    stream = core.compose(inc)
    signs = np.where(rng.random(n) < 0.5, -1.0, 1.0)[:, None]
    flipped = stream * signs                     # a continuous stream with random signs
    matrices = rot.as_matrix()
    v = rng.normal(size=(n, 3))
    stamps = np.arange(n) * 0.01
    at = np.sort(rng.uniform(0.0, stamps[-1], n))
    slerp = Slerp(stamps, Rotation.from_quat(stream[:, [1, 2, 3, 0]]))
    npq_inc, npq_flipped = quaternion.as_quat_array(inc), quaternion.as_quat_array(flipped)
    npq_q = quaternion.as_quat_array(q)
    qi_flipped, qi_q = quaternionic.array(flipped), quaternionic.array(q)
    # quaternionic compiles with numba on first use: once here, not in the timing
    qi_q.to_rotation_matrix
    quaternionic.unflip_rotors(qi_flipped[:10])
    return [
        ('compose (cumulative product)', lambda: core.compose(inc),
         [('numpy-quaternion np.multiply.accumulate', lambda: np.multiply.accumulate(
             npq_inc))], 0.25),
        ('make_continuous', lambda: core.make_continuous(flipped),
         [('numpy-quaternion unflip_rotors', lambda: quaternion.unflip_rotors(npq_flipped)),
          ('quaternionic unflip_rotors', lambda: quaternionic.unflip_rotors(qi_flipped))],
         1.0),
        ('to_matrix', lambda: core.to_matrix(q),
         [('quaternionic to_rotation_matrix', lambda: qi_q.to_rotation_matrix),
          ('numpy-quaternion as_rotation_matrix',
           lambda: quaternion.as_rotation_matrix(npq_q))], 1.0),
        # quaternionic divides by the squared norm but checks nothing (a zero or NaN row
        # gives NaN entries); ours refuses such rows and scales tiny and huge ones first
        ('to_matrix(assume_unit=True)', lambda: core.to_matrix(q, assume_unit=True),
         [('quaternionic to_rotation_matrix', lambda: qi_q.to_rotation_matrix)], None),
        ('rotate vectors', lambda: core.rotate(q, v),
         [('scipy Rotation.apply (Rotation built beforehand)', lambda: rot.apply(v))], 1.0),
        ('to_rpy', lambda: core.to_rpy(q),
         [("scipy as_euler('xyz')", lambda: rot.as_euler('xyz'))], 1.0),
        ('interpolate at stamps', lambda: core.interpolate(stamps, stream, at),
         [('scipy Slerp (built beforehand)', lambda: slerp(at))], 1.0),
        ('from_matrix (validated)', lambda: core.from_matrix(matrices),
         [('numpy-quaternion from_rotation_matrix(nonorthogonal=False), no validation',
           lambda: quaternion.from_rotation_matrix(matrices, nonorthogonal=False)),
          ('scipy from_matrix (validating)', lambda: Rotation.from_matrix(matrices))], 1.0),
        # without the validation on either side (not an operation of the table)
        ('from_matrix(assume_valid=True)', lambda: core.from_matrix(matrices, assume_valid=True),
         [('numpy-quaternion from_rotation_matrix(nonorthogonal=False)',
           lambda: quaternion.from_rotation_matrix(matrices, nonorthogonal=False)),
          ('scipy from_matrix(assume_valid=True)',
           lambda: Rotation.from_matrix(matrices, assume_valid=True))], None),
    ]


def input_kinds(a):
    """Return the rows of a as each kind of per-sample input a caller has."""
    return {'tuple of floats': [tuple(r) for r in a.tolist()],
            'ndarray row': list(a),
            'list of floats': a.tolist(),
            'tuple of numpy float64': [tuple(r) for r in a]}


def main(argv=None):
    """Run both tables and print them (JSON with --json)."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('-n', type=_jobs, default=10**6, help='rows (default 1e6)')
    parser.add_argument('--repeats', type=_jobs, default=5)
    parser.add_argument('--samples', type=_jobs, default=8192,
                        help='per-sample calls per timed run (default 8192)')
    parser.add_argument('--json', help='also write the results to this file')
    args = parser.parse_args(argv)
    if args.json:
        try:
            out = open(args.json, 'w')
        except OSError as exc:
            parser.error(f'--json: cannot write {args.json}: {exc.strerror}')
    print(f'quat_tools against its peers: n = {args.n}, best of {args.repeats}, numpy '
          f'{np.__version__}, numpy-quaternion {quaternion.__version__}, quaternionic '
          f'{quaternionic.__version__}, python {platform.python_version()}', flush=True)
    results = {'peers': [], 'tracker': []}
    for name, ours, peers, goal in peer_cases(args.n):
        (t_ours,) = best_times([ours], args.repeats)
        for peer, run in peers:
            (t_peer,) = best_times([run], args.repeats)
            ratio = t_peer / t_ours
            met = None if goal is None else bool(ratio >= goal)
            results['peers'].append({'operation': name, 'ours_s': t_ours, 'peer': peer,
                                     'peer_s': t_peer, 'ratio': ratio, 'goal': goal,
                                     'met': met})
            verdict = 'no goal' if goal is None else (
                f"goal >= {goal:g} {'met' if met else 'NOT MET'}")
            print(f'{name:32} {t_ours * 1e3:8.1f} ms  {peer:70} {t_peer * 1e3:8.1f} ms  '
                  f'peer/ours {ratio:6.2f}  {verdict}', flush=True)

    m = args.samples
    rng = np.random.default_rng(2)
    tracker = core.AttitudeTracker()
    data = {'set_attitude': (tracker.set_attitude, core.normalize(rng.normal(size=(m, 4))),
                             None),
            'apply_increment': (tracker.apply_increment,
                                core.from_axis_angle(rng.normal(size=(m, 3)), 0.01), None),
            'integrate_angular_velocity': (tracker.integrate_angular_velocity,
                                           rng.normal(size=(m, 3)), 0.001),
            'rotate': (tracker.rotate, rng.normal(size=(m, 3)), None)}
    for name, (method, rows, dt) in data.items():
        kinds = input_kinds(rows)
        times = best_times([calls(method, r, dt) for r in kinds.values()], args.repeats)
        base = times[0]
        for kind, t in zip(kinds, times):
            ratio = t / base
            results['tracker'].append({'call': name, 'input': kind, 'us': t / m * 1e6,
                                       'ratio': ratio, 'met': bool(ratio <= 1.3)})
            print(f'AttitudeTracker.{name:28} {kind:24} {t / m * 1e6:6.2f} us  '
                  f'/ tuple of floats {ratio:5.2f}  goal <= 1.3 '
                  f"{'met' if ratio <= 1.3 else 'NOT MET'}", flush=True)
    if args.json:
        with out:
            json.dump(results, out, indent=2)


if __name__ == '__main__':
    main()
