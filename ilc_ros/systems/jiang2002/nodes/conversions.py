"""jiang2002's own messages <-> ndarrays: features (PolygonStamped), tool pose, twist.

Only the visual servoing publishes or reads these; the shared ones (stamps, the trial protocol,
CameraInfo, Image, quaternions) are :mod:`ilc_ros.ros.conversions`. Every parser raises
:class:`~ilc_ros.core.errors.IlcValueError` (or ``IlcDimensionError``) with a message that names
the problem; nothing half-parsed is returned.
"""

from geometry_msgs.msg import Point32, PolygonStamped, PoseStamped, TwistStamped
import numpy as np

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.ros.conversions import NS, quaternion_xyzw, rotation_from_xyzw, stamp_ns


def polygon_msg(ns, frame_id, pixels):
    """geometry_msgs/PolygonStamped of feature points (pixel u, v in x, y; z = 0)."""
    msg = PolygonStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), NS)
    msg.header.frame_id = frame_id
    msg.polygon.points = [Point32(x=float(u), y=float(v), z=0.0)
                          for u, v in np.asarray(pixels, dtype=float).reshape(-1, 2)]
    return msg


def parse_polygon(msg, n_points=3, what='features'):
    """Return ``(stamp_ns, pixels (n, 2))``; checks count and finiteness."""
    pts = msg.polygon.points
    if len(pts) != n_points:
        raise IlcDimensionError(f'{what}: {len(pts)} points, expected {n_points} (P1, P2, P3)')
    px = np.array([[p.x, p.y] for p in pts], dtype=float)
    if not np.all(np.isfinite(px)):
        raise IlcValueError(f'{what}: a point is NaN or Inf: {px.tolist()}')
    return stamp_ns(msg.header.stamp), px


def pose_msg(ns, frame_id, R, p):
    """geometry_msgs/PoseStamped from a rotation matrix and a position (m)."""
    msg = PoseStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), NS)
    msg.header.frame_id = frame_id
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in quaternion_xyzw(R))
    pos = msg.pose.position
    pos.x, pos.y, pos.z = (float(v) for v in p)
    return msg


def parse_pose(msg, what='tool pose'):
    """Return ``(stamp_ns, R (3, 3), p (3,))`` of a PoseStamped; checks it is finite, unit."""
    o, pos = msg.pose.orientation, msg.pose.position
    q = np.array([o.x, o.y, o.z, o.w], dtype=float)
    p = np.array([pos.x, pos.y, pos.z], dtype=float)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(p))):
        raise IlcValueError(f'{what}: NaN or Inf in the pose')
    return stamp_ns(msg.header.stamp), rotation_from_xyzw(q, what), p


def twist_msg(ns, frame_id, twist):
    """geometry_msgs/TwistStamped [V, omega] (m/s, rad/s) in ``frame_id``."""
    msg = TwistStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), NS)
    msg.header.frame_id = frame_id
    t = np.asarray(twist, dtype=float)
    lin, ang = msg.twist.linear, msg.twist.angular
    lin.x, lin.y, lin.z = float(t[0]), float(t[1]), float(t[2])
    ang.x, ang.y, ang.z = float(t[3]), float(t[4]), float(t[5])
    return msg


def parse_twist(msg, frame_id, what='twist'):
    """Return ``(stamp_ns, twist (6,))``; the frame must be ``frame_id`` and values finite."""
    if msg.header.frame_id != frame_id:
        raise IlcValueError(f'{what}: frame_id {msg.header.frame_id!r}, expected {frame_id!r}')
    lin, ang = msg.twist.linear, msg.twist.angular
    t = np.array([lin.x, lin.y, lin.z, ang.x, ang.y, ang.z], dtype=float)
    if not np.all(np.isfinite(t)):
        raise IlcValueError(f'{what}: NaN or Inf: {t.tolist()}')
    return stamp_ns(msg.header.stamp), t
