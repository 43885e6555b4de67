"""
imu_mode fused live: the BROAD excerpt replayed into attitude_node over real DDS.

Without the magnetometer the node's stream is the one ``attitude_tool process`` writes (to
1e-12, same count, same stamps): one topic, in order. With it, each field meets the imu
sample of its stamp whichever of the two DDS delivers first (topics are not ordered among
each other), so the streams agree as well, unless a field is delivered after a later imu
sample (a backlog in the replay, as fast as it goes): then it corrects the heading late.
Measured here: 2e-6 to 0.05 degrees; held to within 1 degree in the last second and RMS.
"""

import subprocess

from bag_factory import read_bag
from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from quat_tools import sample_data
from ros_harness import BIN, q_of, ros_env, stamp_ns, unique_namespace

pytestmark = pytest.mark.ros
TOOL = str(BIN / 'attitude_tool')
SECONDS = 12.0


@pytest.fixture(scope='module')
def short_bag(tmp_path_factory):
    data = sample_data.load()
    n = int(SECONDS * float(data['sampling_rate']))
    cut = {k: (v[:n] if getattr(v, 'ndim', 0) else v) for k, v in data.items()}
    folder = tmp_path_factory.mktemp('fusion')
    return folder, cut


def replay_into_node(start_node, make_client, bag, ns, params, rate='0'):
    node = start_node(params, namespace=ns)
    client = make_client(ns, inputs=[], outputs=['attitude'])
    diagnostics = []
    client.node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, 10)
    client.wait_for_node()
    proc = subprocess.Popen([TOOL, 'replay', str(bag), '--rate', rate, '--wait-subscribers',
                             '30'], env=ros_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    client.spin_until(lambda: proc.poll() is not None, 120, 'the replay to finish')
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    return node, client, diagnostics


def angles_deg(live, offline):
    """Return the angle (degrees) between two lists of QuaternionStamped, pair by pair."""
    a = np.array([q_of(m) for m in live])
    b = np.array([q_of(m) for m in offline])
    return np.degrees(2 * np.arccos(np.minimum(np.abs((a * b).sum(axis=1)), 1.0)))


def latest_values(diagnostics, ns):
    """Return {key: value} of the newest diagnostics status of the node in ns ({}: none)."""
    for msg in reversed(diagnostics):
        for status in msg.status:
            if ns in status.name:
                return {kv.key: kv.value for kv in status.values}
    return {}


@pytest.mark.parametrize('magnetometer', [False, True])
def test_the_fused_stream_live_is_the_one_process_writes(short_bag, start_node, make_client,
                                                         magnetometer):
    folder, data = short_bag
    ns = unique_namespace('fused')
    bag = sample_data.write_bag(folder / f'bag_{ns[1:]}', data, truth=False,
                                imu_topic=f'{ns}/imu', mag_topic=f'{ns}/magnetic_field')
    params = ['-p', 'imu_mode:=fused', '-p', f'use_magnetometer:={str(magnetometer).lower()}']
    run = subprocess.run([TOOL, 'process', str(bag), str(folder / f'out_{ns[1:]}'),
                          '--imu-topic', f'{ns}/imu', '--magnetic-field-topic',
                          f'{ns}/magnetic_field', *params], capture_output=True, text=True,
                         timeout=300, env=ros_env())
    assert run.returncode == 0, run.stderr
    offline = [m for _, m in read_bag(folder / f'out_{ns[1:]}')['/attitude']]
    assert len(offline) == len(data['imu_gyr'])
    node, client, diagnostics = replay_into_node(
        start_node, make_client, bag, ns,
        {'imu_mode': 'fused', 'use_magnetometer': str(magnetometer).lower()})
    live = client.wait_for('attitude', len(offline), timeout=60)
    assert [stamp_ns(m) for m in live] == [stamp_ns(m) for m in offline]
    q_live = np.array([q_of(m) for m in live])
    q_offline = np.array([q_of(m) for m in offline])
    if not magnetometer:
        np.testing.assert_allclose(q_live, q_offline, rtol=0, atol=1e-12)
    else:
        # the same stream where the two topics arrived in the bag's order; where DDS
        # delivered a field before its imu sample (or the other way round) while the
        # heading was converging, the two differ for a while, and then agree again
        angle = angles_deg(live, offline)
        rate = float(data['sampling_rate'])
        assert angle[-int(rate):].max() < 1.0 and np.sqrt(np.mean(angle ** 2)) < 1.0

    # the executor takes each topic's backlog in an order of its own: wait for both
    client.spin_until(lambda: (latest_values(diagnostics, ns).get('imu accepted'),
                               latest_values(diagnostics, ns).get('magnetic_field received'))
                      == (str(len(offline)), str(len(offline))), 10,
                      'diagnostics counting every imu and magnetometer message')
    values = latest_values(diagnostics, ns)
    assert int(values['fusion rest']) > 0
    assert (int(values['fusion magnetic used']) > 0) == magnetometer
    # the hard-iron tracker with the magnetometer: the excerpt has no magnet, none applied
    assert ('fusion magnetic offset state' in values) == magnetometer
    if magnetometer:
        assert values['fusion magnetic offset applied'] == '0'
        assert values['fusion magnetic offset state'].startswith('not applied')
    assert int(values['magnetic_field ignored']) == (0 if magnetometer else len(offline))
    assert node.stop() == 0, node.log


def test_a_magnet_on_a_ground_robot_live_is_found_as_process_finds_it(
        tmp_path, start_node, make_client):
    # the simulated robot of test_hard_iron (turning about its vertical, a magnet from
    # 10 s): over real DDS the node applies the offset in the plane, as process does.
    # Replayed at 5x (500 messages/s each topic), not as fast as it goes: a backlog of
    # seconds hands the node fields after imu samples a turn later, which bends any
    # magnetometer fusion (measured in the engine, fields 200 samples late: 29 degrees
    # off at the end; 2 to 10 samples late: as on time)
    from test_hard_iron import planar_robot
    _, data, _ = planar_robot(seconds=50.0, on_at=10.0)
    ns = unique_namespace('magnet')
    bag = sample_data.write_bag(tmp_path / 'bag', data, truth=False, imu_topic=f'{ns}/imu',
                                mag_topic=f'{ns}/magnetic_field')
    run = subprocess.run([TOOL, 'process', str(bag), str(tmp_path / 'out'), '--imu-topic',
                          f'{ns}/imu', '--magnetic-field-topic', f'{ns}/magnetic_field',
                          '-p', 'imu_mode:=fused', '-p', 'use_magnetometer:=true'],
                         capture_output=True, text=True, timeout=300, env=ros_env())
    assert run.returncode == 0, run.stderr
    applied = int(run.stdout.split('magnetic offset applied')[1].split()[0].strip(':,'))
    assert applied > 30 * 100                       # most of the 40 s with the magnet
    offline = [m for _, m in read_bag(tmp_path / 'out')['/attitude']]
    node, client, diagnostics = replay_into_node(
        start_node, make_client, bag, ns, {'imu_mode': 'fused', 'use_magnetometer': 'true'},
        rate='5')
    live = client.wait_for('attitude', len(offline), timeout=60)
    angle = angles_deg(live, offline)
    assert angle[-100:].max() < 1.0 and np.sqrt(np.mean(angle ** 2)) < 1.0

    client.spin_until(lambda: latest_values(diagnostics, ns).get('magnetic_field received')
                      == str(len(offline)), 10, 'diagnostics counting every magnetometer message')
    values = latest_values(diagnostics, ns)
    assert values['fusion magnetic offset state'] == 'applied'
    assert values['fusion magnetic offset axes'] == '2'
    assert int(values['fusion magnetic offset applied']) > 30 * 100
    assert node.stop() == 0, node.log
