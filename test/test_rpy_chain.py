"""
The continuous RPY chain's shortcut for the common case is the general rule, bit for bit.

``rpy_chain`` and ``rpy_chain_step`` take one form (the principal one, or past gimbal
lock the alternative one) without comparing the two where every row of it is within
1 rad of the row before (``_one_form_chain``, and the same test for one row); elsewhere
they decide in general (``_rpy_chain``, ``_rpy_step``). These tests feed both the same
streams and states and require the same bits, and pin where the shortcut applies.
"""

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from quat_tools import core
from quat_tools.core import _rpy
from quat_tools.core._kernels import rpy_angles


def _angles(qs):
    c = tuple(np.ascontiguousarray(qs[:, i]) for i in range(4))
    return rpy_angles(c, np.arctan2, np.hypot, np.where)


def _stream(kind, n, rng):
    """Attitudes (n, 4) of one kind of motion."""
    if kind == 'wobble':              # small steps about random axes
        axes, angles = rng.normal(size=(n, 3)), rng.normal(scale=0.05, size=n)
    elif kind == 'spin':              # fast yaw, up to more than half a turn a step
        axes, angles = np.tile([0.0, 0.0, 1.0], (n, 1)), np.full(n, rng.uniform(0.5, 3.2))
    elif kind == 'flip':              # pitch through +-pi/2 again and again: gimbal lock
        axes, angles = np.tile([0.0, 1.0, 0.0], (n, 1)), np.full(n, rng.uniform(1e-3, 0.5))
    elif kind == 'tumble':            # anything: large random steps
        axes, angles = rng.normal(size=(n, 3)), rng.uniform(-3.1, 3.1, size=n)
    else:                             # slow turns, many whole turns of yaw
        axes, angles = np.tile([0.0, 0.0, 1.0], (n, 1)), np.full(n, rng.uniform(0.01, 0.3))
    start = core.from_axis_angle(rng.normal(size=3), rng.uniform(0.0, 6.0))
    return core.compose(core.from_axis_angle(axes, angles), start)


KINDS = ('wobble', 'spin', 'flip', 'tumble', 'slow')


def _state(rng, first, how):
    if how == 'none':
        return None
    if how == 'near':        # the row before the stream: the usual continuation
        return (tuple(float(c[0]) + 0.01 for c in first), (1.0, -2.0, 3.0))
    if how == 'other form':  # the row before took the alternative form
        return (tuple(float(c) for c in _rpy.rpy_alternative(*(c[0] for c in first))),
                (0.0, 1.0, -1.0))
    return (tuple(rng.uniform(-3.0, 3.0, size=3)), tuple(map(float, rng.integers(-3, 3, 3))))


@pytest.mark.parametrize('kind', KINDS)
@pytest.mark.parametrize('how', ['none', 'near', 'other form', 'far'])
def test_rpy_chain_is_the_general_rule_bit_for_bit(kind, how):
    rng = np.random.default_rng(abs(hash((kind, how))) % 2**32)
    for trial in range(12):
        first = _angles(_stream(kind, int(rng.integers(1, 2500)), rng))
        state = _state(rng, first, how)
        restart = None if trial % 3 else rng.random(len(first[0])) < 0.01
        out, after = _rpy.rpy_chain(first, state, restart)
        ref, ref_after = _rpy._rpy_chain(first, state, restart)
        assert np.array_equal(out, ref)
        assert after == ref_after


def test_the_common_case_takes_the_shortcut():
    # many turns of yaw at a tilt, in pieces as the tracker resolves them: away from
    # gimbal lock every piece goes the short way, and it is still the general rule
    turns = core.from_axis_angle([0.0, 0.0, 1.0], np.full(20000, 0.2))
    qs = core.compose(turns, core.from_axis_angle([1.0, 0.0, 0.0], 0.3))
    first, state = _angles(qs), None
    for k in range(0, 20000, 4096):
        piece = tuple(c[k:k + 4096] for c in first)
        assert _rpy._one_form_chain(piece, state, None) is not None
        out, after = _rpy.rpy_chain(piece, state)
        assert np.array_equal(out, _rpy._rpy_chain(piece, state, None)[0])
        state = after
    assert state[1][2] == -round(20000 * 0.2 / (2 * math.pi))   # the whole turns of yaw


@pytest.mark.parametrize('kind', KINDS)
def test_rpy_chain_step_is_the_general_rule_bit_for_bit(kind):
    rng = np.random.default_rng(KINDS.index(kind))
    first = _angles(_stream(kind, 1500, rng))
    restart = rng.random(1500) < 0.02
    state = _state(rng, first, 'far')
    for k in range(1500):
        row = tuple(float(c[k]) for c in first)
        out, after = _rpy.rpy_chain_step(row, state, bool(restart[k]))
        assert (out, after) == _rpy._rpy_step(row, state, bool(restart[k]))
        state = after


angle = st.floats(-math.pi, math.pi)


@settings(max_examples=400, deadline=None)
@given(st.tuples(angle, st.floats(-math.pi / 2, math.pi / 2), angle),
       st.tuples(st.floats(-4.0, 4.0), st.floats(-4.0, 4.0), st.floats(-4.0, 4.0)),
       st.tuples(*[st.integers(-5, 5).map(float)] * 3), st.booleans())
def test_one_step_is_the_general_rule_for_any_state(first, ref, turns, restart):
    state = (ref, turns)
    want = _rpy._rpy_step(first, state, restart)
    assert _rpy.rpy_chain_step(first, state, restart) == want
    columns = tuple(np.array([c]) for c in first)
    out, after = _rpy.rpy_chain(columns, state, np.array([restart]))
    assert (tuple(out[0].tolist()), after) == want


def test_the_shortcut_applies_below_one_radian_squared_and_not_at_it():
    state = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    below = tuple(np.array([c]) for c in (math.nextafter(1.0, 0.0), 0.0, 0.0))
    at = tuple(np.array([c]) for c in (1.0, 0.0, 0.0))
    assert _rpy._one_form_chain(below, state, None) is not None
    assert _rpy._one_form_chain(at, state, None) is None
    # and on the sum of the three squares, modulo whole turns
    turned = tuple(np.array([c]) for c in (0.6 + 2 * math.pi, 0.6, 0.6 - 4 * math.pi))
    assert _rpy._one_form_chain(turned, state, None) is None
    small = tuple(np.array([c]) for c in (0.5 + 2 * math.pi, 0.5, 0.5 - 4 * math.pi))
    out, after = _rpy._one_form_chain(small, state, None)
    assert after[1] == (1.0, 0.0, -2.0)
    assert np.array_equal(out, _rpy._rpy_chain(small, state, None)[0])


def _past_gimbal_lock(n):
    """Attitudes that pitch on through +pi/2, then turn about yaw at that pose, smoothly."""
    over = core.from_axis_angle([0.0, 1.0, 0.0], np.linspace(0.0, 2.2, 400))
    turns = core.compose(core.from_axis_angle([0.3, -0.2, 1.0], np.full(n, 0.01)), over[-1])
    return np.vstack([over, turns])


def test_a_stream_in_the_other_form_takes_a_shortcut_too(monkeypatch):
    # past gimbal lock the chain runs on in the alternative form (pitch beyond pi/2); a
    # smooth stream there is decided as cheaply as in the principal form, to the same bits
    first = _angles(_past_gimbal_lock(12000))
    general = _rpy._rpy_chain
    ref, ref_state = general(first, None, None)
    assert abs(ref[-1, 1]) > math.pi / 2                      # in the other form at the end
    calls = []
    monkeypatch.setattr(_rpy, '_rpy_chain', lambda *a: calls.append(1) or general(*a))
    state, pieces = None, []
    for k in range(0, len(first[0]), 4096):
        out, state = _rpy.rpy_chain(tuple(c[k:k + 4096] for c in first), state)
        pieces.append(out)
    assert len(calls) == 1                        # the piece with the pass, only
    assert np.array_equal(np.vstack(pieces), ref) and state == ref_state


def test_one_step_in_the_other_form_takes_a_shortcut_too(monkeypatch):
    first = _angles(_past_gimbal_lock(3000))
    rows = [tuple(float(c[k]) for c in first) for k in range(len(first[0]))]
    general = _rpy._rpy_step
    calls = []
    monkeypatch.setattr(_rpy, '_rpy_step', lambda *a: calls.append(1) or general(*a))
    state = None
    for k, row in enumerate(rows):
        before = len(calls)
        out, after = _rpy.rpy_chain_step(row, state)
        if k:
            assert (out, after) == general(row, state, False)
        state = after
        if k >= 600:
            assert len(calls) == before, k        # well past the pass: no general step
    assert abs(out[1]) > math.pi / 2


def test_a_restart_on_a_whole_turn_step_counts_pitch_from_zero():
    # a restart row whose yaw steps across +-pi takes the shortcut with whole turns (not
    # the one without): pitch's turns start again from 0 there too, one row and a block
    state = ((0.1, 0.2, 3.1), (0.0, 2.0, 5.0))
    row = (0.1, 0.2, -3.1)
    want = _rpy._rpy_step(row, state, True)
    assert want[1][1] == (0.0, 0.0, 4.0)               # yaw one turn back, pitch 0
    assert _rpy.rpy_chain_step(row, state, True) == want
    out, after = _rpy.rpy_chain(tuple(np.array([c]) for c in row), state, np.array([True]))
    assert (tuple(out[0].tolist()), after) == want
