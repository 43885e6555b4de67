"""
Component formulas shared by the vectorized API and the scalar tracker.

Each kernel takes its operands as sequences of components (Python floats or numpy
arrays of one shape) and returns a tuple of components, so the same expression serves a
single sample in the tracker (pure-float arithmetic, no array overhead) and a batch in
the vectorized functions. Quaternions are scalar-first ``(w, x, y, z)``.
"""

from math import pi


def hamilton(p, q):
    """
    Return the Hamilton product p * q componentwise (MATH 2.6.1, product).

    AttitudeTracker._emit writes these same operations out for one sample (a call there
    costs a tenth of its time); test_tracker holds the two equal bit for bit.

    Parameters
    ----------
    p : sequence of 4 floats or arrays
        Scalar-first (w, x, y, z).
    q : sequence of 4 floats or arrays
        Scalar-first (w, x, y, z).

    """
    w1, x1, y1, z1 = p
    w2, x2, y2, z2 = q
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


def rotation_matrix(q):
    """
    Return the nine entries r11, r12, ..., r33 of R(q), row-major (MATH 2.6.2).

    For a unit q the source's diagonal ``2(w^2 + x^2) - 1`` equals ``1 - 2(y^2 + z^2)``,
    the form used here (exact 1 for the identity). Each of the nine products serves two
    entries and is computed once (30 operations, not 39; the same values).

    Parameters
    ----------
    q : sequence of 4 floats or arrays
        Scalar-first (w, x, y, z), unit norm.

    """
    w, x, y, z = q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return (
        1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy),
        2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx),
        2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy),
    )


def rotate_vector(q, v):
    """
    Return q (0, v) q* for a unit quaternion q (MATH 2.6.3, vector transformation).

    Expanded as ``v + w t + e x t`` with ``t = 2 (e x v)``, which equals ``R(q) v``.

    Parameters
    ----------
    q : sequence of 4 floats or arrays
        Scalar-first (w, x, y, z), unit norm.
    v : sequence of 3 floats or arrays
        The vector (x, y, z).

    """
    w, x, y, z = q
    vx, vy, vz = v
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


def euler_parameters(axis, norm, angle, sin, cos):
    """
    Return the Euler parameters (cos(t/2), k sin(t/2)) of MATH 2.6.2 / 2.6.4.

    Parameters
    ----------
    axis : sequence of 3 floats or arrays
        The (not necessarily unit) axis.
    norm : float or array
        The length of ``axis`` (nonzero).
    angle : float or array
        The rotation angle in rad, any real value.
    sin : callable
        The sine to use: ``math.sin`` for floats, ``numpy.sin`` for arrays.
    cos : callable
        The cosine to use, likewise.

    """
    half = 0.5 * angle
    s = sin(half) / norm
    kx, ky, kz = axis
    return (cos(half), kx * s, ky * s, kz * s)


GIMBAL = 1e-13
_TWO_PI = 2.0 * pi


def rpy_angles(q, atan2, hypot, where):
    """
    Return (roll, pitch, yaw) of a unit quaternion, ROS fixed-axis X-Y-Z (REP 103).

    ``R = Rz(yaw) Ry(pitch) Rx(roll)``, so ``q = qz qy qx`` with the Euler parameters of
    MATH 2.6.2. Expanding that product gives, with half angles,
    ``w + y = (cp + sp) cos((y - r)/2)``, ``z - x = (cp + sp) sin((y - r)/2)``,
    ``w - y = (cp - sp) cos((y + r)/2)``, ``z + x = (cp - sp) sin((y + r)/2)``: yaw - roll
    and yaw + roll come from two atan2 and pitch from the two magnitudes, all well
    conditioned, also near pitch = +-pi/2 where an arcsine would lose half the digits.
    At gimbal lock (one magnitude below GIMBAL = 1e-13, pitch within about 2e-13 of
    +-pi/2) roll is set to 0 and yaw takes the rest; what that neglects moves the rotation
    by less than 1e-12, so ``from_rpy(to_rpy(q))`` is the rotation of q to 1e-12 everywhere.
    Roll and yaw are in (-pi, pi], pitch in [-pi/2, pi/2]; q and -q give the same angles.

    Parameters
    ----------
    q : sequence of 4 floats or arrays
        Scalar-first (w, x, y, z), unit norm.
    atan2 : callable
        ``math.atan2`` for floats, ``numpy.arctan2`` for arrays.
    hypot : callable
        ``math.hypot`` for floats, ``numpy.hypot`` for arrays.
    where : callable
        ``where(cond, a, b)``: a where cond holds, else b (one value or arrays).

    """
    w, x, y, z = q
    a, b, c, d = w - y, x + z, w + y, z - x
    minus, plus = hypot(a, b), hypot(c, d)
    pitch = 2.0 * atan2(plus, minus) - 0.5 * pi
    half_sum = atan2(b, a)
    half_diff = atan2(d, c)
    half_sum = where(minus < GIMBAL, half_diff, half_sum)      # pitch = +pi/2
    half_diff = where(plus < GIMBAL, half_sum, half_diff)      # pitch = -pi/2
    return _fold(half_sum - half_diff), pitch, _fold(half_sum + half_diff)


def _fold(angle):
    """
    Fold an angle in (-3 pi, 3 pi) into (-pi, pi]: a float or an array, the same way.

    A comparison is a bool (or a bool array) and 2 pi times it 0 or 2 pi: no selection
    call, which for one float is most of the cost.
    """
    angle = angle - _TWO_PI * (angle > pi)
    return angle + _TWO_PI * (angle <= -pi)
