"""
vsa_relearn against bad models and bags of the wrong joint (issue 15, 5, 6 and 10).

Every refusal leaves the model byte-identical and exits with the documented code, without a
traceback; the summary names the joint it learned.
"""

import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from ros_process_client import node_process

from vsa_ros.core.joint_learner import JointLearner
from vsa_ros.core.training_patterns import training_sequence
from vsa_ros.io.bags import BagWriter, make_typestore
from vsa_ros.sim.qbmove_physics import (
    encoder_ticks, QbmovePhysics, QbmovePhysicsParams, RAD_PER_INTERNAL_TICK)
from vsa_ros.tools import relearn

ROOT = Path(__file__).resolve().parents[2]
JS = 'sensor_msgs/msg/JointState'


def run_relearn(*arguments):
    """Run vsa_relearn as a user does (a process); return the CompletedProcess."""
    return subprocess.run([sys.executable, '-m', 'vsa_ros.tools.relearn', *map(str, arguments),
                           '--quiet'], env=dict(os.environ, PYTHONPATH=str(ROOT)),
                          capture_output=True, text=True, timeout=120)


def write_joint_state_bag(path, board, rows, topic='/joint_states', msgtype=JS):
    """Write a bag of driver JointStates of one board from rows (t, q1, q2, x, i1, i2)."""
    store = make_typestore([JS])
    types = store.types
    with BagWriter(path) as writer:
        writer.add_topic(topic, msgtype)
        for t, q1, q2, x, i1, i2 in rows:
            sec = int(np.floor(t))
            msg = types[JS](
                header=types['std_msgs/msg/Header'](
                    stamp=types['builtin_interfaces/msg/Time'](
                        sec=sec, nanosec=int(round((t - sec) * 1e9)) % 1000000000),
                    frame_id=''),
                name=[f'{board}_motor1', f'{board}_motor2', f'{board}_shaft'],
                position=np.array([q1, q2, x], dtype=np.float64),
                velocity=np.array([], dtype=np.float64),
                effort=np.array([i1, i2, np.nan], dtype=np.float64))
            writer.write(topic, int(t * 1e9), bytes(store.serialize_cdr(msg, JS)))


@pytest.fixture(scope='module')
def qbmove1_bag(tmp_path_factory):
    """Return a bag of board qbmove1 only, going through the training patterns (simulated)."""
    board = QbmovePhysics(QbmovePhysicsParams(), seed=3)
    board.motors_enabled = True
    sequence = training_sequence(step_duration=0.4, step_deg=10.0)
    rows, t, dt = [], 0.0, 0.01
    while t < sequence.end_time - 1e-9:
        board.set_motor_references(*(float(v) for v in sequence.reference_at(t)))
        board.step(dt)
        t += dt
        q, current = board.motor_positions, board.motor_currents
        rows.append((100.0 + t, *(encoder_ticks(v) * RAD_PER_INTERNAL_TICK
                                  for v in (q[0], q[1], board.shaft_position)),
                     current[0], current[1]))
    path = tmp_path_factory.mktemp('bags') / 'qbmove1_only'
    write_joint_state_bag(path, 'qbmove1', rows)
    return path


def crafted_model(path):
    """Write a model file claiming 1e15 receptive fields (MemoryError before issue 15)."""
    JointLearner().model.save(path)
    with np.load(path) as data:
        arrays = {key: data[key] for key in data.files}
    arrays['num_rfs'] = np.array([10 ** 15], dtype=np.int64)
    with open(path, 'wb') as stream:
        np.savez(stream, **arrays)


def test_a_crafted_model_exits_4_without_a_traceback(tmp_path):
    model = tmp_path / 'qbmove1.lwpr'
    crafted_model(model)
    before = model.read_bytes()
    done = run_relearn(tmp_path / 'no_bag_needed', '--model', model)
    assert done.returncode == 4, done.stderr
    assert 'Traceback' not in done.stderr and 'num_rfs' in done.stderr
    assert model.read_bytes() == before


def test_crafted_observer_tables_exit_4(tmp_path):
    model = tmp_path / 'qbmove1.lwpr'
    JointLearner().model.save(model)
    Path(str(model) + '.observer.npz').write_bytes(b'PK\x03\x04 truncated')
    done = run_relearn(tmp_path / 'no_bag_needed', '--model', model)
    assert done.returncode == 4, done.stderr
    assert 'observer' in done.stderr and 'Traceback' not in done.stderr


def test_a_bag_without_the_models_joint_is_refused_with_exit_3(tmp_path, qbmove1_bag):
    # Before: "the only board" qbmove1 was learned into qbmove2's model, rc 0.
    model = tmp_path / 'qbmove2.lwpr'
    JointLearner().model.save(model)
    before = model.read_bytes()
    done = run_relearn(qbmove1_bag, '--model', model)
    assert done.returncode == 3, done.stdout + done.stderr
    assert "joint 'qbmove2'" in done.stderr and "['qbmove1']" in done.stderr
    assert '--joint' in done.stderr
    assert model.read_bytes() == before


def test_joint_given_explicitly_is_learned_and_named_in_the_summary(tmp_path, qbmove1_bag):
    model = tmp_path / 'qbmove2.lwpr'
    JointLearner().model.save(model)
    done = run_relearn(qbmove1_bag, '--model', model, '--joint', 'qbmove1')
    assert done.returncode == relearn.EXIT_OK, done.stdout + done.stderr
    assert 'joint                    qbmove1 (from --joint)' in done.stdout


def test_the_joint_from_the_model_file_name_is_named_in_the_summary(tmp_path, qbmove1_bag):
    model = tmp_path / 'qbmove1.lwpr'
    JointLearner().model.save(model)
    done = run_relearn(qbmove1_bag, '--model', model)
    assert done.returncode == relearn.EXIT_OK, done.stdout + done.stderr
    assert 'joint                    qbmove1 (from the model file name)' in done.stdout


def test_wrong_type_and_empty_topics_have_their_exit_codes(tmp_path):
    # Documented: a topic of another type is a bad bag (3); an empty one has no data (5).  The
    # numbers, not relearn's constants: a changed constant is a changed interface.
    model = tmp_path / 'qbmove1.lwpr'
    JointLearner().model.save(model)
    wrong = tmp_path / 'wrong_type'
    with BagWriter(wrong) as writer:
        writer.add_topic('/joint_states', 'std_msgs/msg/String')
        writer.write('/joint_states', 1, bytes([0, 1, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0]))
    assert relearn.main([str(wrong), '--model', str(model), '-q']) == 3
    empty = tmp_path / 'empty'
    with BagWriter(empty) as writer:
        writer.add_topic('/joint_states', JS)
    assert relearn.main([str(empty), '--model', str(model), '-q']) == 5


@pytest.mark.parametrize('option, value', [
    ('--passes', '1000000000'), ('--passes', '0'), ('--max-preset', '1e308'),
    ('--max-preset', 'nan'), ('--prior-k', 'inf'), ('--max-shaft-speed', '-1'),
])
def test_out_of_range_options_are_usage_errors(tmp_path, capsys, option, value):
    model = tmp_path / 'qbmove1.lwpr'
    JointLearner().model.save(model)
    before = model.read_bytes()
    assert relearn.main([str(tmp_path / 'bag'), '--model', str(model), '-q', option,
                         value]) == relearn.EXIT_USAGE
    assert option in capsys.readouterr().err
    assert model.read_bytes() == before


def test_sigint_while_learning_leaves_the_model_and_prints_no_traceback(tmp_path, qbmove1_bag):
    # Ctrl-C during a relearn: before, a KeyboardInterrupt traceback.
    model = tmp_path / 'qbmove1.lwpr'
    JointLearner().model.save(model)
    before = model.read_bytes()
    command = [sys.executable, '-m', 'vsa_ros.tools.relearn', str(qbmove1_bag), '--model',
               str(model), '--passes', '1000']
    with node_process(command, dict(os.environ, PYTHONPATH=str(ROOT))) as process:
        # Learning: the observing pass's progress bar is complete (1000 passes take minutes).
        assert process.wait_for_output('observing', timeout=60.0), process.output
        assert process.alive(), process.output
        returncode = process.interrupt()
    assert returncode == 130, process.output    # 128 + SIGINT, as a shell reports it
    assert 'Traceback' not in process.output, process.output
    assert 'vsa_relearn: interrupted' in process.output, process.output
    assert model.read_bytes() == before
