"""jiang2002's CDR bytes (nodes/wire.py) against rclpy's own serialization, both ways."""

from geometry_msgs.msg import PolygonStamped, PoseStamped, TwistStamped
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import Image

from ilc_ros.core.errors import IlcError
from ilc_ros.ros import conversions as conv
from ilc_ros.systems.jiang2002.nodes import conversions as c
from ilc_ros.systems.jiang2002.nodes import wire

FRAMES = ['', 'c', 'cam', 'camera', 'camera_optical', 'kamera_ä']


@pytest.mark.parametrize('frame', FRAMES)
def test_messages_match_rclpy_both_ways(frame):
    rng = np.random.default_rng(len(frame))
    for _ in range(8):
        ns = int(rng.integers(0, 10**13))
        px = rng.normal(size=(3, 2)) * 300
        m = c.polygon_msg(ns, frame, px)
        # Messages, not rclpy's bytes: its serializer leaves the alignment padding after the
        # frame_id uninitialised (bytes that differ from call to call).
        assert deserialize_message(wire.polygon_bytes(ns, frame, px), PolygonStamped) == \
            deserialize_message(serialize_message(m), PolygonStamped)      # float32 points
        got = wire.decode_polygon(serialize_message(m))
        want = c.parse_polygon(deserialize_message(serialize_message(m), PolygonStamped))
        assert got[0] == want[0] and np.array_equal(got[1], want[1])
        R = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
        p = rng.normal(size=3)
        m = c.pose_msg(ns, frame, R, p)
        assert deserialize_message(wire.pose_bytes(ns, frame, R, p), PoseStamped) == m
        got, want = wire.decode_pose(serialize_message(m)), c.parse_pose(m)
        assert got[0] == want[0] and np.array_equal(got[1], want[1]) \
            and np.array_equal(got[2], want[2])
        t = rng.normal(size=6)
        m = c.twist_msg(ns, frame, t)
        assert deserialize_message(wire.twist_bytes(ns, frame, t), TwistStamped) == m
        got = wire.decode_twist(serialize_message(m), frame)
        assert got[0] == ns and np.array_equal(got[1], t)
        view = wire.decode_twist_view(serialize_message(m))     # the plant's command path
        assert conv.stamp_ns(view.header.stamp) == ns and view.header.frame_id == frame
        assert np.array_equal(wire.check_twist(view, frame), c.parse_twist(m, frame)[1])
    for h, w in [(1, 1), (2, 3), (5, 7), (480, 640)]:
        img = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
        m = conv.image_msg(ns, frame, img)
        assert deserialize_message(wire.image_bytes(ns, frame, img), Image) == m
        stamp, got_frame, got = wire.decode_image(serialize_message(m))
        assert stamp == ns and got_frame == frame and np.array_equal(got, img)
        m.encoding = 'rgb8'
        assert np.array_equal(wire.decode_image(serialize_message(m))[2], img[:, :, ::-1])


def test_padded_rows_and_bad_images_are_clear():
    img = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    m = conv.image_msg(7, 'cam', img)
    m.step = 16                                    # one pad byte per row
    m.data = np.pad(img.reshape(4, 15), ((0, 0), (0, 1))).tobytes()
    assert np.array_equal(wire.decode_image(serialize_message(m))[2], img)
    m.encoding = 'mono8'
    with pytest.raises(IlcError, match="encoding 'mono8' not supported"):
        wire.decode_image(serialize_message(m))
    m = conv.image_msg(7, 'cam', img)
    m.step = 14
    with pytest.raises(IlcError, match='60 bytes for 4 rows of 14'):
        wire.decode_image(serialize_message(m))


def test_bad_features_and_twists_are_refused_like_the_parsers():
    m = c.polygon_msg(1, 'cam', [[1, 2], [3, 4]])
    with pytest.raises(IlcError, match='2 points, expected 3'):
        wire.decode_polygon(serialize_message(m))
    m = c.polygon_msg(1, 'cam', [[1, 2], [3, np.nan], [5, 6]])
    with pytest.raises(IlcError, match='NaN or Inf'):
        wire.decode_polygon(serialize_message(m))
    with pytest.raises(IlcError, match="frame_id 'cam', expected 'world'"):
        wire.decode_twist(wire.twist_bytes(1, 'cam', np.zeros(6)), 'world')
    with pytest.raises(IlcError, match='NaN or Inf'):
        wire.decode_twist(wire.twist_bytes(1, 'cam', [0, 0, np.inf, 0, 0, 0]), 'cam')
    for frame, twist in (('world', np.zeros(6)), ('cam', [0, 0, np.inf, 0, 0, 0])):
        m = c.twist_msg(1, 'cam', twist)      # the plant's parser: the same errors as before
        with pytest.raises(IlcError) as want:
            c.parse_twist(m, frame, 'twist command')
        with pytest.raises(IlcError) as got:
            wire.check_twist(wire.decode_twist_view(serialize_message(m)), frame,
                             'twist command')
        assert str(got.value) == str(want.value)
    with pytest.raises(IlcError, match='NaN or Inf'):
        wire.decode_pose(wire.pose_bytes(1, 'cam', np.eye(3), [0, np.nan, 1]))


def test_every_truncation_and_corruption_is_a_clear_error():
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, size=(3, 4, 3), dtype=np.uint8)
    cases = [(wire.polygon_bytes(5, 'cam', rng.normal(size=(3, 2))), wire.decode_polygon),
             (wire.pose_bytes(5, 'cam', np.eye(3), [0, 0, 1]), wire.decode_pose),
             (wire.twist_bytes(5, 'cam', np.ones(6)), lambda d: wire.decode_twist(d, 'cam')),
             (wire.image_bytes(5, 'cam', img), wire.decode_image)]
    for data, decode in cases:
        decode(data)
        for n in range(len(data)):
            with pytest.raises(IlcError):
                decode(data[:n])
        for _ in range(300):
            bad = bytearray(data)
            for i in rng.integers(0, len(bad), size=int(rng.integers(1, 4))):
                bad[i] = int(rng.integers(0, 256))
            try:
                with np.errstate(all='ignore'):
                    decode(bytes(bad))
            except IlcError:
                pass
    with pytest.raises(IlcError, match='bytes expected'):
        wire.decode_pose('not bytes')
