"""The trial machinery every learning-controller node shares.

It follows the plant's trials: the reference of each trial (``/ilc/reference``, its stamp the
trial start), the samples (routed to the running trial by stamp, checked for grid, order and
duplicates; samples of a trial whose reference has not arrived yet wait, bounded), the plant's
verdicts (``plant_sim/trial`` on ``/ilc/trial_status``). A trial is learned from only when the
controller answered every sample and the plant reported it complete; until then the closed
trial waits (bounded) and the next trial does not start. The memory file is opened, checked,
saved after every learned trial and served by ``~/save_memory`` and ``~/reset_memory``.

A scenario subclasses :class:`TrialControllerNode` and provides ``create_io`` (command
publisher, sample subscriptions feeding :meth:`_on_sample`), ``make_controller``, ``compute``,
``publish_command``, ``learn`` and the memory functions. The core controller it makes must offer
``reference``, ``iteration``, ``in_trial``, ``next_sample``, ``missing_samples``,
``trial_ended``, ``begin_trial()``, ``close_trial()``, ``abort_trial()`` and ``reset()``.
"""

from collections import deque
import os
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ilc_ros import conversions as conv
from ilc_ros import qos
from ilc_ros.core.errors import IlcError, MemoryFileError
from ilc_ros.nodes.common import ParameterTable, steady_timer, use_sim_time

OK, WARN, ERROR = DiagnosticStatus.OK[0], DiagnosticStatus.WARN[0], DiagnosticStatus.ERROR[0]


class StopTrial(IlcError):
    """Raised by ``compute`` to stop commanding for the rest of the trial (not learned from)."""


class TrialControllerNode(Node):
    """Base of the learning-controller nodes; see the module docstring."""

    NODE_NAME = 'ilc_controller'
    PARAMS = ()
    SAMPLE_TOPIC = '/joint_states'

    def __init__(self, **kwargs):
        super().__init__(self.NODE_NAME, **kwargs)
        use_sim_time(self)
        self.params = ParameterTable(self, self.PARAMS, self.cross_check,
                                     on_change=self.params_changed)
        self.done = False
        self.exit_code = 0
        self.ctrl = None              # the core controller, once the reference is known
        self.trial = None             # dict(start_ns, dt_ns, end_ns) of the active trial
        self.awaiting = None          # (record, start_ns, wall time) waiting for the status
        self.statuses = {}            # start_ns -> (level, message) from the plant
        self.pending_states = deque()  # (wall time, stamp_ns, sample) waiting for a trial
        self.pending_refs = deque()
        self._reset_requested = False
        self._stopped = False         # compute() stopped the running trial
        self.last_rejection = None
        self.stats = {'rejected_samples': 0, 'learned': 0, 'discarded': 0, 'commands': 0}
        self.memory = self._open_memory()
        self.pub_metrics = self.create_publisher(DiagnosticArray, '/ilc/metrics', qos.PER_TRIAL)
        self.create_io()
        self.create_subscription(JointTrajectory, '/ilc/reference', self._on_reference,
                                 qos.REFERENCE)
        self.create_subscription(DiagnosticArray, '/ilc/trial_status', self._on_status,
                                 qos.PER_TRIAL)
        self.create_service(Trigger, '~/save_memory', self._srv_save)
        self.create_service(Trigger, '~/reset_memory', self._srv_reset)
        steady_timer(self, 0.1, self._expire_pending)

    # ---------------------------------------------------------------- scenario hooks
    def cross_check(self, values):
        """Cross-parameter check (reason or None)."""
        return None

    def params_changed(self, names):
        """React to accepted parameter changes."""

    def create_io(self):
        """Create the command publisher(s) and the sample subscription(s)."""
        raise NotImplementedError

    def parse_reference(self, msg):
        """Return ``(start_ns, dt_ns, Reference)`` of a /ilc/reference message."""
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
        """Learn from a confirmed trial: update the core, the memory, publish the metrics."""
        raise NotImplementedError

    def after_setup(self):
        """Run once the controller exists (e.g. report convergence conditions)."""

    def ready_for_trials(self):
        """Whether everything needed before the first trial has arrived (e.g. camera info)."""
        return True

    def stop_command(self):
        """Return the command answering samples of a trial that ``compute`` stopped."""
        raise NotImplementedError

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
    def _on_reference(self, msg):
        try:
            start_ns, dt_ns, reference = self.parse_reference(msg)
        except IlcError as exc:
            self.get_logger().error(f'rejected /ilc/reference: {exc}')
            return
        self.pending_refs.append((start_ns, dt_ns, reference))
        self._pump()

    def _on_status(self, msg):
        for status in msg.status:
            if status.name != 'plant_sim/trial':
                continue
            values = conv.parse_values(status)
            start = values.get('start_ns')
            if isinstance(start, int):
                self.statuses[start] = (conv.status_level(status), status.message)
                if len(self.statuses) > 1000:
                    self.statuses.pop(next(iter(self.statuses)))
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
        elif reference.fingerprint() != self.ctrl.reference.fingerprint():
            self.get_logger().error(
                'the reference changed (another trajectory or sample time): the learned memory '
                'does not apply to it; stopping without touching the memory')
            self.done, self.exit_code = True, 2
            return False
        if self.ctrl.in_trial:
            got = self.ctrl.next_sample - self.ctrl.missing_samples
            self._discard(f'incomplete: {got} of {self.ctrl.reference.n_samples} samples '
                          'before the next trial')
        if self._reset_requested:
            self._apply_reset()
        self.trial = {'start_ns': start_ns, 'dt_ns': dt_ns,
                      'end_ns': start_ns + (reference.n_samples - 1) * dt_ns}
        self._stopped = False
        self.ctrl.begin_trial()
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
                if not self._activate(*self.pending_refs.popleft()):
                    return
                continue
            if self.pending_states and self.trial is not None and self.ctrl.in_trial:
                _, stamp, sample = self.pending_states[0]
                if stamp <= self.trial['end_ns']:
                    self.pending_states.popleft()
                    self._process(stamp, sample)
                    continue
            return

    def _may_activate_next(self):
        """Whether the next reference may replace the active trial.

        Only once the active trial is over: not running, reported by the plant, or followed
        by a queued sample stamped after its end (so no more of its samples are coming).
        """
        if self.trial is None or not self.ctrl.in_trial:
            return True
        if self.pending_refs[0][0] <= self.trial['end_ns']:
            return False
        if self.trial['start_ns'] in self.statuses:
            return True
        return bool(self.pending_states) and self.pending_states[0][1] > self.trial['end_ns']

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
        self.learn(record, start_ns)
        try:
            self._save()
        except OSError as exc:
            self.get_logger().error(f'could not save the memory: {exc}')
        self.stats['learned'] += 1
        return True

    # ---------------------------------------------------------------- samples
    def _on_sample(self, stamp, sample):
        """Route a parsed, valid sample stamped ``stamp`` (ns) to its trial."""
        if self.trial is not None and self.ctrl.in_trial and stamp <= self.trial['end_ns'] \
                and self.awaiting is None and not self.pending_states:
            self._process(stamp, sample)
            self._pump()
            return
        if self._stopped and self.trial is not None \
                and self.trial['start_ns'] <= stamp <= self.trial['end_ns']:
            self.publish_command(stamp, self.stop_command())     # stay stopped, no learning
            return
        if self.trial is not None and stamp <= self.trial['end_ns']:
            self._reject(f'stamp {stamp} ns is outside the current trial '
                         f'[{self.trial["start_ns"]}, {self.trial["end_ns"]}] ns (already '
                         'complete or aborted)')
            return
        if len(self.pending_states) >= 1000:
            self._reject(f'stamp {stamp} ns: too many samples waiting for a trial; dropped')
            return
        self.pending_states.append((time.monotonic(), stamp, sample))
        self._pump()

    def _reject(self, why):
        self.stats['rejected_samples'] += 1
        self.last_rejection = why
        self.get_logger().error(f'rejected {self.SAMPLE_TOPIC} sample: {why}')

    def _process(self, stamp, sample):
        tr = self.trial
        offset = stamp - tr['start_ns']
        if offset < 0:
            self._reject(f'stamp {stamp} ns is outside the current trial '
                         f'[{tr["start_ns"]}, {tr["end_ns"]}] ns')
            return
        k, rem = divmod(offset, tr['dt_ns'])
        if rem:
            self._reject(f'stamp {stamp} ns is off the sample grid (dt {tr["dt_ns"]} ns, '
                         f'trial start {tr["start_ns"]} ns)')
            return
        expected = self.ctrl.next_sample
        if k < expected:
            self._reject(f'duplicate or out-of-order stamp {stamp} ns (sample {k}; expected '
                         f'sample {expected})')
            return
        if k > expected:
            # Lost or late-joined samples: keep the plant under feedback, but this trial will
            # not be learned from.
            self.get_logger().warning(
                f'samples {expected}..{k - 1} of iteration {self.ctrl.iteration} are missing '
                f'(before stamp {stamp} ns): still commanding, but this trial will not be '
                'learned from', throttle_duration_sec=1.0)
        try:
            command = self.compute(int(k), sample)
        except StopTrial as exc:
            self.get_logger().error(f'iteration {self.ctrl.iteration}: {exc}; commanding '
                                    'stopped for the rest of this trial')
            self.publish_command(stamp, self.stop_command())
            self._discard(str(exc))
            self._stopped = True
            self.last_stop = str(exc)
            return
        except IlcError as exc:
            self._reject(str(exc))
            return
        self.publish_command(stamp, command)
        self.stats['commands'] += 1
        if self.ctrl.trial_ended:
            if self.ctrl.missing_samples:
                self._discard(f'{self.ctrl.missing_samples} samples were missing')
                return
            record = self.ctrl.close_trial()
            self.awaiting = (record, tr['start_ns'], time.monotonic())

    def _expire_pending(self):
        limit = self.params['pending_timeout']
        now = time.monotonic()
        while self.pending_states and now - self.pending_states[0][0] > limit:
            _, stamp, _ = self.pending_states.popleft()
            where = ('no trial' if self.trial is None else
                     f'[{self.trial["start_ns"]}, {self.trial["end_ns"]}] ns')
            self._reject(f'stamp {stamp} ns is outside the current trial ({where}) and no '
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
