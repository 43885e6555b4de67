"""
attitude_node: one sign-continuous attitude stream, whichever input moved it.

ROS glue only: messages are turned into plain values (quat_tools.conversions), the input
rules are quat_tools.engine, the mathematics is quat_tools.core. Run it with
``ros2 run quat_tools attitude_node`` (after colcon build) or ``attitude_node`` (after
pip install), with the usual ``--ros-args`` for remapping, namespaces and parameters.
"""

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
import rclpy
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSPolicyKind, QoSProfile,
                       ReliabilityPolicy)
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from . import conversions as conv
from .engine import AttitudeEngine, IMU_MODES, INPUTS, MATRIX_ORDERS, Rejected, Settings

# Relative names, so that namespaces and remapping work; the one place they are spelled.
TOPICS_IN = {
    'orientation': QuaternionStamped,
    'rotation_matrix': Float64MultiArray,
    'increment': QuaternionStamped,
    'imu': Imu,
    'vector': Vector3Stamped,
}
TOPIC_ATTITUDE = 'attitude'
TOPIC_RPY = 'rpy'
TOPIC_MATRIX = 'attitude_matrix'
TOPIC_VECTOR_OUT = 'vector_rotated'
TOPIC_DIAGNOSTICS = '/diagnostics'     # absolute by convention (diagnostic_aggregator)
SERVICE_RESET = '~/reset'

WARN_PERIOD_S = 1.0
DIAGNOSTICS_PERIOD_S = 1.0


def _descriptor(description, kind, *, read_only=False, float_range=None, int_range=None,
                choices=None, dynamic=False):
    constraints = f'one of {list(choices)}' if choices else ''
    return ParameterDescriptor(
        description=description, type=kind, read_only=read_only,
        additional_constraints=constraints, dynamic_typing=dynamic,
        floating_point_range=[FloatingPointRange(from_value=float_range[0],
                                                 to_value=float_range[1], step=0.0)]
        if float_range else [],
        integer_range=[IntegerRange(from_value=int_range[0], to_value=int_range[1], step=1)]
        if int_range else [])


_STR = ParameterType.PARAMETER_STRING
_DBL = ParameterType.PARAMETER_DOUBLE
_BOOL = ParameterType.PARAMETER_BOOL
_INT = ParameterType.PARAMETER_INTEGER
_ARR = ParameterType.PARAMETER_DOUBLE_ARRAY

# name: (default, descriptor); the defaults match config/attitude_node.yaml and Settings.
PARAMETERS = {
    'base_frame': ('world', _descriptor(
        'frame_id of the outputs: the base frame {A}', _STR)),
    'body_frame': ('base_link', _descriptor(
        'the body frame {B}; a vector input with another non-empty frame_id is rejected',
        _STR)),
    'increment_frame': ('body', _descriptor(
        'frame of increment and gyro input: body (right-multiply) or base (left-multiply)',
        _STR, choices=('body', 'base'))),
    'initial_attitude': ([1.0, 0.0, 0.0, 0.0], _descriptor(
        'attitude at start and after ~/reset, [w, x, y, z] (normalized)', _ARR,
        dynamic=True)),
    'norm_tolerance': (0.01, _descriptor(
        'an input quaternion with | |q| - 1 | above this is rejected, below it normalized',
        _DBL, float_range=(0.0, 1.0))),
    'matrix_tolerance': (1e-5, _descriptor(
        'a rotation matrix with max |R^T R - I| above this is rejected', _DBL,
        float_range=(0.0, 1.0))),
    'matrix_order': ('row_major', _descriptor(
        'order of the 9 values on rotation_matrix', _STR, choices=MATRIX_ORDERS)),
    'imu_mode': ('angular_velocity', _descriptor(
        'angular_velocity: integrate the gyro; orientation: use Imu.orientation as an '
        'absolute attitude', _STR, choices=IMU_MODES)),
    'imu_max_dt': (1.0, _descriptor(
        'largest gyro integration step in s; a larger gap is rejected (and restarts dt)',
        _DBL, float_range=(1e-9, 3600.0))),
    'time_jump_threshold': (1.0, _descriptor(
        'a stamp older than the last one of its topic by more than this (s) resets the '
        'node (a restarted source, a bag loop); older by less is rejected as stale', _DBL,
        float_range=(1e-9, 1e9))),
    'publish_rpy': (True, _descriptor('publish continuous roll, pitch, yaw on rpy', _BOOL)),
    'publish_matrix': (True, _descriptor('publish R on attitude_matrix', _BOOL)),
    'qos_reliability': ('reliable', _descriptor(
        'reliability of inputs and outputs', _STR, read_only=True,
        choices=('reliable', 'best_effort'))),
    'qos_history': ('keep_all', _descriptor(
        'history of inputs and outputs: keep_all (default: a lost increment corrupts the '
        'composed attitude for good) or keep_last', _STR, read_only=True,
        choices=('keep_all', 'keep_last'))),
    'qos_depth': (1000, _descriptor(
        'queue depth of inputs and outputs (keep_last; the resource limit with keep_all)',
        _INT, read_only=True, int_range=(1, 1_000_000))),
}
CHOICES = {'qos_reliability': ('reliable', 'best_effort'),
           'qos_history': ('keep_all', 'keep_last')}


class AttitudeNode(Node):
    """
    The attitude of {B} in {A} as one sign-continuous stream, whichever input moved it.

    Keyword arguments are passed to rclpy's Node (a ``context``,
    ``parameter_overrides``, ...).
    """

    def __init__(self, node_name='attitude_node', **kwargs):
        super().__init__(node_name, **kwargs)
        for name, (default, descriptor) in PARAMETERS.items():
            self.declare_parameter(name, default, descriptor)
        self._publish_rpy = self.get_parameter('publish_rpy').value
        self._publish_matrix = self.get_parameter('publish_matrix').value
        problem = self._problem({n: self.get_parameter(n).value for n in PARAMETERS})
        if problem:
            raise ValueError(problem)
        self._engine = AttitudeEngine(self._settings_from({}))
        self._warned = {}
        self._outputs = 0
        self._outputs_at_last_report = 0
        self._rejected_at_last_report = 0
        self._last_report = time.monotonic()

        qos = self._qos()
        self._pub_attitude = self.create_publisher(
            QuaternionStamped, TOPIC_ATTITUDE, qos,
            event_callbacks=self._publisher_events(TOPIC_ATTITUDE))
        self._pub_rpy = self.create_publisher(
            Vector3Stamped, TOPIC_RPY, qos, event_callbacks=self._publisher_events(TOPIC_RPY))
        self._pub_matrix = self.create_publisher(
            Float64MultiArray, TOPIC_MATRIX, qos,
            event_callbacks=self._publisher_events(TOPIC_MATRIX))
        self._pub_vector = self.create_publisher(
            Vector3Stamped, TOPIC_VECTOR_OUT, qos,
            event_callbacks=self._publisher_events(TOPIC_VECTOR_OUT))
        self._pub_diagnostics = self.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, 10)
        # Inputs are taken serialized and decoded by the engine (quat_tools.conversions):
        # several times cheaper than rclpy's conversion of message objects.
        self._subscriptions_by_topic = {
            topic: self.create_subscription(
                msg_type, topic, self._input_callback(topic), qos, raw=True,
                event_callbacks=self._subscription_events(topic))
            for topic, msg_type in TOPICS_IN.items()}
        self._reset_service = self.create_service(Trigger, SERVICE_RESET, self._on_reset)
        self._diagnostics_timer = self.create_timer(DIAGNOSTICS_PERIOD_S, self._on_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self._jump_handle = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1),
                          on_clock_change=True),
            post_callback=self._on_clock_jump)
        self.get_logger().info(
            f'ready: {self.get_fully_qualified_name()} at attitude '
            f'{self._engine.attitude.tolist()} (increments in the '
            f'{self._engine.settings.increment_frame} frame, QoS '
            f"{self.get_parameter('qos_reliability').value}/"
            f"{self.get_parameter('qos_history').value})")

    # -- parameters ------------------------------------------------------------------

    @staticmethod
    def _problem(values):
        """Return why the named parameter values are invalid, or None."""
        for name, choices in CHOICES.items():
            if name in values and values[name] not in choices:
                return f'{name} must be one of {list(choices)}, got {values[name]!r}'
        try:
            return Settings.from_values(values).problem()
        except (TypeError, ValueError) as exc:
            return str(exc)

    def _settings_from(self, changes):
        values = {n: self.get_parameter(n).value for n in Settings.names()}
        return Settings.from_values({**values, **changes})

    def _on_set_parameters(self, params):
        changes = {p.name: p.value for p in params if p.name in PARAMETERS}
        if 'initial_attitude' in changes and changes['initial_attitude'] is None:
            return SetParametersResult(successful=False,
                                       reason='initial_attitude must be [w, x, y, z]')
        current = {n: self.get_parameter(n).value for n in Settings.names()}
        problem = self._problem({**current, **changes})
        return SetParametersResult(successful=problem is None, reason=problem or '')

    def _after_set_parameters(self, params):
        changes = {p.name: p.value for p in params}
        self._publish_rpy = changes.get('publish_rpy', self._publish_rpy)
        self._publish_matrix = changes.get('publish_matrix', self._publish_matrix)
        engine_changes = {n: v for n, v in changes.items() if n in Settings.names()}
        if engine_changes:
            self._engine.configure(self._settings_from(engine_changes))
            self.get_logger().info(f'parameters changed: {engine_changes}')

    def _qos(self):
        reliability = {'reliable': ReliabilityPolicy.RELIABLE,
                       'best_effort': ReliabilityPolicy.BEST_EFFORT}
        history = {'keep_all': HistoryPolicy.KEEP_ALL, 'keep_last': HistoryPolicy.KEEP_LAST}
        return QoSProfile(
            reliability=reliability[self.get_parameter('qos_reliability').value],
            history=history[self.get_parameter('qos_history').value],
            depth=self.get_parameter('qos_depth').value,
            durability=DurabilityPolicy.VOLATILE)

    def _subscription_events(self, topic):
        def incompatible(event):
            policy = QoSPolicyKind(event.last_policy_kind).name
            hint = ('set qos_reliability:=best_effort to accept best-effort publishers'
                    if policy == 'RELIABILITY' else 'align the QoS of the publisher')
            self.get_logger().warning(
                f"a publisher on '{topic}' offers a QoS incompatible with this subscription "
                f'({policy}); no messages will arrive from it: {hint}',
                throttle_duration_sec=WARN_PERIOD_S)
        return SubscriptionEventCallbacks(incompatible_qos=incompatible)

    def _publisher_events(self, topic):
        def incompatible(event):
            policy = QoSPolicyKind(event.last_policy_kind).name
            self.get_logger().warning(
                f"a subscription on '{topic}' requests a QoS this publisher does not offer "
                f'({policy}): it will receive nothing; see qos_reliability',
                throttle_duration_sec=WARN_PERIOD_S)
        return PublisherEventCallbacks(incompatible_qos=incompatible)

    # -- inputs ----------------------------------------------------------------------

    def _input_callback(self, topic):
        feed = self._engine.feed
        now = self._now_ns

        def callback(raw):
            try:
                out = feed(topic, raw, now)
            except Rejected as rejection:
                self._warn(rejection)
                return
            if out.time_jump:
                self.get_logger().info(
                    f"'{topic}' jumped back in time by more than time_jump_threshold "
                    f'({self._engine.settings.time_jump_threshold:g} s): the source '
                    'restarted; reset to initial_attitude')
            if out.vector is not None:
                self._pub_vector.publish(conv.encode_vector3_stamped(
                    out.stamp_ns, self._engine.settings.base_frame, out.vector))
            else:
                self._publish_attitude(out)
        return callback

    def _now_ns(self):
        return self.get_clock().now().nanoseconds

    def _publish_attitude(self, out):
        frame = self._engine.settings.base_frame
        self._pub_attitude.publish(conv.encode_quaternion_stamped(out.stamp_ns, frame,
                                                                  out.attitude))
        if self._publish_rpy:
            self._pub_rpy.publish(conv.encode_vector3_stamped(out.stamp_ns, frame,
                                                              self._engine.rpy))
        if self._publish_matrix:
            self._pub_matrix.publish(conv.encode_matrix_3x3(self._engine.matrix_entries))
        self._outputs += 1

    def _warn(self, rejection):
        """Log a rejection, at most once a second per topic and reason, with a count."""
        key = (rejection.topic, rejection.reason)
        now = time.monotonic()
        last, suppressed = self._warned.get(key, (None, 0))
        if last is not None and now - last < WARN_PERIOD_S:
            self._warned[key] = (last, suppressed + 1)
            return
        more = f' ({suppressed} more like it since the last warning)' if suppressed else ''
        self.get_logger().warning(
            f"rejected a message on '{rejection.topic}': {rejection.reason}: "
            f'{rejection.detail}{more}')
        self._warned[key] = (now, 0)

    # -- services, timers, clock -----------------------------------------------------

    def _on_reset(self, request, response):
        q = self._engine.reset()
        response.success = True
        response.message = f'reset to initial_attitude {q.tolist()}'
        self.get_logger().info(f'~/reset: {response.message}')
        return response

    def _on_clock_jump(self, jump):
        if jump.delta.nanoseconds < 0:
            self._engine.clock_jumped_back()
            self.get_logger().info(
                f'the clock jumped back by {-jump.delta.nanoseconds * 1e-9:.3f} s '
                '(sim time restarted): reset to initial_attitude')

    def _on_diagnostics(self):
        now = time.monotonic()
        period = max(now - self._last_report, 1e-9)
        rate = (self._outputs - self._outputs_at_last_report) / period
        stats = self._engine.stats
        rejected = sum(s.rejected for s in stats.values())
        recent = rejected - self._rejected_at_last_report
        self._last_report, self._outputs_at_last_report = now, self._outputs
        self._rejected_at_last_report = rejected
        status = DiagnosticStatus()
        status.name = f'{self.get_fully_qualified_name()}: inputs'
        status.hardware_id = self.get_fully_qualified_name()
        if recent:
            status.level = DiagnosticStatus.WARN
            status.message = f'{recent} input messages rejected in the last {period:.1f} s'
        else:
            status.level = DiagnosticStatus.OK
            status.message = 'all recent input accepted'
        values = []
        for topic in INPUTS:
            s = stats[topic]
            values += [(f'{topic} received', s.received), (f'{topic} accepted', s.accepted),
                       (f'{topic} rejected', s.rejected),
                       (f'{topic} time jumps', s.time_jumps)]
            values += [(f'{topic} rejected ({reason})', n)
                       for reason, n in sorted(s.by_reason.items())]
            if s.last_rejection:
                values.append((f'{topic} last rejection', s.last_rejection))
        values += [('time jumps', self._engine.time_jumps),
                   ('output rate (Hz)', f'{rate:.1f}'), ('outputs', self._outputs)]
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values]
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [status]
        self._pub_diagnostics.publish(msg)


def spin(node, should_stop=None):
    """
    Spin a node with the EventsExecutor until shutdown (Ctrl-C, SIGTERM) or should_stop().

    ``EventsExecutor.spin()`` is broken in the Jazzy wheels (it busy-loops and dispatches
    nothing), so it is driven with spin_once, which also returns for rclpy's shutdown.
    """
    executor = EventsExecutor(context=node.context)
    executor.add_node(node)
    try:
        while node.context.ok() and not (should_stop and should_stop()):
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.remove_node(node)
        executor.shutdown()


def main(args=None):
    """Run attitude_node until Ctrl-C or SIGTERM; exit code 0 on a clean stop."""
    rclpy.init(args=args)
    node = None
    try:
        node = AttitudeNode()
        spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, ParameterException) as exc:
        print(f'attitude_node: invalid parameters: {exc}', file=sys.stderr, flush=True)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
