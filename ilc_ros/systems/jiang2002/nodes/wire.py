"""jiang2002's per-sample messages as CDR bytes: features, tool pose, twist and camera images.

The visual loop's hot path without message objects, as :mod:`ilc_ros.ros.cdr` does for the
joint-space systems: the subscriptions take the serialized bytes (``raw=True``) and the
publishers publish bytes. For an image that saves the most: rclpy builds a 921 KB ``array``
for ``data`` on every receive (about 3 ms here) and serializes one on every publish, where
:func:`decode_image` returns a numpy view over the received bytes and :func:`image_bytes`
writes the header before the pixels. Validation is that of the message parsers of
:mod:`~ilc_ros.systems.jiang2002.nodes.conversions` (the same errors, one line each).

Plain CDR (XCDR1, little endian) as Fast DDS writes it for ROS 2: a 4-byte encapsulation
header, then the fields aligned to their size relative to the byte after that header;
``std_msgs/Header`` is the stamp (int32 sec, uint32 nanosec) and ``frame_id`` (uint32 length
with the NUL, bytes, NUL). The tests check every message both ways against rclpy's own
serialization. Bytes beyond a message are ignored.
"""

import math
import struct

import numpy as np

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.ros.cdr import _Header, _pad, _STAMP, _Stamp, _U32, CdrReader, ENCAPSULATION
from ilc_ros.ros.conversions import quaternion_xyzw

NS = 1_000_000_000


def _header(ns, frame_id):
    """Return the encapsulation, stamp and frame_id bytes and the offset after them."""
    raw = frame_id.encode('utf-8') + b'\x00'
    sec, nanosec = divmod(int(ns), NS)
    out = ENCAPSULATION + _STAMP.pack(sec, nanosec) + _U32.pack(len(raw)) + raw
    return out, len(out)


def _reader(data, what):
    """Return a :class:`~ilc_ros.ros.cdr.CdrReader` over ``data``, checked to be CDR bytes."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise IlcValueError(f'{what}: bytes expected; got {type(data).__name__}')
    if len(data) < len(ENCAPSULATION) + _STAMP.size + 4 or data[:2] != ENCAPSULATION[:2]:
        raise IlcValueError(f'{what}: not a little-endian CDR message ({len(data)} bytes)')
    return CdrReader(data, what)


# ---------------------------------------------------------------- geometry_msgs/PolygonStamped

def polygon_bytes(ns, frame_id, pixels):
    """Return the CDR bytes of a PolygonStamped of feature points (pixel u, v in x, y)."""
    px = np.asarray(pixels, dtype=float).reshape(-1, 2)
    head, offset = _header(ns, frame_id)
    pts = np.zeros((len(px), 3), dtype='<f4')
    pts[:, :2] = px
    return b''.join((head, b'\x00' * _pad(offset, 4), _U32.pack(len(px)), pts.tobytes()))


def decode_polygon(data, n_points=3, what='features'):
    """Return ``(stamp_ns, pixels (n, 2) float64)`` of PolygonStamped bytes.

    Checks the count and finiteness, as :func:`.conversions.parse_polygon` does.
    """
    r = _reader(data, what)
    stamp = r.stamp_ns()
    r.string('header.frame_id')
    count = r.u32('polygon.points')
    if count != n_points:
        raise IlcDimensionError(f'{what}: {count} points, expected {n_points} (P1, P2, P3)')
    r.need(12 * count, 'polygon.points')
    pts = np.frombuffer(data, dtype='<f4', count=3 * count, offset=r.pos).reshape(count, 3)
    px = pts[:, :2].astype(float)
    if not np.all(np.isfinite(px)):
        raise IlcValueError(f'{what}: a point is NaN or Inf: {px.tolist()}')
    return stamp, px


# ----------------------------------------------------------- geometry_msgs/Pose, TwistStamped

def _doubles_bytes(ns, frame_id, values):
    head, offset = _header(ns, frame_id)
    return head + b'\x00' * _pad(offset, 8) + np.asarray(values, dtype='<f8').tobytes()


def pose_bytes(ns, frame_id, R, p):
    """Return the CDR bytes of a PoseStamped from a rotation matrix and a position (m)."""
    return _doubles_bytes(ns, frame_id, np.concatenate([np.asarray(p, dtype=float).reshape(3),
                                                        quaternion_xyzw(R)]))


def decode_pose(data, what='tool pose'):
    """Return ``(stamp_ns, R (3, 3), p (3,))`` of PoseStamped bytes; checks finite, unit."""
    r = _reader(data, what)
    stamp = r.stamp_ns()
    r.string('header.frame_id')
    v = r.doubles('pose', 7)
    if not np.isfinite(v).all():
        raise IlcValueError(f'{what}: NaN or Inf in the pose')
    return stamp, _rotation(v[3:], what), v[:3].copy()


_PIN = []


def _rotation(q, what):
    """:func:`~ilc_ros.ros.conversions.rotation_from_xyzw` of a finite quaternion (4,).

    The same checks and arithmetic (norm off 1 by more than 1e-3 refused; normalized, then
    pinocchio's matrix), with fewer calls per sample.
    """
    if not _PIN:
        import pinocchio
        _PIN.append(pinocchio.Quaternion)
    n = math.sqrt(q.dot(q))             # np.linalg.norm's own sum
    if abs(n - 1.0) > 1e-3:
        raise IlcValueError(f'{what}: quaternion norm {n:.4g} is not 1')
    return _PIN[0](q / n).toRotationMatrix()


def twist_bytes(ns, frame_id, twist):
    """Return the CDR bytes of a TwistStamped [V, omega] (m/s, rad/s) in ``frame_id``."""
    return _doubles_bytes(ns, frame_id, np.asarray(twist, dtype=float).reshape(6))


def decode_twist(data, frame_id, what='twist'):
    """Return ``(stamp_ns, twist (6,))`` of TwistStamped bytes; frame and values checked."""
    view = decode_twist_view(data, what)
    stamp = view.header.stamp
    return stamp.sec * NS + stamp.nanosec, check_twist(view, frame_id, what)


class TwistView:
    """A decoded TwistStamped, not yet checked (frame, finiteness): :func:`check_twist`.

    ``header.stamp.sec/.nanosec``, ``header.frame_id`` and ``values`` (6,) float64,
    [V, omega]: what the plant's command parser reads (the trial machinery the stamp).
    """

    __slots__ = ('header', 'values')

    def __init__(self, header, values):
        self.header, self.values = header, values


def decode_twist_view(data, what='twist'):
    """Return a :class:`TwistView` of TwistStamped bytes (IlcValueError: not readable)."""
    r = _reader(data, what)
    sec, nanosec = _STAMP.unpack_from(data, r.pos)
    r.pos += _STAMP.size
    frame = r.string('header.frame_id')
    return TwistView(_Header(_Stamp(sec, nanosec), frame), r.doubles('twist', 6).copy())


def check_twist(view, frame_id, what='twist'):
    """Return the twist (6,) of a :class:`TwistView`: its frame must be ``frame_id``.

    The values must be finite; the checks and errors of :func:`.conversions.parse_twist`.
    """
    if view.header.frame_id != frame_id:
        raise IlcValueError(f'{what}: frame_id {view.header.frame_id!r}, expected {frame_id!r}')
    t = view.values
    if not np.isfinite(t).all():
        raise IlcValueError(f'{what}: NaN or Inf: {t.tolist()}')
    return t


# ---------------------------------------------------------------------------- sensor_msgs/Image

_BGR8 = b'\x05\x00\x00\x00bgr8\x00'


def image_bytes(ns, frame_id, image_bgr):
    """Return the CDR bytes of a sensor_msgs/Image (bgr8) of an (H, W, 3) uint8 array."""
    img = np.ascontiguousarray(image_bgr, dtype=np.uint8)
    if img.ndim != 3 or img.shape[2] != 3:
        raise IlcDimensionError(f'bgr8 image must be (H, W, 3); got shape {img.shape}')
    h, w = img.shape[:2]
    head, offset = _header(ns, frame_id)
    head += b'\x00' * _pad(offset, 4) + struct.pack('<II', h, w) + _BGR8
    # is_bigendian (uint8) 0, then step (uint32, aligned) and data (uint32 count, bytes).
    head += b'\x00' + b'\x00' * _pad(len(head) + 1, 4) + struct.pack('<II', 3 * w, img.nbytes)
    return head + img.data


def decode_image(data, what='image'):
    """Return ``(stamp_ns, frame_id, (H, W, 3) uint8 BGR array)`` of bgr8/rgb8 Image bytes.

    The array is a read-only view over ``data`` (rows of ``step`` bytes, padding dropped).
    """
    r = _reader(data, what)
    stamp = r.stamp_ns()
    frame_id = r.string('header.frame_id')
    height, width = r.u32('height'), r.u32('width')
    encoding = r.string('encoding')
    if encoding not in ('bgr8', 'rgb8'):
        raise IlcValueError(f'{what}: encoding {encoding!r} not supported (bgr8, rgb8)')
    r.need(1, 'is_bigendian')
    r.pos += 1
    step = r.u32('step')
    size = r.u32('data')
    if size != height * step or step < width * 3:
        raise IlcDimensionError(f'{what}: {size} bytes for {height} rows of {step}')
    r.need(size, 'data')
    arr = np.frombuffer(data, dtype=np.uint8, count=size, offset=r.pos)
    img = arr.reshape(height, step)[:, :width * 3].reshape(height, width, 3)
    return stamp, frame_id, img[:, :, ::-1] if encoding == 'rgb8' else img
