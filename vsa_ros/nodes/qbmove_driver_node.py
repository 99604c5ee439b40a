"""
qbmove_driver: lifecycle node owning one serial port and the qbmove boards on it.

Lifecycle (style.md, after ros2_control hardware interfaces): configure opens the port, reads
every board's parameter list and info and starts the bus thread (measurements only); activate
powers the motors (holding them where they are) and starts publishing ``joint_states``;
deactivate switches the motors off; cleanup stops the thread and closes the port.

Topics: pub ``joint_states`` (sensor_msgs/JointState, per board ``<name>_motor1``,
``<name>_motor2``, ``<name>_shaft`` [rad], or qbrobotics' names with ``joint_naming``, motor
effort = current [A], shaft effort NaN), ``/diagnostics`` (diagnostic_msgs/DiagnosticArray); sub
``motor_commands`` (sensor_msgs/JointState, ``<name>_motor1|2`` or ``<name>_motor_1|2_joint``
positions [rad]).  Services: ``~/activate``
(std_srvs/SetBool), ``~/get_info`` (vsa_interfaces/srv/GetInfo).

The serial I/O runs in its own thread (``BusWorker``) at ``rate``, and that thread also publishes
``joint_states`` after each cycle (rclpy publishers are thread-safe).  Handing every cycle to the
executor instead cost an executor wake-up per cycle, about 0.2 ms of Python each on these
machines, during which the bus thread waits for the GIL after every serial read
(bench/driver_rate.py --node).
Callbacks only hand commands to the thread under a lock, so the executor never waits on the bus
except inside the two services, which are bounded by the request timeouts.

Decisions
- The default ``rate`` (``DriverConfig.rate``, with every other parameter's default, unit and
  range): a cycle is SET_INPUTS + CMD 132 + CMD 133 per board, and through an FTDI adapter every
  request/reply costs about 1 ms (latency timer, qbmove-protocol.md §3.10), so four boards need
  ~8 ms; the default is also what the official joint_state_controller publishes.
- Shaft effort is NaN (not measured): the official mean of the two motor currents (§3.3) is a
  current, not a torque.  Velocities are empty (the v6 firmware never computes them, §8.2).
- ``joint_states`` is stamped with the start of the bus cycle that read it, and not published
  when no board answered in that cycle (a lost port shows in /diagnostics, not as NaN states).
- Commands: NaN/inf or malformed messages are refused whole; values beyond ``motor_limits`` are
  clamped (warned, throttled, counted in /diagnostics).  Motors are only powered at their
  measured positions, also when a board comes back after an unplug.
- After the port was lost and reopened, a board gets no motor references until it answered
  the parameter list and info requests with what configure read (ID, parameters, firmware):
  whatever now sits at the port path may be another device.  A different board is an error in
  /diagnostics and its motors stay off until cleanup and configure.
"""

from __future__ import annotations

import threading

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from lifecycle_msgs.srv import ChangeState
import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.exceptions import ParameterUninitializedException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import qos_profile_sensor_data
from rclpy.service import Service
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from vsa_interfaces.srv import GetInfo

from vsa_ros.core.qbmove_protocol import DeviceTimeoutError, ProtocolError
from vsa_ros.io.bus_worker import BusWorker
from vsa_ros.io.driver_config import DriverConfig
from vsa_ros.io.qbmove_bus import CycleResult, QbmoveBus, TransportError
from vsa_ros.nodes import conversions
from vsa_ros.nodes.parameters import declare_settings, read_settings
from vsa_ros.nodes.runner import spin_node
from vsa_ros.nodes.sim_time import refuse_sim_time_changes

__all__ = ['QbmoveDriverNode', 'main']

_SUCCESS = TransitionCallbackReturn.SUCCESS
_FAILURE = TransitionCallbackReturn.FAILURE


class QbmoveDriverNode(LifecycleNode):
    """
    The qbmove driver as a lifecycle node (see the module docstring).

    Parameters
    ----------
    node_name : str
        Node name.
    **kwargs
        Passed to ``LifecycleNode`` (``context=``, ``parameter_overrides=`` ...).

    """

    def __init__(self, node_name: str = 'qbmove_driver', **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        # All read-only: read once at configure into a DriverConfig, which validates them.
        declare_settings(self, DriverConfig)
        self.config: DriverConfig | None = None
        self.bus: QbmoveBus | None = None
        self.worker: BusWorker | None = None
        self._publish_lock = threading.Lock()     # _active, _joint_pub and _msg vs the thread
        self._active = False
        self._command_index: dict[str, tuple[int, int]] = {}
        self._msg: JointState | None = None
        #: Commands refused (NaN/inf, malformed) and motor references clamped to the limits.
        self.commands_refused = 0
        self.commands_clamped = 0
        self.commands_accepted = 0
        self._entities: list = []
        self._joint_pub = None
        self._diag_pub = None
        # rclpy 7.1 answers ~/change_state by *id* for a transition the current state does not
        # have with an uncaught RCLError that kills the process (ros2/rclpy#1209; by label it
        # refuses cleanly).  The executor calls the service's callback attribute, so a check
        # in front of rclpy's own handler refuses such a request and keeps the state.
        self._lifecycle_change_state = self._service_change_state.callback
        self._service_change_state.callback = self._on_change_state
        refuse_sim_time_changes(self)
        self._steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        # In every lifecycle state: /diagnostics (a driver that cannot configure says so) and
        # the services, which answer 'not configured' / 'not active' until they can act.
        services = MutuallyExclusiveCallbackGroup()
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_service(SetBool, '~/activate', self._on_activate_service,
                            callback_group=services)
        self.create_service(GetInfo, '~/get_info', self._on_get_info_service,
                            callback_group=services)
        # Steady time: hardware diagnostics must not stop with a simulated clock.
        self.create_timer(float(self.get_parameter('diagnostics_period').value),
                          self._publish_diagnostics, clock=self._steady_clock)

    def _on_change_state(self, request: ChangeState.Request,
                         response: ChangeState.Response) -> ChangeState.Response:
        transition = request.transition
        available = self._state_machine.available_transitions
        if transition.label:
            allowed = any(label == transition.label for _, label, *_ in available)
            asked = f'label {transition.label[:40]!r}'
        else:
            allowed = any(tid == transition.id for tid, *_ in available)
            asked = f'id {transition.id}'
        if not allowed:
            state = self._state_machine.current_state[1]
            self.get_logger().warning(
                f'change_state refused: transition {asked} is not available in state {state!r} '
                f'(available: {sorted(label for _, label, *_ in available)})')
            response.success = False
            return response
        return self._lifecycle_change_state(request, response)

    # ------------------------------------------------------------------- parameters

    # -------------------------------------------------------------------- lifecycle

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            config = read_settings(self, DriverConfig)
        except (ValueError, TypeError) as error:
            self.get_logger().error(f'cannot configure: {error}')
            return _FAILURE
        bus = QbmoveBus(config)
        try:
            bus.open()
        except TransportError as error:
            # Throttled: autostart retries configure every reconnect_period while it fails.
            self.get_logger().error(f'cannot configure: cannot open port {config.port!r}: '
                                    f'{error}', throttle_duration_sec=10.0)
            return _FAILURE
        silent = []
        try:
            for device_id in config.device_ids:
                # Unanswered, so a silent board is sent it too; the bus re-sends it whenever a
                # board answers again (a late or power-cycled board).
                bus.set_watchdog(device_id)
                try:
                    bus.read_board_config(device_id)
                    bus.activate(device_id, False, verify=False)
                except (DeviceTimeoutError, ProtocolError):
                    silent.append(device_id)
        except TransportError as error:
            bus.close()
            self.get_logger().error(f'cannot configure: port {config.port!r} failed: {error}')
            return _FAILURE
        if len(silent) == len(config.device_ids):
            bus.close()
            self.get_logger().error(
                f'cannot configure: no board answers on {config.port} (IDs {list(silent)}); '
                'check the IDs, the baud rate and the power', throttle_duration_sec=10.0)
            return _FAILURE
        if silent:
            self.get_logger().warning(f'boards {silent} do not answer on {config.port}; they '
                                      f'are probed every {config.reconnect_period:g} s')
        for device_id in config.device_ids:
            board = bus.boards[device_id]
            if board.position_limits:
                self.get_logger().info(
                    f'board {device_id}: {board.firmware_version}, resolutions '
                    f'{board.resolutions}, motor limits '
                    f'{np.round(board.position_limits, 3).tolist()} rad')
        bus.forget_recovered()
        self.config = config
        self.bus = bus
        self._command_index = conversions.motor_command_index(config.joint_names)
        self._msg = None
        self._create_entities(config)
        self.worker = BusWorker(bus, on_cycle=self._on_cycle, on_event=self._on_worker_event)
        self.worker.start()
        self.get_logger().info(f'configured: {len(config.device_ids)} boards on '
                               f'{config.port} at {config.rate:g} Hz')
        return _SUCCESS

    def _create_entities(self, config: DriverConfig) -> None:
        self._joint_pub = self.create_lifecycle_publisher(JointState, 'joint_states', 10)
        self._entities = [
            self.create_subscription(JointState, 'motor_commands', self._on_motor_commands,
                                     qos_profile_sensor_data),
        ]

    def _destroy_entities(self) -> None:
        for entity in self._entities:
            if isinstance(entity, Subscription):
                self.destroy_subscription(entity)
            elif isinstance(entity, Service):
                self.destroy_service(entity)
            elif isinstance(entity, Timer):
                self.destroy_timer(entity)
        self._entities = []
        with self._publish_lock:
            joint_pub, self._joint_pub = self._joint_pub, None
        if joint_pub is not None:
            self.destroy_lifecycle_publisher(joint_pub)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        config, worker = self.config, self.worker
        if config.power_on_activate:
            failures = worker.set_motors(True)
            refused = [f for f in failures.values() if f.refused]
            if refused:
                # A board refused (encoder beyond the activation limit): power nothing.
                worker.set_motors(False)
                for failure in refused:
                    self.get_logger().error(f'cannot activate: {failure.text}')
                return _FAILURE
            for failure in failures.values():
                self.get_logger().warning(f'motors will be powered when the board answers: '
                                          f'{failure.text}')
        result = super().on_activate(state)          # enables the lifecycle publisher
        with self._publish_lock:
            self._active = True
        self.get_logger().info('active: publishing joint_states'
                               + (', motors on' if config.power_on_activate else ''))
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self._publish_lock:
            self._active = False
        self._power_off('deactivate')
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return _SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        if self.worker is not None:
            self._power_off('shutdown')
        self._release()
        return _SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        if self.worker is not None:
            self._power_off('error')
        self._release()
        return _SUCCESS

    def _power_off(self, why: str) -> None:
        failures = self.worker.set_motors(False) if self.worker is not None else {}
        for failure in failures.values():
            self.get_logger().warning(f'{why}: {failure.text}')

    def _release(self) -> None:
        if self.worker is not None:
            self.worker.stop()
            self.worker = None
        if self.bus is not None:
            self.bus.close()
            self.bus = None
        self._destroy_entities()
        self.config = None

    def destroy_node(self) -> None:
        """Stop the bus thread (motors off) before the node goes."""
        self._active = False
        if self.worker is not None:
            self._power_off('destroy')
        self._release()
        super().destroy_node()

    # --------------------------------------------------------------- bus thread side

    def _on_cycle(self, result: CycleResult) -> None:
        # Worker thread, after every cycle (see the module docstring for why not the executor).
        with self._publish_lock:
            if not self._active or self._joint_pub is None or self.config is None:
                return
            if not result.ok.any():
                # Port lost or every board silent: no fresh measurement, so nothing to publish
                # (consumers see the gap in the stamps; /diagnostics says why).
                return
            if not self.context.ok():
                return   # shutting down (SIGINT): the publisher's context is gone
            self._msg = conversions.joint_state_from_measurements(
                self.config.joint_names, result.positions, result.currents,
                stamp=self._stamp(result), msg=self._msg, naming=self.config.joint_naming)
            try:
                self._joint_pub.publish(self._msg)
            except Exception:  # noqa: B902 - the context went between the check and here
                if self.context.ok():
                    raise

    def _on_worker_event(self, level: str, text: str) -> None:
        # One call site per severity: rclpy loggers refuse a severity change at one site.
        logger = self.get_logger()
        if level == 'info':
            logger.info(text)
        elif level == 'warn':
            logger.warning(text)
        else:
            logger.error(text)

    def _stamp(self, result: CycleResult):
        # The measurement happened ``age`` seconds ago on the bus clock (monotonic).  Under
        # use_sim_time before the first /clock message ROS time is 0, earlier than the age: the
        # stamp is then 0 rather than an exception every cycle (which stopped joint_states).
        age = max(0.0, self.bus.clock() - result.stamp) if self.bus is not None else 0.0
        now = self.get_clock().now()
        age_ns = min(int(age * 1e9), now.nanoseconds)
        return (now - Duration(nanoseconds=age_ns)).to_msg()

    # ------------------------------------------------------------------ executor side

    def _on_motor_commands(self, msg: JointState) -> None:
        config, worker = self.config, self.worker
        if config is None or worker is None:
            return
        logger = self.get_logger()
        if not self._active:
            logger.warning('motor_commands ignored: the driver is not active',
                           throttle_duration_sec=5.0)
            return
        try:
            refs, unknown = conversions.motor_commands_from_joint_state(
                msg, self._command_index, len(config.device_ids))
        except conversions.CommandError as error:
            self.commands_refused += 1
            logger.warning(f'motor command refused: {error}', throttle_duration_sec=1.0)
            return
        if unknown:
            logger.warning(f'motor command names {len(unknown)} unknown joints '
                           f'{conversions.names_text(unknown)}; known: '
                           f'{conversions.names_text(sorted(self._command_index), limit=20)}',
                           throttle_duration_sec=5.0)
        if not np.isfinite(refs).any():
            return
        # The boards' codecs clamp (the one clamp of a motor reference) and say how many.
        clamped = worker.set_commands(refs)
        self.commands_accepted += 1
        if clamped:
            self.commands_clamped += clamped
            low, high = config.motor_limits
            logger.warning(f'motor command clamped to the limits [{low}, {high}] rad',
                           throttle_duration_sec=1.0)

    def _on_activate_service(self, request: SetBool.Request,
                             response: SetBool.Response) -> SetBool.Response:
        if self.worker is None or not self._active:
            response.success = False
            response.message = 'the driver is not active (configure and activate it first)'
            return response
        failures = self.worker.set_motors(bool(request.data))
        response.success = not failures
        state = 'on' if request.data else 'off'
        if failures:
            response.message = '; '.join(f.text for f in failures.values())
        else:
            response.message = f'motors {state} on boards {list(self.config.device_ids)}'
        return response

    def _on_get_info_service(self, request: GetInfo.Request,
                             response: GetInfo.Response) -> GetInfo.Response:
        bus, config = self.bus, self.config
        if bus is None or config is None:
            response.success = False
            response.message = 'the driver is not configured'
            return response
        if request.device_id == 0:
            ids = list(config.device_ids)
        elif request.device_id in config.device_ids:
            ids = [request.device_id]
        else:
            response.success = False
            response.message = (f'device_id {request.device_id} is not on this bus '
                                f'{list(config.device_ids)}')
            return response
        errors = []
        for device_id in ids:
            try:
                text = bus.get_info(device_id)
            except (DeviceTimeoutError, ProtocolError, TransportError) as error:
                errors.append(f'board {device_id}: {error}')
                continue
            response.device_ids.append(device_id)
            response.info.append(text)
        response.success = not errors
        response.message = '; '.join(errors) if errors else f'info of boards {ids}'
        return response

    def _publish_diagnostics(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = self.diagnostics()
        self._diag_pub.publish(msg)

    def diagnostics(self) -> list[DiagnosticStatus]:
        """Return the diagnostic statuses: the bus, then one per board."""
        bus, worker, config = self.bus, self.worker, self.config
        name = self.get_name()
        if bus is None or worker is None or config is None:
            state = self._state_machine.current_state[1]
            try:
                port = str(self.get_parameter('port').value)
            except ParameterUninitializedException:
                port = ''
            return [DiagnosticStatus(
                name=f'{name}: bus', level=DiagnosticStatus.WARN, hardware_id=port,
                message=f'not configured (lifecycle state {state}): no port open, motors off')]
        rate = worker.achieved_rate()
        port_open = bus.is_open
        bus_status = DiagnosticStatus(name=f'{name}: bus', hardware_id=config.port)
        if not port_open:
            bus_status.level = DiagnosticStatus.ERROR
            bus_status.message = f'port lost, reopening every {config.reconnect_period:g} s'
        elif rate < 0.9 * config.rate and worker.cycles > 2 * config.rate:
            bus_status.level = DiagnosticStatus.WARN
            bus_status.message = f'loop rate {rate:.1f} Hz below the {config.rate:g} Hz target'
        else:
            bus_status.level = DiagnosticStatus.OK
            bus_status.message = f'{rate:.1f} Hz'
        bus_status.values = _key_values({
            'port_open': port_open, 'target_rate_hz': config.rate,
            'achieved_rate_hz': round(rate, 2), 'cycles': worker.cycles,
            'missed_cycles': worker.missed, 'incomplete_cycles': worker.incomplete,
            'last_cycle_ms': round(worker.last_duration * 1e3, 3),
            'max_cycle_ms': round(worker.max_duration * 1e3, 3),
            'disconnects': bus.disconnects, 'reconnects': bus.reconnects,
            'commands_accepted': self.commands_accepted,
            'commands_refused': self.commands_refused,
            'commands_clamped': self.commands_clamped,
            'active': self._active})
        statuses = [bus_status]
        wanted = worker.motors_wanted()
        for k, (device_id, joint) in enumerate(zip(config.device_ids, config.joint_names)):
            board = bus.boards[device_id]
            counters = board.counters
            status = DiagnosticStatus(name=f'{name}: {joint} (ID {device_id})',
                                      hardware_id=f'{config.port}#{device_id}')
            if not port_open or not board.responding:
                status.level = DiagnosticStatus.ERROR
                status.message = 'not answering' if port_open else 'port lost'
            elif board.identity_error is not None:
                status.level = DiagnosticStatus.ERROR
                status.message = board.identity_error
            elif not board.verified:
                status.level = DiagnosticStatus.WARN
                status.message = 'answers; identity not verified yet (no motor references)'
            elif counters.consecutive_failures:
                status.level = DiagnosticStatus.WARN
                status.message = f'{counters.consecutive_failures} failed requests in a row'
            else:
                status.level = DiagnosticStatus.OK
                status.message = 'connected'
            age = (bus.clock() - board.last_reply) if board.last_reply is not None else -1.0
            status.values = _key_values({
                'connected': bool(port_open and board.responding),
                'identity_verified': board.verified,
                'motors_wanted_on': bool(wanted[k]), 'motors_on': board.motors_on,
                'firmware': board.firmware_version, 'resolutions': list(board.resolutions),
                'last_reply_age_s': round(age, 4), **counters.as_dict()})
            statuses.append(status)
        return statuses

    def start_autostart(self) -> None:
        """
        Configure and activate the node, retrying configure until it succeeds.

        The port may not exist yet (a simulator starting alongside, an adapter plugged in
        later), so a failed configure is retried every ``reconnect_period`` from a timer; the
        executor keeps spinning meanwhile. Activation is tried once after a configure.
        """
        period = float(self.get_parameter('reconnect_period').value)
        attempts = [0]

        def attempt() -> None:
            if self.config is not None:  # configured meanwhile (e.g. by a lifecycle manager)
                timer.cancel()
                return
            attempts[0] += 1
            if self.trigger_configure() != _SUCCESS:
                if attempts[0] == 1:
                    self.get_logger().warning(
                        f'autostart: configure failed; retrying every {period:g} s')
                return
            timer.cancel()
            if self.trigger_activate() != _SUCCESS:
                self.get_logger().error('autostart: activate failed')
            else:
                self.get_logger().info(f'autostart: active after {attempts[0]} attempt(s)')

        timer = self.create_timer(period, attempt, clock=self._steady_clock)
        attempt()


def _key_values(values: dict) -> list[KeyValue]:
    return [KeyValue(key=key, value=str(value)) for key, value in values.items()]


def main(args: list[str] | None = None) -> None:
    """Run the driver (Jazzy pattern); with ``autostart`` it configures and activates."""
    def autostart(node: QbmoveDriverNode) -> None:
        if node.get_parameter('autostart').value:
            node.start_autostart()

    # A single-threaded executor, although ~/get_info then holds commands back while it reads
    # (~20 ms on the simulator, up to its timeouts on a slow board):
    # rclpy 7.1's MultiThreadedExecutor spins without waiting while a callback sits in its pool
    # queue (ros2/rclpy#1452), and that loop took the GIL from the bus thread: at 100 Hz with
    # 4 boards it ran 63-98 Hz against 100 Hz here (bench/driver_rate.py --node).  The bus
    # thread holds the motors at their last references meanwhile.
    spin_node(QbmoveDriverNode, args, on_start=autostart)


if __name__ == '__main__':
    main()
