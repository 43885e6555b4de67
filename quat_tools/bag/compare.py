"""
``attitude_tool compare``: the error of an attitude stream against a reference, as BROAD.

The estimate and the reference are read from bags (QuaternionStamped, PoseStamped,
PoseWithCovarianceStamped, TransformStamped, Odometry, or the transform of two given frames
in a TFMessage), by their header stamps. The reference is interpolated by SLERP
(``core.interpolate``) at the estimate's stamps; estimates outside its span, or in a gap
of the reference longer than ``max_gap``, are left out. With the error quaternion in the
base frame ``e = q_est * conj(q_ref)`` (BROAD's definitions: Laidig et al., Data 2021):

- total ``2 acos(|e_w|)``,
- heading ``2 atan(|e_z / e_w|)`` (the twist of e about the vertical),
- inclination ``2 acos(sqrt(e_w^2 + e_z^2))`` (roll and pitch),

each as an RMSE and a maximum in degrees. ``align_heading``: first the constant heading
offset that minimizes the RMS heading error is taken off the estimate (for estimates whose
heading is relative, such as 6D fusion), and reported.

``align`` (any of ``time``, ``drift``, ``body``, ``base``): the relation of the two
streams estimated from them first (quat_tools.calibration: the clock offset from the
angular rates' cross-correlation, a linear drift from the offsets of the first and last
quarters, the body rotation R and the base rotation L of ``q_ref ~ L q_est R``), then
applied: REF's stamps moved onto EST's clock, the estimate turned to ``L q_est R``. With
``align_heading`` and ``base``, L is a turn about the vertical only. Either stream may be
a bag or a text file: TUM (``timestamp tx ty tz qx qy qz qw``, the stamps read exactly)
or this package's CSV export (``stamp_ns,w,x,y,z,...``).

``nees``: with the covariance each estimate carried (an ``attitude_imu`` topic of EST's
bag, REP 145's orientation_covariance about the base axes), the normalized estimation
error squared ``e^T P^-1 e`` of every compared stamp, e the error rotation vector in the
base (``q_ref = exp(e) q_est``, as quat_tools.covariance defines P), over the inclination
(2 DoF: x and y) with ``align_heading``, over all three axes otherwise.
"""

from decimal import Decimal, InvalidOperation
import json
import math
from pathlib import Path

import numpy as np

from . import reading
from .reading import BagError
from .. import calibration, conversions as conv, core
from ..inputs import Ignored, INPUTS, orientation_type_of
from ..parameters import Settings

KEYS = ('total', 'heading', 'inclination')
ALIGNMENTS = ('time', 'drift', 'body', 'base')
# the chi-square 95 % quantiles of 2 and 3 degrees of freedom
CHI2_95 = {2: 5.991464547107979, 3: 7.814727903251178}
TEXT_FORMATS = ('.txt', '.tum', '.csv')


def is_text(path):
    """Return whether path is a text trajectory (TUM or CSV), not a bag."""
    path = Path(path)
    return path.is_file() and path.suffix.lower() not in ('.db3', '.mcap', '.zstd')


def read_text(path, window=None):
    """
    Return (stamps ns, quaternions (N, 4)) of a TUM file or this package's CSV export.

    TUM: ``timestamp tx ty tz qx qy qz qw`` lines (``#`` comments), the stamp in seconds,
    read exactly to the nanosecond (Decimal, never a float); CSV: a header
    ``stamp_ns,w,x,y,z,...`` then rows. window: refused (a file has no bag time).
    """
    if window is not None and not window.whole:
        raise BagError(f'{path}: --start / --end select by bag time; a text file has none')
    try:
        lines = Path(path).read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise BagError(f'{path}: cannot read ({reading.reason(exc)})') from None
    stamps, qs = [], []
    csv = bool(lines) and lines[0].replace(' ', '').startswith('stamp_ns,w,x,y,z')
    for number, line in enumerate(lines[1:] if csv else lines, 2 if csv else 1):
        text = line.strip()
        if not text or text.startswith('#'):
            continue
        fields = text.split(',') if csv else text.split()
        try:
            if csv:
                stamps.append(int(fields[0]))
                qs.append([float(v) for v in fields[1:5]])
            else:
                if len(fields) != 8:
                    raise ValueError(f'{len(fields)} fields, TUM has 8')
                ns = Decimal(fields[0]) * 10**9
                if not ns.is_finite() or ns != ns.to_integral_value():
                    raise ValueError(f'the stamp {fields[0]!r} is not whole nanoseconds')
                stamps.append(int(ns))
                x, y, z, w = (float(v) for v in fields[4:8])
                qs.append([w, x, y, z])
        except (ValueError, IndexError, InvalidOperation) as exc:
            raise BagError(f'{path}:{number}: not a {"CSV" if csv else "TUM"} row ({exc}): '
                           f'{text[:60]!r}') from None
    if not stamps:
        raise BagError(f'{path}: no attitude in it (a TUM or CSV trajectory)')
    return _ordered(np.array(stamps, dtype=np.int64), np.array(qs, dtype=np.float64), path)


def _ordered(stamps, qs, path):
    good = np.isfinite(qs).all(axis=1) & (np.abs(qs).sum(axis=1) > 0.0)
    if not good.any():
        raise BagError(f'{path}: no finite nonzero attitude')
    order = np.argsort(stamps[good], kind='stable')
    return stamps[good][order], core.normalize(qs[good][order])


def read_attitudes(path, topic, frames=('world', 'base_link'), window=None):
    """
    Return (stamps ns (N,), quaternions (N, 4)) of an attitude topic of a bag, by stamp.

    window (processing.Window): only the messages whose bag time is in it. A text file
    (TUM, CSV) is read by read_text instead (its one trajectory: topic unused).
    """
    if is_text(path):
        return read_text(path, window)
    reader = reading.open_reader(path)
    try:
        if window is not None:
            window.resolve(reader)
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            raise BagError(f'{path}: no topic {topic}; it has '
                           f'{sorted({c.topic for c in reader.connections})}')
        kind = orientation_type_of(conns[0].msgtype)
        if kind is None:
            raise BagError(f'{path}: {topic} is {conns[0].msgtype}, not an attitude type '
                           '(QuaternionStamped, PoseStamped, Odometry, TFMessage, ...)')
        settings = Settings(orientation_type=kind, base_frame=frames[0],
                            body_frame=frames[1])
        recorded = INPUTS['orientation'].recorded
        stamps, qs = [], []
        for _, bag_ns, raw in reading.messages(reader, conns):
            if window is not None and not window.mask(bag_ns):
                continue
            try:
                stamp, q = recorded(raw, settings)
            except (Ignored, ValueError):
                continue                   # other transforms, or bytes that are no message
            stamps.append(stamp)
            qs.append(q)
    finally:
        reader.close()
    if not stamps:
        raise BagError(f'{path}: no attitude on {topic}'
                       + (f' (no {frames[0]} -> {frames[1]} transform)' if kind ==
                          'TFMessage' else '')
                       + (' in the window' if window is not None and not window.whole
                          else ''))
    return _ordered(np.array(stamps, dtype=np.int64), np.array(qs, dtype=np.float64), path)


def read_covariances(path, topic='/attitude_imu'):
    """
    Return {stamp ns: 3x3 orientation covariance} of an Imu topic of a bag (for --nees).

    BagError for a text file, a bag without the topic, or a covariance REP 145 marks
    unknown (element 0 = -1) or that is not positive definite.
    """
    if is_text(path):
        raise BagError(f'{path}: --nees needs the estimate as a bag with its {topic} '
                       '(the covariance each attitude carried); a text file has none')
    reader = reading.open_reader(path)
    try:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns or conns[0].msgtype != 'sensor_msgs/msg/Imu':
            raise BagError(f'{path}: --nees needs {topic} (sensor_msgs/msg/Imu with the '
                           'orientation covariance: process -p publish_imu:=true)')
        out = {}
        for _, _, raw in reading.checked(reader, reading.messages(reader, conns)):
            try:
                stamp = conv.decode_imu(raw)[0]
                cov = conv.decode_imu_orientation_covariance(raw)
            except conv.CdrError:
                continue
            if cov[0] == -1.0:
                raise BagError(f'{path}: {topic} at stamp {stamp}: orientation_covariance[0] '
                               'is -1 (REP 145: no orientation estimate): no NEES')
            out[stamp] = np.array(cov, dtype=np.float64).reshape(3, 3)
    finally:
        reader.close()
    return out


def errors(q_est, q_ref):
    """
    Return the error angles (rad; BROAD's), each (N,): total, heading, inclination.

    Both (N, 4), scalar-first; e = q_est * conj(q_ref) (MATH 2.6.1).
    """
    e = core.multiply(q_est, core.conjugate(q_ref))
    ew, ez = np.abs(e[:, 0]), e[:, 3]
    total = 2.0 * np.arccos(np.minimum(ew, 1.0))
    with np.errstate(divide='ignore'):
        heading = 2.0 * np.arctan(np.abs(ez) / ew)
    inclination = 2.0 * np.arccos(np.minimum(np.sqrt(ew * ew + ez * ez), 1.0))
    return total, heading, inclination


def heading_offset(q_est, q_ref):
    """Return the constant heading offset (rad) of q_est against q_ref (least squares)."""
    e = core.multiply(q_est, core.conjugate(q_ref))
    sign = np.where(e[:, 0] < 0.0, -1.0, 1.0)
    psi = 2.0 * np.arctan2(sign * e[:, 3], sign * e[:, 0])       # twist about z, signed
    centre = math.atan2(np.sin(psi).mean(), np.cos(psi).mean())
    wrapped = np.angle(np.exp(1j * (psi - centre)))
    return centre + float(wrapped.mean())


def compare(est, ref, time_offset_s=0.0, max_gap_s=0.1, align_heading=False, align=(),
            max_offset=1.0, covariances=None):
    """
    Return the comparison of two attitude streams, each (stamps ns, quaternions).

    A dict: 'stamps' (M,) the compared estimate stamps, 'errors' {key: (M,) rad}, and the
    summary keys of the JSON (see ``summary``); with align, 'rates' (the rate norms
    before and after the time alignment, for the plot). covariances: {stamp: 3x3} of the
    estimates (read_covariances) for the NEES. AlignmentError (a BagError's message)
    where the data do not determine an alignment asked for.
    """
    unknown = sorted(set(align) - set(ALIGNMENTS))
    if unknown:
        raise BagError(f'--align takes {", ".join(ALIGNMENTS)} or all, got {unknown}')
    stamps, q = est
    ref_stamps, ref_q = ref
    est_s = stamps * 1e-9
    ref_s = ref_stamps * 1e-9 + time_offset_s
    out = {}
    rates = None
    try:
        if 'drift' in align:
            middle, drift_ppm, _ = calibration.clock_drift((ref_s, ref_q), (est_s, q),
                                                           max_offset)
            centre = (max(ref_s[0], est_s[0]) + min(ref_s[-1], est_s[-1])) / 2.0
            # offset(t) = middle + drift (t - centre), t on REF's clock
            before = ref_s
            ref_s = ref_s + middle + drift_ppm * 1e-6 * (ref_s - centre)
            out['time_offset_s'] = float(time_offset_s + middle)
            out['drift_ppm'] = float(drift_ppm)
            rates = (before, ref_s)
        elif 'time' in align:
            found = calibration.time_offset((ref_s, ref_q), (est_s, q), max_offset)
            before = ref_s
            ref_s = ref_s + found.offset_s
            out['time_offset_s'] = float(time_offset_s + found.offset_s)
            out['time_correlation'] = found.correlation
            rates = (before, ref_s)
    except calibration.AlignmentError as exc:
        raise BagError(f'--align time: {exc}') from None
    at = est_s
    inside = (at >= ref_s[0]) & (at <= ref_s[-1]) if len(ref_s) else np.zeros(len(at), bool)
    if len(ref_s) > 1:
        k = np.clip(np.searchsorted(ref_s, at, side='right') - 1, 0, len(ref_s) - 2)
        exact = ref_s[np.minimum(k, len(ref_s) - 1)] == at
        gap = ref_s[k + 1] - ref_s[k]
        inside &= exact | (gap <= max_gap_s)
    if not inside.any():
        raise BagError('no estimate stamp within the span of the reference (check '
                       '--time-offset and the topics)')
    stamps, q = stamps[inside], q[inside]
    q_ref = core.interpolate(ref_s, ref_q, at[inside])
    left = right = None
    if 'body' in align or 'base' in align:
        try:
            left, right = calibration.frame_rotations(q, q_ref, at[inside], 'body' in align,
                                                      'base' in align, align_heading)
        except calibration.AlignmentError as exc:
            raise BagError(f'--align: {exc}') from None
        q = core.multiply(core.multiply(left, q), right)
        out['body_rotation'] = right.tolist()
        out['base_rotation'] = left.tolist()
    offset = 0.0
    if align_heading and 'base' not in align:
        offset = heading_offset(q, q_ref)
        turn = core.from_axis_angle([0.0, 0.0, 1.0], -offset)
        q = core.multiply(turn, q)
        left = turn if left is None else core.multiply(turn, left)
    errs = dict(zip(KEYS, errors(q, q_ref)))
    out.update({'stamps': stamps, 'errors': errs, 'count': int(len(stamps))})
    out.setdefault('time_offset_s', float(time_offset_s))
    for key, e in errs.items():
        out[f'{key}_rmse_deg'] = math.degrees(math.sqrt(float(np.mean(e * e))))
        out[f'{key}_max_deg'] = math.degrees(float(e.max()))
    if align_heading and 'base' not in align:
        out['heading_offset_deg'] = math.degrees(offset)
    if covariances is not None:
        out.update(nees(stamps, q, q_ref, covariances, left, 2 if align_heading else 3))
    if rates is not None:
        out['rates'] = (calibration.rate_norms(est_s, est[1]),
                        calibration.rate_norms(rates[0], ref_q),
                        calibration.rate_norms(rates[1], ref_q))
    return out


def nees(stamps, q_est, q_ref, covariances, left=None, dof=3):
    """
    Return {'nees_mean', 'nees_dof', 'nees_within_95', 'nees_count'} of compared rows.

    e = the rotation vector of q_ref q_est* (base frame); P the estimate's covariance at
    its stamp, turned by the base alignment left (L P L^T); dof 2: e and P over x and y
    only (the inclination).
    """
    have = np.array([int(s) in covariances for s in stamps.tolist()])
    if not have.any():
        raise BagError('--nees: no compared stamp has a covariance (the estimate topic and '
                       'its attitude_imu must share their stamps)')
    p = np.array([covariances[int(s)] for s in stamps[have].tolist()])
    if left is not None:
        m = core.to_matrix(left)
        p = m @ p @ m.T
    e = calibration.rotation_vectors(q_est[have], q_ref[have])
    e = core.rotate(q_est[have], e, assume_unit=True)     # the body's vector, in the base
    axes = slice(0, dof)
    sub = p[:, axes, axes]
    try:
        solved = np.linalg.solve(sub, e[:, axes, None])[:, :, 0]
    except np.linalg.LinAlgError:
        raise BagError('--nees: a covariance is singular') from None
    values = (e[:, axes] * solved).sum(axis=1)
    if not (np.isfinite(values).all() and (values >= 0.0).all()):
        raise BagError('--nees: a covariance is not positive definite')
    return {'nees_mean': float(values.mean()), 'nees_dof': dof,
            'nees_within_95': float((values <= CHI2_95[dof]).mean()),
            'nees_count': int(len(values))}


def summary(result):
    """Return the JSON-ready summary of a comparison (no arrays)."""
    return {k: v for k, v in result.items() if k not in ('stamps', 'errors', 'rates')}


def lines(result):
    """Return the comparison as printable lines."""
    out = [f"compared {result['count']} attitudes"]
    if 'drift_ppm' in result:
        out.append(f"clock: EST = REF + {result['time_offset_s']:.6f} s (at the overlap's "
                   f"middle), drift {result['drift_ppm']:+.2f} ppm")
    elif 'time_correlation' in result:
        out.append(f"clock: EST = REF + {result['time_offset_s']:.6f} s (rate correlation "
                   f"{result['time_correlation']:.3f})")
    for key in ('body_rotation', 'base_rotation'):
        if key in result:
            q = np.array(result[key])
            angle = math.degrees(2.0 * math.atan2(float(np.linalg.norm(q[1:])), abs(q[0])))
            out.append(f'{key.replace("_", " ")} [w, x, y, z] '
                       f'{np.round(q, 6).tolist()} ({angle:.3f} deg)')
    if 'heading_offset_deg' in result:
        out.append(f"heading offset removed: {result['heading_offset_deg']:.4f} deg")
    for key in KEYS:
        out.append(f"{key:<12} RMSE {result[f'{key}_rmse_deg']:.4f} deg, "
                   f"max {result[f'{key}_max_deg']:.4f} deg")
    if 'nees_mean' in result:
        out.append(f"NEES mean {result['nees_mean']:.3f} ({result['nees_dof']} DoF), "
                   f"{result['nees_within_95']:.1%} within the chi-square 95 % bound")
    return out


def write_outputs(result, json_path=None, csv_path=None, plot_path=None, force=False):
    """Write the JSON summary, the per-stamp CSV and the plot that were asked for."""
    from .processing import output_file
    for path in (json_path, csv_path, plot_path):
        if path is not None and Path(path).exists() and not force:
            raise BagError(f'{path}: exists; not overwritten without --force')
    if json_path is not None:
        with output_file(json_path, 'JSON') as partial:
            partial.write_text(json.dumps(summary(result), indent=2, sort_keys=True) + '\n')
    if csv_path is not None:
        degrees = [np.degrees(result['errors'][k]).tolist() for k in KEYS]
        text = ['stamp_ns,total_deg,heading_deg,inclination_deg']
        text += [f'{stamp},' + ','.join(map(repr, row))
                 for stamp, *row in zip(result['stamps'].tolist(), *degrees)]
        with output_file(csv_path, 'CSV') as partial:
            partial.write_text('\n'.join(text) + '\n')
    if plot_path is not None:
        _plot(result, plot_path)


def _plot(result, path):
    matplotlib = reading.need('matplotlib')
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    t = (result['stamps'] - result['stamps'][0]) * 1e-9
    rates = result.get('rates')
    if rates is None:
        fig, ax = plt.subplots(figsize=(10, 4), constrained_layout=True)
    else:
        fig, (ax_rate, ax) = plt.subplots(2, 1, figsize=(10, 7), constrained_layout=True)
        t0 = result['stamps'][0] * 1e-9
        (te, re), (tb, rb), (ta, ra) = rates
        ax_rate.plot(te - t0, re, lw=0.8, label='EST |w|')
        ax_rate.plot(tb - t0, rb, lw=0.8, alpha=0.6, label='REF |w| before the time alignment')
        ax_rate.plot(ta - t0, ra, lw=0.8, ls='--', label='REF |w| after')
        ax_rate.set_ylabel('angular rate norm (rad/s)')
        ax_rate.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize='small')
        ax_rate.grid(alpha=0.3)
    for key in KEYS:
        ax.plot(t, np.degrees(result['errors'][key]), lw=0.8,
                label=f"{key} (RMSE {result[f'{key}_rmse_deg']:.2f} deg)")
    ax.set_xlabel('time since the first compared stamp (s)')
    ax.set_ylabel('error (deg)')
    ax.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0))
    ax.grid(alpha=0.3)
    from .processing import output_file
    try:
        with output_file(path, 'plot', suffix='.png') as partial:
            fig.savefig(partial, format='png', dpi=100)
    finally:
        plt.close(fig)
