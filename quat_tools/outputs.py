"""
The outputs of attitude_node, free of ROS: which are on, and their serialized messages.

``OUTPUTS`` lists every output once: its name (the node's relative topic name, the bag
tool's topic), its message type, what it is published for (a new attitude, or a rotated
vector), the parameter that switches it, and its encoders for one message and for a block
of rows, side by side. ``OutputPolicy`` applies the parameters: the node publishes the
(name, bytes) pairs that ``messages`` returns for an engine Output, and the bag tool stores
the rows that ``rows`` returns for a batch, so both give the same bytes.
"""

from typing import NamedTuple

import numpy as np

from . import conversions as conv, core


class OutputKind(NamedTuple):
    """One output: its definition (see the module docstring)."""

    name: str
    msgtype: str
    of: str                 # 'attitude' or 'vector': the outputs it is published with
    switch: str             # the bool parameter that turns it on ('' : always on)
    description: str
    encode: object          # encode(output, frame) -> bytes, for one engine Output
    encode_rows: object     # encode_rows(batch, rows, frame) -> (n, L) uint8, for a block


OUTPUTS = (
    OutputKind('attitude', 'geometry_msgs/msg/QuaternionStamped', 'attitude', '',
               'the attitude: unit, sign-continuous, the input stamp, frame_id base_frame',
               lambda o, frame: conv.encode_quaternion_stamped(o.stamp_ns, frame, o.attitude),
               lambda b, rows, frame: conv.encode_quaternion_stamped_rows(
                   b.stamps[rows], frame, b.attitude[rows])),
    OutputKind('rpy', 'geometry_msgs/msg/Vector3Stamped', 'attitude', 'publish_rpy',
               'continuous multi-turn roll, pitch, yaw (x, y, z) in rad',
               lambda o, frame: conv.encode_vector3_stamped(o.stamp_ns, frame, o.rpy),
               lambda b, rows, frame: conv.encode_vector3_stamped_rows(
                   b.stamps[rows], frame, b.rpy[rows])),
    OutputKind('attitude_matrix', 'std_msgs/msg/Float64MultiArray', 'attitude',
               'publish_matrix', 'R row-major, layout rows/cols 3x3, strides 9, 3',
               lambda o, frame: conv.encode_matrix_3x3(o.matrix),
               lambda b, rows, frame: conv.encode_matrix_3x3_rows(
                   core.to_matrix(b.attitude[rows], assume_unit=True).reshape(-1, 9))),
    OutputKind('vector_rotated', 'geometry_msgs/msg/Vector3Stamped', 'vector', '',
               'the rotated vector, the input stamp, frame_id base_frame',
               lambda o, frame: conv.encode_vector3_stamped(o.stamp_ns, frame, o.vector),
               lambda b, rows, frame: conv.encode_vector3_stamped_rows(
                   b.stamps[rows], frame, b.vector[rows])),
)
NAMES = tuple(o.name for o in OUTPUTS)
BY_NAME = {o.name: o for o in OUTPUTS}


class OutputGroup(NamedTuple):
    """Rows of a batch and their outputs: ``parts[p]`` (n, L_p) uint8 goes to ``names[p]``."""

    names: tuple
    rows: np.ndarray        # (n,) indices into the batch
    parts: tuple


class OutputPolicy:
    """The outputs that are on, and their frame, under a Settings (quat_tools.parameters)."""

    def __init__(self, settings):
        self.frame = settings.base_frame
        on = [o for o in OUTPUTS if not o.switch or getattr(settings, o.switch)]
        self.of_attitude = tuple(o for o in on if o.of == 'attitude')
        self.of_vector = tuple(o for o in on if o.of == 'vector')

    @property
    def names(self):
        """Return the names of the outputs that are on."""
        return tuple(o.name for o in self.of_attitude + self.of_vector)

    def messages(self, out):
        """Return [(output name, serialized message)] for one engine Output, in order."""
        kinds = self.of_attitude if out.vector is None else self.of_vector
        return [(o.name, o.encode(out, self.frame)) for o in kinds]

    def rows(self, batch):
        """Return the OutputGroups of a batch (attitude rows, then vector rows)."""
        groups = []
        for mask, kinds in ((~batch.is_vector, self.of_attitude),
                            (batch.is_vector, self.of_vector)):
            rows = np.flatnonzero(mask)
            if len(rows) and kinds:
                groups.append(OutputGroup(tuple(o.name for o in kinds), rows,
                                          tuple(o.encode_rows(batch, rows, self.frame)
                                                for o in kinds)))
        return groups
