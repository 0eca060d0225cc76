"""tseng1991's own messages <-> ndarrays: the faces and ground truth (PoseArray), RViz markers.

Only the laser grid publishes or reads these; the shared ones (stamps, the trial protocol,
CameraInfo, mono8 Image, quaternions) are :mod:`ilc_ros.ros.conversions`. Every parser raises
:class:`~ilc_ros.core.errors.IlcValueError` with a message that names the problem; nothing
half-parsed is returned.
"""

from geometry_msgs.msg import Point, Pose, PoseArray
import numpy as np
from visualization_msgs.msg import Marker, MarkerArray

from ilc_ros.core.errors import IlcValueError
from ilc_ros.ros.conversions import (NS, quaternion_xyzw, rotation_from_xyzw, stamp_ns,
                                     to_duration)


def pose_array_msg(ns, frame_id, rotations, positions):
    """geometry_msgs/PoseArray of rotation matrices (n, 3, 3) and positions (n, 3) (m)."""
    msg = PoseArray()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), NS)
    msg.header.frame_id = frame_id
    for R, p in zip(rotations, positions):
        pose = Pose()
        o = pose.orientation
        o.x, o.y, o.z, o.w = (float(v) for v in quaternion_xyzw(R))
        pos = pose.position
        pos.x, pos.y, pos.z = (float(v) for v in p)
        msg.poses.append(pose)
    return msg


def parse_pose_array(msg, what='pose array'):
    """Return ``(stamp_ns, R (n, 3, 3), p (n, 3))``; checks every pose is finite and unit."""
    R = np.zeros((len(msg.poses), 3, 3))
    p = np.zeros((len(msg.poses), 3))
    for i, pose in enumerate(msg.poses):
        o, pos = pose.orientation, pose.position
        q = np.array([o.x, o.y, o.z, o.w], dtype=float)
        p[i] = (pos.x, pos.y, pos.z)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(p[i]))):
            raise IlcValueError(f'{what}: NaN or Inf in pose {i}')
        R[i] = rotation_from_xyzw(q, f'{what}: pose {i}')
    return stamp_ns(msg.header.stamp), R, p


def marker_array_msg(ns, frame_id, namespace, markers, lifetime_ns=0):
    """visualization_msgs/MarkerArray: a DELETEALL, then one marker per entry of ``markers``.

    Each entry is a dict: ``kind`` (``points``, ``arrow`` or ``text``), ``points`` ((n, 3) m;
    an arrow's start and end), ``color`` (r, g, b, a in 0..1), ``scale`` (3 values, m, as the
    Marker type defines them) and, for text, ``text`` (placed at the first point). Ids count
    from 0 in the order given; the DELETEALL first clears the markers of the previous message.
    """
    kinds = {'points': Marker.POINTS, 'arrow': Marker.ARROW, 'text': Marker.TEXT_VIEW_FACING}
    out = MarkerArray()
    clear = Marker()
    clear.header.stamp.sec, clear.header.stamp.nanosec = divmod(int(ns), NS)
    clear.header.frame_id = frame_id
    clear.ns = namespace
    clear.action = Marker.DELETEALL
    out.markers.append(clear)
    for i, m in enumerate(markers):
        mk = Marker()
        mk.header = clear.header
        mk.ns = namespace
        mk.id = i
        mk.type = kinds[m['kind']]
        mk.action = Marker.ADD
        mk.pose.orientation.w = 1.0
        mk.scale.x, mk.scale.y, mk.scale.z = (float(v) for v in m.get('scale', (0.01,) * 3))
        mk.color.r, mk.color.g, mk.color.b, mk.color.a = (float(v) for v in m['color'])
        pts = np.asarray(m.get('points', np.zeros((0, 3))), dtype=float).reshape(-1, 3)
        if m['kind'] == 'text':
            mk.text = str(m.get('text', ''))
            pos = mk.pose.position
            pos.x, pos.y, pos.z = (float(v) for v in pts[0])
        else:
            mk.points = [Point(x=float(a), y=float(b), z=float(c)) for a, b, c in pts]
        mk.lifetime = to_duration(lifetime_ns)
        out.markers.append(mk)
    return out
