"""
The compiled backend's kernels: ``_ckernels.c``, built with the package, called by ctypes.

Imported only by ``_backend.kernels`` for a batch large enough; every input is validated
by the numpy functions first. Each kernel does, row by row, the operations of its numpy
path in the same order (built without fused multiply-adds), so the results are the same
bits (the core's suite runs under both backends):

- ``unit``: ``q / sqrt((w^2 + y^2) + (x^2 + z^2))``, the sum in einsum's order, for rows
  whose squares are plain (the numpy path rescales the others: it takes such a call);
- ``matrix`` and ``rotated``: ``_kernels.rotation_matrix`` and ``_kernels.rotate_vector``,
  after ``unit`` unless the rows are unit already;
- ``signs``: make_continuous's rule;
- ``chain``: AttitudeTracker.extend as the per-sample tracker composes (``_emit``: the
  product, normalized at every step, flipped where its dot with the output before is
  below -TIE, the dot taken only for an increment with w < 0 or an attitude), so the
  compiled extend equals apply_increment / set_attitude one row at a time, bit for bit;
- ``compose_chain``: compose's products in sequence, normalized on the way out (the
  numpy path multiplies in lanes: equal to rounding, the products associated otherwise),
  with compose's sign rule.

The library is the extension module ``quat_tools.core._ckernels`` (setup.py builds it
where a C compiler is found; without it the numpy path runs): loading it costs about a
millisecond, so even a short command pays nothing for it.
"""

import ctypes
import importlib.util

import numpy as np

_D = ctypes.POINTER(ctypes.c_double)
_B = ctypes.POINTER(ctypes.c_ubyte)
_L, _I, _F = ctypes.c_long, ctypes.c_int, ctypes.c_double


def _library():
    spec = importlib.util.find_spec('quat_tools.core._ckernels')
    if spec is None or not spec.origin:
        raise ImportError('the compiled kernels are not built (quat_tools.core._ckernels: '
                          'pip install -e . with a C compiler builds them)')
    lib = ctypes.CDLL(spec.origin)
    for name, args in (('qt_unit', [_D, _L, _F, _F, _D]),
                       ('qt_matrix', [_D, _L, _I, _F, _F, _D]),
                       ('qt_rotated', [_D, _D, _L, _I, _F, _F, _D]),
                       ('qt_signs', [_D, _D, _L, _D, _I, _F, _D]),
                       ('qt_chain', [_D, _B, _L, _D, _I, _F, _F, _F, _D]),
                       ('qt_compose', [_D, _L, _D, _I, _F, _F, _D])):
        function = getattr(lib, name)
        function.argtypes, function.restype = args, _L
    return lib


_LIB = _library()


def rows_ok(a):
    """Return a as the C-contiguous float64 rows the kernels take (a view if it is one)."""
    return np.ascontiguousarray(a, dtype=np.float64)


def _p(a):
    return a.ctypes.data_as(_D)


def unit(q, low, high, out):
    """Write q / |q| of rows q (n, 4) to out; return -1, or the first row not plain."""
    return _LIB.qt_unit(_p(q), len(q), low, high, _p(out))


def matrix(q, normalize, low, high, out):
    """Write the 9 entries of R of rows q (n, 4) to out (n, 9); -1 or the first bad row."""
    return _LIB.qt_matrix(_p(q), len(q), int(normalize), low, high, _p(out))


def rotated(q, v, normalize, low, high, out):
    """Write q (0, v) q* of rows q (n, 4), v (n, 3) to out (n, 3); -1 or the first bad row."""
    return _LIB.qt_rotated(_p(q), _p(v), len(q), int(normalize), low, high, _p(out))


def signs(decide, rows, previous, has_previous, tie, out):
    """Write each row of rows (n, 4) or its negative to out (make_continuous's rule)."""
    decide, previous = rows_ok(decide), rows_ok(previous)
    return _LIB.qt_signs(_p(decide), _p(rows), len(rows), _p(previous), int(has_previous),
                         tie, _p(out))


def chain(rows, absolute, start, body, tie, low, high, out):
    """
    Write the attitudes of rows (n, 4) applied in turn from start (4,) to out (n, 4).

    absolute (n,) bool: attitudes (unit, taken as they are); else increments (see the
    module docstring). Returns -1, or the first row whose product's squares are not
    plain (low, high: the caller validates such rows as the per-sample path would).
    """
    rows, start = rows_ok(rows), rows_ok(start)
    flags = np.ascontiguousarray(absolute, dtype=np.uint8)
    return _LIB.qt_chain(_p(rows), flags.ctypes.data_as(_B), len(rows), _p(start),
                         int(body), tie, low, high, _p(out))


def compose_chain(rows, start, body, slack, tie, out):
    """Write compose's attitudes to out; -1, or the first row of a norm outside 1 +- slack."""
    start = rows_ok(start)
    return _LIB.qt_compose(_p(rows), len(rows), _p(start), int(body), slack, tie, _p(out))
