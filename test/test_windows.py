"""--start / --end: a window of a run is the full run's output restricted to it."""

from bag_factory import raw_bag, tumble_records, write_bag
from helpers import tool
import pytest
from rosbags.rosbag2 import Reader

MS = 10**6
SEC = 10**9


def secs(ns):
    """Return ns as exact decimal seconds."""
    return f'{ns // SEC}.{ns % SEC:09d}'


def restricted(full, lo, hi):
    return {topic: [(t, raw) for t, raw in rows if lo <= t <= hi]
            for topic, rows in full.items()}


@pytest.fixture(scope='module', params=['sqlite3', 'mcap'])
def bag(tmp_path_factory, request):
    tmp = tmp_path_factory.mktemp('window')
    records, _ = tumble_records(n=400)                   # bad messages and a time jump
    return write_bag(tmp / 'bag', records, request.param), min(t for _, t, _ in records)


def test_process_in_a_window_is_the_full_run_restricted_to_it(tmp_path, bag):
    path, first = bag
    params = ['-p', 'publish_tf:=true', '-p', 'publish_imu:=true']
    assert tool('process', path, tmp_path / 'full', *params).returncode == 0
    full = raw_bag(tmp_path / 'full')
    times = sorted({t for rows in full.values() for t, _ in rows})
    # bounds exactly at outputs' bag times: both inclusive; relative and absolute forms
    lo, hi = times[len(times) // 4], times[3 * len(times) // 4]
    for start, end in (('+' + secs(lo - first), secs(hi)), (secs(lo), '+' + secs(hi - first))):
        out = tmp_path / f'win_{start}'
        run = tool('process', path, out, *params, '--start', start, '--end', end)
        assert run.returncode == 0, run.stderr
        got, want = raw_bag(out), restricted(full, lo, hi)
        assert {k: v for k, v in got.items() if v} == {k: v for k, v in want.items() if v}
        assert got['/attitude'][0][0] == lo and got['/attitude'][-1][0] == hi
    # only a start, only an end
    run = tool('process', path, tmp_path / 'tail', '--start', '+' + secs(lo - first))
    assert run.returncode == 0
    assert raw_bag(tmp_path / 'tail')['/attitude'] == restricted(
        raw_bag(tmp_path / 'full'), lo, times[-1])['/attitude']


def test_export_and_resample_in_a_window(tmp_path, bag):
    path, first = bag
    assert tool('process', path, tmp_path / 'full').returncode == 0
    attitude = raw_bag(tmp_path / 'full')['/attitude']
    lo, hi = attitude[50][0], attitude[250][0]
    window = ['--start', secs(lo), '--end', secs(hi)]
    for fmt in ('csv', 'tum'):
        assert tool('export', path, '-o', tmp_path / f'full.{fmt}', '--format',
                    fmt).returncode == 0
        run = tool('export', path, '-o', tmp_path / f'win.{fmt}', '--format', fmt, *window)
        assert run.returncode == 0, run.stderr
        full_rows = (tmp_path / f'full.{fmt}').read_text().splitlines()
        win_rows = (tmp_path / f'win.{fmt}').read_text().splitlines()
        keep = [k for k, (t, _) in enumerate(attitude) if lo <= t <= hi]
        assert win_rows == [full_rows[0]] + [full_rows[1 + k] for k in keep]
    assert tool('resample', path, tmp_path / 'rfull', '--rate', '50').returncode == 0
    run = tool('resample', path, tmp_path / 'rwin', '--rate', '50', *window)
    assert run.returncode == 0, run.stderr
    full = raw_bag(tmp_path / 'rfull')
    assert raw_bag(tmp_path / 'rwin') == restricted(full, lo, hi)


def test_a_window_outside_the_bag_or_a_bad_time_is_one_line(tmp_path, bag):
    path, first = bag
    for window in (['--start', '+1000'], ['--end', '1.5'], ['--start', '+2', '--end', '+1'],
                   ['--start', 'soon'], ['--end', 'nan']):
        for command in (['process', path, tmp_path / 'out'],
                        ['export', path, '-o', tmp_path / 'out.csv'],
                        ['resample', path, tmp_path / 'out', '--rate', '10']):
            run = tool(*command, *window)
            assert run.returncode == 2, (command, window, run.stderr)
            assert run.stderr.count('\n') == 1 and 'Traceback' not in run.stderr
            assert not (tmp_path / 'out').exists() and not (tmp_path / 'out.csv').exists()
    run = tool('process', path, tmp_path / 'out', '--start', '+1000')
    assert 'outside the bag' in run.stderr


def test_many_bags_take_the_window_each(tmp_path, bag):
    path, first = bag
    assert tool('process', path, tmp_path / 'full').returncode == 0
    full = raw_bag(tmp_path / 'full')
    import shutil
    (tmp_path / 'in').mkdir()
    for name in ('a', 'b'):
        shutil.copytree(path, tmp_path / 'in' / name)
    run = tool('process', tmp_path / 'in', tmp_path / 'outs', '--start', '+0.5', '--end',
               '+2.5', '--jobs', '2')
    assert run.returncode == 0, run.stderr
    want = {k: v for k, v in restricted(full, first + SEC // 2, first + 5 * SEC // 2).items()
            if v}
    for name in ('a', 'b'):
        got = raw_bag(tmp_path / 'outs' / name)
        assert {k: v for k, v in got.items() if v} == want


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_keep_inputs_copies_every_input_message_unchanged(tmp_path, storage):
    # topic, type, count, bag times and bytes, read back by rosbags and by the mcap reader
    records, _ = tumble_records(n=300)                   # bad messages included
    path = write_bag(tmp_path / 'bag', records, storage)
    run = tool('process', path, tmp_path / 'out', '--keep-inputs', '-p', 'publish_tf:=true')
    assert run.returncode == 0, run.stderr
    # and in a window: the inputs and outputs of the window, from the bag's start
    first = min(t for _, t, _ in records)
    run = tool('process', path, tmp_path / 'win', '--keep-inputs', '-p', 'publish_tf:=true',
               '--start', '+1', '--end', '+2')
    assert run.returncode == 0, run.stderr
    windowed = raw_bag(tmp_path / 'win')
    recorded, got = raw_bag(path), raw_bag(tmp_path / 'out')
    for topic, rows in recorded.items():
        assert got[topic] == rows, topic
    with Reader(path) as a, Reader(tmp_path / 'out') as b:
        types_in = {c.topic: c.msgtype for c in a.connections}
        types_out = {c.topic: c.msgtype for c in b.connections}
    assert {t: types_out[t] for t in types_in} == types_in
    assert assert_outputs_unchanged(tmp_path, path, got)
    want = {k: v for k, v in restricted(got, first + SEC, first + 2 * SEC).items() if v}
    assert {k: v for k, v in windowed.items() if v} == want
    if storage == 'mcap':
        from mcap.reader import make_reader
        files = sorted((tmp_path / 'out').glob('*.mcap'))
        seen = {}
        for f in files:
            with open(f, 'rb') as stream:
                for _, channel, message in make_reader(stream).iter_messages(
                        log_time_order=False):
                    seen.setdefault(channel.topic, []).append((message.log_time,
                                                               bytes(message.data)))
        for topic, rows in recorded.items():
            assert sorted(seen[topic]) == sorted(rows), topic


def assert_outputs_unchanged(tmp_path, path, got):
    """Return whether the outputs beside the kept inputs are those of a run without them."""
    assert tool('process', path, tmp_path / 'plain', '-p', 'publish_tf:=true').returncode == 0
    plain = raw_bag(tmp_path / 'plain')
    return all(got[topic] == rows for topic, rows in plain.items())


def test_plot_and_compare_in_a_window(tmp_path, bag):
    # plot: the stream it draws restricted by bag time; compare: only the estimates of
    # EST_BAG's window are compared
    import json
    from quat_tools.bag import compare, plot, processing
    from quat_tools.parameters import Settings
    path, first = bag
    lo, hi = first + SEC, first + 2 * SEC
    full = plot.plot(path, tmp_path / 'full.png', Settings())
    window = processing.Window('+1', '+2')
    part = plot.plot(path, tmp_path / 'part.png', Settings(), window=window)
    keep = (full['bag_ns'] >= lo) & (full['bag_ns'] <= hi)
    assert 0 < keep.sum() < len(keep)
    for key in ('stamps_ns', 'attitude', 'rpy', 'bag_ns'):
        assert (part[key] == full[key][keep]).all(), key
    run = tool('plot', path, '-o', tmp_path / 'cli.png', '--start', '+1', '--end', '+2')
    assert run.returncode == 0, run.stderr
    assert tool('process', path, tmp_path / 'est').returncode == 0
    est_all = compare.read_attitudes(tmp_path / 'est', '/attitude')
    est = compare.read_attitudes(tmp_path / 'est', '/attitude',
                                 window=processing.Window('+1', '+2'))
    assert 0 < len(est[0]) < len(est_all[0])
    raw = raw_bag(tmp_path / 'est')['/attitude']
    assert len(est[0]) == sum(lo <= t <= hi for t, _ in raw)
    run = tool('compare', tmp_path / 'est', tmp_path / 'est', '--start', '+1', '--end', '+2',
               '--json', tmp_path / 'e.json', '--max-gap', '10')
    assert run.returncode == 0, run.stderr
    assert json.loads((tmp_path / 'e.json').read_text())['count'] == len(est[0])
    run = tool('compare', tmp_path / 'est', tmp_path / 'est', '--start', '+100')
    assert run.returncode == 2 and 'outside the bag' in run.stderr


def storage_order(path):
    """Return [(topic, bag_ns)] of a bag in the order its storage file holds the messages."""
    import sqlite3
    for db in sorted(path.glob('*.db3')):       # one file: the output bags are not split
        with sqlite3.connect(db) as con:
            return con.execute('SELECT topics.name, messages.timestamp FROM messages JOIN '
                               'topics ON topics.id = messages.topic_id ORDER BY messages.id'
                               ).fetchall()
    from mcap.reader import make_reader
    out = []
    for f in sorted(path.glob('*.mcap')):
        with open(f, 'rb') as stream:
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
                out.append((channel.topic, message.log_time))
    return out


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_keep_inputs_stores_each_input_before_the_outputs_it_gave(tmp_path, storage):
    # the documented order, as a reader that keeps the file's order sees it: every output
    # after the input of its bag time (each output shares its input's bag time)
    records, _ = tumble_records(n=200)
    path = write_bag(tmp_path / 'bag', records, storage)
    run = tool('process', path, tmp_path / 'out', '--keep-inputs', '-p', 'publish_tf:=true')
    assert run.returncode == 0, run.stderr
    inputs = {topic for topic, _, _ in records}
    order = storage_order(tmp_path / 'out')
    seen = set()
    outputs = 0
    for topic, t in order:
        if topic in inputs:
            seen.add(t)
        else:
            outputs += 1
            assert t in seen, (topic, t)          # its input came first
    assert outputs > 400
