"""The trial machinery every learning-controller node shares: ROS glue around the router.

The routing of samples, references and statuses to trials, and its junk handling, is the
ROS-free :class:`ilc_ros.core.trials.TrialRouter` (see there for the rules); the memory file is
a :class:`ilc_ros.core.trials.MemoryStore`. This base creates the protocol's subscriptions and
publishers (names and types from :mod:`ilc_ros.interface` and the system's spec), feeds the
router, publishes the iteration figures and reports, and serves ``~/save_memory`` and
``~/reset_memory``.

A system's controller subclasses :class:`TrialControllerNode` and provides ``create_io``
(command publisher, sample subscriptions feeding :meth:`on_sample`), ``make_controller``,
``compute``, ``publish_command``, ``learn`` and the memory functions; the core controller it
makes has the members of :class:`ilc_ros.systems.base.LearningCore`. Subclasses use only the
public members here: :meth:`on_sample`, :meth:`reject_sample`, :meth:`advance`,
:meth:`publish_report`, :attr:`ctrl`, :attr:`stats`, :attr:`pending_refs`.

Lifecycle (``rclpy.lifecycle``; ``ros2 lifecycle`` works on every controller): the parameters
are declared at construction; *configure* opens the memory and creates the topics, services
and timers (``create_io`` included); *activate* routes the samples to the learning controller
(learning from the next trial); *deactivate* ends the running trial safely (not learned from)
and answers every sample with :meth:`stop_command` until activated again, the memory kept;
*cleanup* destroys what configure created; *shutdown* also ends the node (``done``). Every
state is announced on ``ilc/controller_state`` (latched): the plant starts trials only while
it is active, and aborts the running one when it is deactivated. With
``managed`` false (the default, ``ros2 run``) the node configures and activates itself at
construction; with ``managed:=true`` it waits unconfigured for a lifecycle manager.

Sim time: the node's clock is ROS time set from the stamp of the last sample answered
(:func:`ilc_ros.ros.node.use_sample_time`, :meth:`TrialControllerNode.get_clock`), not from
``/clock``, which the plant publishes with the same time at every sample: one message per
sample less to take. ``use_sim_time`` given as a parameter: rclpy's /clock or wall time.

Parameters (``ParamSpec.applies``): a row set while running takes effect at the next trial
(:meth:`before_trial` hands the changes to :meth:`apply_parameters`) and is reported as
``<node>/parameters`` on ilc/metrics with that trial's ``start_ns`` and iteration.
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from lifecycle_msgs.msg import State
from rclpy.clock import ClockType
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.serialization import deserialize_message
from rclpy.time import Time
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ilc_ros import interface
from ilc_ros.core.errors import IlcError
from ilc_ros.core.trials import MemoryStore, StopTrial, TrialRouter
from ilc_ros.ros import cdr
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import entities
from ilc_ros.ros import qos
from ilc_ros.ros.diagnostics import Diagnostics
from ilc_ros.ros.node import destroyed_on_error, freeze_gc, steady_timer, use_sample_time
from ilc_ros.ros.parameters import applied_values, ParameterTable

OK, WARN, ERROR = DiagnosticStatus.OK[0], DiagnosticStatus.WARN[0], DiagnosticStatus.ERROR[0]

__all__ = ['StopTrial', 'TrialControllerNode']


class TrialControllerNode(LifecycleNode):
    """Base of the learning-controller nodes; see the module docstring."""

    SYSTEM = None                  # the SystemSpec of the subclass
    ROLE = 'controller'
    #: ``{name: (applies, why)}``: rows this node applies otherwise than its table says.
    PARAM_APPLIES = {}

    @destroyed_on_error
    def __init__(self, **kwargs):
        spec = self.SYSTEM.node(self.ROLE)
        super().__init__(spec.executable, **kwargs)
        self._clock_ns = None            # the sample time the node's clock was set to last
        self._sample_time = use_sample_time(self)   # sim time from the samples answered
        self.params = ParameterTable(self, spec.table, self.cross_check,
                                     on_change=self._params_changed,
                                     applies=self.PARAM_APPLIES)
        self.done = False
        self.exit_code = 0
        self._reset_requested = False
        self.router = None             # made by configure (the lifecycle's or the start-up's)
        self.memory = None
        self._made = None              # what configure created (destroyed by cleanup)
        self._params_report = None     # (iteration, changes) applied at the last trial start
        self._setup_changes = {}
        self._configure_error = None
        # Latched, in every state: a plant runs trials only while this says active.
        self.pub_state = self.create_publisher(State, interface.CONTROLLER_STATE, qos.LATCHED)
        self._announce(State.PRIMARY_STATE_UNCONFIGURED, 'unconfigured')
        entities.start(self)

    def get_clock(self):
        """Return the node's clock; on sample time (the default), set to the last sample answered.

        The controller's sim time is the stamp of the last sample it answered (the plant
        publishes ``/clock`` with the same time at every sample, but the controller does not
        subscribe it: one message less to take per sample); it is set here, when the clock is
        read (diagnostics, reports), not at every sample. ``use_sim_time`` given: rclpy's
        /clock or wall time.
        """
        clock = super().get_clock()
        router = self.__dict__.get('router')
        if self.__dict__.get('_sample_time') and router is not None:
            stamp = router.last_answered
            if stamp is not None and stamp != self._clock_ns:
                self._clock_ns = stamp
                clock.set_ros_time_override(Time(nanoseconds=stamp,
                                                 clock_type=ClockType.ROS_TIME))
        return clock

    def _announce(self, state_id, label):
        """Publish the lifecycle state the node is in (or enters) on ilc/controller_state."""
        self.pub_state.publish(State(id=state_id, label=label))

    def _configure(self):
        """Load the memory; create the protocol's topics, services and timers (configure)."""
        self.router = TrialRouter(self, self.get_logger(), self.params,
                                  names=(self.SYSTEM.sample_topic, interface.REFERENCE))
        self.store = MemoryStore(self.params['memory_path'], self.params['memory_mode'],
                                 self.load_memory_file, self.save_memory_file)
        self.memory = self.store.open()
        if self.memory is None and self.params['memory_path']:
            self.get_logger().info(f'no memory at {self.params["memory_path"]}: starting from '
                                   'scratch')
        elif self.memory is not None:
            self.get_logger().info(f'resuming from {self.params["memory_path"]}: '
                                   f'{self.memory.n_completed} trials learned, next iteration '
                                   f'{self.memory.iteration}')
        self.pub_metrics = self.create_publisher(DiagnosticArray, interface.METRICS,
                                                 qos.PER_TRIAL)
        self.pub_values = self.create_publisher(Float64MultiArray, interface.METRICS_VALUES,
                                                qos.PER_TRIAL)
        self.diagnostics = Diagnostics(self, self.SYSTEM.name, self._diagnostic_state)
        self.create_io()
        self._ref_cache = None         # (CDR bytes after the stamp, (dt_ns, Reference))
        self.create_subscription(JointTrajectory, interface.REFERENCE, self._on_raw_reference,
                                 qos.REFERENCE_READER, raw=True)
        self.create_subscription(DiagnosticArray, interface.TRIAL_STATUS, self._on_status,
                                 qos.PER_TRIAL_READER)
        self.create_service(Trigger, '~/save_memory', self._srv_save)
        self.create_service(Trigger, '~/reset_memory', self._srv_reset)
        steady_timer(self, 0.05, self.router.tick)
        steady_timer(self, 0.05, self._report_parameters)

    # ---------------------------------------------------------------- what subclasses read
    @property
    def ctrl(self):
        """Return the core controller (None until the first trial's reference)."""
        return self.router.ctrl

    @property
    def stats(self):
        """Return the counters: learned, discarded, commands, rejected_samples, ignored_*."""
        return self.router.stats

    @property
    def pending_refs(self):
        """Return the references waiting to become a trial: ``{start_ns: (dt_ns, Ref)}``."""
        return self.router.pending_refs

    @property
    def trial(self):
        """Return the active trial: ``{start_ns, dt_ns, n, end_ns}``, or None."""
        return self.router.trial

    @property
    def awaiting(self):
        """Return the closed trial waiting for the plant's verdict, or None."""
        return self.router.awaiting

    @property
    def ahead(self):
        """Return the samples of the running trial held ahead of the awaited one."""
        return self.router.ahead

    @property
    def last_rejection(self):
        """Return why the last sample was rejected."""
        return self.router.last_rejection

    @property
    def last_stop(self):
        """Return why commanding stopped last (``compute`` raised StopTrial)."""
        return self.router.last_stop

    def on_sample(self, stamp, sample):
        """Route a parsed, valid sample stamped ``stamp`` (ns) to its trial."""
        self.router.on_sample(stamp, sample)

    def reject_sample(self, why):
        """Count and log a sample that could not be parsed."""
        self.router.reject(why)

    def advance(self):
        """Let the trial machinery move on (after something ``ready_for_trials`` waits for)."""
        self.router.pump()

    # ---------------------------------------------------------------- system hooks
    def cross_check(self, values):
        """Cross-parameter check (reason or None)."""
        return None

    def params_changed(self, names):
        """React to accepted parameter changes (only once configured)."""

    def apply_parameters(self, changes):
        """Apply the changes ``{name: value}`` accepted since the last trial, at its start.

        Called just before a trial starts (the core controller exists, no trial runs);
        :meth:`params_changed` has run for each of them already.
        """

    def log_ready(self):
        """Log that the controller is configured (what it runs with)."""

    def create_io(self):
        """Create the command publisher(s) and the sample subscription(s)."""
        raise NotImplementedError

    def parse_reference(self, msg):
        """Return ``(start_ns, dt_ns, Reference)`` of a reference message.

        A function of the message (and of settings fixed at start-up): a reference whose bytes
        differ from the last parsed one only in the header stamp (the next trial of the same
        trajectory) is not deserialized and parsed again; its ``(dt_ns, Reference)`` is reused.
        """
        raise NotImplementedError

    def load_memory_file(self, path):
        """Read a memory file (MemoryFileError if unusable)."""
        raise NotImplementedError

    def save_memory_file(self, memory, path):
        """Write a memory file atomically."""
        raise NotImplementedError

    def new_memory(self, reference):
        """Return an empty memory for this reference."""
        raise NotImplementedError

    def make_controller(self, reference, memory):
        """Build the core controller resuming from ``memory`` (MemoryFileError if unfit)."""
        raise NotImplementedError

    def compute(self, k, sample):
        """Return the command for sample k (IlcError: reject the sample; StopTrial: stop)."""
        raise NotImplementedError

    def publish_command(self, stamp, command):
        """Publish a command stamped like the sample it answers."""
        raise NotImplementedError

    def learn(self, record, start_ns):
        """Learn from a confirmed trial: update the core and the memory; return the figures.

        The figures (a dict of numbers and lists) are published by the base as the
        ``<node>/iteration`` status and on ``ilc/metrics_values``.
        """
        raise NotImplementedError

    def after_setup(self):
        """Run once the controller exists (e.g. report convergence conditions)."""

    def ready_for_trials(self):
        """Whether everything needed before the first trial has arrived (e.g. camera info)."""
        return True

    def stop_command(self):
        """Return the command answering samples of a trial that ``compute`` stopped."""
        raise NotImplementedError

    # ---------------------------------------------------------------- router owner
    def setup_controller(self, reference):
        """First trial: the memory (new or checked) and the core controller."""
        if self.memory is None:
            self.memory = self.new_memory(reference)
        self._setup_changes = self.params.take_changes()    # built with them: from trial 1
        ctrl = self.make_controller(reference, self.memory)
        self.router.ctrl = ctrl
        self.after_setup()
        freeze_gc()
        return ctrl

    def halt(self, reason):
        """Stop with exit code 2: a memory or settings unfit for the reference."""
        self.get_logger().error(f'{reason}. The memory file {self.params["memory_path"]} is '
                                'left untouched; stopping.')
        self.done, self.exit_code = True, 2

    def before_trial(self):
        """Apply a memory reset requested while no trial could take it, and new parameters."""
        if self._params_report is not None:
            self._report_parameters()       # still pending: the trial they ran in is ending
        if self._reset_requested:
            self._apply_reset()
        changes = self.params.take_changes()
        if changes:
            self.apply_parameters(changes)
        changes = {**self._setup_changes, **changes}
        self._setup_changes = {}
        if changes:
            self._params_report = (self.ctrl.iteration, applied_values(changes))

    def trial_stopped(self, stamp, values):
        """Publish the ``<node>/stop`` report."""
        self.publish_report(stamp, interface.STOP, values['reason'], values, level=ERROR)

    def trial_confirmed(self, record, start_ns):
        """Learn, save the memory, publish the iteration's figures."""
        figures = self.learn(record, start_ns)
        if figures is not None and not isinstance(figures, dict):
            raise TypeError(f'{type(self).__name__}.learn must return a dict of figures (or '
                            f'None); got {type(figures).__name__}')
        try:
            self.store.save(self.memory)
        except OSError as exc:
            self.get_logger().error(f'could not save the memory: {exc}')
        self._publish_iteration(record, start_ns, figures or {})
        freeze_gc()                    # no collection of what learning left pauses a sample

    # ---------------------------------------------------------------- reporting
    def publish_report(self, stamp_ns, kind, message, values, level=OK):
        """Publish a ``<node>/<kind>`` status on ilc/metrics (values as JSON)."""
        self.pub_metrics.publish(conv.diagnostic_msg(stamp_ns, [
            (level, interface.status_name(self.get_name(), kind), message, self.SYSTEM.name,
             values)]))
        self.diagnostics.report(level, kind, message, values, stamp_ns)

    def _diagnostic_state(self):
        """Return the heartbeat's ``(level, message, values)`` (see ilc_ros.ros.diagnostics)."""
        stats = self.stats
        values = {'learned': stats['learned'], 'discarded': stats['discarded'],
                  'commands_published': stats['commands'],
                  'rejected_samples': stats['rejected_samples']}
        if self.done and self.exit_code:
            return ERROR, 'stopped with an error (see the log)', values
        if self.ctrl is None:
            return OK, 'waiting for the first reference', values
        values['iteration'] = self.ctrl.iteration
        if self.last_stop is not None and self.router.stopped:
            return WARN, f'commanding stopped this trial: {self.last_stop}', values
        return OK, f'iteration {self.ctrl.iteration}', values

    def _publish_iteration(self, record, start_ns, figures):
        values = {'iteration': record.iteration, 'start_ns': start_ns, **figures,
                  'commands_published': self.stats['commands'],
                  'rejected_samples': self.stats['rejected_samples'],
                  'ignored_references': self.stats['ignored_references'],
                  'ignored_statuses': self.stats['ignored_statuses']}
        self.publish_report(start_ns, interface.ITERATION, f'iteration {record.iteration}',
                            values)
        self.pub_values.publish(conv.metrics_values_msg(values))

    # ---------------------------------------------------------------- memory
    def _srv_save(self, request, response):
        if not self.params['memory_path']:
            response.success, response.message = False, 'memory_path is empty: nothing to save to'
        elif self.memory is None:
            response.success, response.message = False, 'nothing learned yet'
        else:
            try:
                self.store.save(self.memory)
                response.success = True
                response.message = (f'saved {self.memory.n_completed} trials to '
                                    f'{self.params["memory_path"]}')
            except OSError as exc:
                response.success, response.message = False, f'save failed: {exc}'
        return response

    def _srv_reset(self, request, response):
        note = ''
        try:
            backup = self.store.backup()
            if backup:
                note = f'; the old memory was kept as {backup}'
            # Nothing learned before the reset may come back: drop the trial waiting for its
            # status and the running one (neither is learned from), then reset at once.
            self.router.drop_all('the memory was reset during it')
            self._apply_reset()
        except OSError as exc:
            response.success, response.message = False, f'reset failed: {exc}'
            self.get_logger().error(response.message)
            return response
        response.success = True
        response.message = 'memory reset: nothing learned from the next trial on, iteration 1' \
            + note
        self.get_logger().warning(response.message)
        return response

    def _apply_reset(self):
        self._reset_requested = False
        if self.ctrl is not None:
            self.ctrl.reset()
            self.memory = self.new_memory(self.ctrl.reference)
            self.store.save(self.memory)
        else:
            self.memory = None

    # ---------------------------------------------------------------- ROS inputs
    def _on_raw_reference(self, data):
        """Take the reference's CDR bytes: parse them, unless only the stamp changed.

        At 1 kHz a 6 s reference costs about 76 ms to deserialize and 30 ms to parse, which a
        realtime trial spends without commands; the next trial's is the same but its stamp.
        """
        data = bytes(data)
        cached = self._ref_cache
        if cached is not None and data[12:] == cached[0] and data[:4] == cdr.ENCAPSULATION:
            self.router.on_reference(cdr.stamp_of(data), *cached[1])
            return
        try:
            msg = deserialize_message(data, JointTrajectory)
        except Exception as exc:        # noqa: B902 -- rclpy raises several kinds
            self.router.ignore_reference(f'undecodable ({exc})')
            return
        parsed = self._on_reference(msg)
        if parsed is not None and data[:4] == cdr.ENCAPSULATION:
            self._ref_cache = (data[12:], parsed)

    def _on_reference(self, msg):
        try:
            start_ns, dt_ns, reference = self.parse_reference(msg)
        except IlcError as exc:
            self.router.ignore_reference(str(exc))
            return None
        self.router.on_reference(start_ns, dt_ns, reference)
        return dt_ns, reference

    def _on_status(self, msg):
        for status in msg.status:
            if interface.status_kind(status.name) != interface.TRIAL:
                continue
            values = conv.parse_values(status)
            self.router.on_status(values.get('start_ns'), conv.status_level(status) == OK,
                                  status.message,
                                  foreign=status.hardware_id != self.SYSTEM.name)

    def _report_parameters(self):
        """Publish ``<node>/parameters``: what was applied from the running trial on."""
        if self._params_report is None or self.trial is None:
            return
        (iteration, changes), self._params_report = self._params_report, None
        start = self.trial['start_ns']
        self.get_logger().info(f'from iteration {iteration} (trial at {start} ns) on: '
                               f'{changes}')
        self.publish_report(start, interface.PARAMETERS,
                            f'parameters applied from iteration {iteration} on',
                            {'start_ns': start, 'iteration': iteration, 'parameters': changes})

    @property
    def active(self):
        """Whether samples go to the learning controller (configured, not inactive)."""
        return self.router is not None and 'on_sample' not in self.__dict__

    def _params_changed(self, names):
        if self.router is not None:
            self.params_changed(names)

    # ---------------------------------------------------------------- lifecycle
    def on_configure(self, state):
        """Lifecycle configure: load the model and the memory, create topics and services."""
        if entities.configure(self, self._configure, self._forget) != \
                TransitionCallbackReturn.SUCCESS:
            return TransitionCallbackReturn.FAILURE
        self.on_sample = self._inactive_sample          # until activated
        self._announce(State.PRIMARY_STATE_INACTIVE, 'inactive')
        self.log_ready()
        return TransitionCallbackReturn.SUCCESS

    def _forget(self):
        self.router = None

    def on_activate(self, state):
        """Lifecycle activate: answer samples with the learning controller, run trials."""
        self.__dict__.pop('on_sample', None)
        if self.ctrl is not None and not self.ctrl.in_trial:
            # The trial that ran while inactive is over: the next reference starts afresh.
            self.router.trial = None
        self._announce(State.PRIMARY_STATE_ACTIVE, 'active')
        self.get_logger().info('active: learning from the next trial')
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        """Lifecycle deactivate: end the running trial safely (stop command), keep the memory."""
        self._deactivate('the controller was deactivated during it')
        return TransitionCallbackReturn.SUCCESS

    def _deactivate(self, why):
        if not self.active:
            return
        # First the state (the plant aborts the running trial), then the stop commands.
        self._announce(State.PRIMARY_STATE_INACTIVE, 'inactive')
        self.on_sample = self._inactive_sample
        if self.ctrl is not None and self.ctrl.in_trial:
            self.router.discard(why)
        self.get_logger().info('inactive: every sample is answered with the stop command; the '
                               'memory is kept')

    def _inactive_sample(self, stamp, sample):
        """Answer a sample while not active: the stop command (zero), nothing learned."""
        self.publish_command(stamp, self.stop_command())
        refs = self.router.pending_refs
        if len(refs) > 1:               # trials that ran while inactive: only the latest counts
            for start in sorted(refs)[:-1]:
                del refs[start]

    def on_cleanup(self, state):
        """Lifecycle cleanup: forget the controller and the memory (saved), destroy the topics."""
        self._release()
        self._announce(State.PRIMARY_STATE_UNCONFIGURED, 'unconfigured')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        """Lifecycle shutdown: stop safely, release everything; the process then exits."""
        self._deactivate('the controller was shut down during it')
        self._release()
        self._announce(State.PRIMARY_STATE_FINALIZED, 'finalized')
        self.done = True
        return TransitionCallbackReturn.SUCCESS

    def _release(self):
        self.close()
        if self._made is not None:
            self._made.destroy()
        self.__dict__.pop('on_sample', None)
        self.router = None
        self.memory = None

    def close(self):
        """Nothing to flush: the memory is saved after every learned trial."""
