"""
In-process tests of vsa_sim: boards on ptys, true stiffness, perturbation, and the key check.

The key check is the issue's: perturbing the simulated arm at a known configuration, the
stiffness_estimator node's estimate is within 5 % of the simulator's true K_c.
"""

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time

from geometry_msgs.msg import PoseStamped, WrenchStamped
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
import serial
from std_srvs.srv import SetBool
from vsa_interfaces.msg import CartesianStiffness, VsaJointState

from vsa_test_support import prepend_to_pythonpath, spinning, wait_for

from vsa_ros.core import qbmove_protocol as proto
from vsa_ros.nodes.stiffness_estimator_node import StiffnessEstimatorNode
from vsa_ros.nodes.vsa_sim_node import VsaSimNode

# The article's initial configuration of case T2-4 (method.md, Table 2) [rad]; its EE is at the
# case's desired point (0.2125, 0.2198) m.
Q_T24 = np.array([0.3224, 0.0336, 0.3768, 1.3664])


def eq10_stiffness(q, k, link=0.1):
    """Eq. 7-8 Jacobian in closed form, then eq. 10 K_c = (J K^-1 J^T)^-1."""
    phi = np.cumsum(q)
    jac = np.zeros((2, len(q)))
    for i in range(len(q)):
        jac[0, i] = -np.sum(link * np.sin(phi[i:]))
        jac[1, i] = np.sum(link * np.cos(phi[i:]))
    return np.linalg.inv(jac @ np.diag(1.0 / np.asarray(k)) @ jac.T)


def relative_frobenius(reference, value):
    return float(np.linalg.norm(value - reference) / np.linalg.norm(reference))


def major_axis_angle(k):
    return 0.5 * math.atan2(2.0 * k[0, 1], k[0, 0] - k[1, 1])


def sim_threads():
    return [t for t in threading.enumerate()
            if t.name == 'qbmove-physics' or t.name.startswith('pty-')]


def test_boards_on_ptys_answer_and_shut_down_cleanly(ros_context, tmp_path):
    ports_file = tmp_path / 'out' / 'ports.json'
    link_dir = tmp_path / 'links'
    node = VsaSimNode(context=ros_context, parameter_overrides=[
        Parameter('n_boards', value=3), Parameter('board_ids', value=[3, 7, 9]),
        Parameter('link_dir', value=str(link_dir)),
        Parameter('ports_file', value=str(ports_file))])
    try:
        content = json.loads(ports_file.read_text())
        assert [p['board_ids'] for p in content['ports']] == [[3], [7], [9]]
        assert content['link_lengths'] == [0.1, 0.1, 0.1]
        for info in content['ports']:
            assert os.path.dirname(info['path']) == str(link_dir)
            assert os.path.realpath(info['path']) == info['device_path']
            assert info['device_path'].startswith('/dev/pts/')
        # The board behind the second port answers a PING with its own ID (protocol §2).
        with serial.Serial(content['ports'][1]['path'], 2_000_000, timeout=0.5) as port:
            port.write(proto.encode_ping(7))
            parser = proto.FrameParser()
            frames = []
            deadline = time.monotonic() + 2.0
            while not frames and time.monotonic() < deadline:
                frames = parser.feed(port.read(64))
            assert frames and proto.decode_ping(frames[0]) == 7
        assert len(sim_threads()) == 4  # one physics thread, one reader per port
    finally:
        node.destroy_node()
    assert sim_threads() == []
    assert not ports_file.exists()
    assert not any(os.path.lexists(p['path']) for p in content['ports'])


@pytest.mark.parametrize('flavor', ['ADV', 'MMP'])
def test_initial_positions_are_what_the_host_reads_over_the_wire(ros_context, flavor):
    # initial_positions are host-frame angles: GET_MEASUREMENTS over the pty reads them back
    # (wire ticks of pi / 16384 rad, protocol §3.1), on FW-ADV boards (whose internal frame is
    # mirrored, §3.5) as on Maker Pro ones, and the arm's EE is at eq. 7-8 of those angles.
    node = VsaSimNode(context=ros_context, parameter_overrides=[
        Parameter('one_bus', value=True), Parameter('flavor', value=flavor)])
    try:
        readings = {}
        with serial.Serial(node.ports_info[0]['path'], 2_000_000, timeout=0.5) as port:
            parser = proto.FrameParser()
            for device_id in (1, 2, 3, 4):
                port.write(proto.encode_get_measurements(device_id))
                deadline = time.monotonic() + 2.0
                frames = []
                while not frames and time.monotonic() < deadline:
                    frames = parser.feed(port.read(11))
                assert frames, f'no reply from board {device_id}'
                readings[device_id] = proto.decode_measurements(frames[0]).shaft
        measured = np.array([readings[i] for i in (1, 2, 3, 4)]) * math.pi / 16384
        # Encoder quantum: 16 internal ticks = 1.5e-3 rad.
        np.testing.assert_allclose(measured, Q_T24, atol=2e-3)
        np.testing.assert_allclose(node.arm.joint_positions, Q_T24, atol=2e-3)
        phi = np.cumsum(Q_T24)
        np.testing.assert_allclose(node.arm.ee_position(),
                                   [0.1 * np.sum(np.cos(phi)), 0.1 * np.sum(np.sin(phi))],
                                   atol=2e-3)
        # The true K_c has the host frame's k12 (positive here), not the mirror's.
        k = node.arm.true_joint_stiffness()
        truth = node.arm.true_cartesian_stiffness()
        assert truth[0, 1] > 0.0
        np.testing.assert_allclose(truth, eq10_stiffness(Q_T24, k), rtol=0.02)
    finally:
        node.destroy_node()
    assert sim_threads() == []


def test_one_bus_and_parameter_refusal(ros_context):
    node = VsaSimNode(context=ros_context, parameter_overrides=[
        Parameter('n_boards', value=2), Parameter('one_bus', value=True)])
    try:
        assert [p['board_ids'] for p in node.ports_info] == [[1, 2]]
    finally:
        node.destroy_node()
    for name, value in (('board_ids', [1, 1, 2, 3]), ('asymmetry', [0.1, 0.2]),
                        ('initial_stiffness', [-1.0] * 4), ('force_bias', [0.1])):
        with pytest.raises(ValueError, match=name):
            VsaSimNode(context=ros_context,
                       parameter_overrides=[Parameter(name, value=value)])
    assert sim_threads() == []


def test_true_stiffness_and_perturbation_topics(ros_context, ros_executor):
    k = [6.0, 8.0, 10.0, 12.0]
    sim = VsaSimNode(context=ros_context, parameter_overrides=[
        Parameter('initial_stiffness', value=k), Parameter('publish_rate', value=100.0),
        Parameter('true_stiffness_rate', value=20.0),
        Parameter('board_ids', value=[3, 4, 5, 6])])
    io = Node('sim_test_io', context=ros_context)
    truths, poses, wrenches, joints = [], [], [], []
    io.create_subscription(CartesianStiffness, 'true_stiffness', truths.append, 10)
    io.create_subscription(VsaJointState, 'true_joint_state', joints.append, 10)
    io.create_subscription(PoseStamped, 'pose', poses.append, 1000)
    io.create_subscription(WrenchStamped, 'wrench', wrenches.append, 1000)
    client = io.create_client(SetBool, 'vsa_sim/perturb')
    ros_executor.add_node(sim)
    ros_executor.add_node(io)
    with spinning(ros_executor):
        assert wait_for(lambda: len(truths) >= 2 and len(joints) >= 1)
        # Per joint, named as the driver names boards 3-6 by default: the true angles and
        # stiffnesses the boards were started at.
        assert list(joints[-1].name) == ['qbmove3', 'qbmove4', 'qbmove5', 'qbmove6']
        np.testing.assert_allclose(joints[-1].position, Q_T24, atol=2e-3)
        np.testing.assert_allclose(joints[-1].stiffness, k, rtol=0.01)
        truth = truths[-1]
        assert truth.source == 'true'
        np.testing.assert_allclose([[truth.k11, truth.k12], [truth.k12, truth.k22]],
                                   eq10_stiffness(Q_T24, k), rtol=1e-6)
        # Two more true_stiffness messages (20 Hz, same node) while not perturbing: at
        # publish_rate 100 Hz poses would have come in between.
        seen = len(truths)
        assert wait_for(lambda: len(truths) >= seen + 2)
        assert poses == [] and wrenches == []  # nothing while not perturbing
        assert client.wait_for_service(timeout_sec=5.0)
        future = client.call_async(SetBool.Request(data=True))
        assert wait_for(future.done) and future.result().success
        assert wait_for(lambda: len(poses) >= 150, 10.0)
        future = client.call_async(SetBool.Request(data=False))
        assert wait_for(future.done) and future.result().success
        seen = len(truths)
        assert wait_for(lambda: len(truths) >= seen + 2)   # what was in flight has arrived
        count, seen = len(poses), len(truths)
        assert wait_for(lambda: len(truths) >= seen + 4)
        assert len(poses) == count  # stopped
    positions = np.array([[p.pose.position.x, p.pose.position.y] for p in poses])
    centre = np.array([0.2125, 0.2198])  # fk(Q_T24), the article's T2-4 target
    # The EE follows the perturber within 1 cm each way (the node's default amplitude) plus
    # the contact's lag (a few N over 1e4 N/m).
    assert np.max(np.abs(positions - centre)) < 0.0105
    assert np.all(np.ptp(positions, axis=0) > 0.002)
    # Pose and wrench of a sample share one stamp, so the estimator can pair them exactly.
    pose_stamps = {(p.header.stamp.sec, p.header.stamp.nanosec) for p in poses}
    wrench_stamps = {(w.header.stamp.sec, w.header.stamp.nanosec) for w in wrenches}
    assert len(pose_stamps & wrench_stamps) >= 0.95 * len(poses)
    forces = np.array([[w.wrench.force.x, w.wrench.force.y] for w in wrenches])
    assert np.all(np.isfinite(forces)) and np.max(np.abs(forces)) < 20.0


@pytest.mark.slow
def test_estimate_within_5_percent_of_true_stiffness(ros_context, ros_executor):
    # The key test: the whole chain of simulated boards at a known configuration,
    # perturbed at most 1 cm each way, estimated by the stiffness_estimator node.
    k = [12.0, 12.0, 12.0, 12.0]
    sim = VsaSimNode(context=ros_context, parameter_overrides=[
        Parameter('initial_positions', value=list(Q_T24)),
        Parameter('initial_stiffness', value=k), Parameter('seed', value=3)])
    estimator = StiffnessEstimatorNode(context=ros_context, parameter_overrides=[
        Parameter('window', value=0), Parameter('min_samples', value=200),
        Parameter('publish_rate', value=2.0)])
    io = Node('key_test_io', context=ros_context)
    estimates, truths = [], []
    io.create_subscription(CartesianStiffness, 'estimated_stiffness', estimates.append, 10)
    io.create_subscription(CartesianStiffness, 'true_stiffness', truths.append, 100)
    client = io.create_client(SetBool, 'vsa_sim/perturb')
    for node in (sim, estimator, io):
        ros_executor.add_node(node)
    k_true = eq10_stiffness(Q_T24, k)  # unloaded equilibrium: joint stiffness as placed
    with spinning(ros_executor):
        assert client.wait_for_service(timeout_sec=5.0)
        future = client.call_async(SetBool.Request(data=True))
        assert wait_for(future.done) and future.result().success
        start = len(truths)
        time.sleep(7.0)   # collecting: the estimate's accuracy is the point, not a wait
        assert wait_for(lambda: estimates and estimates[-1].n_samples >= 600, 10.0)
        final = estimates[-1]
        during = truths[start:]
    estimate = np.array([[final.k11, final.k12], [final.k12, final.k22]])
    error = relative_frobenius(k_true, estimate)
    angle = math.degrees(abs(major_axis_angle(estimate) - major_axis_angle(k_true)))
    print(f'\nestimate {estimate.round(1).tolist()} N/m vs true {k_true.round(1).tolist()} N/m: '
          f'{100 * error:.2f} % (Frobenius), orientation {angle:.2f} deg, '
          f'{final.n_samples} samples, residual {final.residual_rms:.3f} N')
    assert error < 0.05
    assert angle < 3.0
    assert final.orientation_error_deg != final.orientation_error_deg  # NaN: no commanded
    # Also within 5 % of the simulator's true K_c averaged over the run (the springs stiffen
    # slightly as the perturbation deflects them).
    mean_true = np.mean([[[m.k11, m.k12], [m.k12, m.k22]] for m in during], axis=0)
    assert relative_frobenius(mean_true, estimate) < 0.05
    # The reported standard errors are positive and small next to the 5 % budget.
    std = np.array([final.std_k11, final.std_k12, final.std_k22])
    assert np.all(std > 0) and np.all(std < 0.01 * np.linalg.norm(k_true))
    assert final.r_squared > 0.95


def test_parameter_files_start_both_nodes(ros_context):
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    sim = VsaSimNode(context=ros_context, cli_args=[
        '--ros-args', '--params-file', os.path.join(root, 'config', 'vsa_sim.param.yaml')])
    estimator = StiffnessEstimatorNode(context=ros_context, cli_args=[
        '--ros-args', '--params-file',
        os.path.join(root, 'config', 'stiffness_estimator.param.yaml')])
    try:
        assert list(sim.get_parameter('initial_positions').value) == list(Q_T24)
        assert sim.get_parameter('perturbation_amplitude').value == 0.01
        assert [p['board_ids'] for p in sim.ports_info] == [[1], [2], [3], [4]]
        np.testing.assert_allclose(sim.arm.true_joint_stiffness(), 5.0, rtol=1e-9)
        assert estimator.get_parameter('pairing_tolerance').value == 0.002
        assert estimator.get_parameter('loss').value == 'huber'
        assert estimator._estimator.equilibrium is None
    finally:
        sim.destroy_node()
        estimator.destroy_node()


def test_executable_prints_ports_and_exits_cleanly_on_sigint(tmp_path):
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    ports_file = tmp_path / 'ports.json'
    env = dict(os.environ, PYTHONPATH=prepend_to_pythonpath(root),
               ROS_DOMAIN_ID=str(int(os.environ['VSA_TEST_DOMAIN_BASE']) + 9))
    process = subprocess.Popen(
        [sys.executable, '-m', 'vsa_ros.nodes.vsa_sim_node', '--ros-args',
         '-p', 'n_boards:=2', '-p', f'ports_file:={ports_file}',
         '-p', 'perturb_on_start:=true'],
        cwd=root, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = process.stdout.readline()
        ports = json.loads(line)['ports']
        assert [p['board_ids'] for p in ports] == [[1], [2]]
        assert json.loads(ports_file.read_text())['ports'] == ports
        assert all(os.path.islink(p['path']) for p in ports)
        time.sleep(0.5)  # let it perturb and publish for a while
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=15)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    # Exit code 0: executor and threads stopped before exit (an abort would be 134 and leave
    # Fast DDS segments in /dev/shm, ros2-from-pip.md); ptys, symlinks and the file are gone.
    assert process.returncode == 0, stderr
    assert not ports_file.exists()
    assert not any(os.path.lexists(p['path']) for p in ports)


def test_diagnostics_say_when_simulated_time_falls_behind(ros_context, ros_executor):
    # Issue 13: a physics slower than real time (here a 3 ms stall in every 1 ms cycle of the
    # first board) must not go unnoticed: /diagnostics warns with the lag and skipped cycles.
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    sim = VsaSimNode(context=ros_context, parameter_overrides=[
        Parameter('n_boards', value=2), Parameter('diagnostics_period', value=0.2)])
    io = Node('sim_diag_io', context=ros_context)
    received = []
    io.create_subscription(DiagnosticArray, '/diagnostics', received.append, 50)
    ros_executor.add_node(sim)
    ros_executor.add_node(io)

    def levels():
        return [s.level for s in received[-1].status] if received else []

    def skipped():
        return int({kv.key: kv.value for kv in received[-1].status[0].values}[
            'cycles_skipped']) if received else 0

    with spinning(ros_executor):
        assert wait_for(lambda: levels() == [DiagnosticStatus.OK] * 2)
        assert received[-1].status[0].message.startswith('real time')
        board = sim.arm.boards[0]
        hook = board.cycle_hook
        before = skipped()

        def slow():
            hook()
            time.sleep(0.003)   # the stall under test: each 1 ms board cycle takes 3 ms
        board.cycle_hook = slow

        # It warns of the lag first (> 10 ms), then of the cycles skipped beyond 100 ms.
        # (Start-up may have skipped some already: the count is cumulative.)
        assert wait_for(lambda: skipped() > before, timeout=10.0)
        assert levels() == [DiagnosticStatus.WARN] * 2
        status = received[-1].status[0]
        assert 'behind wall time' in status.message
        assert float({kv.key: kv.value for kv in status.values}['max_lag_ms']) > 50
        board.cycle_hook = hook
        # Back in real time: OK again once a report passes without new skips.
        assert wait_for(lambda: levels() == [DiagnosticStatus.OK] * 2, timeout=10.0)
