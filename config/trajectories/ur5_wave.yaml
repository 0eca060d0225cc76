# A wave for the UR5 (example-robot-data's ur5_robot.urdf joint names), as ros2 topic pub takes
# a trajectory_msgs/JointTrajectory. Positions only: ilc_ros joins the points by the
# minimum-jerk quintic, at rest at both ends. From the usual UR home pose, the shoulder pans
# out and back while the elbow and wrists wave; 6 s (a whole number of 5 ms samples).
joint_names: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint,
              wrist_1_joint, wrist_2_joint, wrist_3_joint]
points:
- positions: [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]
  time_from_start: {sec: 0, nanosec: 0}
- positions: [0.6, -1.3, 1.2, -1.4, -1.5708, 0.5]
  time_from_start: {sec: 1, nanosec: 500000000}
- positions: [0.9, -1.5708, 1.6, -1.9, -1.2, -0.4]
  time_from_start: {sec: 3, nanosec: 0}
- positions: [0.3, -1.4, 1.3, -1.3, -1.8, 0.4]
  time_from_start: {sec: 4, nanosec: 500000000}
- positions: [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]
  time_from_start: {sec: 6, nanosec: 0}
