"""jiang2002_plant: the tool frame holding the cube, seen by a static camera (Jiang-Unbehauen).

The trial protocol is the shared one (:class:`~ilc_ros.ros.trial_plant.TrialPlantNode`).

Publishes (names relative to the node's namespace)
    /clock; ilc/reference (trajectory_msgs/JointTrajectory, names p1_u .. p3_v, positions in
        pixels: the taught image trajectories), ilc/trial_status.
    camera/camera_info (sensor_msgs/CameraInfo, transient local).
    camera/features (geometry_msgs/PolygonStamped): pixel u, v of P1, P2, P3 in x, y
        (if publish_features; else run jiang2002_features on the images).
    tool_pose (geometry_msgs/PoseStamped): the tool frame in the camera frame.
    camera/image_raw (sensor_msgs/Image, bgr8), if publish_image.
    joint_states (joint1..joint6 positions), if carrier is puma560: the tool is then carried by
        the 6-DOF PUMA 560 (resolved rate with the frame Jacobian, joint limits).
Subscribes
    servo_node/delta_twist_cmds (geometry_msgs/TwistStamped, frame_id = camera_frame): the
        twist [V, omega] of the tool frame, held over the servo period; a twist with NaN/Inf or
        another frame, stamped for the awaited sample, aborts the trial.
A feature point leaving the image aborts the trial (never a made-up feature).
ROS parameters
    :data:`ilc_ros.systems.jiang2002.params.PLANT_PARAMS` (config/jiang2002.yaml).
"""

import cv2
from geometry_msgs.msg import PolygonStamped, PoseStamped
import numpy as np
from sensor_msgs.msg import CameraInfo, Image, JointState

from ilc_ros.core.errors import IlcError, IlcValueError
from ilc_ros.core.models.camera import PinholeCamera
from ilc_ros.core.scenes.cube import teacher_pose
from ilc_ros.core.trajectory import Reference
from ilc_ros.ros import cdr
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.ros.node import run
from ilc_ros.ros.trial_plant import TrialPlantNode
from ilc_ros.systems.jiang2002 import SYSTEM
from ilc_ros.systems.jiang2002.core.batch import (demonstration_from_bag, record_demonstration,
                                                  trial_offset)
from ilc_ros.systems.jiang2002.core.tool_plant import ToolPlant
from ilc_ros.systems.jiang2002.nodes import wire
from ilc_ros.systems.jiang2002.params import FEATURE_NAMES


class Jiang2002PlantNode(TrialPlantNode):
    """The camera + tool plant; see the module docstring."""

    SYSTEM = SYSTEM

    def start_topic(self):
        """Return the topic whose subscribers must be there before the first trial."""
        return 'camera/features' if self.params['publish_features'] else 'camera/image_raw'

    def start_ready(self):
        """Images route: wait for an extractor's camera/features and its reader in the graph.

        Without it the first trial's first frame can find no way yet from the extractor to
        the controller, and the trial times out on its first sample.
        """
        if self.config['publish_features']:
            return True
        topic = self.resolve_topic_name('camera/features')
        me = (self.get_name(), self.get_namespace())
        extractors = [i for i in self.get_publishers_info_by_topic(topic)
                      if (i.node_name, i.node_namespace) != me]
        return bool(extractors) and self.count_subscribers(topic) >= 1

    def create_publishers(self):
        """Create the camera, feature, pose and image publishers."""
        self.frame = self.params['camera_frame']
        self.pub_info = self.create_publisher(CameraInfo, 'camera/camera_info', qos.LATCHED)
        self.pub_features = self.create_publisher(PolygonStamped, 'camera/features', qos.STREAM)
        self.pub_pose = self.create_publisher(PoseStamped, 'tool_pose', qos.STREAM)
        self.pub_image = self.create_publisher(Image, 'camera/image_raw', qos.IMAGES)
        self.pub_joints = None
        if self.params['carrier'] == 'puma560':
            from ilc_ros.systems.jiang2002.core.carrier import NAMES_6
            self.pub_joints = self.create_publisher(JointState, 'joint_states', qos.STREAM)
            self._joint_msg = cdr.JointStateEncoder(NAMES_6)

    def configure(self, p):
        """Build the camera, the tool, and the taught trajectory (the reference)."""
        self.camera = PinholeCamera.from_lens(p['focal_mm'], p['pixel_um'], p['image_width'],
                                              p['image_height'], tuple(p['distortion']))
        # PinholeCamera.project's OpenCV call with its arrays made once (per sample: the call)
        self._K, self._dist, self._zero3 = self.camera.K, self.camera.dist, np.zeros(3)
        self._max_px = np.array([self.camera.width - 1, self.camera.height - 1], dtype=float)
        points = np.reshape(p['points_t'], (3, 3))
        if p['carrier'] == 'puma560':
            from ilc_ros.systems.jiang2002.core.carrier import RobotToolCarrier
            self.tool = RobotToolCarrier(points, teacher_pose(0.0, p['t_f']),
                                         tuple(p['max_speed']), p['substeps'])
        else:
            self.tool = ToolPlant(points, tuple(p['max_speed']), p['substeps'])
        n = int(round(p['t_f'] / p['dt'])) + 1
        if p['demonstration_bag']:
            demo = demonstration_from_bag(p['demonstration_bag'], n)
        else:
            demo = record_demonstration(self.camera, self.tool.points_t, p['t_f'], p['dt'])
        self.reference = Reference(dt=p['dt'], q=demo, dq=np.gradient(demo, p['dt'], axis=0),
                                   ddq=np.zeros_like(demo))
        self.ref_msg = None
        self.pub_info.publish(conv.camera_info_msg(0, self.frame, self.camera))
        self._render = None
        if p['publish_image']:
            from ilc_ros.core.scenes.cube import render_cube
            self._render = render_cube
            self._rng = np.random.default_rng(p['seed'])

    def reset_trial(self, trial):
        """Start the tool at the teacher's initial pose plus the trial's random offset."""
        p = self.config
        R0, p0 = teacher_pose(0.0, p['t_f'])
        self.offset = trial_offset(p['seed'], trial, p['initial_error'])
        self.tool.reset(R0, p0 + self.offset)
        self._check_visible()

    def _check_visible(self):
        pts = self.tool.feature_points()
        if (pts[:, 2] <= 1e-9).any():
            self.camera.project(pts)           # raises, naming the depths
        px = cv2.projectPoints(pts, self._zero3, self._zero3, self._K, self._dist)[0]
        px = px.reshape(-1, 2)
        inside = ((px >= 0.0) & (px <= self._max_px)).all(axis=1)   # camera.in_image
        if not inside.all():
            gone = [f'P{j + 1}' for j in np.nonzero(~inside)[0]]
            raise IlcValueError(f'feature point {", ".join(gone)} left the image')
        self._pixels = px

    def reference_msg(self, start_ns):
        """Return the (cached) reference message stamped ``start_ns``."""
        if self.ref_msg is None:
            self.ref_msg = conv.reference_msg(start_ns, FEATURE_NAMES, self.reference)
        self.ref_msg.header.stamp = conv.to_time(start_ns)
        return self.ref_msg

    def publish_state(self, ns):
        """Publish the features, the tool pose and (optionally) the image of this sample."""
        # As CDR bytes (nodes/wire.py): no message objects on the per-sample path. Both made
        # before either is published: back to back, the controller is woken once for the pair
        # more often than not (a gap between them costs it a second wake-up).
        pose = wire.pose_bytes(ns, self.frame, self.tool.R, self.tool.p)
        if self.config['publish_features']:
            features = wire.polygon_bytes(ns, self.frame, self._pixels)
            self.pub_features.publish(features)
        self.pub_pose.publish(pose)
        if self.pub_joints is not None:
            self.pub_joints.publish(self._joint_msg(ns, self.tool.q))
        if self._render is not None:
            img = self._render(self.camera, self.tool.R, self.tool.p, self.tool.points_t,
                               noise_sigma=self.config['image_noise'], rng=self._rng)
            self.pub_image.publish(wire.image_bytes(ns, self.frame, img))

    def command_decoder(self):
        """Read the twists from their CDR bytes (no message object per sample)."""
        return lambda data: wire.decode_twist_view(data, 'twist command')

    def parse_command(self, msg):
        """Check a twist (frame, finite); return [V, omega]."""
        return wire.check_twist(msg, self.frame, 'twist command')

    def apply_command(self, twist):
        """Move the tool with the twist over one servo period; abort if a point leaves."""
        try:
            self.tool.step(twist, self.config['dt'])
            self._check_visible()
        except IlcError as exc:
            raise IlcValueError(f'{exc} at sample {self.k + 1}') from None

    def zero_command(self):
        """Return the zero twist."""
        return np.zeros(6)

    def trial_values(self):
        """Return the trial's initial offset."""
        return {'initial_offset': np.asarray(getattr(self, 'offset', np.zeros(3))).tolist()}


def main(args=None):
    """Console script ``jiang2002_plant``."""
    return run(Jiang2002PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
