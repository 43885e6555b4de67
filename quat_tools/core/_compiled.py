"""
The compiled backend's kernels (numba, the ``fast`` extra), one plain loop over the rows each.

Imported only by ``_backend.kernels`` for a batch large enough; every input is validated
by the numpy functions first. Each kernel does, row by row, the operations of its numpy
path in the same order, so the results are the same bits (equality tests run the suite
over both backends):

- ``unit``: ``q / sqrt((w^2 + y^2) + (x^2 + z^2))``, the sum in einsum's order, for rows
  whose squares are plain (between 1e-290 and 1e290; else it reports the row and the
  numpy path, which rescales such rows, takes the whole call);
- ``matrix`` and ``rotated``: ``_kernels.rotation_matrix`` and ``_kernels.rotate_vector``,
  after ``unit`` unless the rows are unit already;
- ``signs``: make_continuous's rule (the dot with the row before, ``((ww + xx) + yy) +
  zz``; negated below -tie, kept at a tie);
- ``chain``: AttitudeTracker.extend as the per-sample tracker composes (``_emit``: the
  product, normalized at every step, flipped where its dot with the output before is
  below -tie, the dot taken only for an increment with w < 0 or an attitude), so the
  compiled extend equals apply_increment / set_attitude one row at a time, bit for bit;
- ``compose_chain``: compose's products in sequence, normalized on the way out (the
  numpy path multiplies in lanes: equal to rounding, the products associated otherwise)
  with compose's sign rule.
"""

import math

from numba import njit
import numpy as np

# the bounds of a row's plain squares (_algebra._PLAIN_SQUARES): the callers pass them, as
# TIE (_streams) and the bounds of a plain product (_samples._PRODUCT): the kernels import
# nothing of the core


@njit(cache=True, nogil=True)
def unit(q, low, high, out):
    """Write q / |q| of rows q (n, 4) to out; return -1, or the first row not plain."""
    for k in range(q.shape[0]):
        w, x, y, z = q[k, 0], q[k, 1], q[k, 2], q[k, 3]
        n2 = (w * w + y * y) + (x * x + z * z)
        if not (n2 > low and n2 < high):
            return k
        n = math.sqrt(n2)
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = w / n, x / n, y / n, z / n
    return -1


@njit(cache=True, nogil=True)
def matrix(q, normalize, low, high, out):
    """Write the 9 entries of R of rows q (n, 4) to out (n, 9); -1 or the first bad row."""
    for k in range(q.shape[0]):
        w, x, y, z = q[k, 0], q[k, 1], q[k, 2], q[k, 3]
        if normalize:
            n2 = (w * w + y * y) + (x * x + z * z)
            if not (n2 > low and n2 < high):
                return k
            n = math.sqrt(n2)
            w, x, y, z = w / n, x / n, y / n, z / n
        xx, yy, zz = x * x, y * y, z * z
        xy, xz, yz = x * y, x * z, y * z
        wx, wy, wz = w * x, w * y, w * z
        out[k, 0] = 1.0 - 2.0 * (yy + zz)
        out[k, 1] = 2.0 * (xy - wz)
        out[k, 2] = 2.0 * (xz + wy)
        out[k, 3] = 2.0 * (xy + wz)
        out[k, 4] = 1.0 - 2.0 * (xx + zz)
        out[k, 5] = 2.0 * (yz - wx)
        out[k, 6] = 2.0 * (xz - wy)
        out[k, 7] = 2.0 * (yz + wx)
        out[k, 8] = 1.0 - 2.0 * (xx + yy)
    return -1


@njit(cache=True, nogil=True)
def rotated(q, v, normalize, low, high, out):
    """Write q (0, v) q* of rows q (n, 4), v (n, 3) to out (n, 3); -1 or the first bad row."""
    for k in range(q.shape[0]):
        w, x, y, z = q[k, 0], q[k, 1], q[k, 2], q[k, 3]
        if normalize:
            n2 = (w * w + y * y) + (x * x + z * z)
            if not (n2 > low and n2 < high):
                return k
            n = math.sqrt(n2)
            w, x, y, z = w / n, x / n, y / n, z / n
        vx, vy, vz = v[k, 0], v[k, 1], v[k, 2]
        tx = 2.0 * (y * vz - z * vy)
        ty = 2.0 * (z * vx - x * vz)
        tz = 2.0 * (x * vy - y * vx)
        out[k, 0] = vx + w * tx + (y * tz - z * ty)
        out[k, 1] = vy + w * ty + (z * tx - x * tz)
        out[k, 2] = vz + w * tz + (x * ty - y * tx)
    return -1


@njit(cache=True, nogil=True)
def signs(decide, rows, previous, has_previous, tie, out):
    """Write each row of rows (n, 4) or its negative to out (make_continuous's rule)."""
    sign = 1.0
    pw, px, py, pz = previous[0], previous[1], previous[2], previous[3]
    for k in range(decide.shape[0]):
        w, x, y, z = decide[k, 0], decide[k, 1], decide[k, 2], decide[k, 3]
        if k == 0:
            if has_previous:
                d = w * pw + x * px + y * py + z * pz
            else:
                d = 0.0
        else:
            d = w * pw
            d += x * px
            d += y * py
            d += z * pz
        if abs(d) <= tie:
            sign = 1.0                     # a tie: the row as given
        elif d < -tie:
            sign = -sign
        pw, px, py, pz = w, x, y, z
        out[k, 0], out[k, 1] = rows[k, 0] * sign, rows[k, 1] * sign
        out[k, 2], out[k, 3] = rows[k, 2] * sign, rows[k, 3] * sign


@njit(cache=True, nogil=True)
def chain(rows, absolute, start, body, tie, low, high, out):
    """
    Write the attitudes of rows (n, 4) applied in turn from start (4,) to out (n, 4).

    absolute[k]: row k is an attitude (unit: taken as it is), else an increment composed
    onto the attitude before (body: ``q d``, base: ``d q``) and normalized; each output
    flipped where its dot with the one before is below -tie (AttitudeTracker._emit).
    Returns -1, or the first row whose product's squares are not plain (the caller
    validates such rows as the per-sample path would).
    """
    a, b, c, d = start[0], start[1], start[2], start[3]
    for k in range(rows.shape[0]):
        if absolute[k]:
            w, x, y, z = rows[k, 0], rows[k, 1], rows[k, 2], rows[k, 3]
            check = True
        else:
            e, f, g, h = rows[k, 0], rows[k, 1], rows[k, 2], rows[k, 3]
            if body:
                p0, p1, p2, p3, q0, q1, q2, q3 = a, b, c, d, e, f, g, h
            else:
                p0, p1, p2, p3, q0, q1, q2, q3 = e, f, g, h, a, b, c, d
            w = p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3
            x = p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2
            y = p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1
            z = p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0
            n2 = w * w + x * x + y * y + z * z
            if not (n2 > low and n2 < high):
                return k
            n = math.sqrt(n2)
            w, x, y, z = w / n, x / n, y / n, z / n
            check = e < 0.0
        if check and w * a + x * b + y * c + z * d < -tie:
            w, x, y, z = -w, -x, -y, -z
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = w, x, y, z
        a, b, c, d = w, x, y, z
    return -1


@njit(cache=True, nogil=True)
def compose_chain(rows, start, body, slack, tie, out):
    """
    Write compose's attitudes to out; -1, or the first row of a norm outside 1 +- slack.

    The products of the rows as they are, in sequence (their norms stay within e^+-64:
    compose's slack), each normalized on the way out, and compose's sign rule: negated
    where the dot of the normalized product with the one before is below -tie, kept at a
    tie. Off the chain's critical path, so the loop runs at the speed of the products.
    """
    a, b, c, d = start[0], start[1], start[2], start[3]
    pw, px, py, pz = a, b, c, d               # the product before, normalized
    low, high = 1.0 - slack, 1.0 + slack
    sign = 1.0
    for k in range(rows.shape[0]):
        e, f, g, h = rows[k, 0], rows[k, 1], rows[k, 2], rows[k, 3]
        m2 = e * e + f * f + g * g + h * h
        if not (m2 > low and m2 < high):
            return k
        if body:
            p0, p1, p2, p3, q0, q1, q2, q3 = a, b, c, d, e, f, g, h
        else:
            p0, p1, p2, p3, q0, q1, q2, q3 = e, f, g, h, a, b, c, d
        a = p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3
        b = p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2
        c = p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1
        d = p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0
        inv = 1.0 / math.sqrt(a * a + b * b + c * c + d * d)
        w, x, y, z = a * inv, b * inv, c * inv, d * inv
        dot = w * pw + x * px + y * py + z * pz
        if dot < -tie:
            sign = -sign
        pw, px, py, pz = w, x, y, z
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = w * sign, x * sign, y * sign, z * sign
    return -1


def rows_ok(a):
    """Return a as the C-contiguous float64 rows the kernels take (a view if it is one)."""
    return np.ascontiguousarray(a, dtype=np.float64)
