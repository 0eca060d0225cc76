"""The one module that reads and writes message fields: ndarrays <-> ROS messages.

Times cross this boundary as integer nanoseconds. Every parser raises
:class:`~ilc_ros.core.errors.IlcValueError` (or ``IlcDimensionError``) with a message that names
the problem; nothing half-parsed is returned.
"""

import array
import math

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.core.trajectory import Reference
from ilc_ros.interface import decode_value, encode_value, flatten

NS = 1_000_000_000


def to_time(ns):
    """builtin_interfaces/Time from integer nanoseconds."""
    ns = int(ns)
    return Time(sec=ns // NS, nanosec=ns % NS)


def to_duration(ns):
    """builtin_interfaces/Duration from integer nanoseconds."""
    ns = int(ns)
    return Duration(sec=ns // NS, nanosec=ns % NS)


def stamp_ns(stamp):
    """Integer nanoseconds of a Time or Duration."""
    return int(stamp.sec) * NS + int(stamp.nanosec)


def seconds_to_ns(seconds):
    """Round seconds to integer nanoseconds."""
    return int(round(float(seconds) * NS))


def clock_msg(ns):
    """rosgraph_msgs/Clock at ``ns``."""
    return Clock(clock=to_time(ns))


def _doubles(values):
    """``array.array('d')``: rosidl's fast path for float64 sequences (no per-element checks)."""
    out = array.array('d')
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


def joint_state_msg(ns, names, position=None, velocity=None, effort=None):
    """sensor_msgs/JointState stamped ``ns``; the arrays are copied."""
    msg = JointState()
    stamp = msg.header.stamp
    stamp.sec, stamp.nanosec = divmod(int(ns), NS)
    msg.name = list(names)
    if position is not None:
        msg.position = _doubles(position)
    if velocity is not None:
        msg.velocity = _doubles(velocity)
    if effort is not None:
        msg.effort = _doubles(effort)
    return msg


def _order(msg_names, expected, what):
    names = list(msg_names)
    if names == list(expected):
        return None
    if len(names) != len(expected) or set(names) != set(expected):
        unknown = sorted(set(names) - set(expected))
        missing = sorted(set(expected) - set(names))
        raise IlcValueError(f'{what}: joint names {names} do not match {list(expected)}'
                            + (f'; unknown {unknown}' if unknown else '')
                            + (f'; missing {missing}' if missing else ''))
    if len(set(names)) != len(names):
        raise IlcValueError(f'{what}: duplicate joint names {names}')
    return [names.index(n) for n in expected]


def _field(values, n, order, what, field):
    if isinstance(values, array.array) and values.typecode == 'd':
        arr = np.frombuffer(values, dtype=np.float64)
    else:
        arr = np.asarray(values, dtype=float)
    if arr.shape != (n,):
        raise IlcDimensionError(f'{what}: {field} has {arr.size} values for {n} joints')
    if not math.isfinite(arr.sum()) and not np.all(np.isfinite(arr)):
        raise IlcValueError(f'{what}: {field} contains NaN or Inf: {arr.tolist()}')
    return arr if order is None else arr[order]


def parse_joint_state(msg, expected_names, fields=('position', 'velocity'),
                      what='joint state'):
    """Check a JointState and return ``(stamp_ns, {field: ndarray in expected order})``."""
    order = _order(msg.name, expected_names, what)
    n = len(expected_names)
    out = {f: _field(getattr(msg, f), n, order, what, f) for f in fields}
    return stamp_ns(msg.header.stamp), out


def reference_msg(start_ns, names, reference):
    """trajectory_msgs/JointTrajectory of a :class:`Reference`, stamped at the trial start."""
    msg = JointTrajectory()
    msg.header.stamp = to_time(start_ns)
    msg.joint_names = list(names)
    dt_ns = seconds_to_ns(reference.dt)
    q, dq, ddq = reference.q.tolist(), reference.dq.tolist(), reference.ddq.tolist()
    msg.points = [JointTrajectoryPoint(positions=q[k], velocities=dq[k], accelerations=ddq[k],
                                       time_from_start=to_duration(k * dt_ns))
                  for k in range(reference.n_samples)]
    return msg


def parse_reference(msg, expected_names):
    """Return ``(start_ns, dt_ns, Reference)`` from a JointTrajectory; checks the sample grid."""
    what = 'reference'
    order = _order(msg.joint_names, expected_names, what)
    pts = msg.points
    if len(pts) < 2:
        raise IlcValueError(f'{what}: needs >= 2 points; got {len(pts)}')
    dt_ns = stamp_ns(pts[1].time_from_start)
    if dt_ns <= 0:
        raise IlcValueError(f'{what}: non-positive sample time {dt_ns} ns')
    n = len(expected_names)
    times = np.array([stamp_ns(p.time_from_start) for p in pts], dtype=np.int64)
    off = np.nonzero(times != np.arange(len(pts), dtype=np.int64) * dt_ns)[0]
    if len(off):
        k = int(off[0])
        raise IlcValueError(f'{what}: point {k} at {int(times[k])} ns is off the uniform grid '
                            f'of {dt_ns} ns')

    def table(field, optional=False):
        rows = [getattr(p, field) for p in pts]
        lengths = {len(r) for r in rows}
        if optional and lengths == {0}:
            return None
        if lengths != {n}:
            bad = next(k for k, r in enumerate(rows) if len(r) != n)
            raise IlcDimensionError(f'{what}: {field}[{bad}] has {len(rows[bad])} values for '
                                    f'{n} joints')
        arr = np.array(rows, dtype=float)
        if not np.all(np.isfinite(arr)):
            bad = int(np.nonzero(~np.isfinite(arr).all(axis=1))[0][0])
            raise IlcValueError(f'{what}: {field}[{bad}] contains NaN or Inf')
        return arr if order is None else arr[:, order]

    q = table('positions')
    dq = table('velocities')
    ddq = table('accelerations', optional=True)
    if ddq is None:
        ddq = np.full_like(q, np.nan)
    if np.isnan(ddq).any():
        ddq = np.gradient(dq, dt_ns / NS, axis=0)
    return stamp_ns(msg.header.stamp), dt_ns, Reference(dt=dt_ns / NS, q=q, dq=dq, ddq=ddq)


def float_array_msg(values):
    """std_msgs/Float64MultiArray (ros2_control forward-command convention)."""
    return Float64MultiArray(data=np.asarray(values, dtype=float).tolist())


def diagnostic_msg(ns, statuses):
    """Build a DiagnosticArray from ``[(level, name, message, hardware_id, {key: value})]``.

    Every value is written as JSON (:func:`ilc_ros.interface.encode_value`).
    """
    arr = DiagnosticArray()
    arr.header.stamp = to_time(ns)
    for level, name, message, hardware_id, values in statuses:
        arr.status.append(DiagnosticStatus(
            level=bytes([int(level)]), name=name, message=message, hardware_id=hardware_id,
            values=[KeyValue(key=str(k), value=encode_value(v)) for k, v in values.items()]))
    return arr


def parse_values(status):
    """``{key: value}`` of a DiagnosticStatus whose values are JSON."""
    return {kv.key: decode_value(kv.value) for kv in status.values}


def metrics_values_msg(values):
    """std_msgs/Float64MultiArray of every number in ``values``; dim[i].label names data[i]."""
    flat = flatten(values)
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=1, stride=1) for label, _ in flat]
    msg.data = _doubles([v for _, v in flat]) if flat else array.array('d')
    return msg


def status_level(status):
    """Integer level of a DiagnosticStatus (its ``level`` is a one-byte bytes object)."""
    lvl = status.level
    return lvl[0] if isinstance(lvl, (bytes, bytearray)) else int(lvl)


# ----------------------------------------------------------------------------- visual servoing

def polygon_msg(ns, frame_id, pixels):
    """geometry_msgs/PolygonStamped of feature points (pixel u, v in x, y; z = 0)."""
    from geometry_msgs.msg import Point32, PolygonStamped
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
    from geometry_msgs.msg import PoseStamped
    import pinocchio as pin
    msg = PoseStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), NS)
    msg.header.frame_id = frame_id
    q = pin.Quaternion(np.asarray(R, dtype=float))
    q.normalize()
    o = msg.pose.orientation
    o.w, o.x, o.y, o.z = float(q.w), float(q.x), float(q.y), float(q.z)
    pos = msg.pose.position
    pos.x, pos.y, pos.z = (float(v) for v in p)
    return msg


def parse_pose(msg, what='tool pose'):
    """Return ``(stamp_ns, R (3, 3), p (3,))`` of a PoseStamped; checks it is finite, unit."""
    import pinocchio as pin
    o, pos = msg.pose.orientation, msg.pose.position
    q = np.array([o.x, o.y, o.z, o.w], dtype=float)
    p = np.array([pos.x, pos.y, pos.z], dtype=float)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(p))):
        raise IlcValueError(f'{what}: NaN or Inf in the pose')
    n = np.linalg.norm(q)
    if abs(n - 1.0) > 1e-3:
        raise IlcValueError(f'{what}: quaternion norm {n:.4g} is not 1')
    R = pin.Quaternion(q / n).toRotationMatrix()     # coefficients (x, y, z, w)
    return stamp_ns(msg.header.stamp), R, p


def twist_msg(ns, frame_id, twist):
    """geometry_msgs/TwistStamped [V, omega] (m/s, rad/s) in ``frame_id``."""
    from geometry_msgs.msg import TwistStamped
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


def camera_info_msg(ns, frame_id, camera):
    """sensor_msgs/CameraInfo of a :class:`~ilc_ros.core.models.camera.PinholeCamera`."""
    from sensor_msgs.msg import CameraInfo
    msg = CameraInfo()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), NS)
    msg.header.frame_id = frame_id
    msg.width, msg.height = int(camera.width), int(camera.height)
    msg.distortion_model = 'plumb_bob'
    msg.d = [float(x) for x in camera.distortion]
    msg.k = [float(x) for x in camera.K.reshape(-1)]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    P = np.zeros((3, 4))
    P[:, :3] = camera.K
    msg.p = [float(x) for x in P.reshape(-1)]
    return msg


def parse_camera_info(msg):
    """Return a :class:`~ilc_ros.core.models.camera.PinholeCamera` from a CameraInfo."""
    from ilc_ros.core.models.camera import PinholeCamera
    K = np.asarray(msg.k, dtype=float).reshape(3, 3)
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise IlcValueError(f'camera_info: invalid intrinsics {K.tolist()}')
    d = list(msg.d) + [0.0] * (5 - len(msg.d))
    return PinholeCamera(K[0, 0], K[1, 1], K[0, 2], K[1, 2], int(msg.width), int(msg.height),
                         tuple(float(x) for x in d[:5]))


def image_msg(ns, frame_id, image_bgr):
    """sensor_msgs/Image (bgr8) of an (H, W, 3) uint8 array."""
    from sensor_msgs.msg import Image
    msg = Image()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), NS)
    msg.header.frame_id = frame_id
    msg.height, msg.width = image_bgr.shape[:2]
    msg.encoding = 'bgr8'
    msg.step = int(image_bgr.shape[1] * 3)
    msg.data = np.ascontiguousarray(image_bgr, dtype=np.uint8).tobytes()
    return msg


def parse_image(msg):
    """Return ``(stamp_ns, (H, W, 3) uint8 BGR array)`` of a bgr8/rgb8 Image."""
    if msg.encoding not in ('bgr8', 'rgb8'):
        raise IlcValueError(f'image: encoding {msg.encoding!r} not supported (bgr8, rgb8)')
    arr = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    if arr.size != msg.height * msg.step or msg.step < msg.width * 3:
        raise IlcDimensionError(f'image: {arr.size} bytes for {msg.height} rows of {msg.step}')
    img = arr.reshape(msg.height, msg.step)[:, :msg.width * 3].reshape(msg.height, msg.width, 3)
    return stamp_ns(msg.header.stamp), img[:, :, ::-1] if msg.encoding == 'rgb8' else img


# ------------------------------------------------------------------ mono8 images, poses, markers

def mono8_image_msg(ns, frame_id, image):
    """sensor_msgs/Image (mono8) of an (H, W) uint8 array."""
    from sensor_msgs.msg import Image
    img = np.ascontiguousarray(image, dtype=np.uint8)
    if img.ndim != 2:
        raise IlcDimensionError(f'mono8 image must be 2-D (H, W); got shape {img.shape}')
    msg = Image()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), NS)
    msg.header.frame_id = frame_id
    msg.height, msg.width = img.shape
    msg.encoding = 'mono8'
    msg.step = int(img.shape[1])
    msg.data = img.tobytes()
    return msg


def parse_mono8_image(msg):
    """Return ``(stamp_ns, (H, W) uint8 array)`` of a mono8 Image (rows may be padded).

    Raises IlcValueError for another encoding and IlcDimensionError when the data does not
    hold ``height`` rows of ``step >= width`` bytes.
    """
    if msg.encoding != 'mono8':
        raise IlcValueError(f'image: encoding {msg.encoding!r} not supported (mono8 only)')
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise IlcDimensionError(f'image: empty ({w}x{h})')
    data = msg.data
    size = len(data)
    if size != h * step or step < w:
        raise IlcDimensionError(f'image: {size} bytes for {h} rows of {step} (width {w})')
    if not isinstance(data, (bytes, bytearray, memoryview, array.array)):
        data = bytes(data)
    arr = np.frombuffer(data, dtype=np.uint8)
    return stamp_ns(msg.header.stamp), arr.reshape(h, step)[:, :w]


def pose_array_msg(ns, frame_id, rotations, positions):
    """geometry_msgs/PoseArray of rotation matrices (n, 3, 3) and positions (n, 3) (m)."""
    from geometry_msgs.msg import Pose, PoseArray
    import pinocchio as pin
    msg = PoseArray()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), NS)
    msg.header.frame_id = frame_id
    for R, p in zip(rotations, positions):
        q = pin.Quaternion(np.asarray(R, dtype=float))
        q.normalize()
        pose = Pose()
        o = pose.orientation
        o.w, o.x, o.y, o.z = float(q.w), float(q.x), float(q.y), float(q.z)
        pos = pose.position
        pos.x, pos.y, pos.z = (float(v) for v in p)
        msg.poses.append(pose)
    return msg


def parse_pose_array(msg, what='pose array'):
    """Return ``(stamp_ns, R (n, 3, 3), p (n, 3))``; checks every pose is finite and unit."""
    import pinocchio as pin
    R = np.zeros((len(msg.poses), 3, 3))
    p = np.zeros((len(msg.poses), 3))
    for i, pose in enumerate(msg.poses):
        o, pos = pose.orientation, pose.position
        q = np.array([o.x, o.y, o.z, o.w], dtype=float)
        p[i] = (pos.x, pos.y, pos.z)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(p[i]))):
            raise IlcValueError(f'{what}: NaN or Inf in pose {i}')
        n = np.linalg.norm(q)
        if abs(n - 1.0) > 1e-3:
            raise IlcValueError(f'{what}: quaternion {i} has norm {n:.4g}, not 1')
        R[i] = pin.Quaternion(q / n).toRotationMatrix()
    return stamp_ns(msg.header.stamp), R, p


def marker_array_msg(ns, frame_id, namespace, markers, lifetime_ns=0):
    """visualization_msgs/MarkerArray: a DELETEALL, then one marker per entry of ``markers``.

    Each entry is a dict: ``kind`` (``points``, ``arrow`` or ``text``), ``points`` ((n, 3) m;
    an arrow's start and end), ``color`` (r, g, b, a in 0..1), ``scale`` (3 values, m, as the
    Marker type defines them) and, for text, ``text`` (placed at the first point). Ids count
    from 0 in the order given; the DELETEALL first clears the markers of the previous message.
    """
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray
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


# ----------------------------------------------------------------------- base state: Imu, Odometry

def imu_msg(ns, frame_id, orientation, angular_velocity, msg=None):
    """sensor_msgs/Imu with attitude and body rate only; no linear acceleration is measured.

    ``orientation`` is a unit quaternion (x, y, z, w), ``angular_velocity`` the body rate in
    ``frame_id`` (rad/s). Their covariances are all zero ("unknown"); the linear acceleration
    is marked absent by ``linear_acceleration_covariance[0] = -1`` (the message's convention).
    ``msg`` (an Imu built here before) is refilled instead of building a new one.
    """
    if msg is None:
        from sensor_msgs.msg import Imu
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
        from nav_msgs.msg import Odometry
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
