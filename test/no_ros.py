"""
A pytest plugin that makes this interpreter a machine without ROS.

rclpy and the ROS message packages cannot be imported. ``pytest -p no_ros -m "not ros"``
(with test/ on PYTHONPATH) proves that the ROS-free part of the suite collects and runs
without them.
"""

import importlib.abc
import sys

BLOCKED = frozenset({
    'rclpy', 'rcl_interfaces', 'rosidl_runtime_py', 'builtin_interfaces', 'geometry_msgs',
    'sensor_msgs', 'std_msgs', 'std_srvs', 'diagnostic_msgs', 'nav_msgs', 'rosgraph_msgs',
    'tf2_msgs', 'ament_index_python'})


class _NoRos(importlib.abc.MetaPathFinder):
    """Refuses every module of a ROS package, as a plain Python install would."""

    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in BLOCKED:
            raise ModuleNotFoundError(f'No module named {name!r} (no ROS here)', name=name)
        return None


for _name in [m for m in sys.modules if m.split('.')[0] in BLOCKED]:
    del sys.modules[_name]
sys.meta_path.insert(0, _NoRos())
