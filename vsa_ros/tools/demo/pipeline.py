"""The demo's run over ROS: start the nodes, train, shape, perturb, estimate, track."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
import sys
import threading
import time
from typing import Any, Callable, Sequence

import numpy as np

from vsa_ros.tools.demo.client import DemoClient, Latest, Recorder
from vsa_ros.tools.demo.processes import Child, ProcessSupervisor
from vsa_ros.tools.demo.report import CaseResult, matrix_of
from vsa_ros.tools.demo.settings import (BOARD_ASYMMETRY, DemoError, DEVICE_IDS, find_config,
                                         JOINT_NAMES, LINK_LENGTHS, say, Settings,
                                         SHAPER_POSITION_LIMITS, SHAPER_STIFFNESS_LIMITS,
                                         write_params_file)


class Pipeline:
    """
    Start the nodes, train if needed, run the two shaping cases and collect their data.

    Parameters
    ----------
    settings : Settings
        Durations and sizes.
    supervisor : ProcessSupervisor
        Starts and stops the child processes.
    client : DemoClient
        The demo's ROS node.
    output : Path
        Output folder (logs, parameter files, model).
    model_dir : Path
        Folder of the controller's model file.

    """

    def __init__(self, settings: Settings, supervisor: ProcessSupervisor, client: DemoClient,
                 output: Path, model_dir: Path) -> None:
        self.settings = settings
        self.supervisor = supervisor
        self.client = client
        self.output = output
        self.model_dir = model_dir
        self.params_dir = output / 'logs' / 'params'
        self.params_dir.mkdir(parents=True, exist_ok=True)
        self.notes: list[str] = []
        self.step_times: dict[str, float] = {}
        self.trained = False
        self.training_steps: dict[str, int] = {}
        self.learned: dict[str, dict[str, Any]] = {}
        self.sim_info: dict[str, Any] = {}
        self.controller: Child | None = None
        self.arm_runs: dict[str, dict[str, Any]] = {}

    # -- helpers ---------------------------------------------------------------------------

    def _params(self, node: str, parameters: dict[str, Any]) -> list[str]:
        # The package's parameter file first (when it has one), the demo's values on top.
        arguments = ['--ros-args']
        try:
            arguments += ['--params-file', str(find_config(f'{node}.param.yaml'))]
        except DemoError:
            pass
        path = write_params_file(self.params_dir / f'{node}.yaml', node, parameters)
        return arguments + ['--params-file', str(path)]

    def _timed(self, step: str, function: Callable[[], Any]) -> Any:
        start = time.monotonic()
        say(f'{step} ...')
        result = function()
        self.step_times[step] = time.monotonic() - start
        say(f'{step}: done in {self.step_times[step]:.1f} s')
        return result

    # -- start-up --------------------------------------------------------------------------

    def start_simulator(self) -> list[str]:
        """Start vsa_sim (four boards on ptys, the arm, the perturber); return the pty paths."""
        step = 'start vsa_sim'
        ports_file = self.output / 'logs' / 'sim_ports.json'
        ports_file.unlink(missing_ok=True)
        self.supervisor.start('vsa_sim', 'vsa_sim', self._params('vsa_sim', {
            'n_boards': len(DEVICE_IDS),
            'board_ids': list(DEVICE_IDS),
            # Every board its own asymmetric springs: k (1 + a) and k (1 - a).
            'asymmetry': list(BOARD_ASYMMETRY),
            'link_length': LINK_LENGTHS[0],
            'one_bus': True,  # one RS-485 chain behind one port: one driver for all four
            'ports_file': str(ports_file),
            'seed': self.settings.seed,
            'true_joint_state_rate': 50.0,  # Fig. 5 over ROS scores the true joints
        }), stop_last=True)
        deadline = time.monotonic() + self.settings.startup_timeout
        while not ports_file.is_file():
            self.supervisor.check_alive(step)
            if time.monotonic() > deadline:
                raise DemoError(step, f'vsa_sim wrote no pty paths to {ports_file} within '
                                f'{self.settings.startup_timeout:.0f} s')
            time.sleep(0.05)
        info = json.loads(ports_file.read_text(encoding='utf-8'))
        self.sim_info = info
        ports = [str(port['path']) for port in info.get('ports', [])]
        if not ports:
            raise DemoError(step, f'{ports_file} lists no port: {info}')
        say(f'vsa_sim: boards {DEVICE_IDS} on {ports[0]}')
        return ports

    def start_nodes(self, ports: Sequence[str]) -> None:
        """Start the driver, the controller, the shaper and the estimator (in parallel)."""
        self.supervisor.start('qbmove_driver', 'qbmove_driver', self._params('qbmove_driver', {
            'port': ports[0],
            'device_ids': list(DEVICE_IDS),
            'joint_names': list(JOINT_NAMES),
        }))
        self.controller = self.supervisor.start('lwpr_controller', 'lwpr_controller',
                                                self._params('lwpr_controller', {
                                                    'joint_names': list(JOINT_NAMES),
                                                    'model_path': str(self.model_dir) + os.sep,
                                                    'learning': False,
                                                    'save_period': 0.0,
                                                }))
        self.supervisor.start('stiffness_shaper', 'stiffness_shaper', self._params(
            'stiffness_shaper', {
                'link_lengths': list(LINK_LENGTHS),
                'joint_names': list(JOINT_NAMES),
                'joint_position_limits': list(SHAPER_POSITION_LIMITS),
                'joint_stiffness_limits': list(SHAPER_STIFFNESS_LIMITS),
                'initial_positions': [0.5, 0.5, 0.5, 0.5],
            }))
        self.supervisor.start('stiffness_estimator', 'stiffness_estimator', self._params(
            'stiffness_estimator', {
                'window': 0,
                'min_samples': 50,
                'publish_rate': 5.0,
            }))

    def model_files(self) -> list[Path]:
        # lwpr_controller_node.model_files: <model_path>/<joint>.lwpr
        return [self.model_dir / f'{name}.lwpr' for name in JOINT_NAMES]

    def subscribe(self) -> None:
        """Subscribe the demo's node to everything it waits for or records."""
        from geometry_msgs.msg import PoseStamped, WrenchStamped
        from sensor_msgs.msg import JointState
        from vsa_interfaces.msg import CartesianStiffness, JointReferences, VsaJointState

        from vsa_ros.nodes.conversions import stamp_to_seconds

        c = self.client
        self.joint_states = Latest()
        self.vsa_state = Latest()
        self.true_stiffness = Latest()
        self.estimated_stiffness = Latest()
        self.commanded_stiffness = Latest()
        self.wrench_recorder = Recorder(lambda m: (stamp_to_seconds(m.header.stamp),
                                                   m.wrench.force.x, m.wrench.force.y))
        self.pose_recorder = Recorder(lambda m: (stamp_to_seconds(m.header.stamp),
                                                 m.pose.position.x, m.pose.position.y))
        self.wrench_latest = Latest()
        c.subscribe(JointState, 'joint_states', self.joint_states.put, depth=10)
        # The controller's lag: arrival of vsa_state here against the driver's stamp it carries.
        self.vsa_state_recorder = Recorder(lambda m: (time.time(),
                                                      stamp_to_seconds(m.header.stamp)))

        def on_vsa_state(message: Any) -> None:
            self.vsa_state.put(message)
            self.vsa_state_recorder.put(message)

        c.subscribe(VsaJointState, 'vsa_state', on_vsa_state, depth=10)
        c.subscribe(CartesianStiffness, 'true_stiffness', self.true_stiffness.put, depth=10)
        # One publisher of the references for training and tracking (each new one would have
        # to be discovered by the controller again).
        self.references = c.publisher(JointReferences, 'joint_references')
        n = len(JOINT_NAMES)
        self.true_joint_recorder = Recorder(lambda m: (
            (stamp_to_seconds(m.header.stamp), *m.position, *m.stiffness)
            if list(m.name) == list(JOINT_NAMES) else (math.nan,) * (1 + 2 * n)))
        c.subscribe(VsaJointState, 'true_joint_state', self.true_joint_recorder.put, depth=100)
        c.subscribe(CartesianStiffness, 'estimated_stiffness', self.estimated_stiffness.put,
                    depth=10)
        c.subscribe(CartesianStiffness, 'commanded_stiffness', self.commanded_stiffness.put,
                    latched=True, depth=1)

        def on_wrench(message: Any) -> None:
            self.wrench_recorder.put(message)
            self.wrench_latest.put(message)

        c.subscribe(WrenchStamped, 'wrench', on_wrench, depth=500)
        c.subscribe(PoseStamped, 'pose', self.pose_recorder.put, depth=500)

    def bring_up_driver(self) -> None:
        """Configure and activate the driver's lifecycle, switch the motors on."""
        from lifecycle_msgs.msg import State, Transition
        from lifecycle_msgs.srv import ChangeState, GetState
        from std_srvs.srv import SetBool

        step = 'qbmove_driver lifecycle'
        c, s = self.client, self.settings
        c.wait_for_service(ChangeState, '/qbmove_driver/change_state', s.startup_timeout, step,
                           self.supervisor)
        for transition, label in ((Transition.TRANSITION_CONFIGURE, 'configure'),
                                  (Transition.TRANSITION_ACTIVATE, 'activate')):
            request = ChangeState.Request()
            request.transition.id = transition
            response = c.call(ChangeState, '/qbmove_driver/change_state', request,
                              s.service_timeout, step)
            if not response.success:
                raise DemoError(step, f'transition {label} refused; end of the driver log:\n'
                                f'{self.supervisor.children[1].log_tail()}')
        state = c.call(GetState, '/qbmove_driver/get_state', GetState.Request(),
                       s.service_timeout, step)
        if state.current_state.id != State.PRIMARY_STATE_ACTIVE:
            raise DemoError(step, f'driver is {state.current_state.label!r}, not active')
        c.wait_for_service(SetBool, '/qbmove_driver/activate', s.service_timeout, step)
        response = c.call(SetBool, '/qbmove_driver/activate', SetBool.Request(data=True),
                          s.service_timeout, step)
        if not response.success:
            raise DemoError(step, f'~/activate refused: {response.message}')
        c.wait_for_message(self.joint_states, 'joint_states', s.startup_timeout, step,
                           self.supervisor)

    def wait_for_nodes(self) -> None:
        """Wait for every service and topic the experiment needs, naming what is missing."""
        from std_srvs.srv import SetBool, Trigger
        from vsa_interfaces.srv import ShapeStiffness

        step = 'wait for nodes'
        c, s = self.client, self.settings
        for srv_type, name in ((ShapeStiffness, '/stiffness_shaper/shape_stiffness'),
                               (Trigger, '/stiffness_estimator/reset'),
                               (SetBool, '/vsa_sim/perturb'),
                               (SetBool, '/lwpr_controller/set_learning')):
            c.wait_for_service(srv_type, name, s.startup_timeout, step, self.supervisor)
        c.wait_for_message(self.true_stiffness, 'true_stiffness', s.startup_timeout, step,
                           self.supervisor)
        c.wait_for_message(self.vsa_state, 'vsa_state', s.startup_timeout, step,
                           self.supervisor)

    # -- the experiment --------------------------------------------------------------------

    def set_learning(self, enabled: bool) -> None:
        """Switch the controller's online learning (off while the cases run: fixed commands)."""
        from std_srvs.srv import SetBool
        response = self.client.call(SetBool, '/lwpr_controller/set_learning',
                                    SetBool.Request(data=enabled), self.settings.service_timeout,
                                    'lwpr_controller set_learning')
        if not response.success:
            raise DemoError('lwpr_controller set_learning', response.message)

    def run_case(self, case: CaseResult) -> CaseResult:
        """Shape, apply, settle, read the true K_c, perturb, read the estimate."""
        from std_srvs.srv import SetBool, Trigger
        from vsa_interfaces.srv import ShapeStiffness

        c, s = self.client, self.settings
        step = f'{case.name}: shape_stiffness'
        request = ShapeStiffness.Request()
        request.target_x, request.target_y = case.target_position
        request.target_kx, request.target_ky = float(case.target[0, 0]), float(case.target[1, 1])
        request.full_matrix = case.full_matrix
        request.target_kxy = float(case.target[0, 1]) if case.full_matrix else 0.0
        request.weight_x = request.weight_y = 1.0
        request.n_starts = 0
        request.apply = True
        applied_at = time.monotonic()
        response = c.call(ShapeStiffness, '/stiffness_shaper/shape_stiffness', request,
                          s.service_timeout, step)
        case.shaper_success = bool(response.success)
        case.shaper_message = response.message
        case.solve_time = float(response.solve_time)
        case.objective = float(response.objective)
        case.joint_positions = list(response.joint_positions)
        case.joint_stiffnesses = list(response.joint_stiffnesses)
        case.achieved_position = [response.achieved_x, response.achieved_y]
        case.commanded = matrix_of(response)
        if not response.success or not response.applied:
            raise DemoError(step, f'the shaper found no applicable solution: {response.message}')
        say(f'{case.name}: shaper solved in {1e3 * case.solve_time:.1f} ms, joints '
            f'{np.round(case.joint_positions, 3).tolist()} rad, stiffness '
            f'{np.round(case.joint_stiffnesses, 2).tolist()} N*m/rad')

        step = f'{case.name}: settle'
        case.settled, case.true = self.wait_settled(step, applied_at)
        case.settle_time = time.monotonic() - applied_at
        state = self.vsa_state.message
        if state is not None:
            case.measured_joint_positions = [float(v) for v in state.position]
            case.observed_joint_stiffnesses = [float(v) for v in state.stiffness]
            case.clamped = [bool(v) for v in state.clamped]
        if not case.settled:
            self.notes.append(f'{case.name}: the arm had not settled after '
                              f'{s.settle_timeout:.0f} s; true K_c taken as it was')

        step = f'{case.name}: perturb'
        self.pose_recorder.start()
        self.wrench_recorder.start()
        response = c.call(SetBool, '/vsa_sim/perturb', SetBool.Request(data=True),
                          s.service_timeout, step)
        if not response.success:
            raise DemoError(step, f'vsa_sim refused to perturb: {response.message}')
        # service_timeout, not a few seconds: on a loaded machine the first sample can lag.
        c.wait_for_message(self.wrench_latest, 'wrench', s.service_timeout, step,
                           self.supervisor, after=time.monotonic())
        reset = c.call(Trigger, '/stiffness_estimator/reset', Trigger.Request(),
                       s.service_timeout, step)
        reset_at = time.monotonic()
        if not reset.success:
            raise DemoError(step, f'stiffness_estimator reset refused: {reset.message}')
        end = reset_at + s.perturb_duration
        while time.monotonic() < end:
            self.supervisor.check_alive(step)
            time.sleep(0.2)
        estimate = c.wait_for_message(
            self.estimated_stiffness, 'estimated_stiffness', s.service_timeout, step,
            self.supervisor,
            predicate=lambda m: m.n_samples >= s.min_estimate_samples,
            after=time.monotonic())
        c.call(SetBool, '/vsa_sim/perturb', SetBool.Request(data=False), s.service_timeout,
               step)
        poses = self.pose_recorder.stop()
        wrenches = self.wrench_recorder.stop()
        case.estimated = matrix_of(estimate)
        case.estimated_std = [float(estimate.std_k11), float(estimate.std_k12),
                              float(estimate.std_k22)]
        case.n_samples = int(estimate.n_samples)
        case.residual_rms = float(estimate.residual_rms)
        case.perturbation = {'poses': poses, 'wrenches': wrenches,
                             'reset_stamp': np.array(self.client.node.get_clock().now()
                                                     .nanoseconds * 1e-9 - (time.monotonic()
                                                                            - reset_at))}
        # Let the perturber return the end effector before the next case (>= 0.6 s), and let
        # the estimator take what it still has queued.
        if not self.wait_estimator_drained(step):
            self.notes.append(f'{case.name}: the estimator still took samples '
                              f'{s.service_timeout:.0f} s after the perturbation')
        return case

    def wait_estimator_drained(self, step: str) -> bool:
        """
        Wait until the estimator's sample count stops growing (>= 0.6 s); return whether it did.

        Under load the estimator's callbacks lag the simulator by seconds and its stale policy
        keeps those samples (stiffness_estimator_node.py); the next case resets it only after
        its own perturbation started, so samples of this case still queued by then would join
        the next case's estimate.

        """
        s = self.settings
        start = time.monotonic()
        since = start
        steady: tuple[float, int] | None = None
        while time.monotonic() < start + s.service_timeout:
            self.supervisor.check_alive(step)
            message = self.estimated_stiffness.wait(timeout=1.0, after=since)
            if message is None:
                continue
            since = self.estimated_stiffness.received
            if steady is None or message.n_samples != steady[1]:
                steady = (since, int(message.n_samples))
            elif since - steady[0] >= 0.6:
                return True
        return False

    def wait_settled(self, step: str, since: float) -> tuple[bool, np.ndarray]:
        """
        Wait until the simulator's true K_c is steady; return (settled, mean true K_c).

        Steady: over `settle_window` seconds every element stays within 0.5 % of the largest
        element's magnitude.

        """
        s = self.settings
        history: list[tuple[float, np.ndarray]] = []
        deadline = since + s.settle_timeout
        last_count = -1
        while True:
            self.supervisor.check_alive(step)
            message = self.true_stiffness.wait(timeout=1.0, after=since)
            now = time.monotonic()
            if message is not None and self.true_stiffness.count != last_count:
                last_count = self.true_stiffness.count
                history.append((now, matrix_of(message)))
            history = [(t, m) for t, m in history if t >= now - s.settle_window]
            if (len(history) >= 3 and history[-1][0] - history[0][0] >= 0.8 * s.settle_window
                    and now - since >= 1.0):
                stack = np.array([m for _, m in history])
                scale = np.abs(stack).max()
                if np.ptp(stack, axis=0).max() <= 0.005 * scale:
                    return True, stack.mean(axis=0)
            if now > deadline:
                if not history:
                    raise DemoError(step, 'no true_stiffness from vsa_sim while settling')
                return False, np.array([m for _, m in history]).mean(axis=0)
            time.sleep(0.1)

    # -- training --------------------------------------------------------------------------

    def train(self) -> int:
        """
        Play the training patterns (article Fig. 3) to every joint while the controller learns.

        The patterns are motor references; they go to the controller as joint references
        (shaft position, stiffness) through the static model (eq. 4-5), so the controller's
        motor commands follow the pattern and it learns from the measured, quasi-static states.
        Each step is held until every joint has rested (`RestPacer`, the controller's gate on
        the measured joint_states) or ``training_max_hold`` passed: the arm's links ring for
        about a second after a step. Returns the number of steps played.

        """
        from sensor_msgs.msg import JointState
        from tqdm import tqdm
        from vsa_interfaces.msg import JointReferences

        from vsa_ros.core.qbmove_model import QbmoveModel
        from vsa_ros.core.timebase import RelativeTime
        from vsa_ros.core.training_patterns import RestPacer, training_sequence
        from vsa_ros.nodes.conversions import (joint_measurements_from_joint_state,
                                               stamp_to_nanoseconds)

        s = self.settings
        sequence = training_sequence(step_duration=s.training_max_hold,
                                     patterns=s.training_patterns, step_deg=s.training_step_deg)
        model = QbmoveModel()
        q1, q2 = sequence.q1, sequence.q2
        positions = 0.5 * (q1 + q2)
        stiffnesses = np.asarray(model.stiffness(positions, np.maximum(q1, q2),
                                                 np.minimum(q1, q2)), dtype=float)
        pacer = RestPacer(len(JOINT_NAMES), rest_duration=s.training_rest_duration,
                          min_hold=s.training_min_hold, max_hold=s.training_max_hold)
        condition = threading.Condition()
        # As the controller: seconds since the first stamp, exact from integer nanoseconds.
        clock = RelativeTime()

        def on_joint_states(message: Any) -> None:
            rows = joint_measurements_from_joint_state(message, JOINT_NAMES)
            t = clock.seconds(stamp_to_nanoseconds(message.header.stamp))
            with condition:
                if pacer.update(t, rows[:, 2], rows[:, 0], rows[:, 1]):
                    condition.notify_all()

        self.client.subscribe(JointState, 'joint_states', on_joint_states, depth=50)
        publisher = self.references
        patterns = ', '.join(map(str, s.training_patterns))
        with tqdm(total=len(sequence), desc=f'training (patterns {patterns})', unit='step',
                  file=sys.stdout, dynamic_ncols=False, ncols=90) as bar:
            for index in range(len(sequence)):
                self.supervisor.check_alive('training')
                message = JointReferences()
                message.header.stamp = self.client.node.get_clock().now().to_msg()
                message.name = list(JOINT_NAMES)
                message.position = [float(positions[index])] * len(JOINT_NAMES)
                message.stiffness = [float(stiffnesses[index])] * len(JOINT_NAMES)
                with condition:
                    pacer.start_step()
                publisher.publish(message)
                with condition:
                    # Wall-clock fallback in case joint_states stop: a little over max_hold.
                    condition.wait_for(pacer.done, timeout=s.training_max_hold + 1.0)
                    pacer.end_step()
                bar.update(1)
        self.training_steps = {'rested': pacer.rested_steps,
                               'timed_out': pacer.timed_out_steps}
        say(f'training: {pacer.rested_steps} steps ended at rest, {pacer.timed_out_steps} '
            f'after {s.training_max_hold:g} s')
        return len(sequence)

    def track(self, label: str) -> dict[str, Any]:
        """
        Send `tracking_reference` to every joint through the controller; score the true joints.

        The references go to the running controller as joint references at
        ``tracking_period``; vsa_sim's ``true_joint_state`` (true shaft angles, eq. 5 with the
        boards' real springs) is compared with the reference that was in force at each of its
        stamps. Returns times [s], the reference, the true positions and stiffnesses, shape
        (n, joints), and their RMS errors per joint.

        """
        from vsa_interfaces.msg import JointReferences

        from vsa_ros.sim.actuator_rig import tracking_reference

        s = self.settings
        step = f'Fig. 5 over ROS: {label}'
        t_ref, x_ref, k_ref = tracking_reference(s.tracking_duration, s.tracking_period)
        publisher = self.references
        n = len(JOINT_NAMES)

        def send(position: float, stiffness: float) -> float:
            message = JointReferences()
            stamp = self.client.node.get_clock().now()
            message.header.stamp = stamp.to_msg()
            message.name = list(JOINT_NAMES)
            message.position = [float(position)] * n
            message.stiffness = [float(stiffness)] * n
            publisher.publish(message)
            return stamp.nanoseconds * 1e-9

        sent_at = time.monotonic()
        while time.monotonic() - sent_at < s.tracking_settle:  # from rest at the first point
            send(x_ref[0], k_ref[0])
            time.sleep(0.1)
        self.true_joint_recorder.start()
        self.vsa_state_recorder.start()
        start = time.monotonic()
        stamps = np.empty_like(t_ref)
        for index in range(len(t_ref)):
            self.supervisor.check_alive(step)
            delay = start + t_ref[index] - time.monotonic()
            if delay > 0.0:
                time.sleep(delay)
            stamps[index] = send(x_ref[index], k_ref[index])
        time.sleep(s.tracking_period)
        rows = self.true_joint_recorder.stop()
        states = self.vsa_state_recorder.stop()
        lag = states[:, 0] - states[:, 1] if states.size else np.full(1, math.nan)
        rows = rows[np.isfinite(rows[:, 0]) & (rows[:, 0] >= stamps[0])] if rows.size else rows
        if len(rows) < 10:
            raise DemoError(step, f'only {len(rows)} true_joint_state messages while tracking')
        # The reference in force at each true sample: the last one sent before its stamp.
        index = np.clip(np.searchsorted(stamps, rows[:, 0], side='right') - 1, 0, len(t_ref) - 1)
        position, stiffness = rows[:, 1:1 + n], rows[:, 1 + n:1 + 2 * n]
        return {
            'time': rows[:, 0] - stamps[0],
            'position_reference': x_ref[index], 'stiffness_reference': k_ref[index],
            'position': position, 'stiffness': stiffness,
            'position_rms': np.sqrt(np.mean((position - x_ref[index, None]) ** 2, axis=0)),
            'stiffness_rms': np.sqrt(np.mean((stiffness - k_ref[index, None]) ** 2, axis=0)),
            # joint_states sample -> the controller's vsa_state for it arriving here [s]
            'controller_lag': (float(np.median(lag)), float(np.percentile(lag, 95))),
        }

    def arm_tracking(self) -> dict[str, dict[str, Any]]:
        """
        Fig. 5 over ROS: track with the trained controller, then with the static model.

        The static model is a second controller started in the first one's place with no model
        files, learning off and its prior fixed to the nominal springs (``follow_observer``
        false): eq. 4-5 alone, as the learned controller started.

        """
        runs = {'learned': self._timed('Fig. 5 over ROS: learned controller',
                                       lambda: self.track('learned controller'))}
        self.supervisor.stop(self.controller)
        self.controller = self.supervisor.start('lwpr_controller_static', 'lwpr_controller',
                                                self._params('lwpr_controller', {
                                                    'joint_names': list(JOINT_NAMES),
                                                    'model_path': '',
                                                    'learning': False,
                                                    'follow_observer': False,
                                                    'save_period': 0.0,
                                                }))
        started = time.monotonic()
        self.client.wait_for_message(self.vsa_state, 'vsa_state', self.settings.startup_timeout,
                                     'static controller start', self.supervisor, after=started)
        runs['static'] = self._timed('Fig. 5 over ROS: static model',
                                     lambda: self.track('static model'))
        return runs

    def report_models(self) -> dict[str, dict[str, Any]]:
        """Print and return what each joint's saved model learned (samples, RFs per output)."""
        from vsa_ros.core.lwpr import LWPR

        learned: dict[str, dict[str, Any]] = {}
        for name, path in zip(JOINT_NAMES, self.model_files()):
            model = LWPR.load(path)
            observer = path.with_name(path.name + '.observer.npz')
            observer_samples = 0
            if observer.is_file():
                with np.load(observer, allow_pickle=False) as data:
                    observer_samples = int(float(data['n_samples']))
            learned[name] = {'samples': int(model.n_data),
                             'receptive_fields': [int(n) for n in model.num_rfs],
                             'observer_samples': observer_samples}
            say(f'model of {name}: learned from {int(model.n_data)} samples, receptive fields '
                f'{[int(n) for n in model.num_rfs]} per output, observer '
                f'{observer_samples} quasi-static samples')
        return learned

    def save_model(self) -> None:
        from std_srvs.srv import Trigger
        response = self.client.call(Trigger, '/lwpr_controller/save_model', Trigger.Request(),
                                    self.settings.service_timeout, 'lwpr_controller save_model')
        if not response.success:
            raise DemoError('lwpr_controller save_model', response.message)

    # -- the whole run ---------------------------------------------------------------------

    def execute(self, cases: Sequence[CaseResult],
                before_cases: Callable[[], Any] | None = None) -> list[CaseResult]:
        """Run every step; raise DemoError naming the step that failed."""
        self.subscribe()
        ports = self._timed('start vsa_sim', self.start_simulator)
        self._timed('start driver, controller, shaper, estimator',
                    lambda: self.start_nodes(ports))
        self._timed('driver lifecycle: configure, activate', self.bring_up_driver)
        self._timed('wait for nodes', self.wait_for_nodes)
        if all(path.is_file() for path in self.model_files()):
            say(f'using the saved models in {self.model_dir} (no training)')
        else:
            say(f'no model in {self.model_dir}: training from the five patterns')
            self.set_learning(True)
            self._timed('training', self.train)
            self.save_model()
            self.trained = True
        self.learned = self.report_models()
        self.set_learning(False)
        if before_cases is not None:
            # The perturbation cases need the CPU: the estimator drops samples that arrive late.
            self._timed('wait for the actuator experiment (Fig. 5, 6)', before_cases)
        done = []
        for case in cases:
            done.append(self._timed(f'case {case.name}', lambda case=case: self.run_case(case)))
        # Last, as it replaces the trained controller by a static one.
        self.arm_runs = self.arm_tracking()
        return done
