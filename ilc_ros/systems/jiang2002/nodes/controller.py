"""jiang2002_controller: learning visual servoing of Jiang and Unbehauen as a ROS 2 node.

The trial machinery is the shared one (:class:`~ilc_ros.ros.trial_controller.TrialControllerNode`).

Subscribes (names relative to the node's namespace)
    camera/features (geometry_msgs/PolygonStamped, pixels of P1, P2, P3) and tool_pose
        (geometry_msgs/PoseStamped), paired by stamp into one sample;
    camera/camera_info (the intrinsics that turn pixels into normalized coordinates);
    ilc/reference (the taught image trajectories, pixels), ilc/trial_status.
Publishes
    servo_node/delta_twist_cmds (geometry_msgs/TwistStamped in the camera frame, stamped with
        the sample it answers; MoveIt Servo's convention); ilc/metrics, ilc/metrics_values.
When |det J-hat| falls below det_min or det_rel_min x |det J(prior depths)| (or an estimated
depth is not positive) the controller reports the time and value, answers the rest of the trial
with the zero twist, and does not learn from it; the memory of earlier trials stays intact.
ROS parameters
    :data:`ilc_ros.systems.jiang2002.params.CONTROLLER_PARAMS` (config/jiang2002.yaml). The
    gains and learning settings set while running take effect at the next trial: the law is
    rebuilt from the memory (what it learned carries over) with them.
"""

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PolygonStamped, PoseStamped, TwistStamped
import numpy as np
from sensor_msgs.msg import CameraInfo

from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.core.trials import StampPairing, StopTrial
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.ros.node import LogRate, run
from ilc_ros.ros.trial_controller import TrialControllerNode
from ilc_ros.systems.jiang2002 import SYSTEM
from ilc_ros.systems.jiang2002.core.batch import image_error_metrics
from ilc_ros.systems.jiang2002.core.law import (SingularJacobian, VisualIlcConfig,
                                                VisualLearningController)
from ilc_ros.systems.jiang2002.core.memory import (load_visual_memory, save_visual_memory,
                                                   VisualMemory)
from ilc_ros.systems.jiang2002.nodes import wire
from ilc_ros.systems.jiang2002.params import FEATURE_NAMES


OK = DiagnosticStatus.OK[0]


def config_of(values, dt=0.02, focal=(1600.0, 1600.0)):
    """Build and validate a :class:`VisualIlcConfig` (IlcConfigError names the bad setting)."""
    return VisualIlcConfig.from_params(values, dt=dt, focal=focal)


class Jiang2002ControllerNode(TrialControllerNode):
    """The visual learning controller; see the module docstring."""

    SYSTEM = SYSTEM
    LARGE_MESSAGES = True          # the camera route's profile, as the plant (ilc_ros.ros.dds)

    def cross_check(self, values):
        """Check the learning settings (e.g. the kernel's positive realness)."""
        try:
            config_of(values)
        except IlcConfigError as exc:
            return str(exc)
        return None

    def create_io(self):
        self._log_rate = LogRate(1.0)   # rejected camera_info: logged at most once a second
        """Create the twist publisher and the features/pose/camera subscriptions."""
        self.frame = self.params['camera_frame']
        self.camera = None
        # Features and tool pose of one sample, joined by stamp (a real pair completes within
        # a sample; junk far from the last pair is dropped first).
        self._pairing = StampPairing(('px', 'pose'), self._on_paired, self.reject_sample, 1000)
        self.pub_twist = self.create_publisher(TwistStamped, 'servo_node/delta_twist_cmds',
                                               qos.STREAM)
        # Features, pose and twist as CDR bytes (nodes/wire.py): no message objects per sample.
        self.create_subscription(PolygonStamped, 'camera/features', self._on_features,
                                 qos.STREAM, raw=True)
        self.create_subscription(PoseStamped, 'tool_pose', self._on_pose, qos.STREAM, raw=True)
        self.create_subscription(CameraInfo, 'camera/camera_info', self._on_info,
                                 qos.LATCHED_READER)

    def _on_info(self, msg):
        try:
            self.camera = conv.parse_camera_info(msg)
        except IlcError as exc:
            if self._log_rate('camera_info'):
                self.get_logger().error(f'rejected camera/camera_info: {exc} (logged at most '
                                        'once a second)')
            return
        cam = self.camera
        # Without distortion PinholeCamera.normalize is (u - c) / f: the same operations on
        # the (3, 2) pixels at once, with the intrinsics as arrays made here.
        self._undistorted = not np.any(cam.dist)
        self._c, self._f = np.array([cam.cx, cam.cy]), np.array([cam.fx, cam.fy])
        self.advance()

    def _on_features(self, data):
        try:
            stamp, px = wire.decode_polygon(data)
        except IlcError as exc:
            self.reject_sample(str(exc))
            return
        self._half(stamp, 'px', px)

    def _on_pose(self, data):
        try:
            stamp, R, p = wire.decode_pose(data)
        except IlcError as exc:
            self.reject_sample(str(exc))
            return
        self._half(stamp, 'pose', (R, p))

    def _half(self, stamp, key, value):
        self._pairing.add(key, stamp, value)

    def _on_paired(self, stamp, entry):
        R, p = entry['pose']
        self.on_sample(stamp, (entry['px'], R, p))

    def ready_for_trials(self):
        """Trials start once the camera intrinsics are known."""
        return self.camera is not None

    def parse_reference(self, msg):
        """Parse the taught image trajectories (pixels)."""
        return conv.parse_reference(msg, list(FEATURE_NAMES))

    def load_memory_file(self, path):
        """Read a visual memory."""
        return load_visual_memory(path)

    def save_memory_file(self, memory, path):
        """Write a visual memory atomically."""
        save_visual_memory(memory, path)

    def new_memory(self, reference):
        """Return an empty visual memory (estimates: the initial points, else the prior)."""
        cfg = config_of(self.params.values, dt=reference.dt)
        return VisualMemory.empty(reference, np.asarray(cfg.initial_points, float)
                                  if len(cfg.initial_points) else np.asarray(cfg.prior, float))

    def make_controller(self, reference, memory):
        """Build the controller on the normalized taught trajectory, resuming the memory."""
        memory.check_compatible(reference)
        cfg = config_of(self.params.values, dt=reference.dt,
                        focal=(self.camera.fx, self.camera.fy))
        p_d = self.camera.normalize(reference.q.reshape(-1, 2)).reshape(-1, 6)
        ctrl = VisualLearningController(p_d, cfg, reference=reference)
        ctrl.u_l, ctrl.W, ctrl.P_hat, ctrl.s_prev = (memory.u_l, memory.W, memory.P_hat,
                                                     memory.s_prev)
        ctrl.iteration = memory.iteration
        return ctrl

    def apply_parameters(self, changes):
        """Rebuild the law from the memory (what it learned) with new gains or settings."""
        if self.camera is not None:
            self.router.ctrl = self.make_controller(self.ctrl.reference, self.memory)

    def compute(self, k, sample):
        """Return the twist of eq. (26) for sample k."""
        px, R, p = sample
        xy = (px - self._c) / self._f if self._undistorted else self.camera.normalize(px)
        z_true = None
        if self.params['jacobian'] == 'true':       # baseline: the ideal J of the batch run
            z_true = (np.reshape(self.params['true_points'], (3, 3)) @ R.T + p)[:, 2]
        try:
            return self.ctrl.command(k, xy, R, p, Z_true=z_true, allow_gap=True)
        except SingularJacobian as exc:
            stop = StopTrial(str(exc))
            stop.values = exc.values        # the numbers go into the stop report
            raise stop from None

    def stop_command(self):
        """Return the zero twist."""
        return np.zeros(6)

    def publish_command(self, stamp, twist):
        """Publish the twist in the camera frame."""
        self.pub_twist.publish(wire.twist_bytes(stamp, self.frame, twist))

    def learn(self, record, start_ns):
        """Take over the trial's learning, update the memory; return the figures."""
        self.ctrl.learn(record)
        fig = image_error_metrics(record, self.ctrl.cfg.dt, fx=self.camera.fx)
        self.memory.take(self.ctrl, record, fig)
        self.get_logger().info(f'iteration {record.iteration}: rms image error after 1 s '
                               f'{fig["rms_px_after"]:.3g} px, min |det J| {fig["min_det"]:.3g}')
        return {'learned': self.ctrl.cfg.learning, **fig,
                'det_J': np.round(record.det_J, 12).tolist()}


def main(args=None):
    """Console script ``jiang2002_controller``."""
    return run(Jiang2002ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
