"""One qbmove_driver for one serial port (include once per port)."""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    config = PathJoinSubstitution([FindPackageShare('vsa_ros'), 'config',
                                   'qbmove_driver.param.yaml'])
    return LaunchDescription([
        DeclareLaunchArgument('port', description='serial port of this bus, e.g. /dev/ttyUSB0'),
        DeclareLaunchArgument('device_ids', default_value='[1]',
                              description='board IDs on this port, e.g. [1, 2]'),
        DeclareLaunchArgument('joint_names', default_value="['qbmove1']",
                              description='one name per board, in device_ids order'),
        DeclareLaunchArgument('driver_name', default_value='qbmove_driver',
                              description='node name; unique per port'),
        Node(
            package='vsa_ros', executable='qbmove_driver',
            name=LaunchConfiguration('driver_name'),
            parameters=[config, {
                'port': LaunchConfiguration('port'),
                'device_ids': LaunchConfiguration('device_ids'),
                'joint_names': LaunchConfiguration('joint_names'),
                'autostart': True,
            }],
            output='screen',
        ),
    ])
