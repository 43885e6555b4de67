"""
Which backend runs the core's batch kernels: numpy, or compiled (numba, the ``fast`` extra).

``QUAT_TOOLS_BACKEND`` chooses: ``numpy`` (never compiled), ``compiled`` (numba required:
a one-line ImportError naming the extra where it is missing), unset or empty (compiled
where numba is installed). ``backend()`` says which runs. numba is imported, and its
kernels loaded from their cache (compiled once, ``cache=True``), only when a batch of at
least COMPILED_ROWS rows first needs one: a small call, a node taking one message at a
time, ``attitude_tool --help`` never pay for it. The numpy functions validate every input
before a kernel runs, so errors, reasons and evidence are the same on both backends.
"""

from contextlib import contextmanager
import importlib.util
import os

CHOICES = ('numpy', 'compiled')
EXTRA = "pip install 'quat_tools[fast]'"
# the least rows a batch takes the compiled kernels for (below, numpy: the same results,
# and no numba import for a few rows)
COMPILED_ROWS = 4096

_state = {'name': None, 'rows': COMPILED_ROWS, 'kernels': None}


def _chosen():
    choice = os.environ.get('QUAT_TOOLS_BACKEND', '').strip().lower()
    if choice and choice not in CHOICES:
        raise ImportError(f'QUAT_TOOLS_BACKEND must be one of {list(CHOICES)} or empty, '
                          f'got {choice!r}')
    available = importlib.util.find_spec('numba') is not None
    if choice == 'compiled' and not available:
        raise ImportError(f'QUAT_TOOLS_BACKEND=compiled needs numba: {EXTRA}')
    if choice == 'numpy' or not available:
        return 'numpy'
    return 'compiled'


def backend():
    """Return the backend of the core's batch kernels: 'compiled' or 'numpy'."""
    if _state['name'] is None:
        _state['name'] = _chosen()
    return _state['name']


def kernels(rows):
    """Return the compiled kernels' module for a batch of rows, or None (numpy)."""
    if rows < _state['rows'] or backend() != 'compiled':
        return None
    if _state['kernels'] is None:
        from . import _compiled
        _state['kernels'] = _compiled
    return _state['kernels']


@contextmanager
def use(name, rows=COMPILED_ROWS):
    """Run the block with backend name, compiled from `rows` rows on (tests: rows=0)."""
    if name not in CHOICES:
        raise ValueError(f'a backend is one of {list(CHOICES)}, got {name!r}')
    if name == 'compiled' and importlib.util.find_spec('numba') is None:
        raise ImportError(f'the compiled backend needs numba: {EXTRA}')
    saved = dict(_state)
    _state['name'], _state['rows'] = name, rows
    try:
        yield
    finally:
        _state['name'], _state['rows'] = saved['name'], saved['rows']
