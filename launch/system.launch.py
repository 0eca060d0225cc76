"""Launch any system's experiment on a full ROS 2 install (colcon build; ros2 launch).

Usage::

    ros2 launch ilc_ros system.launch.py system:=kuc1991 [namespace:=r1] [params_file:=...]
        [n_trials:=N] [bag_path:=...] [mode:=lockstep|realtime] [law:=...] [nodes:=...]
        [record:=true|false] [domain_id:=ID]
    ros2 launch ilc_ros system.launch.py --show-args       (what each argument does)
    ros2 launch ilc_ros system.launch.py system:=jiang2002 nodes:=features record:=false

The system's experiment nodes and a trial_recorder, each given its values of the parameter file
(default: the installed config/<system>.yaml) with the run's arguments on top, checked before
anything starts; the launch ends when the plant has run its trials. See
:mod:`ilc_ros.ros.launching`.
"""

from ilc_ros.ros.launching import system_launch_description


def generate_launch_description():
    """Describe the recorder and the chosen system's nodes."""
    return system_launch_description()
