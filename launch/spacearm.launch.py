"""Launch the spacearm experiment on a full ROS 2 install (colcon build; ros2 launch).

Usage::

    ros2 launch ilc_ros spacearm.launch.py [params_file:=...] [bag_path:=...] [namespace:=...]

Starts the system's experiment nodes (from the system registry, ilc_ros.systems) and a
trial_recorder, each with the same parameter file (default: the installed config/spacearm.yaml).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from ilc_ros.systems import get

SYSTEM = 'spacearm'


def generate_launch_description():
    """Describe the recorder, controller and plant, each with the same parameter file."""
    system = get(SYSTEM)
    default_params = os.path.join(get_package_share_directory('ilc_ros'), 'config',
                                  system.config_file)
    params = LaunchConfiguration('params_file')
    namespace = LaunchConfiguration('namespace')
    nodes = [Node(package='ilc_ros', executable='trial_recorder', name='trial_recorder',
                  namespace=namespace, output='screen',
                  parameters=[params, {'bag_path': LaunchConfiguration('bag_path'),
                                       'system': SYSTEM}])]
    for node in system.experiment_nodes:
        extra = {'min_subscribers': 2} if node.role == 'plant' else {}
        nodes.append(Node(package='ilc_ros', executable=node.executable, name=node.executable,
                          namespace=namespace, output='screen', parameters=[params, extra]))
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='Parameter YAML for every node'),
        DeclareLaunchArgument('bag_path', default_value='',
                              description="Bag folder ('' = bags/<date>_spacearm)"),
        DeclareLaunchArgument('namespace', default_value='',
                              description='Namespace of every node (and topic)'),
        *nodes,
    ])
