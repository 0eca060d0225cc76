"""What ros2_controllers' joint_trajectory_controller does with a trajectory, for a plant.

Sampling replicates ``joint_trajectory_controller/src/trajectory.cpp`` of ros2_controllers'
``jazzy`` branch (commit ed360c97d), ``Trajectory::sample`` and
``Trajectory::interpolate_between_points`` (default ``interpolation_method: splines``), with the
controller's use of them in ``JointTrajectoryController::update`` and the checks of
``JointTrajectoryController::validate_trajectory_msg`` (``joint_trajectory_controller.cpp``):

- **Degree per segment.** Between two points the spline is *linear* in position when either
  lacks velocities (velocity = the slope, acceleration 0), *cubic* (Hermite: positions and
  velocities at both ends) when both have velocities and not both accelerations, and *quintic*
  (positions, velocities, accelerations at both ends) when both have all three; the
  coefficients are those of ``interpolate_between_points``. A sample outside its segment is
  clamped to the segment's end and linear, as there.
- **Start.** A trajectory whose ``start_time`` is 0 starts at its first sample ("now"); any
  other start is absolute (s, the plant's clock). At its first sample the controller records the
  *point before the trajectory*: the current state (``interpolate_from_desired_state`` false,
  the default) with velocities (zeros when the state has none but the first point has) and zero
  accelerations when the first point has accelerations. Before the first point's time the
  sample interpolates from that point to the first one; at or after it, the segment ``t_i <= t
  < t_{i+1}`` is used.
- **End.** From the last point's time on, the sample is the last point (its velocities and
  accelerations, zeros where none): the controller holds it. Before any trajectory the
  controller holds the position of its first update (``on_activate``: ``set_hold_position``).
- **Refused** (IlcValueError, naming it): no points; times not strictly increasing or negative;
  a row of the wrong length; a non-finite value; accelerations without velocities (the
  sampler has no branch for them: its positions would come out zero); a last point with a
  velocity above float epsilon unless ``allow_nonzero_velocity_at_trajectory_end`` (false by
  default in jazzy); an absolute start that ends before ``now`` when ``now`` is given.
- **Not replicated**: the ``effort`` field, angle wrap-around, partial goals (every joint must be
  given), the tolerances and goal checks, ``allow_integration_in_goal_trajectories``
  (positions are required), speed scaling, and ``interpolation_method: none``.

On top, the *hardware*: a position-controlled drive tracking the controller's command with
``g(q) + kp (q_c - q) + kd (dq_c - dq)`` (gravity ``pin.computeGeneralizedGravity``), clipped to
the effort limits and run at the plant's rate, so the arm lags the trajectory and there is an
error for reference learning to remove. The command ``(q_c, dq_c)`` is the sample at ``t +
lookahead``: JointTrajectoryController writes the sample of the *next* cycle (``command_next_``
at ``traj_time_ + update_period_``), so ``lookahead`` = the controller's update period
replicates it (0 samples at ``t``). ``velocity_feedforward=False`` makes the drive a pure
position loop (``kd`` damps ``dq`` towards 0).

Times are seconds (float) on the plant's clock; positions rad, velocities rad/s, efforts N m.
"""

import bisect
import math

import numpy as np

from ilc_ros.core.errors import IlcConfigError, IlcValueError
from ilc_ros.core.external._arm import ArmDynamics

FLOAT_EPSILON = float(np.finfo(np.float32).eps)    # std::numeric_limits<float>::epsilon()


class _Point:
    __slots__ = ('positions', 'velocities', 'accelerations')

    def __init__(self, positions, velocities=None, accelerations=None):
        self.positions = positions
        self.velocities = velocities
        self.accelerations = accelerations


def segment_coefficients(state_a, state_b, between, has_velocity, has_accel):
    """Polynomial coefficients ``[c0, c1, ...]`` (each shape (n,)) of one segment.

    Those of ``Trajectory::interpolate_between_points``: degree 1 (positions only), 3 (with
    velocities) or 5 (with velocities and accelerations), for a segment of ``between`` s, with
    its powers and its order of operations (:func:`evaluate` likewise), so the values are the
    C++ ones to the last bit where numpy's float64 arithmetic is IEEE (it is).
    """
    pa, pb = state_a.positions, state_b.positions
    zeros = np.zeros_like(pa)
    if not has_velocity and not has_accel:
        return [pa, (pb - pa) / between if between != 0.0 else zeros]
    if has_velocity and not has_accel:
        va, vb = state_a.velocities, state_b.velocities
        T1 = between
        T2 = T1 * T1
        T3 = T2 * T1
        if between == 0.0:
            return [pa, va, zeros, zeros]
        return [pa, va, (-3.0 * pa + 3.0 * pb - 2.0 * va * T1 - vb * T1) / T2,
                (2.0 * pa - 2.0 * pb + va * T1 + vb * T1) / T3]
    if has_velocity and has_accel:
        va, vb = state_a.velocities, state_b.velocities
        aa, ab = state_a.accelerations, state_b.accelerations
        T1 = between
        T2 = T1 * T1
        T3 = T2 * T1
        T4 = T3 * T1
        T5 = T4 * T1
        if between == 0.0:
            return [pa, va, 0.5 * aa, zeros, zeros, zeros]
        return [pa, va, 0.5 * aa,
                (-20.0 * pa + 20.0 * pb - 3.0 * aa * T2 + ab * T2 - 12.0 * va * T1
                 - 8.0 * vb * T1) / (2.0 * T3),
                (30.0 * pa - 30.0 * pb + 3.0 * aa * T2 - 2.0 * ab * T2 + 16.0 * va * T1
                 + 14.0 * vb * T1) / (2.0 * T4),
                (-12.0 * pa + 12.0 * pb - aa * T2 + ab * T2 - 6.0 * va * T1
                 - 6.0 * vb * T1) / (2.0 * T5)]
    # accelerations without velocities: trajectory.cpp leaves the output at zeros; refused
    # by set_trajectory, so never reached
    raise IlcValueError('JTC: accelerations without velocities cannot be interpolated')


def evaluate(coefficients, t):
    """``(positions, velocities, accelerations)`` of a segment's polynomial at ``t`` s into it."""
    c = coefficients
    if len(c) == 2:
        return c[0] + t * c[1], c[1].copy(), np.zeros_like(c[0])
    t2 = t * t
    t3 = t2 * t
    if len(c) == 4:
        return (c[0] + t * c[1] + t2 * c[2] + t3 * c[3],
                c[1] + t * 2.0 * c[2] + t2 * 3.0 * c[3],
                2.0 * c[2] + t * 6.0 * c[3])
    t4 = t3 * t
    t5 = t4 * t
    return (c[0] + t * c[1] + t2 * c[2] + t3 * c[3] + t4 * c[4] + t5 * c[5],
            c[1] + t * 2.0 * c[2] + t2 * 3.0 * c[3] + t3 * 4.0 * c[4] + t4 * 5.0 * c[5],
            2.0 * c[2] + t * 6.0 * c[3] + t2 * 12.0 * c[4] + t3 * 20.0 * c[5])


def _degree_flags(state_a, state_b):
    return (state_a.velocities is not None and state_b.velocities is not None,
            state_a.accelerations is not None and state_b.accelerations is not None)


def interpolate_between_points(time_a, state_a, time_b, state_b, sample_time):
    """``Trajectory::interpolate_between_points``: ``(positions, velocities, accelerations)``.

    ``state_a``, ``state_b``: objects with ``positions``, ``velocities``, ``accelerations``
    (arrays of shape (n,), or None where the point has none). Times in seconds. A sample
    before ``time_a`` or after ``time_b`` is clamped to that end and linear, as there.
    """
    so_far = sample_time - time_a
    between = time_b - time_a
    has_velocity, has_accel = _degree_flags(state_a, state_b)
    if so_far < 0.0:
        so_far = 0.0
        has_velocity = has_accel = False
    if so_far > between:
        so_far = between
        has_velocity = has_accel = False
    return evaluate(segment_coefficients(state_a, state_b, between, has_velocity, has_accel),
                    so_far)


def _time(name, value):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise IlcValueError(f'JTC: {name} must be a number of seconds; got {value!r}') from None
    if not math.isfinite(value):
        raise IlcValueError(f'JTC: {name} must be finite; got {value}')
    return value


class JtcEmulator:
    """joint_trajectory_controller's sampling plus a PD + gravity position drive (module doc).

    Parameters
    ----------
    arm : ArmModel-like
    kp, kd : array_like, shape (n,) or scalar
        The drive's gains (N m/rad, N m s/rad), > 0.
    lookahead : float
        Seconds ahead of ``t`` the command is sampled (JTC: one update period), >= 0.
    velocity_feedforward : bool
        Whether the drive tracks the sampled velocity (else damps towards zero velocity).
    allow_nonzero_velocity_at_trajectory_end : bool
        JTC's parameter of that name (default false, as in jazzy).
    """

    def __init__(self, arm, kp, kd, lookahead=0.0, velocity_feedforward=True,
                 allow_nonzero_velocity_at_trajectory_end=False):
        self.dyn = ArmDynamics(arm, 'JTC')
        self.n = self.dyn.n
        self.joint_names = self.dyn.joint_names
        self.kp = self.dyn.gains('kp', kp, 'JTC')
        self.kd = self.dyn.gains('kd', kd, 'JTC')
        try:
            self.lookahead = _time('lookahead', lookahead)
        except IlcValueError as exc:
            raise IlcConfigError(str(exc)) from None
        if self.lookahead < 0.0:
            raise IlcConfigError(f'JTC: lookahead must be >= 0 s; got {lookahead}')
        self.velocity_feedforward = bool(velocity_feedforward)
        self.allow_nonzero_end_velocity = bool(allow_nonzero_velocity_at_trajectory_end)
        self._times = None             # (m,) time_from_start, s
        self._points = None            # list of _Point
        self._start = 0.0              # trajectory_start_time_ (s), 0: at the first sample
        self._sampled = False
        self._before = None            # (time, _Point): the point before the trajectory
        self.holding = True            # no trajectory yet: hold the first position seen
        self.saturated = np.zeros(self.n, dtype=bool)

    # ------------------------------------------------------------------ input
    def _rows(self, name, value, m, order):
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            raise IlcValueError(f'JTC: {name} are not numeric') from None
        if arr.ndim != 2 or arr.shape != (m, self.n):
            raise IlcValueError(f'JTC: {name} must be {m} rows of {self.n} values (one per '
                                f'point and joint); got shape {arr.shape}')
        bad = np.argwhere(~np.isfinite(arr))
        if bad.size:
            i, j = (int(x) for x in bad[0])
            raise IlcValueError(f'JTC: {name} of point {i}, joint {self.joint_names[order[j]]},'
                                f' is {arr[i, j]}')
        out = np.empty_like(arr)
        out[:, order] = arr
        return out

    def set_trajectory(self, start_time, times, positions, velocities=None, accelerations=None,
                       joint_names=None, now=None):
        """Replace the trajectory (as a new JointTrajectory message does).

        Parameters
        ----------
        start_time : float
            ``header.stamp`` (s); 0 starts the trajectory at its first sample.
        times : array_like, shape (m,)
            ``time_from_start`` of each point (s), >= 0, strictly increasing.
        positions : array_like, shape (m, n)
            rad, one row per point.
        velocities : array_like, shape (m, n), or None
            rad/s; with them the segments are cubic.
        accelerations : array_like, shape (m, n), or None
            rad/s^2 (needs velocities); with them the segments are quintic.
        joint_names : sequence of str or None
            The message's joint order (a permutation of the arm's joints); None: the arm's.
        now : float or None
            The plant's time (s), to refuse an absolute trajectory that already ended.
        """
        start_time = _time('start_time', start_time)
        order = self._order(joint_names)
        try:
            times = np.array(times, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise IlcValueError('JTC: time_from_start values are not numeric') from None
        m = times.size
        if m == 0:
            raise IlcValueError('JTC: the trajectory has no points')
        if not np.all(np.isfinite(times)) or times[0] < 0.0:
            raise IlcValueError(f'JTC: time_from_start must be finite and >= 0; got '
                                f'{times[:3].tolist()}...')
        steps = np.nonzero(np.diff(times) <= 0.0)[0]
        if steps.size:
            i = int(steps[0])
            raise IlcValueError(f'JTC: time between points {i} and {i + 1} is not strictly '
                                f'increasing, it is {times[i]:.9g} and {times[i + 1]:.9g} s')
        pos = self._rows('positions', positions, m, order)
        vel = None if velocities is None else self._rows('velocities', velocities, m, order)
        acc = None if accelerations is None else self._rows('accelerations', accelerations, m,
                                                            order)
        if acc is not None and vel is None:
            raise IlcValueError('JTC: accelerations given without velocities')
        if vel is not None and not self.allow_nonzero_end_velocity:
            moving = np.nonzero(np.abs(vel[-1]) > FLOAT_EPSILON)[0]
            if moving.size:
                j = int(moving[0])
                raise IlcValueError(f'JTC: velocity of the last trajectory point of joint '
                                    f'{self.joint_names[j]} is not zero: {vel[-1, j]:.15f}')
        if start_time != 0.0 and now is not None:
            now = _time('now', now)
            if start_time + times[-1] < now:
                raise IlcValueError(f'JTC: trajectory with start {start_time:.9f} s ends in the'
                                    f' past ({start_time + times[-1]:.9f} s < now {now:.9f} s)')
        self._times = times
        self._points = [_Point(pos[i], None if vel is None else vel[i],
                               None if acc is None else acc[i]) for i in range(m)]
        self._start = start_time
        self._sampled = False
        self._before = None
        self.holding = False

    def _order(self, joint_names):
        if joint_names is None:
            return np.arange(self.n)
        names = [str(name) for name in joint_names]
        unknown = [name for name in names if name not in self.joint_names]
        if unknown:
            raise IlcValueError(f"JTC: joint {unknown[0]} doesn't match the controller's joints"
                                f' {list(self.joint_names)}')
        if len(set(names)) != len(names) or len(names) != self.n:
            raise IlcValueError(f'JTC: the trajectory must name each of the {self.n} joints once;'
                                f' got {names}')
        return np.array([self.joint_names.index(name) for name in names])

    # ------------------------------------------------------------------ sampling
    @property
    def start_time(self):
        """``trajectory_start_time_`` (s): the given start, or the first sample's time."""
        return self._start

    @property
    def end_time(self):
        """Time (s) of the last point, once the start is known; else None."""
        if self._times is None or (self._start == 0.0 and not self._sampled):
            return None
        return self._start + float(self._times[-1])

    def _first_sample(self, t, q, dq):
        """Record the point before the trajectory and the start time (the first update)."""
        if self.holding:
            if q is None:
                raise IlcValueError('JTC: holding needs the current position at the first '
                                    'sample')
            q = self.dyn.state('JTC', q)
            self._times = np.zeros(1)
            self._points = [_Point(q.copy())]
            self._start = t
            self._before = (t, _Point(q.copy()))
            self._start_sampling()
            return
        first = self._points[0]
        if q is None:
            first_time = (t if self._start == 0.0 else self._start) + self._times[0]
            if first_time > t:
                raise IlcValueError('JTC: the first sample of a trajectory needs the current '
                                    'state (q, dq): its first point is in the future')
            q = first.positions
            dq = None
        else:
            q = self.dyn.state('JTC', q)
            if dq is not None:
                dq = self.dyn.state('JTC', q, dq)[1]
        vel = dq.copy() if dq is not None else (None if first.velocities is None else
                                                np.zeros(self.n))
        acc = None if first.accelerations is None else np.zeros(self.n)
        self._before = (t, _Point(np.array(q, dtype=float), vel, acc))
        if self._start == 0.0:
            self._start = t
        self._start_sampling()

    def _start_sampling(self):
        self._abs_times = (self._start + self._times).tolist()
        self._coefficients = {}
        self._sampled = True

    def _sample(self, t):
        before_t, before = self._before
        if t < before_t:          # JTC: sample() returns false; the drive keeps the old command
            return before.positions.copy(), np.zeros(self.n), np.zeros(self.n)
        abs_times = self._abs_times
        if t < abs_times[0]:
            i = -1                            # from the point before the trajectory
        else:
            i = bisect.bisect_right(abs_times, t) - 1
            if i >= len(self._points) - 1:
                last = self._points[-1]
                zeros = np.zeros(self.n)
                return (last.positions.copy(),
                        zeros.copy() if last.velocities is None else last.velocities.copy(),
                        zeros if last.accelerations is None else last.accelerations.copy())
        coefficients = self._coefficients.get(i)
        if coefficients is None:
            a, b = (before, self._points[0]) if i < 0 else (self._points[i], self._points[i + 1])
            t_a = before_t if i < 0 else abs_times[i]
            coefficients = (t_a, segment_coefficients(a, b, abs_times[i + 1] - t_a,
                                                      *_degree_flags(a, b)))
            self._coefficients[i] = coefficients
        t_a, c = coefficients
        return evaluate(c, t - t_a)

    def desired(self, t, q=None, dq=None):
        """Return the controller's sample at ``t`` (s): ``(q, dq, ddq)``, each shape (n,).

        ``q``, ``dq``: the current state, read at the first sample of a trajectory (the point
        before it) or, before any trajectory, for the position to hold.
        """
        t = _time('time', t)
        if not self._sampled:
            self._first_sample(t, q, dq)
        return self._sample(t)

    def effort(self, t, q, dq):
        """Return the drive's torque command at ``t`` (s) for a state: N m, within the limits."""
        t = _time('time', t)
        q, dq = self.dyn.state('JTC', q, dq)
        if not self._sampled:
            self._first_sample(t, q, dq)
        q_c, dq_c, _ = self._sample(t + self.lookahead)
        if not self.velocity_feedforward:
            dq_c = 0.0
        tau, self.saturated = self.dyn.pd_gravity(q, dq, q_c, dq_c, self.kp, self.kd)
        return tau

    def done(self, t):
        """Whether ``t`` (s) is at or past the last point (the controller holds it)."""
        end = self.end_time
        return end is not None and _time('time', t) >= end
