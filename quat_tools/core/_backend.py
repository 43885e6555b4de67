"""
Which backend runs the core's batch kernels: numpy, or compiled (C, built with the package).

``QUAT_TOOLS_BACKEND`` chooses: ``numpy`` (never compiled), ``compiled`` (the compiled
kernels required: a one-line ImportError where they were not built), unset or empty
(compiled where built). ``backend()`` says which runs. The kernels are the extension
``quat_tools.core._ckernels`` (``pip install`` and ``colcon build`` compile it where a C
compiler is found), loaded with ctypes, in about a millisecond, when a batch of at least
COMPILED_ROWS rows first needs them. The numpy functions validate every input before a
kernel runs, so errors, reasons and evidence are the same on both backends.
"""

from contextlib import contextmanager
import importlib.util
import os

CHOICES = ('numpy', 'compiled')
MISSING = ('the compiled kernels are not built (quat_tools.core._ckernels): install the '
           'package with a C compiler present (pip install -e . builds them)')
# the least rows a batch of an elementwise kernel takes the compiled kernels for (below,
# a call costs more than the loop it saves; the results are the same bit for bit). The
# sequential rules (compose, extend) take them at every size: their numpy lanes round
# otherwise, and a run cut into blocks (a bag's files, its read bound) must give the
# same bits however it is cut.
COMPILED_ROWS = 64

_state = {'name': None, 'rows': COMPILED_ROWS, 'kernels': None}


def built():
    """Say whether the compiled kernels exist: the extension can be imported."""
    return importlib.util.find_spec('quat_tools.core._ckernels') is not None


def _chosen():
    choice = os.environ.get('QUAT_TOOLS_BACKEND', '').strip().lower()
    if choice and choice not in CHOICES:
        raise ImportError(f'QUAT_TOOLS_BACKEND must be one of {list(CHOICES)} or empty, '
                          f'got {choice!r}')
    if choice == 'compiled' and not built():
        raise ImportError(f'QUAT_TOOLS_BACKEND=compiled: {MISSING}')
    return 'numpy' if choice == 'numpy' or not built() else 'compiled'


def backend():
    """Return the backend of the core's batch kernels: 'compiled' or 'numpy'."""
    if _state['name'] is None:
        _state['name'] = _chosen()
    return _state['name']


def kernels(rows, sequential=False):
    """
    Return the compiled kernels' module for a batch of rows, or None (numpy).

    sequential: the batch is a sequential rule's (compose, extend), which takes them for
    any rows at all (see COMPILED_ROWS).
    """
    least = min(1, _state['rows']) if sequential else _state['rows']
    if rows < least or backend() != 'compiled':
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
    if name == 'compiled' and not built():
        raise ImportError(MISSING)
    saved = dict(_state)
    _state['name'], _state['rows'] = name, rows
    try:
        yield
    finally:
        _state['name'], _state['rows'] = saved['name'], saved['rows']
