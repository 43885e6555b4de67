"""
An IMU's numbers from its recordings: noise, calibrate-magnetometer, calibrate-accelerometer.

Thin commands over ``quat_tools.calibration`` (the estimators, on arrays): each reads one
topic of a bag in blocks (``read_samples``: the decoders of ``quat_tools.conversions``,
the messages that do not decode, or carry non-finite or zero samples, skipped and
counted), checks the stamps (``uniform``), runs its estimator and writes what was asked:
a JSON of the results, a params file that attitude_node (``--ros-args --params-file``) and
attitude_tool (``--params-file``) take, Kalibr's ``imu.yaml`` (noise), a figure. Every
expected failure is a BagError of one line; outputs are written under temporary names and
renamed at the end, so a refusal leaves nothing.
"""

from collections import Counter
import json
import math
from pathlib import Path

import numpy as np

from . import reading
from .processing import output_file, seconds_text, Window
from .reading import BagError
from .. import calibration, conversions as conv
from ..fusion import Fusion, STANDARD_GRAVITY
from ..parameters import BY_NAME, Settings, yaml_value

IMU_TYPE = 'sensor_msgs/msg/Imu'
FIELD_TYPE = 'sensor_msgs/msg/MagneticField'
# stamps: within this share of a period of the grid that fits them is jitter (a stamp may
# jitter by a quarter period: each step is then read as a whole number of periods); a
# stamp beyond it, dropped samples beyond MOST_DROPPED of the recording, or a gap beyond
# LONGEST_GAP_S refuses the recording
JITTER = 0.5
MOST_DROPPED = 0.01
LONGEST_GAP_S = 1.0
# the recording moved: the gravity direction of 1 s windows this far from their mean
MOVED_DEG = 2.0
LEAST_NOISE_POINTS = 3


class Samples:
    """The samples of one topic: ``stamps`` (N,) ns, ``values`` (N, k), ``skipped``."""

    def __init__(self, topic, stamps, values, skipped, read):
        self.topic, self.stamps, self.values = topic, stamps, values
        self.skipped, self.read = skipped, read


def _connections(reader, topic, msgtype):
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        have = ', '.join(f'{c.topic} ({c.msgtype})' for c in sorted(
            reader.connections, key=lambda c: c.topic)) or 'no topics'
        raise BagError(f'{reader.path}: no topic {topic}; the bag has: {have}')
    wrong = [c for c in conns if c.msgtype != msgtype]
    if wrong:
        raise BagError(f'{reader.path}: {topic} is {wrong[0].msgtype}, not {msgtype}')
    return conns


def _imu_rows(raws):
    fits, stamps, _, _, omega, acc = conv.decode_imu_rows(raws)
    return fits, stamps, np.concatenate([omega, acc], axis=1)


def _imu_one(raw):
    stamp, _, _, _, omega, acc = conv.decode_imu(raw)
    return stamp, tuple(omega) + tuple(acc)


def _field_rows(raws):
    return conv.decode_magnetic_field_rows(raws)


def _field_one(raw):
    stamp, _, field = conv.decode_magnetic_field(raw)
    return stamp, field


KINDS = {IMU_TYPE: (_imu_rows, _imu_one, 6), FIELD_TYPE: (_field_rows, _field_one, 3)}


def read_samples(path, topic, msgtype, window=None, progress=None):
    """
    Return the Samples of one topic of a bag, read in blocks (bounded memory per block).

    A message that does not decode is skipped as ``undecodable``, one with a non-finite
    value as ``non_finite``, one whose values (an Imu's gyro and accelerometer; a field)
    are all zero as ``zero``; a zero stamp takes the bag time. window (processing.Window):
    only the messages whose bag time is in it.
    """
    rows_of, one_of, width = KINDS[msgtype]
    reader = reading.open_reader(path)
    try:
        conns = _connections(reader, topic, msgtype)
        if window is not None:
            window.resolve(reader)
        total = sum(c.msgcount for c in conns)
        bar = progress(total) if progress else None
        # filled in place (the metadata's count; more if it undercounts): no copies
        stamps, values = np.empty(total, dtype=np.int64), np.empty((total, width))
        used, skipped, read = 0, Counter(), 0
        per_connection = Counter()
        try:
            for block in reading.blocks(reader, conns):
                read += len(block)
                per_connection.update(block.ids.tolist())
                bag_ns, raws = block.bag_ns, block.raws
                keep = np.ones(len(raws), dtype=bool) if window is None else \
                    window.mask(bag_ns)
                fits, s, v = rows_of(raws)
                v = np.array(v, dtype=np.float64).reshape(len(raws), width)
                s = np.array(s, dtype=np.int64)
                for k in np.flatnonzero(~fits & keep):        # another layout: one by one
                    try:
                        s[k], v[k] = one_of(raws[k])
                    except conv.CdrError:
                        skipped['undecodable'] += 1
                        keep[k] = False
                finite = np.isfinite(v).all(axis=1)
                zero = ~(v != 0.0).any(axis=1)
                skipped['non_finite'] += int((keep & ~finite).sum())
                skipped['zero'] += int((keep & finite & zero).sum())
                keep &= finite & ~zero
                count = int(keep.sum())
                if used + count > len(stamps):
                    grow = max(used + count, 2 * len(stamps))
                    stamps = np.resize(stamps, grow)
                    values = np.resize(values, (grow, width))
                stamps[used:used + count] = np.where(s[keep] != 0, s[keep], bag_ns[keep])
                values[used:used + count] = v[keep]
                used += count
                if bar is not None:
                    bar.update(len(block))
        finally:
            if bar is not None:
                bar.close()
        reading.check_counts(reader, {c.id: per_connection[c.id] for c in conns})
    finally:
        reader.close()
    return Samples(topic, stamps[:used], values[:used], skipped, read)


def uniform(samples, path):
    """
    Return (samples at a fixed period, rate Hz, filled count) of Samples, or BagError.

    The IMU samples at a fixed rate; its stamps may jitter (by a quarter period). Each
    step is read as a whole number of periods (of the median step), the grid ``t0 + k P``
    that fits those slots is found by least squares, and each stamp takes its slot on it;
    a stamp more than JITTER of a period from its slot means the rate changed, and refuses
    the recording. Empty slots are dropped samples, filled by linear interpolation (at most
    MOST_DROPPED of them, no gap beyond LONGEST_GAP_S). Stamps that go back or repeat
    refuse it too.
    """
    t, v = samples.stamps, samples.values
    if len(t) < 2:
        raise BagError(f'{path}: {samples.topic}: {len(t)} usable samples; a fit needs many')
    steps = np.diff(t)
    if (steps <= 0).any():
        k = int(np.argmax(steps <= 0))
        raise BagError(f'{path}: {samples.topic}: the stamps go back or repeat '
                       f'({int((steps <= 0).sum())} times; the first at sample {k + 1}, '
                       f'{seconds_text(t[k + 1])} s): not one uniform recording')
    rel = (t - t[0]).astype(np.float64)
    # each step a whole number of periods (1, or more where samples were dropped), then
    # the grid that fits those slots, and the slots again from the grid
    slots = np.concatenate([[0], np.cumsum(np.maximum(1, np.round(
        steps / float(np.median(steps)))))])
    period, origin = _line(slots, rel)
    slots = np.round((rel - origin) / period).astype(np.int64)
    off = np.abs(rel - origin - slots * period) / period
    if (np.diff(slots) < 1).any() or (off > JITTER).any():
        k = int(np.argmax(off))
        raise BagError(f'{path}: {samples.topic}: the rate changes: the stamp at '
                       f'{seconds_text(t[k])} s lies {off[k]:.2f} periods from the grid of '
                       f'{period * 1e-9:.6g} s that fits the recording; record at one rate')
    gaps = np.diff(slots) - 1
    dropped = int(gaps.sum())
    longest = float(np.diff(slots).max() * period * 1e-9)
    if longest > LONGEST_GAP_S or dropped > MOST_DROPPED * len(t):
        raise BagError(f'{path}: {samples.topic}: {dropped} samples dropped (the most filled '
                       f'is {MOST_DROPPED:.0%} of the recording), the longest gap '
                       f'{longest:.6g} s (at most {LONGEST_GAP_S:g} s)')
    if dropped:
        full = np.arange(slots[0], slots[-1] + 1)
        v = np.stack([np.interp(full, slots, v[:, j]) for j in range(v.shape[1])], axis=1)
    return v, float(1e9 / period), dropped


def _line(x, y):
    """Return (slope, intercept) of the least-squares line through (x, y), in O(1) memory."""
    x_mean, y_mean = float(x.mean()), float(y.mean())
    dx = x - x_mean
    slope = float(np.dot(dx, y - y_mean) / np.dot(dx, dx))
    return slope, y_mean - slope * x_mean


def moved_degrees(acc, rate):
    """Return the largest angle (deg) of the 1 s windows' mean specific force from the mean."""
    n = max(1, int(rate))
    k = len(acc) // n
    if k < 2:
        return 0.0
    windows = acc[:k * n].reshape(k, n, 3).mean(axis=1)
    mean = windows.mean(axis=0)
    u = windows / np.linalg.norm(windows, axis=1, keepdims=True)
    c = np.clip(u @ (mean / np.linalg.norm(mean)), -1.0, 1.0)
    return float(np.degrees(np.arccos(c.min())))


def _sensor(values, rate):
    """Return the Allan deviation and the fits of each axis of values (N, 3), as a dict."""
    curve = calibration.allan_deviation(values, rate)
    if len(curve.tau) < LEAST_NOISE_POINTS:
        return None
    fits = [calibration.noise_fit(curve.tau, curve.adev[axis], curve.edf) for axis in range(3)]
    return {
        'noise_density': [f.noise_density for f in fits],
        'random_walk': [f.random_walk for f in fits],
        'bias_instability': [f.bias_instability for f in fits],
        'mean': values.mean(axis=0).tolist(),
        'tau': curve.tau.tolist(), 'adev': curve.adev.tolist(),
        'adev_low': curve.low.tolist(), 'adev_high': curve.high.tolist(),
        'missing': sorted({why.replace(': ', f' (axis {"xyz"[axis]}): ', 1)
                           for axis, f in enumerate(fits) for why in f.missing}),
    }


def worst(values):
    """Return the largest of the axes' values, None if none is determined."""
    known = [v for v in values if v is not None]
    return max(known) if known else None


def noise(path, topic='/imu', window=None, progress=None):
    """
    Return the noise of an IMU standing still: the dict ``noise --json`` writes.

    Keys ``gyro`` and ``accel`` (see ``_sensor``: rad/s and m/s^2), ``rate_hz``,
    ``samples``, ``seconds``, ``topic``, ``skipped``, ``filled`` (dropped samples filled),
    ``warnings``.
    """
    samples = read_samples(path, topic, IMU_TYPE, window, progress)
    values, rate, filled = uniform(samples, path)
    gyro, accel = _sensor(values[:, :3], rate), _sensor(values[:, 3:], rate)
    if gyro is None:
        raise BagError(f'{path}: {topic}: {len(values)} samples give fewer than '
                       f'{LEAST_NOISE_POINTS} averaging times (up to a ninth of the '
                       'recording); record longer (minutes at least, hours for the random '
                       'walk)')
    warnings = []
    moved = moved_degrees(values[:, 3:], rate)
    if moved > MOVED_DEG:
        warnings.append(f'the IMU moved: the gravity direction of 1 s windows varies by '
                        f'{moved:.2f} deg (more than {MOVED_DEG:g}); the noise figures '
                        'take the motion for noise')
    warnings += gyro['missing'] + accel['missing']
    return {'topic': topic, 'rate_hz': rate, 'samples': len(values),
            'seconds': len(values) / rate, 'filled': filled,
            'skipped': dict(samples.skipped), 'gyro': gyro, 'accel': accel,
            'warnings': warnings}


def noise_lines(result):
    """Return what ``noise`` prints."""
    out = [f"{result['topic']}: {result['samples']} samples at {result['rate_hz']:.6g} Hz "
           f"({result['seconds']:.1f} s)"
           + (f", {result['filled']} dropped samples filled" if result['filled'] else '')
           + (f", skipped {result['skipped']}" if any(result['skipped'].values()) else '')]
    for name, unit in (('gyro', 'rad/s'), ('accel', 'm/s^2')):
        s = result[name]
        out.append(f'{name}: noise_density {_triple(s["noise_density"])} {unit}/sqrt(Hz), '
                   f'random_walk {_triple(s["random_walk"])} {unit}/s/sqrt(Hz), '
                   f'bias_instability {_triple(s["bias_instability"])} {unit}, mean '
                   f'{_triple(s["mean"])} {unit}')
    out += [f'warning: {w}' for w in result['warnings']]
    return out


def _triple(values):
    return '[' + ', '.join('-' if v is None else f'{v:.4g}' for v in values) + ']'


def kalibr_yaml(result):
    """Return Kalibr's imu.yaml of a noise result: the worst axis of each (continuous time)."""
    lines = ['# Kalibr imu.yaml from attitude_tool noise: the worst axis of each, '
             'continuous-time units']
    for key, sensor, term in (('accelerometer_noise_density', 'accel', 'noise_density'),
                              ('accelerometer_random_walk', 'accel', 'random_walk'),
                              ('gyroscope_noise_density', 'gyro', 'noise_density'),
                              ('gyroscope_random_walk', 'gyro', 'random_walk')):
        value = worst(result[sensor][term])
        lines.append(f'{key}: {value!r}' if value is not None
                     else f'# {key}: not determined by this recording (see the warnings)')
    lines += [f"rostopic: {result['topic']}", f"update_rate: {result['rate_hz']!r}"]
    return '\n'.join(lines) + '\n'


def params_yaml(values, source):
    """Return a params file of parameter values (checked by the table), for node and tool."""
    lines = [f'# from attitude_tool {source}; use with attitude_node --ros-args --params-file '
             'FILE, or attitude_tool ... --params-file FILE', '/**:', '  ros__parameters:']
    for name, value in values.items():
        lines.append(f'    {name}: {yaml_value(BY_NAME[name].check(value))}')
    return '\n'.join(lines) + '\n'


def noise_params(result):
    """Return the node's parameters of a noise result (those determined)."""
    values = {'gyro_bias': result['gyro']['mean']}
    density = worst(result['gyro']['noise_density'])
    walk = worst(result['gyro']['random_walk'])
    if density is not None:
        values['gyro_noise_density'] = density
    if walk is not None:
        values['gyro_bias_random_walk'] = walk
    return values


def magnetometer(path, topic='/magnetic_field', fit='full', window=None, progress=None):
    """Return the magnetometer calibration of a recording turned through many directions."""
    samples = read_samples(path, topic, FIELD_TYPE, window, progress)
    try:
        result = calibration.fit_ellipsoid(samples.values, fit)
    except calibration.CoverageError as exc:
        raise BagError(f'{path}: {topic}: {exc}') from None
    except ValueError as exc:
        raise BagError(f'{path}: {topic}: {len(samples.values)} readings: {exc}') from None
    offset, matrix = result.offset, result.matrix
    return {'topic': topic, 'fit': fit, 'readings': result.count,
            'skipped': dict(samples.skipped),
            'offset': offset.tolist(), 'matrix': matrix.tolist(),
            'field_norm': result.field_norm, 'residual_rms': result.residual_rms,
            'coverage': result.coverage,
            # imu_tools' magnetometer bias (tesla), MATLAB magcal's A and b: C = (D - b) A
            'mag_bias': offset.tolist(), 'matlab': {'A': matrix.tolist(), 'b': offset.tolist()}}


def magnetometer_params(result):
    """Return the node's parameters of a magnetometer calibration."""
    return {'magnetometer_offset': result['offset'],
            'magnetometer_matrix': np.asarray(result['matrix']).ravel().tolist()}


def accelerometer(path, topic='/imu', settings=None, window=None, progress=None):
    """Return the accelerometer calibration of a recording held still in many orientations."""
    settings = settings or Settings()
    samples = read_samples(path, topic, IMU_TYPE, window, progress)
    values, rate, _ = uniform(samples, path)
    rests = calibration.find_rests(values[:, :3], values[:, 3:], rate,
                                   Fusion(settings.replace(imu_mode='fused')).params)
    poses = calibration.distinct_poses(rests)
    try:
        result = calibration.fit_accelerometer(poses, STANDARD_GRAVITY)
    except calibration.TooFewRests as exc:
        raise BagError(f'{path}: {topic}: {exc}') from None
    except ValueError as exc:                 # the rests lie on no ellipsoid
        raise BagError(f'{path}: {topic}: {len(poses)} distinct rests: {exc}') from None
    return {'topic': topic, 'fit': result.fit, 'rests': result.rests,
            'rest_means': result.poses.tolist(), 'offset': result.offset.tolist(),
            'matrix': result.matrix.tolist(), 'gravity': STANDARD_GRAVITY,
            'residual_rms': result.residual_rms, 'skipped': dict(samples.skipped)}


def accelerometer_params(result):
    """Return the node's parameters of an accelerometer calibration."""
    return {'accel_offset': result['offset'],
            'accel_matrix': np.asarray(result['matrix']).ravel().tolist()}


def write(outputs, force=False):
    """Write {path: text, or a callable(partial path)}; refuse existing ones without force."""
    for path in outputs:
        if path is not None and Path(path).exists() and not force:
            raise BagError(f'{path}: exists; not overwritten without --force')
    for path, content in outputs.items():
        if path is None:
            continue
        suffix = Path(path).suffix
        with output_file(path, Path(path).name, suffix=suffix) as partial:
            if callable(content):
                content(partial)
            else:
                partial.write_text(content)


def json_text(result):
    """Return a result as JSON text (NaN and infinities refused)."""
    return json.dumps(result, indent=2, sort_keys=True, allow_nan=False) + '\n'


def allan_figure(result):
    """Return a writer of the Allan deviation figure of a noise result (needs matplotlib)."""
    matplotlib = reading.need('matplotlib')

    def draw(partial):
        matplotlib.use('Agg')
        from matplotlib import pyplot as plt
        fig, axes = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)
        for ax, (name, unit) in zip(axes, (('gyro', 'rad/s'), ('accel', 'm/s^2'))):
            s = result[name]
            tau = np.array(s['tau'])
            for axis, colour in zip(range(3), ('tab:red', 'tab:green', 'tab:blue')):
                adev = np.array(s['adev'][axis])
                ax.loglog(tau, adev, color=colour, label=f'{"xyz"[axis]}')
                ax.fill_between(tau, s['adev_low'][axis], s['adev_high'][axis],
                                color=colour, alpha=0.2)
                n, k = s['noise_density'][axis], s['random_walk'][axis]
                if n is not None:
                    ax.loglog(tau, n / np.sqrt(tau), ':', color=colour, lw=0.8)
                if k is not None:
                    ax.loglog(tau, k * np.sqrt(tau / 3.0), '--', color=colour, lw=0.8)
            ax.set_title(f'{name}: Allan deviation (dotted N / sqrt(tau), dashed '
                         'K sqrt(tau / 3))', fontsize='small')
            ax.set_xlabel('averaging time tau (s)')
            ax.set_ylabel(f'Allan deviation ({unit})')
            ax.grid(True, which='both', alpha=0.3)
            ax.legend()
        fig.savefig(partial, dpi=100)
        plt.close(fig)
    return draw


def field_figure(result, path, topic, window=None):
    """Return a writer of the magnetometer figure: raw and corrected readings, projected."""
    matplotlib = reading.need('matplotlib')
    samples = read_samples(path, topic, FIELD_TYPE, window)

    def draw(partial):
        matplotlib.use('Agg')
        from matplotlib import pyplot as plt
        raw = samples.values * 1e6
        corrected = (samples.values - np.array(result['offset'])) @ np.array(
            result['matrix']).T * 1e6
        fig, axes = plt.subplots(1, 3, figsize=(13, 4.5), constrained_layout=True)
        circle = np.linspace(0.0, 2.0 * math.pi, 200)
        for ax, (i, j) in zip(axes, ((0, 1), (0, 2), (1, 2))):
            ax.plot(raw[:, i], raw[:, j], '.', ms=1, label='raw')
            ax.plot(corrected[:, i], corrected[:, j], '.', ms=1, label='corrected')
            r = result['field_norm'] * 1e6
            ax.plot(r * np.cos(circle), r * np.sin(circle), 'k-', lw=0.5)
            ax.set_aspect('equal')
            ax.set_xlabel(f'{"xyz"[i]} (uT)')
            ax.set_ylabel(f'{"xyz"[j]} (uT)')
            ax.grid(alpha=0.3)
        axes[0].legend(markerscale=10)
        fig.suptitle(f"{topic}: {result['fit']} fit, field norm "
                     f"{result['field_norm'] * 1e6:.2f} uT, residual "
                     f"{result['residual_rms'] * 1e6:.3f} uT RMS")
        fig.savefig(partial, dpi=100)
        plt.close(fig)
    return draw


def window_of(start, end):
    """Return a processing.Window of --start / --end, or None for the whole bag."""
    window = Window(start, end)
    return None if window.whole else window
