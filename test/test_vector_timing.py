"""
Vectors rotated by the attitude at their own stamp (vector_timing stamp), as tf2 does.

A body turning at a known rate about z, attitudes at 100 Hz, vectors stamped between
them: with ``stamp`` each comes out exact (SLERP of a constant-rate rotation is exact),
with ``latest`` wrong by the angle turned since the attitude before it. A vector ahead of
every attitude waits, and is published when an attitude passes its stamp, or rejected as
``future`` after vector_timeout; an old one as ``too_old``; the queue is bounded; reset
and time jumps empty it (``reset``). Per message and through feed_many alike.
"""

from bag_factory import quaternion, read_bag, SEC, vector, write_bag
from helpers import tool
import numpy as np
import pytest
from quat_tools import conversions as conv, core
from quat_tools.batch import feed_many
from quat_tools.engine import AttitudeEngine, MAX_QUEUED, Queued, Rejected
from quat_tools.parameters import Settings

MS = 10**6
OMEGA = 2.0                                  # rad/s about z
T0 = 100 * SEC
STAMP = Settings(vector_timing='stamp')


def attitude(ns):
    return conv.encode_quaternion_stamped(ns, '', core.from_axis_angle(
        [0.0, 0.0, 1.0], OMEGA * (ns - T0) * 1e-9))


def vec(ns, v=(1.0, 0.0, 0.0)):
    return conv.encode_vector3_stamped(ns, '', v)


def truth(ns, v=(1.0, 0.0, 0.0)):
    return core.rotate(core.from_axis_angle([0, 0, 1], OMEGA * (ns - T0) * 1e-9), v)


def run(engine, messages):
    """Feed (name, raw, clock ns); return [(message index, Output)] of every output."""
    outs = []
    for k, (name, raw, t) in enumerate(messages):
        try:
            outs.append((k, engine.feed(name, raw, lambda t=t: t)))
        except Rejected:
            pass
        outs += [(k, o) for o in engine.take_released()]
    return outs


def turning(vector_offset_ms=3, n=50):
    """Attitudes every 10 ms; after each, a vector stamped vector_offset_ms later."""
    messages = []
    for k in range(n):
        t = T0 + k * 10 * MS
        messages.append(('orientation', attitude(t), t))
        messages.append(('vector', vec(t + vector_offset_ms * MS), t + 1 * MS))
    return messages


def test_stamp_is_the_default():
    assert Settings().vector_timing == 'stamp'


def test_stamp_timing_is_exact_and_latest_is_off_by_the_turned_angle():
    messages = turning()
    stamp = [o for _, o in run(AttitudeEngine(STAMP), messages) if o.vector is not None]
    latest = [o for _, o in run(AttitudeEngine(Settings(vector_timing='latest')), messages)
              if o.vector is not None]
    assert len(latest) == 50 and len(stamp) == 49       # the last one waits for ever
    for o in stamp:
        np.testing.assert_allclose(o.vector, truth(o.stamp_ns), rtol=0, atol=1e-9)
    turned = OMEGA * 3e-3
    for o in latest:
        error = np.arccos(np.clip(np.dot(o.vector, truth(o.stamp_ns)), -1, 1))
        assert abs(error - turned) < 1e-9


def test_a_waiting_vector_is_published_when_the_next_attitude_arrives():
    engine = AttitudeEngine(STAMP)
    outs = run(engine, turning(n=3))
    # message order: att0, vec0, att1, vec1, att2, vec2: vec0 comes out with att1
    kinds = [(k, 'vector' if o.vector is not None else 'attitude') for k, o in outs]
    assert kinds == [(0, 'attitude'), (2, 'attitude'), (2, 'vector'), (4, 'attitude'),
                     (4, 'vector')]
    stats = engine.stats['vector']
    assert (stats.received, stats.accepted, stats.queued, stats.rejected) == (3, 2, 1, 0)
    # a vector between two attitudes already there comes out at once, by SLERP
    late = engine.feed('vector', vec(T0 + 15 * MS), lambda: T0 + 30 * MS)
    np.testing.assert_allclose(late.vector, truth(T0 + 15 * MS), atol=1e-9)
    # exactly at an attitude's stamp: that attitude, exactly
    at = engine.feed('vector', vec(T0 + 20 * MS), lambda: T0 + 30 * MS)
    np.testing.assert_array_equal(at.attitude, engine.vectors.history.at(T0 + 20 * MS))


def test_timeout_too_old_zero_stamp_queue_bound_and_reset():
    engine = AttitudeEngine(STAMP.replace(attitude_history=1.0, vector_timeout=0.1))
    run(engine, [('orientation', attitude(T0), T0)])
    with pytest.raises(Queued):
        engine.feed('vector', vec(T0 + 5 * MS), lambda: T0)
    # 100 ms on the clock: still waiting; a moment later: expired as future
    engine.expire(T0 + 100 * MS)
    assert engine.stats['vector'].queued == 1
    engine.expire(T0 + 100 * MS + 1)
    stats = engine.stats['vector']
    assert stats.queued == 0 and stats.by_reason['future'] == 1
    # older than the history
    run(engine, [('orientation', attitude(T0 + 2 * SEC), T0 + 2 * SEC)])
    with pytest.raises(Rejected) as info:
        engine.feed('vector', vec(T0 + 500 * MS), lambda: T0 + 2 * SEC)
    assert info.value.reason == 'stale' or info.value.reason == 'too_old'
    engine2 = AttitudeEngine(STAMP.replace(attitude_history=1.0))
    run(engine2, [('orientation', attitude(T0), T0),
                  ('orientation', attitude(T0 + 2 * SEC), T0 + 2 * SEC)])
    with pytest.raises(Rejected) as info:
        engine2.feed('vector', vec(T0 + 500 * MS), lambda: T0 + 2 * SEC)
    assert info.value.reason == 'too_old'
    # a zero stamp: the latest attitude, as with latest timing
    out = engine2.feed('vector', vec(0), lambda: T0 + 2 * SEC)
    np.testing.assert_allclose(out.vector, truth(T0 + 2 * SEC), atol=1e-12)
    # the queue is bounded
    engine3 = AttitudeEngine(STAMP)
    run(engine3, [('orientation', attitude(T0), T0)])
    for k in range(MAX_QUEUED):
        with pytest.raises(Queued):
            engine3.feed('vector', vec(T0 + 1 + k), lambda: T0)
    with pytest.raises(Rejected) as info:
        engine3.feed('vector', vec(T0 + 1 + MAX_QUEUED), lambda: T0)
    assert info.value.reason == 'queue_full'
    # a reset (as a time jump does) rejects what waits, as reset
    engine3.reset()
    stats = engine3.stats['vector']
    assert stats.queued == 0 and stats.by_reason == {'queue_full': 1, 'reset': MAX_QUEUED}
    assert stats.received == stats.accepted + stats.rejected + stats.queued


def test_feed_many_equals_feed():
    messages = turning(vector_offset_ms=13, n=60)
    messages.insert(40, ('vector', vec(T0 - 5 * SEC), T0 + 395 * MS))       # stale
    single = AttitudeEngine(STAMP)
    expected = run(single, messages)
    batched = AttitudeEngine(STAMP)
    names, raws, times = zip(*messages)
    batch = feed_many(batched, list(names), list(raws), list(times))
    assert batch.index.tolist() == [k for k, _ in expected]
    assert batch.stamps.tolist() == [o.stamp_ns for _, o in expected]
    np.testing.assert_array_equal(batch.vector[batch.is_vector],
                                  [o.vector for _, o in expected if o.vector is not None])
    assert batched.stats == single.stats


def test_process_applies_the_same_rules_in_bag_time(tmp_path):
    records = []
    for k in range(40):
        t = T0 + k * 10 * MS
        q = core.from_axis_angle([0, 0, 1], OMEGA * (t - T0) * 1e-9)
        records.append(('/orientation', t, quaternion(q, t)))
        records.append(('/vector', t + MS, vector([0.0, 1.0, 0.0], t + 4 * MS)))
    bag = write_bag(tmp_path / 'bag', records)
    run_ = tool('process', bag, tmp_path / 'out')                 # stamp: the default
    assert run_.returncode == 0, run_.stderr
    out = read_bag(tmp_path / 'out')['/vector_rotated']
    assert len(out) == 39
    for bag_ns, m in out:
        s = m.header.stamp.sec * SEC + m.header.stamp.nanosec
        np.testing.assert_allclose([m.vector.x, m.vector.y, m.vector.z],
                                   truth(s, (0.0, 1.0, 0.0)), atol=1e-9)
        assert bag_ns == s + 6 * MS                # at the bag time of the next attitude


def test_an_attitude_at_exactly_the_waiting_vectors_stamp_releases_it():
    engine = AttitudeEngine(STAMP)
    run(engine, [('orientation', attitude(T0), T0)])
    with pytest.raises(Queued):
        engine.feed('vector', vec(T0 + 5 * MS), lambda: T0)
    outs = run(engine, [('orientation', attitude(T0 + 5 * MS), T0 + 5 * MS)])
    (_, att), (_, released) = outs
    assert released.stamp_ns == T0 + 5 * MS
    np.testing.assert_array_equal(released.attitude, att.attitude)   # that attitude exactly


def test_a_history_shorter_than_the_wait_rejects_the_vector_not_the_attitude():
    engine = AttitudeEngine(STAMP.replace(attitude_history=0.001, vector_timeout=1.0))
    run(engine, [('orientation', attitude(T0), T0)])
    with pytest.raises(Queued):
        engine.feed('vector', vec(T0 + 1 * MS), lambda: T0)
    # the next attitude is 5 ms later: the history (1 ms) no longer holds the vector's stamp
    out = engine.feed('orientation', attitude(T0 + 5 * MS), lambda: T0 + 5 * MS)
    assert out.stamp_ns == T0 + 5 * MS                  # the attitude is accepted
    stats = engine.stats['vector']
    assert stats.queued == 0 and stats.by_reason == {'too_old': 1}
    assert engine.take_released() == []


def test_without_expire_on_input_only_expire_judges_the_timeout():
    # the live node's engine: a message long after the timeout does not expire the
    # waiting vector (the attitude it waits for may be right behind it); expire() does,
    # at the clock it is given, inclusive of the timeout itself; feed_many the same
    messages = [('orientation', attitude(T0), T0), ('vector', vec(T0 + 5 * MS), T0),
                ('orientation', attitude(T0 + 2 * MS), T0 + 900 * MS),
                ('orientation', attitude(T0 + 6 * MS), T0 + 950 * MS)]
    for in_rows in (False, True):
        engine = AttitudeEngine(STAMP.replace(vector_timeout=0.1), expire_on_input=False)
        if in_rows:
            names, raws, times = zip(*messages)
            batch = feed_many(engine, list(names), list(raws), list(times))
            assert batch.is_vector.tolist() == [False, False, False, True]
        else:
            outs = run(engine, messages)
            assert [k for k, o in outs if o.vector is not None] == [3]
        assert engine.stats['vector'].accepted == 1 and not engine.vectors.pending
    engine = AttitudeEngine(STAMP.replace(vector_timeout=0.1), expire_on_input=False)
    run(engine, messages[:2] + [('orientation', attitude(T0 + 2 * MS), T0 + 900 * MS)])
    assert engine.stats['vector'].queued == 1
    assert engine.expire(T0 + 100 * MS) == [] and engine.stats['vector'].queued == 1
    assert [r.reason for r in engine.expire(T0 + 100 * MS + 1)] == ['future']
    # the default (offline: the bag time is the data's clock) expires it on input
    engine = AttitudeEngine(STAMP.replace(vector_timeout=0.1))
    assert [k for k, o in run(engine, messages) if o.vector is not None] == []
    assert engine.stats['vector'].by_reason == {'future': 1}


@pytest.mark.parametrize('timing', ['latest', 'stamp'])
def test_a_vector_output_is_a_tuple_of_floats_under_either_timing(timing):
    # Output.vector is one type (as attitude and rpy): under stamp timing it was an
    # ndarray, at once and when released, under latest a tuple
    engine = AttitudeEngine(Settings(vector_timing=timing))
    # under stamp: two released by the next attitude, one by the last, one at once
    t = T0 + 30 * MS
    outs = run(engine, turning(vector_offset_ms=3, n=3) + [
        ('orientation', attitude(t), t), ('vector', vec(T0 + 25 * MS), t)])
    vectors = [o for _, o in outs if o.vector is not None]
    assert len(vectors) == 4
    for out in vectors:
        assert type(out.vector) is tuple and len(out.vector) == 3
        assert all(type(c) is float for c in out.vector)
