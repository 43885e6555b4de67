"""attitude_tool process on many bags: folders of bags, parallel workers, failures alone."""

import shutil
import signal
import subprocess
import time

from bag_factory import read_bag, SEC, tumble_records, vector, write_bag
from helpers import interrupt, ros_env, TOOL, tool
import numpy as np
import pytest
from quat_tools import core
from quat_tools.bag import many


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Make a folder with bag folders and a bare file, a bag, and bad bags; return the root."""
    root = tmp_path_factory.mktemp('many')
    folder = root / 'folder'
    folder.mkdir()
    records, _ = tumble_records(n=200)
    write_bag(folder / 'a', records)
    write_bag(folder / 'b', records[::2], storage='mcap')
    single = write_bag(root / 'c', records[1::2])
    shutil.copy(single / 'c.db3', folder / 'd.db3')
    (folder / 'notes.txt').write_text('not a bag')
    for name in ('e', 'f'):
        write_bag(root / 'bad' / name, [('/other', SEC, vector([1, 0, 0], SEC))],
                  types={'/other': 'geometry_msgs/msg/Vector3Stamped'})
    (root / 'empty').mkdir()
    (root / 'empty' / 'notes.txt').write_text('no bag here')
    return root


def same_bag(a, b):
    got, expected = read_bag(a), read_bag(b)
    assert sorted(got) == sorted(expected)
    for topic in expected:
        assert [t for t, _ in got[topic]] == [t for t, _ in expected[topic]]
        assert [repr(m) for _, m in got[topic]] == [repr(m) for _, m in expected[topic]]


def test_expand_and_plan(bags):
    found = many.expand([bags / 'folder', bags / 'c'])
    assert [p.name for p in found] == ['a', 'b', 'd.db3', 'c']
    pairs = many.plan(found, bags / 'out')
    assert [o.name for _, o in pairs] == ['a', 'b', 'd', 'c']
    with pytest.raises(many.BagError, match='would both be written to'):
        many.plan([bags / 'c', bags / 'folder' / 'd.db3', bags / 'c'], bags / 'out')
    with pytest.raises(many.BagError, match='without bags in it'):
        many.expand([bags / 'empty'])
    with pytest.raises(many.BagError, match='not a bag'):
        many.expand([bags / 'folder' / 'notes.txt'])
    assert many.expand([bags / 'bad' / 'e' / 'e.db3']) == [bags / 'bad' / 'e' / 'e.db3']


@pytest.mark.parametrize('jobs', [1, 2])
def test_every_bag_equals_its_single_run_and_one_bad_bag_fails_alone(tmp_path, bags, jobs):
    out = tmp_path / 'out'
    run = tool('process', bags / 'folder', bags / 'c', bags / 'bad' / 'e', out,
               '--jobs', jobs)
    assert run.returncode == 2, run.stderr
    assert 'Traceback' not in run.stderr
    lines = run.stdout.splitlines()
    assert len(lines) == 5                        # one per good bag, and the total
    for name in ('a', 'b', 'd.db3', 'c'):
        assert sum(f'{name}: read ' in line for line in lines) == 1, name
    assert lines[-1].startswith('total: 4 of 5 bags processed, read ')
    assert lines[-1].endswith('; 1 failed')
    (failure,) = run.stderr.splitlines()
    assert failure.startswith(f"{bags / 'bad' / 'e'}: failed: ")
    assert 'no message on any input topic' in failure
    assert sorted(p.name for p in out.iterdir()) == ['a', 'b', 'c', 'd']
    for name, source in (('a', bags / 'folder' / 'a'), ('c', bags / 'c'),
                         ('d', bags / 'folder' / 'd.db3')):
        single = tmp_path / f'single_{name}'
        assert tool('process', source, single).returncode == 0
        same_bag(out / name, single)
    # b keeps its storage
    assert any(f.suffix == '.mcap' for f in (out / 'b').iterdir())
    # totals add up
    reads = [int(line.split('read ')[1].split(',')[0]) for line in lines[:-1]]
    assert f'read {sum(reads)},' in lines[-1]


def test_all_good_is_exit_0_and_an_existing_output_is_kept_without_force(tmp_path, bags):
    out = tmp_path / 'out'
    first = tool('process', bags / 'c', bags / 'folder' / 'a', out)
    assert first.returncode == 0, first.stderr
    assert first.stdout.splitlines()[-1].startswith('total: 2 of 2 bags processed')
    again = tool('process', bags / 'c', bags / 'folder' / 'a', out)
    assert again.returncode == 2
    assert again.stderr.count('exists; not overwritten without --force') == 2
    assert tool('process', bags / 'c', bags / 'folder' / 'a', out, '--force').returncode == 0


def test_no_output_folder_when_no_bag_succeeded(tmp_path, bags):
    out = tmp_path / 'out'
    run = tool('process', bags / 'bad', out)
    assert run.returncode == 2 and not out.exists()
    assert run.stdout.splitlines()[-1] == \
        'total: 0 of 2 bags processed, read 0, wrote 0, rejected 0 messages; 2 failed'


def test_bad_arguments_are_one_line(tmp_path, bags):
    for args in ([bags / 'c'], [bags / 'folder', bags / 'c' / 'metadata.yaml'],
                 [bags / 'c', bags / 'c', tmp_path / 'o'], [bags / 'nope', tmp_path / 'o']):
        run = tool('process', *args)
        assert run.returncode == 2 and run.stderr.count('\n') == 1, (args, run.stderr)
        assert 'Traceback' not in run.stderr
    assert tool('process', bags / 'c', tmp_path / 'o', '--jobs', '0').returncode == 2


@pytest.fixture(scope='module')
def long_bags(tmp_path_factory):
    root = tmp_path_factory.mktemp('long_many')
    rng = np.random.default_rng(3)
    n = 300000
    q = core.from_axis_angle(rng.normal(size=(n, 3)), rng.uniform(0, 3, n))
    from bag_factory import quaternion
    write_bag(root / 'x', [('/orientation', SEC + 2 * k, quaternion(q[k], SEC + 2 * k))
                           for k in range(n)], storage='mcap')
    shutil.copytree(root / 'x', root / 'y')
    return root


@pytest.mark.parametrize('sig, code', [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_stops_every_worker_and_leaves_no_partial_output(
        tmp_path, long_bags, sig, code):
    out = tmp_path / 'out'
    proc = subprocess.Popen([TOOL, 'process', str(long_bags), str(out), '--jobs', '2'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=ros_env(), start_new_session=True)
    # to the main process only: it must stop its workers itself
    err = interrupt(proc, lambda: out.exists() and any(out.iterdir()), sig, 0.3)
    assert proc.returncode == code, err
    assert 'Traceback' not in err
    name = 'SIGINT' if sig == signal.SIGINT else 'SIGTERM'
    assert err.strip().splitlines()[-1] == (
        f'attitude_tool: interrupted ({name}); the bags finished so far are kept, no '
        'partial output left')
    time.sleep(0.5)                          # a worker left running would still write
    left = sorted(p.name for p in out.iterdir()) if out.exists() else []
    assert all(not name.startswith('.') for name in left), left
    assert set(left) <= {'x', 'y'}
    # the process group holds no worker any more
    assert subprocess.run(['pgrep', '-g', str(proc.pid)], capture_output=True).stdout == b''
