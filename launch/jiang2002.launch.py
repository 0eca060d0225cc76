"""Launch the jiang2002 experiment: ``system.launch.py system:=jiang2002`` (see there).

Usage::

    ros2 launch ilc_ros jiang2002.launch.py [namespace:=...] [params_file:=...] [n_trials:=N]
        [bag_path:=...] [mode:=...] [nodes:=...] ...   (--show-args: every argument)
"""

from ilc_ros.ros.launching import system_launch_description


def generate_launch_description():
    """Describe the recorder and the jiang2002 nodes."""
    return system_launch_description('jiang2002')
