"""A figure of a bag: recorded quaternions (sign flips and all) against the continuous stream."""

import os
from pathlib import Path

import numpy as np

from .processing import attitude_stream
from .reading import BagError, need, reason

COMPONENTS = ('w', 'x', 'y', 'z')
COLOURS = ('tab:blue', 'tab:orange', 'tab:green', 'tab:red')


def plot(in_path, out_png, settings, *, topics=None, title=None):
    """
    Write a PNG: input quaternion components, the continuous output, continuous RPY.

    settings: quat_tools.parameters.Settings. Returns the stream dict of
    ``processing.attitude_stream``.
    """
    matplotlib = need('matplotlib')
    matplotlib.use('Agg')
    from matplotlib import pyplot as plt

    data = attitude_stream(in_path, settings, topics)
    fig, axes = plt.subplots(3, 1, figsize=(11, 10), sharex=True, constrained_layout=True)
    ax_in, ax_out, ax_rpy = axes
    fig.suptitle(title or f'attitude of {in_path}')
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
    for i, (name, colour) in enumerate(zip(COMPONENTS, COLOURS)):
        ax_out.plot(data['times_s'], data['attitude'][:, i], color=colour, lw=1.2,
                    label=name)
    ax_out.set_title('attitude_node output: one sign-continuous stream')
    for ax in (ax_in, ax_out):
        ax.set_ylabel('quaternion component (1)')
        ax.set_ylim(-1.1, 1.1)
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(loc='upper right', fontsize='small', ncols=4)
    rpy = np.degrees(data['rpy'])
    for i, name in enumerate(('roll', 'pitch', 'yaw')):
        ax_rpy.plot(data['times_s'], rpy[:, i], lw=1.2, label=name)
    ax_rpy.set_title('continuous multi-turn roll, pitch, yaw (not folded into +-180 deg)')
    ax_rpy.set_ylabel('angle (deg)')
    ax_rpy.set_xlabel('bag time since start (s)')
    ax_rpy.grid(alpha=0.3)
    if ax_rpy.lines:
        ax_rpy.legend(loc='upper left', fontsize='small')
    out = Path(out_png)
    partial = out.with_name(f'.{out.name}.partial-{os.getpid()}.png')
    try:
        fig.savefig(partial, dpi=100)
        partial.replace(out)
    except OSError as exc:
        raise BagError(f'{out}: cannot write the figure ({reason(exc)})') from None
    finally:
        plt.close(fig)
        if partial.exists():
            partial.unlink()
    return data
