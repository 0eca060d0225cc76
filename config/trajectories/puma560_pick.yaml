# A pick for the bundled puma560 (joints 1-3 of Kuc, Nam and Lee's PUMA 560), as ros2 topic pub
# takes a trajectory_msgs/JointTrajectory. It reaches down to a grasp, stops there (the grasp
# point gives zero velocities), lifts and swings to a place pose and comes back home; the
# other points leave their velocities to the spline (empty arrays, as the message allows).
header:
  stamp: {sec: 0, nanosec: 0}
  frame_id: ''
joint_names: [joint1, joint2, joint3]
points:
- positions: [0.0, -0.7854, 0.0]
  velocities: []
  accelerations: []
  effort: []
  time_from_start: {sec: 0, nanosec: 0}
- positions: [0.5, -0.4, 0.5]
  velocities: []
  time_from_start: {sec: 1, nanosec: 250000000}
- positions: [0.7, -0.2, 0.9]
  velocities: [0.0, 0.0, 0.0]
  time_from_start: {sec: 2, nanosec: 0}
- positions: [0.2, -0.6, 0.4]
  time_from_start: {sec: 3, nanosec: 0}
- positions: [-0.6, -0.5, 0.7]
  velocities: [0.0, 0.0, 0.0]
  time_from_start: {sec: 4, nanosec: 250000000}
- positions: [0.0, -0.7854, 0.0]
  time_from_start: {sec: 5, nanosec: 500000000}
