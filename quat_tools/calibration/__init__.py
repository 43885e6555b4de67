"""
quat_tools.calibration: an IMU's numbers from its own recordings (numpy only, ROS-free).

- ``allan_deviation``, ``noise_fit``: the noise of a gyro or an accelerometer at rest
  (IEEE Std 952: white noise density, bias instability, random walk).
- ``fit_ellipsoid``: hard and soft iron of a magnetometer turned through many directions
  (the calibration ``f = A (m - b)``, MATLAB magcal's convention), ``coverage``.
- ``find_rests``, ``distinct_poses``, ``fit_accelerometer``: an accelerometer's offset,
  scales and misalignment from rests in six or more orientations.
- ``time_offset``, ``clock_drift``, ``frame_rotations``: how an attitude stream relates
  to a reference (clock offset and drift, body and base rotations), from the two streams
  alone (``attitude_tool compare --align``).

The commands over them are ``attitude_tool noise``, ``calibrate-magnetometer`` and
``calibrate-accelerometer`` (quat_tools.bag.calibrate); attitude_node applies the results
(the parameters ``gyro_bias``, ``gyro_noise_density``, ``gyro_bias_random_walk``,
``magnetometer_offset``, ``magnetometer_matrix``, ``accel_offset``, ``accel_matrix``).
"""

from ._accelerometer import (AccelerometerFit, distinct_poses, find_rests, fit_accelerometer,
                             Rest, TooFewRests)
from ._align import (AlignmentError, clock_drift, frame_rotations, Offset, rate_norms,
                     rotation_vectors, time_offset)
from ._allan import (allan_deviation, AllanDeviation, averaging_factors, noise_fit, NoiseFit)
from ._ellipsoid import coverage, CoverageError, EllipsoidFit, fit_ellipsoid, FITS

__all__ = ['AccelerometerFit', 'AlignmentError', 'AllanDeviation', 'CoverageError',
           'EllipsoidFit', 'FITS', 'NoiseFit', 'Offset', 'Rest', 'TooFewRests',
           'allan_deviation', 'averaging_factors', 'clock_drift', 'coverage',
           'distinct_poses', 'find_rests', 'fit_accelerometer', 'fit_ellipsoid',
           'frame_rotations', 'noise_fit', 'rate_norms', 'rotation_vectors', 'time_offset']
