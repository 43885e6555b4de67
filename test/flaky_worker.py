"""
A dask worker preload for test_cluster: every bag's first attempt fails, as a passing fault.

Loaded by ``dask worker --preload`` (never imported by quat_tools): the first attempt at a
bag (a marker file per bag in $QUAT_TOOLS_FLAKY_DIR, shared by the workers) raises an
OSError out of the task, as a shared file system's hiccup would; the next attempt runs.
"""

import os
from pathlib import Path

from quat_tools.bag import many

# dask imports a preload more than once: wrap the real function only
_process_one = getattr(many._one, 'wrapped', many._one)


def _flaky(bag, out, *args, **kwargs):
    marker = Path(os.environ['QUAT_TOOLS_FLAKY_DIR']) / f'{Path(bag).name}.tried'
    if not marker.exists():
        marker.touch()
        raise OSError(f'a passing fault on the first attempt at {bag}')
    return _process_one(bag, out, *args, **kwargs)


_flaky.wrapped = _process_one
many._one = _flaky
