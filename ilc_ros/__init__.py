"""ilc_ros: iterative learning controllers for robot manipulators, as ROS 2 nodes.

Importing this package (or :mod:`ilc_ros.core`) never imports rclpy; the ROS glue lives in
:mod:`ilc_ros.nodes`.
"""

__version__ = '0.2.0'
