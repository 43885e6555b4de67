"""
The attitude stream of a bag, out of the bag: as CSV, and at a fixed rate.

``export`` and ``resample`` both take the stream ``process`` gives (the node's rules, one
row per attitude output, ``processing.attitude_stream``).
"""

import csv
import math
from pathlib import Path

import numpy as np

from . import processing
from .reading import BagError, storage_of
from .writer import Rows
from .. import conversions as conv, core

CSV_HEADER = ('stamp_ns', 'w', 'x', 'y', 'z', 'roll', 'pitch', 'yaw', 'wx', 'wy', 'wz')
# the TUM trajectory format (evo, the TUM RGB-D tools): stamp in s, translation, x y z w
TUM_HEADER = '# timestamp tx ty tz qx qy qz qw'
FORMATS = ('csv', 'tum')


def body_rates(stamps_ns, attitude):
    """
    Return the body angular velocity of each row from the row before, (N, 3), rad/s.

    NaN for the first row and where the stamps do not increase (a repeated stamp, a time
    jump): core.angular_velocity between consecutive outputs elsewhere.
    """
    n = len(stamps_ns)
    rates = np.full((n, 3), np.nan)
    if n < 2:
        return rates
    t = np.asarray(stamps_ns, dtype=np.int64)
    good = np.flatnonzero(np.diff(t) > 0)
    if len(good):
        rates[good + 1] = core.rates_between(attitude[good], attitude[good + 1],
                                             (t[good + 1] - t[good]) * 1e-9)
    return rates


def export_csv(in_path, out_csv, settings, *, topics=None, degrees=False, force=False,
               fmt='csv', window=None):
    """
    Write the attitude stream of a bag as CSV (CSV_HEADER); return the number of rows.

    With degrees, roll, pitch, yaw in degrees and wx, wy, wz in deg/s (else rad, rad/s).
    With fmt 'tum', the TUM trajectory format instead: a TUM_HEADER comment, then one
    line ``stamp tx ty tz qx qy qz qw`` per attitude, the stamp in seconds exactly, a
    zero translation, the quaternion with all its digits. With a window
    (processing.Window), only the rows whose bag time is in it (the rates and RPY those
    of the whole run). The file is written under a temporary name and renamed at the end.
    """
    if fmt not in FORMATS:
        raise BagError(f'--format must be one of {list(FORMATS)}, got {fmt!r}')
    out = Path(out_csv)
    if out.exists() and not force:
        raise BagError(f'{out}: exists; not overwritten without --force')
    window = window or processing.Window()
    data = processing.attitude_stream(in_path, settings, topics, window)
    keep = window.mask(data['bag_ns'])
    window.require(in_path, int(keep.sum()), len(keep))
    stamps, q = data['stamps_ns'][keep], data['attitude'][keep]
    if fmt == 'tum':
        with processing.output_file(out, 'TUM') as partial, open(partial, 'w') as f:
            f.write(TUM_HEADER + '\n')
            for s, a in zip(stamps.tolist(), conv.xyzw(q).tolist()):
                f.write(f"{processing.seconds_text(s)} 0 0 0 {' '.join(map(repr, a))}\n")
        return len(stamps)
    rpy = data['rpy'][keep]
    rates = body_rates(data['stamps_ns'], data['attitude'])[keep]
    if degrees:
        rpy, rates = np.degrees(rpy), np.degrees(rates)
    with processing.output_file(out, 'CSV') as partial, open(partial, 'w', newline='') as f:
        writer = csv.writer(f)
        writer.writerow(CSV_HEADER)
        for s, a, r, w in zip(stamps.tolist(), q.tolist(), rpy.tolist(), rates.tolist()):
            writer.writerow([s, *map(repr, a), *map(repr, r),
                             *('' if math.isnan(v) else repr(v) for v in w)])
    return len(stamps)


def segments(stamps_ns):
    """Return [(lo, hi)] of the runs of non-decreasing stamps (a time jump starts one)."""
    t = np.asarray(stamps_ns, dtype=np.int64)
    if not len(t):
        return []
    cuts = (np.flatnonzero(np.diff(t) < 0) + 1).tolist()
    return list(zip([0] + cuts, cuts + [len(t)]))


def resample(in_path, out_path, settings, rate_hz, *, topics=None, storage=None,
             force=False, window=None):
    """
    Write the attitude stream of a bag at a fixed rate by SLERP, as /attitude and /rpy.

    Each run of non-decreasing stamps (a time jump starts a new one) is sampled from its
    first stamp on, every 1 / rate_hz s, up to its last; every sample is stamped with its
    time and stored at the bag time of that moment (interpolated between the bag times
    of the outputs around it, so that the bag keeps the stream's order across time
    jumps). The RPY is the node's continuous RPY (AttitudeTracker with
    rpy_restart_angle) of the resampled stream. With a window (processing.Window), only
    the samples whose bag time is in it (the samples and RPY of the whole run). Returns
    the number of samples written.
    """
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise BagError(f'--rate must be a finite number > 0, got {rate_hz}')
    processing._check_output(in_path, out_path, force)
    window = window or processing.Window()
    data = processing.attitude_stream(in_path, settings, topics, window)
    stamps, q = data['stamps_ns'], data['attitude']
    bag_ns = data['bag_ns']
    period = 1e9 / rate_hz
    times, attitudes, when = [], [], []
    for lo, hi in segments(stamps):
        s = stamps[lo:hi]
        at = s[0] + np.round(np.arange(0, (s[-1] - s[0]) / period + 1e-9) * period)
        times.append(at.astype(np.int64))
        when.append(np.round(np.interp(at, s, bag_ns[lo:hi])).astype(np.int64))
        attitudes.append(core.interpolate(s * 1e-9, q[lo:hi], at * 1e-9) if len(at) else
                         np.empty((0, 4)))
    times = np.concatenate(times) if times else np.empty(0, dtype=np.int64)
    when = np.maximum.accumulate(np.concatenate(when)) if when else times
    attitudes = np.concatenate(attitudes) if attitudes else np.empty((0, 4))
    tracker = core.AttitudeTracker(rpy_restart_angle=settings.rpy_restart_angle)
    if len(attitudes):
        attitudes, rpy = tracker.set_attitudes(attitudes)
    else:
        rpy = np.empty((0, 3))
    keep = window.mask(when)
    window.require(in_path, int(keep.sum()), len(stamps))
    times, when, attitudes, rpy = times[keep], when[keep], attitudes[keep], rpy[keep]
    frame = settings.base_frame
    with processing.output_bag(out_path, storage or storage_of(in_path),
                               ['attitude', 'rpy']) as sink:
        if len(times):
            sink.add([Rows(('attitude', 'rpy'), when, (
                conv.encode_quaternion_stamped_rows(times, frame, attitudes),
                conv.encode_vector3_stamped_rows(times, frame, rpy)))])
    return len(times)
