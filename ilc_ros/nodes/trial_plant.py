"""The trial machinery every plant simulator shares (lockstep/realtime, time slots, status).

A scenario subclasses :class:`TrialPlantNode` and provides the physics and the messages:
``configure`` (from the parameter snapshot), ``reset_trial``, ``reference_msg``,
``publish_state``, ``parse_command``, ``apply_command``, ``zero_command`` and ``trial_values``.

Protocol (the same for every scenario, see plant_sim's docstring): ``/clock`` at every sample,
the reference at every trial start (``/ilc/reference``), ``plant_sim/trial`` OK/ERROR on
``/ilc/trial_status`` at every trial end and ``plant_sim/run`` when all trials ran. Trial i owns
the time slot [start_i, start_i + t_f]; trial i + 1 starts one sample after it.
"""

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import JointTrajectory

from ilc_ros import conversions as conv
from ilc_ros import qos
from ilc_ros.core.errors import IlcError
from ilc_ros.nodes.common import ParameterTable, steady_timer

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

    NODE_NAME = 'plant_sim'
    PARAMS = ()
    STATE_TOPIC = '/joint_states'
    COMMAND_TOPIC = '/joint_commands'
    COMMAND_TYPE = None
    HARDWARE_ID = 'plant'

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        self.params = ParameterTable(self, self.PARAMS, self.cross_check,
                                     on_change=self._params_changed)
        self.pub_clock = self.create_publisher(Clock, '/clock', qos.STREAM)
        self._clock_msg = conv.ClockFiller()
        self.pub_ref = self.create_publisher(JointTrajectory, '/ilc/reference', qos.REFERENCE)
        self.pub_status = self.create_publisher(DiagnosticArray, '/ilc/trial_status',
                                                qos.PER_TRIAL)
        self.create_publishers()
        self.create_subscription(self.COMMAND_TYPE, self.COMMAND_TOPIC, self._on_command,
                                 qos.STREAM)
        self.done = False
        self.exit_code = 0
        self.trial = 0                 # number of the running (or last) trial, 1-based
        self.n_complete = 0
        self.n_aborted = 0
        self.n_states = 0              # samples published
        self.n_commands = 0            # valid commands received
        self.next_start_ns = 0
        self.k = None                  # sample published last in the running trial
        self.stats = {}
        self.last_abort_reason = None
        self._configure()
        self._t_wait_start = time.monotonic()
        self._ready_since = None       # when the start conditions were first met
        self._t_published = None
        self._t_sample = None          # when the current sample was first published
        self._resent = None            # start of the trial whose sample 0 was sent again
        self._held = None              # realtime: latest command (stamp_ns, command)
        self._watch = steady_timer(self, 0.05, self._watchdog)
        self._tick_timer = None
        self._tick_period = None
        self._tick_times = []
        c = self._config
        self.get_logger().info(
            f'plant ready: mode {c["mode"]}, dt {c["dt"]} s, t_f {c["t_f"]} s, '
            f'{c["n_trials"]} trials; waiting for {c["min_subscribers"]} subscriber(s) on '
            f'{self.STATE_TOPIC}')

    # ---------------------------------------------------------------- scenario hooks
    def cross_check(self, values):
        """Cross-parameter check (reason or None); the time-slot checks by default."""
        return slot_cross_check(values)

    def create_publishers(self):
        """Create the scenario's publishers."""

    def configure(self, p):
        """Build the reference (``self.reference``, with ``n_samples``) and the plant."""
        raise NotImplementedError

    def reset_trial(self, trial):
        """Put the plant at the start of trial number ``trial``."""
        raise NotImplementedError

    def reference_msg(self, start_ns):
        """Return the /ilc/reference message of a trial starting at ``start_ns``."""
        raise NotImplementedError

    def publish_state(self, ns):
        """Publish the sample at sim time ``ns``."""
        raise NotImplementedError

    def parse_command(self, msg):
        """Return ``(stamp_ns, command)``; raise IlcError for a bad message."""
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

    # ---------------------------------------------------------------- configuration
    def _params_changed(self, names):
        self._config_stale = True

    def _configure(self):
        """Snapshot the parameters; called at start-up and at trial boundaries."""
        p = dict(self.params.values)
        self._config = p
        self._config_stale = False
        self.dt_ns = conv.seconds_to_ns(p['dt'])
        self.configure(p)

    # ---------------------------------------------------------------- trial flow
    def _ready_to_start(self):
        want = self._config['min_subscribers']
        have = self.count_subscribers(self.STATE_TOPIC)
        # The command topic's subscribers (this plant, a recorder) must be known as well, and a
        # short grace lets the other nodes match each other before the first sample.
        if have >= want and (want == 0 or (
                self.count_publishers(self.COMMAND_TOPIC) > 0
                and self.count_subscribers(self.COMMAND_TOPIC) >= want)):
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
            previous = self._config
            try:
                self._configure()
            except (IlcError, OSError) as exc:
                self.get_logger().error(f'new parameters not applied ({exc}); keeping the '
                                        'previous ones')
                self._config_stale = False
                self._config = previous
                self.dt_ns = conv.seconds_to_ns(previous['dt'])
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
                      'stale_commands': 0}
        try:
            self.reset_trial(self.trial)
        except IlcError as exc:
            self.k = 0
            self._end_trial(f'cannot start: {exc}', start_next=False)   # the watchdog retries
            return
        self.pub_ref.publish(self.reference_msg(self.start_ns))
        self.k = 0
        self._held = None
        self._publish_sample()
        if cfg['mode'] == 'realtime' and self._tick_timer is None:
            self._tick_period = cfg['dt']
            self._tick_timer = steady_timer(self, cfg['dt'], self._tick)

    def _sample_ns(self, k):
        return self.start_ns + k * self.dt_ns

    def _publish_sample(self, again=False):
        ns = self._sample_ns(self.k)
        self.publish_state(ns)
        # /clock after the sample: the controller answers the sample first and updates its
        # clock while the plant waits for the answer (the two overlap instead of adding up).
        self.pub_clock.publish(self._clock_msg(ns))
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

    def _end_trial(self, reason=None, start_next=True):
        last_ns = self._sample_ns(self.k)
        # Each trial owns the time slot [start, start + t_f]; the next starts one sample after
        # it, also after an abort, so no stamp of the next trial falls inside this one.
        self.next_start_ns = self._sample_ns(self.n_samples)
        values = {'trial': self.trial, 'start_ns': self.start_ns, 'end_ns': last_ns,
                  'samples': self.k + 1, 'n_samples': self.n_samples, **self.trial_values(),
                  **self.stats}
        if reason is None:
            self.n_complete += 1
            status = (OK, 'plant_sim/trial', 'complete', self.HARDWARE_ID, values)
            self.get_logger().info(f'trial {self.trial} complete', throttle_duration_sec=5.0)
        else:
            self.n_aborted += 1
            values['reason'] = reason
            self.last_abort_reason = reason
            status = (ERROR, 'plant_sim/trial', f'aborted: {reason}', self.HARDWARE_ID, values)
            self.get_logger().error(f'trial {self.trial} aborted at sample {self.k}: {reason}')
        self.pub_status.publish(conv.diagnostic_msg(last_ns, [status]))
        self.k = None
        if start_next:
            self._start_trial()

    def _finish_run(self):
        if self.done:
            return
        values = {'trials': self.trial, 'complete': self.n_complete,
                  'aborted': self.n_aborted, 'states_published': self.n_states,
                  'commands_received': self.n_commands}
        self.pub_status.publish(conv.diagnostic_msg(self.next_start_ns, [
            (OK, 'plant_sim/run', 'done', self.HARDWARE_ID, values)]))
        self.get_logger().info(f'all {self.trial} trials ran ({self.n_complete} complete, '
                               f'{self.n_aborted} aborted)')
        if self._tick_timer is not None:
            self._tick_timer.cancel()
        self.k = None
        if self._config['exit_when_done']:
            self.done = True
        self._run_finished = True

    # ---------------------------------------------------------------- callbacks
    def _watchdog(self):
        if getattr(self, '_run_finished', False):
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
                self.get_logger().warning(f'no command for sample {self.k} after {waited:.2f} s;'
                                          ' publishing it again')
                self._publish_sample(again=True)
                return
            if waited > self._config['command_timeout']:
                self._end_trial(f'no command for sample {self.k} (t = '
                                f'{self._sample_ns(self.k) / 1e9:.3f} s) within '
                                f'{self._config["command_timeout"]} s')

    def _on_command(self, msg):
        if self.k is None:
            return
        try:
            stamp, command = self.parse_command(msg)
        except IlcError as exc:
            self._end_trial(f'rejected command: {exc}')
            return
        self.n_commands += 1
        expected = self._sample_ns(self.k)
        if self._config['mode'] == 'realtime':
            if stamp < expected:
                self.stats['late_commands'] += 1
            if self._held is None or stamp > self._held[0]:
                self._held = (stamp, command)
            return
        if stamp != expected:
            self.stats['stale_commands'] += 1
            self.get_logger().warning(
                f'ignored command stamped {stamp} ns: waiting for sample {self.k} at '
                f'{expected} ns', throttle_duration_sec=1.0)
            return
        if self.k == self.n_samples - 1:
            self._end_trial()
            return
        self._step(command)

    def _tick(self):
        """Realtime mode: one sample period has passed (wall clock)."""
        if self.k is None or self._config['mode'] != 'realtime':
            return
        self._tick_times.append(time.monotonic())
        held = self._held
        if held is None or held[0] != self._sample_ns(self.k):
            self.stats['missing_commands'] += 1
        if self.k == self.n_samples - 1:
            self._end_trial()
            return
        self._step(held[1] if held is not None else self.zero_command())

    def tick_intervals(self):
        """Return the wall intervals between realtime ticks (s)."""
        return np.diff(np.asarray(self._tick_times))
