"""ROS 2 nodes: thin glue between DDS and :mod:`ilc_ros.core`."""
