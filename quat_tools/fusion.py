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
- ``adopt``: an attitude from another input (an orientation, a matrix, an increment)
  becomes the filter's state, which then goes on correcting it;
- counts of what the filter saw (samples at rest, accelerations away from gravity,
  magnetic disturbances), for diagnostics.
"""

import math

import numpy as np

# standard gravity (m/s^2): a specific force of this norm is the accelerometer at rest
STANDARD_GRAVITY = 9.80665
# the period of the filter built at the first sample, before any dt is known (its first
# update does not depend on it: a zero rate, the inclination from the specific force)
_FIRST_PERIOD = 0.01
_ZERO3 = np.zeros(3)


def _vqf():
    import vqf                       # the fusion extra; parameters.py checks it is there
    return vqf


def _qmul(a, b):
    """Return the Hamilton product a b of two sequences (w, x, y, z) (MATH 2.6.1)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _qmul_rows(a, b):
    """Return the Hamilton products of rows a b, (N, 4) each."""
    aw, ax, ay, az = np.asarray(a).T
    bw, bx, by, bz = np.asarray(b).T
    return np.stack(_qmul((aw, ax, ay, az), (bw, bx, by, bz)), axis=-1)


def _yaw_turn(angle):
    """Return the rotation by angle (rad) about the base z axis, (w, x, y, z) (MATH 2.6.2)."""
    return (math.cos(angle / 2.0), 0.0, 0.0, math.sin(angle / 2.0))


class Fusion:
    """
    One VQF filter under quat_tools' rules (see the module docstring).

    Parameters
    ----------
    settings : quat_tools.parameters.Settings
        use_magnetometer, magnetic_declination and the fusion_* parameters are read.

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
        # the heading turn applied to VQF's 9D attitude, and its inverse
        self._north = _yaw_turn(-self.declination if self.use_magnetometer else 0.0)
        self._north_inv = (self._north[0], 0.0, 0.0, -self._north[3])
        self.counts = {'rest': 0, 'acceleration disturbed': 0, 'magnetic disturbed': 0,
                       'magnetic used': 0}
        self._runs = None              # record(): what each filter run was given
        self._replay = None            # replay(): the attitudes to give, in order
        self.reset()

    def reset(self):
        """Forget the attitude, the bias and the period: the next sample levels afresh."""
        self._filter = None
        self._period = None
        self._mag = None               # a magnetometer sample waiting for the next update
        self.bias = (0.0, 0.0, 0.0)    # the gyro bias estimate (body frame, rad/s)

    @property
    def started(self):
        """Return whether the filter has its first sample and its period."""
        return self._period is not None

    # -- offline, non-causal (attitude_tool process --smooth) ---------------------------

    def record(self):
        """Keep every sample given to the filter, by filter run (for smoothed())."""
        self._runs = []

    def smoothed(self):
        """
        Return the attitudes (N, 4) of every recorded sample, forward and backward.

        VQF's offline variant (offlineVQF) on each run of the filter (from a start or a
        reset to the next) with the same samples, period and parameters; the heading as
        in the live filter (the magnetometer's, turned by the declination; or 0 at the
        run's first sample).
        """
        vqf = _vqf()
        out = []
        for run in self._runs:
            gyro, acc, mag = (np.ascontiguousarray(np.concatenate(run[key]))
                              for key in ('gyro', 'acc', 'mag'))
            result = vqf.offlineVQF(gyro, acc, mag if self.use_magnetometer else None,
                                    run['period'] or _FIRST_PERIOD, self.params)
            if self.use_magnetometer:
                q = result['quat9D']
                turn = np.broadcast_to(self._north, q.shape)
            else:
                q = result['quat6D']
                w, x, y, z = q[0]
                yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
                turn = np.broadcast_to(_yaw_turn(-yaw), q.shape)
            out.append(_qmul_rows(turn, q))
        return np.concatenate(out) if out else np.empty((0, 4))

    def replay(self, attitudes):
        """Give these attitudes (N, 4), in order, instead of filtering (see smoothed())."""
        self._replay = np.asarray(attitudes, dtype=np.float64)
        self._replayed = 0

    def _replayed_rows(self, n):
        k = self._replayed
        self._replayed = k + n
        return self._replay[k:k + n]

    def _keep(self, gyro, acc, mag):
        """Record rows given to the filter (gyro as scaled), in the current run."""
        if self._runs is not None:
            run = self._runs[-1]
            run['gyro'].append(np.array(gyro, dtype=np.float64).reshape(-1, 3))
            run['acc'].append(np.array(acc, dtype=np.float64).reshape(-1, 3))
            run['mag'].append(np.array(mag, dtype=np.float64).reshape(-1, 3))

    # -- one message at a time ---------------------------------------------------------

    def magnetic(self, field):
        """Take a magnetometer sample (body frame, any unit): the next update uses it."""
        self._mag = tuple(field)

    def update(self, gyro, acc, dt):
        """
        Return the attitude (w, x, y, z) after one sample, a tuple of floats.

        gyro (rad/s) and acc (m/s^2, the specific force) in the body frame; dt (s) since
        the sample before, None for the first after a start or reset (its rate is not
        integrated).
        """
        mag = self._take_mag()
        if self._filter is None or dt is None:
            return self._first(acc, mag)
        if self._period is None:
            self._rebuild(dt)
        scale = dt / self._period
        f = self._filter
        g = np.array((gyro[0] * scale, gyro[1] * scale, gyro[2] * scale))
        self._keep(g, acc, mag or _ZERO3)
        if self._replay is not None:
            return tuple(self._replayed_rows(1)[0].tolist())
        if self.use_magnetometer:
            f.update(g, np.array(acc, dtype=np.float64), np.array(mag or _ZERO3))
        else:
            f.update(g, np.array(acc, dtype=np.float64))
        self._count(f.getRestDetected(), self._disturbed(*acc), mag is not None,
                    self._rejecting and f.getMagDistDetected())
        b = f.getBiasEstimate()[0]
        self.bias = (float(b[0]) / scale, float(b[1]) / scale, float(b[2]) / scale)
        return self._attitude()

    def adopt(self, q):
        """Make q (w, x, y, z; the body in the ENU base) the filter's attitude."""
        if self._filter is None:
            return
        state = self._filter.state
        # quat9D = Rz(delta) accQuat gyrQuat and quat6D = accQuat gyrQuat: with the
        # correction and delta cleared, both are gyrQuat
        state['gyrQuat'] = np.array(_qmul(self._north_inv, q), dtype=np.float64)
        state['accQuat'] = np.array([1.0, 0.0, 0.0, 0.0])
        state['delta'] = 0.0
        self._filter.state = state

    # -- rows --------------------------------------------------------------------------

    def update_rows(self, gyro, acc, dts, mags=None):
        """
        Return the attitudes (N, 4) after each of N samples, as update() one by one.

        gyro, acc (N, 3) in the body frame; dts (N,) s (the first may be NaN: no rate
        before it); mags (N, 3) the magnetometer sample that came before each row since
        the row before (zeros: none), or None. A waiting sample (magnetic) goes with the
        first row unless the rows give that row one.
        """
        gyro, acc = np.asarray(gyro, dtype=np.float64), np.asarray(acc, dtype=np.float64)
        dts = np.asarray(dts, dtype=np.float64)
        n = len(gyro)
        if mags is None:
            mags = np.zeros((n, 3))
        mags = np.array(mags, dtype=np.float64)
        if n and self._mag is not None and not mags[0].any():
            mags[0] = self._mag
        self._mag = None
        out = np.empty((n, 4))
        k = 0
        # the rows that start or rebuild the filter go one at a time
        while k < n and (self._filter is None or self._period is None
                         or not math.isfinite(dts[k])):
            if mags[k].any():
                self._mag = tuple(mags[k].tolist())
            dt = float(dts[k]) if math.isfinite(dts[k]) else None
            out[k] = self.update(tuple(gyro[k].tolist()), tuple(acc[k].tolist()), dt)
            k += 1
        if k == n:
            return out
        scale = dts[k:] / self._period
        g = np.ascontiguousarray(gyro[k:] * scale[:, None])
        a = np.ascontiguousarray(acc[k:])
        self._keep(g, a, mags[k:] if self.use_magnetometer else np.zeros((n - k, 3)))
        if self._replay is not None:
            out[k:] = self._replayed_rows(n - k)
            return out
        if self.use_magnetometer:
            result = self._filter.updateBatch(g, a, np.ascontiguousarray(mags[k:]))
            q = result['quat9D']
            disturbed = result['magDistDetected'] & self._rejecting
        else:
            result = self._filter.updateBatch(g, a)
            q = result['quat6D']
            disturbed = np.zeros(n - k, dtype=bool)
        norms = np.sqrt(a[:, 0] * a[:, 0] + a[:, 1] * a[:, 1] + a[:, 2] * a[:, 2])
        self._count(int(result['restDetected'].sum()),
                    int((np.abs(norms - STANDARD_GRAVITY) > self.disturbance).sum()),
                    int(mags[k:].any(axis=1).sum()) if self.use_magnetometer else 0,
                    int(disturbed.sum()))
        b = result['bias'][-1]
        last = float(scale[-1])
        self.bias = (float(b[0]) / last, float(b[1]) / last, float(b[2]) / last)
        if self.use_magnetometer:
            w, z = self._north[0], self._north[3]
            q = np.column_stack([w * q[:, 0] - z * q[:, 3], w * q[:, 1] - z * q[:, 2],
                                 w * q[:, 2] + z * q[:, 1], w * q[:, 3] + z * q[:, 0]])
        out[k:] = q
        return out

    # -- internals ---------------------------------------------------------------------

    def _take_mag(self):
        mag, self._mag = self._mag, None
        return mag if self.use_magnetometer else None

    def _first(self, acc, mag):
        """Start a filter on its first sample: level from gravity (and the magnetometer)."""
        self._filter = _vqf().VQF(_FIRST_PERIOD, **self.params)
        self._period = None
        f = self._filter
        a = np.array(acc, dtype=np.float64)
        if self._runs is not None:
            self._runs.append({'gyro': [], 'acc': [], 'mag': [], 'period': None})
        self._keep(_ZERO3, a, mag or _ZERO3)
        if self._replay is not None:
            return tuple(self._replayed_rows(1)[0].tolist())
        if self.use_magnetometer:
            f.update(_ZERO3.copy(), a, np.array(mag or _ZERO3))
        else:
            f.update(_ZERO3.copy(), a)
            q = tuple(f.getQuat6D().tolist())
            yaw = math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]),
                             1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
            self.adopt(_qmul(_yaw_turn(-yaw), q))      # the relative heading starts at 0
        self._count(False, self._disturbed(*acc), mag is not None,
                    self._rejecting and f.getMagDistDetected())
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
        if not self.use_magnetometer:
            return tuple(f.getQuat6D().tolist())
        return _qmul(self._north, f.getQuat9D().tolist())

    def _disturbed(self, x, y, z):
        return abs(math.sqrt(x * x + y * y + z * z) - STANDARD_GRAVITY) > self.disturbance

    def _count(self, rest, disturbed, mag_used, mag_disturbed):
        c = self.counts
        c['rest'] += int(rest)
        c['acceleration disturbed'] += int(disturbed)
        c['magnetic used'] += int(mag_used)
        c['magnetic disturbed'] += int(mag_disturbed)
