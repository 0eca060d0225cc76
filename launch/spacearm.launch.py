"""Launch the spacearm experiment: ``system.launch.py system:=spacearm`` (see there).

Usage::

    ros2 launch ilc_ros spacearm.launch.py [namespace:=...] [params_file:=...] [n_trials:=N]
        [bag_path:=...] [mode:=...] [nodes:=...] ...   (--show-args: every argument)
"""

from ilc_ros.ros.launching import system_launch_description


def generate_launch_description():
    """Describe the recorder and the spacearm nodes."""
    return system_launch_description('spacearm')
