"""
quat_tools.calibration: an IMU's numbers from its own recordings (numpy only, ROS-free).

- ``allan_deviation``, ``noise_fit``: the noise of a gyro or an accelerometer at rest
  (IEEE Std 952: white noise density, bias instability, random walk).
"""

from ._allan import (AllanDeviation, allan_deviation, averaging_factors, noise_fit, NoiseFit)

__all__ = ['AllanDeviation', 'NoiseFit', 'allan_deviation', 'averaging_factors', 'noise_fit']
