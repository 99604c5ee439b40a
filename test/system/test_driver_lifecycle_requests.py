"""
The driver process survives every ~/change_state request and keeps its state (issue 15, 1).

The driver runs as its own process against simulated boards on a pty in this process; a client
node sends lifecycle requests over DDS, as a lifecycle manager or an attacker would.
"""

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
import pytest

from ros_process_client import node_process, process_client
from vsa_test_support import wait_for

from vsa_ros.sim.pty_bus import PtyBus
from vsa_ros.sim.qbmove_board import BoardConfig

# Every transition id lifecycle_msgs defines, and ids it does not.
TRANSITION_IDS = sorted({value for name, value in vars(Transition).items()
                         if name.startswith('TRANSITION_') and isinstance(value, int)}
                        | {0, 9, 99, 255})
LABELS = ['configure', 'activate', 'deactivate', 'cleanup', 'shutdown', 'bogus', 'x' * 300]


@pytest.fixture
def sim():
    with PtyBus([[BoardConfig(device_id=1, seed=1)]]) as bus:
        yield bus


def state_of(client):
    reply = client.call(GetState, '/qbmove_driver/get_state', GetState.Request())
    assert reply is not None, 'get_state got no reply'
    return reply.current_state.label


def change(client, transition_id=0, label=''):
    request = ChangeState.Request(transition=Transition(id=transition_id, label=label))
    return client.call(ChangeState, '/qbmove_driver/change_state', request, timeout=10.0)


def test_every_change_state_request_is_answered_and_unavailable_ones_keep_the_state(
        executable, ros_env, sim):
    command = [executable('qbmove_driver'), '--ros-args', '-p', f'port:={sim.port().path}',
               '-p', 'device_ids:=[1]', '-p', 'timeout:=0.03', '-p', 'autostart:=true']
    with node_process(command, ros_env) as driver, \
            process_client(ros_env['ROS_DOMAIN_ID']) as client:
        assert driver.wait_for_output('autostart: active'), driver.output
        assert wait_for(lambda: sim.port().board(1).motors_on)
        for state in ('active', 'inactive', 'unconfigured'):
            assert state_of(client) == state
            reply = client.call(GetAvailableTransitions,
                                '/qbmove_driver/get_available_transitions',
                                GetAvailableTransitions.Request())
            available = {t.transition.id: t.transition.label
                         for t in reply.available_transitions}
            for transition_id in TRANSITION_IDS:
                if transition_id in available:
                    continue
                reply = change(client, transition_id=transition_id)
                assert reply is not None and not reply.success, \
                    f'id {transition_id} in {state}: {reply}\n{driver.output}'
                assert driver.alive(), driver.output
                assert state_of(client) == state
            for label in LABELS:
                if label in available.values():
                    continue
                reply = change(client, label=label)
                assert reply is not None and not reply.success, driver.output
                assert state_of(client) == state
            # The motors stay as the state says: on while active, off otherwise.
            assert sim.port().board(1).motors_on == (state == 'active')
            if state == 'active':
                assert change(client, Transition.TRANSITION_DEACTIVATE).success
            elif state == 'inactive':
                assert change(client, label='cleanup').success
        assert change(client, label='configure').success
        assert change(client, Transition.TRANSITION_ACTIVATE).success
        assert wait_for(lambda: sim.port().board(1).motors_on)
        assert driver.interrupt() == 0, driver.output
    assert 'Traceback' not in driver.output, driver.output
