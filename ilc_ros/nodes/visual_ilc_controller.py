"""visual_ilc_controller: learning visual servoing of Jiang and Unbehauen as a ROS 2 node.

Node name ``ilc_controller``; the trial machinery is the foundation's
(:class:`~ilc_ros.nodes.trial_controller.TrialControllerNode`).

Subscribes
    /camera/features (geometry_msgs/PolygonStamped, pixels of P1, P2, P3) and /tool_pose
        (geometry_msgs/PoseStamped), paired by stamp into one sample;
    /camera/camera_info (the intrinsics that turn pixels into normalized coordinates);
    /ilc/reference (the taught image trajectories, pixels), /ilc/trial_status.
Publishes
    /servo_node/delta_twist_cmds (geometry_msgs/TwistStamped in the camera frame, stamped with
        the sample it answers; MoveIt Servo's convention); /ilc/metrics.
When |det J-hat| falls below det_min (or an estimated depth is not positive) the controller
reports the time and value, answers the rest of the trial with the zero twist, and does not
learn from it; the memory of earlier trials stays intact.
ROS parameters
    :data:`ilc_ros.params.VISUAL_CONTROLLER_PARAMS` (config/visual_servo_jiang.yaml).
"""

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PolygonStamped, PoseStamped, TwistStamped
import numpy as np
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo

from ilc_ros import conversions as conv
from ilc_ros import qos
from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.core.visual_batch import image_error_metrics
from ilc_ros.core.visual_ilc import SingularJacobian, VisualIlcConfig, VisualLearningController
from ilc_ros.core.visual_memory import load_visual_memory, save_visual_memory, VisualMemory
from ilc_ros.nodes.common import run
from ilc_ros.nodes.trial_controller import StopTrial, TrialControllerNode
from ilc_ros.params import VISUAL_CONTROLLER_PARAMS, VISUAL_NAMES

OK = DiagnosticStatus.OK[0]
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
CONFIG_KEYS = ('coordinates', 'Kd', 'gain', 'kernel', 'a', 'learning_error', 'deadzone', 'eps0',
               'T_quadratic', 'delta_max', 'G', 'box', 'learn_depth', 'det_min', 'q_cutoff',
               'depth_leak', 'depth_update')


def config_of(values, dt=0.02, focal=(1600.0, 1600.0)):
    """Build and validate a :class:`VisualIlcConfig` (IlcConfigError names the bad setting)."""
    kw = {k: values[k] for k in CONFIG_KEYS}
    kw['focal'] = tuple(float(f) for f in focal)
    kw['learning'] = values['learning_enabled']
    kw['prior'] = tuple(tuple(r) for r in np.reshape(values['prior'], (3, 3)).tolist())
    return VisualIlcConfig(dt=dt, **kw).validate()


class VisualIlcControllerNode(TrialControllerNode):
    """The visual learning controller; see the module docstring."""

    NODE_NAME = 'ilc_controller'
    PARAMS = VISUAL_CONTROLLER_PARAMS
    SAMPLE_TOPIC = '/camera/features'

    def cross_check(self, values):
        """Check the learning settings (e.g. the kernel's positive realness)."""
        try:
            config_of(values)
        except IlcConfigError as exc:
            return str(exc)
        return None

    def create_io(self):
        """Create the twist publisher and the features/pose/camera subscriptions."""
        self.frame = self.params['camera_frame']
        self.camera = None
        self._halves = {}          # stamp -> {'px': ..., 'pose': ...}
        self.pub_twist = self.create_publisher(TwistStamped, '/servo_node/delta_twist_cmds',
                                               qos.STREAM)
        self.create_subscription(PolygonStamped, '/camera/features', self._on_features,
                                 qos.STREAM)
        self.create_subscription(PoseStamped, '/tool_pose', self._on_pose, qos.STREAM)
        self.create_subscription(CameraInfo, '/camera/camera_info', self._on_info, LATCHED)

    def _on_info(self, msg):
        try:
            self.camera = conv.parse_camera_info(msg)
        except IlcError as exc:
            self.get_logger().error(f'rejected /camera/camera_info: {exc}')
            return
        self._pump()

    def _on_features(self, msg):
        try:
            stamp, px = conv.parse_polygon(msg)
        except IlcError as exc:
            self._reject(str(exc))
            return
        self._half(stamp, 'px', px)

    def _on_pose(self, msg):
        try:
            stamp, R, p = conv.parse_pose(msg)
        except IlcError as exc:
            self._reject(str(exc))
            return
        self._half(stamp, 'pose', (R, p))

    def _half(self, stamp, key, value):
        entry = self._halves.setdefault(stamp, {})
        entry[key] = value
        if len(entry) == 2:
            del self._halves[stamp]
            R, p = entry['pose']
            self._on_sample(stamp, (entry['px'], R, p))
        elif len(self._halves) > 100:
            old = min(self._halves)
            del self._halves[old]
            self._reject(f'stamp {old} ns: features and tool pose never both arrived')

    def ready_for_trials(self):
        """Trials start once the camera intrinsics are known."""
        return self.camera is not None

    def parse_reference(self, msg):
        """Parse the taught image trajectories (pixels)."""
        return conv.parse_reference(msg, list(VISUAL_NAMES))

    def load_memory_file(self, path):
        """Read a visual memory."""
        return load_visual_memory(path)

    def save_memory_file(self, memory, path):
        """Write a visual memory atomically."""
        save_visual_memory(memory, path)

    def new_memory(self, reference):
        """Return an empty visual memory."""
        return VisualMemory.empty(reference, np.reshape(self.params['prior'], (3, 3)))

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

    def compute(self, k, sample):
        """Return the twist of eq. (26) for sample k."""
        px, R, p = sample
        xy = self.camera.normalize(px)
        try:
            return self.ctrl.command(k, xy, R, p, allow_gap=True)
        except SingularJacobian as exc:
            raise StopTrial(str(exc)) from None

    def stop_command(self):
        """Return the zero twist."""
        return np.zeros(6)

    def publish_command(self, stamp, twist):
        """Publish the twist in the camera frame."""
        self.pub_twist.publish(conv.twist_msg(stamp, self.frame, twist))

    def learn(self, record, start_ns):
        """Take over the trial's learning, update the memory, publish the figures."""
        self.ctrl.learn(record)
        fig = image_error_metrics(record, self.ctrl.cfg.dt, fx=self.camera.fx)
        self.memory.take(self.ctrl, record, fig)
        values = {'iteration': record.iteration, 'start_ns': start_ns,
                  'learned': self.ctrl.cfg.learning, **fig,
                  'commands_published': self.stats['commands'],
                  'det_J': np.round(record.det_J, 12).tolist()}
        self.pub_metrics.publish(conv.diagnostic_msg(start_ns, [
            (OK, 'ilc_controller/iteration', f'iteration {record.iteration}', 'ilc_controller',
             values)]))
        self.get_logger().info(f'iteration {record.iteration}: rms image error after 1 s '
                               f'{fig["rms_px_after"]:.3g} px, min |det J| {fig["min_det"]:.3g}')


def main(args=None):
    """Console script ``visual_ilc_controller``."""
    return run(VisualIlcControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
