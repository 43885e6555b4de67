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
"""

import json
import math
from pathlib import Path

import numpy as np

from . import reading
from .reading import BagError
from .. import core
from ..inputs import Ignored, INPUTS, orientation_type_of
from ..parameters import Settings

KEYS = ('total', 'heading', 'inclination')


def read_attitudes(path, topic, frames=('world', 'base_link'), window=None):
    """
    Return (stamps ns (N,), quaternions (N, 4)) of an attitude topic of a bag, by stamp.

    window (processing.Window): only the messages whose bag time is in it.
    """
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
    stamps = np.array(stamps, dtype=np.int64)
    qs = np.array(qs, dtype=np.float64)
    good = np.isfinite(qs).all(axis=1) & (np.abs(qs).sum(axis=1) > 0.0)
    order = np.argsort(stamps[good], kind='stable')
    return stamps[good][order], core.normalize(qs[good][order])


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


def compare(est, ref, time_offset_s=0.0, max_gap_s=0.1, align_heading=False):
    """
    Return the comparison of two attitude streams, each (stamps ns, quaternions).

    A dict: 'stamps' (M,) the compared estimate stamps, 'errors' {key: (M,) rad}, and the
    summary keys of the JSON (see ``summary``).
    """
    stamps, q = est
    ref_stamps, ref_q = ref
    ref_s = ref_stamps * 1e-9 + time_offset_s
    at = stamps * 1e-9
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
    offset = 0.0
    if align_heading:
        offset = heading_offset(q, q_ref)
        q = core.multiply(core.from_axis_angle([0.0, 0.0, 1.0], -offset), q)
    errs = dict(zip(KEYS, errors(q, q_ref)))
    out = {'stamps': stamps, 'errors': errs, 'count': int(len(stamps)),
           'time_offset_s': float(time_offset_s)}
    for key, e in errs.items():
        out[f'{key}_rmse_deg'] = math.degrees(math.sqrt(float(np.mean(e * e))))
        out[f'{key}_max_deg'] = math.degrees(float(e.max()))
    if align_heading:
        out['heading_offset_deg'] = math.degrees(offset)
    return out


def summary(result):
    """Return the JSON-ready summary of a comparison (no arrays)."""
    return {k: v for k, v in result.items() if k not in ('stamps', 'errors')}


def lines(result):
    """Return the comparison as printable lines."""
    out = [f"compared {result['count']} attitudes"]
    if 'heading_offset_deg' in result:
        out.append(f"heading offset removed: {result['heading_offset_deg']:.4f} deg")
    for key in KEYS:
        out.append(f"{key:<12} RMSE {result[f'{key}_rmse_deg']:.4f} deg, "
                   f"max {result[f'{key}_max_deg']:.4f} deg")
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
    fig, ax = plt.subplots(figsize=(10, 4), constrained_layout=True)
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
