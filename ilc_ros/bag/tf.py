"""tf2_msgs/msg/TFMessage as CDR bytes, without tf2_msgs or rclpy (what the recorder writes).

The bags hold ``/tf`` and ``/tf_static`` so a viewer (Foxglove's 3D panel) shows the arm move;
tf2_msgs is not installable from PyPI, so the message is encoded here, and its definition text
comes from :mod:`ilc_ros.bag.definitions` (built in when no ``.msg`` file is found).
"""

import struct

TF_TYPE = 'tf2_msgs/msg/TFMessage'
ENCAPSULATION = b'\x00\x01\x00\x00'       # CDR, little endian
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
_POSE = struct.Struct('<7d')


def _string(out, text):
    """Append a CDR string (aligned to 4: u32 length with the NUL, bytes, NUL)."""
    raw = text.encode('utf-8') + b'\x00'
    _align(out, 4)
    out += _U32.pack(len(raw))
    out += raw


def _align(out, n):
    pad = -(len(out) - len(ENCAPSULATION)) % n
    if pad:
        out += b'\x00' * pad


def tf_message_bytes(stamp_ns, transforms):
    """Return the CDR bytes of a TFMessage of ``transforms``, every one stamped ``stamp_ns``.

    Parameters
    ----------
    stamp_ns : int
        Header stamp of every transform (ns).
    transforms : iterable
        Items with ``parent``, ``child``, ``translation`` (x, y, z; m) and ``rotation``
        (x, y, z, w) (:class:`ilc_ros.core.tf.Transform`).

    Returns
    -------
    bytes
    """
    items = list(transforms)
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    out = bytearray(ENCAPSULATION)
    out += _U32.pack(len(items))
    for t in items:
        _align(out, 4)
        out += _STAMP.pack(sec, nanosec)
        _string(out, t.parent)
        _string(out, t.child)
        _align(out, 8)
        out += _POSE.pack(*t.translation, *t.rotation)
    return bytes(out)
