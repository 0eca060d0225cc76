"""The trial machinery every plant simulator shares (lockstep/realtime, time slots, status).

A system's plant subclasses :class:`TrialPlantNode` and provides the physics and the messages:
``configure`` (from the parameter snapshot), ``reset_trial``, ``reference_msg``,
``publish_state``, ``parse_command``, ``apply_command``, ``zero_command`` and ``trial_values``.

Protocol (the same for every system, see :mod:`ilc_ros.interface`): ``/clock`` at every sample,
the reference at every trial start (``ilc/reference``), ``<node>/trial`` OK/ERROR on
``ilc/trial_status`` at every trial end and ``<node>/run`` when the run ends. Trial i owns the
time slot [start_i, start_i + t_f]; trial i + 1 starts one sample after it.

A controller that announces its lifecycle state on ``ilc/controller_state`` (every ilc_ros
controller does) is waited for: no trial starts while it is not ``active``, and the running
trial is aborted when it stops being active (not counted towards ``max_consecutive_aborts``:
deactivating is deliberate). A controller that announces nothing is not waited for.

Commands are matched by stamp before anything else: a command stamped for a sample that is not
the one awaited (another trial, off the grid, a sample that does not exist) is ignored, counted
(``ignored_commands`` in the trial status) and logged at most once a second; it never moves the
plant and never aborts the trial. A bad command (NaN/Inf, wrong names or lengths) stamped for
the awaited sample aborts the trial safely. Whatever the command, the actuator limits hold.

Parameters set while running are applied at the next trial start (``configure`` again) and
listed as ``parameters`` in that trial's status; ``n_trials`` raised after the run ended
resumes it (unless ``exit_when_done``). Rows that would break the loop (``t_f``, ``dt``, what
shapes the reference) are start-only: the set is refused with the reason.
"""

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from lifecycle_msgs.msg import State
import numpy as np
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from ilc_ros import interface
from ilc_ros.core.errors import IlcError
from ilc_ros.ros import cdr
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.ros.diagnostics import Diagnostics, WARN
from ilc_ros.ros.node import (destroyed_on_error, freeze_gc, LogRate, message_class,
                              steady_timer, SteadyTicker)
from ilc_ros.ros.parameters import applied_values, ParameterTable

OK, ERROR = DiagnosticStatus.OK[0], DiagnosticStatus.ERROR[0]


def slot_cross_check(v):
    """Check that t_f is a whole number of samples and dt a whole number of nanoseconds."""
    n = round(v['t_f'] / v['dt'])
    if abs(n * v['dt'] - v['t_f']) > 1e-9 * max(1.0, v['t_f']):
        return f't_f ({v["t_f"]} s) must be a whole number of samples dt ({v["dt"]} s)'
    if abs(round(v['dt'] * 1e9) - v['dt'] * 1e9) > 1e-3:
        return f'dt ({v["dt"]} s) must be a whole number of nanoseconds'
    return None


class TrialPlantNode(Node):
    """Base of the plant simulators; see the module docstring."""

    SYSTEM = None                  # the SystemSpec of the subclass (topic names and types)
    ROLE = 'plant'
    # A per-trial reference can pass 512 KB (kuc1991 at 1 kHz: 672 KB; a long or fine
    # trajectory of many joints), so a plant's process gets the large-message Fast DDS profile
    # (ilc_ros.ros.dds; applied by ilc_ros.ros.node.run).
    LARGE_MESSAGES = True
    # Realtime: step the plant as soon as the command for the current sample arrives, so that
    # the tick only publishes (the result is the same: the tick would step with that command);
    # not when the tick is due within PRESTEP_MARGIN_NS (the step would delay the tick).
    PRESTEP = True
    PRESTEP_MARGIN_NS = 300_000
    # Realtime: a trial's clock starts when the command for its first sample arrives (the
    # robot holds still at the start until the controller is ready: its set-up, the first
    # reference's parsing, the learning update of the trial before), or after command_timeout
    # without one; its ticks then run on a grid from that moment.
    ARMED_START = True

    @destroyed_on_error
    def __init__(self, **kwargs):
        spec = self.SYSTEM.node(self.ROLE)
        super().__init__(spec.executable, **kwargs)
        self.params = ParameterTable(self, spec.table, self.cross_check,
                                     on_change=self._params_changed)
        self.pub_clock = self.create_publisher(Clock, interface.CLOCK, qos.STREAM)
        self._clock_bytes = cdr.clock_bytes
        self.pub_ref = self.create_publisher(JointTrajectory, interface.REFERENCE,
                                             qos.REFERENCE)
        self.pub_status = self.create_publisher(DiagnosticArray, interface.TRIAL_STATUS,
                                                qos.PER_TRIAL)
        self.diagnostics = Diagnostics(self, self.hardware_id, self._diagnostic_state)
        self.create_publishers()
        self.command_topic = self.SYSTEM.command_topic
        command_type = message_class(self.SYSTEM.topic_type(self.command_topic))
        decoder = self.command_decoder()
        if decoder is None and command_type is JointState:
            decoder = cdr.JointStateDecoder()
        self._read_command = None      # made by _configure (command_reader)
        if decoder is not None:            # the serialized bytes (ilc_ros.ros.cdr)
            self._decode_command = decoder
            self.create_subscription(command_type, self.command_topic,
                                     self._on_raw_command, qos.STREAM, raw=True)
        else:
            self.create_subscription(command_type, self.command_topic, self._on_command,
                                     qos.STREAM)
        self.controller_state = None   # the controller's announced lifecycle State, if any
        self._waiting_for = None       # the controller state a trial start waits on (logged)
        self.create_subscription(State, interface.CONTROLLER_STATE, self._on_controller_state,
                                 qos.LATCHED_READER)
        self.done = False
        self.exit_code = 0
        self.trial = 0                 # number of the running (or last) trial, 1-based
        self.n_complete = 0
        self.n_aborted = 0
        self.consecutive_aborts = 0
        self.n_states = 0              # samples published
        self.n_commands = 0            # valid commands received for an awaited sample
        self.n_ignored = 0             # commands ignored (not for the awaited sample), all trials
        self.next_start_ns = 0
        self.k = None                  # sample published last in the running trial
        self.stats = {}
        self.last_abort_reason = None
        self.last_ignored = None
        self._log_due = LogRate(1.0)   # ignored commands: logged at most once a second
        self.run_stopped = None        # why the run was stopped early, if it was
        self._params_applied = None    # parameters applied from the running trial on
        self._run_finished = False
        self._configure()
        self._t_wait_start = time.monotonic()
        self._ready_since = None       # when the start conditions were first met
        self._t_published = None
        self._t_sample = None          # when the current sample was first published
        self._resent = None            # start of the trial whose sample 0 was sent again
        self._held = None              # realtime: latest command (stamp_ns, command)
        self._stepped = None           # realtime: the held command applied ahead (see PRESTEP)
        self._armed = True             # realtime: the trial's ticks run (see ARMED_START)
        self._ref_bytes = None         # (message, its CDR bytes): the reference as published
        self._watch = steady_timer(self, 0.05, self._watchdog)
        self._tick_timer = None
        self._tick_period = None
        self._tick_times = []
        c = self._config
        self.get_logger().info(
            f'plant ready: mode {c["mode"]}, dt {c["dt"]} s, t_f {c["t_f"]} s, '
            f'{c["n_trials"]} trials; waiting for {c["min_subscribers"]} subscriber(s) on '
            f'{self.resolve_topic_name(self.start_topic())}')

    # ---------------------------------------------------------------- system hooks
    def cross_check(self, values):
        """Cross-parameter check (reason or None); the time-slot checks by default."""
        return slot_cross_check(values)

    def create_publishers(self):
        """Create the system's publishers."""

    def start_topic(self):
        """Return the topic whose subscribers must be there before the first trial.

        The system's sample topic (its spec) unless a plant says otherwise.
        """
        return self.SYSTEM.sample_topic

    def start_ready(self):
        """Whether the rest of the graph a system needs is there (with the subscribers)."""
        return True

    def configure(self, p):
        """Build the reference (``self.reference``, with ``n_samples``) and the plant."""
        raise NotImplementedError

    def reset_trial(self, trial):
        """Put the plant at the start of trial number ``trial``."""
        raise NotImplementedError

    def reference_msg(self, start_ns):
        """Return the reference message of a trial starting at ``start_ns``.

        A plant returning the same message object again (cached, its stamp set) must have
        changed nothing else in it: the base then publishes the bytes it serialized the first
        time with the new stamp written into them (a 1 kHz, 6 s reference takes 30-80 ms to
        serialize).
        """
        raise NotImplementedError

    def publish_state(self, ns):
        """Publish the sample at sim time ``ns``."""
        raise NotImplementedError

    def command_decoder(self):
        """Return a decoder of the command's CDR bytes, or None (JointState: the shared one).

        A decoder turns the bytes into an object with the message's ``header.stamp`` and what
        :meth:`parse_command` reads (IlcError: undecodable, the command is ignored); the
        command topic is then subscribed raw. None: rclpy's messages (JointState's decoder).
        """
        return None

    def command_reader(self):
        """Return a fast reader of the command's CDR bytes, or None (the default: none).

        ``reader(data)`` returns ``(stamp_ns, command)`` for a command that is valid as it
        stands (what :meth:`parse_command` would return), or None for any other: that message
        then takes the general path (the decoder and :meth:`parse_command`). For JointState
        commands, :meth:`joint_command_reader`. Asked again after each :meth:`configure`.
        """
        return None

    @staticmethod
    def joint_command_reader(names, field='effort', floats=False):
        """Return a :meth:`command_reader` of JointState commands: ``field`` of ``names``.

        The command is what ``parse_joint_state(msg, names, (field,), 'command')[1][field]``
        returns (:class:`ilc_ros.ros.cdr.JointStateReader`); with ``floats``, as a tuple of
        Python floats (the same values).
        """
        read = cdr.JointStateReader(names, (field,), floats=floats)

        def reader(data):
            got = read(data)
            return None if got is None else (got[0], got[1][0])
        return reader

    def parse_command(self, msg):
        """Return the command of a message stamped for the awaited sample (IlcError if bad)."""
        raise NotImplementedError

    def apply_command(self, command):
        """Hold ``command`` over one sample; raise IlcError to abort the trial."""
        raise NotImplementedError

    def zero_command(self):
        """Return the command used in realtime mode before any has arrived."""
        raise NotImplementedError

    def trial_values(self):
        """Return extra values for the trial status (e.g. the payload)."""
        return {}

    @property
    def config(self):
        """Return the parameter snapshot the running (or next) trial uses (``{name: value}``)."""
        return self._config

    @property
    def hardware_id(self):
        """Return the ``hardware_id`` of the statuses: the system's name."""
        return self.SYSTEM.name

    # ---------------------------------------------------------------- configuration
    def _params_changed(self, names):
        self._config_stale = True
        if 'n_trials' in names and self._run_finished and self.run_stopped is None \
                and not self._config['exit_when_done']:
            # More trials after the run ended: resume it (its run status comes again at the end).
            self._run_finished = False
            self.get_logger().info(f'n_trials {self.params["n_trials"]}: resuming after trial '
                                   f'{self.trial}')

    def _configure(self):
        """Snapshot the parameters; called at start-up and at trial boundaries."""
        p = dict(self.params.values)
        self.configure(p)
        self._read_command = self.command_reader()     # of this configuration's names
        self._config = p
        self._config_stale = False
        self.dt_ns = conv.seconds_to_ns(p['dt'])

    # ---------------------------------------------------------------- trial flow
    def _matched(self):
        """Whether DDS has matched every reader the graph knows of the reference, status, state.

        The graph (count_subscribers) can know a reader before DDS has matched it; a per-trial
        message published in between would reach it only as the latest of a depth-1 history.
        """
        state = self.resolve_topic_name(self.start_topic())
        pubs = [self.pub_ref, self.pub_status]
        pubs += [p for p in self.publishers if p.topic_name == state]
        return all(p.get_subscription_count() >= self.count_subscribers(p.topic_name)
                   for p in pubs)

    @property
    def waiting_for_controller(self):
        """Return the controller state a trial start waits on (``'inactive'``, ...), or None."""
        return None if self._waiting_for == 'announced' else self._waiting_for

    def controller_active(self):
        """Whether a trial may start as far as the controller's announced state goes.

        True when no controller announces its state (one that knows nothing of it), or when
        the one announcing is active; False while its latched state is still on the way.
        """
        if self.count_publishers(interface.CONTROLLER_STATE) == 0:
            ok, label = True, None
        elif self.controller_state is None:
            ok, label = False, 'announced'
        else:
            ok = self.controller_state.id == State.PRIMARY_STATE_ACTIVE
            label = self.controller_state.label
        if ok:
            if self._waiting_for is not None:
                self.get_logger().info('the controller is active: trials go on')
            self._waiting_for = None
        elif label != self._waiting_for:
            self._waiting_for = label
            if label != 'announced':
                infos = self.get_publishers_info_by_topic(
                    self.resolve_topic_name(interface.CONTROLLER_STATE))
                who = ' '.join(sorted('/'.join((i.node_namespace.rstrip('/'), i.node_name))
                                      for i in infos)) or '<controller>'
                steps = 'configure, then activate' if label == 'unconfigured' else 'activate'
                self.get_logger().info(
                    f'the controller is {label}: trial {self.trial + 1} waits until it is '
                    f'active (ros2 lifecycle set {who} {steps})')
        return ok

    def _on_controller_state(self, msg):
        self.controller_state = msg
        if self.k is not None and msg.id != State.PRIMARY_STATE_ACTIVE:
            self._end_trial(f'the controller became {msg.label}', deliberate=True)

    def _ready_to_start(self):
        if not self.controller_active():
            return False
        want = self._config['min_subscribers']
        have = self.count_subscribers(self.start_topic())
        # The command topic's subscribers (this plant, a recorder) must be known as well, and a
        # short grace lets the other nodes match each other before the first sample.
        if have >= want and (want == 0 or (
                self.start_ready()
                and self.count_publishers(self.command_topic) > 0
                and self.count_subscribers(self.command_topic) >= want
                and self._matched())):
            now = time.monotonic()
            if self._ready_since is None:
                self._ready_since = now
            return want == 0 or now - self._ready_since >= 0.5
        timeout = self._config['startup_timeout']
        if timeout > 0 and time.monotonic() - self._t_wait_start > timeout:
            self.get_logger().warning(
                f'starting after {timeout} s with {have} of {want} subscribers')
            return True
        return False

    def _start_trial(self):
        if self._config_stale:
            changes = self.params.take_changes()
            try:
                self._configure()
            except (IlcError, OSError) as exc:
                self.get_logger().error(f'new parameters not applied ({exc}); keeping the '
                                        'previous ones')
                self._config_stale = False
            else:
                self._params_applied = applied_values(changes)
                self.get_logger().info(f'from trial {self.trial + 1} on: '
                                       f'{self._params_applied}')
        cfg = self._config
        if self._tick_timer is not None and (cfg['mode'] != 'realtime'
                                             or self._tick_period != cfg['dt']):
            self._tick_timer.cancel()          # mode or dt changed: no stale wall timer
            self._tick_timer = None
        if cfg['n_trials'] and self.trial >= cfg['n_trials']:
            self._finish_run()
            return
        self.trial += 1
        self.start_ns = self.next_start_ns
        self.n_samples = self.reference.n_samples
        self.stats = {'late_commands': 0, 'missing_commands': 0, 'saturated_samples': 0,
                      'ignored_commands': 0}
        try:
            self.reset_trial(self.trial)
        except IlcError as exc:
            self.k = 0
            self._end_trial(f'cannot start: {exc}', start_next=False)   # the watchdog retries
            return
        self.pub_ref.publish(self._reference_bytes(self.reference_msg(self.start_ns)))
        self.k = 0
        self._held = None
        self._stepped = None
        self._armed = not (self.ARMED_START and cfg['mode'] == 'realtime')
        freeze_gc()                    # what the set-up allocated: out of the collector's way
        self._publish_sample()
        if cfg['mode'] == 'realtime' and self._tick_timer is None:
            self._tick_period = cfg['dt']
            self._tick_timer = SteadyTicker(self, cfg['dt'], self._tick)

    def _reference_bytes(self, msg):
        """Return the CDR bytes of the reference message (see :meth:`reference_msg`)."""
        cached = self._ref_bytes
        if cached is None or cached[0] is not msg:
            cached = self._ref_bytes = (msg, serialize_message(msg))
            return cached[1]
        return cdr.restamp(cached[1], conv.stamp_ns(msg.header.stamp))

    def _sample_ns(self, k):
        return self.start_ns + k * self.dt_ns

    def _publish_sample(self, again=False):
        ns = self._sample_ns(self.k)
        self.publish_state(ns)
        # /clock after the sample (the controller's answer goes first), and only to matched
        # readers: the topic is volatile, so a publish that no reader matched delivers nothing
        # (and costs more than the count; the trial controllers take their time from the
        # samples; the recorder and jiang2002_features read it).
        if self.pub_clock.get_subscription_count():
            self.pub_clock.publish(self._clock_bytes(ns))
        self.n_states += 1
        self._t_published = time.monotonic()
        if not again:
            self._t_sample = self._t_published

    def _step(self, command):
        """Apply a command and publish the next sample (or abort)."""
        try:
            self.apply_command(command)
        except IlcError as exc:
            self._end_trial(str(exc))
            return
        self.k += 1
        self._publish_sample()

    def _status(self, level, kind, message, values):
        return (level, interface.status_name(self.get_name(), kind), message, self.hardware_id,
                values)

    def _end_trial(self, reason=None, start_next=True, deliberate=False):
        last_ns = self._sample_ns(self.k)
        # Each trial owns the time slot [start, start + t_f]; the next starts one sample after
        # it, also after an abort, so no stamp of the next trial falls inside this one.
        self.next_start_ns = self._sample_ns(self.n_samples)
        values = {'trial': self.trial, 'start_ns': self.start_ns, 'end_ns': last_ns,
                  'samples': self.k + 1, 'n_samples': self.n_samples, **self.trial_values(),
                  **self.stats}
        if self._params_applied:       # parameters set since the last trial: from this one
            values['parameters'], self._params_applied = self._params_applied, None
        if reason is None:
            self.n_complete += 1
            self.consecutive_aborts = 0
            status = self._status(OK, interface.TRIAL, 'complete', values)
            self.get_logger().info(f'trial {self.trial} complete', throttle_duration_sec=5.0)
        else:
            self.n_aborted += 1
            self.consecutive_aborts += 0 if deliberate else 1
            values['reason'] = reason
            self.last_abort_reason = reason
            status = self._status(ERROR, interface.TRIAL, f'aborted: {reason}', values)
            self.get_logger().error(f'trial {self.trial} aborted at sample {self.k}: {reason}')
        self.k = None
        limit = self._config['max_consecutive_aborts']
        if reason is not None and limit and self.consecutive_aborts >= limit:
            self._finish_run(stopped=f'{self.consecutive_aborts} consecutive trials aborted '
                                     f'(max_consecutive_aborts {limit}); the last: {reason}',
                             with_status=(last_ns, status))
            return
        if self._config['n_trials'] and self.trial >= self._config['n_trials'] \
                and not self._config_stale:
            # The last trial's verdict and the run's travel in one message: the per-trial
            # topics keep only the latest message for late joiners.
            self._finish_run(with_status=(last_ns, status))
            return
        self._publish_status(last_ns, [status])
        if start_next and self.controller_active():
            self._start_trial()              # otherwise the watchdog starts it when it can

    def _finish_run(self, stopped=None, with_status=None):
        if self._run_finished:
            return
        values = {'trials': self.trial, 'complete': self.n_complete,
                  'aborted': self.n_aborted, 'states_published': self.n_states,
                  'commands_received': self.n_commands, 'ignored_commands': self.n_ignored}
        if stopped is None:
            status = self._status(OK, interface.RUN, 'done', values)
            self.get_logger().info(f'all {self.trial} trials ran ({self.n_complete} complete, '
                                   f'{self.n_aborted} aborted)')
        else:
            values['reason'] = stopped
            self.run_stopped = stopped
            status = self._status(ERROR, interface.RUN, f'stopped: {stopped}', values)
            self.get_logger().error(f'run stopped after {self.trial} trials: {stopped}')
            self.exit_code = 1
        statuses = [status] if with_status is None else [with_status[1], status]
        self._publish_status(self.next_start_ns, statuses)
        if self._tick_timer is not None:
            self._tick_timer.cancel()
        self.k = None
        self._run_finished = True
        if self._config['exit_when_done']:
            # Linger a moment (spinning) and let the subscribers (a recorder) acknowledge the
            # last verdict before exiting.
            self._exit_timer = steady_timer(self, 0.5, self._exit_after_ack)

    def _publish_status(self, ns, statuses):
        """Publish verdicts on ilc/trial_status and /diagnostics."""
        self.pub_status.publish(conv.diagnostic_msg(ns, statuses))
        self.diagnostics.forward(statuses, ns)

    def _diagnostic_state(self):
        """Return the heartbeat's ``(level, message, values)`` (see ilc_ros.ros.diagnostics)."""
        values = {'trial': self.trial, 'complete': self.n_complete, 'aborted': self.n_aborted,
                  'states_published': self.n_states, 'ignored_commands': self.n_ignored}
        if self.run_stopped is not None:
            return ERROR, f'run stopped: {self.run_stopped}', values
        if self._run_finished:
            return OK, f'run done: {self.n_complete} of {self.trial} trials complete', values
        if self.k is None and self._waiting_for not in (None, 'announced'):
            return OK, f'waiting: the controller is {self._waiting_for}', values
        if self.k is None and self.trial == 0:
            return OK, 'waiting for subscribers', values
        if self.consecutive_aborts:
            return WARN, f'trial {self.trial}: the last trial aborted: {self.last_abort_reason}', \
                values
        return OK, f'trial {self.trial} running', values

    def _exit_after_ack(self):
        from rclpy.duration import Duration
        self._exit_timer.cancel()
        self.pub_status.wait_for_all_acked(Duration(seconds=2.0))
        self.done = True

    # ---------------------------------------------------------------- callbacks
    def _watchdog(self):
        if self._run_finished:
            return
        if self.k is None:
            if self._ready_to_start():
                self._start_trial()
            return
        if self._config['mode'] == 'lockstep':
            waited = time.monotonic() - self._t_sample
            if self.k == 0 and waited > 0.5 * self._config['command_timeout'] \
                    and self._resent != self.start_ns:
                # A trial's first sample can be lost when a subscriber (e.g. a feature
                # extractor between plant and controller) matched late: send it once more.
                self._resent = self.start_ns
                self.get_logger().info(f'no command for sample {self.k} after {waited:.2f} s; '
                                       'publishing it again (normal when a subscriber matched '
                                       'late)')
                self._publish_sample(again=True)
                return
            if waited > self._config['command_timeout']:
                self._end_trial(f'no command for sample {self.k} (t = '
                                f'{self._sample_ns(self.k) / 1e9:.3f} s) within '
                                f'{self._config["command_timeout"]} s')

    def _ignore(self, stamp, why):
        self.n_ignored += 1
        if self.stats:
            self.stats['ignored_commands'] += 1
        self.last_ignored = f'command stamped {stamp} ns ignored: {why}'
        if self._log_due('command'):
            self.get_logger().warning(self.last_ignored + ' (logged at most once a second)')

    def _on_raw_command(self, data):
        read = self._read_command
        if read is not None:
            got = read(data)
            if got is not None:            # valid as it stands (command_reader)
                stamp, command = got
                if self._awaited(stamp):
                    self._take(stamp, command)
                return
        try:
            msg = self._decode_command(data)
        except IlcError as exc:
            self._ignore('?', f'undecodable ({exc})')
            return
        self._on_command(msg)

    def _on_command(self, msg):
        stamp = conv.stamp_ns(msg.header.stamp)
        if not self._awaited(stamp):
            return
        try:
            command = self.parse_command(msg)
        except IlcError as exc:
            if stamp == self._sample_ns(self.k):
                self._end_trial(f'rejected command for sample {self.k}: {exc}')
            else:
                self._ignore(stamp, f'late and invalid ({exc})')
            return
        self._take(stamp, command)

    def _awaited(self, stamp):
        """Whether a command stamped ``stamp`` is one to take (else it is ignored, counted)."""
        if self.k is None:
            self._ignore(stamp, 'no trial is running')
            return False
        expected = self._sample_ns(self.k)
        if self._config['mode'] != 'realtime':
            if stamp != expected:
                self._ignore(stamp, f'waiting for sample {self.k} at {expected} ns')
                return False
            return True
        offset = stamp - self.start_ns
        if offset < 0 or offset % self.dt_ns or stamp > expected:
            self._ignore(stamp, f'not a sample of the running trial up to sample {self.k} '
                                f'({self.start_ns}..{expected} ns, dt {self.dt_ns} ns)')
            return False
        return True

    def _take(self, stamp, command):
        """Act on a valid command for an awaited sample (see :meth:`_awaited`)."""
        self.n_commands += 1
        if self._config['mode'] == 'realtime':
            expected = self._sample_ns(self.k)
            if stamp < expected:
                self.stats['late_commands'] += 1
            if self._held is None or stamp > self._held[0]:
                self._held = (stamp, command)
                if not self._armed and stamp == expected:
                    self._arm()
                if stamp == expected and self.PRESTEP and self.k < self.n_samples - 1 and (
                        self._tick_timer is None or self._tick_timer.next_ns
                        - time.monotonic_ns() > self.PRESTEP_MARGIN_NS):
                    self._prestep(command)
            return
        if self.k == self.n_samples - 1:
            self._end_trial()
            return
        self._step(command)

    def _arm(self):
        """Realtime: start the trial's clock now (see ARMED_START): the first tick a dt away."""
        self._armed = True
        if self._tick_timer is not None:
            self._tick_timer.restart()

    def _tick(self):
        """Realtime mode: one sample period has passed (wall clock)."""
        if self.k is None or self._config['mode'] != 'realtime':
            return
        if not self._armed:
            if time.monotonic() - self._t_sample <= self._config['command_timeout']:
                return                 # waiting for the first command
            self._armed = True         # none came: the trial runs without it
        self._tick_times.append(time.monotonic())
        held = self._held
        if held is None or held[0] != self._sample_ns(self.k):
            self.stats['missing_commands'] += 1
        if self.k == self.n_samples - 1:
            self._end_trial()
            return
        stepped, self._stepped = self._stepped, None
        if stepped is not None:        # the held command, applied when it arrived
            if stepped:
                self._end_trial(stepped)
                return
            self.k += 1
            self._publish_sample()
            return
        self._step(held[1] if held is not None else self.zero_command())

    def _prestep(self, command):
        """Realtime: apply the current sample's command now; the tick publishes the result.

        An error is kept for the tick, which aborts the trial with it as it would have.
        """
        try:
            self.apply_command(command)
        except IlcError as exc:
            self._stepped = str(exc)
            return
        self._stepped = ''

    def tick_intervals(self):
        """Return the wall intervals between realtime ticks (s)."""
        return np.diff(np.asarray(self._tick_times))
