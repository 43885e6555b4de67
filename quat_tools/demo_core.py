"""
The core on a built-in multi-turn tumble: canonical against continuous quaternions.

A body tumbles through several turns about a tilted axis. Its rotation-matrix stream is
converted two ways: ``core.from_matrix`` (canonical sign, w >= 0: the sign flips every
time the rotation passes 180 degrees) and an ``AttitudeTracker`` fed the same matrices
(sign-continuous), with the tracker's continuous multi-turn roll, pitch and yaw.
"""

import numpy as np

from . import core


def tumble(n=721, turns=3.0):
    """Return (t, matrices) of a body turning `turns` times about a tilted axis."""
    t = np.linspace(0.0, 1.0, n)
    angle = 2.0 * np.pi * turns * t
    axis = [0.0, 0.6, 0.8]          # mostly yaw, with pitch: all three angles move
    return t, core.to_matrix(core.from_axis_angle(axis, angle))


def table(every=30):
    """Return the demo table as a list of lines."""
    t, matrices = tumble()
    canonical = core.from_matrix(matrices)
    tracker = core.AttitudeTracker()
    continuous, rpy = [], []
    for m in matrices:
        continuous.append(tracker.set_matrix(m))
        rpy.append(tracker.rpy)
    continuous, rpy = np.array(continuous), np.array(rpy)
    jump_c = np.r_[0.0, np.abs(np.diff(canonical, axis=0)).max(axis=1)]
    jump_s = np.r_[0.0, np.abs(np.diff(continuous, axis=0)).max(axis=1)]
    lines = [
        'quat_tools core demo: a body tumbling 3 turns about the axis (0, 0.6, 0.8)',
        'canonical = core.from_matrix (w >= 0), continuous = AttitudeTracker.set_matrix',
        '',
        f"{'t':>5} {'angle':>7} | {'canonical w, x, y, z':^31} | "
        f"{'continuous w, x, y, z':^31} | {'roll pitch yaw (deg)':^24}",
    ]
    flagged = set(range(0, len(t), every)) | {int(i) for i in np.flatnonzero(jump_c > 0.5)}
    for i in sorted(flagged):
        mark = '  <- canonical sign flip' if jump_c[i] > 0.5 else ''
        deg = np.degrees(rpy[i])
        lines.append(
            f'{t[i]:5.3f} {np.degrees(6 * np.pi * t[i]):6.0f}d | '
            + ' '.join(f'{v:+7.4f}' for v in canonical[i]) + ' | '
            + ' '.join(f'{v:+7.4f}' for v in continuous[i]) + ' | '
            + ' '.join(f'{v:+7.1f}' for v in deg) + mark)
    lines += [
        '',
        f'largest step between samples: canonical {jump_c.max():.3f}, '
        f'continuous {jump_s.max():.3f} (a flip is a step of about 2)',
        f'canonical sign flips: {int(np.sum(jump_c > 0.5))}, '
        f'continuous sign flips: {int(np.sum(jump_s > 0.5))}',
        f'final continuous roll, pitch, yaw: {np.degrees(rpy[-1]).round(1).tolist()} deg '
        '(multi-turn, not folded into +-180)',
    ]
    return lines


def mounted_ned_sensor():
    """Return lines showing an NED/FRD sensor, mounted turned in the body, read in ENU."""
    from .engine import AttitudeEngine
    from .conversions import encode_quaternion_stamped
    from .parameters import Settings
    mount = core.from_axis_angle([0.0, 0.0, 1.0], np.pi / 2)     # turned 90 deg about z
    engine = AttitudeEngine(Settings(input_convention='ned_frd',
                                     mounting_rotation=mount.tolist()))
    lines = ['', 'a PX4-style sensor (NED base, forward-right-down body), mounted turned '
             '90 deg about z:',
             '  -p input_convention:=ned_frd -p mounting_rotation:=[0.7071, 0.0, 0.0, 0.7071]']
    for heading in (0.0, 90.0, 180.0):
        # what the sensor reports: its own heading in NED (0: its x axis to the north)
        sensor = core.from_rpy([0.0, 0.0, np.radians(heading)])
        out = engine.feed('orientation', encode_quaternion_stamped(10**9, '', sensor),
                          lambda: 10**9)
        lines.append(f'  sensor NED yaw {heading:5.1f} deg -> body ENU roll, pitch, yaw '
                     f'{np.degrees(out.rpy).round(6).tolist()} deg')
    lines.append('  (NED yaw 0 is north, ENU yaw 90 is north; the body is the sensor '
                 'turned back by the mounting)')
    return lines


def main():
    """Print the demo table and the sensor-frames example."""
    print('\n'.join(table() + mounted_ned_sensor()))


if __name__ == '__main__':
    main()
