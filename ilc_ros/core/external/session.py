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

After the last trial, when the run fails, when ``joint_states`` stop for longer than
``state_timeout``, or when the owner stops it, the session **holds** the robot: PD plus gravity
compensation about where it is (``hold_position``) or zero effort (``zero_effort``), from
:mod:`~.hold`. Everything the owner must publish (a trial's start with its reference, its end
with the verdict, the figures) comes back from :meth:`tick` as events; times are integer
nanoseconds of the robot's clock.
"""

from dataclasses import dataclass, field

import numpy as np

from ilc_ros.core.errors import IlcConfigError, IlcError, IlcValueError
from ilc_ros.core.external.hold import make_hold, StaleInput
from ilc_ros.core.external.homing import Homing
from ilc_ros.core.external.resample import GridSampler

PHASES = ('waiting', 'homing', 'trial', 'finishing', 'holding', 'done', 'failed')
HOLDS = ('hold_position', 'zero_effort')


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


class EffortSession:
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
        from ilc_ros.core.external._arm import sized_pd
        if homing.hold not in HOLDS:
            raise IlcConfigError(f'hold must be one of {list(HOLDS)}; got {homing.hold!r}')
        if int(n_trials) != n_trials or n_trials < 1:
            raise IlcConfigError(f'n_trials must be an integer >= 1; got {n_trials!r}')
        self.arm, self.ctrl, self.n_trials = arm, controller, int(n_trials)
        self.settings, self.learning = homing, bool(learning)
        ref = controller.reference
        self.dt_ns = int(round(ref.dt * 1e9))
        self.kp, self.kd = sized_pd(arm, ref.q[0], bandwidth=homing.bandwidth)
        self.phase = 'waiting'
        self.reason = None
        self.trial = 0                 # number of the running (or last) trial
        self.learned = 0
        self.aborted = 0
        self.latest = None             # (stamp_ns, q, dq) of the newest measurement
        self.homing = None
        self.sampler = None
        self.t0 = None
        self._last_k = -1
        self._last_effort = None
        self._hold = None
        self._stale = StaleInput(homing.state_timeout)
        self.stats = {'states': 0, 'rejected_states': 0, 'skipped_ticks': 0}

    # ---------------------------------------------------------------- input
    def on_state(self, stamp_ns, q, dq, now_ns=None):
        """Take one measurement (controlled joints, the session's order); IlcValueError if bad.

        Returns the grid points it resolved in the running trial (for recording).
        """
        q = np.asarray(q, dtype=float)
        dq = np.asarray(dq, dtype=float)
        n = len(self.arm.joint_names)
        if q.shape != (n,) or dq.shape != (n,) or not (np.all(np.isfinite(q))
                                                       and np.all(np.isfinite(dq))):
            self.stats['rejected_states'] += 1
            raise IlcValueError(f'joint state must be {n} finite positions and velocities')
        if self.latest is None or stamp_ns >= self.latest[0]:
            self.latest = (int(stamp_ns), q, dq)
        self._stale.feed((now_ns if now_ns is not None else stamp_ns) / 1e9)
        self.stats['states'] += 1
        if self.phase in ('trial', 'finishing') and self.sampler is not None:
            # (An out-of-order stamp or a clock jump is counted by the sampler.)
            return self.sampler.add(int(stamp_ns), q, dq, now_ns=now_ns)
        return []

    # ---------------------------------------------------------------- ticks
    def tick(self, now_ns):
        """Return ``(effort or None, events)`` for the controller's tick at ``now_ns``."""
        events = []
        if self.phase in ('done', 'failed', 'holding'):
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
            if self.homing.state == 'failed':
                return self._fail(now_ns, events, f'homing failed: {self.homing.reason}')
            if self.homing.state == 'settled':
                self._begin_trial(now_ns + self.dt_ns, events)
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
        self._last_k = -1
        self.ctrl.begin_trial()
        self.phase = 'trial'
        events.append(Event('trial_start', self.t0, {'trial': self.trial,
                                                     'iteration': self.ctrl.iteration}))

    def _trial_tick(self, now_ns, events):
        ref = self.ctrl.reference
        k = (now_ns - self.t0) // self.dt_ns
        if k < 0:                       # the first grid point is not due yet: hold the start
            return self.homing.command(now_ns / 1e9, self.latest[1], self.latest[2]), events
        k = int(min(k, ref.n_samples - 1))
        if k <= self._last_k:           # a tick early within the same grid period
            return self._last_effort, events
        if k > self._last_k + 1:
            self.stats['skipped_ticks'] += k - self._last_k - 1
        newest = self.sampler.latest(self.sampler.t_ns(k))
        if newest is None:
            _, q, dq = self.latest
        else:
            q, dq = newest.q, newest.dq
        effort = self.ctrl.command(k, q, dq, allow_gap=True)
        self._last_k, self._last_effort = k, effort
        if k == ref.n_samples - 1:
            # The last sample is measured, not applied (as in the lockstep plants): hold the end.
            self.phase = 'finishing'
            self._end_hold = make_hold('hold_position', self.arm, ref.q[-1], self.kp, self.kd)
            return self._end_hold.command(q, dq), events
        return effort, events

    def _end_trial(self, now_ns, events):
        sampler = self.sampler
        sampler.finish()
        counts = sampler.counts()
        values = {'trial': self.trial, 'start_ns': self.t0, 'counts': counts,
                  'skipped_ticks': self.stats['skipped_ticks']}
        reason = None
        if self.ctrl.missing_samples:
            reason = f'{self.ctrl.missing_samples} ticks were skipped (late controller)'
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
