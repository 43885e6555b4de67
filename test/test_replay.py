"""attitude_tool replay, and the proof that live and offline give the same stream."""

import signal
import subprocess
import threading
import time

from bag_factory import quaternion, read_bag, SEC, tumble_records, write_bag
from geometry_msgs.msg import QuaternionStamped
import numpy as np
import pytest
from ros_harness import BIN, RELIABLE_ALL, ros_env, stamp_ns, unique_namespace
from rosgraph_msgs.msg import Clock

pytestmark = pytest.mark.ros
TOOL = str(BIN / 'attitude_tool')


def start_replay(bag, *args):
    return subprocess.Popen([TOOL, 'replay', str(bag), *map(str, args)], env=ros_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(proc, client, timeout=120):
    client.spin_until(lambda: proc.poll() is not None, timeout, 'the replay to finish')
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    return out


def test_replay_publishes_every_message_in_order_with_clock(tmp_path, make_client):
    ns = unique_namespace('replay')
    records = [(f'{ns}/increment', k * 1_000_000, quaternion([1, 0, 0, 0], k + 1))
               for k in range(2000)]
    bag = write_bag(tmp_path / 'bag', records)
    client = make_client(ns, inputs=[], outputs=[])
    got, ticks = [], []
    client.node.create_subscription(QuaternionStamped, 'increment', got.append, RELIABLE_ALL)
    client.node.create_subscription(Clock, '/clock', ticks.append, RELIABLE_ALL)
    proc = start_replay(bag, '--rate', '0', '--clock', '--wait-subscribers', '30')
    out = finish(proc, client)
    client.spin_until(lambda: len(got) == 2000, what='all 2000 replayed messages')
    assert [stamp_ns(m) for m in got] == list(range(1, 2001))
    client.spin_until(lambda: len(ticks) == 2000, what='2000 clock ticks')
    assert ticks[-1].clock.sec * SEC + ticks[-1].clock.nanosec == 1999 * 1_000_000
    assert 'published 2000 messages' in out


def test_replay_keeps_the_recorded_timing_scaled(tmp_path, make_client):
    ns = unique_namespace('replay')
    records = [(f'{ns}/increment', k * 100_000_000, quaternion([1, 0, 0, 0], k + 1))
               for k in range(11)]                        # one second of bag time
    bag = write_bag(tmp_path / 'bag', records)
    client = make_client(ns, inputs=[], outputs=[])
    arrivals = []
    client.node.create_subscription(
        QuaternionStamped, 'increment',
        lambda m: arrivals.append(client.node.get_clock().now().nanoseconds), RELIABLE_ALL)
    proc = start_replay(bag, '--rate', '2', '--wait-subscribers', '30')
    finish(proc, client)
    client.spin_until(lambda: len(arrivals) == 11, what='11 messages')
    span = (arrivals[-1] - arrivals[0]) * 1e-9
    assert 0.4 < span < 1.0          # 1 s of bag time at rate 2: about 0.5 s


def test_replay_errors(tmp_path):
    run = subprocess.run([TOOL, 'replay', str(tmp_path / 'nothing')], capture_output=True,
                         text=True, env=ros_env(), timeout=60)
    assert run.returncode == 2 and run.stderr.startswith('attitude_tool: error: ')
    bag = write_bag(tmp_path / 'bag', [('/increment', 1, quaternion([1, 0, 0, 0], 1))])
    run = subprocess.run([TOOL, 'replay', str(bag), '--topics', '/absent'],
                         capture_output=True, text=True, env=ros_env(), timeout=60)
    assert run.returncode == 2 and 'topics not in the bag' in run.stderr
    run = subprocess.run([TOOL, 'replay', str(bag), '--rate', '-1'], capture_output=True,
                         text=True, env=ros_env(), timeout=60)
    assert run.returncode == 2 and 'argument --rate: must be >= 0, got -1' in run.stderr


@pytest.mark.parametrize('timing', ['latest', 'stamp'])
def test_live_and_offline_give_the_same_stream(tmp_path, start_node, make_client, timing):
    ns = unique_namespace('equiv')
    records, _ = tumble_records(prefix=ns)
    bag = write_bag(tmp_path / 'bag', records)
    # offline
    frame = f'body{ns.replace("/", "_")}'           # this test's own frame on /tf
    outputs = {'publish_tf': 'true', 'publish_imu': 'true', 'body_frame': frame,
               'vector_timing': timing}
    run = subprocess.run([TOOL, 'process', str(bag), str(tmp_path / 'offline'),
                          '--orientation-topic', f'{ns}/orientation',
                          '--increment-topic', f'{ns}/increment',
                          '--vector-topic', f'{ns}/vector',
                          *[a for k, v in outputs.items() for a in ('-p', f'{k}:={v}')]],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    offline = read_bag(tmp_path / 'offline')
    # live: the same bag replayed into a running node
    node = start_node({'use_sim_time': True, **outputs}, namespace=ns)
    client = make_client(ns, inputs=[], outputs=['attitude', 'rpy', 'vector_rotated',
                                                 'attitude_imu'])
    from quat_tools.ros_types import message_class
    transforms = []
    client.node.create_subscription(
        message_class('tf2_msgs/msg/TFMessage'), '/tf',
        lambda m: transforms.extend(t for t in m.transforms if t.child_frame_id == frame),
        RELIABLE_ALL)
    client.wait_for_node()
    proc = start_replay(bag, '--clock', '--rate', '1', '--wait-subscribers', '30')
    finish(proc, client)
    n_att, n_vec = len(offline['/attitude']), len(offline['/vector_rotated'])
    live_att = client.wait_for('attitude', n_att)
    live_rpy = client.wait_for('rpy', n_att)
    live_vec = client.wait_for('vector_rotated', n_vec)
    live_imu = client.wait_for('attitude_imu', n_att)
    off_tf = [m.transforms[0] for _, m in offline['/tf']]
    client.spin_until(lambda: len(transforms) >= len(off_tf), what='the transforms')
    assert node.stop() == 0
    assert len(live_att) == n_att and len(live_vec) == n_vec
    assert [stamp_ns(m) for m in live_att] == [stamp_ns(m) for _, m in offline['/attitude']]
    q_live = np.array([[m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z]
                       for m in live_att])
    q_off = np.array([[m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z]
                      for _, m in offline['/attitude']])
    np.testing.assert_allclose(q_live, q_off, rtol=0, atol=1e-12)
    r_live = np.array([[m.vector.x, m.vector.y, m.vector.z] for m in live_rpy])
    r_off = np.array([[m.vector.x, m.vector.y, m.vector.z] for _, m in offline['/rpy']])
    np.testing.assert_allclose(r_live, r_off, rtol=0, atol=1e-12)
    v_live = np.array([[m.vector.x, m.vector.y, m.vector.z] for m in live_vec])
    v_off = np.array([[m.vector.x, m.vector.y, m.vector.z] for _, m in offline['/vector_rotated']])
    np.testing.assert_allclose(v_live, v_off, rtol=0, atol=1e-12)
    assert [stamp_ns(m) for m in live_vec] == [stamp_ns(m) for _, m in offline['/vector_rotated']]
    # /tf and attitude_imu: the same messages live and offline
    assert len(transforms) == len(off_tf) > 0
    assert [stamp_ns(t) for t in transforms] == [stamp_ns(t) for t in off_tf]
    np.testing.assert_allclose(
        [[t.transform.rotation.w, t.transform.rotation.x, t.transform.rotation.y,
          t.transform.rotation.z] for t in transforms],
        [[t.transform.rotation.w, t.transform.rotation.x, t.transform.rotation.y,
          t.transform.rotation.z] for t in off_tf], rtol=0, atol=1e-12)
    off_imu = [m for _, m in offline['/attitude_imu']]
    assert [stamp_ns(m) for m in live_imu] == [stamp_ns(m) for m in off_imu]
    assert all(m.header.frame_id == frame for m in live_imu)
    np.testing.assert_allclose([m.orientation.w for m in live_imu],
                               [m.orientation.w for m in off_imu], rtol=0, atol=1e-12)
    assert [list(m.angular_velocity_covariance) for m in live_imu] == \
        [list(m.angular_velocity_covariance) for m in off_imu]
    # the bag had bad messages and a time jump: both runs rejected and reset alike
    assert 'rejected 18 messages' in run.stdout and 'time jumps (resets): 1' in run.stdout
    assert 'jumped back in time' in node.log


@pytest.mark.parametrize('sig, code, name', [(signal.SIGINT, 130, 'SIGINT'),
                                             (signal.SIGTERM, 143, 'SIGTERM')])
def test_a_signal_ends_replay_with_one_line(tmp_path, sig, code, name):
    records = [('/increment', SEC + k * 10**8, quaternion([1, 0, 0, 0], SEC + k * 10**8))
               for k in range(100)]                            # 10 s of bag time
    bag = write_bag(tmp_path / 'bag', records)
    proc = subprocess.Popen([TOOL, 'replay', str(bag), '--rate', '0.5', '--progress'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ros_env())
    chunks = []

    def read_stderr():
        while True:
            data = proc.stderr.read1(4096)
            if not data:
                return
            chunks.append(data)
    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and b'1/100' not in b''.join(chunks):
            time.sleep(0.02)                   # until it has published (its progress bar)
        assert b'1/100' in b''.join(chunks), b''.join(chunks)
        proc.send_signal(sig)
        assert proc.wait(30) == code
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    reader.join(10)
    err = b''.join(chunks).decode()
    assert 'Traceback' not in err
    assert err.strip().splitlines()[-1] == (
        f'attitude_tool: interrupted ({name}); the messages published so far stay published')


def test_replay_skips_topics_of_types_it_cannot_import_and_says_so(tmp_path):
    from bag_factory import STORE
    from rosbags.rosbag2 import Writer
    custom = 'quat_tools_test_msgs/msg/Unknown'              # a type no machine has
    with Writer(tmp_path / 'bag', version=9) as writer:
        inc = writer.add_connection('/increment', 'geometry_msgs/msg/QuaternionStamped',
                                    typestore=STORE)
        other = writer.add_connection('/custom', custom, msgdef='float64 x',
                                      rihs01='RIHS01_' + '0' * 64)
        for k in range(5):
            writer.write(inc, SEC + k, STORE.serialize_cdr(
                quaternion([1, 0, 0, 0], SEC + k), 'geometry_msgs/msg/QuaternionStamped'))
            writer.write(other, SEC + k, b'\x00\x01\x00\x00' + bytes(8))
    run = subprocess.run([TOOL, 'replay', str(tmp_path / 'bag'), '--rate', '0'],
                         capture_output=True, text=True, env=ros_env(), timeout=120)
    assert run.returncode == 0, run.stderr
    assert (f'skipping topics of types rclpy cannot import here: /custom ({custom})'
            in run.stdout)
    assert 'published 5 messages' in run.stdout
    asked = subprocess.run([TOOL, 'replay', str(tmp_path / 'bag'), '--topics', '/custom'],
                           capture_output=True, text=True, env=ros_env(), timeout=120)
    assert asked.returncode == 2 and f'{custom} is not available' in asked.stderr


@pytest.mark.parametrize('kind', ['Odometry', 'TFMessage'])
def test_an_odometry_or_tf_recording_replays_into_the_node_as_process_gives_it(
        tmp_path, start_node, make_client, kind):
    from bag_factory import orientation_msg, ORIENTATION_MSGTYPES
    from quat_tools import core
    ns = unique_namespace('types')
    rng = np.random.default_rng(8)
    qs = core.from_axis_angle([0.1, 1.0, 0.3], 0.3 * np.arange(40))
    qs *= rng.choice([-1.0, 1.0], size=(40, 1))
    topic = f'{ns}/orientation'
    records = [(topic, SEC + k * 10**7,
                orientation_msg(kind, q, 7 * SEC + k * 10**7, seed=k,
                                frame='map' if k % 10 == 9 else 'world'))
               for k, q in enumerate(qs)]
    bag = write_bag(tmp_path / 'bag', records, types={topic: ORIENTATION_MSGTYPES[kind]})
    run = subprocess.run([TOOL, 'process', str(bag), str(tmp_path / 'offline'),
                          '--orientation-topic', topic], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr
    offline = [m for _, m in read_bag(tmp_path / 'offline')['/attitude']]
    assert len(offline) == (36 if kind == 'TFMessage' else 40)
    node = start_node({'orientation_type': kind}, namespace=ns)
    client = make_client(ns, inputs=[], outputs=['attitude'])
    client.wait_for_node()
    proc = start_replay(bag, '--wait-subscribers', '30')
    finish(proc, client)
    live = client.wait_for('attitude', len(offline))
    assert node.stop() == 0
    assert [stamp_ns(m) for m in live] == [stamp_ns(m) for m in offline]
    np.testing.assert_array_equal(
        [[m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z] for m in live],
        [[m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z] for m in offline])


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_replay_of_a_damaged_bag_is_one_line(tmp_path, storage):
    records, _ = tumble_records(n=400)
    bag = write_bag(tmp_path / 'bag', records, storage=storage)
    data = next(f for f in bag.iterdir() if f.suffix in ('.db3', '.mcap'))
    raw = bytearray(data.read_bytes())
    middle = len(raw) // 2                   # damage in the middle: found while reading
    raw[middle:middle + 4096] = bytes(range(256)) * 16
    data.write_bytes(bytes(raw))
    run = subprocess.run([TOOL, 'replay', str(bag), '--rate', '0'], capture_output=True,
                         text=True, env=ros_env(), timeout=120)
    assert run.returncode == 2, run.stderr
    assert 'Traceback' not in run.stderr and run.stderr.count('\n') == 1, run.stderr
    # sqlite3 refuses the file at open; in MCAP rosbags stops silently at the damaged chunk,
    # and the count check against metadata.yaml says so
    assert any(reason in run.stderr for reason in (
        'not a readable rosbag2 bag', 'corrupt or truncated',
        'read fewer messages than metadata.yaml counts'))


def test_replay_loop_start_offset_and_remap(tmp_path, start_node, make_client):
    # --loop 3: three times the messages, and the node sees two time jumps (each pass
    # restarts the bag time); --remap: the recorded topic arrives on the new name;
    # --start-offset: only the messages from that bag time on
    from diagnostic_msgs.msg import DiagnosticArray
    from quat_tools import core
    from ros_harness import diagnostics_values
    ns = unique_namespace('loop')
    records = [('/recorded/orientation', SEC + k * 10**7,
                quaternion(core.from_axis_angle([0.0, 0.0, 1.0], 0.01 * k), 10 * SEC + k * 10**7))
               for k in range(200)]
    bag = write_bag(tmp_path / 'bag', records,
                    types={'/recorded/orientation': 'geometry_msgs/msg/QuaternionStamped'})
    node = start_node(namespace=ns)
    client = make_client(ns, inputs=[], outputs=['attitude'])
    seen = []
    client.node.create_subscription(DiagnosticArray, '/diagnostics', seen.append, 10)
    client.wait_for_node()
    proc = start_replay(bag, '--rate', '0', '--start-offset', '1.5', '--remap',
                        f'/recorded/orientation:={ns}/orientation', '--wait-subscribers', '30')
    assert 'published 50 messages' in finish(proc, client)
    live = client.wait_for('attitude', 50)
    assert [stamp_ns(m) for m in live] == [10 * SEC + k * 10**7 for k in range(150, 200)]
    proc = start_replay(bag, '--rate', '0', '--loop', '3', '--remap',
                        f'/recorded/orientation:={ns}/orientation', '--wait-subscribers', '30')
    assert 'published 600 messages' in finish(proc, client)
    live = client.wait_for('attitude', 650)
    # each pass starts the stamps again: a time jump (the first after the offset's run)
    client.spin_until(lambda: diagnostics_values(seen, ns).get('time jumps') == '3',
                      timeout=15, what='three time jumps')
    assert [stamp_ns(m) for m in live[50:]] == [10 * SEC + k * 10**7 for k in range(200)] * 3
    assert node.stop() == 0
    bad = subprocess.run([TOOL, 'replay', str(bag), '--remap', 'nothing'], capture_output=True,
                         text=True, timeout=60, env=ros_env())
    assert bad.returncode == 2 and bad.stderr.count('\n') == 1, bad.stderr
    bad = subprocess.run([TOOL, 'replay', str(bag), '--loop', '0'], capture_output=True,
                         text=True, timeout=60, env=ros_env())
    assert bad.returncode == 2 and 'must be >= 1' in bad.stderr
