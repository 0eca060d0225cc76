"""The joint-space learning-controller node every joint-space system shares.

PD feedback plus the learned feedforward H (:mod:`ilc_ros.core.joint_space`), one value per
joint, on the trial protocol of :class:`~ilc_ros.ros.trial_controller.TrialControllerNode`.
A system's controller (``kuc1991_controller``, ``arm_controller``) subclasses
:class:`JointControllerNode` and says only what is its own: the joint names, the nominal model
the laws and the convergence report use, the torque limits of the figures, and the keys its
memory must match (:meth:`joint_names`, :meth:`nominal_model`, :meth:`torque_limits`,
:meth:`memory_identity`).

Subscribes (names relative to the node's namespace)
    joint_states (sensor_msgs/JointState, STREAM): the plant's samples.
    ilc/reference, ilc/trial_status: the trial protocol (:mod:`ilc_ros.interface`).
Publishes
    joint_commands (sensor_msgs/JointState, STREAM): effort = T_e + H for each sample, stamped
        with the stamp of the sample it answers.
    effort_controller/commands (std_msgs/Float64MultiArray), if publish_effort_controller.
    ilc/metrics, ilc/metrics_values: ``<node>/iteration`` figures and the ``<node>/convergence``
        report.
Services
    ~/save_memory, ~/reset_memory (std_srvs/Trigger).

Gain changes take effect at the next trial; ``law`` selects the learning law (kuc,
norm_optimal, pd_q); changes of its weights take effect at the next update that follows a
trial started after them. The norm-optimal law's model (linearisation and Riccati gains) is
built in a worker thread and the kuc and pd_q convergence checks in a worker process
(:class:`~ilc_ros.core.joint_space.ConvergenceCheck`), so the first sample is answered at once.
"""

import importlib

from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ilc_ros import interface
from ilc_ros.core.errors import IlcConfigError, IlcError
from ilc_ros.core.joint_space import (BackgroundLaw, ConvergenceCheck, GAIN_NAMES, JointGains,
                                      JointLearningController, law_figures, LAW_PARAMS,
                                      LawSettings, LearningMemory, load_memory, METRIC_NAMES,
                                      record_metrics, save_memory)
from ilc_ros.ros import cdr
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.ros.node import steady_timer
from ilc_ros.ros.trial_controller import TrialControllerNode

OK, WARN = DiagnosticStatus.OK[0], DiagnosticStatus.WARN[0]


def build_law(settings, reference, gains, model, background=True):
    """Return the law object (None for kuc); the norm-optimal one built in a thread."""
    if settings.law == 'norm_optimal' and background:
        return BackgroundLaw(lambda: settings.build(reference, gains, model), settings.law)
    return settings.build(reference, gains, model)


class JointControllerNode(TrialControllerNode):
    """The joint-space learning controller; see the module docstring for its interface."""

    def log_ready(self):
        """Log the law, the gains and the next iteration (once configured)."""
        start = 1 if self.memory is None else self.memory.iteration
        gains = ('gains sized at the first trial' if self.gains is None else
                 f'K {self.gains.K.tolist()}, L {self.gains.L.tolist()}, beta '
                 f'{self.gains.beta.tolist()}, shift {self.gains.shift}')
        self.get_logger().info(f'controller ready: law {self.law_settings.law}, {gains}; next '
                               f'iteration {start}')

    # ---------------------------------------------------------------- what a system says
    def joint_names(self, values):
        """Return the controlled joints' names from parameter values."""
        return list(values['joint_names'])

    def nominal_model(self):
        """Return the Pinocchio model the laws and the convergence report use."""
        raise NotImplementedError

    def torque_limits(self):
        """Return the actuator limits (N m) the figures count saturation against."""
        raise NotImplementedError

    def memory_identity(self):
        """Return the keys a memory must match besides trajectory, dt and joints."""
        return {}

    def gains_of(self, values):
        """Build the gains from parameter values (IlcConfigError names the bad one).

        None: the gains depend on the trajectory (:meth:`gains_for_reference` sizes them).
        """
        return JointGains.from_params(values, n=len(self.joint_names(values)))

    def gains_for_reference(self, reference):
        """Return the gains of the first trial's reference (the given ones by default)."""
        return self.gains

    def initial_feedforward(self, reference):
        """Return H of the first trial (n_samples, n), or None for zero (the default)."""
        return None

    def law_of(self, values):
        """Build the law settings from parameter values (IlcConfigError names the bad one)."""
        return LawSettings.from_params(values, n=len(self.joint_names(values)))

    # ---------------------------------------------------------------- trial hooks
    def cross_check(self, values):
        """Check the gains and law settings as a whole (reason naming the bad one, or None)."""
        try:
            self.gains_of(values)
            self.law_of(values)
        except IlcConfigError as exc:
            return str(exc)
        return None

    def create_io(self):
        """Create joint_commands (and effort_controller/commands) and joint_states."""
        self.names = self.joint_names(self.params.values)
        self.gains = self.gains_of(self.params.values)
        self.law_settings = self.law_of(self.params.values)
        if self.law_settings.law == 'pd_q':
            # Import the filter design now: the first import takes about a second, too long
            # for the answer to the first sample.
            importlib.import_module('scipy.signal')
        self._pending_law = None
        self._check = None             # the running ConvergenceCheck, if any
        self.convergence = None
        steady_timer(self, 0.1, self._poll_check)
        self.pub_cmd = self.create_publisher(JointState, self.SYSTEM.command_topic, qos.STREAM)
        self._command_msg = cdr.JointStateEncoder(self.names)
        self._decode_state = cdr.JointStateDecoder()
        # The stream's samples as tuples of floats: the law's per-sample arithmetic on three
        # values is cheaper in Python floats than in numpy (command_values, the same values).
        self._read_state = cdr.JointStateReader(self.names, floats=True)
        self.pub_effort = None
        if self.params['publish_effort_controller']:
            self.pub_effort = self.create_publisher(Float64MultiArray,
                                                    'effort_controller/commands', qos.STREAM)
        self.create_subscription(JointState, self.SYSTEM.sample_topic, self._on_state,
                                 qos.STREAM, raw=True)

    def _on_state(self, data):
        sample = self._read_state(data)        # the stream's samples: one pass over the bytes
        if sample is not None:
            self.on_sample(*sample)
            return
        try:
            stamp, fields = conv.parse_joint_state(self._decode_state(data), self.names)
        except IlcError as exc:
            self.reject_sample(str(exc))
            return
        self.on_sample(stamp, (fields['position'], fields['velocity']))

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
        return LearningMemory.empty(reference, self.names, self.memory_identity())

    def make_controller(self, reference, memory):
        """Build the joint-space controller, resuming from the memory."""
        memory.check_compatible(reference, self.names, self.memory_identity())
        if self.gains is None:
            self.gains = self.gains_for_reference(reference)
        H = memory.H if memory.n_completed else self.initial_feedforward(reference)
        law = build_law(self.law_settings, reference, self.gains, self.nominal_model())
        return JointLearningController(reference, self.gains, H=H, iteration=memory.iteration,
                                       law=law)

    def after_setup(self):
        """Report the convergence conditions."""
        self._check_convergence()

    def compute(self, k, sample):
        """Return the torque T_e + H for sample k."""
        q, dq = sample
        return self.ctrl.command_values(k, q, dq, allow_gap=True)

    def stop_command(self):
        """Zero torque (the plant holds no command otherwise)."""
        import numpy as np
        return np.zeros(len(self.names))

    def publish_command(self, stamp, tau):
        """Publish joint_commands (and the ros2_control forward command)."""
        self.pub_cmd.publish(self._command_msg(stamp, effort=tau))
        if self.pub_effort is not None:
            self.pub_effort.publish(conv.float_array_msg(tau))

    def learn(self, record, start_ns):
        """Update H, append to the memory, log the iteration; return its figures."""
        metrics = record_metrics(record, self.torque_limits())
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
            self.law_settings = self.law_of(self.params.values)
            if self.law_settings.law == 'pd_q':
                importlib.import_module('scipy.signal')      # once, not in a trial's samples
            if self.ctrl is not None:
                gains = self.gains_of(self.params.values) or self.gains
                self._pending_law = (self.law_settings, gains)
                if not self.ctrl.in_trial:
                    self._swap_law()
        if law_changed and not any(n in GAIN_NAMES for n in names):
            self._check_convergence()
        if any(n in GAIN_NAMES for n in names):
            gains = self.gains_of(self.params.values)
            if gains is None and self.ctrl is not None:
                gains = self.gains_for_reference(self.ctrl.reference)
            self.gains = gains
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
        self.ctrl.law = build_law(settings, self.ctrl.reference, gains, self.nominal_model())
        self.get_logger().info(f'learning law now {settings.law}: {settings.as_dict()}')

    # ---------------------------------------------------------------- convergence report
    def _check_convergence(self):
        """Start the convergence check of the current law and gains (reported when ready)."""
        if not self.params['check_convergence'] or self.ctrl is None:
            return
        if self._check is not None:
            self._check.stop()
        # kuc's and pd_q's checks run in a worker process (kuc's took 1.1 s at 1 kHz, which
        # stalled the first trial), norm_optimal's at once; either way the outcome is
        # published by the poll timer, after the sample being handled is answered.
        self._check = ConvergenceCheck(self.law_settings, self.ctrl.reference, self.gains,
                                       self.nominal_model())
        if not self._check.running:
            self._poll_check()

    def _poll_check(self):
        """Publish the convergence outcome once it is ready."""
        if self._check is None:
            return
        outcome = self._check.poll()
        if outcome is None:
            return
        self._check = None
        if outcome.holds is None and 'error' in outcome.values:
            self.get_logger().error(outcome.summary)
            return
        holds = outcome.holds is not False
        log = self.get_logger().info if holds else self.get_logger().warning
        log(outcome.summary + ('' if holds else
                               ' (sufficient, not necessary: running anyway)'))
        self.publish_report(self.get_clock().now().nanoseconds, interface.CONVERGENCE,
                            outcome.summary, outcome.values, level=OK if holds else WARN)
        self.convergence = outcome.report

    def close(self):
        """Stop the convergence check's worker process, if any (none before configure)."""
        if getattr(self, '_check', None) is not None:
            self._check.stop()
            self._check = None
        super().close()
