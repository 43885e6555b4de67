"""lifecycle:=true over real DDS: lifecycle_msgs' services, the counts in each state, exits."""

import signal
import time

from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import State, Transition, TransitionEvent
from lifecycle_msgs.srv import ChangeState, GetState
import numpy as np
import pytest
from quat_tools import core
from rcl_interfaces.srv import SetParameters
from rclpy.node import NodeNameNonExistentError
from rclpy.parameter import Parameter
from ros_harness import diagnostics_values, q_of, quaternion_msg

pytestmark = pytest.mark.ros
SEC = 10**9
Q1 = core.from_axis_angle([0.0, 0.0, 1.0], 0.7)
STEP = core.from_axis_angle([1.0, 0.0, 0.0], 0.2)


class Managed:
    """A test client of a managed attitude_node: its lifecycle services and its topics."""

    def __init__(self, client, namespace):
        self.c = client
        node = client.node
        self.change = node.create_client(ChangeState, f'{namespace}/attitude_node/change_state')
        self.get = node.create_client(GetState, f'{namespace}/attitude_node/get_state')
        self.set = node.create_client(SetParameters,
                                      f'{namespace}/attitude_node/set_parameters')
        self.events = []
        node.create_subscription(TransitionEvent, f'{namespace}/attitude_node/transition_event',
                                 self.events.append, 10)
        self.seen = []
        node.create_subscription(DiagnosticArray, '/diagnostics', self.seen.append, 10)
        self.namespace = namespace
        client.spin_until(lambda: self.change.service_is_ready() and self.get.service_is_ready()
                          and self.set.service_is_ready(), timeout=30,
                          what='the lifecycle services')

    def call(self, client, request):
        future = client.call_async(request)
        self.c.spin_until(future.done, timeout=15, what='a service response')
        return future.result()

    def state(self):
        return self.call(self.get, GetState.Request()).current_state.id

    def transition(self, transition_id):
        request = ChangeState.Request()
        request.transition.id = transition_id
        return self.call(self.change, request).success

    def values(self):
        return diagnostics_values(self.seen, self.namespace)

    def wait_values(self, condition, what):
        self.c.spin_until(lambda: condition(self.values()), timeout=15, what=what)


def quiet(client, seconds=0.5):
    """Spin for a while (nothing is expected to arrive)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        client.executor.spin_once(timeout_sec=0.05)


def test_lifecycle_states_counts_bad_parameter_and_cleanup(start_node, make_client):
    node = start_node({'lifecycle': True, 'norm_tolerance': -1.0}, ready=False)
    node.wait_for_log('unconfigured:')
    c = make_client(node.namespace, inputs=['orientation', 'increment'],
                    outputs=['attitude'])
    m = Managed(c, node.namespace)
    orientation, increment = c.pub['orientation'], c.pub['increment']
    assert m.state() == State.PRIMARY_STATE_UNCONFIGURED
    # unconfigured: no subscription, no publisher: nothing taken, nothing published
    quiet(c)
    assert orientation.get_subscription_count() == 0
    assert c._subs[0].get_publisher_count() == 0
    # a refused value: configure fails with its reason and the node stays unconfigured
    assert m.transition(Transition.TRANSITION_CONFIGURE) is False
    assert m.state() == State.PRIMARY_STATE_UNCONFIGURED
    node.wait_for_log('configure failed, still unconfigured: norm_tolerance must be finite '
                      'and in [0, 1], got -1.0')
    request = SetParameters.Request()
    request.parameters = [Parameter('norm_tolerance', value=0.01).to_parameter_msg()]
    assert m.call(m.set, request).results[0].successful
    request.parameters = [Parameter('norm_tolerance', value=2.0).to_parameter_msg()]
    refused = m.call(m.set, request).results[0]      # checked while unconfigured too
    assert not refused.successful and 'norm_tolerance' in refused.reason
    # inactive: subscribed and counted, not applied, nothing published
    assert m.transition(Transition.TRANSITION_CONFIGURE) is True
    assert m.state() == State.PRIMARY_STATE_INACTIVE
    c.wait_for_node()
    for k in range(4):
        orientation.publish(quaternion_msg(Q1, (10 + k) * SEC))
    m.wait_values(lambda v: v.get('orientation inactive') == '4', 'four inactive inputs')
    v = m.values()
    assert (v['orientation received'], v['orientation accepted'], v['state']) == (
        '0', '0', 'inactive')
    quiet(c)
    assert c.received['attitude'] == []
    # active: applied and published
    assert m.transition(Transition.TRANSITION_ACTIVATE) is True
    assert m.state() == State.PRIMARY_STATE_ACTIVE
    for k in range(5):
        orientation.publish(quaternion_msg(Q1, (20 + k) * SEC))
    out = c.wait_for('attitude', 5)
    np.testing.assert_allclose(q_of(out[-1]), Q1, atol=1e-12)
    # inactive again: counted, not published
    assert m.transition(Transition.TRANSITION_DEACTIVATE) is True
    orientation.publish(quaternion_msg(Q1, 30 * SEC))
    increment.publish(quaternion_msg(STEP, 31 * SEC))
    m.wait_values(lambda v: (v.get('orientation inactive'), v.get('increment inactive'))
                  == ('5', '1'), 'the inputs while inactive')
    quiet(c)
    assert len(c.received['attitude']) == 5
    # cleanup is a reset: configured again, the attitude starts from initial_attitude
    assert m.transition(Transition.TRANSITION_CLEANUP) is True
    assert m.state() == State.PRIMARY_STATE_UNCONFIGURED
    c.spin_until(lambda: orientation.get_subscription_count() == 0, what='unsubscribed')
    assert m.transition(Transition.TRANSITION_CONFIGURE) is True
    assert m.transition(Transition.TRANSITION_ACTIVATE) is True
    c.wait_for_node()
    increment.publish(quaternion_msg(STEP, 40 * SEC))
    out = c.wait_for('attitude', 6)
    np.testing.assert_allclose(q_of(out[-1]), STEP, atol=1e-12)      # not Q1 * STEP
    m.wait_values(lambda v: v.get('increment accepted') == '1', 'the counts afresh')
    assert m.values()['orientation accepted'] == '0'
    # every transition is on ~/transition_event, as rclpy publishes them
    c.spin_until(lambda: len(m.events) >= 2 * 7, what='the transition events')
    goals = [e.goal_state.id for e in m.events]
    assert goals == [State.TRANSITION_STATE_CONFIGURING, State.PRIMARY_STATE_UNCONFIGURED,
                     State.TRANSITION_STATE_CONFIGURING, State.PRIMARY_STATE_INACTIVE,
                     State.TRANSITION_STATE_ACTIVATING, State.PRIMARY_STATE_ACTIVE,
                     State.TRANSITION_STATE_DEACTIVATING, State.PRIMARY_STATE_INACTIVE,
                     State.TRANSITION_STATE_CLEANINGUP, State.PRIMARY_STATE_UNCONFIGURED,
                     State.TRANSITION_STATE_CONFIGURING, State.PRIMARY_STATE_INACTIVE,
                     State.TRANSITION_STATE_ACTIVATING, State.PRIMARY_STATE_ACTIVE]
    # shutdown: finalized, nothing taken; SIGINT then exits cleanly
    assert m.transition(Transition.TRANSITION_ACTIVE_SHUTDOWN) is True
    assert m.state() == State.PRIMARY_STATE_FINALIZED
    assert node.stop() == 0
    assert 'Traceback' not in node.log


TO_STATE = {
    'unconfigured': [],
    'inactive': [Transition.TRANSITION_CONFIGURE],
    'active': [Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE],
    'finalized': [Transition.TRANSITION_UNCONFIGURED_SHUTDOWN],
}


@pytest.mark.parametrize('state', list(TO_STATE))
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_in_each_primary_state_exits_cleanly(start_node, make_client, state, sig):
    node = start_node({'lifecycle': True}, ready=False)
    node.wait_for_log('unconfigured:')
    c = make_client(node.namespace, inputs=[], outputs=[])
    m = Managed(c, node.namespace)
    for transition_id in TO_STATE[state]:
        assert m.transition(transition_id) is True
    assert m.state() == {'unconfigured': State.PRIMARY_STATE_UNCONFIGURED,
                         'inactive': State.PRIMARY_STATE_INACTIVE,
                         'active': State.PRIMARY_STATE_ACTIVE,
                         'finalized': State.PRIMARY_STATE_FINALIZED}[state]
    assert node.stop(sig) == 0
    assert 'Traceback' not in node.log


def test_the_default_node_is_not_managed(start_node, make_client):
    node = start_node()
    c = make_client(node.namespace, inputs=['orientation'], outputs=['attitude'])
    c.wait_for_node()

    def names():
        try:
            return {name for name, _ in c.node.get_service_names_and_types_by_node(
                'attitude_node', node.namespace)}
        except NodeNameNonExistentError:   # not discovered yet
            return set()
    c.spin_until(lambda: f'{node.namespace}/attitude_node/reset' in names(), timeout=30,
                 what="the node's services in the graph")
    names = names()
    assert not any(name.endswith(('change_state', 'get_state')) for name in names)
    assert node.stop() == 0
