"""
attitude_tool where writing fails or the run is stopped, and with large messages.

One line and exit code 2 / 130 / 143, no partial output, the input untouched; large
messages in bounded memory.

The full and the read-only filesystems are small tmpfs mounts made here (the suite runs
as root on these machines; each mount is removed by its fixture).
"""

import hashlib
from pathlib import Path
import random
import signal
import subprocess
import sys
import time

from bag_factory import matrix, quaternion, SEC, tumble_records, write_bag
from helpers import interrupt, ros_env, TOOL, tool
import numpy as np
import pytest
from quat_tools import core
from quat_tools.bag.reading import READ_BYTES


def digest(path):
    """Return a digest of every file of a bag folder (names and bytes)."""
    h = hashlib.sha256()
    for f in sorted(Path(path).rglob('*')):
        if f.is_file():
            h.update(f.name.encode() + f.read_bytes())
    return h.hexdigest()


def leftovers(folder):
    return sorted(p.name for p in Path(folder).iterdir() if '.partial-' in p.name)


@pytest.fixture
def mount(tmp_path):
    """Return a factory of small tmpfs mounts (size in MiB, read-only or not)."""
    made = []

    def make(name, size_mb=3, read_only=False):
        point = tmp_path / name
        point.mkdir()
        options = f"size={size_mb}m{',ro' if read_only else ''}"
        subprocess.run(['mount', '-t', 'tmpfs', '-o', options, 'tmpfs', str(point)],
                       check=True, capture_output=True, timeout=30)
        made.append(point)
        return point

    yield make
    for point in made:
        subprocess.run(['umount', str(point)], check=True, timeout=30)


@pytest.fixture(scope='module')
def big_bag(tmp_path_factory):
    """Return a bag of 60,000 orientations, whose outputs need about 15 MB."""
    rng = np.random.default_rng(15)
    q = core.from_axis_angle(rng.normal(size=(60000, 3)), rng.uniform(0, 3, 60000))
    records = [('/orientation', SEC + k * 1000, quaternion(x, SEC + k * 1000))
               for k, x in enumerate(q)]
    return write_bag(tmp_path_factory.mktemp('big') / 'in', records)


def one_error_line(run):
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('attitude_tool: error: '), run.stderr
    assert 'Traceback' not in run.stderr
    return lines[0]


def test_a_full_disk_is_one_line_and_leaves_nothing(mount, big_bag):
    full = mount('full', size_mb=3)
    before = digest(big_bag)
    line = one_error_line(tool('process', big_bag, full / 'out'))
    assert str(full / 'out') in line and 'cannot write the output bag' in line
    assert 'full' in line.lower()                            # the cause, as sqlite says it
    assert list(full.iterdir()) == [] and digest(big_bag) == before


def test_a_read_only_folder_is_one_line(mount, big_bag):
    frozen = mount('frozen', size_mb=1, read_only=True)
    line = one_error_line(tool('process', big_bag, frozen / 'out'))
    assert str(frozen / 'out') in line and 'Read-only file system' in line


def test_an_output_under_a_file_is_one_line(tmp_path, big_bag):
    (tmp_path / 'plain_file').write_text('not a folder')
    line = one_error_line(tool('process', big_bag, tmp_path / 'plain_file' / 'out'))
    assert 'cannot write the output bag' in line and 'Not a directory' in line
    assert (tmp_path / 'plain_file').read_text() == 'not a folder'


def test_the_output_may_not_be_the_input_lie_in_it_or_hold_it(tmp_path):
    records, _ = tumble_records(n=50, bad=False, jump=False)
    bag = write_bag(tmp_path / 'bags' / 'in', records)
    before = digest(bag)
    assert 'the output is the input' in one_error_line(tool('process', bag, bag, '--force'))
    assert 'inside the input bag' in one_error_line(tool('process', bag, bag / 'out'))
    assert 'would hold the input bag' in one_error_line(
        tool('process', bag, tmp_path / 'bags', '--force'))
    assert digest(bag) == before and leftovers(tmp_path / 'bags') == []


@pytest.fixture(scope='module')
def long_bag(tmp_path_factory):
    """Return a bag that takes a few seconds to process."""
    rng = np.random.default_rng(16)
    n = 400000
    q = core.from_axis_angle(rng.normal(size=(n, 3)), rng.uniform(0, 3, n))
    records = []
    for k in range(n):
        records.append(('/orientation', SEC + 2 * k, quaternion(q[k], SEC + 2 * k)))
    return write_bag(tmp_path_factory.mktemp('long') / 'in', records, storage='mcap')


@pytest.mark.parametrize('sig, code', [(signal.SIGINT, 130), (signal.SIGTERM, 143)] * 3)
def test_a_signal_during_process_removes_the_temporary_output(tmp_path, long_bag, sig, code):
    out = tmp_path / 'out'
    proc = subprocess.Popen([TOOL, 'process', str(long_bag), str(out), '--progress'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=ros_env(), cwd=tmp_path)
    # once it is processing (its temporary output exists), after a random while
    err = interrupt(proc, lambda: leftovers(tmp_path), sig,
                    random.Random(str(sig) + str(code)).uniform(0.0, 1.0))
    assert proc.returncode == code, err
    last = err.strip().splitlines()[-1]
    name = 'SIGINT' if sig == signal.SIGINT else 'SIGTERM'
    assert last == f'attitude_tool: interrupted ({name}); no output left behind'
    assert 'Traceback' not in err
    assert not out.exists() and leftovers(tmp_path) == []


def test_a_signal_at_start_up_is_the_same_one_line(tmp_path, long_bag):
    proc = subprocess.Popen([TOOL, 'process', str(long_bag), str(tmp_path / 'out')],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=ros_env())
    time.sleep(0.8)                              # the interpreter runs, imports not done
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode in (143, -signal.SIGTERM), err
    assert 'Traceback' not in err
    assert leftovers(tmp_path) == [] and not (tmp_path / 'out').exists()


def peak_rss(bag, out):
    """Run attitude_tool process in a child; return (exit code, its peak RSS in bytes, output)."""
    code = ('import resource, subprocess, sys; '
            f'r = subprocess.run([{TOOL!r}, "process", {str(bag)!r}, {str(out)!r}],'
            ' capture_output=True, text=True); '
            'print(r.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); '
            'print(r.stdout + r.stderr, file=sys.stderr)')
    run = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=600, env=ros_env())
    returncode, peak_kb = map(int, run.stdout.split())
    return returncode, peak_kb * 1024, run.stderr


def test_large_messages_are_processed_in_bounded_memory(tmp_path):
    # 240 matrices of 2**17 values (1 MiB each): refused as wrong_size from their length
    # fields and read in blocks of at most READ_BYTES, so the run's memory beyond that of
    # a run on a tiny bag stays within a few blocks, far below the bag's size
    big = np.zeros(2**17)
    records = [('/rotation_matrix', SEC + k, matrix(big, dims=((2**17, 1),)))
               for k in range(240)]
    records += [('/rotation_matrix', 2 * SEC + k, matrix(np.eye(3).ravel()))
                for k in range(10)]
    bag = write_bag(tmp_path / 'in', records)
    size = sum(f.stat().st_size for f in bag.iterdir())
    assert size > 240 * 2**20
    tiny = write_bag(tmp_path / 'tiny', records[-10:])
    code, base, _ = peak_rss(tiny, tmp_path / 'tiny_out')
    assert code == 0
    code, peak, output = peak_rss(bag, tmp_path / 'out')
    assert code == 0, output
    assert 'rotation_matrix: wrong_size 240' in output
    # measured here: about 5 READ_BYTES above the base (blocks in flight, the allocator)
    assert peak - base < min(8 * READ_BYTES, size / 2), (peak, base, size)


@pytest.mark.parametrize('blocked, args, extra', [
    ('rosbags', ['process', '{bag}', '{out}'], 'bags'),
    ('tqdm', ['process', '{bag}', '{out}', '--progress'], 'bags'),
    ('matplotlib', ['plot', '{bag}', '-o', '{out}.png'], 'bags'),
    ('rclpy', ['replay', '{bag}'], 'ros'),
])
def test_a_missing_optional_package_is_one_line_naming_its_extra(tmp_path, blocked, args,
                                                                 extra):
    records, _ = tumble_records(n=20, bad=False, jump=False)
    bag = write_bag(tmp_path / 'in', records)
    site = tmp_path / 'site'
    site.mkdir()
    # a machine without that package: importing it fails, as it would there
    (site / 'sitecustomize.py').write_text(
        'import importlib.abc, sys\n'
        'class Block(importlib.abc.MetaPathFinder):\n'
        '    def find_spec(self, name, path=None, target=None):\n'
        f'        if name.split(".")[0] == {blocked!r}:\n'
        '            raise ModuleNotFoundError(f"No module named {name!r}", name=name)\n'
        'sys.meta_path.insert(0, Block())\n')
    env = dict(ros_env(), PYTHONPATH=str(site))
    argv = [a.format(bag=bag, out=tmp_path / 'out') for a in args]
    run = subprocess.run([TOOL, *argv], capture_output=True, text=True, timeout=120, env=env)
    line = one_error_line(run)
    assert f'{blocked} is not installed' in line
    assert f"pip install 'quat_tools[{extra}]'" in line
    assert not (tmp_path / 'out').exists() and not (tmp_path / 'out.png').exists()


def test_a_figure_that_cannot_be_written_is_one_line(mount, tmp_path):
    records, _ = tumble_records(n=30, bad=False, jump=False)
    bag = write_bag(tmp_path / 'in', records)
    frozen = mount('frozen_png', size_mb=1, read_only=True)
    line = one_error_line(tool('plot', bag, '-o', frozen / 'attitude.png'))
    assert 'cannot write the figure' in line and 'Read-only file system' in line
    full = mount('full_png', size_mb=1)
    (full / 'filler').write_bytes(b'\0' * (2**20 - 4096))
    line = one_error_line(tool('plot', bag, '-o', full / 'attitude.png'))
    assert 'cannot write the figure' in line
    assert sorted(p.name for p in full.iterdir()) == ['filler']
