"""The short version of ``make soak`` (5 s instead of 60): the same script and checks."""

import json
import subprocess
import sys

import pytest
from ros_harness import ROOT, ros_env

pytestmark = pytest.mark.ros


def test_short_soak_passes_every_check(tmp_path):
    out = tmp_path / 'soak.json'
    run = subprocess.run([sys.executable, str(ROOT / 'bench' / 'soak.py'), '--seconds', '5',
                          '--json', str(out)], capture_output=True, text=True, timeout=300,
                         env=ros_env())
    assert run.returncode == 0, run.stdout + run.stderr
    report = json.loads(out.read_text())
    assert report['lost'] == 0 and report['all_finite_unit']
    assert report['attitudes_received'] == report['attitudes_expected'] > 9000
    assert report['max_error_vs_offline'] <= 1e-9
    assert report['rss_growth_mb'] < 5.0
    assert report['node_exit_code'] == 0
    assert 'SOAK PASSED' in run.stdout
