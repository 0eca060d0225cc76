"""jiang2002_features: OpenCV marker extraction, camera/image_raw -> camera/features.

Subscribes camera/image_raw (sensor_msgs/Image, bgr8 or rgb8). For every image it publishes
camera/features (geometry_msgs/PolygonStamped: sub-pixel centroids of the markers P1, P2, P3,
identity kept by colour and nearest previous position, same stamp and frame as the image).
When a marker cannot be found it publishes nothing for that image (never a made-up feature)
and reports the missing marker on /diagnostics (``feature_extractor`` ERROR) and in the log;
in lockstep the plant then times out and aborts the trial, which is not learned from.
ROS parameters: :data:`ilc_ros.systems.jiang2002.params.EXTRACTOR_PARAMS`.
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PolygonStamped
from rclpy.node import Node
from sensor_msgs.msg import Image

from ilc_ros.core.errors import IlcError
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.ros.node import run, use_sim_time
from ilc_ros.ros.parameters import ParameterTable
from ilc_ros.systems.jiang2002 import SYSTEM
from ilc_ros.systems.jiang2002.core.features import MarkerExtractor, require_all
from ilc_ros.systems.jiang2002.nodes.conversions import polygon_msg

ERROR = DiagnosticStatus.ERROR[0]


class Jiang2002FeaturesNode(Node):
    """Turns camera images into feature points; see the module docstring."""

    SYSTEM = SYSTEM
    ROLE = 'features'

    def __init__(self, **kwargs):
        spec = self.SYSTEM.node(self.ROLE)
        super().__init__(spec.executable, **kwargs)
        use_sim_time(self)
        self.params = ParameterTable(self, spec.table, on_change=self._make_extractor)
        self._make_extractor()
        self.done = False
        self.n_published = 0
        self.n_failed = 0
        self.last_error = None
        self.pub = self.create_publisher(PolygonStamped, 'camera/features', qos.STREAM)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', qos.PER_TRIAL)
        self.create_subscription(Image, 'camera/image_raw', self._on_image, qos.IMAGES)

    def _make_extractor(self, names=()):
        """Build the extractor from the parameters (again after a set: from the next image)."""
        p = self.params
        self.extractor = MarkerExtractor(marker_radius_px=p['marker_radius_px'],
                                         threshold=p['threshold'],
                                         min_area_ratio=p['min_area_ratio'])

    def _on_image(self, msg):
        stamp = conv.stamp_ns(msg.header.stamp)
        try:
            _, img = conv.parse_image(msg)
            pixels, found = self.extractor.extract(img)
            pixels = require_all(pixels, found)
        except IlcError as exc:
            self.n_failed += 1
            self.last_error = str(exc)
            self.get_logger().error(f'image at {stamp} ns: {exc}; no features published '
                                    f'({self.n_failed} so far; logged at most once a second)',
                                    throttle_duration_sec=1.0)
            self.pub_diag.publish(conv.diagnostic_msg(stamp, [
                (ERROR, self.get_name(), str(exc), self.SYSTEM.name, {'stamp_ns': stamp})]))
            return
        self.pub.publish(polygon_msg(stamp, msg.header.frame_id, pixels))
        self.n_published += 1


def main(args=None):
    """Console script ``jiang2002_features``."""
    return run(Jiang2002FeaturesNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
