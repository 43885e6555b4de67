"""Sign continuity, composition and multi-turn angles (MATH 2.6.1 last point, 2.6.3)."""

import warnings

import numpy as np
import pytest
from quat_tools import core
from scipy.spatial.transform import Rotation


def random_unit(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1)[:, None]


def assert_continuous(qs, previous=None):
    if previous is not None:
        qs = np.vstack([previous, qs])
    dots = np.einsum('ij,ij->i', qs[1:], qs[:-1])
    assert np.all(dots >= 0.0), f'sign flip at row {int(np.argmin(dots))}'


def test_make_continuous_removes_injected_flips():
    rng = np.random.default_rng(20)
    smooth = core.from_axis_angle([0.2, 0.5, -1.0], np.linspace(0, 30, 3000))
    signs = rng.choice([-1.0, 1.0], size=len(smooth))
    flipped = smooth * signs[:, None]
    before = flipped.copy()
    out = core.make_continuous(flipped)
    np.testing.assert_array_equal(flipped, before)
    np.testing.assert_array_equal(out, smooth * signs[0])
    prev = -smooth[0]
    np.testing.assert_array_equal(core.make_continuous(flipped, previous=prev), -smooth)


@pytest.mark.parametrize('scale', [1e-300, 1e-160, 1e-3, 0.5, 2.0, 1e3, 1e160, 1e300])
def test_make_continuous_decides_as_for_unit_rows_at_any_norm(scale):
    # the rows' dots decide, held to TIE: for rows of norm 1e-160 every dot was a "tie"
    # (no flip at all), for 1e160 they overflowed; decided on the directions now, and each
    # row still comes out as given or negated
    rng = np.random.default_rng(21)
    smooth = core.from_axis_angle([0.2, 0.5, -1.0], np.linspace(0, 30, 3000))
    signs = rng.choice([-1.0, 1.0], size=len(smooth))
    rows = smooth * (signs * scale * rng.uniform(0.5, 2.0, len(smooth)))[:, None]
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        out = core.make_continuous(rows)
        after = core.make_continuous(rows, previous=-smooth[0] * scale)
    np.testing.assert_array_equal(out, rows * (signs * signs[0])[:, None])
    np.testing.assert_array_equal(after, rows * -signs[:, None])


def test_make_continuous_edge_cases():
    assert core.make_continuous(np.empty((0, 4))).shape == (0, 4)
    with pytest.raises(ValueError, match=r'expected shape \(N, 4\)'):
        core.make_continuous(np.ones((2, 2, 4)))


def sequential(increments, start, frame):
    q = start
    out = []
    for d in increments:
        q = core.multiply(q, d) if frame == 'body' else core.multiply(d, q)
        q = q / np.linalg.norm(q)
        if np.dot(q, out[-1] if out else start) < 0:
            q = -q
        out.append(q)
    return np.array(out)


@pytest.mark.parametrize('frame', ['body', 'base'])
@pytest.mark.parametrize('n', [1, 2, 3, 7, 64, 1001])
def test_compose_equals_a_sequential_loop(frame, n):
    rng = np.random.default_rng(n)
    inc = random_unit(rng, n)
    start = random_unit(rng, 1)[0]
    out = core.compose(inc, start=start, frame=frame)
    np.testing.assert_allclose(out, sequential(inc, start, frame), atol=1e-13)
    assert_continuous(out, start)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-15)


def test_compose_body_and_base_differ_as_the_rule_says():
    # A 90 degree yaw, then a 90 degree roll: about the new body x (body frame: R = Rz Rx,
    # body y ends up on base z) or about the fixed base x (base frame: R = Rx Rz, body x,
    # first turned onto base y, ends up on base z).
    inc = np.array([core.from_axis_angle([0, 0, 1], np.pi / 2),
                    core.from_axis_angle([1, 0, 0], np.pi / 2)])
    body = core.compose(inc, frame='body')[-1]
    base = core.compose(inc, frame='base')[-1]
    r = Rotation.from_euler('z', 90, degrees=True)
    np.testing.assert_allclose(core.rotate(body, [0, 1, 0]), [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(core.rotate(base, [1, 0, 0]), [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(core.to_matrix(body),
                               (r * Rotation.from_euler('x', 90, degrees=True)).as_matrix(),
                               atol=1e-15)
    np.testing.assert_allclose(core.to_matrix(base),
                               (Rotation.from_euler('x', 90, degrees=True) * r).as_matrix(),
                               atol=1e-15)


def test_compose_a_million_tiny_increments_without_drift():
    n = 10**6
    step = 2e-5
    inc = np.tile(core.from_axis_angle([1.0, -2.0, 0.5], step), (n, 1))
    out = core.compose(inc)
    expected = core.from_axis_angle([1.0, -2.0, 0.5], step * np.arange(1, n + 1))
    np.testing.assert_allclose(out, expected, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-15)


@pytest.mark.parametrize('scale', ['tiny', 'small', 'large', 'huge', 'mixed', 'slightly'])
@pytest.mark.parametrize('n', [2, 300, 5000])
def test_compose_normalizes_increments_of_any_norm(scale, n):
    # "normalized here": increments whose norms multiply beyond float64 (1.5 ** 2000, or
    # two of 1e-155) made the rows after that NaN, with only RuntimeWarnings
    rng = np.random.default_rng(n)
    unit = random_unit(rng, n)
    start = random_unit(rng, 1)[0]
    norms = {'tiny': np.full(n, 1e-155), 'small': np.full(n, 0.5), 'large': np.full(n, 1.5),
             'huge': np.full(n, 1e150), 'mixed': 10.0 ** rng.uniform(-100, 100, n),
             'slightly': np.sqrt(1.0 + np.full(n, 40.0 / n))}[scale]   # n2 within 64 / n
    for frame in ('body', 'base'):
        want = core.compose(unit, start=start, frame=frame)
        with warnings.catch_warnings():
            warnings.simplefilter('error')
            out = core.compose(unit * norms[:, None], start=start, frame=frame)
        np.testing.assert_allclose(out, want, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-15)


def test_compose_takes_rows_near_unit_as_they_are_and_the_rest_normalized():
    # the fast path's bound: squared norms within 1 +- min(0.5, 64 / n), so that the
    # running product of n norms stays within e^+-64; a row just outside is normalized
    # first. The two paths agree to rounding, so the bound shows in the bits
    n = 1000
    unit = core.from_axis_angle(np.tile([0.3, -0.2, 0.9], (n, 1)), 0.01)
    slack = 64.0 / n
    inside = unit * np.sqrt(1.0 + 0.999 * slack)
    outside = unit * np.sqrt(1.0 + 1.001 * slack)
    composed = core.compose(inside)
    assert not np.array_equal(composed, core.compose(unit))      # as they are
    np.testing.assert_allclose(composed, core.compose(unit), atol=1e-12)
    np.testing.assert_array_equal(core.compose(outside), core.compose(core.normalize(outside)))
    short = core.from_axis_angle(np.tile([0.3, -0.2, 0.9], (3, 1)), 0.01)
    np.testing.assert_array_equal(core.compose(short * np.sqrt(1.6)),
                                  core.compose(core.normalize(short * np.sqrt(1.6))))
    assert not np.array_equal(core.compose(short * np.sqrt(1.4)), core.compose(short))


def test_compose_default_start_and_rejections():
    inc = core.from_axis_angle([[0, 0, 1]] * 4, np.pi / 2)
    np.testing.assert_allclose(core.compose(inc)[-1], [-1, 0, 0, 0], atol=1e-15)
    assert core.compose(np.empty((0, 4))).shape == (0, 4)
    with pytest.raises(ValueError, match="'body' or 'base'"):
        core.compose(inc, frame='world')
    bad = inc.copy()
    bad[2] = 0.0
    with pytest.raises(core.InvalidQuaternionError, match='zero'):
        core.compose(bad)


def test_unwrap_multi_turn_and_previous():
    truth = np.linspace(-40.0, 55.0, 5000)
    wrapped = np.angle(np.exp(1j * truth))
    np.testing.assert_allclose(core.unwrap(wrapped) - wrapped[0] + truth[0], truth, atol=1e-9)
    np.testing.assert_allclose(core.unwrap(wrapped, previous=truth[0] - 0.01), truth,
                               atol=1e-9)
    two = np.stack([wrapped, -wrapped], axis=1)
    out = core.unwrap(two, previous=[truth[0], -truth[0]])
    np.testing.assert_allclose(out, np.stack([truth, -truth], axis=1), atol=1e-9)
    np.testing.assert_allclose(core.unwrap(wrapped), np.unwrap(wrapped), atol=1e-9)


def rpy_stream_is_continuous(rpy, max_step):
    assert np.abs(np.diff(rpy, axis=0)).max() < max_step


@pytest.mark.parametrize('axis, column', [([0, 0, 1], 2), ([1, 0, 0], 0), ([0, 1, 0], 1)])
def test_continuous_rpy_runs_on_through_turns_about_each_axis(axis, column):
    angle = np.linspace(0.0, 6 * 2 * np.pi, 6000)     # six turns
    q = core.from_axis_angle(axis, angle)
    folded = core.to_rpy(q)
    assert np.abs(np.diff(folded, axis=0)).max() > 3.0    # the folded angles jump
    rpy = core.continuous_rpy(folded)
    rpy_stream_is_continuous(rpy, 0.01)
    np.testing.assert_allclose(rpy[:, column], angle, atol=1e-9)
    others = [c for c in range(3) if c != column]
    np.testing.assert_allclose(rpy[:, others], 0.0, atol=1e-9)
    np.testing.assert_allclose(core.to_matrix(core.from_rpy(rpy)), core.to_matrix(q),
                               atol=1e-12)


def test_continuous_rpy_tumble_about_a_skew_axis_and_previous():
    angle = np.linspace(0.0, 40.0, 20000)
    q = core.from_axis_angle([0.3, 1.0, -0.4], angle)
    rpy = core.continuous_rpy(core.to_rpy(q))
    rpy_stream_is_continuous(rpy, 0.05)
    np.testing.assert_allclose(core.to_matrix(core.from_rpy(rpy)), core.to_matrix(q),
                               atol=1e-12)
    # splitting the stream with `previous` gives the same result as one call
    first = core.continuous_rpy(core.to_rpy(q[:7000]))
    second = core.continuous_rpy(core.to_rpy(q[7000:]), previous=first[-1])
    np.testing.assert_allclose(np.vstack([first, second]), rpy, atol=1e-9)


def test_continuous_rpy_matches_a_sequential_reference():
    rng = np.random.default_rng(21)
    q = core.compose(core.from_axis_angle(rng.normal(size=(3000, 3)), 0.3))
    folded = core.to_rpy(q)

    def wrap(d):
        return d - 2 * np.pi * np.round(d / (2 * np.pi))

    out = [folded[0]]
    for r, p, y in folded[1:]:
        prev = out[-1]
        cands = [np.array([r, p, y]), np.array([r + np.pi, np.pi - p, y + np.pi])]
        dist = [np.sum(wrap(c - prev) ** 2) for c in cands]
        best = cands[1] if dist[1] < dist[0] else cands[0]
        out.append(prev + wrap(best - prev))
    np.testing.assert_allclose(core.continuous_rpy(folded), np.array(out), atol=1e-9)
