"""Framing trials on a robot that knows nothing of them: home, run, learn, repeat, hold (ROS-free).

:class:`EffortSession` drives a torque-controlled robot (ros2_control's forward_command_controller
on effort interfaces): the controller ticks at its own period ``dt`` on the robot's clock, and
each tick asks the session for the effort to send. Per trial:

1. **homing**: a quintic from wherever the robot is to the trajectory's start, tracked with PD
   plus gravity compensation, then a settle test (:class:`~.homing.Homing`); a robot that does
   not settle within the timeout ends the run (``failed``), held as configured;
2. **trial**: grid point k is due at ``t_0 + k dt``; the command of the tick at or after it uses
   the newest measurement not after ``t_k`` (:meth:`~.resample.GridSampler.latest`), and the
   measurements are interpolated onto the grid for learning (:class:`~.resample.GridSampler`):
   a trial with a missing grid point, a clock jump, or a skipped tick is not learned from;
3. **learning** between trials, from the grid states (the feedforward law of the joint-space
   controller, :class:`~ilc_ros.core.joint_space.JointLearningController`).

The owner may **pause** a run (:meth:`EffortSession.pause`: a lifecycle deactivate): the
running trial ends, not learned from, and the robot is held until :meth:`~EffortSession.resume`
homes it to the start of the next trial; what was learned is kept. After the last trial, when
the run fails, when ``joint_states`` stop for longer than
``state_timeout``, or when the owner stops it, the session **holds** the robot: PD plus gravity
compensation about where it is (``hold_position``) or zero effort (``zero_effort``), from
:mod:`~.hold`. Everything the owner must publish (a trial's start with its reference, its end
with the verdict, the figures) comes back from :meth:`tick` as events; times are integer
nanoseconds of the robot's clock.
"""

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ilc_ros.core.errors import IlcConfigError, IlcError, IlcValueError
from ilc_ros.core.external.hold import make_hold, StaleInput
from ilc_ros.core.external.homing import Homing
from ilc_ros.core.external.resample import GridSampler

PHASES = ('waiting', 'homing', 'trial', 'finishing', 'paused', 'holding', 'done', 'failed')
HOLDS = ('hold_position', 'zero_effort')


class _Pausable:
    """Pause and resume, shared by both sessions (module docstring)."""

    def pause(self, now_ns, reason='paused by the owner'):
        """Pause: end the running trial (not learned from) and hold; ``(command, events)``.

        Nothing happens to a run that has ended. A paused run whose ended trial was its last
        ends (``holding``, with its ``run_end``).
        """
        events = []
        if self.phase in ('done', 'failed', 'holding', 'paused'):
            return self._hold_command(now_ns), events
        if self.phase in ('trial', 'finishing'):
            self._abort_running()
            self.aborted += 1
            events.append(Event('trial_end', now_ns, {'trial': self.trial, 'start_ns': self.t0,
                                                      'reason': reason}, f'aborted: {reason}'))
        if self.trial >= self.n_trials and events:
            self.phase = 'holding'
            events.append(Event('run_end', now_ns, {'trials': self.trial,
                                                    'complete': self.learned,
                                                    'aborted': self.aborted}, 'done'))
        else:
            self.phase = 'paused'
        self._capture_hold()
        return self._hold_command(now_ns), events

    def resume(self):
        """Resume a paused run: home to the start of the next trial. False if not paused."""
        if self.phase != 'paused':
            return False
        self.phase = 'waiting'         # (joint_states that stopped meanwhile: the next tick fails)
        return True


@dataclass
class Event:
    """Something the owner publishes: ``kind`` in trial_start, trial_end, run_end, log."""

    kind: str
    t_ns: int
    values: dict = field(default_factory=dict)
    message: str = ''


@dataclass(frozen=True)
class HomingSettings:
    """Homing and hold settings (rad, rad/s, s, Hz)."""

    bandwidth: float = 2.0
    pos_tol: float = 2e-3
    vel_tol: float = 1e-2
    settle_time: float = 0.5
    timeout: float = 10.0
    hold: str = 'hold_position'
    state_timeout: float = 0.5
    max_skipped: float = 0.02      # fraction of a trial's ticks that may come too late
    tick_phase: float = 0.25       # ticks fall this fraction of dt after their grid points
    start_lead: float = 0.05       # s between the settle and t_0 (the owner announces the trial)


def _take_state(session, stamp_ns, q, dq, now_ns):
    """Check one measurement and keep it as the session's newest; IlcValueError if bad.

    Shared by both sessions: ``latest``, the recent measurements, the staleness watchdog and
    the counts. Returns ``(q, dq)`` as float arrays.
    """
    q, dq = np.asarray(q, dtype=float), np.asarray(dq, dtype=float)
    n = len(session.arm.joint_names)
    if q.shape != (n,) or dq.shape != (n,) or not (np.all(np.isfinite(q))
                                                   and np.all(np.isfinite(dq))):
        session.stats['rejected_states'] += 1
        raise IlcValueError(f'joint state must be {n} finite positions and velocities')
    if session.latest is None or stamp_ns >= session.latest[0]:
        session.latest = (int(stamp_ns), q, dq)
    session._recent.append((int(stamp_ns), q, dq, now_ns))
    session._stale.feed((now_ns if now_ns is not None else stamp_ns) / 1e9)
    session.stats['states'] += 1
    return q, dq


class EffortSession(_Pausable):
    """Trials of the joint-space controller on an effort-commanded robot (module docstring).

    Parameters
    ----------
    arm : ArmModel
        The robot (its model for gravity compensation and limits).
    controller : JointLearningController
        The learning controller of the trajectory (its reference defines the grid).
    n_trials : int
        Trials to run (>= 1).
    homing : HomingSettings
    learning : bool
        Learn between trials (False: PD feedback only).
    """

    def __init__(self, arm, controller, n_trials, homing=HomingSettings(), learning=True):
        from ilc_ros.core.joint_space.gains import sized_pd_gains
        if homing.hold not in HOLDS:
            raise IlcConfigError(f'hold must be one of {list(HOLDS)}; got {homing.hold!r}')
        if int(n_trials) != n_trials or n_trials < 1:
            raise IlcConfigError(f'n_trials must be an integer >= 1; got {n_trials!r}')
        self.arm, self.ctrl, self.n_trials = arm, controller, int(n_trials)
        self.settings, self.learning = homing, bool(learning)
        ref = controller.reference
        self.dt_ns = int(round(ref.dt * 1e9))
        # Homing and hold: a PD loop at the start, within the sampled loop's stability.
        self.kp, self.kd = sized_pd_gains(arm.model, ref.q[0], ref.dt,
                                          bandwidth=homing.bandwidth)
        self.phase = 'waiting'
        self.reason = None
        self.trial = 0                 # number of the running (or last) trial
        self.learned = 0
        self.aborted = 0
        self.latest = None             # (stamp_ns, q, dq) of the newest measurement
        self._recent = deque(maxlen=8)  # the last measurements (before a trial's first point)
        self.homing = None
        self.sampler = None
        self.t0 = None
        self._last_k = -1
        self.last_effort = None
        self.sent_k = -1
        self.in_effect = []
        self._hold = None
        self._stale = StaleInput(homing.state_timeout)
        self.stats = {'states': 0, 'rejected_states': 0, 'skipped_ticks': 0}
        self._tick_anchor = None       # a tick's time on the owner's timer grid

    # ---------------------------------------------------------------- input
    def on_state(self, stamp_ns, q, dq, now_ns=None):
        """Take one measurement (controlled joints, the session's order); IlcValueError if bad.

        Returns the grid points it resolved in the running trial (for recording).
        """
        q, dq = _take_state(self, stamp_ns, q, dq, now_ns)
        if self.phase in ('trial', 'finishing') and self.sampler is not None:
            # (An out-of-order stamp or a clock jump is counted by the sampler.)
            return self.sampler.add(int(stamp_ns), q, dq, now_ns=now_ns)
        return []

    # ---------------------------------------------------------------- ticks
    def tick(self, now_ns):
        """Return ``(effort or None, events)`` for the controller's tick at ``now_ns``."""
        events = []
        if self._tick_anchor is None:
            self._tick_anchor = int(now_ns)
        elif self.trial == 0:
            # Until the first trial, the timer's grid is the earliest phase seen: callbacks
            # come late, never early (a lateness over half a period is taken as earliness,
            # which moves the grid once and never makes a tick miss its point).
            d = (now_ns - self._tick_anchor + self.dt_ns // 2) % self.dt_ns - self.dt_ns // 2
            if d < 0:
                self._tick_anchor += int(d)
        if self.phase in ('done', 'failed', 'holding', 'paused'):
            return self._hold_effort(), events
        if self.latest is None:
            return None, events        # nothing known about the robot yet: send nothing
        if self._stale.stale(now_ns / 1e9):
            age = self._stale.age(now_ns / 1e9)
            return self._fail(now_ns, events, f'joint_states stopped: none for {age:.2f} s '
                                              f'(state_timeout {self.settings.state_timeout} s)')
        _, q, dq = self.latest
        t = now_ns / 1e9
        if self.phase == 'finishing':
            # The last grid point's measurements may still be on their way: hold the end of
            # the trajectory until the sampler has them (or their gap is too wide).
            if self.sampler.complete or now_ns > self.sampler.end_ns + self.sampler.max_gap_ns:
                self._end_trial(now_ns, events)
            if self.phase == 'finishing' or self.phase == 'waiting':
                return self._end_hold.command(q, dq), events
            return self._hold_effort(), events
        if self.phase == 'waiting':
            self._begin_homing(now_ns, events)
        if self.phase == 'homing':
            effort = self.homing.command(t, q, dq)
            self.last_effort = effort
            if self.homing.state == 'failed':
                return self._fail(now_ns, events, f'homing failed: {self.homing.reason}')
            if self.homing.state == 'settled':
                # t_0 a few periods ahead (the owner announces the trial meanwhile; the start is
                # held), placed so the ticks (every dt from now) fall a little after their grid
                # points: a tick's jitter then never moves it to another point. It is taken
                # from the timer's grid (the earliest tick's phase plus whole periods), not from
                # this callback's late time: every trial's grid then has the same phase
                # against the robot's samples, and the age of the measurement each command
                # uses (its feedback delay) does not change between trials with the lateness
                # of one callback (learning needs a loop that repeats).
                periods = max(1, int(np.ceil(self.settings.start_lead * 1e9 / self.dt_ns)))
                lead = periods * self.dt_ns - int(self.settings.tick_phase * self.dt_ns)
                nominal = self._tick_anchor + round((now_ns - self._tick_anchor)
                                                    / self.dt_ns) * self.dt_ns
                self._begin_trial(nominal + lead, events)
            return effort, events
        return self._trial_tick(now_ns, events)

    def _begin_homing(self, now_ns, events):
        _, q, dq = self.latest
        s = self.settings
        self.homing = Homing(self.arm, self.ctrl.reference.q[0], self.kp, self.kd,
                             ki=self.kp * 2 * np.pi * s.bandwidth / 5, pos_tol=s.pos_tol,
                             vel_tol=s.vel_tol, settle_time=s.settle_time, timeout=s.timeout)
        duration = self.homing.begin(now_ns / 1e9, q, dq)
        self.phase = 'homing'
        events.append(Event('log', now_ns, {'duration': duration},
                            f'homing to the start of trial {self.trial + 1} ({duration:.2f} s '
                            'move, then the settle test)'))

    def _begin_trial(self, t0_ns, events):
        ref = self.ctrl.reference
        self.trial += 1
        self.t0 = int(t0_ns)
        self.sampler = GridSampler(self.t0, self.dt_ns, ref.n_samples, ref.n_joints,
                                   joint_names=list(self.arm.joint_names))
        for stamp, q, dq, arrived in self._recent:
            # The measurements just before t_0 bracket the first grid point.
            self.sampler.add(stamp, q, dq, now_ns=arrived)
        self._last_k = -1
        self.stats['skipped_ticks'] = 0
        self.in_effect = []            # (k, the effort acting over grid point k), in order
        self.ctrl.begin_trial()
        self.phase = 'trial'
        events.append(Event('trial_start', self.t0, {'trial': self.trial,
                                                     'iteration': self.ctrl.iteration}))

    def _trial_tick(self, now_ns, events):
        ref = self.ctrl.reference
        k = (now_ns - self.t0) // self.dt_ns
        if k < 0:                       # the first grid point is not due yet: hold the start
            self.last_effort = self.homing.command(now_ns / 1e9, self.latest[1], self.latest[2])
            return self.last_effort, events
        k = int(min(k, ref.n_samples - 1))
        if k <= self._last_k:           # a tick early within the same grid period
            return self.last_effort, events
        for missed in range(self._last_k + 1, k):
            # A tick came too late: the robot held the previous command over this point. The
            # controller still steps through it (its bookkeeping stays whole; learning uses
            # the grid states), and the trial is learned from only if few were missed.
            self.stats['skipped_ticks'] += 1
            self._command_at(missed)
            self.in_effect.append((missed, self.last_effort))
        effort = self._command_at(k)
        self.in_effect.append((k, effort))
        self._last_k, self.last_effort = k, effort
        self.sent_k = k
        if k == ref.n_samples - 1:
            # The last sample is measured, not applied (as in the lockstep plants): hold the end.
            self.phase = 'finishing'
            self._end_hold = make_hold('hold_position', self.arm, ref.q[-1], self.kp, self.kd)
            return self._end_hold.command(self.latest[1], self.latest[2]), events
        return effort, events

    def _command_at(self, k):
        newest = self.sampler.latest(self.sampler.t_ns(k))
        if newest is None:
            _, q, dq = self.latest
        else:
            q, dq = newest.q, newest.dq
        return self.ctrl.command(k, q, dq)

    def _end_trial(self, now_ns, events):
        sampler = self.sampler
        sampler.finish()
        counts = sampler.counts()
        values = {'trial': self.trial, 'start_ns': self.t0, 'counts': counts,
                  'skipped_ticks': self.stats['skipped_ticks']}
        reason = None
        skipped = self.stats['skipped_ticks']
        if skipped > self.settings.max_skipped * self.ctrl.reference.n_samples:
            reason = (f'{skipped} of {self.ctrl.reference.n_samples} ticks came too late (more '
                      f'than {self.settings.max_skipped:.0%}): the robot held stale commands')
        elif not sampler.valid_for_learning:
            missing = int(sampler.missing.sum())
            reason = sampler.reason or f'{missing} grid points had no measurements around them'
        if reason is None:
            try:
                record = self.ctrl.close_trial(measured=(sampler.q, sampler.dq))
            except IlcError as exc:
                reason = str(exc)
        if reason is not None:
            self.ctrl.abort_trial()
            self.aborted += 1
            events.append(Event('trial_end', now_ns, {**values, 'reason': reason},
                                f'aborted: {reason}'))
        else:
            self.ctrl.learn(record, update=self.learning)
            self.learned += 1
            events.append(Event('trial_end', now_ns, {**values, 'record': record},
                                'complete'))
        self.stats['skipped_ticks'] = 0
        if self.trial >= self.n_trials:
            self.phase = 'holding'
            self._capture_hold()
            events.append(Event('run_end', now_ns, {'trials': self.trial,
                                                    'complete': self.learned,
                                                    'aborted': self.aborted}, 'done'))
        else:
            self.phase = 'waiting'

    # ---------------------------------------------------------------- holding
    def _capture_hold(self):
        q = self.latest[1] if self.latest is not None else self.ctrl.reference.q[0]
        self._hold = make_hold(self.settings.hold, self.arm, q, self.kp, self.kd)

    def _abort_running(self):
        self.ctrl.abort_trial()

    def _hold_command(self, now_ns):
        return self._hold_effort()

    def _hold_effort(self):
        if self._hold is None:
            self._capture_hold()
        if self.latest is None:
            return np.zeros(len(self.arm.joint_names))
        try:
            return self._hold.command(self.latest[1], self.latest[2])
        except IlcError:
            return np.zeros(len(self.arm.joint_names))

    def _fail(self, now_ns, events, reason):
        if self.phase == 'trial':
            self.ctrl.abort_trial()
            self.aborted += 1
            events.append(Event('trial_end', now_ns, {'trial': self.trial, 'start_ns': self.t0,
                                                      'reason': reason}, f'aborted: {reason}'))
        self.phase, self.reason = 'failed', reason
        self._capture_hold()
        events.append(Event('run_end', now_ns, {'trials': self.trial, 'complete': self.learned,
                                                'aborted': self.aborted, 'reason': reason},
                            f'stopped: {reason}'))
        return self._hold_effort(), events

    def stop(self, now_ns, reason='stopped by the owner'):
        """Stop now (a SIGINT): the running trial is not learned from; returns the hold effort."""
        if self.phase in ('done', 'failed', 'holding'):
            return self._hold_effort(), []
        return self._fail(now_ns, [], reason)


@dataclass
class TrajectoryCommand:
    """One JointTrajectory to send: starts at ``stamp_ns`` (robot clock), points relative to it."""

    stamp_ns: int
    times: np.ndarray              # (m,) s, time_from_start
    positions: np.ndarray          # (m, n) rad
    velocities: np.ndarray         # (m, n) rad/s


class JtcSession(_Pausable):
    """Trials on a position-controlled robot through joint_trajectory_controller (no fast loop).

    Each trial is one trajectory of commanded positions and velocities on the trial's grid (every
    ``stride``-th point), started ``lead`` s after it is sent; the law learns the reference,
    ``r_{i+1}(k) = r_i(k) + L e_i(k + shift)`` (:class:`~.reference_ilc.ReferenceIlc`), from the
    robot's states interpolated onto the grid. Homing is a trajectory to the start (a quintic,
    sent as points every ``homing_dt``) and the settle test on the measured states. Ticks only
    sequence the phases; they need not come at the robot's period.

    Parameters
    ----------
    arm : ArmModel
    ilc : ReferenceIlc
        The law on the trajectory (its ``q_d``, ``dq_d``, ``dt`` define the grid).
    n_trials : int
    homing : HomingSettings
    stride : int
        Send every ``stride``-th grid point (and the last).
    lead : float
        Seconds between sending a trial and its start (the robot's clock).
    """

    def __init__(self, arm, ilc, n_trials, homing=HomingSettings(), stride=1, lead=0.2,
                 homing_dt=0.05):
        from ilc_ros.core.external._arm import sized_pd
        if int(n_trials) != n_trials or n_trials < 1:
            raise IlcConfigError(f'n_trials must be an integer >= 1; got {n_trials!r}')
        if isinstance(stride, bool) or int(stride) != stride or stride < 1:
            raise IlcConfigError(f'stride must be an integer >= 1; got {stride!r}')
        self.arm, self.ilc, self.n_trials = arm, ilc, int(n_trials)
        self.settings, self.stride, self.lead = homing, int(stride), float(lead)
        self.homing_dt = float(homing_dt)
        self.dt_ns = int(round(ilc.dt * 1e9))
        self.kp, self.kd = sized_pd(arm, ilc.q_d[0], bandwidth=homing.bandwidth)
        self.phase, self.reason = 'waiting', None
        self.trial = self.learned = self.aborted = 0
        self.latest = None
        self._recent = deque(maxlen=8)
        self.sampler = None
        self.t0 = None
        self._until = None              # homing: when the move ends (s); trial: its end (ns)
        self._settled_since = None
        self._stale = StaleInput(homing.state_timeout)
        self.stats = {'states': 0, 'rejected_states': 0}

    def on_state(self, stamp_ns, q, dq, now_ns=None):
        """Take one measurement; returns the grid points it resolved in the running trial."""
        q, dq = _take_state(self, stamp_ns, q, dq, now_ns)
        if self.phase == 'trial' and self.sampler is not None:
            return self.sampler.add(int(stamp_ns), q, dq, now_ns=now_ns)
        return []

    def _abort_running(self):
        pass                           # the reference ILC learns only from a finished trial

    def _capture_hold(self):
        pass                           # held where it is when the command is made

    def _hold_command(self, now_ns):
        return self._hold_here(now_ns)

    def _hold_here(self, now_ns):
        q = self.latest[1] if self.latest is not None else self.ilc.q_d[0]
        return TrajectoryCommand(int(now_ns), np.array([0.1]), q[None].copy(),
                                 np.zeros((1, len(q))))

    def _fail(self, now_ns, events, reason):
        if self.phase == 'trial':
            self.aborted += 1
            events.append(Event('trial_end', now_ns, {'trial': self.trial, 'start_ns': self.t0,
                                                      'reason': reason}, f'aborted: {reason}'))
        self.phase, self.reason = 'failed', reason
        events.append(Event('run_end', now_ns, {'trials': self.trial, 'complete': self.learned,
                                                'aborted': self.aborted, 'reason': reason},
                            f'stopped: {reason}'))
        return self._hold_here(now_ns), events

    def stop(self, now_ns, reason='stopped by the owner'):
        """Stop now: hold where the robot is (a one-point trajectory); returns it."""
        if self.phase in ('holding', 'failed'):
            return self._hold_here(now_ns), []
        return self._fail(now_ns, [], reason)

    def tick(self, now_ns):
        """Return ``(TrajectoryCommand or None, events)`` for a tick at ``now_ns``."""
        events = []
        if self.phase in ('holding', 'failed', 'paused') or self.latest is None:
            return None, events
        if self._stale.stale(now_ns / 1e9):
            age = self._stale.age(now_ns / 1e9)
            return self._fail(now_ns, events, f'joint_states stopped: none for {age:.2f} s '
                                              f'(state_timeout {self.settings.state_timeout} s)')
        _, q, dq = self.latest
        s = self.settings
        if self.phase == 'waiting':
            planner = Homing(self.arm, self.ilc.q_d[0], self.kp, self.kd)
            duration = max(planner.begin(now_ns / 1e9, q, dq), self.homing_dt)
            times = np.append(np.arange(0.0, duration, self.homing_dt), duration)
            from ilc_ros.core.external.homing import quintic
            pos, vel = zip(*(quintic(q, self.ilc.q_d[0], duration, t)[:2] for t in times))
            self.phase, self._until, self._settled_since = 'homing', now_ns / 1e9 + duration, None
            events.append(Event('log', now_ns, {'duration': duration},
                                f'homing to the start of trial {self.trial + 1} ({duration:.2f} '
                                's trajectory, then the settle test)'))
            return TrajectoryCommand(int(now_ns), times, np.array(pos), np.array(vel)), events
        if self.phase == 'homing':
            t = now_ns / 1e9
            if t < self._until:
                return None, events
            near = np.all(np.abs(q - self.ilc.q_d[0]) <= s.pos_tol) and np.all(
                np.abs(dq) <= s.vel_tol)
            self._settled_since = (self._settled_since or t) if near else None
            if near and t - self._settled_since >= s.settle_time:
                return self._send_trial(now_ns, events), events
            if t > self._until + s.timeout:
                err = np.abs(q - self.ilc.q_d[0])
                j = int(np.argmax(err))
                return self._fail(now_ns, events, f'homing failed: '
                                  f'{self.arm.joint_names[j]} did not settle within '
                                  f'{s.timeout:g} s: {err[j]:.3g} rad from the start')
            return None, events
        if self.phase == 'trial':
            if self.sampler.complete or now_ns > self.sampler.end_ns + self.sampler.max_gap_ns:
                self._end_trial(now_ns, events)
            return None, events
        return None, events

    def _send_trial(self, now_ns, events):
        from ilc_ros.core.external.reference_ilc import subsample
        ilc = self.ilc
        self.trial += 1
        self.t0 = int(now_ns + self.lead * 1e9)
        self.t0 -= self.t0 % 1000           # whole microseconds: exact in a ROS stamp
        self.sampler = GridSampler(self.t0, self.dt_ns, ilc.n_samples, ilc.n,
                                   joint_names=list(self.arm.joint_names))
        for stamp, q, dq, arrived in self._recent:
            self.sampler.add(stamp, q, dq, now_ns=arrived)
        pos, vel = ilc.commanded()
        times, p, v = subsample(pos, vel, self.stride, ilc.dt)
        self.phase = 'trial'
        self.commanded = (pos, vel)
        events.append(Event('trial_start', self.t0, {'trial': self.trial,
                                                     'iteration': ilc.iteration + 1}))
        return TrajectoryCommand(self.t0, times, p, v)

    def _end_trial(self, now_ns, events):
        sampler = self.sampler
        sampler.finish()
        values = {'trial': self.trial, 'start_ns': self.t0, 'counts': sampler.counts()}
        if not sampler.valid_for_learning:
            missing = int(sampler.missing.sum())
            reason = sampler.reason or f'{missing} grid points had no measurements around them'
            self.aborted += 1
            events.append(Event('trial_end', now_ns, {**values, 'reason': reason},
                                f'aborted: {reason}'))
        else:
            e = self.ilc.q_d - sampler.q
            de = self.ilc.dq_d - sampler.dq
            figures = self.ilc.learn(sampler.q, sampler.dq)
            self.learned += 1
            events.append(Event('trial_end', now_ns, {
                **values, 'figures': figures, 'e': e, 'de': de, 'q': sampler.q.copy(),
                'dq': sampler.dq.copy(), 'commanded': self.commanded}, 'complete'))
        if self.trial >= self.n_trials:
            self.phase = 'holding'
            events.append(Event('run_end', now_ns, {'trials': self.trial,
                                                    'complete': self.learned,
                                                    'aborted': self.aborted}, 'done'))
        else:
            self.phase = 'waiting'
