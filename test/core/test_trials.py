"""The controller's side of the trial protocol without ROS: TrialRouter, StampPairing, MemoryStore.

The router is driven by a fake owner and a fake clock, so every rule of the routing (what is
answered, held, waited for, rejected, learned from) is checked without a node or DDS.
"""

import numpy as np
import pytest

from ilc_ros.core.errors import IlcValueError, MemoryFileError
from ilc_ros.core.joint_space import JointGains, JointLearningController
from ilc_ros.core.trajectory import Reference
from ilc_ros.core.trials import MemoryStore, StampPairing, StopTrial, TrialRouter

DT = 1_000_000          # 1 ms in ns
N = 5                   # samples per trial


def reference(offset=0.0):
    t = np.arange(N)[:, None] * 1e-3
    return Reference(dt=1e-3, q=np.sin(t) + offset, dq=np.cos(t), ddq=-np.sin(t))


class Log:
    def __init__(self):
        self.lines = []

    def _add(self, level, text, throttle_duration_sec=None):
        self.lines.append((level, text))

    def info(self, text, **kw):
        self._add('info', text, **kw)

    def warning(self, text, **kw):
        self._add('warning', text, **kw)

    def error(self, text, **kw):
        self._add('error', text, **kw)


class Owner:
    """A fake controller node: records commands, learned trials and stops."""

    def __init__(self, stop_at=None, unfit=False):
        self.commands, self.learned, self.stops, self.halted = [], [], [], None
        self.stop_at, self.unfit, self.ready = stop_at, unfit, True

    def ready_for_trials(self):
        return self.ready

    def setup_controller(self, ref):
        if self.unfit:
            raise MemoryFileError('memory belongs to another experiment')
        gains = JointGains.create([10.0], [1.0], [0.5], 1, n=1)
        return JointLearningController(ref, gains)

    def before_trial(self):
        pass

    def compute(self, k, sample):
        if k == self.stop_at:
            raise StopTrial('monitor')
        q, dq = sample
        return self.router.ctrl.command(k, np.array([q]), np.array([dq]), allow_gap=True)

    def stop_command(self):
        return np.zeros(1)

    def publish_command(self, stamp, command):
        self.commands.append((stamp, float(command[0])))

    def trial_stopped(self, stamp, values):
        self.stops.append(values)

    def trial_confirmed(self, record, start_ns):
        self.learned.append((record.iteration, start_ns))
        self.router.ctrl.learn(record)

    def halt(self, reason):
        self.halted = reason


@pytest.fixture
def setup():
    now = [0.0]
    owner = Owner()
    router = TrialRouter(owner, Log(), {'gap_timeout': 0.5, 'pending_timeout': 5.0},
                         clock=lambda: now[0])
    owner.router = router
    return router, owner, now


def sample(k, ref=None):
    ref = ref or reference()
    return (float(ref.q[k, 0]), float(ref.dq[k, 0]))


def run_trial(router, start, ks=range(N)):
    for k in ks:
        router.on_sample(start + k * DT, sample(k))


def test_a_trial_is_learned_only_when_the_plant_confirms_it(setup):
    router, owner, _ = setup
    router.on_reference(0, DT, reference())
    assert router.trial is None            # a reference alone is not a trial
    run_trial(router, 0)
    assert [s for s, _ in owner.commands] == [k * DT for k in range(N)]
    assert router.awaiting is not None and not owner.learned
    router.on_status(0, True, 'complete')
    assert owner.learned == [(1, 0)] and router.stats['learned'] == 1


def test_an_aborted_trial_is_not_learned_and_the_next_one_runs(setup):
    router, owner, _ = setup
    router.on_reference(0, DT, reference())
    run_trial(router, 0)
    router.on_status(0, False, 'aborted: no command')
    assert not owner.learned and router.stats['discarded'] == 1
    start = N * DT
    router.on_reference(start, DT, reference())
    run_trial(router, start)
    router.on_status(start, True, 'complete')
    assert owner.learned == [(1, start)]           # iteration 1 again: nothing was learned


def test_stale_duplicate_off_grid_and_far_future_samples_are_rejected(setup):
    router, owner, _ = setup
    router.on_reference(10 * DT, DT, reference())
    router.on_sample(10 * DT, sample(0))
    router.on_sample(11 * DT, sample(1))
    n = len(owner.commands)
    for stamp, why in ((5 * DT, 'before the running trial'), (11 * DT, 'duplicate'),
                       (10 * DT + 7, 'off the sample grid'),
                       (10 * DT + 100 * N * DT, 'more than two trials after')):
        router.on_sample(stamp, sample(0))
        assert why in router.last_rejection, router.last_rejection
    assert len(owner.commands) == n and router.stats['rejected_samples'] == 4


def test_the_plants_resend_of_sample_0_is_answered_again_and_logged_as_info(setup):
    router, owner, _ = setup
    router.on_reference(10 * DT, DT, reference())
    router.on_sample(10 * DT, sample(0))
    first = owner.commands[-1]
    router.on_sample(10 * DT, sample(0))          # the plant's one resend: its command was lost
    assert owner.commands[-1] == first and len(owner.commands) == 2
    assert router.stats['rejected_samples'] == 0
    lines = router.log.lines
    assert [lvl for lvl, _ in lines] == ['info'] and 'came again' in lines[0][1]
    router.on_sample(10 * DT, sample(0))          # a third copy is junk, as before
    assert router.stats['rejected_samples'] == 1 and len(owner.commands) == 2
    # A resent first sample that waits for its trial's reference is dropped, not rejected.
    router.on_sample(20 * DT, sample(0))
    router.on_sample(20 * DT, sample(0))
    assert router.stats['rejected_samples'] == 1
    router.on_sample(20 * DT, sample(0))
    assert router.stats['rejected_samples'] == 2


def test_a_sample_ahead_is_held_until_the_gap_times_out(setup):
    router, owner, now = setup
    router.on_reference(0, DT, reference())
    router.on_sample(0, sample(0))
    router.on_sample(2 * DT, (9.0, 9.0))      # ahead of sample 1 (maybe junk): held
    assert len(owner.commands) == 1 and 2 in router.ahead
    router.tick()
    assert len(owner.commands) == 1            # not yet overdue
    router.on_sample(DT, sample(1))            # the awaited one is answered at once
    assert [s for s, _ in owner.commands] == [0, DT]
    router.on_sample(2 * DT, sample(2))        # the real sample 2, not the held one
    assert [s for s, _ in owner.commands] == [0, DT, 2 * DT] and not router.ahead
    assert abs(owner.commands[-1][1]) < 1e-12  # e = 0: the held one would give 10 * 9 N m
    router.on_sample(4 * DT, sample(4))        # sample 3 lost for good
    now[0] = 1.0
    router.tick()
    assert owner.commands[-1][0] == 4 * DT
    router.on_status(0, True, 'complete')
    assert not owner.learned and router.stats['discarded'] == 1   # a gap: never learned


def test_a_stray_reference_never_takes_the_plants_place(setup):
    router, owner, _ = setup
    router.on_reference(0, DT, reference())
    router.on_reference(3 * DT + 1, DT, reference())    # stray: no sample on its grid
    run_trial(router, 0)
    assert router.trial['start_ns'] == 0
    router.on_status(0, True, 'complete')
    assert owner.learned == [(1, 0)]


def test_another_trajectory_and_unknown_statuses_are_ignored(setup):
    router, owner, _ = setup
    router.on_reference(0, DT, reference())
    run_trial(router, 0)
    router.on_reference(N * DT, DT, reference(offset=0.1))
    assert router.stats['ignored_references'] == 1
    router.on_status(123, True, 'complete')
    router.on_status(0, True, 'complete', foreign=True)
    router.on_status('0', True, 'complete')
    assert router.stats['ignored_statuses'] == 3 and not owner.learned
    router.on_status(0, True, 'complete')
    assert owner.learned == [(1, 0)]


def test_a_stopped_trial_is_answered_with_the_stop_command_and_not_learned(setup):
    router, owner, _ = setup
    owner.stop_at = 2
    router.on_reference(0, DT, reference())
    run_trial(router, 0)
    assert owner.stops[0]['sample'] == 2 and owner.stops[0]['reason'] == 'monitor'
    assert [c for _, c in owner.commands[2:]] == [0.0, 0.0, 0.0]
    assert router.stopped and router.stats['discarded'] == 1
    router.on_status(0, True, 'complete')
    assert not owner.learned


def test_a_memory_that_does_not_fit_halts(setup):
    router, owner, _ = setup
    owner.unfit = True
    router.on_reference(0, DT, reference())
    router.on_sample(0, sample(0))
    assert router.halted and 'another experiment' in owner.halted and not owner.commands


def test_waiting_samples_and_verdicts_time_out(setup):
    router, owner, now = setup
    router.on_sample(0, sample(0))             # no reference yet: waits
    now[0] = 6.0
    router.tick()
    assert 'no reference for it arrived within 5.0 s' in router.last_rejection
    router.on_reference(N * DT, DT, reference())
    run_trial(router, N * DT)
    now[0] = 12.0
    router.tick()
    assert router.awaiting is None and router.stats['discarded'] == 1 and not owner.learned


def test_the_junk_is_bounded():
    """Thousands of future samples and references never grow the router's state unbounded."""
    from ilc_ros.core import trials
    owner = Owner()
    router = TrialRouter(owner, Log(), {'gap_timeout': 0.5, 'pending_timeout': 5.0},
                         clock=lambda: 0.0)
    owner.router = router
    for i in range(trials.MAX_WAITING + 50):
        router.on_sample(10**12 + i * DT + 3, sample(0))
    for i in range(trials.MAX_REFERENCES + 20):
        router.on_reference(5 * 10**12 + i, DT, reference())
    assert len(router.waiting) == trials.MAX_WAITING
    assert len(router.pending_refs) == trials.MAX_REFERENCES


def test_stamp_pairing_joins_parts_and_rejects_duplicates():
    got, why = [], []
    pairing = StampPairing(('a', 'b'), lambda s, slot: got.append((s, dict(slot))), why.append,
                           limit=3)
    pairing.add('a', 1, 'a1')
    pairing.add('a', 1, 'again')
    pairing.add('b', 1, 'b1')
    assert got == [(1, {'a': 'a1', 'b': 'b1'})] and 'duplicate' in why[0]
    for s in (100, 2, 3, 4):
        pairing.add('a', s, 'x')
    assert 100 not in pairing.slots and len(pairing.slots) == 3     # furthest dropped first


def test_memory_store_modes_and_reset_backup(tmp_path):
    saved = {}
    path = str(tmp_path / 'mem.npz')

    def save(memory, p):
        with open(p, 'w') as f:
            f.write(memory)
        saved[p] = memory

    def load(p):
        with open(p) as f:
            return f.read()
    assert MemoryStore('', 'auto', load, save).open() is None
    with pytest.raises(MemoryFileError, match='does not exist'):
        MemoryStore(path, 'resume', load, save).open()
    store = MemoryStore(path, 'auto', load, save)
    assert store.open() is None
    store.save('learned')
    assert store.open() == 'learned'
    with pytest.raises(MemoryFileError, match='exists'):
        MemoryStore(path, 'new', load, save).open()
    backup = store.backup()
    assert backup.startswith(path + '.before-reset-') and open(backup).read() == 'learned'
    assert store.open() is None and store.backup() is None
    with pytest.raises(MemoryFileError, match='memory_mode must be one of'):
        MemoryStore(path, 'maybe', load, save)


def test_out_of_order_command_is_refused_by_the_core():
    ctrl = JointLearningController(reference(), JointGains.create([1.0], [1.0], [0.5], n=1))
    ctrl.begin_trial()
    with pytest.raises(IlcValueError, match='out of order'):
        ctrl.command(1, np.zeros(1), np.zeros(1))
