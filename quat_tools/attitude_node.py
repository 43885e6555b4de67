"""
attitude_node: one sign-continuous attitude stream, whichever input moved it.

ROS glue only: the parameters are the table of quat_tools.parameters (declared here with
descriptors derived from it), the inputs and their rules quat_tools.inputs and
quat_tools.engine, the outputs quat_tools.outputs, the mathematics quat_tools.core; this
module subscribes, feeds the engine, publishes what it returns, and reports. Run it with
``ros2 run quat_tools attitude_node`` (after colcon build) or ``attitude_node`` (after
pip install), with the usual ``--ros-args`` for remapping, namespaces and parameters.
"""

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
import rclpy
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNodeMixin, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter as RosParameter
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSPolicyKind, QoSProfile,
                       ReliabilityPolicy)
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
from std_srvs.srv import Trigger

from .engine import AttitudeEngine, Ignored, Queued, Rejected
from .inputs import INPUTS
from .outputs import OutputPolicy, OUTPUTS
from .parameters import BY_NAME, ParameterError, PARAMETERS, Settings
from .ros_types import message_class, MissingMessages
from .stopping import StopRequest

# Inputs and outputs are subscribed and published under their relative names
# (quat_tools.inputs, quat_tools.outputs), so that namespaces and remapping work.
TOPIC_DIAGNOSTICS = '/diagnostics'     # absolute by convention (diagnostic_aggregator)
SERVICE_RESET = '~/reset'
SERVICE_TARE = '~/tare'
SERVICE_CAPTURE = '~/capture_gyro_bias'
# a capture with no result this long (wall time) after its duration has failed
CAPTURE_GRACE_S = 5.0

# static transforms as tf2 subscribes to them: every transient-local publisher's latched
# message arrives however late this node starts
LATCHED = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                     depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL)
RCLError = _rclpy.RCLError     # what rcl raises, e.g. for --ros-args it cannot parse
WARN_PERIOD_S = 1.0
DIAGNOSTICS_PERIOD_S = 1.0
EXPIRE_PERIOD_S = 0.01
# before waiting vectors are judged, at most this many received messages are processed;
# a node that has more still waiting is busy, and judges at a later tick
DRAIN_LIMIT = 1000              # about 10 ms of work, one expiry tick

_TYPES = {'string': ParameterType.PARAMETER_STRING, 'bool': ParameterType.PARAMETER_BOOL,
          'integer': ParameterType.PARAMETER_INTEGER,
          'double': ParameterType.PARAMETER_DOUBLE,
          'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY}


def descriptor(p):
    """
    Return the ParameterDescriptor of a quat_tools.parameters.Parameter.

    The table's check is the one validator, at start and at run time, so the node refuses
    exactly what attitude_tool refuses and with the same reason: the choices or range go
    into ``additional_constraints`` in words, not into rclpy's ``floating_point_range``
    (which rclpy would check first, with its own reason, and which cannot say ``> 0``),
    and typing is dynamic (the table takes ``1`` for a double, as ``-p imu_max_dt:=1``
    gives it; a string where a number belongs is refused by the table).
    """
    return ParameterDescriptor(
        description=p.description, type=_TYPES[p.kind], read_only=p.read_only,
        additional_constraints=p.constraints(), dynamic_typing=True)


def _ros_value(value):
    return list(value) if isinstance(value, tuple) else value


def _raw_publish(publisher):
    """
    Return a function publishing serialized bytes on an rclpy publisher.

    ``Publisher.publish`` tests the message's type and enters the handle's guard on every
    call (about 1 us here); the node publishes only bytes, from its one thread, while the
    node exists, so it calls the handle's ``publish_raw`` itself where rclpy has one.
    """
    raw = getattr(publisher.handle, 'publish_raw', None)
    return raw if raw is not None else publisher.publish


class AttitudeNode(LifecycleNodeMixin, Node):
    """
    The attitude of {B} in {A} as one sign-continuous stream, whichever input moved it.

    Keyword arguments are passed to rclpy's Node (a ``context``,
    ``parameter_overrides``, ...). Invalid parameters raise ParameterError.

    With ``lifecycle:=true`` a managed node (rclpy.lifecycle, services
    ``~/change_state``, ``~/get_state``, ...; events on ``~/transition_event``): it
    starts unconfigured with no subscription and no publisher; configure validates the
    parameters and creates them (a refused value fails the transition with its reason,
    and the node stays unconfigured), activate starts taking inputs and publishing,
    deactivate stops (inputs received meanwhile are counted as ``inactive``, not
    applied), cleanup removes everything (the next configure starts afresh from
    initial_attitude), shutdown ends in finalized. Without it the node is configured and
    active from the start, as an unmanaged node.
    """

    def __init__(self, node_name='attitude_node', **kwargs):
        Node.__init__(self, node_name, **kwargs)
        for p in PARAMETERS:
            self.declare_parameter(p.name, _ros_value(p.default), descriptor(p))
        self._settings = None           # None: unconfigured (no subscription, no output)
        self._active = False
        # what _configure creates, for _deconfigure to destroy (as far as it got)
        self._publishers_made, self._subscriptions_by_topic = [], {}
        self._services_made, self._timers_made, self._jump_handle = [], [], None
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self._managed = self.get_parameter('lifecycle').value is True
        if self._managed:
            LifecycleNodeMixin.__init__(self, enable_communication_interface=True)
            self.get_logger().info(
                f'unconfigured: {self.get_fully_qualified_name()} is a managed node '
                '(lifecycle:=true); it takes and publishes nothing until configured and '
                'activated (~/change_state)')
        else:
            self._configure(self._read_settings())
            self._active = True

    def _read_settings(self):
        """Return the Settings of the parameters' values now (ParameterError if refused)."""
        return Settings(**{p.name: self.get_parameter(p.name).value for p in PARAMETERS})

    def _configure(self, settings):
        """Create the engine, the publishers, subscriptions, services and timers."""
        self._settings = settings
        # vectors expire only once what was received is processed (_on_expire)
        self._engine = AttitudeEngine(self._settings, expire_on_input=False)
        self._policy = OutputPolicy(self._settings)
        self._warned = {}
        self._outputs = 0             # attitude outputs published
        self._vector_outputs = 0      # rotated vectors published
        self._inactive = dict.fromkeys(INPUTS, 0)   # received while inactive, not applied
        self._outputs_at_last_report = 0
        self._rejected_at_last_report = 0
        self._last_report = time.monotonic()

        qos = self._qos()
        # every output has its publisher, so that switching one on at run time works;
        # one of a message package that is not installed (tf2_msgs) only if it is on
        self._output_publishers = {}
        self._missing_outputs = {}
        for o in OUTPUTS:
            try:
                cls = message_class(o.msgtype, f'{o.switch or o.name}')
            except MissingMessages as exc:
                if o.switch and getattr(self._settings, o.switch):
                    self._deconfigure()
                    raise
                self._missing_outputs[o.switch] = str(exc)
                continue
            publisher = self.create_publisher(
                cls, o.topic, qos, event_callbacks=self._publisher_events(o.topic))
            self._publishers_made.append(publisher)
            self._output_publishers[o.name] = _raw_publish(publisher)
        self._pub_diagnostics = self.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, 10)
        self._publishers_made.append(self._pub_diagnostics)
        # Inputs are taken serialized and decoded by the engine (quat_tools.conversions):
        # several times cheaper than rclpy's conversion of message objects.
        self._input_callbacks = {name: self._input_callback(name) for name in INPUTS}
        for name, source in INPUTS.items():
            if not source.subscribed(self._settings):
                continue
            try:
                cls = message_class(source.msgtype_for(self._settings),
                                    f'the {name} input under orientation_type '
                                    f'{self._settings.orientation_type}')
            except MissingMessages:
                self._deconfigure()
                raise
            topic = source.topic or name
            self._subscriptions_by_topic[name] = self.create_subscription(
                cls, topic, self._input_callbacks[name], LATCHED if source.latched else qos,
                raw=True, event_callbacks=self._subscription_events(topic))
        self._services_made = [
            self.create_service(Trigger, SERVICE_RESET, self._on_reset),
            self.create_service(Trigger, SERVICE_TARE, self._on_tare),
            self.create_service(Trigger, SERVICE_CAPTURE, self._on_capture)]
        self._capture_deadline = None
        self._capture_status = 'none run'
        self._timers_made = [
            self.create_timer(DIAGNOSTICS_PERIOD_S, self._on_diagnostics),
            # waiting vectors expire on the node clock even when no message comes
            self.create_timer(EXPIRE_PERIOD_S, self._on_expire)]
        self._jump_handle = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1),
                          on_clock_change=True),
            post_callback=self._on_clock_jump)
        self.get_logger().info(
            f'ready: {self.get_fully_qualified_name()} at attitude '
            f'{self._engine.attitude.tolist()} (increments in the '
            f'{self._settings.increment_frame} frame, QoS '
            f'{self._settings.qos_reliability}/{self._settings.qos_history})')
        if self._settings.output_convention == 'ned_frd':
            self.get_logger().info(
                'output_convention ned_frd: attitude, rpy, attitude_matrix, angular_velocity, '
                'vector_rotated, acceleration_world and attitude_imu are in NED / FRD; /tf '
                'stays REP 103 (ENU / FLU), as tf2 requires')

    def _deconfigure(self):
        """Destroy what _configure created (as far as it got); the node is unconfigured."""
        for publisher in self._publishers_made:
            self.destroy_publisher(publisher)
        for subscription in self._subscriptions_by_topic.values():
            self.destroy_subscription(subscription)
        for service in self._services_made:
            self.destroy_service(service)
        for timer in self._timers_made:
            self.destroy_timer(timer)
        if self._jump_handle is not None:
            self._jump_handle.unregister()
        self._publishers_made, self._subscriptions_by_topic = [], {}
        self._services_made, self._timers_made, self._jump_handle = [], [], None
        self._output_publishers = {}
        self._settings = None
        self._active = False

    # -- lifecycle (lifecycle:=true) --------------------------------------------------

    def on_configure(self, state):
        """Validate the parameters and create the node's entities; FAILURE with the reason."""
        try:
            self._configure(self._read_settings())
        except (ParameterError, MissingMessages) as exc:
            self.get_logger().error(f'configure failed, still unconfigured: {exc}')
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        """Start taking inputs and publishing."""
        self._active = True
        self.get_logger().info('active: inputs are applied and outputs published')
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        """Stop: inputs are counted as inactive, nothing is published."""
        self._active = False
        self.get_logger().info('inactive: inputs are counted, not applied; no output')
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state):
        """Remove every entity; the next configure starts from initial_attitude."""
        self._deconfigure()
        self.get_logger().info('unconfigured (cleanup): the attitude is reset')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        """Remove every entity: finalized."""
        self._deconfigure()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state):
        """Remove every entity after an error in a transition: unconfigured."""
        self._deconfigure()
        return TransitionCallbackReturn.SUCCESS

    # -- parameters ------------------------------------------------------------------

    def _on_set_parameters(self, params):
        changes = {p.name: p.value for p in params if p.name in BY_NAME}
        try:
            if self._settings is None:      # unconfigured: each value on its own
                for name, value in changes.items():
                    BY_NAME[name].check(value)
            else:
                self._settings.replace(**changes)
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if self._settings is None:
            return SetParametersResult(successful=True)
        for name, value in changes.items():
            if value is True and name in self._missing_outputs:
                return SetParametersResult(successful=False,
                                           reason=self._missing_outputs[name])
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params):
        changes = {p.name: p.value for p in params if p.name in BY_NAME}
        if not changes or self._settings is None:    # unconfigured: read at configure
            return
        self._settings = self._settings.replace(**changes)
        self._engine.configure(self._settings)
        self._policy = OutputPolicy(self._settings, self._policy.gate, self._policy.rates)
        self.get_logger().info(f'parameters changed: {changes}')

    def _qos(self):
        reliability = {'reliable': ReliabilityPolicy.RELIABLE,
                       'best_effort': ReliabilityPolicy.BEST_EFFORT}
        history = {'keep_all': HistoryPolicy.KEEP_ALL, 'keep_last': HistoryPolicy.KEEP_LAST}
        return QoSProfile(
            reliability=reliability[self._settings.qos_reliability],
            history=history[self._settings.qos_history],
            depth=self._settings.qos_depth, durability=DurabilityPolicy.VOLATILE)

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
        publish = self._publish
        inactive = self._inactive

        def callback(raw):
            if not self._active:
                inactive[topic] += 1         # received while inactive: not applied
                return
            try:
                out = feed(topic, raw, now)
            except Ignored:
                return                      # not for this node (counted as ignored)
            except Queued:
                return                      # a vector waiting for a later attitude
            except Rejected as rejection:
                self._warn(rejection)
                return
            if out is None:
                return                      # a magnetometer sample for the next imu one
            if out.time_jump:
                self.get_logger().info(
                    f"'{topic}' jumped back in time by more than time_jump_threshold "
                    f'({self._settings.time_jump_threshold:g} s): the source '
                    'restarted; reset to initial_attitude')
            publish(out)
            if self._engine.capture_result is not None:
                self._finish_capture(*self._engine.take_capture_result())
            if self._engine.tare_result is not None:
                tare, q, count = self._engine.tare_result
                self._engine.tare_result = None
                self.get_logger().info(f'~/tare: tared by the mean of {count} attitudes: '
                                       f'T = {tare.tolist()}; the attitude is now {q.tolist()}')
            if self._engine.vectors.released:  # vectors this attitude released
                for vector in self._engine.take_released():
                    publish(vector)
        return callback

    def _publish(self, out):
        """Publish the messages of one engine Output and count it."""
        publishers = self._output_publishers
        for name, message in self._policy.messages(out, self._now_ns):
            publishers[name](message)
        if out.vector is None:
            self._outputs += 1
        else:
            self._vector_outputs += 1

    def _on_expire(self):
        """
        Judge the waiting vectors' vector_timeout, once every received message is processed.

        An executor takes the topics' backlogs in an order of its own (a whole topic's at a
        time), so a vector's attitude may have been received and still wait in DDS while
        the vector's time runs out. The messages received so far are taken here first,
        through the same callbacks; only a node that has caught up judges, so what was
        received is never rejected because the node was busy.
        """
        if not self._engine.vectors.pending:
            return
        if not self._drain():
            return                          # still busy: judged at a later tick
        for rejection in self._engine.expire(self._now_ns()):
            self._warn(rejection)

    def _drain(self):
        """Process the messages received and not taken yet; return False past DRAIN_LIMIT."""
        left = DRAIN_LIMIT
        for name, subscription in self._subscriptions_by_topic.items():
            callback = self._input_callbacks[name]
            while True:
                with subscription.handle:
                    taken = subscription.handle.take_message(subscription.msg_type, True)
                if taken is None:
                    break
                callback(taken[0])
                left -= 1
                if not left:
                    return False
        return True

    def _now_ns(self):
        return self.get_clock().now().nanoseconds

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
        self._policy.reset()
        response.success = True
        response.message = f'reset to initial_attitude {q.tolist()}'
        self.get_logger().info(f'~/reset: {response.message}')
        return response

    def _on_tare(self, request, response):
        mode = self._settings.tare_mode
        window = self._settings.tare_window
        zeroed = 'the yaw (roll and pitch kept)' if mode == 'yaw' else 'the whole attitude'
        response.success = True
        if window > 0.0:
            self._engine.tare(mode, window)
            response.message = (f'tare started: {zeroed} of the mean attitude of the next '
                                f'{window:g} s (tare_window), applied then')
        else:
            tare, q = self._engine.tare(mode)
            response.message = (f'tared {zeroed}: from the next output on, every output is '
                                f'T q with T = {tare.tolist()}; the attitude is now '
                                f'{q.tolist()}')
        self.get_logger().info(f'~/tare: {response.message}')
        return response

    def _on_capture(self, request, response):
        if self._engine.capture is not None:
            response.success = False
            response.message = 'a gyro bias capture is already running'
            return response
        duration = self._settings.bias_capture_duration
        self._engine.start_capture(duration, self._settings.bias_capture_max_std)
        self._capture_deadline = time.monotonic() + duration + CAPTURE_GRACE_S
        self._capture_status = 'running'
        response.success = True
        response.message = (f'capture started: the mean of {duration:g} s of gyro samples '
                            'becomes gyro_bias (integration goes on with the old bias)')
        self.get_logger().info(f'~/capture_gyro_bias: {response.message}')
        return response

    def _finish_capture(self, bias, message):
        self._capture_deadline = None
        self._capture_status = message
        if bias is None:
            self.get_logger().warning(f'gyro bias capture failed: {message}')
            return
        result = self.set_parameters([RosParameter(
            'gyro_bias', RosParameter.Type.DOUBLE_ARRAY, bias.tolist())])[0]
        if not result.successful:
            self._capture_status = f'{message}; refused: {result.reason}'
        self.get_logger().info(f'gyro bias capture: {self._capture_status}')

    def _state_name(self):
        if not self._managed:
            return 'active (unmanaged)'
        return 'active' if self._active else 'inactive'

    def _on_clock_jump(self, jump):
        if jump.delta.nanoseconds < 0:
            self._engine.clock_jumped_back()
            self._policy.reset()
            self.get_logger().info(
                f'the clock jumped back by {-jump.delta.nanoseconds * 1e-9:.3f} s '
                '(sim time restarted): reset to initial_attitude')

    def _on_diagnostics(self):
        now = time.monotonic()
        if self._capture_deadline is not None and now > self._capture_deadline:
            self._engine.capture = None
            self._finish_capture(None, 'no (or too few) gyro samples arrived within '
                                 'bias_capture_duration; gyro_bias unchanged')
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
        if not self._active:
            status.level = DiagnosticStatus.WARN
            status.message = 'inactive (lifecycle): inputs are counted, not applied'
        elif recent:
            status.level = DiagnosticStatus.WARN
            status.message = f'{recent} input messages rejected in the last {period:.1f} s'
        else:
            status.level = DiagnosticStatus.OK
            status.message = 'all recent input accepted'
        values = []
        for topic in INPUTS:
            s = stats[topic]
            values += [(f'{topic} received', s.received), (f'{topic} accepted', s.accepted),
                       (f'{topic} rejected', s.rejected), (f'{topic} ignored', s.ignored),
                       (f'{topic} queued', s.queued),
                       (f'{topic} time jumps', s.time_jumps),
                       (f'{topic} zero stamps', s.zero_stamps),
                       (f'{topic} inactive', self._inactive[topic])]
            values += [(f'{topic} rejected ({reason})', n)
                       for reason, n in sorted(s.by_reason.items())]
            if s.last_rejection:
                values.append((f'{topic} last rejection', s.last_rejection))
        fusion = self._engine.fusion
        if fusion is not None:
            values += [(f'fusion {key}', n) for key, n in fusion.counts.items()]
            values.append(('fusion gyro bias (rad/s)', [round(b, 6) for b in fusion.bias]))
            if fusion.iron is not None:
                values += [(f'fusion {key}', v) for key, v in fusion.iron.status()]
        values += [('state', self._state_name()),
                   ('gyro bias capture', self._capture_status),
                   ('tare', list(self._engine.tare_quaternion)),
                   ('time jumps', self._engine.time_jumps),
                   ('output rate (Hz)', f'{rate:.1f}'), ('outputs', self._outputs),
                   ('vector outputs', self._vector_outputs)]
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values]
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [status]
        self._pub_diagnostics.publish(msg)


def spin(node, should_stop=None):
    """
    Spin a node with the EventsExecutor until shutdown (Ctrl-C, SIGTERM) or should_stop().

    ``EventsExecutor.spin()`` is broken in the Jazzy wheels (it busy-loops and dispatches
    nothing), so it is driven with spin_once, which also returns for rclpy's shutdown. A
    signal may shut the context down between the check and spin_once, which then raises
    (ExternalShutdownException, or rcl's "context is not valid" as an RCLError): that is
    the end of the spin too.
    """
    executor = EventsExecutor(context=node.context)
    executor.add_node(node)
    try:
        while node.context.ok() and not (should_stop and should_stop()):
            try:
                executor.spin_once(timeout_sec=0.1)
            except (ExternalShutdownException, RCLError):
                if node.context.ok():
                    raise                   # not a shutdown: a real error
                break
    finally:
        executor.remove_node(node)
        executor.shutdown()


def main(args=None, stop=None):
    """
    Run attitude_node until Ctrl-C or SIGTERM; exit code 0 on a clean stop.

    stop: the StopRequest (quat_tools.node_main) that the console script set before its
    imports; None: set here. rclpy's signal handlers are not installed: a signal asks the
    spin loop to stop, then the executor, the node and the context are shut down in that
    order. Arguments rcl cannot parse (``--ros-args``), arguments that are not ROS
    arguments (the node takes none of its own) and refused parameters are one line on
    stderr and exit code 2.
    """
    stop = stop or StopRequest.install()
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:
        reason = str(exc).split(', at /')[0]          # rcl appends its source locations
        print(f'attitude_node: invalid arguments: {reason}', file=sys.stderr, flush=True)
        return 2
    unknown = remove_ros_args(sys.argv if args is None else args)[1:]
    if unknown:
        print(f'attitude_node: unrecognized arguments: {" ".join(unknown)} (it takes none '
              'of its own: parameters and remappings go after --ros-args)', file=sys.stderr,
              flush=True)
        rclpy.try_shutdown()
        return 2
    node = None
    try:
        if not stop.requested():
            node = AttitudeNode()
            spin(node, stop.requested)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ParameterError, ParameterException) as exc:
        print(f'attitude_node: invalid parameters: {exc}', file=sys.stderr, flush=True)
        return 2
    except MissingMessages as exc:
        print(f'attitude_node: {exc}', file=sys.stderr, flush=True)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
