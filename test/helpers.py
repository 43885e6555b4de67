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


def wxyz(q):
    """Return (w, x, y, z) of a Quaternion message (rclpy's or rosbags')."""
    return (q.w, q.x, q.y, q.z)


def q_of(msg):
    """Return (w, x, y, z) of a QuaternionStamped."""
    return wxyz(msg.quaternion)


def stamp_ns(msg):
    """Return header.stamp of msg in nanoseconds."""
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def fed_one_by_one(engine, names, raws, times):
    """Feed every message with engine.feed (the node's path); return the outputs given."""
    from quat_tools.engine import Ignored
    outs = []
    for name, raw, t in zip(names, raws, times):
        try:
            o = engine.feed(name, raw, lambda t=t: t)
        except Ignored:
            continue
        if o is not None:
            outs.append(o)
    return outs


def tool(*args, timeout=300):
    """Run the real attitude_tool console script; return the CompletedProcess."""
    return subprocess.run([TOOL, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=ros_env())


_BLOCK = """
import importlib.abc
import sys


class _Blocked(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == {package!r} or name.startswith({package!r} + '.'):
            raise ModuleNotFoundError(f'No module named {{name!r}}', name=name)
        return None


sys.meta_path.insert(0, _Blocked())
"""


def without(folder, package):
    """
    Return a PYTHONPATH entry under which package cannot be imported.

    A sitecustomize.py in folder blocks it, as on a machine where it is not installed.
    """
    (Path(folder) / 'sitecustomize.py').write_text(_BLOCK.format(package=package))
    return str(folder)


def without_tf2_msgs(folder):
    """Return a PYTHONPATH entry without tf2_msgs (tools/build_tf2_msgs.py found no compiler)."""
    return without(folder, 'tf2_msgs')


def interrupt(proc, started, sig, delay, timeout=60):
    """
    Wait (bounded) until started() holds, then delay s, send sig to proc; return its stderr.

    proc is killed if it is still running at the end, whatever happened.
    """
    import time
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not started():
            time.sleep(0.01)
        assert started(), 'the run never started writing'
        time.sleep(delay)
        proc.send_signal(sig)
        return proc.communicate(timeout=timeout)[1]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
