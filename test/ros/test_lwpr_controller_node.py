"""lwpr_controller in-process: references -> motor commands, online learning, services, files."""

import contextlib
import math
import sys
import time

from builtin_interfaces.msg import Duration, Time
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from vsa_interfaces.msg import JointReferences, VsaJointState

from vsa_test_support import spinning, wait_for

from vsa_ros.core.joint_learner import JointLearner
from vsa_ros.core.lwpr import LWPR
from vsa_ros.core.qbmove_model import SpringParameters
from vsa_ros.nodes.conversions import joint_state_from_measurements, seconds_to_stamp
from vsa_ros.nodes.lwpr_controller_node import LwprControllerNode
from vsa_ros.sim.qbmove_physics import QbmovePhysics, QbmovePhysicsParams

A = 6.8465
K = 0.0223


def nominal_preset(stiffness):
    """Preset of two nominal springs for a stiffness, from eq. (5): S = 2ak cosh(a p)."""
    return math.acosh(stiffness / (2 * A * K)) / A


class Harness:
    """A controller node plus a test node publishing its inputs and collecting its outputs."""

    def __init__(self, executor, context, **parameters):
        overrides = [Parameter('joint_names', value=parameters.pop('joint_names', ['j1'])),
                     Parameter('torque_constant', value=1 / 1.5),
                     Parameter('command_period', value=0.0)]
        overrides += [Parameter(name, value=value) for name, value in parameters.items()]
        self.controller = LwprControllerNode(context=context, parameter_overrides=overrides)
        self.node = rclpy.create_node('controller_test', context=context)
        self.commands = []
        self.states = []
        self.node.create_subscription(JointState, 'motor_commands', self.commands.append, 100)
        self.node.create_subscription(VsaJointState, 'vsa_state', self.states.append, 100)
        self.references = self.node.create_publisher(JointReferences, 'joint_references', 10)
        self.joint_states = self.node.create_publisher(JointState, 'joint_states', 100)
        self.save = self.node.create_client(Trigger, '/lwpr_controller/save_model')
        self.set_learning = self.node.create_client(SetBool, '/lwpr_controller/set_learning')
        executor.add_node(self.controller)
        executor.add_node(self.node)
        self._spinning = contextlib.ExitStack()
        self._spinning.enter_context(spinning(executor))
        assert wait_for(lambda: self.references.get_subscription_count() > 0
                        and self.joint_states.get_subscription_count() > 0
                        and self.controller.count_publishers('joint_states') > 0)
        assert wait_for(lambda: self.node.count_subscribers('vsa_state') > 0
                        and self.controller._state_pub.get_subscription_count() > 0
                        and self.controller._command_pub.get_subscription_count() > 0)

    def send_references(self, names, positions, stiffnesses):
        msg = JointReferences()
        msg.name = list(names)
        msg.position = [float(v) for v in positions]
        msg.stiffness = [float(v) for v in stiffnesses]
        before = len(self.commands)
        self.references.publish(msg)
        return before

    def call(self, client, request):
        assert client.wait_for_service(timeout_sec=5.0)
        future = client.call_async(request)
        assert wait_for(future.done)
        return future.result()

    def close(self):
        """Stop spinning (joins the thread), then destroy the nodes the executor forgot."""
        self._spinning.close()
        self.node.destroy_node()
        self.controller.destroy_node()


@pytest.fixture
def harness_factory(ros_executor, ros_context):
    harnesses = []

    def make(**parameters):
        harness = Harness(ros_executor, ros_context, **parameters)
        harnesses.append(harness)
        return harness

    yield make
    for harness in harnesses:
        harness.close()


def last_command(harness):
    msg = harness.commands[-1]
    return dict(zip(msg.name, msg.position))


def test_references_in_give_static_inverse_motor_commands_out(harness_factory):
    harness = harness_factory(joint_names=['j1', 'j2'])
    before = harness.send_references(['j2', 'j1'], [-0.4, 0.3], [2.0, 6.0])
    assert wait_for(lambda: len(harness.commands) > before)
    command = last_command(harness)
    for name, x, s in (('j1', 0.3, 6.0), ('j2', -0.4, 2.0)):
        p = nominal_preset(s)  # no model yet: the static inverse of eq. (4)-(5)
        assert command[f'{name}_motor1'] == pytest.approx(x + p, abs=1e-9)
        assert command[f'{name}_motor2'] == pytest.approx(x - p, abs=1e-9)
    # Empty names mean the controller's joint order.
    before = harness.send_references([], [0.1, 0.2], [3.0, 3.0])
    assert wait_for(lambda: len(harness.commands) > before)
    command = last_command(harness)
    assert command['j2_motor1'] == pytest.approx(0.2 + nominal_preset(3.0), abs=1e-9)


def _identified_joint_file(folder):
    # An observer that identified asymmetric springs (spring 2 30 % stiffer) from exact rests,
    # saved as the controller saves a joint: <folder>/j1.lwpr and its observer tables.
    from vsa_ros.core.joint_learner import ObservedJoint, save_joint
    from vsa_ros.core.stiffness_observer import StiffnessObserver, StiffnessObserverConfig
    springs = ((K, A), (1.3 * K, A))
    observer = StiffnessObserver(StiffnessObserverConfig(torque_constant=1 / 1.5))
    t = 0.0
    for mean in np.linspace(-0.6, 0.6, 7):
        for preset in np.linspace(0.0, 0.6, 13):
            q1, q2 = mean + preset, mean - preset
            low, high = q2, q1
            for _ in range(60):  # the shaft's spring balance by bisection
                x = 0.5 * (low + high)
                net = sum(k * math.sinh(a * (x - q)) for (k, a), q in zip(springs, (q1, q2)))
                low, high = (x, high) if net < 0.0 else (low, x)
            currents = [-1.5 * k * math.sinh(a * (x - q)) for (k, a), q in zip(springs, (q1, q2))]
            for _ in range(5):
                observer.update(t, q1, q2, x, *currents, quasi_static=True)
                t += 0.01
    observer.fit()
    assert observer.model()[1]
    save_joint(folder / 'j1.lwpr', ObservedJoint(JointLearner(), observer))


@pytest.mark.parametrize('follow_observer', [True, False])
def test_follow_observer_chooses_between_identified_and_configured_springs(
        harness_factory, tmp_path, follow_observer):
    _identified_joint_file(tmp_path)
    harness = harness_factory(model_path=str(tmp_path) + '/', learning=False,
                              follow_observer=follow_observer)
    before = harness.send_references(['j1'], [0.2], [4.0])
    assert wait_for(lambda: len(harness.commands) > before)
    command = last_command(harness)
    nominal = (0.2 + nominal_preset(4.0), 0.2 - nominal_preset(4.0))
    off = max(abs(command['j1_motor1'] - nominal[0]), abs(command['j1_motor2'] - nominal[1]))
    if follow_observer:
        assert off > 0.01  # the inverse of the identified, asymmetric springs
    else:
        assert off < 1e-9  # prior_k, prior_a: the nominal springs


@pytest.mark.parametrize('names, positions, stiffnesses', [
    (['j1'], [math.nan], [5.0]),
    (['j1'], [0.1], [math.inf]),
    (['j1', 'j1'], [0.1, 0.2], [5.0, 5.0]),
    (['nope'], [0.1], [5.0]),
    (['j1'], [0.1, 0.2], [5.0]),
])
def test_bad_references_are_refused_and_change_nothing(harness_factory, names, positions,
                                                       stiffnesses):
    harness = harness_factory()
    before = harness.send_references(['j1'], [0.25], [4.0])
    assert wait_for(lambda: len(harness.commands) > before)
    good = last_command(harness)
    count = len(harness.commands)
    harness.send_references(names, positions, stiffnesses)
    assert wait_for(lambda: harness.controller.refused == 1)
    assert harness.controller._position_ref[0] == 0.25
    # The next good reference's command is the first one after the refused message: it
    # published nothing (messages of one publisher arrive in order).
    harness.send_references(['j1'], [-0.1], [3.0])
    assert wait_for(lambda: len(harness.commands) > count)
    assert len(harness.commands) == count + 1
    assert last_command(harness) != good


def publish_state(harness, t, motor1, motor2, shaft, currents=(0.0, 0.0), names=('j1',)):
    positions = np.array([[motor1, motor2, shaft]] * len(names))
    msg = joint_state_from_measurements(list(names), positions,
                                        np.array([currents] * len(names)),
                                        stamp=seconds_to_stamp(t))
    harness.joint_states.publish(msg)


def test_clamped_reference_is_reported_in_vsa_state(harness_factory):
    harness = harness_factory()
    before = harness.send_references(['j1'], [0.2], [40.0])
    assert wait_for(lambda: len(harness.commands) > before)
    command = last_command(harness)
    # 40 N*m/rad is beyond the nominal springs' 13.08 at max_preset 0.65 rad: preset clamped.
    assert command['j1_motor1'] - command['j1_motor2'] == pytest.approx(1.3, abs=1e-9)
    publish_state(harness, 1.0, command['j1_motor1'], command['j1_motor2'], 0.2)
    assert wait_for(lambda: len(harness.states) > 0)
    state = harness.states[-1]
    assert list(state.clamped) == [True]
    assert state.stiffness_reference[0] == 40.0
    assert state.motor1_reference[0] == pytest.approx(command['j1_motor1'])
    assert harness.controller.clamp_count >= 1


def test_learns_from_quasi_static_joint_states_and_set_learning_stops_it(harness_factory):
    harness = harness_factory(require_identified=False)
    board = QbmovePhysics(QbmovePhysicsParams(
        springs=(SpringParameters(), SpringParameters(k=0.0223 * 1.15))),
        motor_positions=(0.4, -0.2))
    shaft = board.static_equilibrium()
    # Held still: speeds are zero, the gate opens after window + min_duration = 0.2 s.
    for i in range(40):
        publish_state(harness, 10.0 + 0.01 * i, 0.4, -0.2, shaft, board.motor_currents)
    assert wait_for(lambda: len(harness.states) >= 40)
    learning = [state.learning[0] for state in harness.states]
    assert not any(learning[:19])
    assert all(learning[21:])
    rfs = harness.states[-1].num_rfs[0]
    assert rfs >= 2  # at least one receptive field per output
    response = harness.call(harness.set_learning, SetBool.Request(data=False))
    assert response.success
    count = len(harness.states)
    for i in range(40):
        publish_state(harness, 11.0 + 0.01 * i, 0.4, -0.2, shaft, board.motor_currents)
    assert wait_for(lambda: len(harness.states) >= count + 40)
    assert not any(state.learning[0] for state in harness.states[count:])
    # A moving joint does not teach it either.
    harness.call(harness.set_learning, SetBool.Request(data=True))
    count = len(harness.states)
    for i in range(40):
        publish_state(harness, 12.0 + 0.01 * i, 0.4 + 0.01 * i, -0.2, shaft)
    assert wait_for(lambda: len(harness.states) >= count + 40)
    assert not any(state.learning[0] for state in harness.states[count:])


def test_learns_from_epoch_stamped_periodic_joint_states(harness_factory):
    """Epoch-scale 10 ms stamps open the gate as stamps near 0 do (issue 16: it stayed shut)."""
    harness = harness_factory(require_identified=False)
    board = QbmovePhysics(QbmovePhysicsParams(), motor_positions=(0.4, -0.2))
    shaft = board.static_equilibrium()
    start_ns = 1_734_000_000_123_456_789
    for i in range(40):
        stamp_ns = start_ns + i * 10_000_000
        msg = joint_state_from_measurements(
            ['j1'], np.array([[0.4, -0.2, shaft]]), np.array([board.motor_currents]),
            stamp=Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000))
        harness.joint_states.publish(msg)
    assert wait_for(lambda: len(harness.states) >= 40)
    learning = [state.learning[0] for state in harness.states]
    # Window 0.1 s + min_duration 0.1 s: from the 21st sample on, as at small stamps.
    assert not any(learning[:19])
    assert all(learning[21:])


def test_reads_joint_states_named_as_qbrobotics_driver_names_them(harness_factory):
    harness = harness_factory(joint_names=['qbmove2'], require_identified=False)
    msg = JointState(name=['qbmove2_motor_1_joint', 'qbmove2_motor_2_joint',
                           'qbmove2_shaft_joint', 'qbmove2_stiffness_preset_virtual_joint'],
                     position=[0.4, -0.2, 0.1, 0.3], effort=[0.05, -0.05, 0.0, 0.0])
    for i in range(30):
        msg.header.stamp = seconds_to_stamp(10.0 + 0.01 * i)
        harness.joint_states.publish(msg)
    assert wait_for(lambda: len(harness.states) >= 30)
    state = harness.states[-1]
    assert list(state.name) == ['qbmove2'] and state.position[0] == 0.1
    assert state.learning[0]  # at rest: the gate opened on these samples


def trajectory(names, points):
    """Return a JointTrajectory of (time [s], positions) points."""
    msg = JointTrajectory(joint_names=list(names))
    for t, positions in points:
        msg.points.append(JointTrajectoryPoint(
            positions=[float(v) for v in positions],
            time_from_start=Duration(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))))
    return msg


def test_a_joint_trajectory_drives_the_motors_like_joint_references(harness_factory):
    harness = harness_factory(joint_names=['j1', 'j2'])
    publisher = harness.node.create_publisher(JointTrajectory, 'joint_trajectory', 10)
    assert wait_for(lambda: publisher.get_subscription_count() > 0)
    # j1 by stiffness, j2 through qbrobotics' preset joint (0.5 of max_preset 0.65 rad).
    publisher.publish(trajectory(
        ['j1', 'j1_stiffness', 'j2_shaft_joint', 'j2_stiffness_preset_virtual_joint'],
        [(0.0, [0.1, 5.0, -0.2, 0.0]), (1.0, [0.3, 5.0, -0.2, 0.5])]))
    end = 0.3 + nominal_preset(5.0)
    assert wait_for(lambda: harness.controller._trajectory is None and harness.commands
                    and abs(last_command(harness)['j1_motor1'] - end) < 1e-9, timeout=20.0)
    command = last_command(harness)
    # The end point, through the static inverse (eq. 5): motors at position +- preset.
    assert command['j1_motor1'] == pytest.approx(0.3 + nominal_preset(5.0), abs=1e-9)
    assert command['j1_motor2'] == pytest.approx(0.3 - nominal_preset(5.0), abs=1e-9)
    assert command['j2_motor1'] == pytest.approx(-0.2 + 0.5 * 0.65, abs=1e-6)
    # On the way, the references passed between the points.
    j1_positions = [dict(zip(m.name, m.position))['j1_motor1'] - nominal_preset(5.0)
                    for m in harness.commands]
    assert any(0.12 < p < 0.28 for p in j1_positions)
    assert j1_positions == sorted(j1_positions)


def test_a_bad_joint_trajectory_is_refused_and_changes_nothing(harness_factory):
    harness = harness_factory(joint_names=['j1'])
    publisher = harness.node.create_publisher(JointTrajectory, 'joint_trajectory', 10)
    assert wait_for(lambda: publisher.get_subscription_count() > 0)
    for msg in (trajectory(['j1', 'j9_stiffness'], [(0.0, [0.1, 5.0])]),
                trajectory(['j1'], [(0.0, [0.1])]),  # no stiffness and none to keep
                trajectory(['j1', 'j1_stiffness'], [(0.0, [math.nan, 5.0])]),
                trajectory(['j1', 'j1_stiffness'], [(0.2, [0.1, 5.0]), (0.1, [0.2, 5.0])])):
        refused = harness.controller.refused
        publisher.publish(msg)
        assert wait_for(lambda: harness.controller.refused == refused + 1)
    assert harness.commands == [] and np.isnan(harness.controller._position_ref[0])


def test_save_model_writes_a_loadable_file_that_a_new_node_loads(harness_factory, tmp_path):
    harness = harness_factory(require_identified=False, model_path=str(tmp_path) + '/')
    for i in range(40):
        publish_state(harness, 0.01 * i, 0.5, -0.1, 0.2, (0.1, -0.1))
    assert wait_for(lambda: len(harness.states) >= 40)
    response = harness.call(harness.save, Trigger.Request())
    assert response.success, response.message
    path = tmp_path / 'j1.lwpr'
    model = LWPR.load(path)
    assert sum(model.num_rfs) == harness.states[-1].num_rfs[0]
    assert (tmp_path / 'j1.lwpr.observer.npz').exists()
    # A second controller starts from the saved model: its feed-forward includes the residual.
    second = LwprControllerNode(
        context=harness.controller.context,
        parameter_overrides=[Parameter('joint_names', value=['j1']),
                             Parameter('torque_constant', value=1 / 1.5),
                             Parameter('model_path', value=str(tmp_path))])
    try:
        assert second.joints['j1'].learner.num_rfs == sum(model.num_rfs)
        a = second.joints['j1'].learner.predict(0.2, 5.0)
        b = harness.controller.joints['j1'].learner.predict(0.2, 5.0)
        assert (a.motor1, a.motor2) == (b.motor1, b.motor2)
    finally:
        second.destroy_node()


def test_save_without_model_path_fails_cleanly(harness_factory):
    harness = harness_factory()
    response = harness.call(harness.save, Trigger.Request())
    assert not response.success
    assert 'model_path' in response.message


def test_corrupt_model_file_is_rejected_at_start(ros_context, tmp_path):
    path = tmp_path / 'j1.lwpr'
    path.write_bytes(b'PK\x03\x04 not really a model')
    node = LwprControllerNode(
        context=ros_context,
        parameter_overrides=[Parameter('joint_names', value=['j1']),
                             Parameter('torque_constant', value=1 / 1.5),
                             Parameter('model_path', value=str(path))])
    try:
        learner = node.joints['j1'].learner
        assert learner.num_rfs == 0
        command = learner.predict(0.1, 5.0)
        assert command.motor1 == pytest.approx(0.1 + nominal_preset(5.0), abs=1e-9)
        # Kept aside for inspection; the next save writes a fresh model.
        assert (tmp_path / 'j1.lwpr.corrupt').read_bytes() == b'PK\x03\x04 not really a model'
        assert not path.exists()
    finally:
        node.destroy_node()


def test_model_is_saved_at_shutdown_after_learning(ros_context, tmp_path):
    node = LwprControllerNode(
        context=ros_context,
        parameter_overrides=[Parameter('joint_names', value=['j1']),
                             Parameter('torque_constant', value=1 / 1.5),
                             Parameter('require_identified', value=False),
                             Parameter('model_path', value=str(tmp_path / 'j1.lwpr'))])
    for i in range(40):
        msg = joint_state_from_measurements(['j1'], np.array([[0.5, -0.1, 0.2]]),
                                            np.array([[0.1, -0.1]]),
                                            stamp=seconds_to_stamp(0.01 * i))
        node._on_joint_states(msg)
    # The samples are queued for the learning thread: destroying the node learns them first.
    node.destroy_node()
    learned = node.joints['j1'].learner.num_rfs
    assert learned > 0
    assert sum(LWPR.load(tmp_path / 'j1.lwpr').num_rfs) == learned


@pytest.mark.parametrize('overrides, match', [
    ([Parameter('torque_constant', value=1.0)], 'joint_names'),
    ([Parameter('joint_names', value=['a'])], 'torque_constant'),
    ([Parameter('joint_names', value=['a', 'a']), Parameter('torque_constant', value=1.0)],
     'unique'),
    ([Parameter('joint_names', value=['a', 'b']), Parameter('torque_constant', value=1.0),
      Parameter('model_path', value='/tmp/some_file_not_a_dir.lwpr')], 'directory'),
    # Issue 15: names become file names <model_path>/<name>.lwpr; '../../x' wrote outside.
    ([Parameter('joint_names', value=['../../x']), Parameter('torque_constant', value=1.0),
      Parameter('model_path', value='/tmp/models/')], 'identifiers'),
    ([Parameter('joint_names', value=['a/b']), Parameter('torque_constant', value=1.0)],
     'identifiers'),
    ([Parameter('joint_names', value=['j1', 'j 2']), Parameter('torque_constant', value=1.0)],
     'identifiers'),
])
def test_missing_or_invalid_parameters_are_refused(ros_context, overrides, match):
    with pytest.raises(ValueError, match=match):
        LwprControllerNode(context=ros_context, parameter_overrides=overrides)


def test_use_sim_time_is_refused_at_runtime_and_commands_are_still_re_sent(harness_factory):
    # Issue 15: switched to /clock (none published) the re-send and save timers stopped.
    harness = harness_factory(command_period=0.05)
    harness.send_references(['j1'], [0.1], [5.0])
    assert wait_for(lambda: len(harness.commands) > 2)
    result = harness.controller.set_parameters([Parameter('use_sim_time', value=True)])[0]
    assert not result.successful and 'use_sim_time cannot change' in result.reason
    assert not harness.controller.get_clock().ros_time_is_active
    count = len(harness.commands)
    assert wait_for(lambda: len(harness.commands) > count + 5, timeout=10.0)


def crafted_model(path):
    """Write a model file claiming 1e15 receptive fields (MemoryError at start before issue 15)."""
    JointLearner().model.save(path)
    with np.load(path) as data:
        arrays = {key: data[key] for key in data.files}
    arrays['num_rfs'] = np.array([10 ** 15], dtype=np.int64)
    with open(path, 'wb') as stream:
        np.savez(stream, **arrays)


def test_crafted_model_and_observer_files_are_moved_aside_and_the_node_starts_fresh(
        ros_context, tmp_path):
    model = tmp_path / 'j1.lwpr'
    crafted_model(model)
    crafted = model.read_bytes()
    observer = tmp_path / 'j1.lwpr.observer.npz'
    observer.write_bytes(b'PK\x05\x06' + bytes(18))   # an empty zip: no tables
    # A save killed mid-write left its temporaries behind.
    leftovers = [tmp_path / '.j1.lwpr-3kq9.tmp', tmp_path / '.j1.lwpr.observer.npz-x1.tmp']
    for leftover in leftovers:
        leftover.write_bytes(b'partial')
    node = LwprControllerNode(
        context=ros_context,
        parameter_overrides=[Parameter('joint_names', value=['j1']),
                             Parameter('torque_constant', value=1 / 1.5),
                             Parameter('model_path', value=str(tmp_path))])
    try:
        assert node.joints['j1'].learner.num_rfs == 0
        assert (tmp_path / 'j1.lwpr.corrupt').read_bytes() == crafted
        assert not model.exists()
        assert (tmp_path / 'j1.lwpr.observer.npz.corrupt').exists() and not observer.exists()
        assert not any(leftover.exists() for leftover in leftovers)
        assert node.save_models()[0]
        assert sum(LWPR.load(model).num_rfs) == 0
    finally:
        node.destroy_node()


def test_a_slow_learning_step_does_not_hold_up_motor_commands(harness_factory):
    """
    Learning runs beside the executor: references get their motor commands while it learns.

    The joint's step is made 30 ms of Python (busy, holding the GIL between switches: what an
    observer refit of many joints costs), and joint_states arrive at 100 Hz, faster than they
    are learned. Learned in the joint_states callback, a reference would queue behind the steps
    (hundreds of ms here); on the learning thread it waits for the GIL only (the switch
    interval, 1 ms as the node's main sets it).
    """
    harness = harness_factory(require_identified=False)
    joint = harness.controller.joints['j1']
    real_step = joint.step

    def slow_step(*args):
        end = time.perf_counter() + 0.03
        while time.perf_counter() < end:
            pass
        return real_step(*args)

    received = []
    harness.node.create_subscription(
        JointState, 'motor_commands', lambda msg: received.append(time.perf_counter()), 100)
    assert wait_for(lambda: harness.controller._command_pub.get_subscription_count() >= 2)
    joint.step = slow_step
    interval = sys.getswitchinterval()
    sys.setswitchinterval(0.001)
    try:
        sent = []
        for i in range(25):
            publish_state(harness, 10.0 + 0.02 * i, 0.4, -0.2, 0.1)
            time.sleep(0.01)   # joint_states at 100 Hz: the pace is the scenario, not a wait
            publish_state(harness, 10.01 + 0.02 * i, 0.4, -0.2, 0.1)
            sent.append(time.perf_counter())
            harness.send_references(['j1'], [0.1], [2.0 + 0.25 * i])
            time.sleep(0.01)   # the same pace
        # One command per reference, in order (command_period 0: no re-sends).
        assert wait_for(lambda: len(received) >= len(sent), timeout=20.0)
        latencies = [got - put for got, put in zip(received, sent)]
        # Every sample is learned, in order, after the commands went out.
        assert wait_for(lambda: len(harness.states) >= 50, timeout=20.0)
    finally:
        sys.setswitchinterval(interval)
    assert harness.controller.dropped == 0
    assert [state.header.stamp for state in harness.states] == sorted(
        (state.header.stamp for state in harness.states), key=lambda s: (s.sec, s.nanosec))
    assert any(state.learning[0] for state in harness.states)
    assert np.median(latencies) < 0.015, latencies
