"""The plot: dropouts shown as gaps, legends beside the traces, never over them."""

from bag_factory import quaternion, SEC, write_bag
import numpy as np
import pytest
from quat_tools import core
from quat_tools.bag import plot
from quat_tools.bag.processing import attitude_stream
from quat_tools.parameters import Settings


def test_with_gaps_breaks_the_line_only_beyond_the_limit():
    t = np.arange(10) * 0.01
    y = np.arange(10.0)
    # a step of exactly GAP_PERIODS periods is no gap; a step just above it is one
    at_limit = t.copy()
    at_limit[6:] += plot.GAP_PERIODS * 0.01 - 0.01
    assert len(plot.with_gaps(at_limit, y)[0]) == 10
    beyond = t.copy()
    beyond[6:] += plot.GAP_PERIODS * 0.01 - 0.01 + 1e-9
    t2, y2 = plot.with_gaps(beyond, y)
    assert len(t2) == 11 and np.isnan(y2[6]).all() and not np.isnan(np.delete(y2, 6)).any()
    assert beyond[5] < t2[6] < beyond[6]
    np.testing.assert_array_equal(np.delete(t2, 6), beyond)
    # several gaps, several columns
    t3 = np.r_[0:1:0.01, 3:4:0.01, 9:10:0.01]
    _, y3 = plot.with_gaps(t3, np.ones((len(t3), 3)))
    assert np.isnan(y3).all(axis=1).sum() == 2
    # too short to know a period: unchanged
    assert len(plot.with_gaps([0.0, 5.0], [1.0, 2.0])[0]) == 2


@pytest.fixture
def dropout_data(tmp_path):
    qs = core.from_axis_angle([0.0, 0.0, 1.0], 0.05 * np.arange(200))
    times = np.r_[np.arange(100), np.arange(100) + 400] * 10**7       # a 3 s dropout
    records = [('/orientation', SEC + int(t), quaternion(q, SEC + int(t)))
               for q, t in zip(qs, times)]
    return attitude_stream(write_bag(tmp_path / 'bag', records), Settings())


def test_the_figure_shows_the_dropout_and_keeps_legends_off_the_traces(dropout_data):
    fig = plot.figure(dropout_data, 'dropout')
    try:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        ax_in, ax_out, ax_rpy = fig.axes[:3]
        for ax in (ax_out, ax_rpy):
            for line in ax.lines:
                y = line.get_ydata()
                assert np.isnan(y).sum() == 1          # the dropout, and only it
        for ax in (ax_in, ax_out, ax_rpy):
            legend = ax.get_legend()
            assert legend is not None
            box = legend.get_window_extent(renderer)
            assert box.x0 >= ax.get_window_extent(renderer).x1    # beside the axes
            assert box.x1 <= fig.bbox.x1                          # and inside the figure
    finally:
        from matplotlib import pyplot as plt
        plt.close(fig)
