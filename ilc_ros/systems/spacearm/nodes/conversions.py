"""spacearm's own messages <-> ndarrays: the base's Imu and Odometry.

Only the space manipulator publishes or reads these; the shared ones (stamps, the trial
protocol's JointState and JointTrajectory) are :mod:`ilc_ros.ros.conversions`. Every parser
raises :class:`~ilc_ros.core.errors.IlcValueError` with a message that names the problem;
nothing half-parsed is returned.
"""

from nav_msgs.msg import Odometry
import numpy as np
from sensor_msgs.msg import Imu

from ilc_ros.core.errors import IlcValueError
from ilc_ros.ros.conversions import NS, stamp_ns


def imu_msg(ns, frame_id, orientation, angular_velocity, msg=None):
    """sensor_msgs/Imu with attitude and body rate only; no linear acceleration is measured.

    ``orientation`` is a unit quaternion (x, y, z, w), ``angular_velocity`` the body rate in
    ``frame_id`` (rad/s). Their covariances are all zero ("unknown"); the linear acceleration
    is marked absent by ``linear_acceleration_covariance[0] = -1`` (the message's convention).
    ``msg`` (an Imu built here before) is refilled instead of building a new one.
    """
    if msg is None:
        msg = Imu()
        msg.header.frame_id = frame_id
        msg.linear_acceleration_covariance[0] = -1.0
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), NS)
    o, w = msg.orientation, msg.angular_velocity
    o.x, o.y, o.z, o.w = (float(v) for v in orientation)
    w.x, w.y, w.z = (float(v) for v in angular_velocity)
    return msg


def parse_imu(msg, what='imu'):
    """Return ``(stamp_ns, orientation (4,) x, y, z, w, angular_velocity (3,))`` of an Imu.

    Raises IlcValueError when the orientation or the rate is marked absent (covariance[0] =
    -1), is not finite, or the quaternion is not unit length (to 1e-6).
    """
    if msg.orientation_covariance[0] == -1.0 or msg.angular_velocity_covariance[0] == -1.0:
        raise IlcValueError(f'{what}: orientation or angular velocity marked as not provided '
                            '(covariance[0] = -1)')
    o, w = msg.orientation, msg.angular_velocity
    quat = np.array([o.x, o.y, o.z, o.w], dtype=float)
    rate = np.array([w.x, w.y, w.z], dtype=float)
    if not (np.all(np.isfinite(quat)) and np.all(np.isfinite(rate))):
        raise IlcValueError(f'{what}: NaN or Inf: orientation {quat.tolist()}, angular '
                            f'velocity {rate.tolist()}')
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > 1e-6:
        raise IlcValueError(f'{what}: orientation quaternion norm {norm:.9g} is not 1')
    return stamp_ns(msg.header.stamp), quat, rate


def odometry_msg(ns, frame_id, child_frame_id, position, orientation, linear_velocity,
                 angular_velocity, msg=None):
    """nav_msgs/Odometry: pose in ``frame_id``, twist in ``child_frame_id``.

    The pose is a position (m) and a unit quaternion (x, y, z, w); the twist (m/s, rad/s) is in
    the child frame, as the message defines it. Covariances are zero ("unknown").

    ``msg`` (an Odometry built here before) is refilled instead of building a new one.
    """
    if msg is None:
        msg = Odometry()
        msg.header.frame_id = frame_id
        msg.child_frame_id = child_frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), NS)
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    v, w = msg.twist.twist.linear, msg.twist.twist.angular
    p.x, p.y, p.z = (float(x) for x in position)
    o.x, o.y, o.z, o.w = (float(x) for x in orientation)
    v.x, v.y, v.z = (float(x) for x in linear_velocity)
    w.x, w.y, w.z = (float(x) for x in angular_velocity)
    return msg


def parse_odometry(msg, what='odometry'):
    """Return ``(stamp_ns, {position, orientation, linear_velocity, angular_velocity})``.

    Arrays of shape (3,), (4,) x, y, z, w, (3,), (3,); raises IlcValueError when a value is not
    finite or the quaternion is not unit length (to 1e-6).
    """
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    v, w = msg.twist.twist.linear, msg.twist.twist.angular
    out = {'position': np.array([p.x, p.y, p.z], dtype=float),
           'orientation': np.array([o.x, o.y, o.z, o.w], dtype=float),
           'linear_velocity': np.array([v.x, v.y, v.z], dtype=float),
           'angular_velocity': np.array([w.x, w.y, w.z], dtype=float)}
    for name, arr in out.items():
        if not np.all(np.isfinite(arr)):
            raise IlcValueError(f'{what}: {name} contains NaN or Inf: {arr.tolist()}')
    norm = float(np.linalg.norm(out['orientation']))
    if abs(norm - 1.0) > 1e-6:
        raise IlcValueError(f'{what}: orientation quaternion norm {norm:.9g} is not 1')
    return stamp_ns(msg.header.stamp), out
