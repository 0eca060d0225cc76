"""Launch jiang2002's marker extractor alone (as ``system:=jiang2002 nodes:=features``).

Usage::

    ros2 launch ilc_ros jiang2002_features.launch.py [namespace:=...] [params_file:=...]

jiang2002_features turns camera/image_raw into camera/features (OpenCV markers); run it beside
a plant that publishes images (publish_image:=true) or a real camera. See
:mod:`ilc_ros.ros.launching` for the arguments (``--show-args``).
"""

from ilc_ros.ros.launching import system_launch_description


def generate_launch_description():
    """Describe jiang2002_features alone (no recorder unless record:=true)."""
    return system_launch_description('jiang2002', nodes='features', record='false')
