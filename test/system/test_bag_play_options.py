"""Bag files as ros2 bag leaves them; the player's --loop, --clock and --start-offset."""

import importlib.util
import os
import threading

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data, ReliabilityPolicy
from rosbags.rosbag2 import CompressionMode, Reader
from sensor_msgs.msg import JointState
from test_bags import (  # noqa: F401 (fixtures)
    JS, ros_context, serialized_joint_states, spinning, write_bag)
from test_foreign_bags import EPOCH_START_NS, write_foreign_bag
from vsa_test_support import wait_for
import yaml

from vsa_ros.io.bags import BagWriter
from vsa_ros.tools import bag_play
from vsa_ros.tools.bag_play import BagPlayer

OFFSETS = np.array([0.0, 0.1, 0.2, 0.3, 0.4])  # s


@pytest.mark.parametrize('storage, extension', [('sqlite3', 'db3'), ('mcap', 'mcap')])
def test_a_closed_bag_has_the_file_names_ros2_bag_gives(tmp_path, storage, extension):
    with BagWriter(tmp_path / 'session', storage=storage) as writer:
        writer.add_topic('/joint_states', JS)
        for stamp, data in zip([1, 2], serialized_joint_states([(0, 1, 2, 3, 0, 0)] * 2)):
            writer.write('/joint_states', stamp, data)
    assert sorted(os.listdir(tmp_path / 'session')) == ['metadata.yaml',
                                                        f'session_0.{extension}']
    assert sorted(os.listdir(tmp_path)) == ['session']  # no hidden leftovers
    info = yaml.safe_load((tmp_path / 'session' / 'metadata.yaml').read_text())
    assert info['rosbag2_bagfile_information']['relative_file_paths'] == [
        f'session_0.{extension}']
    with Reader(tmp_path / 'session') as reader:
        assert len(list(reader.messages())) == 2


def offsets_bag(tmp_path):
    rows = [(0.0, o, -o, 0.5 * o, 0.1, 0.2) for o in OFFSETS]
    bag = tmp_path / 'offsets'
    # Integer ns: EPOCH_START_NS + OFFSETS * 1e9 in floats would round the stamps by ~20 ns.
    write_bag(bag, '/joint_states', [EPOCH_START_NS + int(round(o * 1e9)) for o in OFFSETS],
              serialized_joint_states(rows))
    return bag


def listen(context, spinning_executor, name='listener', **kwargs):
    received = []
    node = rclpy.create_node(name, context=context, **kwargs)
    node.create_subscription(JointState, '/joint_states', received.append, 100)
    spinning_executor.add_node(node)
    return node, received


def test_start_offset_skips_the_first_seconds(spinning, ros_context, tmp_path):  # noqa: F811
    bag = offsets_bag(tmp_path)
    _, received = listen(ros_context, spinning)
    player_node = rclpy.create_node('offset_player', context=ros_context)
    spinning.add_node(player_node)
    player = BagPlayer(player_node, str(bag), start_offset=0.2)
    assert wait_for(lambda: player.publishers['/joint_states'].get_subscription_count() > 0)
    assert player.play() == 3
    assert wait_for(lambda: len(received) == 3)
    assert [m.position[0] for m in received] == pytest.approx([0.2, 0.3, 0.4])
    np.testing.assert_allclose(player.publish_times, [0.0, 0.1, 0.2], atol=0.05)


def test_loop_plays_again_until_stopped(spinning, ros_context, tmp_path):  # noqa: F811
    bag = offsets_bag(tmp_path)
    _, received = listen(ros_context, spinning)
    player_node = rclpy.create_node('loop_player', context=ros_context)
    spinning.add_node(player_node)
    player = BagPlayer(player_node, str(bag), rate=4.0, loop=True)
    assert wait_for(lambda: player.publishers['/joint_states'].get_subscription_count() > 0)
    stop = threading.Event()
    thread = threading.Thread(target=player.play, args=(stop,))
    thread.start()
    try:
        assert wait_for(lambda: len(received) >= 12)
    finally:
        stop.set()
        thread.join(timeout=5.0)
    assert not thread.is_alive()
    positions = [m.position[0] for m in received[:12]]
    assert positions == pytest.approx(list(OFFSETS) * 2 + list(OFFSETS[:2]))


def test_clock_drives_use_sim_time_nodes_to_the_bag_time(
        spinning, ros_context, tmp_path):  # noqa: F811
    bag = offsets_bag(tmp_path)
    follower, received = listen(ros_context, spinning, 'sim_time_follower',
                                parameter_overrides=[Parameter('use_sim_time', value=True)])
    player_node = rclpy.create_node('clock_player', context=ros_context)
    spinning.add_node(player_node)
    player = BagPlayer(player_node, str(bag), clock_rate=100.0)
    assert wait_for(lambda: player.clock_publisher.get_subscription_count() > 0
                    and player.publishers['/joint_states'].get_subscription_count() > 0)
    seen = []
    follower.create_subscription(JointState, '/joint_states',
                                 lambda m: seen.append(follower.get_clock().now().nanoseconds),
                                 100)
    assert player.play() == len(OFFSETS)
    assert wait_for(lambda: len(seen) == len(OFFSETS))
    last_ns = EPOCH_START_NS + int(round(OFFSETS[-1] * 1e9))
    assert wait_for(lambda: follower.get_clock().now().nanoseconds == last_ns), \
        (follower.get_clock().now().nanoseconds - last_ns, seen)
    # While playing, the follower's clock was at the bag's time, not the wall's.
    assert all(EPOCH_START_NS <= t <= last_ns for t in seen)


@pytest.mark.parametrize('storage, compression', [
    ('sqlite3', CompressionMode.MESSAGE), ('sqlite3', CompressionMode.FILE),
    ('mcap', CompressionMode.MESSAGE), ('mcap', CompressionMode.FILE)])
def test_player_replays_a_foreign_compressed_bag_with_a_namespaced_topic(
        spinning, ros_context, tmp_path, storage, compression):  # noqa: F811
    rows = [(0.0, 0.01 * i, -0.01 * i, 0.0, 0.0, 0.0) for i in range(5)]
    bag = write_foreign_bag(tmp_path / 'robot', rows, storage, compression)
    received = []
    listener = rclpy.create_node('arm_listener', namespace='arm', context=ros_context)
    # The bag says its publisher was best effort, so the player is too: a reliable subscriber
    # would not match, as with ros2 bag play.
    listener.create_subscription(JointState, 'joint_states', received.append,
                                 qos_profile_sensor_data)
    spinning.add_node(listener)
    player_node = rclpy.create_node('foreign_player', context=ros_context)
    spinning.add_node(player_node)
    player = BagPlayer(player_node, str(bag), rate=10.0)
    assert player.publishers['/arm/joint_states'].qos_profile.reliability == \
        ReliabilityPolicy.BEST_EFFORT
    # tf2_msgs is not in the pip venv (ros2-from-pip.md); apt ROS has it.
    assert set(player.skipped) == (set() if importlib.util.find_spec('tf2_msgs')
                                   else {'/tf_static'})
    assert wait_for(lambda: player.publishers['/arm/joint_states'].get_subscription_count() > 0)
    assert player.play() == 5
    assert wait_for(lambda: len(received) == 5)
    assert [m.position[0] for m in received] == pytest.approx([0.01 * i for i in range(5)])


def test_topics_plays_only_the_topics_named(spinning, ros_context, tmp_path):  # noqa: F811
    rows = [(0.0, 0.01 * i, -0.01 * i, 0.0, 0.0, 0.0) for i in range(3)]
    bag = write_foreign_bag(tmp_path / 'robot', rows)  # /tf_static and /arm/joint_states
    player_node = rclpy.create_node('selecting_player', context=ros_context)
    spinning.add_node(player_node)
    player = BagPlayer(player_node, str(bag), rate=10.0, topics=['/arm/joint_states'])
    # /tf_static is left out, not skipped for its type (tf2_msgs is missing in the pip venv).
    assert set(player.publishers) == {'/arm/joint_states'} and player.skipped == {}
    assert player.play() == 3


def test_negative_options_are_usage_errors(capsys):
    assert bag_play.main(['some_bag', '--start-offset', '-1']) == 2
    assert bag_play.main(['some_bag', '--clock', '-5']) == 2
    assert '--start-offset' in capsys.readouterr().err
