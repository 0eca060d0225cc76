"""Homing: bring a robot that cannot be teleported to the trajectory's start; prove it is there.

Between trials a real (or ros2_control-simulated) arm is wherever the last trial left it. A
:class:`Homing` moves it from its measured state at :meth:`Homing.begin` to ``q_start`` and
decides when it has arrived. Times ``t`` are seconds on the controller's clock; positions rad
(m for a prismatic joint), velocities rad/s, efforts N m.

Rules:

- **Path.** A rest-to-rest quintic ``q_d(t) = q0 + (q_start - q0) s(tau)``, ``s = 10 tau^3 -
  15 tau^4 + 6 tau^5``, ``tau = (t - t0) / T``: zero velocity and acceleration at both ends,
  every joint on one clock, never outside the segment ``[q0, q_start]`` (so within the limits
  when both ends are). Its peak speed is ``15/8 |d| / T`` and its peak acceleration
  ``10/sqrt(3) |d| / T^2`` (``d = q_start - q0``), so the duration is the smallest ``T >=
  min_duration`` with both within a fraction of each joint's limits:
  ``T = max(min_duration, 15/8 |d_i| / (f_v v_i), sqrt(10/sqrt(3) |d_i| / (f_a a_i)))``. URDF
  has no acceleration limit: unless given, ``a_i = (effort_i - max|g_i|) / max M_ii`` over
  ``q0`` and ``q_start`` (the acceleration the effort left after gravity gives the joint's own
  inertia; at least 5 % of ``effort_i / M_ii``). A start within ``pos_tol`` on every joint skips
  the move (``T = 0``). The path starts at rest whatever the measured ``dq0``: a robot still
  moving at :meth:`Homing.begin` is braked by the PD.
- **Tracking.** ``tau = g(q) + kp (q_d - q) + kd (dq_d - dq) [+ integral]``, with the gravity
  ``pin.computeGeneralizedGravity`` of the arm's model, clipped to the effort limits. With
  ``ki > 0`` an integral of ``ki (q_start - q)`` runs in the settling phase only (not during
  the move, whose lag would wind it up), clamped to ``integral_limit`` times the effort limits:
  it removes the offset an imperfect model (payload, friction) leaves.
- **Settle test.** After the move (state ``'settling'``) the robot is settled when every joint
  has ``|q - q_start| <= pos_tol`` and ``|dq| <= vel_tol`` at every call for ``settle_time``
  seconds in a row (state ``'settled'``). If that has not happened ``timeout`` seconds after
  the move ended, the state is ``'failed'`` and :attr:`Homing.reason` names the joint furthest
  out of its tolerance, e.g. ``joint2 did not settle within 10 s: 0.031 rad from the start
  (effort at its 5 N m limit)``. :meth:`Homing.command` keeps returning the same law in either
  end state; the caller decides what follows (the trial, or its fault behaviour).
"""

import math

import numpy as np

from ilc_ros.core.errors import IlcConfigError, IlcValueError
from ilc_ros.core.external._arm import ArmDynamics

HOMING_STATES = ('idle', 'moving', 'settling', 'settled', 'failed')
_PEAK_SPEED = 15.0 / 8.0                # max s'(tau)
_PEAK_ACCEL = 10.0 / math.sqrt(3.0)     # max |s''(tau)|


def quintic(q0, q1, duration, t):
    """Sample the rest-to-rest quintic from ``q0`` to ``q1`` over ``duration`` s at ``t`` s.

    Returns ``(q, dq, ddq)``; before 0 it is ``q0`` at rest, after ``duration`` ``q1`` at rest.
    """
    q0 = np.asarray(q0, dtype=float)
    d = np.asarray(q1, dtype=float) - q0
    if duration <= 0.0 or t >= duration:
        return q0 + d, np.zeros_like(d), np.zeros_like(d)
    tau = max(t, 0.0) / duration
    s = tau ** 3 * (10.0 + tau * (-15.0 + 6.0 * tau))
    ds = 30.0 * tau ** 2 * (1.0 - tau) ** 2 / duration
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / duration ** 2
    return q0 + d * s, d * ds, d * dds


def move_duration(distance, velocity_limits, acceleration_limits, min_duration=0.0):
    """Shortest quintic duration (s) keeping every joint within its speed and acceleration limit.

    ``distance``, ``velocity_limits``, ``acceleration_limits``: shape (n,), the limits > 0 and
    possibly infinite (no bound from that joint).
    """
    d = np.abs(np.asarray(distance, dtype=float))
    with np.errstate(divide='ignore', invalid='ignore'):
        t_v = np.where(d > 0.0, _PEAK_SPEED * d / velocity_limits, 0.0)
        t_a = np.where(d > 0.0, np.sqrt(_PEAK_ACCEL * d / acceleration_limits), 0.0)
    return float(max(min_duration, np.max(t_v, initial=0.0), np.max(t_a, initial=0.0)))


def _positive(name, value, allow_zero=False):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise IlcConfigError(f'homing: {name} must be a number; got {value!r}') from None
    if not math.isfinite(value) or value < 0.0 or (value == 0.0 and not allow_zero):
        need = '>= 0' if allow_zero else '> 0'
        raise IlcConfigError(f'homing: {name} must be finite and {need}; got {value}')
    return value


class Homing:
    """Move to ``q_start`` on a quintic with PD + gravity compensation, then a settle test.

    Parameters
    ----------
    arm : ArmModel-like
        ``model``, ``lower``, ``upper``, ``velocity_limits``, ``effort_limits`` (see
        :mod:`ilc_ros.core.external._arm`).
    q_start : array_like, shape (n,)
        Where to go: the trajectory's start ``q_d(0)`` (rad), within the position limits.
    kp, kd : array_like, shape (n,) or scalar
        PD gains (N m/rad, N m s/rad), > 0; :func:`~ilc_ros.core.external._arm.sized_pd`
        sizes them from the model.
    ki : array_like or scalar
        Integral gain (N m/(rad s)), >= 0, settling phase only. Default 0. A joint that sees
        only its inertia, with the gains of ``sized_pd(bandwidth=f, damping=zeta)``, is stable
        for ``ki < 2 zeta w kp`` (Routh; ``w = 2 pi f``); ``ki = kp w / 5`` settles well.
    integral_limit : float
        The integral term's bound as a fraction of each effort limit, in (0, 1].
    velocity_fraction, acceleration_fraction : float
        Fractions of the limits the path may use, in (0, 1].
    acceleration_limits : array_like or None
        rad/s^2 per joint; None: from the effort limits (module docstring).
    pos_tol, vel_tol : float
        Settle tolerances (rad, rad/s), > 0.
    settle_time : float
        How long (s) the tolerances must hold without a break, >= 0.
    timeout : float
        Seconds after the move's end by which the robot must have settled, > 0.
    min_duration : float
        Shortest move (s), >= 0.
    """

    def __init__(self, arm, q_start, kp, kd, ki=0.0, integral_limit=0.2, velocity_fraction=0.25,
                 acceleration_fraction=0.25, acceleration_limits=None, pos_tol=2e-3,
                 vel_tol=1e-2, settle_time=0.5, timeout=10.0, min_duration=0.5):
        self.dyn = dyn = ArmDynamics(arm, 'homing')
        self.joint_names = dyn.joint_names
        self.units = tuple('m' if kind == 'prismatic' else 'rad'
                           for kind in (getattr(arm, 'joint_types', ()) or ('revolute',) * dyn.n))
        try:
            self.q_start = np.array(dyn.state('homing', q_start))
        except IlcValueError as exc:
            raise IlcConfigError(str(exc).replace('position', 'q_start', 1)) from None
        dyn.within_position_limits('homing', self.q_start, 'the start')
        self.kp = dyn.gains('kp', kp, 'homing')
        self.kd = dyn.gains('kd', kd, 'homing')
        self.ki = dyn.gains('ki', ki, 'homing', allow_zero=True)
        self.integral_limit = _positive('integral_limit', integral_limit)
        for name, value in (('integral_limit', self.integral_limit),
                            ('velocity_fraction', velocity_fraction),
                            ('acceleration_fraction', acceleration_fraction)):
            if not 0.0 < _positive(name, value) <= 1.0:
                raise IlcConfigError(f'homing: {name} must lie in (0, 1]; got {value}')
        self.velocity_fraction = float(velocity_fraction)
        self.acceleration_fraction = float(acceleration_fraction)
        self.acceleration_limits = (None if acceleration_limits is None else
                                    dyn.gains('acceleration_limits', acceleration_limits,
                                              'homing'))
        self.pos_tol = _positive('pos_tol', pos_tol)
        self.vel_tol = _positive('vel_tol', vel_tol)
        self.settle_time = _positive('settle_time', settle_time, allow_zero=True)
        self.timeout = _positive('timeout', timeout)
        self.min_duration = _positive('min_duration', min_duration, allow_zero=True)
        self.state = 'idle'
        self.reason = None
        self.q0 = None
        self.t0 = self.duration = self.settled_at = None
        self._since = self._last_t = None
        self._integral = np.zeros(dyn.n)
        self.saturated = np.zeros(dyn.n, dtype=bool)

    # ------------------------------------------------------------------ plan
    def _acceleration_limits(self, q0):
        if self.acceleration_limits is not None:
            return self.acceleration_limits
        dyn = self.dyn
        mass = np.maximum(dyn.mass_diagonal(q0), dyn.mass_diagonal(self.q_start))
        grav = np.maximum(np.abs(dyn.gravity(q0)), np.abs(dyn.gravity(self.q_start)))
        spare = np.maximum(dyn.effort_limits - grav, 0.05 * dyn.effort_limits)
        return spare / mass

    def begin(self, t, q, dq):
        """Start homing at time ``t`` (s) from the measured state ``(q, dq)``; returns T (s)."""
        q, dq = self.dyn.state('homing', q, dq)
        t = self._time(t)
        self.q0 = q.copy()
        distance = self.q_start - q
        if np.all(np.abs(distance) <= self.pos_tol):
            self.duration = 0.0
        else:
            self.duration = move_duration(
                distance, self.velocity_fraction * self.dyn.velocity_limits,
                self.acceleration_fraction * self._acceleration_limits(q), self.min_duration)
        self.t0 = t
        self.state = 'moving'
        self.reason = self.settled_at = self._since = None
        self._last_t = t
        self._integral[:] = 0.0
        self.saturated[:] = False
        return self.duration

    def desired(self, t):
        """Desired ``(q, dq, ddq)`` at time ``t`` (s) of the current homing."""
        if self.t0 is None:
            raise IlcValueError('homing: begin() must come before desired() or command()')
        return quintic(self.q0, self.q_start, self.duration, t - self.t0)

    @staticmethod
    def _time(t):
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise IlcValueError(f'homing: time must be a number of seconds; got {t!r}') from None
        if not math.isfinite(t):
            raise IlcValueError(f'homing: time must be finite; got {t}')
        return t

    # ------------------------------------------------------------------ loop
    def command(self, t, q, dq):
        """Effort (N m, shape (n,), within the limits) at time ``t`` (s) for the state (q, dq).

        Also advances :attr:`state` (``'moving'`` -> ``'settling'`` -> ``'settled'`` or
        ``'failed'``) from this measurement.
        """
        if self.t0 is None:
            raise IlcValueError('homing: begin() must come before desired() or command()')
        t = self._time(t)
        q, dq = self.dyn.state('homing', q, dq)
        elapsed = t - self.t0
        if self.state == 'moving' and elapsed >= self.duration:
            self.state = 'settling'
        q_d, dq_d, _ = quintic(self.q0, self.q_start, self.duration, elapsed)
        if self.state in ('settling', 'settled', 'failed'):
            step = max(t - self._last_t, 0.0)
            if np.any(self.ki > 0.0) and step > 0.0:
                bound = self.integral_limit * self.dyn.effort_limits
                self._integral = np.clip(self._integral + self.ki * (q_d - q) * step,
                                         -bound, bound)
        if self.state == 'settling':
            self._settle_test(t, elapsed, q, dq)
        self._last_t = t
        tau = (self.dyn.gravity(q) + self.kp * (q_d - q) + self.kd * (dq_d - dq)
               + self._integral)
        tau, self.saturated = self.dyn.clip(tau)
        return tau

    def _settle_test(self, t, elapsed, q, dq):
        err = np.abs(q - self.q_start)
        speed = np.abs(dq)
        if np.all(err <= self.pos_tol) and np.all(speed <= self.vel_tol):
            if self._since is None:
                self._since = t
            if t - self._since >= self.settle_time:
                self.state = 'settled'
                self.settled_at = t
            return
        self._since = None
        if elapsed - self.duration > self.timeout:
            self.state = 'failed'
            self.reason = self._failure(err, speed)

    def _failure(self, err, speed):
        ratio = np.maximum(err / self.pos_tol, speed / self.vel_tol)
        j = int(np.argmax(ratio))
        unit = self.units[j]
        parts = []
        if err[j] > self.pos_tol:
            parts.append(f'{err[j]:.3g} {unit} from the start')
        if speed[j] > self.vel_tol:
            parts.append(f'moving at {speed[j]:.3g} {unit}/s')
        text = (f'{self.joint_names[j]} did not settle within {self.timeout:g} s: '
                f'{", ".join(parts)} (tolerances {self.pos_tol:g} {unit}, {self.vel_tol:g} '
                f'{unit}/s)')
        if self.saturated[j]:
            force = 'N' if unit == 'm' else 'N m'
            text += f'; effort at its {self.dyn.effort_limits[j]:g} {force} limit'
        return text

    @property
    def settle_duration(self):
        """Seconds from :meth:`begin` to settled, or None."""
        return None if self.settled_at is None else self.settled_at - self.t0
