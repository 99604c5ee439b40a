"""Bag tools end to end: record raw bytes, play at recorded timing, relearn a model offline."""

import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from vsa_interfaces.msg import JointReferences

from vsa_test_support import prepend_to_pythonpath, wait_for

from vsa_ros.core.joint_learner import JointLearner
from vsa_ros.core.lwpr import LWPR
from vsa_ros.core.qbmove_model import SpringParameters
from vsa_ros.core.training_patterns import training_sequence
from vsa_ros.io.bags import bag_topics, BagError, BagWriter, deserialize, make_typestore, read_bag
from vsa_ros.sim.qbmove_physics import (
    encoder_ticks, QbmovePhysics, QbmovePhysicsParams, RAD_PER_INTERNAL_TICK)
from vsa_ros.tools import relearn
from vsa_ros.tools.bag_play import BagPlayer
from vsa_ros.tools.bag_record import BagRecorder

ROOT = Path(__file__).resolve().parents[2]
JS = 'sensor_msgs/msg/JointState'


@pytest.fixture
def ros_context():
    """Yield a private rclpy Context on this worker's domain block (offset 8; ros_env uses 9)."""
    context = Context()
    rclpy.init(context=context, domain_id=int(os.environ['VSA_TEST_DOMAIN_BASE']) + 8)
    try:
        yield context
    finally:
        context.try_shutdown()


@pytest.fixture
def spinning(ros_context):
    """Spin an executor in a thread; its nodes are destroyed before the context shuts down."""
    executor = MultiThreadedExecutor(num_threads=4, context=ros_context)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        yield executor
    finally:
        nodes = list(executor.get_nodes())
        executor.shutdown(timeout_sec=2.0)
        thread.join(timeout=2.0)
        for node in nodes:
            node.destroy_node()


def joint_state(positions, efforts, names=('j1_motor1', 'j1_motor2', 'j1_shaft'), stamp=0.0):
    msg = JointState()
    msg.header.stamp.sec = int(stamp)
    msg.header.stamp.nanosec = int(round((stamp - int(stamp)) * 1e9))
    msg.name = list(names)
    msg.position = [float(v) for v in positions]
    msg.effort = [float(v) for v in efforts]
    return msg


# -- record --------------------------------------------------------------------------------------

@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_recorder_stores_received_bytes_that_rosbags_and_rclpy_decode(
        spinning, ros_context, tmp_path, storage):
    publisher_node = rclpy.create_node('bag_test_publisher', context=ros_context)
    recorder_node = rclpy.create_node('bag_test_recorder', context=ros_context)
    spinning.add_node(publisher_node)
    spinning.add_node(recorder_node)
    states = publisher_node.create_publisher(JointState, 'joint_states', 100)
    references = publisher_node.create_publisher(JointReferences, 'joint_references', 100)
    path = tmp_path / 'session'
    writer = BagWriter(path, storage=storage)
    # joint_states' type comes from the graph, joint_references' is given.
    recorder = BagRecorder(recorder_node, writer, ['joint_states', '/joint_references'],
                           types={'joint_references': 'vsa_interfaces/msg/JointReferences'})
    assert wait_for(lambda: not recorder.pending)
    assert wait_for(lambda: states.get_subscription_count() > 0
                    and references.get_subscription_count() > 0)
    sent = []
    for i in range(20):
        # Empty velocity (the driver's): the case where re-serialised bytes break rosbags.
        msg = joint_state([0.1 * i, -0.1 * i, 0.01 * i], [0.5, -0.5, float('nan')], stamp=i)
        sent.append(msg)
        states.publish(msg)
        ref = JointReferences(name=['j1'], position=[0.2 * i], stiffness=[3.0 + i])
        references.publish(ref)
    assert wait_for(lambda: recorder.total == 40)
    temp_path = writer.temp_path
    assert temp_path.exists() and not path.exists()  # unfinished bag never under its name
    recorder.close()
    assert path.is_dir() and not temp_path.exists()

    assert bag_topics(path) == {'/joint_states': (JS, 20),
                                '/joint_references': ('vsa_interfaces/msg/JointReferences', 20)}
    store = make_typestore([JS, 'vsa_interfaces/msg/JointReferences'])
    got = list(read_bag(path, ['/joint_states']))
    assert len(got) == 20
    for message, original in zip(got, sent):
        decoded = deserialize(store, message.data, JS)
        np.testing.assert_array_equal(decoded.position, original.position)
        assert list(decoded.name) == original.name and decoded.velocity.size == 0
        assert decoded.header.stamp.sec == original.header.stamp.sec
        again = deserialize_message(message.data, JointState)
        assert list(again.position) == list(original.position)
    timestamps = [m.timestamp for m in got]
    assert timestamps == sorted(timestamps)
    refs = [deserialize(store, m.data, m.msgtype) for m in read_bag(path, ['/joint_references'])]
    assert [r.stiffness[0] for r in refs] == [3.0 + i for i in range(20)]


def test_an_unclosed_bag_never_appears_and_bags_are_never_overwritten(tmp_path):
    path = tmp_path / 'bag'
    writer = BagWriter(path)
    writer.add_topic('/joint_states', JS)
    writer.write('/joint_states', 1, bytes(make_typestore([JS]).serialize_cdr(
        make_typestore([JS]).types[JS](
            header=make_typestore([JS]).types['std_msgs/msg/Header'](
                stamp=make_typestore([JS]).types['builtin_interfaces/msg/Time'](sec=0,
                                                                                nanosec=0),
                frame_id=''),
            name=[], position=np.array([]), velocity=np.array([]), effort=np.array([])), JS)))
    # A crash here (no close) leaves only the hidden temporary directory.
    assert not path.exists() and writer.temp_path.exists()
    writer.abort()
    assert not writer.temp_path.exists() and not path.exists()
    path.mkdir()
    with pytest.raises(BagError, match='exists'):
        BagWriter(path)


@pytest.mark.slow
def test_record_tool_stops_on_sigint_and_finishes_the_bag(tmp_path, ros_env):
    """vsa_bag_record as a user runs it: a subprocess, stopped with Ctrl-C."""
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    node = rclpy.create_node('bag_cli_publisher', context=context)
    try:
        publisher = node.create_publisher(JointState, 'joint_states', 10)
        env = dict(ros_env, PYTHONPATH=prepend_to_pythonpath(ROOT))
        bag = tmp_path / 'cli_bag'
        process = subprocess.Popen(
            [sys.executable, '-m', 'vsa_ros.tools.bag_record', '-o', str(bag), 'joint_states'],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert wait_for(lambda: publisher.get_subscription_count() > 0, timeout=20.0)
            # Our side matching first does not mean the recorder's side has (discovery is
            # per direction), so publish a stream long enough for it to match.
            for i in range(100):
                publisher.publish(joint_state([i, 0, 0], [0, 0, 0], stamp=i))
                time.sleep(0.02)    # a 2 s stream, paced (see above)
            time.sleep(0.3)         # the last messages in flight to the recorder process
            process.send_signal(signal.SIGINT)
            out, err = process.communicate(timeout=20.0)
        finally:
            if process.poll() is None:
                process.kill()
                process.communicate()
        assert process.returncode == 0, err
        topics = bag_topics(bag)
        count = topics['/joint_states'][1]
        assert topics == {'/joint_states': (JS, count)} and count > 0
        assert f'/joint_states {count}' in out
        # The newest messages are recorded in order, up to the last one sent.
        store = make_typestore([JS])
        positions = [deserialize(store, m.data, JS).position[0] for m in read_bag(bag)]
        assert positions == list(range(100 - count, 100))
    finally:
        node.destroy_node()
        context.try_shutdown()


# -- play ----------------------------------------------------------------------------------------

def write_bag(path, topic, timestamps_ns, payloads, msgtype=JS, storage='sqlite3'):
    with BagWriter(path, storage=storage) as writer:
        writer.add_topic(topic, msgtype)
        for stamp, data in zip(timestamps_ns, payloads):
            writer.write(topic, stamp, data)


def serialized_joint_states(rows, store=None):
    """Return CDR bytes (rosbags' serializer) of driver JointStates from (t, q1, q2, x, i1, i2)."""
    store = make_typestore([JS]) if store is None else store
    types = store.types
    payloads = []
    for t, q1, q2, x, i1, i2 in rows:
        sec = int(np.floor(t))
        msg = types[JS](
            header=types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](
                    sec=sec, nanosec=int(round((t - sec) * 1e9)) % 1000000000),
                frame_id=''),
            name=['j1_motor1', 'j1_motor2', 'j1_shaft'],
            position=np.array([q1, q2, x], dtype=np.float64),
            velocity=np.array([], dtype=np.float64),
            effort=np.array([i1, i2, np.nan], dtype=np.float64))
        payloads.append(bytes(store.serialize_cdr(msg, JS)))
    return payloads


@pytest.mark.parametrize('rate', [1.0, 2.5])
def test_player_publishes_the_recorded_bytes_at_the_recorded_timing(spinning, ros_context,
                                                                    tmp_path, rate):
    offsets = np.array([0.0, 0.05, 0.1, 0.3, 0.31, 0.32, 0.6, 0.8])  # s, uneven on purpose
    rows = [(10.0 + o, o, -o, 0.5 * o, 0.1, 0.2) for o in offsets]
    payloads = serialized_joint_states(rows)
    bag = tmp_path / 'play'
    write_bag(bag, '/joint_states', (1_000_000_000 + offsets * 1e9).astype(int), payloads)
    received = []
    listener = rclpy.create_node('play_listener', context=ros_context)
    listener.create_subscription(JointState, 'joint_states',
                                 lambda m: received.append((time.monotonic(), m)), 100)
    player_node = rclpy.create_node('play_node', context=ros_context)
    spinning.add_node(listener)
    spinning.add_node(player_node)
    player = BagPlayer(player_node, str(bag), rate=rate)
    assert wait_for(lambda: player.publishers['/joint_states'].get_subscription_count() > 0)
    assert player.play() == len(offsets)
    assert wait_for(lambda: len(received) == len(offsets))
    # The player publishes on schedule: the recorded offsets divided by the rate.
    np.testing.assert_allclose(player.publish_times, offsets / rate, atol=0.05)
    # Subscribers see that timing, delayed by delivery (which a loaded 2-core machine stretches,
    # so only never-early and the overall span are checked tightly).
    times = np.array([r[0] for r in received])
    relative = times - times[0]
    assert np.all(np.diff(relative) >= 0.0)
    assert np.all(relative >= offsets / rate - 0.05)
    assert relative[-1] == pytest.approx(offsets[-1] / rate, abs=0.25)
    assert [list(r[1].position) for r in received] == [[o, -o, 0.5 * o] for o in offsets]


def test_player_refuses_a_topic_the_bag_lacks(ros_context, tmp_path):
    bag = tmp_path / 'p'
    write_bag(bag, '/joint_states', [1], serialized_joint_states([(0.0, 0, 0, 0, 0, 0)]))
    node = rclpy.create_node('play_refuse', context=ros_context)
    try:
        with pytest.raises(BagError, match='no topic'):
            BagPlayer(node, str(bag), topics=['/vsa_state'])
        with pytest.raises(ValueError, match='rate'):
            BagPlayer(node, str(bag), rate=0.0)
    finally:
        node.destroy_node()


# -- relearn -------------------------------------------------------------------------------------

def simulate_training(springs, seed=0, step_deg=10.0, step_duration=0.4, dt=0.01):
    """Drive a simulated board through the training patterns; return measured rows at 1/dt."""
    board = QbmovePhysics(QbmovePhysicsParams(springs=springs), seed=seed)
    board.motors_enabled = True
    sequence = training_sequence(step_duration=step_duration, step_deg=step_deg)
    quantum = RAD_PER_INTERNAL_TICK
    rows = []
    t = 0.0
    while t < sequence.end_time - 1e-9:
        q1, q2 = sequence.reference_at(t)
        board.set_motor_references(float(q1), float(q2))
        board.step(dt)
        t += dt
        q = board.motor_positions
        current = board.motor_currents
        rows.append((100.0 + t, encoder_ticks(q[0]) * quantum, encoder_ticks(q[1]) * quantum,
                     encoder_ticks(board.shaft_position) * quantum, current[0], current[1]))
    return rows


@pytest.fixture(scope='module')
def training_bag(tmp_path_factory):
    """Return a bag of an asymmetric simulated board (spring 2 15 % stiffer) doing the patterns."""
    rows = simulate_training((SpringParameters(), SpringParameters(k=0.0223 * 1.15)))
    path = tmp_path_factory.mktemp('bags') / 'training'
    stamps = (np.array([r[0] for r in rows]) * 1e9).astype(int)
    write_bag(path, '/joint_states', stamps, serialized_joint_states(rows))
    return path


@pytest.fixture
def model_file(tmp_path):
    path = tmp_path / 'j1.lwpr'
    JointLearner().model.save(path)
    return path


def test_relearn_updates_the_model_and_reports_errors_before_and_after(training_bag,
                                                                       model_file, capsys):
    original = model_file.read_bytes()
    code = relearn.main([str(training_bag), '--model', str(model_file), '--quiet'])
    out = capsys.readouterr().out
    assert code == 0, out
    assert model_file.read_bytes() != original
    model = LWPR.load(model_file)
    assert sum(model.num_rfs) > 0
    assert (Path(str(model_file) + '.observer.npz')).exists()
    line = next(x for x in out.splitlines() if 'held-out RMS error' in x)
    before, after = (float(v) for v in line.split()[3:6:2])
    assert after < 0.5 * before
    assert 'quasi-static samples' in out and 'learned (all passes)' in out


def test_relearn_as_a_subprocess_gives_exit_code_and_summary(training_bag, model_file):
    result = subprocess.run(
        [sys.executable, '-m', 'vsa_ros.tools.relearn', str(training_bag), '--model',
         str(model_file), '--output', str(model_file.with_name('out.lwpr')), '--quiet'],
        env=dict(os.environ, PYTHONPATH=prepend_to_pythonpath(ROOT)), capture_output=True,
        text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert 'vsa_relearn summary' in result.stdout
    assert LWPR.load(model_file.with_name('out.lwpr')).num_rfs != [0, 0]
    assert sum(LWPR.load(model_file).num_rfs) == 0  # --output leaves --model alone


def test_relearn_without_the_topic_leaves_the_model_untouched(tmp_path, model_file, capsys):
    bag = tmp_path / 'other'
    write_bag(bag, '/joint_references', [1],
              [bytes(make_typestore(['vsa_interfaces/msg/JointReferences']).serialize_cdr(
                  make_typestore(['vsa_interfaces/msg/JointReferences']).types[
                      'vsa_interfaces/msg/JointReferences'](
                      header=make_typestore([JS]).types['std_msgs/msg/Header'](
                          stamp=make_typestore([JS]).types['builtin_interfaces/msg/Time'](
                              sec=0, nanosec=0), frame_id=''),
                      name=['j1'], position=np.array([0.0]), stiffness=np.array([1.0])),
                  'vsa_interfaces/msg/JointReferences'))],
              msgtype='vsa_interfaces/msg/JointReferences')
    original = model_file.read_bytes()
    assert relearn.main([str(bag), '--model', str(model_file), '--quiet']) == relearn.EXIT_BAG
    assert 'no /joint_states topic' in capsys.readouterr().err
    assert model_file.read_bytes() == original


def test_relearn_with_corrupt_messages_leaves_the_model_untouched(tmp_path, model_file,
                                                                  training_bag, capsys):
    rows = simulate_training((SpringParameters(), SpringParameters()), step_deg=30.0)[:300]
    payloads = serialized_joint_states(rows)
    payloads[150] = payloads[150][:20]  # a truncated message in the middle
    bag = tmp_path / 'corrupt'
    write_bag(bag, '/joint_states', np.arange(len(payloads)) * 10_000_000, payloads)
    original = model_file.read_bytes()
    assert relearn.main([str(bag), '--model', str(model_file), '--quiet']) == relearn.EXIT_BAG
    assert 'message 151' in capsys.readouterr().err
    assert model_file.read_bytes() == original
    assert not Path(str(model_file) + '.observer.npz').exists()


def test_relearn_with_a_corrupt_bag_or_model_leaves_files_untouched(tmp_path, model_file,
                                                                    training_bag):
    broken = tmp_path / 'broken'
    broken.mkdir()
    (broken / 'metadata.yaml').write_text('rosbag2_bagfile_information: [not, a, bag')
    original = model_file.read_bytes()
    assert relearn.main([str(broken), '--model', str(model_file), '-q']) == relearn.EXIT_BAG
    assert relearn.main([str(tmp_path / 'absent'), '--model', str(model_file), '-q']) == \
        relearn.EXIT_BAG
    assert model_file.read_bytes() == original
    corrupt_model = tmp_path / 'bad.lwpr'
    corrupt_model.write_bytes(original[: len(original) // 2])
    half = corrupt_model.read_bytes()
    assert relearn.main([str(training_bag), '--model', str(corrupt_model), '-q',
                         '--joint', 'j1']) == relearn.EXIT_MODEL
    assert corrupt_model.read_bytes() == half
    assert relearn.main([str(training_bag), '--model', str(tmp_path / 'none.lwpr'), '-q',
                         '--joint', 'j1']) == relearn.EXIT_MODEL
