"""
Gyro, accelerometer and magnetometer fused into an attitude (imu_mode fused), free of ROS.

The filter is VQF (D. Laidig and T. Seel, "VQF: Highly Accurate IMU Orientation Estimation
with Bias Estimation and Magnetic Disturbance Rejection", Information Fusion 91, 2023), the
``vqf`` package (the ``fusion`` extra): chosen by measurement on the BROAD benchmark
(BENCHMARKS.md), its C++ core run one sample at a time live and over arrays offline, the
same code either way. ``Fusion`` holds one filter and keeps its per-message form
(``update``, ``magnetic``) and its array form (``update_rows``) side by side; both give
the same bits.

Inputs are in the body frame {B}, FLU (quat_tools.frames converts a sensor's gyro rates,
specific force and magnetic field first); the attitude is {B} in an ENU base (REP 103):
z up from gravity, and with the magnetometer yaw 0 along true east (the magnetic heading
turned by ``magnetic_declination``), else a heading relative to the start (yaw 0 there).
What this module adds to VQF:

- the gyro is integrated over each message's own dt: VQF integrates a fixed sampling
  period Ts, so every rate is scaled by ``dt / Ts`` first (the angle is exact whatever
  the jitter; Ts, the period of the filter's time constants, is the first dt after a
  start or a reset);
- the first sample levels the attitude from gravity at once (VQF's first correction is
  the whole inclination), and without a magnetometer its heading is made 0;
- a magnetometer sample corrects the heading (VQF's ``updateMag``) right after the imu
  sample of its stamp: at once if that came first, else when it comes (the two topics
  are not ordered among each other); each imu output is VQF's 6D attitude turned by the
  heading correction (``delta``) known then: VQF's 9D attitude but for the field of that
  very sample;
- ``adopt``: an attitude from another input (an orientation, a matrix, an increment)
  becomes the filter's state, which then goes on correcting it;
- with ``fusion_mag_offset_tracking``, a hard-iron offset that appears while the robot
  runs (a magnet on the body) is tracked from the field's turning with the gyro
  (quat_tools.hard_iron) and taken from each field sample while it is trusted: the
  heading goes on from the corrected field where VQF would hold it on the gyro and then
  adopt the disturbed field as its reference;
- counts of what the filter saw (samples at rest, accelerations away from gravity,
  magnetic disturbances), for diagnostics.
"""

import math

import numpy as np

from .hard_iron import HardIronTracker

# standard gravity (m/s^2): a specific force of this norm is the accelerometer at rest
STANDARD_GRAVITY = 9.80665
# the period of the filter built at the first sample, before any dt is known (its first
# update does not depend on it: a zero rate, the inclination from the specific force)
_FIRST_PERIOD = 0.01
_ZERO3 = np.zeros(3)
# VQF computes norms as square roots of sums of squares: the gyro rate it is given (scaled
# to its period) and the field (microtesla) must stay below this, or its state takes an
# inf or a NaN for good (the sum of three squares of 1e150 is 3e300). A larger value is
# refused before the filter sees it. Rates with no component beyond PLAIN_GYRO stay
# below FILTER_LIMIT whatever the scale (dt / period <= 3600 s / 1 ns).
FILTER_LIMIT = 1e150
PLAIN_GYRO = 1e100


def _vqf():
    import vqf                       # the fusion extra; parameters.py checks it is there
    return vqf


def _qmul(a, b):
    """Return the Hamilton product a b of two sequences (w, x, y, z) (MATH 2.6.1)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _yaw_turn(angle):
    """Return the rotation by angle (rad) about the base z axis, (w, x, y, z) (MATH 2.6.2)."""
    return (math.cos(angle / 2.0), 0.0, 0.0, math.sin(angle / 2.0))


class Fusion:
    """
    One VQF filter under quat_tools' rules (see the module docstring).

    Parameters
    ----------
    settings : quat_tools.parameters.Settings
        The parameters it reads: use_magnetometer, magnetic_declination and fusion_*.

    """

    def __init__(self, settings):
        self.use_magnetometer = settings.use_magnetometer
        self.declination = settings.magnetic_declination
        self.disturbance = settings.fusion_acc_disturbance
        # VQF reports a disturbance at every sample when it does not look for one
        self._rejecting = settings.use_magnetometer and settings.fusion_mag_rejection
        deg = 180.0 / math.pi
        self.params = {
            'tauAcc': settings.fusion_tau_acc, 'tauMag': settings.fusion_tau_mag,
            'biasClip': settings.fusion_bias_clip * deg,
            'restMinT': settings.fusion_rest_time, 'restFilterTau': 0.2,
            'restThGyr': settings.fusion_rest_gyro * deg,
            'restThAcc': settings.fusion_rest_acc,
            'magDistRejectionEnabled': settings.fusion_mag_rejection,
        }
        # the heading turn of the magnetometer's attitude to true east: delta - declination
        self._turn = -self.declination if self.use_magnetometer else 0.0
        self.counts = {'rest': 0, 'acceleration disturbed': 0, 'magnetic disturbed': 0,
                       'magnetic used': 0}
        self.iron = None               # the hard-iron offset's tracker (body frame, uT)
        if self.use_magnetometer and settings.fusion_mag_offset_tracking:
            self.iron = HardIronTracker()
            self.counts['magnetic offset applied'] = 0
        self._runs = None              # record(): what each filter run was given
        self._replay = None            # replay(): the attitudes to give, in order
        self.reset()

    def reset(self):
        """Forget the attitude, the bias and the period: the next sample levels afresh."""
        self._filter = None
        self._period = None
        self._last = None              # the stamp of the last imu sample (ns)
        self._waiting = []             # (stamp, field) ahead of the imu samples
        self._scale = 1.0              # dt / period of the last sample
        self._g, self._a = np.zeros(3), np.zeros(3)     # the filter's input buffers
        if self.iron is not None:
            self.iron.clear()

    @property
    def bias(self):
        """Return the gyro bias estimate (body frame, rad/s) after the last sample."""
        if self._filter is None:
            return (0.0, 0.0, 0.0)
        b = self._filter.getBiasEstimate()[0]
        s = self._scale
        return (float(b[0]) / s, float(b[1]) / s, float(b[2]) / s)

    @property
    def last_stamp(self):
        """Return the stamp (ns) of the last imu sample, or None."""
        return self._last

    # -- one message at a time ---------------------------------------------------------

    def magnetic(self, field, stamp=0):
        """
        Take a magnetometer sample (body frame, any unit) of a stamp (ns; 0: none).

        It corrects the heading right after the imu sample of its time: now, if that came
        (its stamp is not after the last imu sample's), else when the first imu sample at
        or after its stamp has been taken (DDS does not order the two topics: either
        arrival gives the same stream).
        """
        if not self.use_magnetometer:
            return
        if self._filter is None or (stamp and stamp > self._last):
            self._waiting.append((stamp, tuple(field)))   # for the imu sample of its time
            return
        self._correct(field)

    def _correct(self, field):
        used = _ZERO3
        if self.iron is not None:
            offset = self.iron.update(self._last * 1e-9,
                                      tuple(self._filter.getQuat6D().tolist()), tuple(field))
            if self.iron.trusted:
                used = offset
                field = (field[0] - used[0], field[1] - used[1], field[2] - used[2])
                self.counts['magnetic offset applied'] += 1
        self._filter.updateMag(np.array(field, dtype=np.float64))
        if self._runs is not None:
            self._runs[-1]['mag'][-1][-1] = field  # after the last sample recorded
            self._runs[-1]['iron'][-1][-1] = used
        self._count_mag(1, int(self._rejecting and self._filter.getMagDistDetected()))

    def refusal(self, gyro, dt):
        """
        Return why the filter cannot take a gyro rate over dt, as (reason, detail), or None.

        The rate it is given is ``gyro * dt / period`` (the first dt after a start is the
        period); its norm must be below FILTER_LIMIT. Nothing changes either way.
        """
        if dt is None or self._filter is None:
            return None                      # a first sample: its rate is not integrated
        scale = 1.0 if self._period is None else dt / self._period
        if math.hypot(*gyro) * scale < FILTER_LIMIT:
            return None
        return 'non_finite', (f'|angular velocity| * dt / period = {math.hypot(*gyro) * scale:.6g}'
                              f' rad/s is not below {FILTER_LIMIT:g}, the most the filter '
                              f'computes with: {list(gyro)}, dt = {dt:.6g} s')

    def update(self, gyro, acc, dt, stamp=0):
        """
        Return the attitude (w, x, y, z) after one sample, a tuple of floats.

        gyro (rad/s) and acc (m/s^2, the specific force) in the body frame; dt (s) since
        the sample before, None for the first after a start or reset (its rate is not
        integrated); stamp (ns) its time, for the magnetometer samples waiting for it.
        """
        q = self._update(gyro, acc, dt)
        if stamp or self._last is None:
            self._last = stamp
        if self._waiting:
            due = [item for item in self._waiting if item[0] <= self._last]
            self._waiting = [item for item in self._waiting if item[0] > self._last]
            for _, field in due:
                self._correct(field)
        return q

    def _update(self, gyro, acc, dt):
        if self._filter is None or dt is None:
            return self._first(acc)
        if self._period is None:
            self._rebuild(dt)
        scale = dt / self._period
        f = self._filter
        g, a = self._g, self._a
        g[0], g[1], g[2] = gyro[0] * scale, gyro[1] * scale, gyro[2] * scale
        a[0], a[1], a[2] = acc
        self._keep(g, acc)
        if self._replay is not None:
            return tuple(self._replayed_rows(1)[0].tolist())
        f.update(g, a)
        self._scale = scale
        self._count(f.getRestDetected(), self._disturbed(*acc))
        return self._attitude()

    def adopt(self, q):
        """Make q (w, x, y, z; the body in the ENU base) the filter's attitude."""
        if self._filter is None:
            return
        state = self._filter.state
        # the output is Rz(delta + turn) accQuat gyrQuat: with the correction and delta
        # cleared, it is Rz(turn) gyrQuat
        state['gyrQuat'] = np.array(_qmul(_yaw_turn(-self._turn), q), dtype=np.float64)
        state['accQuat'] = np.array([1.0, 0.0, 0.0, 0.0])
        state['delta'] = 0.0
        self._filter.state = state
        if self.iron is not None:       # the attitude jumped: no pair across it
            self.iron.restart()

    # -- rows --------------------------------------------------------------------------

    def magnetic_rows(self, pos, values, stamps, at=None, times=None):
        """
        Return how magnetometer samples meet a run of imu samples, as magnetic() takes them.

        Each corrects the heading right after the imu sample of its time: after the imu
        row before it, unless its stamp is after that row's time, then after the first row
        at or after its stamp; update_rows applies it with that row.

        Parameters
        ----------
        pos, values, stamps : ndarray
            The magnetometer samples: run positions (m,), fields (m, 3), stamps (m,) ns.
        at, times : ndarray, optional
            The imu rows: run positions (n,) and times (n,) ns; None: no imu row.

        Returns
        -------
        tuple or None
            (mags (n, 3) for update_rows, [(field, stamp)] to take before the rows,
            [(field, stamp)] after them); None where two meet the same row (taken one by
            one) or the times go back.

        """
        fields = list(zip(map(tuple, values.tolist()), stamps.tolist()))
        if at is None:
            return None, [], fields
        if np.any(np.diff(times) < 0):
            return None
        row = np.searchsorted(at, pos) - 1             # the imu row each one follows
        last = self.last_stamp
        before = np.where(row >= 0, times[np.maximum(row, 0)], -1 if last is None else last)
        ahead = (stamps != 0) & (stamps > before) & ((row >= 0) | (last is not None))
        target = row.copy()
        if ahead.any():
            target[ahead] = np.maximum(np.searchsorted(times, stamps[ahead], side='left'),
                                       row[ahead] + 1)
        early, late = target < 0, target >= len(at)
        mid = ~early & ~late
        if len(np.unique(target[mid])) != int(mid.sum()):
            return None
        mags = np.zeros((len(at), 3))
        mags[target[mid]] = values[mid]
        return (mags, [fields[k] for k in np.flatnonzero(early)],
                [fields[k] for k in np.flatnonzero(late)])

    def update_rows(self, gyro, acc, dts, mags=None, stamps=None):
        """
        Return the attitudes (N, 4) after each of N samples, as update() one by one.

        gyro, acc (N, 3) in the body frame; dts (N,) s (the first may be NaN: no rate
        before it); mags (N, 3): the magnetometer sample applied right after each row
        (zeros: none), as magnetic() would apply it then; or None; stamps (N,) ns.
        """
        gyro, acc = np.asarray(gyro, dtype=np.float64), np.asarray(acc, dtype=np.float64)
        dts = np.asarray(dts, dtype=np.float64)
        n = len(gyro)
        if mags is None or not self.use_magnetometer:
            mags = np.zeros((n, 3))
        mags = np.asarray(mags, dtype=np.float64)
        out = np.empty((n, 4))
        self.row_bias = np.zeros((n, 3))     # the bias estimate after each row
        k = 0
        # the rows that start or rebuild the filter go one at a time
        stamps = np.zeros(n, dtype=np.int64) if stamps is None else np.asarray(stamps)
        while k < n and (self._filter is None or self._period is None
                         or not math.isfinite(dts[k]) or self._waiting):
            dt = float(dts[k]) if math.isfinite(dts[k]) else None
            out[k] = self.update(tuple(gyro[k].tolist()), tuple(acc[k].tolist()), dt,
                                 int(stamps[k]))
            self.row_bias[k] = self.bias
            if mags[k].any():
                self.magnetic(tuple(mags[k].tolist()))
            k += 1
        if k == n:
            return out
        scale = dts[k:] / self._period
        g = np.ascontiguousarray(gyro[k:] * scale[:, None])
        a = np.ascontiguousarray(acc[k:])
        m = np.ascontiguousarray(mags[k:])
        if self.iron is not None and self._replay is None and self.use_magnetometer:
            m, applied = self._iron_rows(g, a, m, stamps[k:])
            self._keep(g, a, m, applied)
        else:
            self._keep(g, a, m)
        if self._replay is not None:
            out[k:] = self._replayed_rows(n - k)
            self.row_bias[k:] = self.bias
            if stamps[-1]:
                self._last = int(stamps[-1])
            return out
        f = self._filter
        before = f.getDelta()
        if self.use_magnetometer:
            result = f.updateBatch(g, a, m)
            given = m.any(axis=1)
            self._count_mag(int(given.sum()), int((result['magDistDetected'] & given).sum())
                            if self._rejecting else 0)
            delta = np.concatenate([[before], result['delta'][:-1]])    # before each mag
            out[k:] = _turned_rows(result['quat6D'], delta + self._turn)
        else:
            result = f.updateBatch(g, a)
            out[k:] = result['quat6D']
        norms = np.sqrt(a[:, 0] * a[:, 0] + a[:, 1] * a[:, 1] + a[:, 2] * a[:, 2])
        self._count(int(result['restDetected'].sum()),
                    int((np.abs(norms - STANDARD_GRAVITY) > self.disturbance).sum()))
        self._scale = float(scale[-1])
        if stamps[-1]:
            self._last = int(stamps[-1])
        if self._replay is None:
            self.row_bias[k:] = result['bias'] / scale[:, None]
        return out

    # -- offline, non-causal (attitude_tool process --smooth) ---------------------------

    def record(self):
        """Keep every sample given to the filter, by filter run (for smoothed())."""
        self._runs = []

    def smoothed(self):
        """
        Return the attitudes (N, 4) of every recorded sample, forward and backward.

        VQF's offline variant (offlineVQF) on each run of the filter (from a start or a
        reset to the next) with the same samples (each with the magnetometer sample that
        followed it), period and parameters; the heading as in the live filter (the
        magnetometer's, turned by the declination; or 0 at the run's first sample).
        """
        vqf = _vqf()
        out = []
        for run in self._runs:
            gyro, acc, mag = (np.ascontiguousarray(np.concatenate(run[key]))
                              for key in ('gyro', 'acc', 'mag'))
            period = run['period'] or _FIRST_PERIOD
            if self.iron is not None and self.use_magnetometer:
                mag = self._iron_both_ways(vqf, gyro, acc, mag, np.concatenate(run['iron']),
                                           period)
            result = vqf.offlineVQF(gyro, acc, mag if self.use_magnetometer else None,
                                    period, self.params)
            if self.use_magnetometer:
                q = _turned_rows(result['quat9D'], np.full(len(gyro), self._turn))
            else:
                q = result['quat6D']
                w, x, y, z = q[0]
                yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
                q = _turned_rows(q, np.full(len(q), -yaw))
            out.append(q)
        return np.concatenate(out) if out else np.empty((0, 4))

    def _iron_both_ways(self, vqf, gyro, acc, mag, forward, period):
        """
        Return a run's fields less the hard-iron offset known from both directions of time.

        The live tracker's offsets (forward) know a magnet only some seconds after it came;
        a tracker run backward over the run (on the raw fields, with offline VQF's 6D
        attitude) knows it until some seconds before it went. Each field takes the mean
        of the two where both are trusted, the one that is where one is, none elsewhere.
        """
        given = np.flatnonzero(mag.any(axis=1))
        if not len(given):
            return mag
        raw = mag + forward
        q6 = vqf.offlineVQF(gyro, acc, None, period, self.params)['quat6D']
        back = HardIronTracker()
        times = (len(gyro) - 1 - given[::-1]) * period     # time running backward
        used, trusted = back.update_rows(times, q6[given[::-1]], raw[given[::-1]])
        backward = np.zeros_like(mag)
        backward[given[::-1][trusted]] = used[trusted]
        return raw - both_ways(forward, backward)

    def replay(self, attitudes):
        """Give these attitudes (N, 4), in order, instead of filtering (see smoothed())."""
        self._replay = np.asarray(attitudes, dtype=np.float64)
        self._replayed = 0

    # -- internals ---------------------------------------------------------------------

    def _iron_rows(self, g, a, m, stamps):
        """
        Return the fields of rows less the hard-iron offset, as _correct takes each.

        The tracker needs the 6D attitude after each row with a field: a copy of the
        filter runs the rows without the fields first (VQF's 6D attitude does not depend
        on them), the same operations on the same state as the filter's own run.
        """
        applied = np.zeros_like(m)
        given = np.flatnonzero(m.any(axis=1))
        if not len(given):
            return m, applied
        twin = _vqf().VQF(self._period, **self.params)
        twin.state = self._filter.state
        q6 = twin.updateBatch(g, a)['quat6D']
        # the time of each row as _last holds it after the row (a zero stamp keeps it)
        rows = np.where(stamps != 0, np.arange(len(stamps)), -1)
        np.maximum.accumulate(rows, out=rows)
        held = np.where(rows >= 0, stamps[np.maximum(rows, 0)], self._last or 0)
        used, trusted = self.iron.update_rows(held[given] * 1e-9, q6[given], m[given])
        if trusted.any():
            m = m.copy()
            applied[given[trusted]] = used[trusted]
            m[given[trusted]] -= used[trusted]
            self.counts['magnetic offset applied'] += int(trusted.sum())
        return m, applied

    def _replayed_rows(self, n):
        k = self._replayed
        self._replayed = k + n
        return self._replay[k:k + n]

    def _keep(self, gyro, acc, mag=None, iron=None):
        """Record rows given to the filter (gyro as scaled, fields less iron), in the run."""
        if self._runs is not None:
            gyro = np.array(gyro, dtype=np.float64).reshape(-1, 3)
            run = self._runs[-1]
            run['gyro'].append(gyro)
            run['acc'].append(np.array(acc, dtype=np.float64).reshape(-1, 3))
            run['mag'].append(np.zeros_like(gyro) if mag is None
                              else np.array(mag, dtype=np.float64).reshape(-1, 3))
            run['iron'].append(np.zeros_like(gyro) if iron is None
                               else np.array(iron, dtype=np.float64).reshape(-1, 3))

    def _first(self, acc):
        """Start a filter on its first sample: level from gravity (fields follow it)."""
        self._filter = _vqf().VQF(_FIRST_PERIOD, **self.params)
        self._period = None
        f = self._filter
        a = np.array(acc, dtype=np.float64)
        if self._runs is not None:
            self._runs.append({'gyro': [], 'acc': [], 'mag': [], 'iron': [], 'period': None})
        self._keep(_ZERO3, a)
        if self._replay is not None:
            return tuple(self._replayed_rows(1)[0].tolist())
        f.update(_ZERO3.copy(), a)
        if not self.use_magnetometer:
            q = tuple(f.getQuat6D().tolist())
            yaw = math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]),
                             1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
            self.adopt(_qmul(_yaw_turn(-yaw), q))      # the relative heading starts at 0
        self._count(False, self._disturbed(*acc))
        return self._attitude()

    def _rebuild(self, period):
        """Give the filter its period (the first dt): a new VQF that goes on from the state."""
        state = self._filter.state
        self._filter = _vqf().VQF(period, **self.params)
        self._filter.state = state
        self._period = period
        if self._runs is not None:
            self._runs[-1]['period'] = period

    def _attitude(self):
        f = self._filter
        q = f.getQuat6D().tolist()
        if not self.use_magnetometer:
            return tuple(q)
        return _turned(q, f.getDelta() + self._turn)

    def _disturbed(self, x, y, z):
        return abs(math.sqrt(x * x + y * y + z * z) - STANDARD_GRAVITY) > self.disturbance

    def _count(self, rest, disturbed):
        c = self.counts
        c['rest'] += int(rest)
        c['acceleration disturbed'] += int(disturbed)

    def _count_mag(self, used, disturbed):
        self.counts['magnetic used'] += used
        self.counts['magnetic disturbed'] += disturbed


def _turned(q, angle):
    """Return Rz(angle) q of one quaternion (w, x, y, z), a tuple (VQF's quatApplyDelta)."""
    c, s = math.cos(angle / 2.0), math.sin(angle / 2.0)
    w, x, y, z = q
    return (c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w)


def both_ways(forward, backward):
    """
    Return the offsets (n, 3) of fields from a forward and a backward tracker's (n, 3).

    A row of zeros is a tracker that trusted none there; the mean where both trusted one,
    the one where one did, zeros where neither.
    """
    ahead, behind = forward.any(axis=1), backward.any(axis=1)
    offset = np.where(ahead[:, None], forward, backward)
    both = ahead & behind
    offset[both] = 0.5 * (forward[both] + backward[both])
    return offset


def _turned_rows(q, angles):
    """Return Rz(angles[k]) q[k] of rows (N, 4), as _turned does each."""
    c, s = np.cos(angles / 2.0), np.sin(angles / 2.0)
    w, x, y, z = np.asarray(q).T
    return np.stack([c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w], axis=-1)
