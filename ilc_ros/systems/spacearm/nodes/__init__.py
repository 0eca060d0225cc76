"""ROS 2 nodes of the space manipulator: spacearm_plant and spacearm_controller."""
