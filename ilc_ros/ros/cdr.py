"""sensor_msgs/JointState as CDR bytes: the per-sample hot path without message objects.

rclpy converts every received message into Python objects and every published one back (about
20 us of a JointState's 40 us per hop on these machines). The per-sample topics of the
joint-space systems skip that: their subscriptions take the serialized bytes
(``raw=True``) and :func:`decode_joint_state` reads them into a :class:`JointStateView` (numpy
arrays over the bytes), and their publishers publish the bytes :class:`JointStateEncoder`
writes. Everything else (validation, routing) is unchanged: the view has the attributes of a
JointState that :func:`ilc_ros.ros.conversions.parse_joint_state` reads.

The format is plain CDR (XCDR1, little endian) as Fast DDS writes it for ROS 2: a 4-byte
encapsulation header ``00 01 00 00``; then, aligned to their size relative to the byte after
that header, ``header.stamp`` (int32 sec, uint32 nanosec), ``header.frame_id`` (uint32 length
including the NUL, bytes, NUL), ``name`` (uint32 count, then each string like frame_id), and
``position``, ``velocity``, ``effort`` (uint32 count, then float64 values aligned to 8 when
there are any). The tests check both directions against rclpy's own (de)serialization, for
many shapes of message. Bytes beyond the message are ignored (rclpy's buffers carry some).
"""

import struct

import numpy as np

from ilc_ros.core.errors import IlcValueError

ENCAPSULATION = b'\x00\x01\x00\x00'      # CDR, little endian
_ORIGIN = 4                              # alignment is relative to the byte after the header
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
MAX_NAMES = 10_000                       # more joints than any arm: refused as junk


class _Stamp:
    __slots__ = ('sec', 'nanosec')

    def __init__(self, sec, nanosec):
        self.sec, self.nanosec = sec, nanosec


class _Header:
    __slots__ = ('stamp', 'frame_id')

    def __init__(self, stamp, frame_id):
        self.stamp, self.frame_id = stamp, frame_id


class JointStateView:
    """A decoded JointState, with the attributes of the message that parsers read.

    ``header.stamp.sec/.nanosec``, ``header.frame_id``, ``name`` (list of str), ``position``,
    ``velocity``, ``effort`` (read-only float64 ndarrays).
    """

    __slots__ = ('header', 'name', 'position', 'velocity', 'effort')

    def __init__(self, header, name, position, velocity, effort):
        self.header, self.name = header, name
        self.position, self.velocity, self.effort = position, velocity, effort


def _pad(offset, size):
    """Bytes of padding before an item of ``size`` at absolute ``offset``."""
    return (-(offset - _ORIGIN)) % size


def _string_bytes(text, offset):
    """CDR of one string starting at absolute ``offset`` (4-aligned): (bytes, new offset)."""
    raw = text.encode('utf-8') + b'\x00'
    out = b'\x00' * _pad(offset, 4) + _U32.pack(len(raw)) + raw
    return out, offset + len(out)


class JointStateEncoder:
    """Write JointStates with a fixed frame_id and joint names as CDR bytes.

    Parameters
    ----------
    names : sequence of str
        The joint names, in the order of the arrays given to :meth:`__call__`.
    frame_id : str
    """

    def __init__(self, names, frame_id=''):
        self.names = list(names)
        offset = len(ENCAPSULATION) + _STAMP.size
        block, offset = _string_bytes(frame_id, offset)
        block += b'\x00' * _pad(offset, 4) + _U32.pack(len(self.names))
        offset = len(ENCAPSULATION) + _STAMP.size + len(block)
        for name in self.names:
            part, offset = _string_bytes(name, offset)
            block += part
        self._block = block
        self._after_names = offset

    def __call__(self, ns, position=None, velocity=None, effort=None):
        """Return the bytes of the message stamped ``ns`` (integer ns); absent arrays are empty."""
        sec, nanosec = divmod(int(ns), 1_000_000_000)
        parts = [ENCAPSULATION, _STAMP.pack(sec, nanosec), self._block]
        offset = self._after_names
        for values in (position, velocity, effort):
            pad = _pad(offset, 4)
            if values is None:
                parts.append(b'\x00' * pad + b'\x00\x00\x00\x00')
                offset += pad + 4
                continue
            arr = np.ascontiguousarray(values, dtype='<f8').reshape(-1)
            head = b'\x00' * pad + _U32.pack(arr.size)
            offset += len(head)
            if arr.size:
                pad8 = _pad(offset, 8)
                head += b'\x00' * pad8
                offset += pad8 + 8 * arr.size
            parts.append(head)
            parts.append(arr.tobytes())
        return b''.join(parts)


def clock_bytes(ns):
    """rosgraph_msgs/Clock at ``ns`` (integer ns) as CDR bytes."""
    return ENCAPSULATION + _STAMP.pack(*divmod(int(ns), 1_000_000_000))


def restamp(data, ns):
    """Return the CDR bytes of a message that starts with a std_msgs/Header, stamped ``ns``.

    The header's stamp is the first member of such a message (bytes 4 to 12, after the
    encapsulation): everything else is kept byte for byte.
    """
    if data[:2] != ENCAPSULATION[:2] or len(data) < len(ENCAPSULATION) + _STAMP.size:
        raise IlcValueError('restamp needs little-endian CDR bytes of a message with a header')
    return b''.join((data[:4], _STAMP.pack(*divmod(int(ns), 1_000_000_000)), data[12:]))


def stamp_of(data):
    """Return the header stamp (integer ns) of CDR bytes of a message that starts with one."""
    if data[:2] != ENCAPSULATION[:2] or len(data) < len(ENCAPSULATION) + _STAMP.size:
        raise IlcValueError('stamp_of needs little-endian CDR bytes of a message with a header')
    sec, nanosec = _STAMP.unpack_from(data, len(ENCAPSULATION))
    return sec * 1_000_000_000 + nanosec


class CdrReader:
    """Read the fields of one message's CDR bytes in order, checking every length.

    ``what`` names the message in the errors (IlcValueError, one line). Positions start after
    the encapsulation header; the caller has checked it. Shared by the JointState decoder and
    jiang2002's per-sample messages (:mod:`ilc_ros.systems.jiang2002.nodes.wire`).
    """

    __slots__ = ('data', 'pos', 'end', 'what')

    def __init__(self, data, what='JointState'):
        self.data, self.pos, self.end, self.what = data, len(ENCAPSULATION), len(data), what

    def need(self, n, field):
        if n < 0 or self.pos + n > self.end:
            raise IlcValueError(f'{self.what} bytes end inside {field} ({self.end} bytes)')

    def align(self, size):
        self.pos += _pad(self.pos, size)

    def u32(self, field):
        self.pos += _pad(self.pos, 4)
        self.need(4, field)
        (value,) = _U32.unpack_from(self.data, self.pos)
        self.pos += 4
        return value

    def stamp_ns(self):
        """Read a ``builtin_interfaces/Time`` as integer ns (the header's first field)."""
        self.need(_STAMP.size, 'header.stamp')
        sec, nanosec = _STAMP.unpack_from(self.data, self.pos)
        self.pos += _STAMP.size
        return sec * 1_000_000_000 + nanosec

    def string(self, field):
        length = self.u32(field)
        if length == 0:
            raise IlcValueError(f'{self.what} bytes: {field} has length 0 (no NUL)')
        self.need(length, field)
        raw = bytes(self.data[self.pos:self.pos + length])
        self.pos += length
        if raw[-1:] != b'\x00' or b'\x00' in raw[:-1]:
            raise IlcValueError(f'{self.what} bytes: {field} is not a NUL-terminated string')
        try:
            return raw[:-1].decode('utf-8')
        except UnicodeDecodeError:
            raise IlcValueError(f'{self.what} bytes: {field} is not UTF-8') from None

    def doubles(self, field, count=None):
        """Read float64 values: a sequence (its count first) or, given ``count``, an array."""
        if count is None:
            count = self.u32(field)
        if count == 0:
            return _EMPTY
        self.pos += _pad(self.pos, 8)
        self.need(8 * count, field)
        arr = np.frombuffer(self.data, dtype='<f8', count=count, offset=self.pos)
        self.pos += 8 * count
        return arr


_EMPTY = np.zeros(0)
_EMPTY.setflags(write=False)


class JointStateDecoder:
    """Read JointState bytes into :class:`JointStateView`; malformed bytes raise IlcValueError.

    The frame_id and names of the last message are remembered: while they repeat (every sample
    of a stream does) they are compared as bytes instead of decoded again; so is the layout of
    the arrays: while the length and the three counts repeat, the values are read where they
    were (the counts are checked in every message).
    """

    def __init__(self):
        self._names_key = None
        self._names = None
        self._layout = None            # (length, ((count offset, count, values offset), x3))

    def __call__(self, data):
        """Decode one message (``bytes``)."""
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise IlcValueError(f'JointState bytes expected; got {type(data).__name__}')
        data = bytes(data)
        if len(data) < len(ENCAPSULATION) + _STAMP.size:
            raise IlcValueError(f'JointState bytes too short ({len(data)} bytes)')
        if data[:2] != ENCAPSULATION[:2]:
            raise IlcValueError(f'JointState bytes: unsupported encapsulation {data[:4].hex()} '
                                '(little-endian CDR expected)')
        sec, nanosec = _STAMP.unpack_from(data, len(ENCAPSULATION))
        r = CdrReader(data)
        r.pos += _STAMP.size
        start = r.pos
        key = self._names_key
        if key is not None and data.startswith(key[1], start):
            layout = self._layout
            if layout is not None and layout[0] == len(data):
                arrays = []
                for at, count, offset in layout[1]:
                    if _U32.unpack_from(data, at)[0] != count:
                        break
                    arrays.append(_EMPTY if count == 0 else
                                  np.frombuffer(data, dtype='<f8', count=count, offset=offset))
                else:
                    return JointStateView(_Header(_Stamp(sec, nanosec), key[0]),
                                          list(self._names), *arrays)
            r.pos = start + len(key[1])
            frame_id, names = key[0], list(self._names)
        else:
            frame_id = r.string('header.frame_id')
            count = r.u32('name')
            if count > MAX_NAMES:
                raise IlcValueError(f'JointState bytes: {count} joint names (junk)')
            names = [r.string(f'name[{i}]') for i in range(count)]
            self._names_key = (frame_id, data[start:r.pos])
            self._names = tuple(names)
        self._layout = None
        slots = []
        arrays = []
        for what in ('position', 'velocity', 'effort'):
            at = r.pos + _pad(r.pos, 4)
            arrays.append(r.doubles(what))
            slots.append((at, len(arrays[-1]), r.pos - 8 * len(arrays[-1])))
        self._layout = (len(data), tuple(slots))
        position, velocity, effort = arrays
        return JointStateView(_Header(_Stamp(sec, nanosec), frame_id), names, position,
                              velocity, effort)


def float_array_bytes(values):
    """std_msgs/Float64MultiArray (no layout dimensions) holding ``values``, as CDR bytes.

    The ros2_control forward-command form: ``layout.dim`` empty, ``layout.data_offset`` 0,
    ``data`` the float64 values (aligned to 8 relative to the byte after the header).
    """
    arr = np.ascontiguousarray(values, dtype='<f8').reshape(-1)
    # dim count (u32), data_offset (u32), data count (u32): 12 bytes, then 4 to align to 8.
    head = ENCAPSULATION + _U32.pack(0) + _U32.pack(0) + _U32.pack(arr.size)
    return head + (b'\x00' * 4 if arr.size else b'') + arr.tobytes()
