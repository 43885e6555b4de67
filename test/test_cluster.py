"""
process --scheduler: many bags as tasks on a real dask.distributed cluster on loopback.

A ``dask scheduler`` and two ``dask worker`` processes started here (loopback only, no
dashboard) and stopped here by pid; the bags go through the real console script.
"""

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from bag_factory import raw_bag, tumble_records, write_bag
from helpers import BIN, tool, without
import pytest

DASK = str(Path(sys.executable).parent / 'dask')


class Cluster:
    """A scheduler and its workers as processes of this test, stopped by pid."""

    def __init__(self, tmp, workers=2, preload=()):
        self.file = tmp / 'scheduler.json'
        env = dict(os.environ, DASK_DISTRIBUTED__WORKER__DAEMON='False')
        common = ['--no-dashboard']
        self.scheduler = subprocess.Popen(
            [DASK, 'scheduler', '--host', '127.0.0.1', '--port', '0', '--scheduler-file',
             str(self.file), *common], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            env=env)
        self.workers = []
        deadline = time.monotonic() + 60
        while not self.file.exists():
            assert time.monotonic() < deadline, 'the dask scheduler did not start'
            time.sleep(0.1)
        time.sleep(0.2)
        self.address = json.loads(self.file.read_text())['address']
        for _ in range(workers):
            self.workers.append(subprocess.Popen(
                [DASK, 'worker', '--scheduler-file', str(self.file), '--nthreads', '1',
                 '--no-nanny', '--host', '127.0.0.1', *common,
                 *(arg for path in preload for arg in ('--preload', str(path)))],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env))
        from distributed import Client
        with Client(self.address, timeout=30) as client:
            client.wait_for_workers(workers, timeout=60)

    def stop(self):
        for proc in self.workers + [self.scheduler]:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.workers + [self.scheduler]:
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path)
    yield c
    c.stop()


def bags(folder, count=6, n=300):
    folder.mkdir()
    for k in range(count):
        records, _ = tumble_records(seed=k, n=n)
        write_bag(folder / f'bag{k}', records, 'mcap' if k % 2 else 'sqlite3')
    return folder


def test_bags_on_a_cluster_are_the_local_run_bit_for_bit(tmp_path, cluster):
    folder = bags(tmp_path / 'in')
    (folder / 'broken').mkdir()
    (folder / 'broken' / 'metadata.yaml').write_text('not: [a bag')   # a bad bag among them
    local = tool('process', folder, tmp_path / 'local', '--jobs', '2')
    assert local.returncode == 2
    run = tool('process', folder, tmp_path / 'cluster', '--scheduler', cluster.address)
    assert run.returncode == 2, run.stderr                # the bad bag failed
    assert 'Traceback' not in run.stderr
    assert run.stderr.count('\n') == 1 and 'broken: failed:' in run.stderr
    lines = [line for line in run.stdout.splitlines() if ' -> ' in line]
    assert len(lines) == 6 and all('(worker tcp://127.0.0.1:' in line for line in lines)
    assert len({line.rsplit('(worker ', 1)[1] for line in lines}) == 2     # both worked
    for k in range(6):
        assert raw_bag(tmp_path / 'cluster' / f'bag{k}') == raw_bag(
            tmp_path / 'local' / f'bag{k}')
    assert not (tmp_path / 'cluster' / 'broken').exists()


def test_a_worker_killed_during_the_run_loses_no_bag(tmp_path, cluster):
    folder = bags(tmp_path / 'in', count=6, n=3000)
    proc = subprocess.Popen([str(BIN / 'attitude_tool'), 'process', str(folder),
                             str(tmp_path / 'out'), '--scheduler', cluster.address],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = proc.stdout.readline()                    # one bag done, five still to go
    assert ' -> ' in first, first
    cluster.workers[0].kill()                         # SIGKILL, by pid: mid-run
    out, err = proc.communicate(timeout=300)
    done = [line for line in (first + out).splitlines() if ' -> ' in line]
    failed = [line for line in err.splitlines() if ': failed:' in line]
    assert len(done) + len(failed) == 6, (out, err)    # every bag accounted for
    assert proc.returncode == (2 if failed else 0)
    assert 'Traceback' not in err
    for line in done:
        name = line.split(' -> ')[1].split(' ')[0]
        assert raw_bag(name)                           # a whole bag, readable


def test_a_task_that_raises_runs_again_and_its_bag_is_not_lost(tmp_path, monkeypatch):
    # every bag's first attempt raises out of the task (a worker preload, flaky_worker.py):
    # the scheduler runs it again (RETRIES), and the bag is processed as alone
    markers = tmp_path / 'markers'
    markers.mkdir()
    monkeypatch.setenv('QUAT_TOOLS_FLAKY_DIR', str(markers))
    flaky = Cluster(tmp_path, preload=[Path(__file__).parent / 'flaky_worker.py'])
    try:
        folder = bags(tmp_path / 'in', count=3)
        run = tool('process', folder, tmp_path / 'out', '--scheduler', flaky.address)
    finally:
        flaky.stop()
    assert run.returncode == 0, run.stderr
    assert sorted(p.name for p in markers.iterdir()) == [f'bag{k}.tried' for k in range(3)]
    local = tool('process', folder, tmp_path / 'local')
    assert local.returncode == 0
    for k in range(3):
        assert raw_bag(tmp_path / 'out' / f'bag{k}') == raw_bag(tmp_path / 'local' / f'bag{k}')


def test_an_unreachable_scheduler_or_no_dask_is_one_line(tmp_path):
    folder = bags(tmp_path / 'in', count=2)
    run = tool('process', folder, tmp_path / 'out', '--scheduler', 'tcp://127.0.0.1:9')
    assert run.returncode == 2
    assert run.stderr.count('\n') == 1 and 'tcp://127.0.0.1:9' in run.stderr, run.stderr
    assert not (tmp_path / 'out').exists()
    run = tool('process', folder, tmp_path / 'out', '--scheduler', 'notanaddress')
    assert run.returncode == 2 and run.stderr.count('\n') == 1, run.stderr
    assert "'notanaddress'" in run.stderr and not (tmp_path / 'out').exists()
    (tmp_path / 'block').mkdir()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [without(tmp_path / 'block', 'distributed')]
        + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    run = subprocess.run([str(BIN / 'attitude_tool'), 'process', str(folder),
                          str(tmp_path / 'out'), '--scheduler', 'tcp://127.0.0.1:9'],
                         capture_output=True, text=True, timeout=120, env=env)
    assert run.returncode == 2 and run.stderr.count('\n') == 1, run.stderr
    assert "pip install 'quat_tools[cluster]'" in run.stderr
    assert not (tmp_path / 'out').exists()


def test_ctrl_c_cancels_the_tasks_and_leaves_no_partial_output(tmp_path, cluster):
    folder = bags(tmp_path / 'in', count=8, n=3000)
    out = tmp_path / 'out'
    proc = subprocess.Popen([str(BIN / 'attitude_tool'), 'process', str(folder), str(out),
                             '--scheduler', cluster.address],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = proc.stdout.readline()
    assert ' -> ' in first, first
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.count('\n') == 1 and 'interrupted' in err and 'Traceback' not in err
    # the tasks not started are cancelled; one already running on a worker ends there:
    # whatever is in the folder once the workers are idle is a whole bag, nothing partial
    from distributed import Client
    with Client(cluster.address, timeout=30) as client:
        deadline = time.monotonic() + 120
        while any(client.processing().values()):
            assert time.monotonic() < deadline, 'the workers did not become idle'
            time.sleep(0.2)
    left = sorted(p.name for p in out.iterdir()) if out.exists() else []
    assert not [name for name in left if 'partial' in name], left
    assert len(left) < 8                              # some were cancelled
    for name in left:
        assert raw_bag(out / name)['/attitude']
