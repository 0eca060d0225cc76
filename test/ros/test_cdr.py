"""The JointState CDR codec against rclpy's own (de)serialization, and against junk bytes."""

import array
import random

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from ilc_ros.core.errors import IlcValueError
from ilc_ros.ros.cdr import JointStateDecoder, JointStateEncoder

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
