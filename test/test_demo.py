"""`make demo`, the newcomer's first command: it runs and its checks pass."""

import subprocess
import sys

import pytest
from ros_harness import ROOT, ros_env

pytestmark = pytest.mark.ros


def test_the_demo_checks_the_stream_the_vectors_and_tf():
    run = subprocess.run([sys.executable, '-m', 'quat_tools.demo'], capture_output=True,
                         text=True, timeout=180, env=ros_env(), cwd=ROOT)
    assert run.returncode == 0, run.stdout + run.stderr
    out = run.stdout
    assert 'sign flips in the stream: 0' in out
    assert 'continuous rpy (deg): [-0.0, -0.0, 1440.0]' in out
    # every vector rotated at its own stamp (the default vector_timing), none rejected
    (line,) = [x for x in out.splitlines() if 'vectors rotated:' in x]
    sent = line.split(' of ')[1].split(',')[0]
    assert f'vectors rotated: {sent} of {sent},' in line and int(sent) > 50
    assert 'vector rejected' not in out
    assert 'Traceback' not in run.stderr
    # the fused attitude of the built-in BROAD recording, scored against its ground truth
    rows = {line.split('  ')[1].strip(): [float(v) for v in line.split()[-3:]]
            for line in out.splitlines() if line.startswith('  gyro alone') or
            line.startswith('  fused')}
    assert len(rows) == 3, out
    gyro = rows['gyro alone (imu_mode angular_velocity)']
    six = rows['fused, no magnetometer (heading relative)']
    nine = rows['fused with the magnetometer']
    assert six[0] < 1.0 and nine[2] < 2.0 and gyro[0] > 3 * six[0]
