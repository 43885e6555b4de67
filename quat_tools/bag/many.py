"""
``attitude_tool process`` on many recordings at once, in parallel worker processes.

The inputs are bags (a folder with metadata.yaml, or a bare ``.db3`` / ``.mcap`` file)
or folders of bags (a folder without metadata.yaml: each bag folder and each bare storage
file directly in it). Each bag is processed by ``processing.process`` exactly as alone,
into ``OUT_DIR/<its name>``, by one of ``jobs`` worker processes; a bag that fails fails
alone, with its reason. Workers are forked, take bags from a queue and are stopped by
pid (SIGTERM) when the run is interrupted, each removing its partial output as a single
run does.
"""

from dataclasses import dataclass
import logging
import multiprocessing
import os
from pathlib import Path
import queue
import signal
import traceback

from .reading import BagError

BARE = ('.db3', '.mcap')


@dataclass
class Outcome:
    """What became of one bag: its output and summary lines, or why it failed."""

    bag: Path
    out: Path
    lines: list = None
    error: str = ''
    read: int = 0
    written: int = 0
    rejected: int = 0
    worker: str = ''                # the dask worker that ran it (--scheduler), else ''


def is_bag(path):
    """Return whether path is one bag: a folder with metadata.yaml, or a bare storage file."""
    path = Path(path)
    if path.is_dir():
        return (path / 'metadata.yaml').exists()
    return path.is_file() and path.suffix in BARE


def expand(paths):
    """
    Return the bags of the given paths, in order; BagError for a path that holds none.

    A bag is itself; a folder without metadata.yaml stands for the bags directly in it.
    """
    bags = []
    for path in map(Path, paths):
        if not path.exists():
            raise BagError(f'{path}: no such file or directory')
        if is_bag(path):
            bags.append(path)
            continue
        if not path.is_dir():
            raise BagError(f'{path}: not a bag (a folder with metadata.yaml, or a .db3 / '
                           '.mcap file)')
        inside = sorted(p for p in path.iterdir() if is_bag(p))
        if not inside:
            raise BagError(f'{path}: a folder without metadata.yaml and without bags in it')
        bags.extend(inside)
    return bags


def output_name(bag):
    """Return the name of a bag's output in the output folder (bare files: the stem)."""
    bag = Path(bag)
    return bag.name if bag.is_dir() else bag.name.split('.')[0]


def plan(bags, out_dir):
    """Return [(bag, output path)]; BagError if two bags would share an output."""
    out_dir = Path(out_dir)
    outs = {}
    for bag in bags:
        out = out_dir / output_name(bag)
        if out in outs:
            raise BagError(f'{bag} and {outs[out]} would both be written to {out}; '
                           'process them into separate folders')
        outs[out] = bag
    return [(bag, out) for out, bag in outs.items()]


def _one(bag, out, settings, topics, storage, force, smooth=False, window=None,
         keep_inputs=False, progress=None):
    from .processing import process, Window
    try:
        summary = process(bag, out, settings, topics=topics, storage=storage, force=force,
                          smooth=smooth, window=Window(*(window or (None, None))),
                          keep_inputs=keep_inputs, progress=progress)
    except BagError as exc:
        return Outcome(bag, out, error=str(exc))
    rejected = sum(sum(r.values()) for r in summary.rejected.values())
    return Outcome(bag, out, summary.lines(), read=sum(summary.read.values()),
                   written=sum(summary.written.values()), rejected=rejected)


def _stop(signum, frame):
    raise KeyboardInterrupt()


def _worker(tasks, results, args):
    """Take (index, bag, out) from tasks until None; put (index, Outcome) in results."""
    signal.signal(signal.SIGTERM, _stop)      # unwinds process(), which cleans up
    try:
        while True:
            task = tasks.get()
            if task is None:
                signal.signal(signal.SIGTERM, signal.SIG_DFL)
                return
            index, bag, out = task
            try:
                outcome = _one(bag, out, *args)
            except Exception:                 # a bug: shown with its traceback, not lost
                outcome = Outcome(bag, out, error='internal error:\n' + traceback.format_exc())
            results.put((index, outcome))
    except BaseException:      # interrupted (SIGINT, SIGTERM): process() has cleaned up
        os._exit(1)


def process_many(pairs, settings, *, topics=None, storage=None, force=False, jobs=None,
                 on_outcome=None, smooth=False, window=None, keep_inputs=False,
                 scheduler=None):
    """
    Process (bag, output) pairs in up to ``jobs`` worker processes; return the Outcomes.

    on_outcome(outcome) is called in this process as each bag finishes. With one job the
    bags are processed here, one after the other. window: (start, end) texts of
    ``--start`` / ``--end`` (processing.Window), resolved for each bag.
    """
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(pairs)))
    args = (settings, topics, storage, force, smooth, window, keep_inputs)
    if scheduler is not None:
        return _on_cluster(pairs, args, scheduler, on_outcome)
    outcomes = [None] * len(pairs)
    if jobs == 1:
        for k, (bag, out) in enumerate(pairs):
            outcomes[k] = _one(bag, out, *args)
            if on_outcome:
                on_outcome(outcomes[k])
        return outcomes
    context = multiprocessing.get_context('fork')
    tasks, results = context.Queue(), context.Queue()
    for k, (bag, out) in enumerate(pairs):
        tasks.put((k, bag, out))
    for _ in range(jobs):
        tasks.put(None)
    workers = [context.Process(target=_worker, args=(tasks, results, args), daemon=True)
               for _ in range(jobs)]
    for w in workers:
        w.start()
    finished = False
    try:
        done = 0
        while done < len(pairs):
            try:
                k, outcome = results.get(timeout=0.5)
            except queue.Empty:
                if not any(w.is_alive() for w in workers):
                    raise BagError('the worker processes ended before every bag was '
                                   'processed') from None
                continue
            outcomes[k] = outcome
            done += 1
            if on_outcome:
                on_outcome(outcome)
        finished = True
    finally:
        for w in workers:
            if finished:
                w.join(30)                       # each has taken its None and returns
            if w.is_alive():
                os.kill(w.pid, signal.SIGTERM)   # interrupted: each removes its partial
        for w in workers:
            w.join(30)
            if w.is_alive():
                w.kill()
                w.join()
    return outcomes


# -- a dask.distributed cluster (--scheduler) ---------------------------------------------

CLUSTER_EXTRA = "pip install 'quat_tools[cluster]'"
CONNECT_TIMEOUT_S = 10
RETRIES = 2                         # a bag whose worker died runs again on another
STOP_TIMEOUT_S = 30                 # interrupted: how long the running tasks get to stop


class TaskError(Exception):
    """A task's failure as one line (its type and message), for the scheduler to report."""


class Cancelled(BaseException):
    """The run was interrupted (Ctrl-C on the client): a task stops and cleans up."""


class _StopCheck:
    """A progress object for process(): between blocks, stop if the run was interrupted."""

    def __init__(self, event):
        self.event = event

    def __call__(self, total):
        return self

    def update(self, n):
        if self.event.is_set():
            raise Cancelled()             # process() removes its partial output

    def close(self):
        pass


def _task(bag, out, stop, *args):
    """
    Process one bag on a dask worker (the same call as a bag alone); add the worker.

    stop: the name of the run's distributed Event; once it is set the task ends at the
    next block, its partial output removed, as an interrupted run does.
    """
    from distributed import Event, get_worker
    check = _StopCheck(Event(stop))
    check.update(0)                       # interrupted before it started: nothing to do
    try:
        outcome = _one(bag, out, *args, progress=check)
    except Exception as exc:
        # raised again as a plain error of one line, which the worker can always send to
        # the scheduler (one it cannot pickle, a RecursionError's, would leave the task
        # running for ever); the scheduler runs the task again (RETRIES)
        raise TaskError(f'{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ""}'
                        ) from None
    outcome.worker = get_worker().address
    return outcome


def _on_cluster(pairs, args, address, on_outcome):
    """
    Process the pairs as one task per bag on the dask scheduler at address.

    Each task is ``_one`` on a worker (bags and outputs are paths every worker sees); a
    task whose worker dies runs again (RETRIES), and one that still fails is that bag's
    failure, never lost. Interrupted, every task is told to stop (a distributed Event it
    checks before it starts and between blocks) and removes its partial output, as an
    interrupted run here does, before the client returns (STOP_TIMEOUT_S at most).
    """
    try:
        from distributed import as_completed, Client, Event, wait
    except ImportError:
        raise BagError(f'--scheduler needs dask.distributed: {CLUSTER_EXTRA}') from None
    from distributed.comm.addressing import parse_address, parse_host_port
    try:
        # a malformed address first: a Client that fails inside its constructor prints
        # a traceback when it is collected at exit
        parse_host_port(parse_address(address)[1])
    except ValueError as exc:
        raise BagError(f'not a dask scheduler address (tcp://host:port): {address!r}: '
                       f'{exc}') from None
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise BagError(f'cannot reach the dask scheduler at {address}: '
                       f'{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}'
                       ) from None
    outcomes = [None] * len(pairs)
    futures = {}
    # every bag's fate is reported here, one line each: the client's own log (a worker
    # lost, a Ctrl-C met inside its event loop) would only repeat it as tracebacks
    quiet = [logging.getLogger(name) for name in ['distributed', 'tornado', *(
        name for name in logging.root.manager.loggerDict
        if name.startswith(('distributed.', 'tornado.')))]]
    levels = [log.level for log in quiet]
    for log in quiet:
        log.setLevel(logging.CRITICAL)
    stop = f'quat_tools-stop-{os.getpid()}-{id(futures)}'
    try:
        stopping = Event(stop, client=client)
        for k, (bag, out) in enumerate(pairs):
            futures[client.submit(_task, bag, out, stop, *args, pure=False,
                                  retries=RETRIES)] = k
        for future in as_completed(list(futures), loop=client.loop):
            k = futures[future]
            bag, out = pairs[k]
            try:
                outcome = future.result()
            except Exception as exc:        # the task's own errors are Outcomes already
                why = str(exc).splitlines()[0] if str(exc) else ''
                kind = '' if isinstance(exc, TaskError) else f'{type(exc).__name__} '
                outcome = Outcome(bag, out, error=f'{kind}on the cluster'
                                  f'{": " + why if why else ""}')
            outcomes[k] = outcome
            if on_outcome:
                on_outcome(outcome)
    except BaseException:
        # not cancelled (a running task's thread cannot be stopped from here): told to
        # stop, each task ends at its next block or at once, removing its partial output
        stopping.set()
        try:
            with client.as_current():
                wait(list(futures), timeout=STOP_TIMEOUT_S)
        except Exception:
            pass
        raise
    finally:
        client.close()
        for log, level in zip(quiet, levels):
            log.setLevel(level)
    return outcomes
