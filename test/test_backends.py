"""
The core's two backends: numpy, and compiled (C, quat_tools.core._ckernels).

The rest of the core's suite runs under both (conftest.BOTH_BACKENDS); here what is
particular to the choice: which runs,
the equalities each kernel promises (quat_tools.core._compiled), the same refusals, and
no numba import where a call is small.
"""

import subprocess
import sys

import numpy as np
import pytest
from quat_tools import core
from quat_tools.core import _backend


def adversarial(n, seed=0):
    """Return n rows of quaternions: random, tiny, huge, half turns, signed zeros."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q[::7] *= 1e-140
    q[1::7] *= 1e140
    q[2::7] = [0.0, 1.0, 0.0, 0.0]
    q[3::7] = [-0.0, 0.0, -1.0, 0.0]
    q[4::7] = [1.0, -0.0, 0.0, -0.0]
    return q


def test_the_backend_is_chosen_by_the_environment():
    code = 'from quat_tools import core; print(core.backend())'
    for choice, want in (('numpy', 'numpy'), ('compiled', 'compiled'), ('', 'compiled')):
        run = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                             env={'QUAT_TOOLS_BACKEND': choice, 'PATH': ''})
        assert run.stdout.strip() == want, run.stderr
    run = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         env={'QUAT_TOOLS_BACKEND': 'gpu', 'PATH': ''})
    assert run.returncode != 0 and "QUAT_TOOLS_BACKEND must be one of ['numpy', " \
        "'compiled']" in run.stderr


@pytest.mark.parametrize('core_backend', ['compiled'], indirect=True)
def test_elementwise_kernels_give_the_numpy_bits(core_backend):
    q = adversarial(20000)
    v = np.random.default_rng(1).normal(size=(20000, 3))
    with _backend.use('numpy'):
        want = (core.normalize(q), core.to_matrix(q), core.rotate(q, v),
                core.to_matrix(core.normalize(q), assume_unit=True),
                core.make_continuous(q))
    got = (core.normalize(q), core.to_matrix(q), core.rotate(q, v),
           core.to_matrix(core.normalize(q), assume_unit=True), core.make_continuous(q))
    for a, b in zip(want, got):
        np.testing.assert_array_equal(a, b)
        assert (np.signbit(a) == np.signbit(b)).all()          # signed zeros too


def test_the_compiled_compose_is_the_per_sample_tracker_bit_for_bit():
    rng = np.random.default_rng(2)
    inc = core.from_axis_angle(rng.normal(size=(20000, 3)), rng.uniform(-3.2, 3.2, 20000))
    for frame in ('body', 'base'):
        tracker = core.AttitudeTracker(frame)
        with _backend.use('compiled', rows=0):
            whole = tracker.extend(inc, False)[0]
        one = core.AttitudeTracker(frame)
        rows = np.array([one.apply_increment(tuple(r)) for r in inc.tolist()])
        np.testing.assert_array_equal(whole, rows)
        with _backend.use('compiled', rows=0):
            composed = core.compose(inc, frame=frame)
        with _backend.use('numpy'):
            lanes = core.compose(inc, frame=frame)
        # the products associated otherwise: equal to rounding (the numpy path multiplies
        # in lanes); both unit and sign-continuous
        assert np.abs(composed - lanes).max() < 1e-12
        assert ((composed[1:] * composed[:-1]).sum(axis=1) >= -1e-12).all()


def test_extend_with_attitudes_among_increments_is_the_per_sample_path():
    rng = np.random.default_rng(3)
    rows = core.from_axis_angle(rng.normal(size=(6000, 3)), rng.uniform(0.0, 3.0, 6000))
    absolute = rng.random(6000) < 0.1
    with _backend.use('compiled', rows=0):
        got = core.AttitudeTracker().extend(rows, absolute)[0]
    one = core.AttitudeTracker()
    want = [one.set_attitude(tuple(r)) if a else one.apply_increment(tuple(r))
            for r, a in zip(rows.tolist(), absolute.tolist())]
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize('sizes', [[90], [30, 30, 30], [1, 63, 1, 25], [64, 26]])
def test_the_sequential_rules_do_not_depend_on_how_a_run_is_cut(sizes):
    # a bag read in blocks (its files, its read bound) gives the same bits as one call:
    # on the compiled backend, blocks of any size take the per-sample loop (a block
    # below COMPILED_ROWS taking the lanes once gave a split bag other output)
    with _backend.use('compiled'):            # as a run has it: COMPILED_ROWS
        cut_runs(sizes)


def cut_runs(sizes):
    rng = np.random.default_rng(4)
    rows = core.from_axis_angle(rng.normal(size=(90, 3)), rng.uniform(0.0, 3.0, 90))
    absolute = np.arange(90) % 7 == 0
    one = core.AttitudeTracker()
    want = [one.set_attitude(tuple(r)) if a else one.apply_increment(tuple(r))
            for r, a in zip(rows.tolist(), absolute.tolist())]
    tracker, got, lo = core.AttitudeTracker(), [], 0
    for n in sizes:
        got.append(tracker.extend(rows[lo:lo + n], absolute[lo:lo + n])[0])
        lo += n
    np.testing.assert_array_equal(np.concatenate(got), want)
    tracker, got, lo = core.AttitudeTracker(), [], 0
    for n in sizes:
        got.append(tracker.extend(rows[lo:lo + n], False)[0])
        lo += n
    one = core.AttitudeTracker()
    np.testing.assert_array_equal(np.concatenate(got),
                                  [one.apply_increment(tuple(r)) for r in rows.tolist()])
    for n in sizes:                            # compose: one rule at every size too
        with _backend.use('compiled', rows=0):
            want = core.compose(rows[:n])
        np.testing.assert_array_equal(core.compose(rows[:n]), want)


@pytest.mark.parametrize('call, reason', [
    (lambda q: core.normalize(q), 'non_finite'),
    (lambda q: core.to_matrix(q), 'non_finite'),
    (lambda q: core.compose(q), 'non_finite'),
    (lambda q: core.make_continuous(q), 'non_finite'),
])
def test_the_same_refusal_on_both_backends(call, reason):
    q = adversarial(6000)
    q[4321] = [np.nan, 0.0, 0.0, 1.0]
    messages = []
    for name in ('numpy', 'compiled'):
        with _backend.use(name, rows=0), pytest.raises(core.QuatToolsError) as info:
            call(q)
        assert info.value.reason == reason
        messages.append(str(info.value))
    assert messages[0] == messages[1]


def test_the_compiled_kernels_are_a_library_that_loads_at_once():
    # no compiler of its own at run time and no heavy import: ctypes loads the extension
    code = ('import sys; from quat_tools import core; import numpy as np; '
            'core.normalize(np.ones((5000, 4))); '
            "print('quat_tools.core._compiled' in sys.modules, core.backend(), "
            "'numba' in sys.modules)")
    run = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert run.stdout.split() == ['True', 'compiled', 'False'], run.stderr
