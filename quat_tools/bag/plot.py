"""A figure of a bag: recorded quaternions (sign flips and all) against the continuous stream."""

import numpy as np

from .processing import attitude_stream, in_window, output_file
from .reading import need

COMPONENTS = ('w', 'x', 'y', 'z')
COLOURS = ('tab:blue', 'tab:orange', 'tab:green', 'tab:red')
# A step in time longer than GAP_PERIODS times the median sample period (and than
# GAP_MIN_S) is a dropout: the traces break there instead of drawing a line across it.
GAP_PERIODS = 5.0
GAP_MIN_S = 1e-3


def with_gaps(t, y):
    """
    Return (t, y) with a NaN row inserted in every dropout, so that a line breaks there.

    t (n,) seconds, y (n, k). A dropout is a step of t longer than GAP_PERIODS median
    periods and than GAP_MIN_S.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    y = y.reshape(len(t), -1) if y.size else y.reshape(len(t), y.shape[-1] if y.ndim else 0)
    if len(t) < 3:
        return t, y
    dt = np.diff(t)
    limit = max(GAP_PERIODS * float(np.median(dt)), GAP_MIN_S)
    gaps = np.flatnonzero(dt > limit) + 1
    if not len(gaps):
        return t, y
    t = np.insert(t, gaps, (t[gaps - 1] + t[gaps]) / 2)
    y = np.insert(y, gaps, np.nan, axis=0)
    return t, y


def _legend(ax, **kw):
    """Put the legend beside the axes, where it hides no trace."""
    if ax.lines:
        ax.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                  fontsize='small', **kw)


def plot(in_path, out_png, settings, *, topics=None, title=None, window=None):
    """
    Write a PNG: input quaternion components, the continuous output, continuous RPY.

    settings: quat_tools.parameters.Settings. Returns the stream dict of
    ``processing.attitude_stream`` (with a window, processing.Window: restricted to it).
    """
    need('matplotlib')
    data = attitude_stream(in_path, settings, topics, window)
    if window is not None and not window.whole:
        total = len(data['times_s'])
        data = in_window(data, window)
        window.require(in_path, len(data['times_s']), total)
    fig = figure(data, title or f'attitude of {in_path}')
    from matplotlib import pyplot as plt
    try:
        with output_file(out_png, 'figure', suffix='.png') as partial:
            fig.savefig(partial, dpi=100)
    finally:
        plt.close(fig)
    return data


def figure(data, title):
    """Return the matplotlib figure of an attitude_stream dict (the caller closes it)."""
    matplotlib = need('matplotlib')
    matplotlib.use('Agg')
    from matplotlib import pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(11, 10), sharex=True, constrained_layout=True)
    ax_in, ax_out, ax_rpy = axes
    fig.suptitle(title)
    recorded = False
    for topic, (t, q) in data['inputs'].items():
        for i, (name, colour) in enumerate(zip(COMPONENTS, COLOURS)):
            ax_in.plot(t, q[:, i], '.', ms=3, color=colour, label=f'{name} ({topic})')
        recorded = recorded or len(t) > 0
    ax_in.set_title('absolute attitude as recorded (orientation, imu): q and -q mixed, '
                    'sign flips visible')
    if not recorded:
        ax_in.text(0.5, 0.5, 'no absolute attitude in this bag', ha='center', va='center',
                   transform=ax_in.transAxes)
    t, q = with_gaps(data['times_s'], data['attitude'])
    for i, (name, colour) in enumerate(zip(COMPONENTS, COLOURS)):
        ax_out.plot(t, q[:, i], color=colour, lw=1.2, label=name)
    ax_out.set_title('attitude_node output: one sign-continuous stream')
    for ax in (ax_in, ax_out):
        ax.set_ylabel('quaternion component (1)')
        ax.set_ylim(-1.1, 1.1)
        ax.grid(alpha=0.3)
        _legend(ax)
    t, rpy = with_gaps(data['times_s'], np.degrees(data['rpy']))
    for i, name in enumerate(('roll', 'pitch', 'yaw')):
        ax_rpy.plot(t, rpy[:, i], lw=1.2, label=name)
    ax_rpy.set_title('continuous multi-turn roll, pitch, yaw (not folded into +-180 deg)')
    ax_rpy.set_ylabel('angle (deg)')
    ax_rpy.set_xlabel('bag time since start (s)')
    ax_rpy.grid(alpha=0.3)
    _legend(ax_rpy)
    return fig
