"""
The simulated setup: four boards on one pty bus, a driver, the controller, shaper and estimator.

The boards form the 4 x 0.1 m arm.

    ros2 launch vsa_ros vsa_sim.launch.py            # rviz:=true also starts RViz

The boards' bus appears as /tmp/vsa_sim/qbmove0 (a symlink to the pty), which the driver opens like
a USB port. vsa_demo runs the same setup and the whole experiment without ros2 launch.

"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
from launch.conditions import IfCondition
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from vsa_ros.tools.urdf import description_from_parameter_file


def generate_launch_description():
    share = FindPackageShare('vsa_ros')
    joints = "['qbmove1', 'qbmove2', 'qbmove3', 'qbmove4']"
    description = description_from_parameter_file()  # the shipped shaper file's arm
    return LaunchDescription([
        DeclareLaunchArgument('link_dir', default_value='/tmp/vsa_sim',
                              description='folder of the simulated ports'),
        DeclareLaunchArgument('model_path', default_value='',
                              description='directory of the LWPR models'),
        DeclareLaunchArgument('rviz', default_value='false',
                              description='start rviz2 with config/vsa_arm.rviz'),
        Node(package='vsa_ros', executable='vsa_sim', output='screen',
             parameters=[PathJoinSubstitution([share, 'config', 'vsa_sim.param.yaml']),
                         {'link_dir': LaunchConfiguration('link_dir'), 'one_bus': True,
                          'asymmetry': [0.15, -0.1, 0.12, -0.08]}]),
        IncludeLaunchDescription(
            PythonLaunchDescriptionSource(
                PathJoinSubstitution([share, 'launch', 'qbmove_driver.launch.py'])),
            launch_arguments={'port': [LaunchConfiguration('link_dir'), '/qbmove0'],
                              'device_ids': '[1, 2, 3, 4]',
                              'joint_names': joints,
                              'driver_name': 'qbmove_driver'}.items()),
        Node(package='vsa_ros', executable='lwpr_controller', output='screen',
             parameters=[PathJoinSubstitution([share, 'config', 'lwpr_controller.param.yaml']),
                         {'joint_names': ['qbmove1', 'qbmove2', 'qbmove3', 'qbmove4'],
                          'model_path': LaunchConfiguration('model_path')}]),
        Node(package='vsa_ros', executable='stiffness_shaper', output='screen',
             parameters=[PathJoinSubstitution([share, 'config',
                                               'stiffness_shaper.param.yaml'])]),
        Node(package='vsa_ros', executable='stiffness_estimator', output='screen',
             parameters=[PathJoinSubstitution([share, 'config',
                                               'stiffness_estimator.param.yaml'])]),
        # TF of the arm from the driver's joint_states, for RViz (config/vsa_arm.rviz).
        Node(package='robot_state_publisher', executable='robot_state_publisher',
             output='screen', parameters=[{'robot_description': description}]),
        Node(package='rviz2', executable='rviz2', output='screen',
             arguments=['-d', PathJoinSubstitution([share, 'config', 'vsa_arm.rviz'])],
             condition=IfCondition(LaunchConfiguration('rviz'))),
    ])
