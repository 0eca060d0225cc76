"""Launch the kuc1991 experiment: ``system.launch.py system:=kuc1991`` (see there).

Usage::

    ros2 launch ilc_ros kuc1991.launch.py [namespace:=...] [params_file:=...] [n_trials:=N]
        [bag_path:=...] [mode:=...] [nodes:=...] ...   (--show-args: every argument)
"""

from ilc_ros.ros.launching import system_launch_description


def generate_launch_description():
    """Describe the recorder and the kuc1991 nodes."""
    return system_launch_description('kuc1991')
