"""
Real qbmove arm: a driver per serial port, the LWPR controller, the shaper and the estimator.

    ros2 launch vsa_ros vsa_hardware.launch.py port:=/dev/ttyUSB0 device_ids:='[1, 2, 3, 4]'

A second bus: port2:=/dev/ttyUSB1 device_ids2:='[5, 6]' joint_names2:="['qbmove5', 'qbmove6']".
The stiffness estimator needs `wrench` and `pose` from your F/T sensor and perturbing robot.

"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription, OpaqueFunction
from launch.conditions import IfCondition
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, PythonExpression
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare
import yaml

from vsa_ros.tools.urdf import description_from_parameter_file


def robot_state_publisher(context):
    """Start robot_state_publisher with the URDF of the arm the shaper shapes (vsa_urdf)."""
    joints = yaml.safe_load(LaunchConfiguration('controller_joints').perform(context))
    description = description_from_parameter_file(joint_names=joints)
    return [Node(package='robot_state_publisher', executable='robot_state_publisher',
                 output='screen', parameters=[{'robot_description': description}])]


def generate_launch_description():
    share = FindPackageShare('vsa_ros')
    joints = "['qbmove1', 'qbmove2', 'qbmove3', 'qbmove4']"
    return LaunchDescription([
        DeclareLaunchArgument('port', default_value='/dev/ttyUSB0'),
        DeclareLaunchArgument('device_ids', default_value='[1, 2, 3, 4]'),
        DeclareLaunchArgument('joint_names', default_value=joints),
        DeclareLaunchArgument('port2', default_value='',
                              description='a second bus; empty: none'),
        DeclareLaunchArgument('device_ids2', default_value='[5]'),
        DeclareLaunchArgument('joint_names2', default_value="['qbmove5']"),
        DeclareLaunchArgument('controller_joints', default_value=joints,
                              description='every joint, base first (all buses)'),
        DeclareLaunchArgument('model_path', default_value='',
                              description='directory of the LWPR models'),
        DeclareLaunchArgument('rviz', default_value='false',
                              description='start rviz2 with config/vsa_arm.rviz'),
        IncludeLaunchDescription(
            PythonLaunchDescriptionSource(
                PathJoinSubstitution([share, 'launch', 'qbmove_driver.launch.py'])),
            launch_arguments={'port': LaunchConfiguration('port'),
                              'device_ids': LaunchConfiguration('device_ids'),
                              'joint_names': LaunchConfiguration('joint_names'),
                              'driver_name': 'qbmove_driver'}.items()),
        IncludeLaunchDescription(
            PythonLaunchDescriptionSource(
                PathJoinSubstitution([share, 'launch', 'qbmove_driver.launch.py'])),
            condition=IfCondition(PythonExpression(["'", LaunchConfiguration('port2'),
                                                    "' != ''"])),
            launch_arguments={'port': LaunchConfiguration('port2'),
                              'device_ids': LaunchConfiguration('device_ids2'),
                              'joint_names': LaunchConfiguration('joint_names2'),
                              'driver_name': 'qbmove_driver_2'}.items()),
        Node(package='vsa_ros', executable='lwpr_controller', output='screen',
             parameters=[PathJoinSubstitution([share, 'config', 'lwpr_controller.param.yaml']),
                         {'joint_names': LaunchConfiguration('controller_joints'),
                          'model_path': LaunchConfiguration('model_path')}]),
        Node(package='vsa_ros', executable='stiffness_shaper', output='screen',
             parameters=[PathJoinSubstitution([share, 'config', 'stiffness_shaper.param.yaml']),
                         {'joint_names': LaunchConfiguration('controller_joints')}]),
        Node(package='vsa_ros', executable='stiffness_estimator', output='screen',
             parameters=[PathJoinSubstitution([share, 'config',
                                               'stiffness_estimator.param.yaml'])]),
        OpaqueFunction(function=robot_state_publisher),
        Node(package='rviz2', executable='rviz2', output='screen',
             arguments=['-d', PathJoinSubstitution([share, 'config', 'vsa_arm.rviz'])],
             condition=IfCondition(LaunchConfiguration('rviz'))),
    ])
