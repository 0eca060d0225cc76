"""Launch the spacearm experiment on a full ROS 2 install (colcon build; ros2 launch).

Usage::

    ros2 launch ilc_ros spacearm.launch.py [params_file:=...] [bag_path:=...] [namespace:=...]

The system's experiment nodes and a trial_recorder, each with the same parameter file (default:
the installed config/spacearm.yaml); see :mod:`ilc_ros.ros.launching`.
"""

from ilc_ros.ros.launching import system_launch_description


def generate_launch_description():
    """Describe the recorder and the system's nodes."""
    return system_launch_description('spacearm')
