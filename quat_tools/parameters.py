"""
The parameters of attitude_node and attitude_tool: one table, free of ROS.

Every parameter is one ``Parameter`` row of ``PARAMETERS``: its name, default, type,
description, choices or range, whether it is read-only, and who uses it (``engine``: the
input rules; ``outputs``: what is published and how; ``node``: the live node only, such as
its QoS). Everything else is derived from this table:

- the node's parameter descriptors (``attitude_node``),
- ``Settings``, the validated values the engine and the outputs read,
- the validation itself (``Parameter.check``; one ``ParameterError`` with the reason), so
  the node, at start and at run time, and ``attitude_tool -p`` accept and refuse exactly
  the same values with the same reason,
- the parsing of ``-p name:=value`` on attitude_tool's command line (``parse_assignment``),
- ``config/attitude_node.yaml`` (``yaml_text``; a test proves the file equals it).
"""

from dataclasses import dataclass
import importlib.util
import math
import re

from .inputs import ORIENTATION_TYPES

ENGINE, OUTPUTS, NODE, SERVICES = 'engine', 'outputs', 'node', 'services'
KINDS = ('string', 'bool', 'integer', 'double', 'double_array')


class ParameterError(ValueError):
    """A parameter value that is refused; the message is the reason, ``name`` the parameter."""

    def __init__(self, name, reason):
        super().__init__(reason)
        self.name = name


@dataclass(frozen=True)
class Range:
    """An interval of numbers; ``low_open``/``high_open``: that end is excluded."""

    low: float
    high: float
    low_open: bool = False
    high_open: bool = False

    def __contains__(self, x):
        above = x > self.low if self.low_open else x >= self.low
        below = x < self.high if self.high_open else x <= self.high
        return above and below

    def __str__(self):
        def number(x):
            return f'{x:g}'.replace('e+0', 'e').replace('e+', 'e')
        return (f"{'(' if self.low_open else '['}{number(self.low)}, {number(self.high)}"
                f"{')' if self.high_open else ']'}")


@dataclass(frozen=True)
class Parameter:
    """One parameter: the single definition of its name, type, default and constraints."""

    name: str
    default: object
    kind: str
    description: str
    used_by: str
    choices: tuple = ()
    bounds: Range = None
    size: int = None
    nonzero: bool = False       # a double_array that may not be all zeros
    matrix: bool = False        # a double_array of 9: a 3x3 matrix (row-major), det > 0
    read_only: bool = False
    needs: tuple = ()           # (choice, module, pip extra): a choice's optional package
    comment: str = ''           # the note beside it in config/attitude_node.yaml
    offline_note: str = ''      # why attitude_tool does not take it (node-only ones)

    @property
    def offline(self):
        """Return whether attitude_tool takes this parameter (engine and outputs do)."""
        return self.used_by != NODE

    def constraints(self):
        """Return the constraints in words ('' when there are none beyond the type)."""
        if self.choices:
            return f'one of {list(self.choices)}'
        if self.bounds is not None and not self.size:
            return f'in {self.bounds}'
        if self.size:
            within = f' in {self.bounds}' if self.bounds is not None else ''
            if self.matrix:
                return (f'{self.size} finite numbers{within}, a 3x3 matrix row-major with a '
                        'positive determinant')
            nonzero = ', not all zero' if self.nonzero else ''
            return f'{self.size} finite numbers{within}{nonzero}'
        return ''

    def check(self, value):
        """
        Return value converted to this parameter's type, or raise ParameterError.

        Integers are taken for doubles (a command line gives ``1`` for ``1.0``); booleans
        are never numbers.
        """
        if self.kind == 'string':
            if not isinstance(value, str):
                self._refuse(value, 'a string')
            if self.choices and value not in self.choices:
                self._refuse(value, f'one of {list(self.choices)}')
            for choice, module, extra in self.needs:
                if value == choice and importlib.util.find_spec(module) is None:
                    raise ParameterError(self.name, f'{self.name} {value} needs the {module} '
                                         f"package: pip install 'quat_tools[{extra}]'")
            return value
        if self.kind == 'bool':
            if not isinstance(value, bool):
                self._refuse(value, 'true or false')
            return value
        if self.kind == 'double_array':
            return self._array(value)
        number = self._number(value)
        if self.bounds is not None and not (math.isfinite(number) and number in self.bounds):
            self._refuse(value, f'finite and in {self.bounds}')
        return number

    def _number(self, value):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self._refuse(value, 'an integer' if self.kind == 'integer' else 'a number')
        if self.kind == 'integer':
            if not isinstance(value, int):
                self._refuse(value, 'an integer')
            return value
        return float(value)

    def _array(self, value):
        if isinstance(value, (str, bytes)) or not hasattr(value, '__len__'):
            self._refuse(value, f'a list of {self.size} numbers')
        items = list(value)
        if len(items) != self.size or any(
                isinstance(v, bool) or not isinstance(v, (int, float)) for v in items):
            self._refuse(value, f'a list of {self.size} numbers')
        floats = tuple(float(v) for v in items)
        if not all(map(math.isfinite, floats)) or (self.nonzero and not any(floats)):
            self._refuse(value, self.constraints())
        if self.bounds is not None and not all(v in self.bounds for v in floats):
            self._refuse(value, self.constraints())
        if self.matrix and not _determinant(floats) > 0.0:
            self._refuse(value, self.constraints())
        return floats

    def _refuse(self, value, expected):
        # sequences as lists, whichever sequence type carried them (rclpy gives arrays)
        shown = list(value) if hasattr(value, '__len__') and not isinstance(
            value, (str, bytes)) else value
        raise ParameterError(self.name, f'{self.name} must be {expected}, got {shown!r}')


def _determinant(m):
    """Return the determinant of a 3x3 matrix given as 9 floats, row-major."""
    a, b, c, d, e, f, g, h, i = m
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


IDENTITY_3X3 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)

PARAMETERS = (
    Parameter('orientation_type', 'QuaternionStamped', 'string',
              'message type of the orientation input: QuaternionStamped, or the orientation '
              'of a pose (PoseStamped, PoseWithCovarianceStamped, TransformStamped, '
              'nav_msgs Odometry), or of the base_frame -> body_frame transform in a '
              'tf2_msgs TFMessage (others ignored)', NODE, choices=tuple(ORIENTATION_TYPES),
              read_only=True, comment='or PoseStamped, Odometry, TFMessage, ... (read-only)',
              offline_note="offline, the type is read from the bag's connection"),
    Parameter('base_frame', 'world', 'string',
              'frame_id of the outputs: the base frame {A}', OUTPUTS,
              comment='frame_id of the outputs, the base frame {A}'),
    Parameter('body_frame', 'base_link', 'string',
              'the body frame {B}; a vector input with another non-empty frame_id is '
              'rejected', ENGINE, comment='the body frame {B}'),
    Parameter('increment_frame', 'body', 'string',
              'frame of increment and gyro input: body (right-multiply) or base '
              '(left-multiply)', ENGINE, choices=('body', 'base'),
              comment='body: q <- q * dq (right-multiply); base: q <- dq * q'),
    Parameter('initial_attitude', (1.0, 0.0, 0.0, 0.0), 'double_array',
              'attitude at start and after ~/reset, [w, x, y, z] (normalized)', ENGINE,
              size=4, nonzero=True, comment='[w, x, y, z], at start and after ~/reset'),
    Parameter('norm_tolerance', 0.01, 'double',
              'an input quaternion with | |q| - 1 | above this is rejected, at or below '
              'it normalized', ENGINE, bounds=Range(0.0, 1.0),
              comment='reject input quaternions with | |q| - 1 | above this'),
    Parameter('matrix_tolerance', 1e-5, 'double',
              'a rotation matrix with max |R^T R - I| above this is rejected', ENGINE,
              bounds=Range(0.0, 1.0), comment='reject matrices with max |R^T R - I| above this'),
    Parameter('matrix_order', 'row_major', 'string',
              'order of the 9 values on rotation_matrix', ENGINE,
              choices=('row_major', 'column_major'), comment='or column_major (many camera '
              'drivers)'),
    Parameter('imu_mode', 'angular_velocity', 'string',
              'angular_velocity: integrate the gyro; orientation: use Imu.orientation as an '
              'absolute attitude; fused: gyro and accelerometer (and magnetometer, '
              'use_magnetometer) fused into an attitude that does not drift (VQF, the '
              'fusion extra)', ENGINE, choices=('angular_velocity', 'orientation', 'fused'),
              needs=(('fused', 'vqf', 'fusion'),),
              comment='or orientation (Imu.orientation), fused (gyro + accelerometer)'),
    Parameter('use_magnetometer', False, 'bool',
              'imu_mode fused: take the absolute heading from the magnetic_field input '
              '(ENU, yaw 0 = x axis east); false: the heading is relative (yaw 0 at start)',
              ENGINE),
    Parameter('magnetic_declination', 0.0, 'double',
              'rad, east of true north positive: the angle from true to magnetic north; '
              'the fused heading is turned by it so that yaw is about true east',
              ENGINE, bounds=Range(-math.pi, math.pi), comment='rad, east positive'),
    Parameter('fusion_tau_acc', 3.0, 'double',
              's; imu_mode fused: time constant of the inclination correction by the '
              'accelerometer (longer: less disturbed by accelerations, slower to correct)',
              ENGINE, bounds=Range(0.0, 1000.0, low_open=True),
              comment='s, inclination correction time constant'),
    Parameter('fusion_tau_mag', 9.0, 'double',
              's; imu_mode fused: time constant of the heading correction by the '
              'magnetometer', ENGINE, bounds=Range(0.0, 1000.0, low_open=True),
              comment='s, heading correction time constant'),
    Parameter('fusion_bias_clip', 0.015, 'double',
              'rad/s; imu_mode fused: the largest gyro bias estimated (per axis); a '
              'rotation slower than this at rest cannot be told from a bias without a '
              'magnetometer, so a slow turn above it is never taken for one', ENGINE,
              bounds=Range(0.0, 1.0, low_open=True), comment='rad/s, largest gyro bias'),
    Parameter('fusion_rest_time', 0.3, 'double',
              's; imu_mode fused: how long gyro and accelerometer must be still before the '
              'sensor counts as at rest (then the gyro bias is learnt)', ENGINE,
              bounds=Range(0.0, 60.0, low_open=True), comment='s still before rest'),
    Parameter('fusion_rest_gyro', 0.0349, 'double',
              'rad/s; imu_mode fused: rest detection, the largest deviation of the gyro '
              'from its 0.2 s low-pass', ENGINE, bounds=Range(0.0, 1.0, low_open=True),
              comment='rad/s, rest detection'),
    Parameter('fusion_rest_acc', 0.5, 'double',
              'm/s^2; imu_mode fused: rest detection, the largest deviation of the '
              'accelerometer from its 0.2 s low-pass', ENGINE,
              bounds=Range(0.0, 100.0, low_open=True), comment='m/s^2, rest detection'),
    Parameter('fusion_acc_disturbance', 1.0, 'double',
              'm/s^2; imu_mode fused: an accelerometer sample whose norm differs from '
              'standard gravity by more is counted as disturbed in diagnostics (the '
              'low-pass of fusion_tau_acc weights such accelerations down)', ENGINE,
              bounds=Range(0.0, 1000.0, low_open=True), comment='m/s^2, counted disturbed'),
    Parameter('fusion_max_acc', 160.0, 'double',
              'm/s^2; imu_mode fused: an Imu message whose acceleration norm is above '
              'this (or zero) is rejected as bad_acceleration', ENGINE,
              bounds=Range(0.0, 1e6, low_open=True), comment='m/s^2, larger is rejected'),
    Parameter('fusion_mag_rejection', True, 'bool',
              "imu_mode fused: detect magnetic disturbances (the field's norm or dip off "
              'its reference) and hold the heading on the gyro meanwhile', ENGINE),
    Parameter('fusion_mag_offset_tracking', True, 'bool',
              'imu_mode fused with use_magnetometer: track a hard-iron offset that appears '
              'while the robot runs (a magnet on the body) from the turning of the field '
              'with the gyro, and take it from the field while the estimate is trusted',
              ENGINE, comment='a magnet on the robot: learnt while it turns'),
    Parameter('imu_max_dt', 1.0, 'double',
              'largest gyro integration step in s; a larger gap is rejected (and restarts '
              'dt)', ENGINE, bounds=Range(0.0, 3600.0, low_open=True),
              comment='s; a longer gyro gap is rejected and restarts dt'),
    Parameter('time_jump_threshold', 1.0, 'double',
              'a stamp older than the last one of its topic by more than this (s) resets '
              'the node (a restarted source, a bag loop); older by this or less is rejected '
              'as stale', ENGINE, bounds=Range(0.0, 1e9, low_open=True),
              comment="s; a larger jump back in a topic's stamps resets"),
    Parameter('rpy_restart_angle', math.pi / 2, 'double',
              'rad; where consecutive attitudes are more than this apart (an estimator '
              'reset, a crash), and after a reset, the continuous RPY restarts on the '
              'principal branch (pitch in [-pi/2, pi/2]) with roll and yaw the nearest to '
              'their previous values modulo a full turn; pi: only after a reset', ENGINE,
              bounds=Range(0.0, math.pi, low_open=True),
              comment='rad (90 deg); a larger step of the attitude restarts the RPY branch'),
    Parameter('vector_timing', 'stamp', 'string',
              "stamp: rotate each vector by the attitude at the vector's own stamp (SLERP "
              'between the attitudes around it; a vector newer than the newest attitude '
              'waits up to vector_timeout); latest: by the latest attitude when it arrives',
              ENGINE, choices=('stamp', 'latest'),
              comment='or latest (the latest attitude, no waiting)'),
    Parameter('attitude_history', 10.0, 'double',
              's of attitudes kept for vector_timing stamp (tf2 keeps 10 s)', ENGINE,
              bounds=Range(0.0, 3600.0, low_open=True), comment='s, for vector_timing stamp'),
    Parameter('vector_timeout', 0.1, 'double',
              's a vector newer than the newest attitude waits for a later one (the node '
              "clock; bag time offline); then it is rejected as 'future'", ENGINE,
              bounds=Range(0.0, 60.0), comment='s a vector waits for a later attitude'),
    Parameter('input_convention', 'enu_flu', 'string',
              'enu_flu: inputs are REP 103 (ENU base, FLU body); ned_frd: NED base and '
              'forward-right-down body (PX4, aerospace IMUs), converted to ENU / FLU first',
              ENGINE, choices=('enu_flu', 'ned_frd'), comment='or ned_frd (PX4, most AHRS)'),
    Parameter('output_convention', 'enu_flu', 'string',
              'enu_flu: outputs in REP 103 (ENU base, FLU body); ned_frd: attitude, rpy, '
              'matrix, angular velocity, vectors and attitude_imu in NED / FRD (PX4, '
              'MAVROS); /tf stays REP 103 either way', OUTPUTS, choices=('enu_flu', 'ned_frd'),
              comment='or ned_frd (PX4, MAVROS); /tf stays REP 103'),
    Parameter('mounting_rotation', (1.0, 0.0, 0.0, 0.0), 'double_array',
              'the sensor frame in the body frame, [w, x, y, z] (both FLU; normalized): '
              'orientations, body-frame increments and gyro rates describe the sensor',
              ENGINE, size=4, nonzero=True, comment='[w, x, y, z] of the sensor in the body'),
    Parameter('mounting_from_tf', False, 'bool',
              "true: each imu, magnetic_field and vector message's mounting is the rotation "
              'of its header.frame_id in body_frame from the static transforms (/tf_static; '
              "offline the bag's, from their bag time on), in place of mounting_rotation; "
              "a frame not known yet is rejected as 'no_mounting'", ENGINE, read_only=True,
              comment='mountings from /tf_static (read-only)'),
    Parameter('gyro_bias', (0.0, 0.0, 0.0), 'double_array',
              'rad/s in the sensor frame (of input_convention), subtracted from every gyro '
              'rate before it is integrated', ENGINE, size=3,
              comment='rad/s, subtracted from every gyro rate'),
    Parameter('magnetometer_offset', (0.0, 0.0, 0.0), 'double_array',
              'tesla, the hard-iron offset b in the sensor frame: every magnetic_field '
              'reading m is taken as magnetometer_matrix (m - b), before the mounting and '
              'the fusion (attitude_tool calibrate-magnetometer)', ENGINE, size=3,
              bounds=Range(-1.0, 1.0), comment='tesla, hard iron (calibrate-magnetometer)'),
    Parameter('magnetometer_matrix', IDENTITY_3X3, 'double_array',
              'the soft-iron correction A, 3x3 row-major: every magnetic_field reading m is '
              'taken as A (m - magnetometer_offset)', ENGINE, size=9, matrix=True,
              bounds=Range(-100.0, 100.0), comment='3x3 row-major, soft iron'),
    Parameter('accel_offset', (0.0, 0.0, 0.0), 'double_array',
              'm/s^2, the accelerometer offset o in the sensor frame: every linear '
              'acceleration a is taken as accel_matrix (a - o), before the fusion, the '
              'gravity removal and attitude_imu (attitude_tool calibrate-accelerometer)',
              ENGINE, size=3, bounds=Range(-100.0, 100.0),
              comment='m/s^2 (calibrate-accelerometer)'),
    Parameter('accel_matrix', IDENTITY_3X3, 'double_array',
              "the accelerometer's scale and misalignment correction M, 3x3 row-major: "
              'every linear acceleration a is taken as M (a - accel_offset)', ENGINE, size=9,
              matrix=True, bounds=Range(-100.0, 100.0), comment='3x3 row-major'),
    Parameter('bias_capture_duration', 2.0, 'double',
              's of gyro samples (by their stamps) that ~/capture_gyro_bias averages',
              SERVICES, bounds=Range(0.0, 3600.0, low_open=True),
              comment='s of samples ~/capture_gyro_bias averages'),
    Parameter('bias_capture_max_std', 0.02, 'double',
              'rad/s; a capture whose per-axis standard deviation is larger (the sensor '
              'moved) fails and leaves gyro_bias as it is', SERVICES,
              bounds=Range(0.0, 100.0, low_open=True),
              comment='rad/s; a capture that moved more fails'),
    Parameter('tare_mode', 'yaw', 'string',
              'what ~/tare zeroes: yaw (roll and pitch kept) or full (the whole attitude)',
              SERVICES, choices=('yaw', 'full'), comment='or full'),
    Parameter('tare_window', 0.0, 'double',
              's of attitudes (by their stamps) that ~/tare averages (core.mean) before it '
              'tares; 0: the attitude of the moment', SERVICES,
              bounds=Range(0.0, 3600.0), comment='s averaged by ~/tare; 0: one sample'),
    Parameter('publish_rpy', True, 'bool', 'publish continuous roll, pitch, yaw on rpy',
              OUTPUTS),
    Parameter('publish_matrix', True, 'bool', 'publish R on attitude_matrix', OUTPUTS),
    Parameter('publish_tf', False, 'bool',
              'broadcast the attitude on /tf (tf2_msgs/TFMessage): base_frame -> body_frame, '
              'the input stamp, translation zero', OUTPUTS),
    Parameter('reverse_tf', False, 'bool',
              'broadcast body_frame -> base_frame (the inverse) instead, for trees where the '
              'body frame already has a parent', OUTPUTS),
    Parameter('tf_max_rate', 0.0, 'double',
              'highest /tf broadcast rate in Hz (0: every attitude output; the node clock, '
              'the bag time offline); the newest attitude wins', OUTPUTS,
              bounds=Range(0.0, 1e6), comment='Hz; 0: every attitude output'),
    Parameter('publish_angular_velocity', False, 'bool',
              'publish angular_velocity (Vector3Stamped, body frame, rad/s): the constant '
              'rate from the attitude output before, with every attitude output after the '
              'first (and after a reset)', OUTPUTS),
    Parameter('publish_imu', False, 'bool',
              'publish attitude_imu (sensor_msgs/Imu): frame_id body_frame, the orientation '
              'and its covariance; the motion of an imu input, else not provided (-1)',
              OUTPUTS),
    Parameter('imu_remove_gravity', False, 'bool',
              "attitude_imu's linear_acceleration with gravity taken off (by the attitude); "
              'false: as REP 145, the specific force with gravity', OUTPUTS),
    Parameter('publish_acceleration_world', False, 'bool',
              'publish acceleration_world (Vector3Stamped, base frame, m/s^2): the '
              "imu's specific force turned into the base frame by the attitude, less "
              'gravity; with every attitude output of an imu message', OUTPUTS),
    Parameter('gravity', 9.80665, 'double',
              'm/s^2 along the base z axis: what imu_remove_gravity and acceleration_world '
              'take off (standard gravity)', OUTPUTS, bounds=Range(0.0, 100.0),
              comment='m/s^2, standard gravity'),
    Parameter('orientation_stddev', 0.01, 'double',
              'rad; the orientation error of an absolute input that carries no covariance '
              "of its own (attitude_imu's covariance after it: diag(stddev^2))", OUTPUTS,
              bounds=Range(0.0, math.pi, low_open=True),
              comment='rad, of absolute inputs without a covariance'),
    Parameter('propagate_covariance', True, 'bool',
              "attitude_imu's orientation covariance propagated (quat_tools.covariance); "
              'false: the constant diag(orientation_stddev^2)', OUTPUTS),
    Parameter('gyro_noise_density', 2e-4, 'double',
              "rad/s/sqrt(Hz); the gyro's white noise: attitude_imu's covariance grows by "
              'its square times the time integrated', OUTPUTS, bounds=Range(0.0, 1.0),
              comment='rad/s/sqrt(Hz), gyro white noise'),
    Parameter('gyro_bias_stddev', 0.005, 'double',
              "rad/s; the gyro's unknown constant bias (each axis, 1 sigma) after gyro_bias: "
              "attitude_imu's covariance grows by its square times the time squared",
              OUTPUTS, bounds=Range(0.0, 10.0), comment='rad/s, unknown gyro bias'),
    Parameter('gyro_bias_random_walk', 0.0, 'double',
              "rad/s^2/sqrt(Hz); the gyro bias's random walk K (attitude_tool noise): "
              "attitude_imu's covariance grows by K^2 t^3 / 3 on each axis (0: a constant "
              'bias only)', OUTPUTS, bounds=Range(0.0, 1.0),
              comment='rad/s^2/sqrt(Hz), bias random walk'),
    Parameter('qos_reliability', 'reliable', 'string', 'reliability of inputs and outputs',
              NODE, choices=('reliable', 'best_effort'), read_only=True,
              comment='or best_effort (read-only)'),
    Parameter('qos_history', 'keep_all', 'string',
              'history of inputs and outputs: keep_all (default: a lost increment corrupts '
              'the composed attitude for good) or keep_last', NODE,
              choices=('keep_all', 'keep_last'), read_only=True,
              comment='or keep_last (read-only)'),
    Parameter('qos_depth', 1000, 'integer',
              'queue depth of inputs and outputs (keep_last; the resource limit with '
              'keep_all)', NODE, bounds=Range(1, 1_000_000), read_only=True,
              comment='(read-only)'),
    Parameter('lifecycle', False, 'bool',
              'true: a managed (lifecycle) node: it starts unconfigured, takes and publishes '
              'nothing until configured and activated (~/change_state); false: it runs at '
              'once', NODE, read_only=True, comment='managed node (read-only)'),
)
BY_NAME = {p.name: p for p in PARAMETERS}
OFFLINE = tuple(p.name for p in PARAMETERS if p.offline)


def parameter(name):
    """Return the Parameter of a name, or raise ParameterError naming the known ones."""
    try:
        return BY_NAME[name]
    except KeyError:
        raise ParameterError(name, f'unknown parameter {name!r}; known: '
                             f'{list(BY_NAME)}') from None


class Settings:
    """
    A complete, validated set of parameter values, read as attributes.

    ``Settings(**values)`` starts from the defaults, checks every given value
    (``Parameter.check``) and raises ParameterError for the first refused one; unknown
    names are refused too. Immutable: ``replace(**changes)`` returns a new Settings.
    """

    def __init__(self, **values):
        checked = {p.name: p.default for p in PARAMETERS}
        for name, value in values.items():
            checked[name] = parameter(name).check(value)
        # the values are the instance's attributes (its __dict__ holds them and nothing
        # else): read on every message, as plain attributes they cost no lookup hook
        self.__dict__.update(checked)

    def __setattr__(self, name, value):
        raise AttributeError('Settings are immutable: use replace()')

    def __eq__(self, other):
        return isinstance(other, Settings) and self.__dict__ == other.__dict__

    def __hash__(self):
        return hash(tuple(self.__dict__.items()))

    def __repr__(self):
        changed = ', '.join(f'{n}={v!r}' for n, v in self.__dict__.items()
                            if v != BY_NAME[n].default)
        return f'Settings({changed})'

    def replace(self, **changes):
        """Return these settings with some values changed (checked as in the constructor)."""
        return Settings(**{**self.__dict__, **changes})

    def as_dict(self):
        """Return {name: value} of every parameter."""
        return dict(self.__dict__)


def offline_settings(values):
    """
    Return Settings for attitude_tool from {name: value}; ParameterError if refused.

    The node-only parameters (its QoS) have no meaning offline and are refused by name.
    """
    for name in values:
        if not parameter(name).offline:
            note = parameter(name).offline_note
            raise ParameterError(name, f'{name} is a parameter of the live node only'
                                 f"{f' ({note})' if note else ''}; offline: {list(OFFLINE)}")
    return Settings(**values)


def _ours(node):
    """Return whether a params file's node key names attitude_node (or every node)."""
    return isinstance(node, str) and node.strip().strip('/').split('/')[-1] in (
        'attitude_node', '**', '*')


def params_file_values(path):
    """
    Return {name: value} of a ROS 2 params file, as attitude_node takes it (--params-file).

    The file's node entries for attitude_node under any name or namespace (``/**``,
    ``attitude_node``, ``/**/attitude_node``), each with ``ros__parameters``; later
    entries win. ParameterError for a file that cannot be read or holds no such entry.
    """
    try:
        import yaml
    except ImportError:
        raise ParameterError(str(path), '--params-file needs PyYAML: pip install '
                             "'quat_tools[bags]'") from None
    try:
        with open(path) as f:
            tree = yaml.safe_load(f)
    except OSError as exc:
        raise ParameterError(str(path), f'{path}: cannot read the params file '
                             f'({exc.strerror or exc})') from None
    except yaml.YAMLError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else 'not YAML'
        raise ParameterError(str(path), f'{path}: not a params file ({first})') from None
    values = {}
    entries = tree.items() if isinstance(tree, dict) else ()
    found = False
    for node, body in entries:
        if not _ours(node):
            continue
        params = body.get('ros__parameters') if isinstance(body, dict) else None
        if not isinstance(params, dict):
            raise ParameterError(str(path), f'{path}: {node}: no ros__parameters mapping')
        found = True
        for name, value in params.items():
            values[str(name)] = tuple(value) if isinstance(value, list) else value
    if not found:
        raise ParameterError(str(path), f"{path}: no entry for attitude_node ('/**:' or "
                             "'attitude_node:' with ros__parameters)")
    return values


_INTEGER = re.compile(r'[-+]?[0-9]+')
_FLOAT = re.compile(r'[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?|[-+]?\.(inf|Inf|INF)'
                    r'|\.(nan|NaN|NAN)')
_TRUE, _FALSE = ('true', 'True', 'TRUE'), ('false', 'False', 'FALSE')


def _scalar(text):
    """Return a YAML scalar as rcl reads one from ``-p name:=value``."""
    text = text.strip()
    if text in _TRUE or text in _FALSE:
        return text in _TRUE
    if _INTEGER.fullmatch(text):
        return int(text)
    if _FLOAT.fullmatch(text):
        return float(text.replace('.inf', 'inf').replace('.Inf', 'inf').replace(
            '.INF', 'inf').replace('.nan', 'nan').replace('.NaN', 'nan').replace('.NAN', 'nan'))
    if len(text) >= 2 and text[0] == text[-1] and text[0] in '\'"':
        return text[1:-1]
    return text


def parse_assignment(text):
    """
    Parse ``name:=value`` as the node's ``--ros-args -p`` would; return (name, value).

    The value is YAML as rcl reads it: ``true``/``false``, integers, floats, ``[a, b, ...]``
    lists, or a string (quoted or not). Raises ParameterError for text without ``:=``.
    """
    if ':=' not in text:
        raise ParameterError(text, f'expected name:=value, got {text!r}')
    name, raw = text.split(':=', 1)
    raw = raw.strip()
    if raw.startswith('[') and raw.endswith(']'):
        inner = raw[1:-1].strip()
        items = [_scalar(v) for v in inner.split(',')] if inner else []
        if len({type(v) for v in items}) > 1:
            # as rcl: "Sequence should be of same type"; 0 and 0.0 are not
            raise ParameterError(name, f'{name}: the values of a list must be of one type, '
                                 f'got {raw} (write 0.0, not 0, among floats)')
        return name, items
    return name, _scalar(raw)


def yaml_value(value):
    """Return a value as YAML that rcl reads as its type (a float always with a dot)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, tuple):
        return '[' + ', '.join(yaml_value(v) for v in value) + ']'
    if isinstance(value, float):
        text = repr(value)
        if 'e' in text and '.' not in text:           # 1e-05: YAML 1.1 reads a string
            mantissa, exponent = text.split('e')
            return f'{mantissa}.0e{exponent}'
        return text
    return str(value)


def yaml_text():
    """Return the contents of config/attitude_node.yaml: every default, from the table."""
    lines = ['# Defaults of attitude_node; use with: --ros-args --params-file attitude_node.yaml',
             "# ('/**' matches the node under any name or namespace.) Generated from",
             '# quat_tools/parameters.py: python -m quat_tools.parameters > this file',
             '/**:', '  ros__parameters:']
    for p in PARAMETERS:
        entry = f'    {p.name}: {yaml_value(p.default)}'
        lines.append(f'{entry:<34} # {p.comment}' if p.comment else entry)
    return '\n'.join(lines) + '\n'


if __name__ == '__main__':
    print(yaml_text(), end='')
