"""
Bags the package did not write: rosbags' own Writer, epoch-scale stamps, namespaces, tf_static.

A real robot's bag differs from the package's own in every way that broke the tools (issue 16):
its stamps are epoch-scale integers, its topics live under a namespace, it holds topics of types
that may not be installed (``/tf_static``), and it may be mcap and compressed.
"""

from pathlib import Path

import numpy as np
import pytest
from rosbags.interfaces import (
    Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime)
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

from test_bags import simulate_training

from vsa_ros.core.joint_learner import JointLearner
from vsa_ros.core.qbmove_model import SpringParameters
from vsa_ros.tools import relearn

JS = 'sensor_msgs/msg/JointState'
TF = 'tf2_msgs/msg/TFMessage'
#: 2024-12-12 10:40:00.123456789 UTC, an arbitrary but typical recording start [ns].
EPOCH_START_NS = 1_734_000_000_123_456_789
PERIOD_NS = 10_000_000  # 100 Hz, perfectly periodic as a hardware-timed driver stamps


def qos(reliability, durability, depth=10):
    """Return a rosbags Qos (what ros2 bag record writes into offered_qos_profiles)."""
    zero = QosTime(sec=0, nsec=0)
    return Qos(QosHistory.KEEP_LAST, depth, reliability, durability, zero, zero,
               QosLiveliness.AUTOMATIC, zero, False)


def write_foreign_bag(path, rows, storage='sqlite3', compression=CompressionMode.NONE,
                      topic='/arm/joint_states', board='j1', stamps_ns=None,
                      names=None):
    """
    Write driver-like joint states with rosbags' Writer (not the package's BagWriter).

    The header stamps and the receive stamps are ``stamps_ns`` (default: epoch-scale, perfectly
    periodic 10 ms), a ``/tf_static`` message comes first, latched as robot_state_publisher
    offers it.
    """
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    if stamps_ns is None:
        stamps_ns = [EPOCH_START_NS + k * PERIOD_NS for k in range(len(rows))]
    if names is None:
        names = [f'{board}_motor1', f'{board}_motor2', f'{board}_shaft']
    plugin = StoragePlugin.SQLITE3 if storage == 'sqlite3' else StoragePlugin.MCAP
    writer = Writer(path, version=Writer.VERSION_LATEST, storage_plugin=plugin)
    if compression != CompressionMode.NONE:
        writer.set_compression(compression, CompressionFormat.ZSTD)
    with writer:
        tf_static = writer.add_connection(
            '/tf_static', TF, typestore=store,
            offered_qos_profiles=[qos(QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
                                      depth=1)])
        states = writer.add_connection(
            topic, JS, typestore=store,
            offered_qos_profiles=[qos(QosReliability.BEST_EFFORT, QosDurability.VOLATILE)])

        def header(stamp_ns, frame=''):
            return types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](sec=stamp_ns // 1_000_000_000,
                                                           nanosec=stamp_ns % 1_000_000_000),
                frame_id=frame)

        transform = types['geometry_msgs/msg/TransformStamped'](
            header=header(stamps_ns[0], 'base_link'), child_frame_id='sensor',
            transform=types['geometry_msgs/msg/Transform'](
                translation=types['geometry_msgs/msg/Vector3'](x=0.1, y=0.0, z=0.0),
                rotation=types['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)))
        writer.write(tf_static, stamps_ns[0] - 1,
                     store.serialize_cdr(types[TF](transforms=[transform]), TF))
        extra = len(names) - 3  # joints beyond motor 1, motor 2, shaft (a preset joint) read 0
        for stamp_ns, (_, q1, q2, x, i1, i2) in zip(stamps_ns, rows):
            msg = types[JS](header=header(stamp_ns), name=list(names),
                            position=np.array([q1, q2, x] + [0.0] * extra, dtype=np.float64),
                            velocity=np.array([], dtype=np.float64),
                            effort=np.array([i1, i2, np.nan] + [0.0] * extra,
                                            dtype=np.float64))
            writer.write(states, stamp_ns, store.serialize_cdr(msg, JS))
    return Path(path)


@pytest.fixture(scope='module')
def training_rows():
    """Measured rows (t, q1, q2, shaft, i1, i2) of an asymmetric board doing the patterns."""
    return simulate_training((SpringParameters(), SpringParameters(k=0.0223 * 1.15)))


def held_out_errors(out):
    """Return (before, after) held-out RMS [mrad] from vsa_relearn's summary."""
    line = next(x for x in out.splitlines() if 'held-out RMS error' in x)
    before, after = (float(v) for v in line.split()[3:6:2])
    return before, after


@pytest.mark.parametrize('storage, compression', [
    ('sqlite3', CompressionMode.NONE),
    ('mcap', CompressionMode.NONE),
    ('sqlite3', CompressionMode.MESSAGE),
    ('mcap', CompressionMode.FILE),
])
def test_relearn_learns_from_an_epoch_stamped_foreign_bag(tmp_path, training_rows, capsys,
                                                          storage, compression):
    bag = write_foreign_bag(tmp_path / 'robot', training_rows, storage, compression)
    model = tmp_path / 'j1.lwpr'
    JointLearner().model.save(model)
    code = relearn.main([str(bag), '--model', str(model), '--topic', '/arm/joint_states', '-q',
                         '--passes', '3'])
    captured = capsys.readouterr()
    assert code == relearn.EXIT_OK, captured.err
    before, after = held_out_errors(captured.out)
    assert after < 0.5 * before


def test_one_pass_over_perfectly_periodic_stamps_lowers_the_held_out_error(tmp_path,
                                                                           training_rows,
                                                                           capsys):
    bag = write_foreign_bag(tmp_path / 'robot', training_rows)
    model = tmp_path / 'j1.lwpr'
    JointLearner().model.save(model)
    # Issue 17: with perfectly periodic stamps one pass used to end worse (13.0 -> 16.6 mrad
    # held out, with LWPR's lambda 0.98 and adaptive widths).
    code = relearn.main([str(bag), '--model', str(model), '--topic', '/arm/joint_states', '-q',
                         '--passes', '1'])
    captured = capsys.readouterr()
    assert code == relearn.EXIT_OK, captured.err
    before, after = held_out_errors(captured.out)
    assert after < 0.5 * before


def test_samples_are_timed_from_the_first_stamp_exactly_at_epoch_scale(tmp_path, training_rows):
    # Seconds since the first stamp, from integer ns: float seconds of epoch-scale stamps are
    # quantised to 0.24 us, so their 10 ms periods would differ from 0.01 s by up to that.
    bag = write_foreign_bag(tmp_path / 'robot', training_rows[:200])
    joint, samples, messages = relearn.read_joint_samples(str(bag), '/arm/joint_states', None)
    assert (joint, messages) == ('j1', 200)
    assert samples[0, 0] == 0.0
    np.testing.assert_allclose(np.diff(samples[:, 0]), 0.01, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(samples[:, 1:4], np.asarray(training_rows[:200])[:, 1:4])


def test_epoch_scale_stamps_find_as_many_rest_samples_as_small_ones(tmp_path, training_rows,
                                                                    capsys):
    """The same data stamped at t = 100 s and at epoch scale gates identically."""
    counts = []
    for name, start in (('small', 100_000_000_000), ('epoch', EPOCH_START_NS)):
        stamps = [start + k * PERIOD_NS for k in range(len(training_rows))]
        bag = write_foreign_bag(tmp_path / name, training_rows, stamps_ns=stamps)
        model = tmp_path / f'{name}.lwpr'
        JointLearner().model.save(model)
        code = relearn.main([str(bag), '--model', str(model), '--joint', 'j1',
                             '--topic', '/arm/joint_states', '-q'])
        out = capsys.readouterr().out
        assert code == relearn.EXIT_OK
        counts.append(int(next(x for x in out.splitlines()
                               if 'quasi-static samples' in x).split()[-1]))
    assert counts[0] > 100 and counts[1] == counts[0]


def test_jittered_epoch_stamps_still_learn(tmp_path, training_rows, capsys):
    rng = np.random.default_rng(3)
    jitter = rng.integers(-1_000_000, 1_000_001, size=len(training_rows))  # +-1 ms
    stamps = [EPOCH_START_NS + k * PERIOD_NS + int(j) for k, j in enumerate(jitter)]
    bag = write_foreign_bag(tmp_path / 'jitter', training_rows, stamps_ns=stamps)
    model = tmp_path / 'j1.lwpr'
    JointLearner().model.save(model)
    code = relearn.main([str(bag), '--model', str(model), '--topic', '/arm/joint_states', '-q'])
    captured = capsys.readouterr()
    assert code == relearn.EXIT_OK, captured.err
    before, after = held_out_errors(captured.out)
    assert after < 0.5 * before


@pytest.mark.parametrize('storage, compression', [
    ('sqlite3', CompressionMode.FILE),
    ('mcap', CompressionMode.MESSAGE),
])
def test_relearn_finds_a_namespaced_topic_by_its_relative_name(tmp_path, training_rows, capsys,
                                                               storage, compression):
    bag = write_foreign_bag(tmp_path / 'robot', training_rows[:600], storage, compression)
    model = tmp_path / 'j1.lwpr'
    JointLearner().model.save(model)
    # Too short a bag to identify the springs: exit 5 shows it was found and read to the end.
    code = relearn.main([str(bag), '--model', str(model), '-q'])
    err = capsys.readouterr().err
    assert code == relearn.EXIT_DATA and 'could not identify the springs of j1' in err


def test_relearn_reads_joint_states_named_as_qbrobotics_driver_names_them(
        tmp_path, training_rows, capsys):
    # All four joints their driver publishes; the stiffness-preset one is not a measurement.
    names = ['qbmove2_motor_1_joint', 'qbmove2_motor_2_joint', 'qbmove2_shaft_joint',
             'qbmove2_stiffness_preset_virtual_joint']
    bag = write_foreign_bag(tmp_path / 'qb', training_rows, topic='/joint_states', names=names)
    # The model file names the board, so no --joint is needed (issue 16: "the bag has boards
    # []"); a model of another board would be refused (issue 15).
    model = tmp_path / 'qbmove2.lwpr'
    JointLearner().model.save(model)
    code = relearn.main([str(bag), '--model', str(model), '-q'])
    captured = capsys.readouterr()
    assert code == relearn.EXIT_OK, captured.err
    assert int(next(x for x in captured.out.splitlines()
                    if 'samples of the joint' in x).split()[-1]) == len(training_rows)
