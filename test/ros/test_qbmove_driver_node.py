"""
The qbmove_driver lifecycle node in-process with rclpy, against simulated boards on a real pty.

Every check reads the simulator's true state (motor positions, references, activation) or the
messages a user sees; expected values come from the spec (limits, eq. 4 balance of symmetric
springs), not from the node.  The boards are FW-ADV: wire frame = negated internal frame (§3.5).
"""

import contextlib
import math
import os
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
import pytest
import rclpy
import rclpy.context
from rclpy.exceptions import InvalidParameterValueException
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from vsa_interfaces.srv import GetInfo

from vsa_test_support import spinning, wait_for

from vsa_ros.nodes.qbmove_driver_node import QbmoveDriverNode
from vsa_ros.sim.pty_bus import PtyBus
from vsa_ros.sim.qbmove_board import BoardConfig, QbmoveBoard

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE
RAD_PER_INTERNAL_TICK = 2 * math.pi / 65536
QUANTUM = 16 * RAD_PER_INTERNAL_TICK


def motor_truth(port, device_id):
    """Return the true motor positions [rad] of a board in the wire frame, shape (2,)."""
    with port.lock:
        board = port.board(device_id)
        sign = -1.0 if board.config.sign_quirk else 1.0
        return sign * np.asarray(board.physics.motor_positions, dtype=float)


def shaft_truth(port, device_id):
    with port.lock:
        board = port.board(device_id)
        sign = -1.0 if board.config.sign_quirk else 1.0
        return sign * board.physics.shaft_position


def reference_truth(port, device_id):
    """Return the board's active motor references [rad] in the wire frame, shape (2,)."""
    with port.lock:
        board = port.board(device_id)
        sign = -1.0 if board.config.sign_quirk else 1.0
        return sign * np.asarray(board.internal_references(), dtype=float) \
            * RAD_PER_INTERNAL_TICK


@pytest.fixture
def sim():
    with PtyBus([[BoardConfig(device_id=1, seed=1), BoardConfig(device_id=2, seed=2)]]) as bus:
        yield bus


class Harness:
    """A spinning executor, a client node (subscriptions, publisher) and driver factory."""

    def __init__(self, context, executor):
        self.context = context
        self.executor = executor
        self.client = rclpy.create_node('driver_test_client', context=context)
        self.states: list[JointState] = []
        self.diagnostics: list[DiagnosticArray] = []
        self._lock = threading.Lock()
        self.client.create_subscription(JointState, 'joint_states', self._on_state, 50)
        self.client.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        self.commands = self.client.create_publisher(JointState, 'motor_commands', 10)
        executor.add_node(self.client)
        self._spinning = contextlib.ExitStack()
        self._spinning.enter_context(spinning(executor))
        self.drivers = []

    def _on_state(self, msg):
        with self._lock:
            self.states.append(msg)

    def _on_diag(self, msg):
        with self._lock:
            self.diagnostics.append(msg)

    def latest_state(self):
        with self._lock:
            return self.states[-1] if self.states else None

    def latest_diagnostics(self):
        with self._lock:
            return list(self.diagnostics[-1].status) if self.diagnostics else []

    def state_count(self):
        with self._lock:
            return len(self.states)

    def driver(self, on_start=None, **params):
        overrides = [Parameter(name, value=value) for name, value in params.items()]
        node = QbmoveDriverNode(context=self.context, parameter_overrides=overrides)
        if on_start is not None:
            # Before the node spins, as the executable's main calls it: from the test thread
            # while the executor spins, its first configure raced the autostart timer's.
            on_start(node)
        self.executor.add_node(node)
        self.drivers.append(node)
        return node

    def command(self, names, positions):
        values = [float(p) for p in positions]
        self.commands.publish(JointState(name=list(names), position=values))

    def call(self, node, srv_type, name, request, timeout=10.0):
        client = self.client.create_client(srv_type, f'{node.get_name()}/{name}')
        try:
            assert client.wait_for_service(timeout_sec=timeout)
            future = client.call_async(request)
            assert wait_for(future.done, timeout=timeout)
            return future.result()
        finally:
            self.client.destroy_client(client)

    def close(self):
        """Stop spinning (joins the thread), then destroy the nodes the executor forgot."""
        self._spinning.close()
        for node in self.drivers:
            node.destroy_node()
        self.client.destroy_node()


@pytest.fixture
def ros(ros_context, ros_executor):
    harness = Harness(ros_context, ros_executor)
    try:
        yield harness
    finally:
        harness.close()


def base_params(sim, **extra):
    params = {'port': sim.port().path, 'device_ids': [1, 2], 'rate': 50.0, 'timeout': 0.03,
              'reconnect_period': 0.1, 'diagnostics_period': 0.2}
    params.update(extra)
    return params


def active_driver(ros, sim, **extra):
    node = ros.driver(**base_params(sim, **extra))
    assert node.trigger_configure() == SUCCESS
    assert node.trigger_activate() == SUCCESS
    return node


# ------------------------------------------------------------------------- parameters


def test_configure_without_port_is_refused_with_a_clear_error(ros, capfd):
    node = ros.driver()
    assert node.trigger_configure() == FAILURE
    assert node._state_machine.current_state[1] == 'unconfigured'
    assert "parameter 'port' is required" in capfd.readouterr().err


def test_out_of_range_parameter_is_refused_at_construction(ros):
    # The descriptor range (0.1..2000 Hz) rejects it before any configure.
    with pytest.raises(InvalidParameterValueException):
        ros.driver(port='/dev/null', rate=5000.0)


@pytest.mark.parametrize('extra, message', [
    ({'joint_names': ['left']}, 'joint_names must have one name per device ID'),
    ({'device_ids': [1, 1]}, 'device_ids must be unique'),
    ({'device_ids': [0]}, 'device_ids must be in 1..255'),
    ({'motor_limits': [1.0, -1.0]}, 'motor_limits must satisfy'),
    ({'motor_limits': [0.5]}, 'motor_limits must be [low, high]'),
    ({'watchdog': 0.02}, 'watchdog must be 0 (off) or at least 3 cycle periods'),
    ({'port': '/nonexistent/ttyUSB9'}, "cannot open port '/nonexistent/ttyUSB9'"),
    ({'device_ids': [5, 6]}, 'no board answers'),
    ({'cpu_affinity': [4096]}, 'cpu_affinity lists CPU(s) [4096] this process may not run on'),
])
def test_bad_parameters_are_refused_at_configure(ros, sim, capfd, extra, message):
    node = ros.driver(**base_params(sim, **extra))
    assert node.trigger_configure() == FAILURE
    assert message in capfd.readouterr().err
    assert node.worker is None and node.bus is None


# ------------------------------------------------------------------------ activation


def test_activation_powers_the_motors_and_deactivation_stops_them(ros, sim):
    port = sim.port()
    node = ros.driver(**base_params(sim))
    assert node.trigger_configure() == SUCCESS
    assert not port.board(1).motors_on and not port.board(2).motors_on
    reply = ros.call(node, SetBool, 'activate', SetBool.Request(data=True))
    assert not reply.success and 'not active' in reply.message
    assert node.trigger_activate() == SUCCESS
    assert port.board(1).motors_on and port.board(2).motors_on
    reply = ros.call(node, SetBool, 'activate', SetBool.Request(data=False))
    assert reply.success, reply.message
    assert not port.board(1).motors_on and not port.board(2).motors_on
    reply = ros.call(node, SetBool, 'activate', SetBool.Request(data=True))
    assert reply.success, reply.message
    assert port.board(1).motors_on and port.board(2).motors_on
    assert node.trigger_deactivate() == SUCCESS
    assert not port.board(1).motors_on and not port.board(2).motors_on
    assert node.trigger_cleanup() == SUCCESS
    assert node.bus is None


def test_activation_refused_beyond_the_encoder_limit_fails_the_transition(ros, capfd):
    # 2.6 rad = 149 deg > 142.8 deg (qbmove-protocol.md §2 notes): the firmware refuses.
    with PtyBus([[BoardConfig(device_id=1, motor_positions=(2.6, 0.0))]]) as sim:
        node = ros.driver(port=sim.port().path, device_ids=[1], rate=50.0, timeout=0.02)
        assert node.trigger_configure() == SUCCESS
        assert node.trigger_activate() == FAILURE
        assert not sim.port().board(1).motors_on
        assert 'check the motor positions' in capfd.readouterr().err
        ros.close()
        ros.drivers.clear()


def test_power_on_activate_false_leaves_the_motors_to_the_service(ros, sim):
    port = sim.port()
    node = active_driver(ros, sim, power_on_activate=False)
    assert not port.board(1).motors_on
    assert ros.call(node, SetBool, 'activate', SetBool.Request(data=True)).success
    assert port.board(1).motors_on and port.board(2).motors_on


# -------------------------------------------------------------------------- topics


def test_commands_move_the_motors_and_the_shaft_follows_the_springs(ros, sim):
    port = sim.port()
    active_driver(ros, sim)
    ros.command(['qbmove1_motor1', 'qbmove1_motor2', 'qbmove2_motor1', 'qbmove2_motor2'],
                [0.5, 0.1, -0.3, -0.1])
    assert wait_for(lambda: np.allclose(motor_truth(port, 1), [0.5, 0.1], atol=3e-3)
                    and np.allclose(motor_truth(port, 2), [-0.3, -0.1], atol=3e-3))
    # Symmetric springs balance at the motors' mean (method.md eq. 4), up to shaft friction.
    assert wait_for(lambda: abs(shaft_truth(port, 1) - 0.3) < 0.03
                    and abs(shaft_truth(port, 2) + 0.2) < 0.03)
    count = ros.state_count()
    assert wait_for(lambda: ros.state_count() > count + 2)
    msg = ros.latest_state()
    assert list(msg.name) == ['qbmove1_motor1', 'qbmove1_motor2', 'qbmove1_shaft',
                              'qbmove2_motor1', 'qbmove2_motor2', 'qbmove2_shaft']
    position = np.array(msg.position)
    np.testing.assert_allclose(position[[0, 1, 3, 4]], [0.5, 0.1, -0.3, -0.1], atol=4e-3)
    assert position[2] == pytest.approx(0.3, abs=0.04)
    assert position[5] == pytest.approx(-0.2, abs=0.04)
    effort = np.array(msg.effort)
    assert np.all(np.isfinite(effort[[0, 1, 3, 4]]))     # motor currents [A]
    assert np.all(np.abs(effort[[0, 1, 3, 4]]) < 1.5)    # current limit 1500 mA (§7)
    assert np.isnan(effort[2]) and np.isnan(effort[5])   # shaft torque: not measured
    assert msg.header.stamp.sec > 0


def test_qbrobotics_joint_naming_names_the_joints_as_their_driver_does(ros, sim):
    port = sim.port()
    active_driver(ros, sim, joint_naming='qbrobotics', joint_names=['qbmove2', 'qbmove5'])
    # Commands in qbrobotics' names reach the motors (and the package's names still do).
    ros.command(['qbmove2_motor_1_joint', 'qbmove2_motor_2_joint', 'qbmove5_motor1'],
                [0.4, 0.2, -0.2])
    assert wait_for(lambda: np.allclose(motor_truth(port, 1), [0.4, 0.2], atol=3e-3)
                    and np.allclose(motor_truth(port, 2), [-0.2, 0.0], atol=3e-3))
    count = ros.state_count()
    assert wait_for(lambda: ros.state_count() > count + 2)
    msg = ros.latest_state()
    assert list(msg.name) == ['qbmove2_motor_1_joint', 'qbmove2_motor_2_joint',
                              'qbmove2_shaft_joint', 'qbmove5_motor_1_joint',
                              'qbmove5_motor_2_joint', 'qbmove5_shaft_joint']
    np.testing.assert_allclose(np.array(msg.position)[[0, 1, 3]], [0.4, 0.2, -0.2], atol=4e-3)


def test_an_unknown_joint_naming_is_refused_at_configure(ros, sim, capfd):
    node = ros.driver(**base_params(sim, joint_naming='ros2_control'))
    assert node.trigger_configure() == FAILURE
    assert 'joint_naming must be one of' in capfd.readouterr().err


def test_a_partial_command_moves_only_the_named_motor(ros, sim):
    port = sim.port()
    active_driver(ros, sim)
    ros.command(['qbmove2_motor2'], [0.4])
    assert wait_for(lambda: np.allclose(motor_truth(port, 2), [0.0, 0.4], atol=3e-3))
    np.testing.assert_allclose(motor_truth(port, 1), [0.0, 0.0], atol=3 * QUANTUM)


def test_nan_and_malformed_commands_are_refused_and_change_nothing(ros, sim):
    port = sim.port()
    node = active_driver(ros, sim)
    ros.command(['qbmove1_motor1', 'qbmove1_motor2'], [0.3, 0.2])
    assert wait_for(lambda: np.allclose(reference_truth(port, 1), [0.3, 0.2], atol=1e-3))
    # One NaN refuses the whole message, including its valid entry.
    ros.command(['qbmove1_motor1', 'qbmove1_motor2'], [0.1, math.nan])
    ros.command(['qbmove1_motor1', 'qbmove1_motor2'], [math.inf, 0.0])
    bad = JointState(name=['qbmove1_motor1', 'qbmove1_motor2'], position=[0.1])
    ros.commands.publish(bad)
    assert wait_for(lambda: node.commands_refused == 3)
    cycles = node.worker.cycles
    assert wait_for(lambda: node.worker.cycles > cycles + 5)   # the references had the chance
    np.testing.assert_allclose(reference_truth(port, 1), [0.3, 0.2], atol=1e-3)
    assert wait_for(lambda: np.allclose(motor_truth(port, 1), [0.3, 0.2], atol=3e-3))
    np.testing.assert_allclose(reference_truth(port, 1), [0.3, 0.2], atol=1e-3)


def test_commands_beyond_the_limits_are_clamped(ros, sim):
    port = sim.port()
    node = active_driver(ros, sim, motor_limits=[-0.8, 0.6])
    ros.command(['qbmove1_motor1', 'qbmove1_motor2'], [1.5, -2.0])
    assert wait_for(lambda: np.allclose(reference_truth(port, 1), [0.6, -0.8],
                                        atol=RAD_PER_INTERNAL_TICK * 2))
    assert node.commands_clamped == 2
    assert wait_for(lambda: np.allclose(motor_truth(port, 1), [0.6, -0.8], atol=3e-3))


# ----------------------------------------------------------------- faults and health


def test_unplug_and_replug_reconnects_without_restart(ros, sim):
    port = sim.port()
    node = active_driver(ros, sim)
    ros.command(['qbmove1_motor1', 'qbmove1_motor2'], [0.2, 0.2])
    assert wait_for(lambda: np.allclose(motor_truth(port, 1), [0.2, 0.2], atol=3e-3))
    port.unplug()
    assert wait_for(lambda: node.bus is not None and not node.bus.is_open, timeout=10.0)
    assert wait_for(lambda: any(s.level == DiagnosticStatus.ERROR and 'port lost' in s.message
                                for s in ros.latest_diagnostics()), timeout=10.0)
    port.replug()
    assert wait_for(lambda: node.bus.is_open and node.bus.reconnects == 1, timeout=10.0)
    count = ros.state_count()
    assert wait_for(lambda: ros.state_count() > count + 5, timeout=10.0)
    assert port.board(1).motors_on and port.board(2).motors_on
    ros.command(['qbmove1_motor1', 'qbmove1_motor2'], [-0.3, 0.1])
    assert wait_for(lambda: np.allclose(motor_truth(port, 1), [-0.3, 0.1], atol=3e-3))


def test_one_percent_byte_corruption_keeps_the_driver_working(ros, sim):
    port = sim.port()
    node = active_driver(ros, sim)
    port.faults.corruption_rate = 0.01
    ros.command(['qbmove1_motor1', 'qbmove1_motor2', 'qbmove2_motor1', 'qbmove2_motor2'],
                [0.4, -0.2, 0.1, 0.3])
    assert wait_for(lambda: np.allclose(motor_truth(port, 1), [0.4, -0.2], atol=3e-3)
                    and np.allclose(motor_truth(port, 2), [0.1, 0.3], atol=3e-3))
    settled = ros.client.get_clock().now().nanoseconds
    start = ros.state_count()
    time.sleep(1.0)   # one second of corrupted traffic: its yield of states is what is checked
    port.faults.corruption_rate = 0.0
    with ros._lock:
        # Only measurements taken after the motors settled (some were in flight).
        recent = [m for m in ros.states[start:]
                  if m.header.stamp.sec * 10**9 + m.header.stamp.nanosec > settled]
    # 50 Hz for 1 s: on a loaded 2-core machine with retries, still a steady stream.
    assert len(recent) >= 10
    positions = np.array([m.position for m in recent])
    motors = positions[:, [0, 1, 3, 4]]
    finite = np.isfinite(motors)
    assert finite.mean() > 0.9
    # What passes validation is never garbage.
    np.testing.assert_allclose(np.where(finite, motors, 0.0),
                               np.where(finite, [0.4, -0.2, 0.1, 0.3], 0.0), atol=5e-3)
    counters = node.bus.counters()
    assert sum(c['retries'] for c in counters.values()) > 0
    assert port.stats.bytes_corrupted_in + port.stats.bytes_corrupted_out > 0


def test_diagnostics_report_boards_counters_rate_and_a_silent_board(ros, sim):
    port = sim.port()
    active_driver(ros, sim)

    def statuses():
        return {s.name: s for s in ros.latest_diagnostics()}

    assert wait_for(lambda: len(statuses()) == 3)
    status = statuses()
    bus = status['qbmove_driver: bus']
    values = {kv.key: kv.value for kv in bus.values}
    assert values['port_open'] == 'True' and values['target_rate_hz'] == '50.0'
    for key in ('achieved_rate_hz', 'missed_cycles', 'cycles', 'disconnects'):
        assert key in values
    assert wait_for(lambda: float({kv.key: kv.value for kv in
                                   statuses()['qbmove_driver: bus'].values}
                                  ['achieved_rate_hz']) > 25.0, timeout=10.0)
    board = status['qbmove_driver: qbmove2 (ID 2)']
    assert board.level == DiagnosticStatus.OK
    keys = {kv.key for kv in board.values}
    assert {'connected', 'timeouts', 'checksum_errors', 'malformed', 'retries',
            'failures'} <= keys
    # Board 2 stops answering: it turns ERROR, board 1 stays OK, joint_states go on.
    silent = port.board(2)
    with port.lock:
        port.boards.remove(silent)
    assert wait_for(lambda: statuses()['qbmove_driver: qbmove2 (ID 2)'].level
                    == DiagnosticStatus.ERROR, timeout=10.0)
    assert statuses()['qbmove_driver: qbmove1 (ID 1)'].level == DiagnosticStatus.OK
    count = ros.state_count()
    assert wait_for(lambda: ros.state_count() > count + 3)
    msg = ros.latest_state()
    assert np.isnan(msg.position[3]) and np.isfinite(msg.position[0])
    values = {kv.key: kv.value for kv in statuses()['qbmove_driver: qbmove2 (ID 2)'].values}
    assert int(values['timeouts']) > 0 and values['connected'] == 'False'
    with port.lock:
        port.boards.append(silent)
    assert wait_for(lambda: statuses()['qbmove_driver: qbmove2 (ID 2)'].level
                    == DiagnosticStatus.OK, timeout=10.0)


def test_get_info_service_returns_the_boards_text(ros, sim):
    node = active_driver(ros, sim)
    reply = ros.call(node, GetInfo, 'get_info', GetInfo.Request(device_id=0))
    assert reply.success, reply.message
    assert list(reply.device_ids) == [1, 2]
    assert 'ID: 1' in reply.info[0] and 'ID: 2' in reply.info[1]
    assert 'Max stiffness: 3000' in reply.info[0]      # §4.3, factory default
    reply = ros.call(node, GetInfo, 'get_info', GetInfo.Request(device_id=9))
    assert not reply.success and 'not on this bus' in reply.message


def test_autostart_waits_for_a_port_that_appears_later(ros, sim):
    # As under `ros2 launch` with the simulator (or an adapter plugged in late): the port is
    # missing when the driver starts; autostart keeps trying and comes up once it is there.
    port = sim.port()
    port.unplug()
    node = ros.driver(on_start=QbmoveDriverNode.start_autostart,
                      **base_params(sim, autostart=True))

    def not_configured_reports():
        with ros._lock:
            return sum(1 for m in ros.diagnostics
                       for s in m.status if 'not configured' in s.message)

    # Several diagnostics periods (each longer than reconnect_period) while it keeps trying.
    assert wait_for(lambda: not_configured_reports() >= 3, timeout=10.0)
    assert node.config is None and ros.state_count() == 0
    port.replug()
    assert wait_for(lambda: ros.state_count() > 0, timeout=15.0), 'never became active'
    assert node.worker is not None and node.config is not None


def test_a_board_silent_at_configure_gets_the_watchdog_when_it_answers(ros, sim):
    port = sim.port()
    late = port.board(2)
    assert late.watchdog_ticks == port.board(1).watchdog_ticks != 0  # the ADV power-up value
    with port.lock:
        port.boards.remove(late)             # board 2 is off while the driver configures
    node = active_driver(ros, sim, watchdog=1.0)
    configured = port.board(1).watchdog_ticks
    assert configured != late.watchdog_ticks
    with port.lock:
        port.boards.append(late)
    assert wait_for(lambda: node.bus.boards[2].responding, timeout=10.0)
    assert wait_for(lambda: late.watchdog_ticks == configured, timeout=5.0)


# ------------------------------------------------------------------------- sim time (issue 15)


def test_use_sim_time_is_refused_at_runtime_and_joint_states_go_on(ros, sim):
    node = active_driver(ros, sim)
    assert wait_for(lambda: ros.state_count() > 3)
    result = node.set_parameters([Parameter('use_sim_time', value=True)])[0]
    assert not result.successful
    assert 'use_sim_time cannot change' in result.reason
    assert node.get_parameter('use_sim_time').value is False
    assert not node.get_clock().ros_time_is_active
    count = ros.state_count()
    assert wait_for(lambda: ros.state_count() > count + 10, timeout=10.0)
    # Setting the value it already has is no change.
    assert node.set_parameters([Parameter('use_sim_time', value=False)])[0].successful


def test_driver_started_with_sim_time_and_no_clock_still_publishes(ros, sim):
    # No /clock yet: ROS time is 0, earlier than a reading's age; stamps must not fail.
    node = active_driver(ros, sim, use_sim_time=True)
    assert node.get_clock().ros_time_is_active
    assert wait_for(lambda: ros.state_count() > 10, timeout=10.0)
    assert wait_for(lambda: ros.latest_diagnostics(), timeout=10.0)


def test_a_different_board_after_a_replug_is_an_error_in_diagnostics(ros, sim):
    port = sim.port()
    node = active_driver(ros, sim)
    port.unplug()
    assert wait_for(lambda: node.bus is not None and not node.bus.is_open, timeout=10.0)
    stranger = QbmoveBoard(BoardConfig(device_id=2, firmware_version='QBADV v6.9.9'))
    with port.lock:
        port.boards[port.boards.index(port.board(2))] = stranger
    port.replug()

    def stranger_reported():
        return any(s.level == DiagnosticStatus.ERROR and 'not the board configured' in s.message
                   and '(ID 2)' in s.name for s in ros.latest_diagnostics())

    assert wait_for(stranger_reported, timeout=10.0)
    # Board 1 is the one configure read: it is powered again; the stranger is not.
    assert wait_for(lambda: port.board(1).motors_on, timeout=10.0)
    assert not stranger.motors_on and stranger.counters['set_inputs'] == 0


def test_a_context_shut_down_under_the_bus_thread_logs_no_error(sim, caplog):
    # SIGINT shuts the context down while the bus thread publishes: "publisher's context is
    # invalid" was logged with a traceback on every cycle until destroy_node.
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=int(os.environ['VSA_TEST_DOMAIN_BASE']) + 7)
    node = QbmoveDriverNode(context=context, parameter_overrides=[
        Parameter(name, value=value) for name, value in base_params(sim).items()])
    try:
        assert node.trigger_configure() == SUCCESS
        assert node.trigger_activate() == SUCCESS
        assert wait_for(lambda: node.worker.cycles > 5)
        caplog.clear()
        context.try_shutdown()
        cycles = node.worker.cycles
        assert wait_for(lambda: node.worker.cycles > cycles + 20)
        assert not [r for r in caplog.records if 'on_cycle failed' in r.getMessage()]
    finally:
        node.destroy_node()
        context.try_shutdown()


def test_diagnostics_and_get_info_answer_while_unconfigured(ros):
    # Issue 15: /diagnostics was silent and ~/get_info did not exist before a configure.
    node = ros.driver(port='/nonexistent/ttyUSB9', diagnostics_period=0.1)
    assert wait_for(lambda: any('not configured' in s.message
                                for s in ros.latest_diagnostics()), timeout=10.0)
    status = ros.latest_diagnostics()[0]
    assert status.level == DiagnosticStatus.WARN and 'unconfigured' in status.message
    assert status.hardware_id == '/nonexistent/ttyUSB9'
    reply = ros.call(node, GetInfo, 'get_info', GetInfo.Request(device_id=0))
    assert not reply.success and 'not configured' in reply.message
    reply = ros.call(node, SetBool, 'activate', SetBool.Request(data=True))
    assert not reply.success and 'not active' in reply.message


def test_a_command_naming_3000_unknown_joints_gives_one_short_warning(ros, sim, capfd):
    # Issue 15: the warning listed every name, a 66 kB line.
    active_driver(ros, sim)
    names = [f'stranger_{i:05d}_motor1' for i in range(3000)]

    def warning():
        # Sent until it arrives: motor_commands is best effort, and a 90 kB message may be
        # lost on a loaded machine (the warning is throttled: one line whatever the count).
        ros.command(names, [0.0] * 3000)
        text = capfd.readouterr().err
        lines[:] = [line for line in text.splitlines() if 'unknown joints' in line] or lines
        return lines

    lines = []
    assert wait_for(warning, timeout=20.0, period=0.2)
    assert '3000 unknown joints' in lines[0] and len(lines[0]) < 600, lines[0][:200]
