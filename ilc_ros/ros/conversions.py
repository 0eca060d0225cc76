"""Message conversions shared by the systems: ndarrays <-> ROS messages.

Here is only what is generic or used by two or more systems: times and stamps, the trial
protocol's messages (JointState samples, the JointTrajectory reference, DiagnosticArray status
and metrics, Float64MultiArray), the camera (CameraInfo, bgr8 and mono8 Image) and the
quaternion of a rotation. A message only one system publishes or reads is converted beside that
system's nodes (``ilc_ros/systems/<name>/nodes/conversions.py``) with the helpers here.

Times cross this boundary as integer nanoseconds. Every parser raises
:class:`~ilc_ros.core.errors.IlcValueError` (or ``IlcDimensionError``) with a message that names
the problem; nothing half-parsed is returned.
"""

import array
import math

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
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


# -------------------------------------------------------------------------------------- camera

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


# -------------------------------------------------------------------------------- mono8 images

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


# ---------------------------------------------------------------------------------- rotations

def quaternion_xyzw(R):
    """Return the unit quaternion ``(x, y, z, w)`` (4,) of a rotation matrix ``R`` (3, 3)."""
    import pinocchio as pin
    q = pin.Quaternion(np.asarray(R, dtype=float))
    q.normalize()
    return np.array([q.x, q.y, q.z, q.w])


def rotation_from_xyzw(q, what='pose'):
    """Return the rotation matrix (3, 3) of a quaternion ``(x, y, z, w)`` near unit length.

    The quaternion is normalized first; IlcValueError (naming ``what``) when it is not finite
    or its norm is off 1 by more than 1e-3.
    """
    import pinocchio as pin
    q = np.asarray(q, dtype=float).reshape(4)
    if not np.all(np.isfinite(q)):
        raise IlcValueError(f'{what}: NaN or Inf in the quaternion {q.tolist()}')
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > 1e-3:
        raise IlcValueError(f'{what}: quaternion norm {n:.4g} is not 1')
    return pin.Quaternion(q / n).toRotationMatrix()     # coefficients (x, y, z, w)
