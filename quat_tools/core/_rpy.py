"""
Multi-turn angles: unwrapped angles and the continuous roll, pitch, yaw chain.

MATH 2.6.1 (last point): the angles of a tumbling body must run on through any number of
turns, not be restricted to a principal range. The chain keeps, row by row and in
batches alike, the RPY form (of the two that describe a rotation) and the whole turns
nearest the row before.
"""

import math

import numpy as np

from ._algebra import as_real, components
from ._convert import as_vector
from ._errors import InvalidInputError
from ._streams import _reject_bad_rows

TWO_PI = 2.0 * math.pi


def wrap_difference(a, b, rint):
    """
    Return ``a - b`` folded into [-pi, pi] (floats with ``round``, arrays with ``np.rint``).

    Both rounding functions round half to even, so the scalar tracker and the vectorized
    functions fold exactly alike.
    """
    d = a - b
    return d - TWO_PI * rint(d / TWO_PI)


def rpy_alternative(roll, pitch, yaw):
    """Return the other RPY triple of the same rotation: (r + pi, pi - p, y + pi)."""
    return roll + math.pi, math.pi - pitch, yaw + math.pi


# The RPY chain decides two things at every row: which of the two forms is nearer the row
# before (squared distances), and how many whole turns each angle took (a step divided by
# 2 pi, rounded). At an exact tie of either (the forms equally near, a step of exactly half
# a turn), the angles computed by math (one sample) and by numpy (a batch) differ by an ulp
# or so, and rounding would decide. So both decide with a margin: the second form only when
# nearer by more than FORM_TIE (rad^2), and a step within HALF_TURN_TIE (turns) of half a
# turn counts toward zero (trunc). Both paths then decide alike wherever their angles agree
# to far better than the margins (they agree to about 1e-15).
FORM_TIE = 1e-9
HALF_TURN_TIE = 1e-9


def prefers_second(second, first):
    """Return whether a squared distance `second` beats `first` by more than FORM_TIE."""
    return second < first - FORM_TIE


def whole_turns(step):
    """Return the whole turns in an angle step (float): rounded, half-turn ties toward 0."""
    t = step / TWO_PI
    r = round(t)
    return float(math.trunc(t)) if abs(abs(t - r) - 0.5) <= HALF_TURN_TIE else float(r)


def whole_turns_array(steps):
    """Return whole_turns of every entry of an array of angle steps."""
    t = steps / TWO_PI
    r = np.rint(t)
    return np.where(np.abs(np.abs(t - r) - 0.5) <= HALF_TURN_TIE, np.trunc(t), r)


def rpy_distance(triple, reference, rint):
    """Return the squared distance of an RPY triple from a reference, modulo 2 pi each."""
    dr = wrap_difference(triple[0], reference[0], rint)
    dp = wrap_difference(triple[1], reference[1], rint)
    dy = wrap_difference(triple[2], reference[2], rint)
    return dr * dr + dp * dp + dy * dy


def unwrap(angles, previous=None):
    """
    Return angle streams that run on through any number of turns (period 2 pi).

    Each step between consecutive rows is taken as the equivalent one in [-pi, pi].

    Parameters
    ----------
    angles : array_like
        Shape (N, ...), rad; unwrapped along axis 0.
    previous : array_like
        Shape (...), optional; the last output before angles, that row 0 is unwrapped against.

    Returns
    -------
    ndarray, shape (N, ...), equal to angles modulo 2 pi

    Examples
    --------
    >>> from quat_tools import core
    >>> core.unwrap([3.0, -3.0, 3.0])                      # -3 is 3.28 one step on
    array([3.        , 3.28318531, 3.        ])

    """
    a = np.array(as_real(angles, 'angles', InvalidInputError))
    if a.ndim == 0:
        raise InvalidInputError('angles: expected shape (N, ...), got a scalar', 'wrong_shape')
    if len(a) == 0:
        return a
    _reject_bad_rows(a, 'angles', InvalidInputError)
    d = np.empty_like(a)
    if previous is None:
        d[0] = 0.0
    else:
        previous = as_real(previous, 'previous', InvalidInputError)
        if previous.shape != a.shape[1:]:
            raise InvalidInputError(f'previous: expected shape {a.shape[1:]}, got '
                                    f'{previous.shape}', 'wrong_shape')
        _reject_bad_rows(previous[None], 'previous', InvalidInputError)
        d[0] = a[0] - previous
    d[1:] = a[1:] - a[:-1]
    turns = np.cumsum(np.rint(d / TWO_PI), axis=0)
    return a - TWO_PI * turns


def continuous_rpy(rpy, previous=None):
    """
    Return RPY streams that run on continuously through turns about any axis (MATH 2.6.1).

    Each row is replaced by the equivalent triple, among ``(r + 2 pi a, p + 2 pi b,
    y + 2 pi c)`` and ``(r + pi + 2 pi a, pi - p + 2 pi b, y + pi + 2 pi c)``, closest to
    the previous output row (squared distance; ties keep the first form). A tumble about y
    then gives a pitch that keeps growing instead of folding back at +-pi/2.

    The choice at row k depends only on the form chosen at row k-1 (a two-state chain),
    so it is resolved for all rows at once; the chosen forms are then unwrapped.

    Parameters
    ----------
    rpy : array_like
        Shape (N, 3) = [roll, pitch, yaw] rows, rad.
    previous : array_like
        Shape (3,), optional; the last output before rpy.

    Returns
    -------
    ndarray, shape (N, 3)

    Examples
    --------
    >>> from quat_tools import core
    >>> core.continuous_rpy([[0.0, 0.0, 3.0], [0.0, 0.0, -3.0]])
    array([[0.        , 0.        , 3.        ],
           [0.        , 0.        , 3.28318531]])

    """
    rpy = as_vector(rpy, 'rpy')
    if rpy.ndim != 2:
        raise InvalidInputError(f'rpy: expected shape (N, 3), got {rpy.shape}', 'wrong_shape')
    _reject_bad_rows(rpy, 'rpy', InvalidInputError)
    state = None
    if previous is not None:
        previous = as_vector(previous, 'previous')
        if previous.shape != (3,):
            raise InvalidInputError(f'previous: expected shape (3,), got {previous.shape}',
                                    'wrong_shape')
        _reject_bad_rows(previous[None], 'previous', InvalidInputError)
        state = (tuple(previous.tolist()), (0.0, 0.0, 0.0))
    return rpy_chain(components(rpy), state)[0]


def rpy_chain(first, state, restart=None):
    """
    Continue a continuous RPY stream (the rule of continuous_rpy) from a chain state.

    A restart row (after a jump of the attitude, or a reset) takes the principal form
    (pitch in [-pi/2, pi/2]) with no whole turns of pitch, and roll and yaw the nearest
    to the previous output row modulo a full turn; the rows after it continue from it.

    The state is the last row's chosen form as computed (roll, pitch, yaw in their
    principal ranges, or the alternative form) and its whole turns per angle; the output
    is ``form - 2 pi turns``. Every decision compares computed angles with computed
    angles, never with an accumulated output, so a stream continued row by row
    (AttitudeTracker) and one resolved in batches of any size decide alike.

    Parameters
    ----------
    first : tuple of 3 ndarray
        Shape (n,) each: roll, pitch, yaw as computed (``_kernels.rpy_angles``).
    state : tuple or None
        ``(form, turns)``, two triples of floats, of the row before; None at the start.
    restart : ndarray
        Shape (n,) bool, optional: the rows where the chain restarts.

    Returns
    -------
    (ndarray (n, 3), the state after the last row)

    """
    n = len(first[0])
    if n == 0:
        return np.empty((0, 3)), state
    near = _one_form_chain(first, state, restart)
    if near is None and state is not None and (restart is None or not restart.any()):
        # past gimbal lock a chain runs on in the alternative form: the same shortcut
        near = _one_form_chain(rpy_alternative(*first), state, None)
    if near is not None:
        return near
    return _rpy_chain(first, state, restart)


def _one_form_chain(forms, state, restart):
    """
    Return rpy_chain's result where every row takes the given form, else None.

    The common case, cheaply: where each row of ``forms`` (the principal forms, or all
    the alternative ones) is within 1 rad (squared distance, modulo whole turns) of the
    row before (of the state's form for the first row), the other form is at least
    2 (pi - 1)^2 > 9 rad^2 away from it (its roll and yaw differ by pi and less than 1
    more), so rpy_chain prefers this form at every row; and no step is near half a turn
    (its fold is below 1 rad), so its whole turns are the rounded ones. The result is
    then rpy_chain's bit for bit: the same operations on the same values. A restart row
    takes the principal form whatever is near: the alternative ones come without.
    rpy_chain_step takes the same shortcut for one row.
    """
    near, turns = 0.0, []
    for k, c in enumerate(forms):
        step = _steps(c, state, k)
        rounded = np.rint(step / TWO_PI)
        step -= TWO_PI * rounded           # folded
        near = near + step * step
        turns.append(rounded)
    if not (near < 1.0).all():
        return None
    return _turned(forms, turns, state, restart)


def _steps(column, state, k):
    """Return the steps of one angle's column from row to row, the first from the state."""
    step = np.empty(len(column))
    np.subtract(column[1:], column[:-1], out=step[1:])
    step[0] = 0.0 if state is None else column[0] - state[0][k]
    return step


def _turned(chosen, turns, state, restart):
    """
    Return rpy_chain's output and state from the chosen forms and each row's turns.

    chosen: the forms' columns (roll, pitch, yaw); turns: each column's whole turns per
    step (made cumulative here, in place). Column by column: a cumulative sum along a
    column of an (n, 3) array is the same sequence of additions, strided and slower.
    """
    n = len(chosen[0])
    out = np.empty((n, 3))
    if restart is not None and restart.any():
        # pitch counts its turns from 0 again at each restart row
        since = np.maximum.accumulate(np.where(restart, np.arange(n), -1))
    else:
        since = None
    for k, (c, t) in enumerate(zip(chosen, turns)):
        np.cumsum(t, out=t)
        if state is not None:
            t += state[1][k]
        if k == 1 and since is not None:
            t -= np.where(since >= 0, t[np.maximum(since, 0)], 0.0)
        np.subtract(c, TWO_PI * t, out=out[:, k])
    return out, (tuple(float(c[-1]) for c in chosen), tuple(float(t[-1]) for t in turns))


def _rpy_chain(first, state, restart):
    """rpy_chain in general: each row's form decided from the row before (vectorized)."""
    n = len(first[0])
    second = rpy_alternative(*first)
    forms = (first, second)

    def shifted(x):
        return tuple(c[:-1] for c in x)

    def later(x):
        return tuple(c[1:] for c in x)

    # choose[s][k] is the form of row k+1 given the form s at row k (True: the second).
    choose = [prefers_second(rpy_distance(later(second), shifted(s), np.rint),
                             rpy_distance(later(first), shifted(s), np.rint)) for s in forms]
    constant = np.empty(n, dtype=bool)
    value = np.zeros(n, dtype=bool)
    flip = np.zeros(n, dtype=bool)
    constant[0] = True
    if state is not None:
        ref = state[0]
        value[0] = prefers_second(rpy_distance(tuple(c[0] for c in second), ref, np.rint),
                                  rpy_distance(tuple(c[0] for c in first), ref, np.rint))
    constant[1:] = choose[0] == choose[1]
    value[1:] = choose[0]
    flip[1:] = ~constant[1:] & choose[0]
    if restart is not None:
        constant[restart] = True          # the principal form, whatever came before
        value[restart] = False
        flip[restart] = False
    last = np.maximum.accumulate(np.where(constant, np.arange(n), 0))
    parity = np.cumsum(flip)
    use_second = value[last] ^ ((parity - parity[last]) & 1).astype(bool)
    chosen = [np.where(use_second, s, f) for s, f in zip(second, first)]
    turns = [whole_turns_array(_steps(c, state, k)) for k, c in enumerate(chosen)]
    return _turned(chosen, turns, state, restart)


def rpy_chain_step(first, state, restart=False):
    """
    Continue a continuous RPY stream by one row: rpy_chain for Python floats.

    The same operations in the same order as rpy_chain, so both give the same result.

    Parameters
    ----------
    first : tuple of 3 float
        Roll, pitch, yaw as computed.
    state : tuple or None
        As rpy_chain.
    restart : bool
        The row restarts the chain (as rpy_chain's ``restart``).

    Returns
    -------
    (tuple of 3 float, the new state)

    """
    if state is None:
        return tuple(first), (tuple(first), (0.0, 0.0, 0.0))
    out = _one_form_step(first, state, restart)
    if out is None and not restart:
        # past gimbal lock (as rpy_chain): the alternative form, the same shortcut
        out = _one_form_step(rpy_alternative(*first), state, False)
    return _rpy_step(first, state, restart) if out is None else out


def _one_form_step(form, state, restart):
    """rpy_chain_step's result where the row takes this form (as _one_form_chain), else None."""
    ref, (tr, tp, ty) = state
    # the common case as in _one_form_chain: within 1 rad of the row before (whichever
    # form that took), this form is chosen and the whole turns are the rounded ones
    r, p, y = form
    dr, dp, dy = r - ref[0], p - ref[1], y - ref[2]
    if dr * dr + dp * dp + dy * dy < 1.0:
        # most steps: each below 1 rad, so the rounded turns below are 0 and the folded
        # steps the steps themselves (adding the 0 turns makes a -0.0 count 0.0, as here)
        tr, ty = tr + 0.0, ty + 0.0
        tp = 0.0 if restart else tp + 0.0
        return ((r - TWO_PI * tr, p - TWO_PI * tp, y - TWO_PI * ty), ((r, p, y), (tr, tp, ty)))
    kr, kp, ky = round(dr / TWO_PI), round(dp / TWO_PI), round(dy / TWO_PI)
    fr, fp, fy = dr - TWO_PI * kr, dp - TWO_PI * kp, dy - TWO_PI * ky
    if fr * fr + fp * fp + fy * fy < 1.0:
        tr += kr
        tp = 0.0 if restart else tp + kp
        ty += ky
        return ((r - TWO_PI * tr, p - TWO_PI * tp, y - TWO_PI * ty),
                ((r, p, y), (float(tr), float(tp), float(ty))))
    return None


def _rpy_step(first, state, restart):
    """rpy_chain_step in general: the nearer form, and the turns with the tie rule."""
    ref, (tr, tp, ty) = state
    second = rpy_alternative(*first)
    r, p, y = (first if restart or not prefers_second(rpy_distance(second, ref, round),
                                                      rpy_distance(first, ref, round))
               else second)
    tr += whole_turns(r - ref[0])
    tp = 0.0 if restart else tp + whole_turns(p - ref[1])
    ty += whole_turns(y - ref[2])
    return ((r - TWO_PI * tr, p - TWO_PI * tp, y - TWO_PI * ty),
            ((r, p, y), (float(tr), float(tp), float(ty))))
