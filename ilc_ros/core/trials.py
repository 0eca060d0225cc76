"""The controller's side of the trial protocol, without ROS: routing, pairing, memory files.

:class:`TrialRouter` follows the plant's trials for a learning controller: the reference of each
trial (its stamp the trial start), the samples (routed to their trial by stamp), the plant's
verdicts. A trial is learned from only when the controller answered every sample and the plant
reported it complete; until then the closed trial waits (bounded) and the next trial does not
start. Junk on any input (a stray publisher, a replayed bag, a flood) never stalls, aborts or
changes a trial; every rejection is counted (``stats``) and logged at most once a second per
kind:

* a sample of the running trial is answered when it is the awaited one; a sample stamped ahead
  of it is held (bounded) and answered only after ``gap_timeout`` passes without the awaited
  one (the trial is then not learned from), so the real sample, when it comes, is the one
  answered and the held one is dropped;
* a sample before the running trial, off its grid, or a duplicate is rejected, except the
  plant's one resend of a trial's first sample (it sends sample 0 again when no command came
  within half its timeout: normal when a subscriber matched late), which is logged at info
  level, not counted, and answered once more with the command already computed for it;
* a sample after the running trial waits (bounded, the furthest future dropped first, at most
  two trials ahead) for its trial's reference and is dropped after ``pending_timeout``;
* a reference waits until a sample of it arrives (on its grid, in its slot) before it becomes
  the next trial, so a stray reference never takes the plant's place; one of another
  trajectory (once the controller has one), or not after the running one, is ignored;
* a status of a trial the controller does not know is ignored.

The router drives an *owner* (:class:`RouterOwner`: the node, or a test double) and a core
controller (:class:`~ilc_ros.systems.base.LearningCore`). Times are wall seconds from ``clock``
(``time.monotonic`` by default); stamps are integer nanoseconds.

:class:`StampPairing` joins the messages that make up one sample (features and tool pose, joint
states and IMU) by stamp. :class:`MemoryStore` opens, saves and resets a controller's memory
file by its mode (``auto``, ``resume``, ``new``).
"""

import bisect
import os
import time
from typing import Protocol

from ilc_ros.core.errors import IlcError, MemoryFileError

MAX_WAITING = 2000       # samples waiting for a later trial's reference
MAX_AHEAD = 2000         # samples of the running trial held ahead of the awaited one
MAX_REFERENCES = 100     # references waiting for the running trial to end


class LogRate:
    """Whether a rate-limited log line is due, decided cheaply (one dict lookup, one clock read).

    rclpy's own ``throttle_duration_sec`` filter costs about a millisecond a call even when the
    line is dropped (it finds the caller with ``inspect`` and ``os.path.realpath`` on every
    frame), so a node rejecting a 500 Hz flood spent most of a core on it and fell behind its
    own samples. Call ``rate(kind)`` and log only when it returns True.
    """

    def __init__(self, period=1.0):
        self.period = float(period)
        self._next = {}

    def __call__(self, kind):
        """Return True at most once per ``period`` (steady clock) for each ``kind``."""
        now = time.monotonic()
        if now < self._next.get(kind, -1.0):
            return False
        self._next[kind] = now + self.period
        return True


class StopTrial(IlcError):
    """Raised by ``compute`` to stop commanding for the rest of the trial (not learned from).

    ``values`` (optional attribute): figures to report with the stop.
    """


class RouterOwner(Protocol):
    """What a :class:`TrialRouter` calls on its owner (the controller node)."""

    def ready_for_trials(self):
        """Whether everything needed before the first trial has arrived."""

    def setup_controller(self, reference):
        """Build the core controller for the first trial's reference (IlcError: unusable)."""

    def before_trial(self):
        """Run just before a trial becomes active (e.g. a pending memory reset)."""

    def compute(self, k, sample):
        """Return the command for sample k (IlcError: reject the sample; StopTrial: stop)."""

    def stop_command(self):
        """Return the command answering samples of a stopped trial."""

    def publish_command(self, stamp, command):
        """Send a command stamped like the sample it answers."""

    def trial_stopped(self, stamp, values):
        """Report that commanding stopped (``values``: start_ns, iteration, sample, reason)."""

    def trial_confirmed(self, record, start_ns):
        """Learn from a trial the plant reported complete."""

    def halt(self, reason):
        """Stop for good (a memory that does not fit): the owner exits with an error."""


class TrialRouter:
    """Route samples, references and statuses of a controller (see the module docstring).

    Parameters
    ----------
    owner : RouterOwner
    log : logger
        With ``info``, ``warning``, ``error`` taking ``(text)``
        (an rclpy logger).
    settings : mapping
        ``gap_timeout`` and ``pending_timeout`` (s), read at every use (they may change).
    clock : callable
        Wall time in seconds.
    names : tuple of str
        The sample and the reference topics' names, for the log lines.
    """

    def __init__(self, owner, log, settings, clock=time.monotonic,
                 names=('joint_states', 'ilc/reference')):
        self.owner = owner
        self.names = names
        self.log = log
        self.settings = settings
        self.clock = clock
        self.ctrl = None              # the core controller, once the first reference is known
        self.trial = None             # dict(start_ns, dt_ns, n, end_ns) of the active trial
        self.awaiting = None          # (record, start_ns, wall time) waiting for the status
        self.statuses = {}            # start_ns -> (ok, message) from the plant
        self.waiting = {}             # stamp_ns -> (wall time, sample): after the active trial
        self.ahead = {}               # k -> (wall time, stamp_ns, sample): ahead of the awaited
        self.pending_refs = {}        # start_ns -> (dt_ns, Reference): candidate trials
        self.halted = False
        self.stopped = False          # compute() stopped the running trial
        self.last_stop = None
        self.last_rejection = None
        self.last_answered = None     # stamp (ns) of the last sample answered by compute()
        self._last_answer = clock()
        self._log_due = LogRate(1.0)   # rejections: logged at most once a second per kind
        self._first = None            # (stamp_ns, command) of the running trial's sample 0
        self._resent_waiting = None   # stamp of a waiting sample already sent twice
        self.stats = {'rejected_samples': 0, 'learned': 0, 'discarded': 0, 'commands': 0,
                      'ignored_references': 0, 'ignored_statuses': 0}

    # ---------------------------------------------------------------- counting
    def reject(self, why):
        """Count and log a rejected sample (``why``: the reason)."""
        self.stats['rejected_samples'] += 1
        self.last_rejection = why
        if self._log_due('sample'):
            self.log.error(f'rejected {self.names[0]} sample: {why} '
                           f'({self.stats["rejected_samples"]} so far; logged at most once a '
                           'second)')

    def _resent(self, stamp, what):
        """Log (info, at most once a second) a trial's first sample the plant sent again."""
        if self._log_due('resent'):
            self.log.info(f'{self.names[0]} sample stamped {stamp} ns came again (the plant '
                          f'resends a first sample no command answered in time): {what}')

    def _ignore_reference(self, why):
        self.stats['ignored_references'] += 1
        if self._log_due('reference'):
            self.log.error(f'ignored {self.names[1]}: {why} '
                           f'({self.stats["ignored_references"]} so far; logged at most once a '
                           'second)')

    def discard(self, why):
        """Abort the running trial of the core controller; it is not learned from."""
        self.stats['discarded'] += 1
        self.log.warning(f'trial (iteration {self.ctrl.iteration}) not learned from: {why}')
        self.ctrl.abort_trial()

    def drop_all(self, why):
        """Forget the trial waiting for its verdict and abort the running one (a reset)."""
        if self.awaiting is not None:
            self.awaiting = None
            self.stats['discarded'] += 1
        if self.ctrl is not None and self.ctrl.in_trial:
            self.discard(why)

    # ---------------------------------------------------------------- references
    def on_reference(self, start_ns, dt_ns, reference):
        """Take a parsed reference of a trial starting at ``start_ns``."""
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
        self.pump()

    def ignore_reference(self, why):
        """Count and log a reference that could not be parsed."""
        self._ignore_reference(why)

    def _confirmed_reference(self):
        """Return the earliest waiting reference a waiting sample confirms (on its grid)."""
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

    # ---------------------------------------------------------------- statuses
    def known_start(self, start):
        """Whether ``start`` (ns) is a trial this controller knows."""
        if self.trial is not None and start == self.trial['start_ns']:
            return True
        if self.awaiting is not None and start == self.awaiting[1]:
            return True
        return start in self.pending_refs

    def on_status(self, start, ok, message, foreign=False):
        """Take the plant's verdict on the trial starting at ``start`` (ns).

        ``foreign``: the status came from another system (ignored and counted).
        """
        if foreign or not isinstance(start, int) or isinstance(start, bool) \
                or not self.known_start(start):
            self.stats['ignored_statuses'] += 1
            if self._log_due('status'):
                self.log.warning(f'ignored trial status for start {start!r}: no such trial '
                                 f'({self.stats["ignored_statuses"]} so far; logged at most once '
                                 'a second)')
            return
        self.statuses.setdefault(start, (bool(ok), message))
        self.pump()

    # ---------------------------------------------------------------- the state machine
    def _activate(self, start_ns, dt_ns, reference):
        """Make a reference the active trial (first time: the owner builds the controller)."""
        if self.ctrl is None:
            try:
                self.ctrl = self.owner.setup_controller(reference)
            except IlcError as exc:     # a foreign memory, or settings unfit for this reference
                self.halted = True
                self.owner.halt(str(exc))
                return False
        if self.ctrl.in_trial:
            got = self.ctrl.next_sample - self.ctrl.missing_samples
            self.discard(f'incomplete: {got} of {self.ctrl.reference.n_samples} samples '
                         'before the next trial')
        self.owner.before_trial()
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
        self.stopped = False
        self._last_answer = self.clock()
        self.ahead = {}
        self.ctrl.begin_trial()
        # Samples that arrived before this reference.
        for stamp in sorted(self.waiting):
            if stamp > self.trial['end_ns']:
                break
            wall, sample = self.waiting.pop(stamp)
            if stamp < start_ns:
                self.reject(f'stamp {stamp} ns is before trial start {start_ns} ns and no '
                            'reference for it arrived (stale)')
                continue
            self._route_in_trial(stamp, sample, wall)
        return True

    def pump(self):
        """Advance the trial state machine as far as the messages received allow."""
        while not self.halted:
            if self.awaiting is not None:
                if not self._resolve_awaiting():
                    return
                continue
            if self.trial is not None and self.ctrl.in_trial:
                status = self.statuses.get(self.trial['start_ns'])
                if status is not None and not status[0]:
                    self.statuses.pop(self.trial['start_ns'], None)
                    self.discard(f'the plant aborted it ({status[1]})')
            if self.pending_refs and self.owner.ready_for_trials() and self._may_activate_next():
                start = self._confirmed_reference()
                if start is not None:
                    dt_ns, reference = self.pending_refs.pop(start)
                    if not self._activate(start, dt_ns, reference):
                        return
                    continue
            return

    def _may_activate_next(self):
        """Whether the next reference may replace the active trial (it is over or reported)."""
        if self.trial is None or not self.ctrl.in_trial:
            return True
        return self.trial['start_ns'] in self.statuses

    def _resolve_awaiting(self):
        record, start_ns, _ = self.awaiting
        status = self.statuses.pop(start_ns, None)
        if status is None:
            return False
        self.awaiting = None
        if not status[0]:
            self.stats['discarded'] += 1
            self.log.warning(f'iteration {record.iteration} not learned from: the plant '
                             f'aborted the trial ({status[1]})')
            return True
        self.owner.trial_confirmed(record, start_ns)
        self.stats['learned'] += 1
        return True

    # ---------------------------------------------------------------- samples
    def on_sample(self, stamp, sample):
        """Route a parsed, valid sample stamped ``stamp`` (ns) to its trial."""
        tr = self.trial
        if tr is not None and tr['start_ns'] <= stamp <= tr['end_ns']:
            self._route_in_trial(stamp, sample, self.clock())
            self.pump()
            return
        if tr is not None and stamp < tr['start_ns']:
            self.reject(f'stamp {stamp} ns is before the running trial '
                        f'[{tr["start_ns"]}, {tr["end_ns"]}] ns (stale)')
            return
        if tr is not None:
            horizon = tr['end_ns'] + 2 * tr['n'] * tr['dt_ns']
            if stamp > horizon:
                self.reject(f'stamp {stamp} ns is more than two trials after the running trial '
                            f'[{tr["start_ns"]}, {tr["end_ns"]}] ns')
                return
        if stamp in self.waiting and stamp != self._resent_waiting:
            self._resent_waiting = stamp
            self._resent(stamp, 'it waits for its trial; the copy is dropped')
            return
        if stamp in self.waiting:
            self.reject(f'stamp {stamp} ns: a sample with this stamp already waits for its '
                        'trial (duplicate)')
            return
        if len(self.waiting) >= MAX_WAITING:
            furthest = max(self.waiting)
            if stamp > furthest:
                self.reject(f'stamp {stamp} ns: {MAX_WAITING} samples already wait for a trial')
                return
            del self.waiting[furthest]
            self.reject(f'stamp {furthest} ns: dropped, {MAX_WAITING} samples wait for a trial')
        self.waiting[stamp] = (self.clock(), sample)
        self.pump()

    def _route_in_trial(self, stamp, sample, wall):
        tr = self.trial
        k, rem = divmod(stamp - tr['start_ns'], tr['dt_ns'])
        if rem:
            self.reject(f'stamp {stamp} ns is off the sample grid (dt {tr["dt_ns"]} ns, '
                        f'trial start {tr["start_ns"]} ns)')
            return
        if self.stopped:
            self.owner.publish_command(stamp, self.owner.stop_command())   # stay stopped
            return
        if not self.ctrl.in_trial:
            self.reject(f'stamp {stamp} ns: its trial [{tr["start_ns"]}, {tr["end_ns"]}] ns is '
                        'already complete or aborted')
            return
        expected = self.ctrl.next_sample
        if k < expected:
            first = self._first
            if k == 0 and first is not None and first[0] == stamp:
                self._first = None          # once per trial: later copies are junk
                self._resent(stamp, 'answered again with its command')
                self.owner.publish_command(stamp, first[1])
                return
            self.reject(f'duplicate or out-of-order stamp {stamp} ns (sample {k}; expected '
                        f'sample {expected})')
            return
        if k > expected:
            if k in self.ahead:
                self.reject(f'stamp {stamp} ns: sample {k} is already held (duplicate)')
            elif len(self.ahead) >= MAX_AHEAD:
                self.reject(f'stamp {stamp} ns: {MAX_AHEAD} samples already held ahead of '
                            f'sample {expected}')
            else:
                self.ahead[int(k)] = (wall, stamp, sample)
            return
        self._process(int(k), stamp, sample)
        if self.ahead:
            self._drop_passed()

    def _drop_passed(self):
        """Forget held samples the trial has passed (the real one was answered instead)."""
        expected = self.ctrl.next_sample
        for k in [k for k in self.ahead if k < expected]:
            del self.ahead[k]

    def _process(self, k, stamp, sample):
        expected = self.ctrl.next_sample
        if k > expected and self._log_due('gap'):
            # Lost or late-joined samples: keep the plant under feedback, but this trial will
            # not be learned from.
            self.log.warning(
                f'samples {expected}..{k - 1} of iteration {self.ctrl.iteration} are missing '
                f'(before stamp {stamp} ns): still commanding, but this trial will not be '
                'learned from')
        try:
            command = self.owner.compute(k, sample)
        except StopTrial as exc:
            self.log.error(f'iteration {self.ctrl.iteration}: {exc}; commanding stopped for the '
                           'rest of this trial')
            self.owner.publish_command(stamp, self.owner.stop_command())
            self.owner.trial_stopped(stamp, {
                'start_ns': self.trial['start_ns'], 'iteration': self.ctrl.iteration,
                'sample': k, 't': (stamp - self.trial['start_ns']) / 1e9,
                'reason': str(exc), **getattr(exc, 'values', {})})
            self.discard(str(exc))
            self.stopped = True
            self.last_stop = str(exc)
            return
        except IlcError as exc:
            self.reject(str(exc))
            return
        self.owner.publish_command(stamp, command)
        self.last_answered = stamp
        if k == 0:
            self._first = (stamp, command)
        self._last_answer = self.clock()
        self.stats['commands'] += 1
        if self.ctrl.trial_ended:
            self.ahead = {}
            if self.ctrl.missing_samples:
                self.discard(f'{self.ctrl.missing_samples} samples were missing')
                return
            record = self.ctrl.close_trial()
            self.awaiting = (record, self.trial['start_ns'], self.clock())

    def tick(self):
        """Run the timeouts (call it every few tens of milliseconds)."""
        now = self.clock()
        # A sample held ahead of the awaited one: answer it once the awaited one is overdue.
        if self.ahead and self.trial is not None and self.ctrl.in_trial and not self.stopped:
            k = min(self.ahead)
            wall, stamp, sample = self.ahead[k]
            since = self._last_answer
            if now - max(wall, since) > self.settings['gap_timeout']:
                del self.ahead[k]
                self._process(k, stamp, sample)
                # Samples that followed it (a realtime plant moved on meanwhile) come next.
                while self.ctrl.in_trial and not self.stopped:
                    self._drop_passed()
                    held = self.ahead.get(self.ctrl.next_sample)
                    if held is None or held[0] <= since:
                        break
                    del self.ahead[self.ctrl.next_sample]
                    self._process(self.ctrl.next_sample, held[1], held[2])
                self.pump()
        limit = self.settings['pending_timeout']
        for stamp in [s for s, (wall, _) in self.waiting.items() if now - wall > limit]:
            del self.waiting[stamp]
            where = ('no trial' if self.trial is None else
                     f'[{self.trial["start_ns"]}, {self.trial["end_ns"]}] ns')
            self.reject(f'stamp {stamp} ns is outside the running trial ({where}) and no '
                        f'reference for it arrived within {limit} s')
        if self.awaiting is not None and now - self.awaiting[2] > limit:
            record, start_ns, _ = self.awaiting
            self.awaiting = None
            self.stats['discarded'] += 1
            self.log.error(f'iteration {record.iteration}: no trial status from the plant '
                           f'within {limit} s; not learned from')
            self.pump()


class StampPairing:
    """Join the messages that make up one sample by their stamp.

    Parameters
    ----------
    parts : tuple of str
        The parts a sample needs (``('features', 'pose')``).
    on_sample : callable
        ``on_sample(stamp, {part: value})`` once every part of a stamp has arrived.
    reject : callable
        ``reject(why)`` for a duplicate part, or a stamp dropped to keep the bound.
    limit : int
        Stamps waiting for a part at most; beyond it the one furthest from the last joined
        stamp is dropped (junk far away first).
    """

    def __init__(self, parts, on_sample, reject, limit=1000):
        self.parts = tuple(parts)
        self._on_sample, self._reject = on_sample, reject
        self.limit = int(limit)
        self.slots = {}
        self._last = 0

    def add(self, part, stamp, value):
        """Take one part of the sample stamped ``stamp`` (ns)."""
        slot = self.slots.get(stamp)
        if slot is None:
            if len(self.slots) >= self.limit:
                far = max(self.slots, key=lambda s: abs(s - self._last))
                del self.slots[far]
                self._reject(f'stamp {far} ns: dropped, {self.limit} samples wait for their '
                             f'other message ({", ".join(self.parts)})')
            slot = self.slots[stamp] = {}
        if part in slot:
            self._reject(f'stamp {stamp} ns: a second {part} message for this sample '
                         '(duplicate)')
            return
        slot[part] = value
        if len(slot) < len(self.parts):
            return
        del self.slots[stamp]
        self._last = stamp
        self._on_sample(stamp, slot)


class MemoryStore:
    """A controller's memory file: opened by mode, saved atomically, reset with a backup.

    Parameters
    ----------
    path : str
        The file ('' keeps the memory in RAM only).
    mode : str
        ``auto`` (resume if the file exists), ``resume`` (it must exist) or ``new`` (it must
        not exist).
    load, save : callable
        ``load(path) -> memory`` (MemoryFileError if unusable) and ``save(memory, path)``
        (atomic), the system's file format.
    """

    MODES = ('auto', 'resume', 'new')

    def __init__(self, path, mode, load, save):
        if mode not in self.MODES:
            raise MemoryFileError(f'memory_mode must be one of {list(self.MODES)}; got {mode!r}')
        self.path, self.mode = path, mode
        self._load, self._save = load, save

    def open(self):  # noqa: A003 -- the store opens its file
        """Return the stored memory, or None when there is none to resume (MemoryFileError)."""
        path, mode = self.path, self.mode
        if not path:
            return None
        exists = os.path.exists(path)
        if mode == 'resume' and not exists:
            raise MemoryFileError(f'memory_mode is resume but memory file {path} does not exist')
        if mode == 'new' and exists:
            raise MemoryFileError(f'memory_mode is new but memory file {path} exists; '
                                  'move it away or use memory_mode auto/resume')
        if not exists:
            return None
        return self._load(path)

    def save(self, memory):
        """Write ``memory`` (atomically); nothing to do without a path or a memory."""
        if self.path and memory is not None:
            self._save(memory, self.path)

    def backup(self):
        """Move the file aside (before a reset); return the backup's path, or None."""
        if not (self.path and os.path.exists(self.path)):
            return None
        stamp = f'{time.strftime("%Y%m%d-%H%M%S")}-{time.time_ns() % 10**9:09d}'
        backup = f'{self.path}.before-reset-{stamp}.npz'
        os.replace(self.path, backup)
        return backup
