"""Recording and replaying with the publishers' QoS: best effort and latched topics (issue 16)."""

import time

import rclpy
from rclpy.qos import DurabilityPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import QosDurability, QosReliability
from rosbags.rosbag2 import Writer
from rosbags.typesys import get_typestore, Stores
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from test_bags import joint_state, ros_context, spinning  # noqa: F401 (fixtures)
from test_foreign_bags import qos
from vsa_test_support import wait_for

from vsa_ros.io.bags import bag_offered_qos, BagWriter
from vsa_ros.tools.bag_play import BagPlayer
from vsa_ros.tools.bag_record import BagRecorder

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def test_recorder_hears_best_effort_and_latched_publishers_and_stores_their_qos(
        spinning, ros_context, tmp_path):  # noqa: F811
    publisher_node = rclpy.create_node('qos_publisher', context=ros_context)
    recorder_node = rclpy.create_node('qos_recorder', context=ros_context)
    spinning.add_node(publisher_node)
    sensor = publisher_node.create_publisher(JointState, 'sensor', qos_profile_sensor_data)
    latched = publisher_node.create_publisher(String, 'description', LATCHED)
    latched.publish(String(data='<robot/>'))  # before the recorder exists
    assert wait_for(lambda: len(recorder_node.get_publishers_info_by_topic('/sensor')) == 1
                    and len(recorder_node.get_publishers_info_by_topic('/description')) == 1)
    spinning.add_node(recorder_node)
    writer = BagWriter(tmp_path / 'session', storage='mcap')
    recorder = BagRecorder(recorder_node, writer, ['sensor', 'description'])
    assert wait_for(lambda: not recorder.pending)
    assert recorder.qos['/sensor'].reliability == ReliabilityPolicy.BEST_EFFORT
    assert recorder.qos['/description'].durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert wait_for(lambda: sensor.get_subscription_count() == 1)
    for i in range(20):
        sensor.publish(joint_state([i, 0, 0], [0, 0, 0], stamp=i))
        time.sleep(0.005)   # a sensor's pace: best effort drops a burst, not a stream
    assert wait_for(lambda: recorder.counts['/sensor'] >= 15 and
                    recorder.counts['/description'] == 1)
    recorder.close()
    offered = bag_offered_qos(tmp_path / 'session')
    assert [(q.reliable, q.transient_local) for q in offered['/sensor']] == [(False, False)]
    assert [(q.reliable, q.transient_local) for q in offered['/description']] == [(True, True)]


def test_player_keeps_latched_topics_latched_and_skips_types_not_installed(
        spinning, ros_context, tmp_path):  # noqa: F811
    store = get_typestore(Stores.ROS2_JAZZY)
    bag = tmp_path / 'latched'
    with Writer(bag, version=Writer.VERSION_LATEST) as writer:
        description = writer.add_connection(
            '/robot_description', 'std_msgs/msg/String', typestore=store,
            offered_qos_profiles=[qos(QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
                                      depth=1)])
        tf_static = writer.add_connection('/tf_static', 'tf2_msgs/msg/TFMessage',
                                          typestore=store)
        data = store.serialize_cdr(store.types['std_msgs/msg/String'](data='<robot/>'),
                                   'std_msgs/msg/String')
        writer.write(description, 1_734_000_000_000_000_000, data)
        writer.write(tf_static, 1_734_000_000_000_000_001, store.serialize_cdr(
            store.types['tf2_msgs/msg/TFMessage'](transforms=[]), 'tf2_msgs/msg/TFMessage'))
    player_node = rclpy.create_node('latched_player', context=ros_context)
    spinning.add_node(player_node)
    player = BagPlayer(player_node, str(bag))
    assert player.skipped == {'/tf_static': 'tf2_msgs/msg/TFMessage'}
    assert player.play() == 1
    # A subscriber that starts after the replay still gets the latched message.
    received = []
    listener = rclpy.create_node('late_listener', context=ros_context)
    listener.create_subscription(String, 'robot_description', received.append, LATCHED)
    spinning.add_node(listener)
    assert wait_for(lambda: received)
    assert received[0].data == '<robot/>'
