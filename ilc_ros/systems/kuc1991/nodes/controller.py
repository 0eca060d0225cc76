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
    next trial. ``law`` selects the learning law (kuc, norm_optimal, pd_q;
    :mod:`ilc_ros.systems.kuc1991.core.laws`); changes of its weights and gains take effect at
    the next update that follows a trial started after them.

The norm-optimal law's model (linearisation and Riccati gains, about a second) is built in a
worker thread and the pd_q convergence check (its lifted norm, several seconds) in a worker
process, so the first sample is answered at once; the first update waits for the model, the
check's report is published when it is ready.

Bad samples (NaN/Inf, unknown or missing joints, wrong lengths, stamps outside the trial or off
its sample grid, duplicates, out of order) are logged with the reason and answered with nothing.
The trial machinery is :class:`ilc_ros.ros.trial_controller.TrialControllerNode`.
"""

import importlib

from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ilc_ros import interface
from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.core.models.puma560 import build_model, PUMA560_KUC
from ilc_ros.ros import cdr
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.ros.node import run, steady_timer
from ilc_ros.ros.trial_controller import TrialControllerNode
from ilc_ros.systems.kuc1991 import SYSTEM
from ilc_ros.systems.kuc1991.core.convergence import check_conditions
from ilc_ros.systems.kuc1991.core.law import KucGains, KucLearningController
from ilc_ros.systems.kuc1991.core.laws import (BackgroundLaw, law_figures, LAW_PARAMS,
                                               LawSettings, pd_q_worker)
from ilc_ros.systems.kuc1991.core.memory import LearningMemory, load_memory, save_memory
from ilc_ros.systems.kuc1991.core.metrics import METRIC_NAMES, record_metrics

OK, WARN = DiagnosticStatus.OK[0], DiagnosticStatus.WARN[0]
GAIN_PARAMS = ('K', 'L', 'beta', 'shift')


def gains_of(values):
    """Build :class:`KucGains` from parameter values (IlcConfigError names the bad one)."""
    n = len(values['joint_names'])
    return KucGains.create(values['K'], values['L'], values['beta'], values['shift'], n=n)


def law_of(values):
    """Build the :class:`LawSettings` from parameter values (IlcConfigError names the bad one)."""
    return LawSettings.from_params(values, n=len(values['joint_names']))


def build_law(settings, reference, gains, background=True):
    """Return the law object (None for kuc); the norm-optimal one built in a thread."""
    if settings.law == 'norm_optimal' and background:
        return BackgroundLaw(lambda: settings.build(reference, gains), settings.law)
    return settings.build(reference, gains)


class Kuc1991ControllerNode(TrialControllerNode):
    """The Kuc-Nam-Lee learning controller; see the module docstring for its interface."""

    SYSTEM = SYSTEM
    SAMPLE_TOPIC = 'joint_states'

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        start = 1 if self.memory is None else self.memory.iteration
        self.get_logger().info(
            f'controller ready: law {self.law_settings.law}, K {self.gains.K.tolist()}, L '
            f'{self.gains.L.tolist()}, beta {self.gains.beta.tolist()}, shift '
            f'{self.gains.shift}; next iteration {start}')

    # ---------------------------------------------------------------- scenario hooks
    def cross_check(self, values):
        """Check the gains as a whole (reason naming the bad one, or None)."""
        try:
            gains_of(values)
            law_of(values)
        except IlcConfigError as exc:
            return str(exc)
        return None

    def create_io(self):
        """Create joint_commands (and effort_controller/commands) and joint_states."""
        self.names = list(self.params['joint_names'])
        self.gains = gains_of(self.params.values)
        self.law_settings = law_of(self.params.values)
        if self.law_settings.law == 'pd_q':
            # Import the filter design now: the first import takes about a second, too long
            # for the answer to the first sample.
            importlib.import_module('scipy.signal')
        self._pending_law = None
        self._check_thread = None       # (process, pipe, law, gains) of a running pd_q check
        self._check_request = None      # (law, reference, gains) of a check to start
        self.convergence = None
        steady_timer(self, 0.1, self._poll_check)
        self.pub_cmd = self.create_publisher(JointState, 'joint_commands', qos.STREAM)
        self._command_msg = cdr.JointStateEncoder(self.names)
        self._decode_state = cdr.JointStateDecoder()
        self.pub_effort = None
        if self.params['publish_effort_controller']:
            self.pub_effort = self.create_publisher(Float64MultiArray,
                                                    'effort_controller/commands', qos.STREAM)
        self.create_subscription(JointState, 'joint_states', self._on_state, qos.STREAM,
                                 raw=True)

    def _on_state(self, data):
        try:
            stamp, fields = conv.parse_joint_state(self._decode_state(data), self.names)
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
        law = build_law(self.law_settings, reference, self.gains)
        return KucLearningController(reference, self.gains, H=H, iteration=memory.iteration,
                                     law=law)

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
        law = self.law_settings
        try:
            H_next = self.ctrl.learn(record, update=learn)
        except IlcError as exc:
            self.get_logger().error(f'iteration {record.iteration}: the {law.law} update failed '
                                    f'({exc}); H is kept for the next trial')
            learn = False
            H_next = self.ctrl.learn(record, update=False)
        figures = law_figures(self.ctrl.law) if learn else {}
        if self._pending_law is not None:
            self._swap_law()
        self.memory.append(record, metrics, H_next, self.params['memory_keep_trials'])
        values = {'learned': learn}
        for name in METRIC_NAMES:
            values[name] = metrics[name]
        values.update(K=g.K.tolist(), L=g.L.tolist(), beta=g.beta.tolist(), shift=g.shift,
                      law=law.law, **figures)
        fmt = lambda a: '[' + ', '.join(f'{x:.3e}' for x in a) + ']'  # noqa: E731
        self.get_logger().info(f'iteration {record.iteration}: rms e {fmt(metrics["rms_e"])} '
                               f'rad, rms de {fmt(metrics["rms_de"])} rad/s')
        return values

    # ---------------------------------------------------------------- parameters
    def params_changed(self, names):
        """Schedule new gains (next trial) and law settings (next update); re-check."""
        law_changed = any(n in LAW_PARAMS for n in names)
        if law_changed or any(n in ('K', 'L', 'shift') for n in names):
            self.law_settings = law_of(self.params.values)
            if self.ctrl is not None:
                self._pending_law = (self.law_settings, gains_of(self.params.values))
                if not self.ctrl.in_trial:
                    self._swap_law()
        if law_changed and not any(n in GAIN_PARAMS for n in names):
            self._check_convergence()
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

    def _swap_law(self):
        settings, gains = self._pending_law
        self._pending_law = None
        self.ctrl.law = build_law(settings, self.ctrl.reference, gains)
        self.get_logger().info(f'learning law now {settings.law}: {settings.as_dict()}')

    def _check_convergence(self):
        if not self.params['check_convergence'] or self.ctrl is None:
            return None
        law = self.law_settings
        if law.law == 'pd_q':
            return self._start_pd_q_check(law)
        if law.law == 'norm_optimal':
            text = (f'norm-optimal ILC: ||e_(i+1)||_Q^2 + ||dH||_R^2 <= ||e_i||_Q^2 holds for the '
                    f"law's linearised model (model_error {law.model_error:g}) by construction "
                    '(Amann, Owens, Rogers); the plant departs from it by its nonlinearity, the '
                    'payload and the model error: each iteration reports the predicted and the '
                    'measured cost (noilc_predicted_cost, noilc_cost of the next)')
            self.get_logger().info(text)
            values = law.as_dict()
            values.update(K=self.gains.K.tolist(), L=self.gains.L.tolist())
            self.publish_report(self.get_clock().now().nanoseconds, interface.CONVERGENCE,
                                text, values, level=OK)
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

    def _start_pd_q_check(self, law):
        # Started by the next tick of the poll timer, once the sample being handled is answered.
        self._check_request = (law, self.ctrl.reference, self.gains)
        return None

    def _launch_check(self):
        import multiprocessing

        law, reference, gains = self._check_request
        self._check_request = None
        self._stop_check()
        # A process, not a thread: the check is Python-heavy and would hold this process's
        # interpreter lock for seconds, so the samples would wait for it.
        context = multiprocessing.get_context('spawn')
        receiver, sender = context.Pipe(duplex=False)
        process = context.Process(target=pd_q_worker, daemon=True, name='pd_q-check',
                                  args=(sender, law, reference, gains))
        process.start()
        sender.close()
        self._check_thread = (process, receiver, law, gains)

    def _stop_check(self):
        if self._check_thread is not None:
            process, receiver = self._check_thread[:2]
            self._check_thread = None
            receiver.close()
            if process.is_alive():
                process.terminate()
            process.join(timeout=2.0)

    def _poll_check(self):
        """Start a requested pd_q check; publish its report once its process has finished."""
        if self._check_request is not None:
            self._launch_check()
        if self._check_thread is None:
            return
        process, receiver, law, gains = self._check_thread
        try:
            ready = receiver.poll()
            outcome = receiver.recv() if ready else None
        except (EOFError, OSError):
            ready, outcome = True, ('error', f'the check process ended with exit code '
                                             f'{process.exitcode}')
        if not ready:
            return
        self._stop_check()
        kind, report = outcome
        if kind == 'error':
            self.get_logger().error(f'pd_q convergence check failed: {report}')
            return
        log = self.get_logger().info if report.holds else self.get_logger().warning
        log(report.summary() + ('' if report.holds else
                                ' (it is sufficient, not necessary: running anyway)'))
        values = report.as_dict()
        values.update(kp=list(law.pdq_kp), kd=list(law.pdq_kd), shift=gains.shift,
                      model_error=law.model_error)
        self.publish_report(self.get_clock().now().nanoseconds, interface.CONVERGENCE,
                            report.summary(), values, level=OK if report.holds else WARN)
        self.convergence = report

    def close(self):
        """Stop the convergence check's worker process, if any."""
        self._stop_check()
        super().close()


def main(args=None):
    """Console script ``kuc1991_controller``."""
    return run(Kuc1991ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
