"""Launch any system's experiment on a full ROS 2 install (colcon build; ros2 launch).

Usage::

    ros2 launch ilc_ros system.launch.py system:=kuc1991 [params_file:=...] [bag_path:=...]
        [namespace:=...]

The system's experiment nodes and a trial_recorder, each with the same parameter file (default:
the installed config/<system>.yaml, else one generated from the system's tables); see
:mod:`ilc_ros.ros.launching`.
"""

from ilc_ros.ros.launching import system_launch_description


def generate_launch_description():
    """Describe the recorder and the chosen system's nodes."""
    return system_launch_description()
