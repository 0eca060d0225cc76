"""What a controller leaves a robot doing after the last trial or on a fault; a stale-input watch.

Two behaviours (``HOLD_BEHAVIOURS``), each an object with ``command(q, dq) -> effort`` (N m,
shape (n,)):

- ``'hold_position'`` (:class:`HoldPosition`): ``g(q) + kp (q_hold - q) - kd dq`` clipped to
  the effort limits, around a position captured once (the state when the fault or the end
  came); the gravity is ``pin.computeGeneralizedGravity`` of the arm's model. It needs a
  trustworthy state: a non-finite ``q`` or ``dq`` raises IlcValueError, and the caller then
  falls back to ``'zero_effort'``.
- ``'zero_effort'`` (:class:`ZeroEffort`): zeros whatever the state (it reads none). An arm
  whose brakes or gravity balance hold it, or a simulation, is left passive.

:class:`StaleInput` is the watchdog for "``joint_states`` stopped for longer than a timeout":
times are seconds on the controller's clock.
"""

import math

import numpy as np

from ilc_ros.core.errors import IlcConfigError, IlcValueError
from ilc_ros.core.external._arm import ArmDynamics

HOLD_BEHAVIOURS = ('hold_position', 'zero_effort')


class HoldPosition:
    """PD plus gravity compensation around ``q_hold``.

    Parameters
    ----------
    arm : ArmModel-like
    q_hold : array_like, shape (n,)
        The position to hold (rad), finite (it may lie outside the limits: a fault may have
        left the arm there, and holding beats falling).
    kp, kd : array_like, shape (n,) or scalar
        Gains (N m/rad, N m s/rad), > 0.
    """

    behaviour = 'hold_position'

    def __init__(self, arm, q_hold, kp, kd):
        self.dyn = ArmDynamics(arm, 'hold')
        try:
            self.q_hold = np.array(self.dyn.state('hold', q_hold))
        except IlcValueError as exc:
            raise IlcConfigError(str(exc).replace('position', 'q_hold', 1)) from None
        self.kp = self.dyn.gains('kp', kp, 'hold')
        self.kd = self.dyn.gains('kd', kd, 'hold')
        self.saturated = np.zeros(self.dyn.n, dtype=bool)

    def command(self, q, dq):
        """Effort (N m) holding ``q_hold`` from the state ``(q, dq)`` (rad, rad/s)."""
        q, dq = self.dyn.state('hold', q, dq)
        tau, self.saturated = self.dyn.pd_gravity(q, dq, self.q_hold, 0.0, self.kp, self.kd)
        return tau


class ZeroEffort:
    """Zero effort on every joint, whatever the state."""

    behaviour = 'zero_effort'

    def __init__(self, n_joints):
        if isinstance(n_joints, bool) or int(n_joints) != n_joints or n_joints < 1:
            raise IlcConfigError(f'zero_effort: n_joints must be an integer >= 1; got '
                                 f'{n_joints!r}')
        self.n = int(n_joints)

    def command(self, q=None, dq=None):
        """Zeros, shape (n,) (the state is not read)."""
        return np.zeros(self.n)


def make_hold(behaviour, arm, q, kp, kd):
    """Return the behaviour named ``behaviour`` (``HOLD_BEHAVIOURS``) around the position ``q``.

    ``'zero_effort'`` reads none of ``q``, ``kp``, ``kd`` (so a fault with a non-finite state
    still gets a behaviour).
    """
    if behaviour == 'hold_position':
        return HoldPosition(arm, q, kp, kd)
    if behaviour == 'zero_effort':
        return ZeroEffort(ArmDynamics(arm, 'hold').n)
    raise IlcConfigError(f'hold behaviour must be one of {HOLD_BEHAVIOURS}; got {behaviour!r}')


def _seconds(name, value):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise IlcValueError(f'StaleInput: {name} must be a number of seconds; got '
                            f'{value!r}') from None
    if not math.isfinite(value):
        raise IlcValueError(f'StaleInput: {name} must be finite; got {value}')
    return value


class StaleInput:
    """Watchdog: is the input older than ``timeout_s``.

    Parameters
    ----------
    timeout_s : float
        Longest silence (s) that is not stale, > 0.
    start : float or None
        If given, the time (s) the watch starts: without any :meth:`feed`, the input is stale
        ``timeout_s`` after it ("never came"). If None, nothing is stale before the first feed.

    A clock that runs backwards (``now`` before the last feed: a sim-time reset) gives age 0:
    the watch never fires on it; detect clock resets from the stamps
    (:class:`~ilc_ros.core.external.resample.GridSampler`).
    """

    def __init__(self, timeout_s, start=None):
        self.timeout_s = _seconds('timeout_s', timeout_s)
        if self.timeout_s <= 0.0:
            raise IlcConfigError(f'StaleInput: timeout_s must be > 0; got {timeout_s}')
        self.last = None if start is None else _seconds('start', start)
        self.fed = False

    def feed(self, now):
        """Input arrived at ``now`` (s)."""
        self.last = _seconds('now', now)
        self.fed = True

    def age(self, now):
        """Seconds since the last feed (or the start), >= 0; None before either."""
        if self.last is None:
            return None
        return max(_seconds('now', now) - self.last, 0.0)

    def stale(self, now):
        """Whether the input is older than the timeout at ``now`` (s)."""
        age = self.age(now)
        return age is not None and age > self.timeout_s
