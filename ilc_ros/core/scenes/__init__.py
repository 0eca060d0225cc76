"""Scenes several systems look at (ROS-free): objects, their true geometry and their motion."""
