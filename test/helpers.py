"""ROS-free helpers of the suite: paths, the environment of child processes, attitude_tool."""

from pathlib import Path
import subprocess
import sys

from quat_tools.processes import loopback_env

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]
TOOL = str(BIN / 'attitude_tool')


def ros_env():
    """Return the environment for a child process: loopback discovery, the run's domain."""
    env = loopback_env()
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'
    return env


def tool(*args, timeout=300):
    """Run the real attitude_tool console script; return the CompletedProcess."""
    return subprocess.run([TOOL, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=ros_env())
