"""
quat_tools: attitudes converted, composed and kept continuous, for ROS 2.

``quat_tools.core`` is the ROS-free mathematics (numpy only); the ROS glue lives in its
own modules and is imported only by the node and the tools.
"""

__version__ = '0.1.0'
