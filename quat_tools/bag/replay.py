"""
Replay a rosbag2 bag onto live topics, like ``ros2 bag play`` (not installable here).

Messages are published as the recorded CDR bytes, in bag order, with the recorded timing
scaled by ``rate`` (0: as fast as flow control allows), on reliable keep-all publishers, so
nothing is dropped on the way (``/tf_static`` transient local, as its subscribers ask);
with ``clock`` the bag time is published on ``/clock``
before each message, for nodes running with ``use_sim_time``.
"""

from collections import Counter
import time

from . import reading
from .reading import BagError, need, open_reader
from ..inputs import INPUTS


def message_class(msgtype):
    """Return the rclpy message class of a type name, or raise BagError."""
    from ..ros_types import message_class as find, MissingMessages
    try:
        return find(msgtype)
    except (ValueError, ImportError, AttributeError, MissingMessages):
        raise BagError(f'message type {msgtype} is not available to rclpy here') from None


def parse_remap(text):
    """Return (from, to) of a ``FROM:=TO`` topic remapping, as ros2 bag play takes it."""
    source, sep, target = text.partition(':=')
    if not sep or not source or not target:
        raise BagError(f'a remapping is FROM:=TO, got {text!r}')
    return source, target


def replay(in_path, *, rate=1.0, clock=False, topics=None, wait_subscribers=0.0,
           progress=None, log=print, loop=1, start_offset=0.0, remap=()):
    """
    Publish the bag's messages; return the number published.

    Parameters
    ----------
    in_path : path-like
        The bag.
    rate : float
        Time scale of the recorded timing (2.0: twice as fast); 0 for no pauses.
    clock : bool
        Publish the bag time on /clock (rosgraph_msgs/Clock) before each message.
    topics : sequence of str, optional
        Only these topics (default: all).
    wait_subscribers : float
        Wait up to this many seconds for a subscriber on every replayed topic (and on
        /clock with clock) first.
    progress : callable, optional
        progress(total) returning an object with update(n) and close().
    log : callable
        Where to say what happens.
    loop : int
        Play the bag this many times; each pass restarts the bag time (a node sees the
        stamps go back: one time jump per pass after the first).
    start_offset : float
        Start this many seconds of bag time after the bag's start (each pass).
    remap : sequence of (str, str)
        Publish the messages of topic FROM on TO (``--remap FROM:=TO``).

    """
    rclpy = need('rclpy')
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    Clock = need('rosgraph_msgs.msg').Clock
    if rate < 0:
        raise ValueError(f'rate must be >= 0, got {rate}')
    if loop < 1 or start_offset < 0:
        raise ValueError(f'loop must be >= 1 and start_offset >= 0, got {loop}, '
                         f'{start_offset}')
    renamed = dict(remap)
    reader = open_reader(in_path)
    try:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        missing = sorted(set(topics or ()) - {c.topic for c in conns})
        if missing:
            raise BagError(f'topics not in the bag: {missing}')
        classes = {}
        for conn in conns:
            try:
                classes[conn.topic] = message_class(conn.msgtype)
            except BagError:
                if topics is not None:             # asked for by name: that is an error
                    raise
        skipped = sorted({f'{c.topic} ({c.msgtype})' for c in conns
                          if c.topic not in classes})
        if skipped:
            log(f'replay: skipping topics of types rclpy cannot import here: '
                f"{', '.join(skipped)}")
        conns = [c for c in conns if c.topic in classes]
        if not conns:
            raise BagError(f'{reader.path}: nothing to replay (no topic of an importable '
                           'type)')
        qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_ALL, depth=1000)
        # /tf_static transient local, as its publishers offer it and tf2 (and the node)
        # subscribe to it: a volatile publisher would match none of them
        latched = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                             history=HistoryPolicy.KEEP_ALL, depth=1000,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        latched_topics = {i.topic for i in INPUTS.values() if i.latched}
        # Python's own handlers stay: SIGINT and SIGTERM unwind this loop (attitude_tool)
        from rclpy.signals import SignalHandlerOptions
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node('attitude_tool_replay')
        try:
            missing = sorted(set(renamed) - set(classes))
            if missing:
                raise BagError(f'--remap of topics not replayed from this bag: {missing}')
            pubs = {topic: node.create_publisher(
                        cls, renamed.get(topic, topic),
                        latched if topic in latched_topics else qos)
                    for topic, cls in classes.items()}
            clock_pub = node.create_publisher(Clock, '/clock', qos) if clock else None
            waited = list(pubs.values()) + ([clock_pub] if clock_pub else [])
            deadline = time.monotonic() + wait_subscribers
            while wait_subscribers and time.monotonic() < deadline and not all(
                    p.get_subscription_count() for p in waited):
                time.sleep(0.01)
            total = sum(c.msgcount for c in conns) * loop
            bar = progress(total) if progress else None
            count = 0
            tick = Clock()
            first = reader.start_time + int(round(start_offset * 1e9))
            try:
                for _ in range(loop):
                    read = Counter()
                    start_wall = time.monotonic()
                    start_bag = None
                    for conn, bag_ns, raw in reading.checked(reader,
                                                             reading.messages(reader, conns)):
                        read[conn.id] += 1
                        if bar is not None:
                            bar.update(1)
                        if bag_ns < first:
                            continue              # before --start-offset: read, not sent
                        if start_bag is None:
                            start_bag = bag_ns
                        if rate:
                            due = start_wall + (bag_ns - start_bag) * 1e-9 / rate
                            pause = due - time.monotonic()
                            if pause > 0:
                                time.sleep(pause)
                        if clock_pub is not None:
                            tick.clock.sec, tick.clock.nanosec = divmod(bag_ns, 10**9)
                            clock_pub.publish(tick)
                        pubs[conn.topic].publish(bytes(raw))
                        count += 1
                    reading.check_counts(reader, {c.id: read[c.id] for c in conns})
            finally:
                if bar is not None:
                    bar.close()               # its last line ends before anything else
            for topic, pub in [*pubs.items(), ('/clock', clock_pub)]:
                if pub is not None and pub.get_subscription_count() and not pub.wait_for_all_acked(
                        Duration(seconds=30)):
                    log(f'replay: {topic}: not every message was acknowledged in 30 s')
            return count
        finally:
            node.destroy_node()
            rclpy.try_shutdown()
    finally:
        reader.close()
