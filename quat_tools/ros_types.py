"""
The rclpy message classes of ROS type names: the one lookup the node and replay share.

ROS-side (it imports the message packages on demand), apart from both so that neither
imports the other: ``message_class('sensor_msgs/msg/Imu')``.
"""

import importlib


class MissingMessages(Exception):
    """A message package the parameters need is not importable (e.g. tf2_msgs)."""


def message_class(msgtype, needed_for=''):
    """
    Return the rclpy message class of a type name like 'sensor_msgs/msg/Imu'.

    Raises MissingMessages, naming the package and what needs it, if it is not importable
    (or has no such type).
    """
    package, kind, name = msgtype.split('/')
    try:
        return getattr(importlib.import_module(f'{package}.{kind}'), name)
    except (ImportError, AttributeError):
        hint = (' (make install builds it into .venv; tools/build_tf2_msgs.py)'
                if package == 'tf2_msgs' else '')
        raise MissingMessages(f'{msgtype} is not available: the package {package} is not '
                              f'installed{hint}; needed for {needed_for or msgtype}') from None
