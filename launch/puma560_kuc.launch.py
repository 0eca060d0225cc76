"""Launch the Kuc-Nam-Lee experiment on a full ROS 2 install (colcon build; ros2 launch).

Usage::

    ros2 launch ilc_ros puma560_kuc.launch.py [params_file:=...] [bag_path:=...]
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    """Plant, controller and recorder, each with the same parameter file."""
    default_params = os.path.join(get_package_share_directory('ilc_ros'), 'config',
                                  'puma560_kuc.yaml')
    params = LaunchConfiguration('params_file')
    bag_path = LaunchConfiguration('bag_path')
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='Parameter YAML for all three nodes'),
        DeclareLaunchArgument('bag_path', default_value='',
                              description="Bag folder to record into ('' = bags/<date>_ilc)"),
        Node(package='ilc_ros', executable='trial_recorder', name='trial_recorder',
             parameters=[params, {'bag_path': bag_path}], output='screen'),
        Node(package='ilc_ros', executable='ilc_controller', name='ilc_controller',
             parameters=[params], output='screen'),
        Node(package='ilc_ros', executable='plant_sim', name='plant_sim',
             parameters=[params, {'min_subscribers': 2}], output='screen'),
    ])
