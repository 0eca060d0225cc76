"""spacearm_controller: adaptive, computed-torque or ILC control of the space manipulator.

Subscribes (names relative to the node's namespace)
    joint_states (sensor_msgs/JointState, STREAM) and base/imu (sensor_msgs/Imu, STREAM): one
        sample is the pair with the same stamp (arm and wheel positions, rates and the applied
        effort; base attitude and body rate). With ``formulation: measured_base`` also
        base/odom (nav_msgs/Odometry, STREAM) for the base linear velocity.
    ilc/reference (trajectory_msgs/JointTrajectory, REFERENCE): the trial's desired base
        attitude and arm joints; its stamp is the trial start.
    ilc/trial_status (diagnostic_msgs/DiagnosticArray, PER_TRIAL): the plant's verdicts; only a
        trial the plant reports complete (and that the controller saw whole) is learned from.
Publishes
    joint_commands (sensor_msgs/JointState, STREAM): effort ``[arm_joint1..n, wheel_x, wheel_y,
        wheel_z]`` (N m), stamped with the stamp of the sample it answers.
    ilc/metrics (diagnostic_msgs/DiagnosticArray, PER_TRIAL): ``spacearm_controller/iteration``
        figures (JSON values; :meth:`~ilc_ros.systems.spacearm.core.session.ControllerSession.
        figures`: tracking, peak wheel speed and torques, and for the model-based laws the
        estimates' figures, the model torque error and the Lyapunov function V per sample);
        ``spacearm_controller/stop`` when a trial was stopped (a runaway adaptation).
    ilc/metrics_values (std_msgs/Float64MultiArray): the iteration figures as numbers.
Services
    ~/save_memory, ~/reset_memory (std_srvs/Trigger).
ROS parameters
    :data:`ilc_ros.systems.spacearm.params.CONTROLLER_PARAMS`; ``controller`` (adaptive,
    computed_torque, ilc), the formulation and the model are read-only; the gains set while
    running take effect at the next trial (the law is rebuilt from the memory with them).

Memory: the parameter estimates (adaptive, computed_torque; :mod:`~ilc_ros.systems.spacearm.
core.memory`) or the feedforward H (ilc; the Kuc-Nam-Lee memory), saved atomically after every
learned trial to ``memory_path`` and resumed from it. An adaptation that runs away (estimates
non-finite or beyond ``estimate_limit``) stops the trial: zero torque for the rest of it, the
reason on ilc/metrics, the memory left as it was.

Truth (``monitor``): V, the parameter error and the model torque error need the true
parameters. The node reads them once from the plant node's parameters
(``spacearm_plant/get_parameters``, the names of
:data:`~ilc_ros.systems.spacearm.core.session.TRUTH_PARAMS`) before its first trial, waiting at
most ``TRUTH_WAIT`` s once a trial is there; they enter the figures only, never the law.

Bad samples (NaN/Inf, unknown or missing joints, wrong lengths, a quaternion that is not unit
length, stamps outside the trial or off its grid, duplicates) are logged with the reason and
answered with nothing; the routing is :class:`ilc_ros.ros.trial_controller.TrialControllerNode`'s.
"""

import time

import numpy as np
from rcl_interfaces.srv import GetParameters
from sensor_msgs.msg import Imu, JointState

from ilc_ros.core.errors import IlcConfigError, IlcError, IlcValueError
from ilc_ros.core.trials import StampPairing, StopTrial
from ilc_ros.ros import cdr
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.ros.node import run, steady_timer
from ilc_ros.ros.services import AskAgain
from ilc_ros.ros.trial_controller import TrialControllerNode
from ilc_ros.systems.spacearm import SYSTEM
from ilc_ros.systems.spacearm.core.controllers import AdaptationRunaway
from ilc_ros.systems.spacearm.core.session import ControllerSession, true_system, TRUTH_PARAMS
from ilc_ros.systems.spacearm.nodes.conversions import parse_imu, parse_odometry

UNSTABLE_RATE = 2.0        # lambda_max(M^-1 K_D) dt above which the sampled feedback diverges
TRUTH_WAIT = 1.0           # s (wall) a waiting trial waits for the plant's true parameters
MAX_HALVES = 200           # samples waiting for their other message (joint_states / base/imu)


class SpaceArmControllerNode(TrialControllerNode):
    """The space manipulator's controller; see the module docstring for its interface."""

    SYSTEM = SYSTEM
    _session = None

    def log_ready(self):
        """Log the law, the model and the next iteration (once configured)."""
        start = 1 if self.memory is None else self.memory.iteration
        s = self.session
        self.get_logger().info(
            f'controller ready: {s.kind}, {s.model.formulation} model, {s.n_links} arm joints, '
            f'{0 if s.ilc else s.model.layout.size} parameters; monitor '
            f'{"on" if self.params["monitor"] else "off"}; next iteration {start}')

    @property
    def session(self):
        """Return the :class:`ControllerSession` of the parameters (built on first use)."""
        if self._session is None:
            self._session = ControllerSession(self.params.values)
        return self._session

    # ---------------------------------------------------------------- scenario hooks
    def cross_check(self, values):
        """Build the law's gains (reason, or None); the table checked the per-joint lengths."""
        try:
            ControllerSession(values)
        except IlcConfigError as exc:
            return str(exc)
        return None

    def create_io(self):
        """Create joint_commands and the sample subscriptions; ask the plant for the truth."""
        from nav_msgs.msg import Odometry
        self.names = list(self.session.joint_names)
        self._n = self.session.n_links
        self.pub_cmd = self.create_publisher(JointState, 'joint_commands', qos.STREAM)
        self._command_msg = cdr.JointStateEncoder(self.names)
        self._decode_state = cdr.JointStateDecoder()
        parts = ('state', 'imu') + (('odom',) if self.session.measured_base else ())
        self._pairing = StampPairing(parts, self._on_paired, self.reject_sample, MAX_HALVES)
        self.create_subscription(JointState, 'joint_states', self._on_state, qos.STREAM,
                                 raw=True)
        self.create_subscription(Imu, 'base/imu', self._on_imu, qos.STREAM)
        if self.session.measured_base:
            self.create_subscription(Odometry, 'base/odom', self._on_odom, qos.STREAM)
        self._truth_wanted = bool(self.params['monitor']) and not self.session.ilc
        self._truth_given_up = False
        self._waiting_since = None
        if self._truth_wanted:
            plant = self.SYSTEM.node('plant').executable
            self._truth_client = self.create_client(GetParameters, f'{plant}/get_parameters')
            self._truth_call = AskAgain(self._truth_client)     # a lost reply: asked again
            self._truth_timer = steady_timer(self, 0.05, self._fetch_truth)

    # ---------------------------------------------------------------- the truth (diagnostics)
    def _fetch_truth(self):
        if not self._truth_wanted:
            self._truth_timer.cancel()
            return
        if self.pending_refs and self._waiting_since is None:
            self._waiting_since = time.monotonic()
        if not self._truth_given_up and self._waiting_since is not None \
                and time.monotonic() - self._waiting_since > TRUTH_WAIT:
            self._truth_given_up = True
            self.get_logger().warning(
                f'no answer from {self._truth_client.srv_name} within {TRUTH_WAIT} s of the '
                'first trial: running without the true parameters (V, theta_error and '
                'model_torque_error are not reported until they arrive)')
            self.advance()
        self._truth_call.poll(lambda: GetParameters.Request(names=list(TRUTH_PARAMS)),
                              self._got_truth)

    def _got_truth(self, future):
        try:
            from rclpy.parameter import parameter_value_to_python
            values = dict(zip(TRUTH_PARAMS, (parameter_value_to_python(v)
                                             for v in future.result().values)))
            truth = true_system(values)
            self.session.set_truth(truth)
        except Exception as exc:  # noqa: B902 -- a failed call only loses the diagnostics
            self.get_logger().error(f'unusable true parameters from {self._truth_client.srv_name}'
                                    f': {exc}; the diagnostics stay off')
        else:
            self.get_logger().info(f'true parameters from {self._truth_client.srv_name} '
                                   f'(diagnostics only): payload {truth.payload_mass} kg, total '
                                   f'mass {truth.total_mass():.1f} kg')
        self._truth_wanted = False
        self.advance()

    def after_setup(self):
        """Warn when K_D is too high for the sample period (the sampled loop would go unstable)."""
        try:
            rate = self.session.sampled_rate(self.ctrl.reference)
        except (IlcError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            self.get_logger().warning(f'could not check the sampled feedback ({exc})')
            return
        if rate is not None and rate > UNSTABLE_RATE:
            self.get_logger().warning(
                f'the sampled feedback is likely unstable: lambda_max(M^-1 K_D) dt = {rate:.3g} '
                f'> {UNSTABLE_RATE:g} along the reference (nominal model); lower KD_arm or dt '
                '(the defaults of ilc_experiment spacearm --links N keep it <= 1)')

    def ready_for_trials(self):
        """Before the first trial: the true parameters, if the monitor wants them (bounded)."""
        return (not self._truth_wanted or self.session.true_params is not None
                or self._truth_given_up)

    # ---------------------------------------------------------------- samples
    def _on_state(self, data):
        try:
            stamp, fields = conv.parse_joint_state(self._decode_state(data), self.names,
                                                   ('position', 'velocity', 'effort'))
        except IlcError as exc:
            self.reject_sample(str(exc))
            return
        self._on_part('state', stamp, fields)

    def _on_imu(self, msg):
        try:
            stamp, quat, rate = parse_imu(msg, 'base/imu')
        except IlcError as exc:
            self.reject_sample(str(exc))
            return
        self._on_part('imu', stamp, (quat, rate))

    def _on_odom(self, msg):
        try:
            stamp, odom = parse_odometry(msg, 'base/odom')
        except IlcError as exc:
            self.reject_sample(str(exc))
            return
        self._on_part('odom', stamp, odom['linear_velocity'])

    def _on_part(self, part, stamp, value):
        """Pair the messages of one sample by stamp (ilc_ros.core.trials.StampPairing)."""
        self._pairing.add(part, stamp, value)

    def _on_paired(self, stamp, slot):
        """Make the complete pair a sample."""
        state, (quat, rate) = slot['state'], slot['imu']
        n = self._n
        pos, vel = state['position'], state['velocity']
        q_meas = np.concatenate((pos[:n], pos[n:], quat))
        dq_meas = np.concatenate((vel[:n], vel[n:], rate))
        self.on_sample(stamp, (q_meas, dq_meas, state['effort'], slot.get('odom')))

    def parse_reference(self, msg):
        """Parse the reference of the controlled coordinates (attitude, then the arm)."""
        return conv.parse_reference(msg, self.session.channel_names)

    # ---------------------------------------------------------------- memory
    def load_memory_file(self, path):
        """Read the memory (estimates or H)."""
        return self.session.load_memory(path)

    def save_memory_file(self, memory, path):
        """Write the memory atomically."""
        self.session.save_memory(memory, path)

    def new_memory(self, reference):
        """Return an empty memory: nominal estimates, or H = 0."""
        return self.session.new_memory(reference)

    def make_controller(self, reference, memory):
        """Build the law, resuming from the memory."""
        return self.session.make_controller(reference, memory)

    def apply_parameters(self, changes):
        """Rebuild the session and the law from the memory (what it learned) with new gains."""
        truth = self.session.true_params
        self._session = ControllerSession(self.params.values, truth=truth)
        self.router.ctrl = self.session.make_controller(self.ctrl.reference, self.memory)

    # ---------------------------------------------------------------- control
    def compute(self, k, sample):
        """Return the effort for sample k; a law that raises stops the trial."""
        q_meas, dq_meas, reported, base_velocity = sample
        try:
            return self.session.command(k, q_meas, dq_meas, reported, base_velocity,
                                        allow_gap=True)
        except IlcValueError as exc:
            stop = StopTrial(f'{exc}' if isinstance(exc, AdaptationRunaway)
                             else f'sample {k}: {exc}; trial stopped, memory kept')
            stop.values = {'kind': 'adaptation_runaway' if isinstance(exc, AdaptationRunaway)
                           else 'law_error'}
            raise stop from None

    def stop_command(self):
        """Return zero torque (arm and wheels) for a stopped trial."""
        return np.zeros(len(self.names))

    def publish_command(self, stamp, effort):
        """Publish joint_commands stamped like the sample it answers."""
        self.pub_cmd.publish(self._command_msg(stamp, effort=effort))

    def learn(self, record, start_ns):
        """Update the law and the memory from a confirmed trial; return its figures."""
        figures = self.session.learn(record, self.memory, update=self.params['learning_enabled'],
                                     keep_last=self.params['memory_keep_trials'])
        text = (f'iteration {record.iteration}: rms arm error '
                f'{figures["rms_arm_error_total"]:.3e} rad, attitude '
                f'{figures["rms_attitude_error"]:.3e} rad, peak wheel speed '
                f'{float(np.max(figures["peak_wheel_speed"])):.1f} rad/s')
        if 'model_torque_error' in figures:
            text += f', model torque error {figures["model_torque_error"]:.3f}'
        if 'V_rise_ratio' in figures:
            text += f', largest V rise {figures["V_rise_ratio"]:.2e} of V_max'
        self.get_logger().info(text)
        return figures


def main(args=None):
    """Console script ``spacearm_controller``."""
    return run(SpaceArmControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
