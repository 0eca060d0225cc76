"""The trial machinery every learning-controller node shares.

It follows the plant's trials: the reference of each trial (``ilc/reference``, its stamp the
trial start), the samples (routed to their trial by stamp), the plant's verdicts (``<plant>/trial``
on ``ilc/trial_status``). A trial is learned from only when the controller answered every
sample and the plant reported it complete; until then the closed trial waits (bounded) and the
next trial does not start. The memory file is opened, checked, saved after every learned trial
and served by ``~/save_memory`` and ``~/reset_memory``.

Routing is built so that junk on any input topic (a stray publisher, a replayed bag, a flood)
never stalls, aborts or changes a trial; every rejection is counted (``rejected_samples``,
``ignored_references``, ``ignored_statuses`` in the iteration figures) and logged at most once
a second per kind:

* a sample of the running trial is answered when it is the awaited one; a sample stamped ahead
  of it is held (bounded) and answered only after ``gap_timeout`` passes without the awaited
  one (the trial is then not learned from), so the real sample, when it comes, is the one
  answered and the held one is dropped;
* a sample before the running trial, off its grid, or a duplicate is rejected;
* a sample after the running trial waits (bounded, the furthest future dropped first, at most
  two trials ahead) for its trial's reference and is dropped after ``pending_timeout``;
* a reference waits until a sample of it arrives (on its grid, in its slot) before it becomes
  the next trial, so a stray reference never takes the plant's place; one of another
  trajectory (once the controller has one), or not after the running one, is ignored;
* a status of a trial the controller does not know is ignored.

A system's controller subclasses :class:`TrialControllerNode` and provides ``create_io``
(command publisher, sample subscriptions feeding :meth:`_on_sample`), ``make_controller``,
``compute``, ``publish_command``, ``learn`` and the memory functions. The core controller it
makes must offer ``reference``, ``iteration``, ``in_trial``, ``next_sample``,
``missing_samples``, ``trial_ended``, ``begin_trial()``, ``close_trial()``, ``abort_trial()`` and
``reset()``.
"""

import bisect
import os
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ilc_ros import interface
from ilc_ros.core.errors import IlcError, MemoryFileError
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.ros.node import LogRate, steady_timer, use_sim_time
from ilc_ros.ros.parameters import ParameterTable

OK, WARN, ERROR = DiagnosticStatus.OK[0], DiagnosticStatus.WARN[0], DiagnosticStatus.ERROR[0]
MAX_WAITING = 2000       # samples waiting for a later trial's reference
MAX_AHEAD = 2000         # samples of the running trial held ahead of the awaited one
MAX_REFERENCES = 100     # references waiting for the running trial to end


class StopTrial(IlcError):
    """Raised by ``compute`` to stop commanding for the rest of the trial (not learned from)."""


class TrialControllerNode(Node):
    """Base of the learning-controller nodes; see the module docstring."""

    SYSTEM = None                  # the SystemSpec of the subclass
    ROLE = 'controller'
    SAMPLE_TOPIC = 'joint_states'

    def __init__(self, **kwargs):
        spec = self.SYSTEM.node(self.ROLE)
        super().__init__(spec.executable, **kwargs)
        use_sim_time(self)
        self.params = ParameterTable(self, spec.table, self.cross_check,
                                     on_change=self.params_changed)
        self.done = False
        self.exit_code = 0
        self.ctrl = None              # the core controller, once the reference is known
        self.trial = None             # dict(start_ns, dt_ns, end_ns) of the active trial
        self.awaiting = None          # (record, start_ns, wall time) waiting for the status
        self.statuses = {}            # start_ns -> (level, message) from the plant
        self.waiting = {}             # stamp_ns -> (wall time, sample): after the active trial
        self.ahead = {}               # k -> (wall time, stamp_ns, sample): ahead of the awaited
        self.pending_refs = {}        # start_ns -> (dt_ns, Reference): candidate trials
        self._reset_requested = False
        self._stopped = False         # compute() stopped the running trial
        self._last_answer = time.monotonic()
        self.last_rejection = None
        self._log_due = LogRate(1.0)  # rejections are logged at most once a second per kind
        self.stats = {'rejected_samples': 0, 'learned': 0, 'discarded': 0, 'commands': 0,
                      'ignored_references': 0, 'ignored_statuses': 0}
        self.memory = self._open_memory()
        self.pub_metrics = self.create_publisher(DiagnosticArray, interface.METRICS,
                                                 qos.PER_TRIAL)
        self.pub_values = self.create_publisher(Float64MultiArray, interface.METRICS_VALUES,
                                                qos.PER_TRIAL)
        self.create_io()
        self.create_subscription(JointTrajectory, interface.REFERENCE, self._on_reference,
                                 qos.REFERENCE_READER)
        self.create_subscription(DiagnosticArray, interface.TRIAL_STATUS, self._on_status,
                                 qos.PER_TRIAL_READER)
        self.create_service(Trigger, '~/save_memory', self._srv_save)
        self.create_service(Trigger, '~/reset_memory', self._srv_reset)
        steady_timer(self, 0.05, self._watchdog)

    # ---------------------------------------------------------------- system hooks
    def cross_check(self, values):
        """Cross-parameter check (reason or None)."""
        return None

    def params_changed(self, names):
        """React to accepted parameter changes."""

    def create_io(self):
        """Create the command publisher(s) and the sample subscription(s)."""
        raise NotImplementedError

    def parse_reference(self, msg):
        """Return ``(start_ns, dt_ns, Reference)`` of a reference message."""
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

    # ---------------------------------------------------------------- reporting
    def publish_report(self, stamp_ns, kind, message, values, level=OK):
        """Publish a ``<node>/<kind>`` status on ilc/metrics (values as JSON)."""
        self.pub_metrics.publish(conv.diagnostic_msg(stamp_ns, [
            (level, interface.status_name(self.get_name(), kind), message, self.SYSTEM.name,
             values)]))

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
    def _open_memory(self):
        path, mode = self.params['memory_path'], self.params['memory_mode']
        if not path:
            return None
        exists = os.path.exists(path)
        if mode == 'resume' and not exists:
            raise MemoryFileError(f'memory_mode is resume but memory file {path} does not exist')
        if mode == 'new' and exists:
            raise MemoryFileError(f'memory_mode is new but memory file {path} exists; '
                                  'move it away or use memory_mode auto/resume')
        if not exists:
            self.get_logger().info(f'no memory at {path}: starting from scratch')
            return None
        memory = self.load_memory_file(path)
        self.get_logger().info(f'resuming from {path}: {memory.n_completed} trials learned, '
                               f'next iteration {memory.iteration}')
        return memory

    def _save(self):
        path = self.params['memory_path']
        if path and self.memory is not None:
            self.save_memory_file(self.memory, path)

    def _srv_save(self, request, response):
        if not self.params['memory_path']:
            response.success, response.message = False, 'memory_path is empty: nothing to save to'
        elif self.memory is None:
            response.success, response.message = False, 'nothing learned yet'
        else:
            try:
                self._save()
                response.success = True
                response.message = (f'saved {self.memory.n_completed} trials to '
                                    f'{self.params["memory_path"]}')
            except OSError as exc:
                response.success, response.message = False, f'save failed: {exc}'
        return response

    def _srv_reset(self, request, response):
        path = self.params['memory_path']
        note = ''
        try:
            if path and os.path.exists(path):
                stamp = f'{time.strftime("%Y%m%d-%H%M%S")}-{time.time_ns() % 10**9:09d}'
                backup = f'{path}.before-reset-{stamp}.npz'
                os.replace(path, backup)
                note = f'; the old memory was kept as {backup}'
            # Nothing learned before the reset may come back: drop the trial waiting for its
            # status and the running one (neither is learned from), then reset at once.
            if self.awaiting is not None:
                self.awaiting = None
                self.stats['discarded'] += 1
            if self.ctrl is not None and self.ctrl.in_trial:
                self._discard('the memory was reset during it')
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
            self._save()
        else:
            self.memory = None

    # ---------------------------------------------------------------- reference / status
    def _ignore_reference(self, why):
        self.stats['ignored_references'] += 1
        if self._log_due('reference'):
            self.get_logger().error(f'ignored {interface.REFERENCE}: {why} '
                                    f'({self.stats["ignored_references"]} so far; logged at '
                                    'most once a second)')

    def _on_reference(self, msg):
        try:
            start_ns, dt_ns, reference = self.parse_reference(msg)
        except IlcError as exc:
            self._ignore_reference(str(exc))
            return
        if self.ctrl is not None and reference.fingerprint() != self.ctrl.reference.fingerprint():
            self._ignore_reference(
                f'trial at {start_ns} ns has another trajectory or sample time than the one '
                'this controller learns (its memory does not apply); restart the controller '
                'with a new memory_path to learn it')
            return
        if self.trial is not None and start_ns <= self.trial['start_ns']:
            self._ignore_reference(f'trial start {start_ns} ns is not after the running trial '
                                   f'start {self.trial["start_ns"]} ns (stale or duplicate)')
            return
        if start_ns in self.pending_refs:
            self._ignore_reference(f'a reference for the trial at {start_ns} ns already waits')
            return
        if len(self.pending_refs) >= MAX_REFERENCES:
            furthest = max(self.pending_refs)
            if start_ns > furthest:
                self._ignore_reference(f'{MAX_REFERENCES} references already wait')
                return
            del self.pending_refs[furthest]
            self._ignore_reference(f'the reference at {furthest} ns was dropped: '
                                   f'{MAX_REFERENCES} wait')
        self.pending_refs[start_ns] = (dt_ns, reference)
        self._pump()

    def _confirmed_reference(self):
        """Return the earliest waiting reference a waiting sample confirms (on its grid), or None.

        A reference becomes a trial only when a sample of it arrives: a stray reference no
        sample matches never takes the place of the plant's.
        """
        if not self.waiting:
            return None
        stamps = sorted(self.waiting)
        for start in sorted(self.pending_refs):
            dt_ns, reference = self.pending_refs[start]
            end = start + (reference.n_samples - 1) * dt_ns
            i = bisect.bisect_left(stamps, start)
            while i < len(stamps) and stamps[i] <= end:
                if (stamps[i] - start) % dt_ns == 0:
                    return start
                i += 1
        return None

    def _known_start(self, start):
        if self.trial is not None and start == self.trial['start_ns']:
            return True
        if self.awaiting is not None and start == self.awaiting[1]:
            return True
        return start in self.pending_refs

    def _on_status(self, msg):
        for status in msg.status:
            if interface.status_kind(status.name) != interface.TRIAL:
                continue
            values = conv.parse_values(status)
            start = values.get('start_ns')
            if status.hardware_id != self.SYSTEM.name or not isinstance(start, int) \
                    or isinstance(start, bool) or not self._known_start(start):
                self.stats['ignored_statuses'] += 1
                if self._log_due('status'):
                    self.get_logger().warning(
                        f'ignored trial status {status.name!r} for start {start!r}: no such '
                        f'trial ({self.stats["ignored_statuses"]} so far; logged at most once '
                        'a second)')
                continue
            self.statuses.setdefault(start, (conv.status_level(status), status.message))
        self._pump()

    def _activate(self, start_ns, dt_ns, reference):
        """Make a reference the active trial (first time: set up controller and memory)."""
        if self.ctrl is None:
            try:
                if self.memory is None:
                    self.memory = self.new_memory(reference)
                self.ctrl = self.make_controller(reference, self.memory)
            except IlcError as exc:     # a foreign memory, or settings unfit for this reference
                self.get_logger().error(
                    f'{exc}. The memory file {self.params["memory_path"]} is left untouched; '
                    'stopping.')
                self.done, self.exit_code = True, 2
                return False
            self.after_setup()
        if self.ctrl.in_trial:
            got = self.ctrl.next_sample - self.ctrl.missing_samples
            self._discard(f'incomplete: {got} of {self.ctrl.reference.n_samples} samples '
                          'before the next trial')
        if self._reset_requested:
            self._apply_reset()
        for old in [s for s in self.statuses if s < start_ns
                    and not (self.awaiting is not None and s == self.awaiting[1])]:
            del self.statuses[old]
        for old in [s for s in self.pending_refs if s < start_ns]:
            del self.pending_refs[old]
            self._ignore_reference(f'the reference at {old} ns never got a sample before the '
                                   f'trial at {start_ns} ns (stale)')
        n = reference.n_samples
        self.trial = {'start_ns': start_ns, 'dt_ns': dt_ns, 'n': n,
                      'end_ns': start_ns + (n - 1) * dt_ns}
        self._stopped = False
        self._last_answer = time.monotonic()
        self.ahead = {}
        self.ctrl.begin_trial()
        # Samples that arrived before this reference.
        for stamp in sorted(self.waiting):
            if stamp > self.trial['end_ns']:
                break
            wall, sample = self.waiting.pop(stamp)
            if stamp < start_ns:
                self._reject(f'stamp {stamp} ns is before trial start {start_ns} ns and no '
                             'reference for it arrived (stale)')
                continue
            self._route_in_trial(stamp, sample, wall)
        return True

    def _discard(self, why):
        self.stats['discarded'] += 1
        self.get_logger().warning(f'trial (iteration {self.ctrl.iteration}) not learned from: '
                                  f'{why}')
        self.ctrl.abort_trial()

    def _pump(self):
        """Advance the trial state machine as far as the messages received allow."""
        while not self.done:
            if self.awaiting is not None:
                if not self._resolve_awaiting():
                    return
                continue
            if self.trial is not None and self.ctrl.in_trial:
                status = self.statuses.get(self.trial['start_ns'])
                if status is not None and status[0] != OK:
                    self.statuses.pop(self.trial['start_ns'], None)
                    self._discard(f'the plant aborted it ({status[1]})')
            if self.pending_refs and self.ready_for_trials() and self._may_activate_next():
                start = self._confirmed_reference()
                if start is not None:
                    dt_ns, reference = self.pending_refs.pop(start)
                    if not self._activate(start, dt_ns, reference):
                        return
                    continue
            return

    def _may_activate_next(self):
        """Whether the next reference may replace the active trial.

        Only once the active trial is over: not running, or reported by the plant.
        """
        if self.trial is None or not self.ctrl.in_trial:
            return True
        return self.trial['start_ns'] in self.statuses

    def _resolve_awaiting(self):
        record, start_ns, _ = self.awaiting
        status = self.statuses.pop(start_ns, None)
        if status is None:
            return False
        self.awaiting = None
        if status[0] != OK:
            self.stats['discarded'] += 1
            self.get_logger().warning(f'iteration {record.iteration} not learned from: the plant '
                                      f'aborted the trial ({status[1]})')
            return True
        figures = self.learn(record, start_ns)
        try:
            self._save()
        except OSError as exc:
            self.get_logger().error(f'could not save the memory: {exc}')
        self.stats['learned'] += 1
        self._publish_iteration(record, start_ns, figures or {})
        return True

    # ---------------------------------------------------------------- samples
    def _on_sample(self, stamp, sample):
        """Route a parsed, valid sample stamped ``stamp`` (ns) to its trial."""
        tr = self.trial
        if tr is not None and tr['start_ns'] <= stamp <= tr['end_ns']:
            self._route_in_trial(stamp, sample, time.monotonic())
            self._pump()
            return
        if tr is not None and stamp < tr['start_ns']:
            self._reject(f'stamp {stamp} ns is before the running trial '
                         f'[{tr["start_ns"]}, {tr["end_ns"]}] ns (stale)')
            return
        if tr is not None:
            horizon = tr['end_ns'] + 2 * tr['n'] * tr['dt_ns']
            if stamp > horizon:
                self._reject(f'stamp {stamp} ns is more than two trials after the running trial '
                             f'[{tr["start_ns"]}, {tr["end_ns"]}] ns')
                return
        if stamp in self.waiting:
            self._reject(f'stamp {stamp} ns: a sample with this stamp already waits for its '
                         'trial (duplicate)')
            return
        if len(self.waiting) >= MAX_WAITING:
            furthest = max(self.waiting)
            if stamp > furthest:
                self._reject(f'stamp {stamp} ns: {MAX_WAITING} samples already wait for a trial')
                return
            del self.waiting[furthest]
            self._reject(f'stamp {furthest} ns: dropped, {MAX_WAITING} samples wait for a trial')
        self.waiting[stamp] = (time.monotonic(), sample)
        self._pump()

    def _route_in_trial(self, stamp, sample, wall):
        tr = self.trial
        k, rem = divmod(stamp - tr['start_ns'], tr['dt_ns'])
        if rem:
            self._reject(f'stamp {stamp} ns is off the sample grid (dt {tr["dt_ns"]} ns, '
                         f'trial start {tr["start_ns"]} ns)')
            return
        if self._stopped:
            self.publish_command(stamp, self.stop_command())     # stay stopped, no learning
            return
        if not self.ctrl.in_trial:
            self._reject(f'stamp {stamp} ns: its trial [{tr["start_ns"]}, {tr["end_ns"]}] ns is '
                         'already complete or aborted')
            return
        expected = self.ctrl.next_sample
        if k < expected:
            self._reject(f'duplicate or out-of-order stamp {stamp} ns (sample {k}; expected '
                         f'sample {expected})')
            return
        if k > expected:
            if k in self.ahead:
                self._reject(f'stamp {stamp} ns: sample {k} is already held (duplicate)')
            elif len(self.ahead) >= MAX_AHEAD:
                self._reject(f'stamp {stamp} ns: {MAX_AHEAD} samples already held ahead of '
                             f'sample {expected}')
            else:
                self.ahead[int(k)] = (wall, stamp, sample)
            return
        self._process(int(k), stamp, sample)
        self._drop_passed()

    def _drop_passed(self):
        """Forget held samples the trial has passed (the real one was answered instead)."""
        expected = self.ctrl.next_sample
        for k in [k for k in self.ahead if k < expected]:
            del self.ahead[k]

    def _reject(self, why):
        self.stats['rejected_samples'] += 1
        self.last_rejection = why
        if self._log_due('sample'):
            self.get_logger().error(f'rejected {self.SAMPLE_TOPIC} sample: {why} '
                                    f'({self.stats["rejected_samples"]} so far; logged at most '
                                    'once a second)')

    def _process(self, k, stamp, sample):
        expected = self.ctrl.next_sample
        if k > expected and self._log_due('gap'):
            # Lost or late-joined samples: keep the plant under feedback, but this trial will
            # not be learned from.
            self.get_logger().warning(
                f'samples {expected}..{k - 1} of iteration {self.ctrl.iteration} are missing '
                f'(before stamp {stamp} ns): still commanding, but this trial will not be '
                'learned from')
        try:
            command = self.compute(k, sample)
        except StopTrial as exc:
            self.get_logger().error(f'iteration {self.ctrl.iteration}: {exc}; commanding '
                                    'stopped for the rest of this trial')
            self.publish_command(stamp, self.stop_command())
            self.publish_report(stamp, interface.STOP, str(exc), {
                'start_ns': self.trial['start_ns'], 'iteration': self.ctrl.iteration,
                'sample': k, 't': (stamp - self.trial['start_ns']) / 1e9,
                'reason': str(exc), **getattr(exc, 'values', {})}, level=ERROR)
            self._discard(str(exc))
            self._stopped = True
            self.last_stop = str(exc)
            return
        except IlcError as exc:
            self._reject(str(exc))
            return
        self.publish_command(stamp, command)
        self._last_answer = time.monotonic()
        self.stats['commands'] += 1
        if self.ctrl.trial_ended:
            self.ahead = {}
            if self.ctrl.missing_samples:
                self._discard(f'{self.ctrl.missing_samples} samples were missing')
                return
            record = self.ctrl.close_trial()
            self.awaiting = (record, self.trial['start_ns'], time.monotonic())

    def _watchdog(self):
        now = time.monotonic()
        # A sample held ahead of the awaited one: answer it once the awaited one is overdue.
        if self.ahead and self.trial is not None and self.ctrl.in_trial and not self._stopped:
            k = min(self.ahead)
            wall, stamp, sample = self.ahead[k]
            since = self._last_answer
            if now - max(wall, since) > self.params['gap_timeout']:
                del self.ahead[k]
                self._process(k, stamp, sample)
                # Samples that followed it (a realtime plant moved on meanwhile) come next.
                while self.ctrl.in_trial and not self._stopped:
                    self._drop_passed()
                    held = self.ahead.get(self.ctrl.next_sample)
                    if held is None or held[0] <= since:
                        break
                    del self.ahead[self.ctrl.next_sample]
                    self._process(self.ctrl.next_sample, held[1], held[2])
                self._pump()
        limit = self.params['pending_timeout']
        for stamp in [s for s, (wall, _) in self.waiting.items() if now - wall > limit]:
            del self.waiting[stamp]
            where = ('no trial' if self.trial is None else
                     f'[{self.trial["start_ns"]}, {self.trial["end_ns"]}] ns')
            self._reject(f'stamp {stamp} ns is outside the running trial ({where}) and no '
                         f'reference for it arrived within {limit} s')
        if self.awaiting is not None and now - self.awaiting[2] > limit:
            record, start_ns, _ = self.awaiting
            self.awaiting = None
            self.stats['discarded'] += 1
            self.get_logger().error(f'iteration {record.iteration}: no trial status from the '
                                    f'plant within {limit} s; not learned from')
            self._pump()

    def close(self):
        """Nothing to flush: the memory is saved after every learned trial."""
