"""
Starting and stopping attitude_node as a separate process (demo, soak, benchmarks).

DDS discovery stays on this machine: every environment made here sets
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a ``ROS_DOMAIN_ID``.
"""

import os
from pathlib import Path
import signal
import subprocess
import sys


def loopback_env(domain_id='73'):
    """Return os.environ for a ROS process: loopback discovery, a domain (kept if set)."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    env.setdefault('ROS_DOMAIN_ID', str(domain_id))
    return env


def node_command(namespace, params=None):
    """Return the command line of attitude_node in a namespace, with -p parameters."""
    exe = Path(sys.executable).parent / 'attitude_node'
    cmd = [str(exe)] if exe.exists() else [sys.executable, '-m', 'quat_tools.attitude_node']
    cmd += ['--ros-args', '-r', f'__ns:={namespace}']
    for name, value in (params or {}).items():
        cmd += ['-p', f'{name}:={value}']
    return cmd


def stop(proc, timeout=60.0):
    """Stop a process with SIGINT (SIGKILL if it does not exit); return its exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
    return proc.wait(5)
