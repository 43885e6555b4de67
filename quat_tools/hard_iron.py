"""
A hard-iron offset that appears while the robot runs, tracked from the gyro and the field.

A magnet fixed to the body (a motor, a tool, a phone on the robot) adds a constant field
offset b in the sensor frame. The earth's field ``h`` is constant in the base frame, so
between two times j and k a field sample obeys ``m_k - b = M (m_j - b)`` with
``M = R_k^T R_j`` the body's rotation from j to k (MATH 2.6.3; from the gyro alone, here
the fused filter's gyro-integrated 6D attitude: no heading is needed, and the slow drift
of its heading cancels over the pair). That is linear in b:

    (I - M) b = m_k - M m_j                                  (one pair)

which the body's turning determines (a turn about axis n fixes the components of b across
n); at rest nothing can be learnt. A body that turns about one axis only (a ground robot
about its vertical) never determines b along that axis: where the information across it
is below PLANE of the most, b is solved and used in the plane across it only (the field's
component along the axis is left as it is: for a level robot turning about the vertical
it is vertical and does not touch the heading). The pairs, WINDOW apart, taken every STEP, are
accumulated by time with an exponential forgetting of TAU (so an offset that appears,
changes or disappears is followed within a few TAU of turning), each weighted down where
its residual against the current estimate is beyond ROBUST (the pairs across the moment a
magnet comes or goes, a field that is not a rigid rotation). ``(I - M)^T (I - M) = 2 I -
M - M^T`` for a rotation M.

The estimate is used (the heading taken from the field less b) while it is trusted: the
turning seen determines every component solved for (the least eigenvalue of the
accumulated information, in the plane where it is one, at least EXCITE), the accumulated
residual RMS is below ROBUST (a field that turns rigidly with the body: a body-fixed
magnet, not a magnet nearby that the body moves past), and b is at least LEAST (smaller
offsets are the sensor's own and its calibration's: the field is then given as it is).
Otherwise the field goes to the filter as it is, and the filter's own disturbance
rejection holds the heading on the gyro while its norm or dip is off. Stationary magnets
are not body-fixed: their field does not fit, and nothing changes.

One parameter set, chosen on BROAD's given trials (doc/node.md: the figures); microtesla.
The rule is one sample at a time (``update``), and the node and the batch path both call
it on the same samples, so both give the same bits.
"""

import math

import numpy as np

WINDOW = 0.5            # s between the two samples of a pair
STEP = 0.02             # s, the least time between two updates of the estimate
TAU = 5.0               # s, the forgetting of the accumulated pairs
ROBUST = 5.0            # uT, the residual beyond which a pair is weighted down
EXCITE = 0.1            # s, the least eigenvalue of the accumulated information to trust b
LEAST = 12.0            # uT, the least offset applied (a quarter of the earth's field)
PLANE = 0.01            # the least information below this share of the most: a plane
RECENT = 1.0            # s, the horizon of the residual that tells a change
CHANGE = 2.0 * ROBUST   # uT, the recent residual RMS beyond which the offset changed
_LONGEST = 1.0          # s, the most time one pair stands for (after a gap in the samples)
_CLIP = 10.0 * ROBUST   # uT, a residual counted in the RMS at most as this


class HardIronTracker:
    """
    The online estimate of a body-fixed field offset (see the module docstring).

    ``update(time, q6, field)`` takes a field sample (body frame, uT) at a time (s) with
    the gyro-integrated attitude q6 (w, x, y, z) then, and returns the offset to subtract
    from it, (x, y, z) uT (zeros while none is trusted). ``offset`` is the latest estimate,
    ``trusted`` whether it is applied; ``restart()`` forgets the pairs' history (the
    attitude jumped: a reset, another input adopted) and keeps what was learnt.
    """

    def __init__(self):
        self.clear()

    def clear(self):
        """Forget everything: no offset, no information."""
        self.offset = (0.0, 0.0, 0.0)
        self.changes = 0                 # offsets found changed (the pairs dropped)
        self._forget()
        self.restart()

    def _forget(self):
        """Drop the accumulated pairs: no information (the offset is kept, not trusted)."""
        self._h = [0.0] * 6              # the information: xx, yy, zz, xy, xz, yz
        self._g = [0.0, 0.0, 0.0]
        self._squares = self._weight = 0.0        # residuals, over TAU
        self._recent = self._recent_weight = 0.0  # residuals, over RECENT
        self.least_information = 0.0     # of the least determined axis solved for
        self.axes = 3                    # the axes solved for: 3, or 2 (a plane)
        self.residual = self.recent_residual = 0.0
        self.trusted = False
        self.used = (0.0, 0.0, 0.0)
        self._since = -math.inf              # pairs start from samples at or after this

    def restart(self):
        """Forget the samples the next pairs would be made with (the attitude jumped)."""
        self._past = []                  # (time, q6, field) of the updates, oldest first
        self._last = None                # the time of the last update

    def due(self, time):
        """Say whether a sample at time (s) updates the estimate (else: it is kept)."""
        last = self._last
        if last is None or time - last >= STEP:
            return True
        if time < last:                  # time went back: the pairs start again
            self.restart()
            return True
        return False

    def update(self, time, q6, field):
        """Take one field sample; return the offset to subtract from it (see the class)."""
        if not self.due(time):
            return self.used
        last = self._last
        self._last = time
        past = self._past
        past.append((time, q6, field))
        # the pair: the newest earlier update at least WINDOW before (older ones go)
        k = 0
        while k + 1 < len(past) and past[k + 1][0] <= time - WINDOW:
            k += 1
        del past[:k]
        then = past[0]
        # no pair across a change found (nor across the start of the pairs)
        if time - then[0] >= WINDOW and then[0] >= self._since:
            span = min(time - (last if last is not None else time), _LONGEST)
            self._add(then, (time, q6, field), span)
        return self.used

    def _add(self, then, now, span):
        """Accumulate one pair over span seconds, re-estimate, decide trust."""
        forget = math.exp(-span / TAU)
        m = _relative(now[1], then[1])                     # M = R_k^T R_j
        (a, b, c), (d, e, f), (g, h, i) = m
        x, y, z = then[2]
        mx, my, mz = a * x + b * y + c * z, d * x + e * y + f * z, g * x + h * y + i * z
        nx, ny, nz = now[2]
        yx, yy, yz = nx - mx, ny - my, nz - mz             # y = m_k - M m_j
        ox, oy, oz = self.offset
        # the residual of the current estimate: y - (I - M) b
        ex = yx - (ox - (a * ox + b * oy + c * oz))
        ey = yy - (oy - (d * ox + e * oy + f * oz))
        ez = yz - (oz - (g * ox + h * oy + i * oz))
        size = math.sqrt(ex * ex + ey * ey + ez * ez)
        w = span if size <= ROBUST else span * ROBUST / size
        hh, gg = self._h, self._g
        # (I - M)^T (I - M) = 2 I - M - M^T; (I - M)^T y = y - M^T y
        terms = (2.0 - 2.0 * a, 2.0 - 2.0 * e, 2.0 - 2.0 * i, -(b + d), -(c + g), -(f + h))
        for k in range(6):
            hh[k] = forget * hh[k] + w * terms[k]
        ty = (yx - (a * yx + d * yy + g * yz), yy - (b * yx + e * yy + h * yz),
              yz - (c * yx + f * yy + i * yz))
        for k in range(3):
            gg[k] = forget * gg[k] + w * ty[k]
        square = min(size, _CLIP) ** 2
        self._squares = forget * self._squares + span * square
        self._weight = forget * self._weight + span
        self.residual = math.sqrt(self._squares / self._weight)
        recent = math.exp(-span / RECENT)
        self._recent = recent * self._recent + span * square
        self._recent_weight = recent * self._recent_weight + span
        self.recent_residual = math.sqrt(self._recent / self._recent_weight)
        if self._changed():
            # an established estimate that the last pairs contradict: the offset changed;
            # the pairs start again from the samples after now
            self.changes += 1
            self._forget()
            self._since = now[0]
            return
        low, middle, high = _eigenvalues(hh)
        self.axes = 2 if _planar(low, high) else 3
        self.least_information = middle if self.axes == 2 else low
        if self.least_information > 0.0:
            solved = _solve(hh, gg) if self.axes == 3 else _solve_plane(hh, gg)
            if solved is not None:
                self.offset = solved
        self.trusted = self._decide()
        self.used = self.offset if self.trusted else (0.0, 0.0, 0.0)

    def _changed(self):
        """
        Say whether the recent pairs contradict an established estimate (it changed).

        Established: applied, or determined in all three axes (a plane's estimate is
        determined from fewer pairs, and one that was never applied needs no change).
        """
        return ((self.trusted or (self.axes == 3 and self.least_information >= EXCITE))
                and self.recent_residual > CHANGE)

    def _decide(self):
        """
        Say whether the estimate is trusted now.

        Once the turning determines it (the least information at least EXCITE), it is
        kept while nothing contradicts it: the residual RMS below ROBUST and the offset at
        least LEAST (at rest the information fades, and the estimate stands).
        """
        ox, oy, oz = self.offset
        fits = self.residual < ROBUST and math.sqrt(ox * ox + oy * oy + oz * oz) >= LEAST
        return fits and (self.trusted or self.least_information >= EXCITE)

    def status(self):
        """Return the diagnostics [(key, value)]: the estimate (T), its state, changes."""
        if self.trusted:
            state = 'applied'
        elif self.least_information < EXCITE:
            state = 'not applied: the turning seen does not determine it yet'
        elif self.residual >= ROBUST:
            state = 'not applied: the field does not turn with the body'
        else:
            state = f'not applied: below {LEAST:g} uT'
        return [('magnetic offset (T)', [round(v * 1e-6, 9) for v in self.offset]),
                ('magnetic offset state', state),
                ('magnetic offset axes', self.axes),
                ('magnetic offset changes', self.changes)]

    def update_rows(self, times, q6, fields):
        """
        Return (offsets (n, 3), trusted (n,)) of n field samples, as update one by one.

        times (n,) s, q6 (n, 4) and fields (n, 3) as update takes them; only the samples
        that update the estimate are converted (the others keep the one before).
        """
        n = len(times)
        used, trusted = [None] * n, [False] * n
        for k, t in enumerate(times.tolist()):
            if self.due(t):
                self.update(t, tuple(q6[k].tolist()), tuple(fields[k].tolist()))
            used[k], trusted[k] = self.used, self.trusted
        return np.array(used, dtype=np.float64).reshape(n, 3), np.array(trusted, dtype=bool)


def _relative(qk, qj):
    """Return the matrix of conj(qk) qj, rows of 3 (R_k^T R_j; MATH 2.6.1, 2.6.2)."""
    aw, ax, ay, az = qk[0], -qk[1], -qk[2], -qk[3]
    bw, bx, by, bz = qj
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    s = 2.0 / (w * w + x * x + y * y + z * z)
    return ((1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)),
            (s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)),
            (s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)))


def _planar(low, high):
    """Say whether the information is that of a plane: the least below PLANE of the most."""
    return low < PLANE * high


def _eigenvalues(h):
    """Return the eigenvalues of a symmetric 3x3 (xx, yy, zz, xy, xz, yz), least first."""
    a, b, c, d, e, f = h
    p1 = d * d + e * e + f * f
    q = (a + b + c) / 3.0
    if p1 == 0.0:
        return tuple(sorted((a, b, c)))
    p2 = (a - q) ** 2 + (b - q) ** 2 + (c - q) ** 2 + 2.0 * p1
    p = math.sqrt(p2 / 6.0)
    # B = (H - q I) / p; r = det(B) / 2, in [-1, 1] up to rounding
    ba, bb, bc, bd, be, bf = (a - q) / p, (b - q) / p, (c - q) / p, d / p, e / p, f / p
    det = (ba * (bb * bc - bf * bf) - bd * (bd * bc - bf * be) + be * (bd * bf - bb * be))
    r = max(-1.0, min(1.0, det / 2.0))
    phi = math.acos(r) / 3.0
    high = q + 2.0 * p * math.cos(phi)
    low = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    return low, 3.0 * q - high - low, high


def _solve_plane(h, g):
    """Return the least-squares b of H b = g in the plane of H's two largest axes, or None."""
    a, b, c, d, e, f = h
    values, vectors = np.linalg.eigh(np.array([[a, d, e], [d, b, f], [e, f, c]]))
    if not values[1] > 0.0 or not np.isfinite(values).all():
        return None
    top = vectors[:, 1:]
    solved = top @ ((top.T @ np.asarray(g, dtype=np.float64)) / values[1:])
    return tuple(solved.tolist())


def _solve(h, g):
    """Return the solution of H b = g (H symmetric 3x3 as _eigenvalues), or None."""
    a, b, c, d, e, f = h
    # the adjugate of [[a, d, e], [d, b, f], [e, f, c]]
    c00, c01, c02 = b * c - f * f, e * f - d * c, d * f - b * e
    c11, c12, c22 = a * c - e * e, d * e - a * f, a * b - d * d
    det = a * c00 + d * c01 + e * c02
    if not det > 0.0 or not math.isfinite(det):
        return None
    x, y, z = g
    return ((c00 * x + c01 * y + c02 * z) / det, (c01 * x + c11 * y + c12 * z) / det,
            (c02 * x + c12 * y + c22 * z) / det)
