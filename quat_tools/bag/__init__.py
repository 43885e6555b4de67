"""
attitude_node's job on rosbag2 recordings, one module a job.

Nothing here imports rclpy but ``replay``:

- ``reading``: opening bags, their input connections, blocks of messages, ``BagError``;
- ``processing``: ``process`` (a bag through the engine into a new bag) and
  ``attitude_stream`` (the same as arrays, for the figure);
- ``writer``: ``BagWriter``, bulk writing of the output bag;
- ``replay``: publishing a bag onto live topics (rclpy);
- ``plot``: the figure of a bag (matplotlib).

The third-party packages (rosbags, tqdm, matplotlib: the ``bags`` extra; rclpy: ``ros``)
are imported where they are used, through ``reading.need``, so that a missing one is a
one-line error naming the extra to install.
"""
