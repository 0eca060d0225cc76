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

import math
import struct

import numpy as np

from ilc_ros.core.errors import IlcValueError

ENCAPSULATION = b'\x00\x01\x00\x00'      # CDR, little endian
_ORIGIN = 4                              # alignment is relative to the byte after the header
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
MAX_NAMES = 10_000                       # more joints than any arm: refused as junk
_F8 = np.dtype('<f8')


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
        self._heads = {}               # array sizes (None: absent) -> the bytes before each
        self._packs = {}               # which arrays are given -> one struct for the message

    def __call__(self, ns, position=None, velocity=None, effort=None):
        """Return the bytes of the message stamped ``ns`` (integer ns); absent arrays are empty."""
        sec, nanosec = divmod(int(ns), 1_000_000_000)
        # Fast path: each given array a tuple of len(names) floats (the controllers' commands),
        # packed with the constant parts in one struct call (the same bytes); anything else
        # (ndarrays: tobytes is faster; other sizes, types) takes the general path below.
        if (position is None or type(position) is tuple) and (
                velocity is None or type(velocity) is tuple) and (
                effort is None or type(effort) is tuple):
            key = (position is not None, velocity is not None, effort is not None)
            pack = self._packs.get(key)
            if pack is None:
                pack = self._packs[key] = self._packer(key)
            if pack is not False:
                try:
                    return pack(sec, nanosec, position, velocity, effort)
                except struct.error:       # other sizes, values that are not numbers
                    pass
        arrays = (position, velocity, effort)
        sizes = []
        for values in arrays:
            if values is None:
                sizes.append(None)
            elif type(values) is np.ndarray and values.dtype is _F8:
                sizes.append(values.size)
            else:                     # lists, other dtypes: converted
                arrays = tuple(None if v is None else
                               np.ascontiguousarray(v, dtype='<f8').reshape(-1)
                               for v in arrays)
                sizes = [None if v is None else v.size for v in arrays]
                break
        sizes = tuple(sizes)
        heads = self._heads.get(sizes)
        if heads is None:
            heads = self._heads[sizes] = self._layout(sizes)
        parts = [ENCAPSULATION, _STAMP.pack(sec, nanosec), self._block]
        for head, values in zip(heads, arrays):
            parts.append(head)
            if values is not None:
                parts.append(values.tobytes())       # C order, whatever the strides
        return b''.join(parts)

    def _packer(self, key):
        """Return ``pack(sec, nanosec, position, velocity, effort)`` for the arrays ``key``.

        The message with every given array of ``len(names)`` values as one struct (constant
        parts as byte strings); False for the combinations without one (the general path).
        """
        n = len(self.names)
        heads = self._layout(tuple(n if given else None for given in key))
        fmt, consts, const = '<4siI', [], self._block
        for head, given in zip(heads, key):
            const += head
            if given:
                fmt += f'{len(const)}s{n}d'
                consts.append(const)
                const = b''
        fmt += f'{len(const)}s'
        consts.append(const)
        pack = struct.Struct(fmt).pack
        if key == (False, False, True):
            c0, c1 = consts
            return lambda sec, nsec, p, v, e: pack(ENCAPSULATION, sec, nsec, c0, *e, c1)
        if key == (True, True, True):
            c0, c1, c2, c3 = consts
            return lambda sec, nsec, p, v, e: pack(ENCAPSULATION, sec, nsec, c0, *p, c1, *v,
                                                   c2, *e, c3)
        if key == (True, True, False):
            c0, c1, c2 = consts
            return lambda sec, nsec, p, v, e: pack(ENCAPSULATION, sec, nsec, c0, *p, c1, *v, c2)
        return False

    def _layout(self, sizes):
        """Return the bytes before each array's values (padding, count) for these sizes."""
        offset = self._after_names
        heads = []
        for size in sizes:
            head = b'\x00' * _pad(offset, 4) + _U32.pack(size or 0)
            offset += len(head)
            if size:
                pad8 = _pad(offset, 8)
                head += b'\x00' * pad8
                offset += pad8 + 8 * size
            heads.append(head)
        return tuple(heads)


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


class JointStateReader:
    """Read the samples of one JointState stream in one pass: stamp and checked arrays.

    For a message whose joint names are exactly ``names`` (in that order) and whose frame_id,
    names and array counts repeat the previous message's (every sample of a stream does),
    ``reader(data)`` returns ``(stamp_ns, arrays)``: one read-only float64 array per name of
    ``fields`` (``position``, ``velocity``, ``effort``), each of ``len(names)`` finite values,
    as :func:`ilc_ros.ros.conversions.parse_joint_state` would return them. For any other
    message (the first of a stream, other or reordered names, other counts, a NaN or Inf, an
    undecodable one) it returns None: the caller takes the general path then
    (:class:`JointStateDecoder` and ``parse_joint_state``), which accepts what it accepts and
    words the errors. The layout of the last accepted message is what is compared against.
    With ``floats``, the fast path's arrays are tuples of Python floats (the same values) instead
    of ndarrays (the general path's stay ndarrays).
    """

    def __init__(self, names, fields=('position', 'velocity'), floats=False):
        self.names = list(names)
        self.fields = tuple(fields)
        self.floats = bool(floats)
        self._index = tuple(('position', 'velocity', 'effort').index(f) for f in self.fields)
        self._decode = JointStateDecoder()
        # Of the last accepted layout: (length, names bytes, tail struct, where the tail
        # starts, the three counts, [(first, last) value indexes in the tail], value offsets).
        self._layout = None

    def __call__(self, data):
        """Return ``(stamp_ns, arrays)`` of a sample of the stream, or None (see the class)."""
        layout = self._layout
        if layout is None or type(data) is not bytes or len(data) != layout[0] \
                or not data.startswith(layout[1], 12):
            return self._learn(data)
        length, _, tail, at, counts, spans, offsets = layout
        values = tail.unpack_from(data, at)       # the three counts and every value
        if values[counts[0]] != counts[1] or values[counts[2]] != counts[3] \
                or values[counts[4]] != counts[5]:
            return self._learn(data)
        for first, last in spans:
            # A finite sum means finite values (an overflow of huge finite ones goes to the
            # general path, which accepts them).
            if not math.isfinite(sum(values[first:last])):
                return None
        if self.floats:
            arrays = tuple([values[first:last] for first, last in spans])
            sec, nanosec = _STAMP.unpack_from(data, len(ENCAPSULATION))
            return sec * 1_000_000_000 + nanosec, arrays
        n = len(self.names)
        arrays = []
        for offset in offsets:
            arrays.append(np.frombuffer(data, dtype='<f8', count=n, offset=offset))
        sec, nanosec = _STAMP.unpack_from(data, len(ENCAPSULATION))
        return sec * 1_000_000_000 + nanosec, tuple(arrays)

    def _learn(self, data):
        """Decode a message the fast path did not take; remember its layout if it fits."""
        self._layout = None
        decode = self._decode
        try:
            view = decode(data)
        except IlcValueError:
            return None
        if view.name != self.names or decode._layout is None:
            return None
        slots = decode._layout[1]
        n = len(self.names)
        if any(slots[i][1] != n for i in self._index):
            return None
        data = bytes(data)
        # One struct over the tail (from the first count on): counts and values in one call.
        start = pos = slots[0][0]
        fmt, items, counts, spans = '<', 0, [], []
        for at, count, offset in slots:
            fmt += 'x' * (at - pos) + 'I'
            counts += [items, count]
            items += 1
            pos = at + 4
            if count:
                fmt += 'x' * (offset - pos) + f'{count}d'
                spans.append((items, items + count))
                items += count
                pos = offset + 8 * count
            else:
                spans.append((items, items))
        self._layout = (len(data), decode._names_key[1], struct.Struct(fmt), start,
                        tuple(counts), tuple(spans[i] for i in self._index),
                        tuple(slots[i][2] for i in self._index))
        return self(data)


def float_array_bytes(values):
    """std_msgs/Float64MultiArray (no layout dimensions) holding ``values``, as CDR bytes.

    The ros2_control forward-command form: ``layout.dim`` empty, ``layout.data_offset`` 0,
    ``data`` the float64 values (aligned to 8 relative to the byte after the header).
    """
    arr = np.ascontiguousarray(values, dtype='<f8').reshape(-1)
    # dim count (u32), data_offset (u32), data count (u32): 12 bytes, then 4 to align to 8.
    head = ENCAPSULATION + _U32.pack(0) + _U32.pack(0) + _U32.pack(arr.size)
    return head + (b'\x00' * 4 if arr.size else b'') + arr.tobytes()
