"""jiang2002_features: OpenCV marker extraction, camera/image_raw -> camera/features.

Subscribes camera/image_raw (sensor_msgs/Image, bgr8 or rgb8) once camera/features has a reader
(the controller; a lockstep plant waits for this subscription). For every image it publishes
camera/features (geometry_msgs/PolygonStamped: sub-pixel centroids of the markers P1, P2, P3,
identity kept by colour and nearest previous position, same stamp and frame as the image).
When a marker cannot be found it publishes nothing for that image (never a made-up feature)
and reports the missing marker on /diagnostics (``jiang2002_features: image`` ERROR, and a
WARN in its 1 Hz ``jiang2002_features: state``) and in the log;
in lockstep the plant then times out and aborts the trial, which is not learned from.
ROS parameters: :data:`ilc_ros.systems.jiang2002.params.EXTRACTOR_PARAMS`.
"""

from geometry_msgs.msg import PolygonStamped
from rclpy.node import Node
from sensor_msgs.msg import Image

from ilc_ros.core.errors import IlcError
from ilc_ros.ros import qos
from ilc_ros.ros.diagnostics import Diagnostics, ERROR, OK, WARN
from ilc_ros.ros.node import destroyed_on_error, LogRate, run, steady_timer, use_sim_time
from ilc_ros.ros.parameters import ParameterTable
from ilc_ros.systems.jiang2002 import SYSTEM
from ilc_ros.systems.jiang2002.core.features import MarkerExtractor, require_all
from ilc_ros.systems.jiang2002.nodes import wire


class Jiang2002FeaturesNode(Node):
    """Turns camera images into feature points; see the module docstring."""

    SYSTEM = SYSTEM
    ROLE = 'features'
    LARGE_MESSAGES = True          # the camera route's profile, as the plant (ilc_ros.ros.dds)

    @destroyed_on_error
    def __init__(self, **kwargs):
        spec = self.SYSTEM.node(self.ROLE)
        super().__init__(spec.executable, **kwargs)
        use_sim_time(self)
        self._log_rate = LogRate(1.0)   # failed images: logged at most once a second
        self.params = ParameterTable(self, spec.table, on_change=self._make_extractor)
        self._make_extractor()
        self.done = False
        self.n_published = 0
        self.n_failed = 0
        self.last_error = None
        self.pub = self.create_publisher(PolygonStamped, 'camera/features', qos.STREAM)
        self.diagnostics = Diagnostics(self, self.SYSTEM.name, self._diagnostic_state)
        # The images are read only once the features have a reader (matched, not just in the
        # graph): a lockstep plant waits for this subscription before its first trial, and a
        # frame extracted before the controller matched this publisher would be lost (its
        # trial then times out on the first sample). Until then, a timer looks.
        self._image_sub = None
        self._wait_reader = steady_timer(self, 0.02, self._subscribe_images)
        self._subscribe_images()

    def _subscribe_images(self):
        """Subscribe camera/image_raw once camera/features has a matched reader."""
        if self._image_sub is not None or self.pub.get_subscription_count() == 0:
            return
        self._wait_reader.cancel()
        # The serialized bytes (nodes/wire.py): the pixels are read in place, and no 921 KB
        # array is built per frame.
        self._image_sub = self.create_subscription(Image, 'camera/image_raw', self._on_image,
                                                   qos.IMAGES, raw=True)

    def _make_extractor(self, names=()):
        """Build the extractor from the parameters (again after a set: from the next image)."""
        p = self.params
        self.extractor = MarkerExtractor(marker_radius_px=p['marker_radius_px'],
                                         threshold=p['threshold'],
                                         min_area_ratio=p['min_area_ratio'])

    def _on_image(self, data):
        try:
            stamp, frame_id, img = wire.decode_image(data)
        except IlcError as exc:
            self._failed(None, exc)
            return
        try:
            pixels, found = self.extractor.extract(img)
            pixels = require_all(pixels, found)
        except IlcError as exc:
            self._failed(stamp, exc)
            return
        self.pub.publish(wire.polygon_bytes(stamp, frame_id, pixels))
        self.n_published += 1

    def _diagnostic_state(self):
        """Return the heartbeat's ``(level, message, values)``."""
        values = {'published': self.n_published, 'failed_images': self.n_failed}
        if self.n_failed:
            return WARN, f'{self.n_failed} images without features; last: {self.last_error}', \
                values
        return OK, f'{self.n_published} feature sets published', values

    def _failed(self, stamp, exc):
        """Report an image without features (``stamp`` None: the bytes were unreadable)."""
        self.n_failed += 1
        self.last_error = str(exc)
        where = 'image' if stamp is None else f'image at {stamp} ns'
        if self._log_rate('image'):
            self.get_logger().error(f'{where}: {exc}; no features published '
                                    f'({self.n_failed} so far; logged at most once a second)')
        self.diagnostics.report(ERROR, 'image', str(exc),
                                {'stamp_ns': stamp or 0, 'failed_images': self.n_failed},
                                stamp or 0)


def main(args=None):
    """Console script ``jiang2002_features``."""
    return run(Jiang2002FeaturesNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
