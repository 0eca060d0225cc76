"""The arm system's core (ROS-free): the robot, trajectory and gains from the settings; batch."""
