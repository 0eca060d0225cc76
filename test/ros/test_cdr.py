"""The JointState CDR codec against rclpy's own (de)serialization, and against junk bytes."""

import array
import random

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from ilc_ros.core.errors import IlcError, IlcValueError
from ilc_ros.ros.cdr import JointStateDecoder, JointStateEncoder, JointStateReader
from ilc_ros.ros.conversions import parse_joint_state

NAMES = ('', 'a', 'bb', 'ccc', 'dddd', 'joint1', 'wheel_x', 'ärm_jöint', 'x' * 13)


def _random_message(rng):
    msg = JointState()
    n = rng.randint(0, 5)
    msg.name = [rng.choice(NAMES) for _ in range(n)]
    msg.header.frame_id = rng.choice(NAMES)
    msg.header.stamp.sec = rng.randint(-2**31, 2**31 - 1)
    msg.header.stamp.nanosec = rng.randint(0, 999_999_999)
    for field in ('position', 'velocity', 'effort'):
        size = rng.choice((0, n, rng.randint(0, 7)))
        values = [rng.choice((rng.uniform(-1e3, 1e3), 0.0, -0.0, 1e300, float('inf'),
                              float('nan'))) for _ in range(size)]
        setattr(msg, field, array.array('d', values))
    return msg


def _same(view, msg):
    stamp = msg.header.stamp
    assert (view.header.stamp.sec, view.header.stamp.nanosec) == (stamp.sec, stamp.nanosec)
    assert view.header.frame_id == msg.header.frame_id and view.name == list(msg.name)
    for field in ('position', 'velocity', 'effort'):
        got, want = getattr(view, field), np.array(getattr(msg, field), dtype=float)
        assert got.tobytes() == want.tobytes(), field          # bit for bit, NaN included


def test_decoding_what_rclpy_serializes():
    rng = random.Random(1)
    decode = JointStateDecoder()
    for _ in range(400):
        msg = _random_message(rng)
        _same(decode(serialize_message(msg)), msg)
    # The names cache: the same names again, then others, decode right.
    msg = _random_message(rng)
    for _ in range(3):
        _same(decode(serialize_message(msg)), msg)


def test_rclpy_deserializes_what_the_encoder_writes():
    rng = random.Random(2)
    for _ in range(400):
        msg = _random_message(rng)
        encode = JointStateEncoder(msg.name, msg.header.frame_id)
        ns = rng.randint(0, 2**31 - 1) * 1_000_000_000 + msg.header.stamp.nanosec
        msg.header.stamp.sec = ns // 1_000_000_000
        fields = {f: (np.array(getattr(msg, f)) if len(getattr(msg, f)) or rng.random() < 0.5
                      else None) for f in ('position', 'velocity', 'effort')}
        data = encode(ns, **fields)
        _same(deserialize_message(data, JointState), msg)
        _same(JointStateDecoder()(data), msg)


def test_one_decoder_reads_each_message_whatever_came_before():
    # The decoder keeps the names and the arrays' layout of the last message: a stream whose
    # names, sizes and lengths repeat or change must decode as rclpy reads it, message by message.
    rng = random.Random(4)
    decode = JointStateDecoder()
    streams = [_random_message(rng) for _ in range(4)]
    for _ in range(600):
        msg = rng.choice(streams)
        msg.header.stamp.sec = rng.randint(0, 2**31 - 1)
        for field in ('position', 'velocity', 'effort'):
            if rng.random() < 0.2:
                setattr(msg, field, array.array('d', [rng.uniform(-9, 9)] * rng.choice((0, 3))))
            else:
                setattr(msg, field, array.array('d', [rng.uniform(-9, 9)
                                                      for _ in getattr(msg, field)]))
        data = serialize_message(msg)
        _same(decode(data), msg)
        if rng.random() < 0.1:          # junk in between changes nothing of what follows
            with pytest.raises(IlcValueError):
                decode(data[:len(data) // 2] if len(data) > 40 else b'\x00\x01')


def test_one_encoder_writes_each_message_whole_whatever_came_before():
    # The encoder keeps the bytes of each shape: nothing of an earlier message may remain.
    rng = random.Random(3)
    names = ['joint1', 'joint2', 'joint3']
    encode = JointStateEncoder(names)
    for _ in range(300):
        msg = JointState(name=names)
        ns = rng.randint(0, 2**40)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        fields = {}
        for f in ('position', 'velocity', 'effort'):
            size = rng.choice((0, 3, 3, 3, 1))
            fields[f] = (None if size == 0 and rng.random() < 0.5 else
                         np.array([rng.uniform(-1e3, 1e3) for _ in range(size)]))
            setattr(msg, f, array.array('d', [] if fields[f] is None else fields[f]))
        data = encode(ns, **fields)
        _same(deserialize_message(data, JointState), msg)


def test_the_encoder_converts_lists_and_other_dtypes_as_float64_arrays():
    encode = JointStateEncoder(['a', 'b'])
    want = encode(7, np.array([1.0, 2.0]), np.array([3.0, 4.0]), np.array([5.5, -6.0]))
    wide = np.array([[1.0, 9.0], [2.0, 9.0]])[:, 0]                # not contiguous
    assert encode(7, [1, 2], (3.0, 4.0), np.array([5.5, -6.0], dtype=np.float32)) == want
    assert encode(7, wide, array.array('d', [3.0, 4.0]), [5.5, -6.0]) == want
    assert encode(7, np.array([1.0, 2.0], dtype='>f8'), [3, 4], [5.5, -6]) == want


def test_the_encoders_tuple_path_writes_the_bytes_of_its_general_path():
    # Tuples of floats go through one struct per combination of arrays: the same bytes as the
    # arrays' path, whatever the values (NaN, -0.0, ints), and other sizes or types fall back.
    rng = random.Random(6)
    encode = JointStateEncoder(['joint1', 'joint2', 'joint3'])
    general = JointStateEncoder(['joint1', 'joint2', 'joint3'])
    general._packer = lambda key: False
    for _ in range(1500):
        fields = []
        for _ in range(3):
            size = rng.choice((None, 3, 3, 3, 0, 1, 4))
            fields.append(None if size is None else tuple(
                rng.choice((rng.uniform(-1e3, 1e3), float('nan'), -0.0, 7, float('inf')))
                for _ in range(size)))
        ns = rng.randint(0, 2**40)
        want = general(ns, *[None if f is None else np.array(f, dtype=float) for f in fields])
        assert encode(ns, *fields) == want == general(ns, *fields)
    with pytest.raises(ValueError):
        encode(1, effort=('a', 1.0, 2.0))              # what the general path raises


def _general(data, names, fields):
    """Return what the general path makes of the bytes: ``(stamp, arrays)``, or None."""
    try:
        with np.errstate(over='ignore'):       # its sum of huge finite values overflows
            stamp, out = parse_joint_state(JointStateDecoder()(data), names, fields)
    except IlcError:
        return None
    return stamp, tuple(out[f] for f in fields)


def test_the_reader_returns_what_the_general_path_accepts_as_it_stands_or_none():
    # A stream that mostly repeats, with every kind of change in between (other names or
    # order, other sizes, NaN and huge values, junk): the reader's answer is the general
    # path's, bit for bit, or None (then the caller takes the general path).
    rng = random.Random(5)
    names = ['joint1', 'joint2', 'joint3']
    read = JointStateReader(names)
    read_effort = JointStateReader(names, ('effort',))
    read_floats = JointStateReader(names, floats=True)
    encoders = [JointStateEncoder(names), JointStateEncoder(names, 'base'),
                JointStateEncoder(names[::-1]), JointStateEncoder(names[:2])]
    taken = 0
    for i in range(1500):
        encode = encoders[0] if rng.random() < 0.7 else rng.choice(encoders)
        n = len(encode.names)
        fields = [np.array([rng.uniform(-9, 9) for _ in range(n)]) for _ in range(3)]
        if rng.random() < 0.1:
            fields[rng.randrange(3)] = np.array([rng.uniform(-9, 9)] * rng.choice((0, 1, 4)))
        bad = fields[rng.randrange(3)]
        if rng.random() < 0.05 and bad.size:
            bad[rng.randrange(bad.size)] = rng.choice((np.nan, np.inf, 1e308))
        data = encode(rng.randint(0, 2**40), *fields)
        if rng.random() < 0.02:
            data = data[:rng.randrange(len(data))]               # junk
        floats = read_floats(data)
        for reader, wanted in ((read, ('position', 'velocity')), (read_effort, ('effort',))):
            got, general = reader(data), _general(data, names, wanted)
            if reader is read:
                assert (floats is None) == (got is None)
            if got is None:
                continue
            taken += 1
            assert general is not None and got[0] == general[0]
            assert [a.tobytes() for a in got[1]] == [a.tobytes() for a in general[1]]
            assert all(a.dtype == np.float64 and a.shape == (3,) for a in got[1])
            if reader is read:
                assert floats[0] == got[0] and all(type(a) is tuple for a in floats[1])
                assert [np.array(a).tobytes() for a in floats[1]] == \
                    [a.tobytes() for a in got[1]]
    assert taken > 1500          # the repeating stream takes the fast path


def test_the_reader_leaves_to_the_general_path_what_it_does_not_take_as_it_stands():
    names = ['a', 'b']
    read = JointStateReader(names)
    encode = JointStateEncoder(names)
    assert read(encode(1, [1.0, 2.0], [3.0, 4.0]))[0] == 1
    assert read(encode(2, [1.0, np.nan], [3.0, 4.0])) is None          # refused there
    assert read(encode(3, [1e308, 1e308], [3.0, 4.0])) is None         # accepted there
    assert _general(encode(3, [1e308, 1e308], [3.0, 4.0]), names, ('position', 'velocity'))
    assert read(JointStateEncoder(['b', 'a'])(4, [1.0, 2.0], [3.0, 4.0])) is None  # reordered
    assert read(encode(5, [1.0, 2.0], [3.0, 4.0, 5.0])) is None         # other sizes
    assert read(b'\x00\x01\x00\x00junk') is None
    assert read(bytearray(encode(6, [1.0, 2.0], [3.0, 4.0])))[0] == 6
    stamp, (q, dq) = read(encode(7, [1.0, 2.0], [3.0, 4.0]))
    assert stamp == 7 and q.tolist() == [1.0, 2.0] and dq.tolist() == [3.0, 4.0]


def test_junk_bytes_raise_a_clear_error_and_nothing_else():
    rng = random.Random(3)
    decode = JointStateDecoder()
    good = JointStateEncoder(['joint1', 'joint2', 'joint3'])(5, [1.0, 2.0, 3.0], [4.0] * 3)
    for cut in range(len(good)):                       # every truncation
        with pytest.raises(IlcValueError):
            JointStateDecoder()(good[:cut])
        with pytest.raises(IlcValueError):
            decode(good[:cut])                         # also with the names cached
    for _ in range(3000):                              # random corruption: error or a message
        data = bytearray(good)
        for _ in range(rng.randint(1, 6)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        try:
            view = JointStateDecoder()(bytes(data))
        except IlcValueError:
            continue
        assert len(view.name) <= 10_000
    with pytest.raises(IlcValueError, match='encapsulation'):
        decode(b'\x00\x00\x00\x00' + good[4:])         # big-endian CDR
    with pytest.raises(IlcValueError, match='bytes expected'):
        decode('not bytes')
    huge = bytearray(good)
    huge[20:24] = (2**31).to_bytes(4, 'little')       # a names count far beyond the data
    with pytest.raises(IlcValueError):
        JointStateDecoder()(bytes(huge))
    huge[20:24] = (3).to_bytes(4, 'little')
    huge[24:28] = (2**20).to_bytes(4, 'little')       # a string longer than the data
    with pytest.raises(IlcValueError, match='end inside name'):
        JointStateDecoder()(bytes(huge))


def test_clock_bytes_are_what_rclpy_reads():
    from rosgraph_msgs.msg import Clock
    from ilc_ros.ros.cdr import clock_bytes
    for ns in (0, 1, 999_999_999, 1_000_000_000, 6_005_000_000, (2**31 - 1) * 10**9 + 7):
        msg = deserialize_message(clock_bytes(ns), Clock)
        assert msg.clock.sec * 10**9 + msg.clock.nanosec == ns


@pytest.mark.parametrize('values', [[], [1.5], [0.1, -2.0, 3e300, 4.0, 5.0, 6.0, 7.0]])
def test_float_array_bytes_decode_as_rclpy_reads_them(values):
    """Float64MultiArray bytes: what rclpy deserializes, and rclpy's own bytes (prefix)."""
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float64MultiArray
    from ilc_ros.ros.cdr import float_array_bytes
    data = float_array_bytes(values)
    msg = deserialize_message(data, Float64MultiArray)
    assert list(msg.data) == values and not msg.layout.dim and msg.layout.data_offset == 0
    theirs = serialize_message(Float64MultiArray(data=values))
    # Equal but for the 4 alignment bytes before the doubles (rclpy leaves them uninitialised).
    pad = slice(16, 20) if values else slice(16, 16)
    mask = lambda b: b[:pad.start] + b[pad.stop:len(data)]  # noqa: E731
    assert mask(theirs) == mask(data)
