"""
quat_tools.core: the ROS-free attitude mathematics of MATH 2.6 (numpy only).

Conventions, the same in every function:

- A quaternion is an array of shape ``(..., 4)``, scalar-first ``[w, x, y, z]`` =
  ``[eta, eps1, eps2, eps3]`` (the source's order). ROS messages are ``x, y, z, w``; the
  reordering happens in ``quat_tools.conversions`` only, never here.
- A rotation matrix is ``(..., 3, 3)`` with ``A_P = R B_P``: R is the attitude of the body
  frame {B} in the base frame {A}. Vectors are ``(..., 3)``.
- Functions accept array-likes, broadcast over leading dimensions, return new float64
  arrays and never modify their inputs.
- q and -q are the same rotation (the double cover). Conversions that must pick one
  (from_matrix) return the canonical sign: ``w > 0``, or when ``w == 0`` the first
  nonzero of x, y, z positive. Streams (make_continuous, compose, AttitudeTracker) never
  use the canonical sign: they stay continuous, ``dot(q_k, q_{k-1}) >= 0``; at a tie
  (``|dot| <= 1e-12``, a step of 180 degrees) the candidate is kept as it is.
- Bad input raises: InvalidQuaternionError / InvalidRotationError (both ValueError), with
  the measured evidence in the message. Nothing is silently guessed.
"""

from ._algebra import (canonical, conjugate, inverse, left_matrix, multiply, norm, normalize,
                       right_matrix)
from ._backend import backend
from ._convert import (from_axis_angle, from_matrix, from_rpy, is_rotation, rotate,
                       to_axis_angle, to_matrix, to_rpy)
from ._errors import (InvalidInputError, InvalidQuaternionError, InvalidRotationError,
                      QuatToolsError)
from ._interp import (angular_velocity, AttitudeHistory, ExtrapolationError, interpolate,
                      rates_between, slerp)
from ._mean import mean
from ._rpy import continuous_rpy, unwrap
from ._streams import compose, make_continuous
from ._tracker import AttitudeTracker

__all__ = [
    'AttitudeHistory', 'AttitudeTracker', 'backend', 'ExtrapolationError', 'InvalidInputError',
    'InvalidQuaternionError', 'InvalidRotationError', 'QuatToolsError', 'angular_velocity',
    'canonical', 'compose', 'conjugate', 'continuous_rpy', 'from_axis_angle', 'from_matrix',
    'from_rpy', 'interpolate', 'inverse', 'is_rotation', 'left_matrix', 'make_continuous',
    'mean', 'multiply', 'norm', 'normalize', 'rates_between', 'right_matrix', 'rotate', 'slerp',
    'to_axis_angle',
    'to_matrix', 'to_rpy', 'unwrap',
]
