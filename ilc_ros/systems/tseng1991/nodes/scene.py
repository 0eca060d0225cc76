"""tseng1991_scene: random poses of a polyhedron under the grid projector, as camera frames.

The trial protocol is the shared one (:class:`~ilc_ros.ros.trial_plant.TrialPlantNode`): one
trial is one random pose of the object (drawn from the stream ``(seed, trial)``, so a run
repeats); the pose is held for ``t_f`` and the camera takes a frame at every sample
``k = 0..t_f/dt`` (default two), frame ``k`` with the image noise ``frame_noise[k % len]``
(:mod:`ilc_ros.systems.tseng1991.core.scenario`). In lockstep the scene waits for the answer
(``laser/faces`` stamped like the frame) before the next frame, ``command_timeout`` at most.

Publishes (names relative to the node's namespace)
    /clock; ilc/reference (trajectory_msgs/JointTrajectory, one name ``noise_sigma``: the
        frame schedule of the pose, grey levels); ilc/trial_status (``<node>/trial`` with the
        object's pose ``pose_R``, ``pose_p`` and the ground truth ``truth_*``; ``<node>/run``).
    laser/camera_info (sensor_msgs/CameraInfo, transient local).
    laser/image_raw (sensor_msgs/Image, mono8): the frame.
    laser/ground_truth (geometry_msgs/PoseArray, stamped like the frame): one pose per
        eligible true face (lit and seen at cosines above ``eligible_min_cos`` with at least
        ``eligible_min_points`` grid points): position = centroid of its lit, visible lattice
        points, orientation = rotation whose z axis is the outward normal and x axis the
        direction of the family-0 lines on it.
Subscribes
    laser/faces (geometry_msgs/PoseArray) in ``camera_frame``: the answer to a frame. An empty
        array is a valid answer (no face found); NaN/Inf, a non-unit quaternion or another
        frame id, stamped for the awaited frame, aborts the trial.
ROS parameters
    :data:`ilc_ros.systems.tseng1991.params.PLANT_PARAMS` (config/tseng1991.yaml).
"""

from geometry_msgs.msg import PoseArray
import numpy as np
from sensor_msgs.msg import CameraInfo, Image

from ilc_ros.core.errors import IlcValueError
from ilc_ros.core.trajectory import Reference
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.ros.node import run
from ilc_ros.ros.trial_plant import TrialPlantNode
from ilc_ros.systems.tseng1991 import SYSTEM
from ilc_ros.systems.tseng1991.core.scenario import (camera_of, draw_scene, frame_image,
                                                     noise_schedule, projector_of,
                                                     scene_settings, truth_values)
from ilc_ros.systems.tseng1991.core.scene import shape_by_name
from ilc_ros.systems.tseng1991.nodes.conversions import parse_pose_array, pose_array_msg

REFERENCE_NAMES = ('noise_sigma',)


class Tseng1991SceneNode(TrialPlantNode):
    """The laser-grid scene; see the module docstring."""

    SYSTEM = SYSTEM

    def create_publishers(self):
        """Create the camera info, image and ground-truth publishers."""
        self.frame = self.params['camera_frame']
        self.pub_info = self.create_publisher(CameraInfo, 'laser/camera_info', qos.LATCHED)
        self.pub_image = self.create_publisher(Image, 'laser/image_raw', qos.IMAGES)
        self.pub_truth = self.create_publisher(PoseArray, 'laser/ground_truth', qos.STREAM)
        self.scene = None
        self.n_answers = []           # faces in each answer of the running trial

    def configure(self, p):
        """Build the camera, the projector, the object and the frame schedule (the reference)."""
        self.camera = camera_of(p)
        self.settings = scene_settings(p)
        self.projector = projector_of(p)
        self.shape = shape_by_name(p['shape'])
        n = int(round(p['t_f'] / p['dt'])) + 1
        self.noise = noise_schedule(p['frame_noise'], n)
        q = np.asarray(self.noise, dtype=float)[:, None]
        self.reference = Reference(dt=p['dt'], q=q, dq=np.zeros_like(q), ddq=np.zeros_like(q))
        self.ref_msg = None
        self.pub_info.publish(conv.camera_info_msg(0, self.frame, self.camera))

    def reset_trial(self, trial):
        """Draw and render the pose of this trial (IlcValueError: no usable pose)."""
        p = self.config
        self.scene = None
        self.n_answers = []
        self.scene = draw_scene(p['seed'], trial, self.shape, self.camera, self.projector,
                                self.settings)
        truths = self.scene.truths
        frames = [t.frame() for t in truths]
        self.truth_msg = pose_array_msg(0, self.frame, [f[0] for f in frames],
                                        [f[1] for f in frames])

    def reference_msg(self, start_ns):
        """Return the (cached) frame schedule stamped ``start_ns``."""
        if self.ref_msg is None:
            self.ref_msg = conv.reference_msg(start_ns, REFERENCE_NAMES, self.reference)
        self.ref_msg.header.stamp = conv.to_time(start_ns)
        return self.ref_msg

    def publish_state(self, ns):
        """Publish frame k of the pose and its ground truth, both stamped ``ns``."""
        img = frame_image(self.scene, self.noise[self.k], self.config['seed'], self.k)
        self.truth_msg.header.stamp = conv.to_time(ns)
        self.pub_truth.publish(self.truth_msg)
        self.pub_image.publish(conv.mono8_image_msg(ns, self.frame, img))

    def parse_command(self, msg):
        """Check the faces (frame, finite, unit quaternions); return their positions."""
        if msg.header.frame_id != self.frame:
            raise IlcValueError(f'faces: frame_id {msg.header.frame_id!r}, expected '
                                f'{self.frame!r}')
        positions = parse_pose_array(msg, 'faces')[2]
        self.n_answers.append(int(len(positions)))
        return positions

    def apply_command(self, positions):
        """Do nothing: the scene stands still."""

    def zero_command(self):
        """Return the empty answer (realtime mode, before one arrived)."""
        return np.zeros((0, 3))

    def trial_values(self):
        """Return the pose, the ground truth and the faces in each answer."""
        if self.scene is None:
            return {}
        return {'pose_R': self.scene.R.reshape(-1).tolist(), 'pose_p': self.scene.p.tolist(),
                'shape': self.config['shape'], 'noise_sigma': list(self.noise),
                'faces_answered': list(self.n_answers), **truth_values(self.scene.truths)}


def main(args=None):
    """Console script ``tseng1991_scene``."""
    return run(Tseng1991SceneNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
