"""kuc1991_controller: the Kuc-Nam-Lee learning controller as a ROS 2 node.

Subscribes (names relative to the node's namespace)
    joint_states (sensor_msgs/JointState, STREAM): the plant's samples.
    ilc/reference (trajectory_msgs/JointTrajectory, REFERENCE): the trial's desired trajectory;
        its header stamp is the trial start.
    ilc/trial_status (diagnostic_msgs/DiagnosticArray, PER_TRIAL): the plant's verdict on each
        trial; only a trial the plant reports complete (and that the controller saw whole) is
        learned from.
Publishes
    joint_commands (sensor_msgs/JointState, STREAM): effort = T_e + H for each sample, stamped
        with the stamp of the sample it answers.
    effort_controller/commands (std_msgs/Float64MultiArray), if publish_effort_controller.
    ilc/metrics (diagnostic_msgs/DiagnosticArray, PER_TRIAL): ``kuc1991_controller/iteration``
        figures (JSON values) and the ``kuc1991_controller/convergence`` report;
    ilc/metrics_values (std_msgs/Float64MultiArray): the iteration figures as numbers.
Services
    ~/save_memory, ~/reset_memory (std_srvs/Trigger).
ROS parameters
    :data:`ilc_ros.systems.kuc1991.params.CONTROLLER_PARAMS`. Gain changes take effect at the
    next trial.

Bad samples (NaN/Inf, unknown or missing joints, wrong lengths, stamps outside the trial or off
its sample grid, duplicates, out of order) are logged with the reason and answered with nothing.
The trial machinery is :class:`ilc_ros.ros.trial_controller.TrialControllerNode`.
"""

from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ilc_ros import interface
from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.core.models.puma560 import build_model, PUMA560_KUC
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.ros.node import run
from ilc_ros.ros.trial_controller import TrialControllerNode
from ilc_ros.systems.kuc1991 import SYSTEM
from ilc_ros.systems.kuc1991.core.convergence import check_conditions
from ilc_ros.systems.kuc1991.core.law import KucGains, KucLearningController
from ilc_ros.systems.kuc1991.core.memory import LearningMemory, load_memory, save_memory
from ilc_ros.systems.kuc1991.core.metrics import METRIC_NAMES, record_metrics

OK, WARN = DiagnosticStatus.OK[0], DiagnosticStatus.WARN[0]
GAIN_PARAMS = ('K', 'L', 'beta', 'shift')


def gains_of(values):
    """Build :class:`KucGains` from parameter values (IlcConfigError names the bad one)."""
    n = len(values['joint_names'])
    return KucGains.create(values['K'], values['L'], values['beta'], values['shift'], n=n)


class Kuc1991ControllerNode(TrialControllerNode):
    """The Kuc-Nam-Lee learning controller; see the module docstring for its interface."""

    SYSTEM = SYSTEM
    SAMPLE_TOPIC = 'joint_states'

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        start = 1 if self.memory is None else self.memory.iteration
        self.get_logger().info(
            f'controller ready: K {self.gains.K.tolist()}, L {self.gains.L.tolist()}, beta '
            f'{self.gains.beta.tolist()}, shift {self.gains.shift}; next iteration {start}')

    # ---------------------------------------------------------------- scenario hooks
    def cross_check(self, values):
        """Check the gains as a whole (reason naming the bad one, or None)."""
        try:
            gains_of(values)
        except IlcConfigError as exc:
            return str(exc)
        return None

    def create_io(self):
        """Create joint_commands (and effort_controller/commands) and joint_states."""
        self.names = list(self.params['joint_names'])
        self.gains = gains_of(self.params.values)
        self.pub_cmd = self.create_publisher(JointState, 'joint_commands', qos.STREAM)
        self._command_msg = conv.JointStateFiller(self.names)
        self.pub_effort = None
        if self.params['publish_effort_controller']:
            self.pub_effort = self.create_publisher(Float64MultiArray,
                                                    'effort_controller/commands', qos.STREAM)
        self.create_subscription(JointState, 'joint_states', self._on_state, qos.STREAM)

    def _on_state(self, msg):
        try:
            stamp, fields = conv.parse_joint_state(msg, self.names)
        except IlcError as exc:
            self._reject(str(exc))
            return
        self._on_sample(stamp, (fields['position'], fields['velocity']))

    def parse_reference(self, msg):
        """Parse the joint-space reference."""
        return conv.parse_reference(msg, self.names)

    def load_memory_file(self, path):
        """Read an H memory."""
        return load_memory(path)

    def save_memory_file(self, memory, path):
        """Write an H memory atomically."""
        save_memory(memory, path)

    def new_memory(self, reference):
        """Return an empty H memory."""
        return LearningMemory.empty(reference, self.names)

    def make_controller(self, reference, memory):
        """Build the Kuc-Nam-Lee controller, resuming from the memory."""
        memory.check_compatible(reference, self.names)
        H = memory.H if memory.n_completed else None
        return KucLearningController(reference, self.gains, H=H, iteration=memory.iteration)

    def after_setup(self):
        """Report the convergence conditions."""
        self._check_convergence()

    def compute(self, k, sample):
        """Return the torque T_e + H for sample k."""
        q, dq = sample
        return self.ctrl.command(k, q, dq, allow_gap=True)

    def publish_command(self, stamp, tau):
        """Publish joint_commands (and the ros2_control forward command)."""
        self.pub_cmd.publish(self._command_msg(stamp, effort=tau))
        if self.pub_effort is not None:
            self.pub_effort.publish(conv.float_array_msg(tau))

    def learn(self, record, start_ns):
        """Update H, append to the memory, log the iteration; return its figures."""
        metrics = record_metrics(record, PUMA560_KUC.torque_limits)
        learn = self.params['learning_enabled']
        g = record.gains
        H_next = self.ctrl.learn(record, update=learn)
        self.memory.append(record, metrics, H_next, self.params['memory_keep_trials'])
        values = {'learned': learn}
        for name in METRIC_NAMES:
            values[name] = metrics[name]
        values.update(K=g.K.tolist(), L=g.L.tolist(), beta=g.beta.tolist(), shift=g.shift)
        fmt = lambda a: '[' + ', '.join(f'{x:.3e}' for x in a) + ']'  # noqa: E731
        self.get_logger().info(f'iteration {record.iteration}: rms e {fmt(metrics["rms_e"])} '
                               f'rad, rms de {fmt(metrics["rms_de"])} rad/s')
        return values

    # ---------------------------------------------------------------- parameters
    def params_changed(self, names):
        """Schedule new gains for the next trial and re-check the conditions."""
        if any(n in GAIN_PARAMS for n in names):
            self.gains = gains_of(self.params.values)
            if self.ctrl is not None:
                self.ctrl.set_gains(self.gains)
                when = 'at the next trial' if self.ctrl.in_trial else 'now'
                self.get_logger().info(f'new gains take effect {when}: K {self.gains.K.tolist()}, '
                                       f'L {self.gains.L.tolist()}, '
                                       f'beta {self.gains.beta.tolist()}, '
                                       f'shift {self.gains.shift}')
                self._check_convergence()

    def _check_convergence(self):
        if not self.params['check_convergence'] or self.ctrl is None:
            return None
        report = check_conditions(build_model(0.0), self.ctrl.reference, self.gains)
        log = self.get_logger().info if report.holds else self.get_logger().warning
        log(report.summary() + ('' if report.holds else
                                ' (they are sufficient, not necessary: running anyway)'))
        values = report.as_dict()
        values.update(K=self.gains.K.tolist(), L=self.gains.L.tolist(),
                      beta=self.gains.beta.tolist())
        self.publish_report(self.get_clock().now().nanoseconds, interface.CONVERGENCE,
                            report.summary(), values, level=OK if report.holds else WARN)
        self.convergence = report
        return report


def main(args=None):
    """Console script ``kuc1991_controller``."""
    return run(Kuc1991ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
