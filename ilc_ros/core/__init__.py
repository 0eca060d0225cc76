"""ROS-free core of ilc_ros: models, learning laws, integrators, metrics, memory.

Nothing in this package imports rclpy or message types.
"""
