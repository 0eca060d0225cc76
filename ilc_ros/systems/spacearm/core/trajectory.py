"""Desired trajectories of the space manipulator: the base attitude held, the arm on a quadratic.

The surviving text of Walker and Wee says only that "a quadratic polynomial was used to generate
the desired trajectory". Here each arm joint follows

* ``'quadratic'`` (default): ``q_d(t) = q_0 + delta (t / t_f)^2``, constant acceleration
  ``2 delta / t_f^2`` from rest; the trial ends moving at ``2 delta / t_f`` (the plant is reset
  before the next trial);
* ``'quadratic_rest'``: two quadratic pieces, constant acceleration to ``t_f / 2`` and the
  opposite after, rest to rest.

The base attitude reference is its initial value (the identity: yaw = pitch = roll = 0) with zero
rates. The channels are ``(base_yaw, base_pitch, base_roll, arm_joint1..n)`` (rad, rad/s,
rad/s^2), as the controllers' coordinates ``y``.
"""

import numpy as np

from ilc_ros.core.errors import IlcValueError
from ilc_ros.core.trajectory import Reference

TRAJECTORIES = ('quadratic', 'quadratic_rest')
DEFAULT_START = (0.0, 0.5, -1.0)      # rad, cycled over the joints
DEFAULT_DELTA = (0.5, -0.6, 0.9)      # rad, cycled over the joints


def cycle(pattern, n):
    """``pattern`` repeated to length n, as floats."""
    pattern = tuple(float(v) for v in pattern)
    if not pattern:
        raise IlcValueError('a per-joint pattern needs at least one value')
    return np.array([pattern[i % len(pattern)] for i in range(n)])


def arm_trajectory(name, t, t_f, q0, delta):
    """Positions, rates and accelerations of the arm joints at times ``t`` (s).

    Returns
    -------
    q, dq, ddq : ndarray, shape (len(t), n)
    """
    t = np.asarray(t, dtype=float).reshape(-1, 1)
    q0, delta = np.asarray(q0, dtype=float), np.asarray(delta, dtype=float)
    if name == 'quadratic':
        acc = 2.0 * delta / t_f ** 2
        return q0 + 0.5 * acc * t ** 2, acc * t, np.repeat(acc[None], len(t), axis=0)
    if name == 'quadratic_rest':
        acc = 4.0 * delta / t_f ** 2
        first = t <= 0.5 * t_f
        tr = t_f - t
        q = np.where(first, q0 + 0.5 * acc * t ** 2, q0 + delta - 0.5 * acc * tr ** 2)
        dq = np.where(first, acc * t, acc * tr)
        ddq = np.where(first, acc, -acc) * np.ones_like(t)
        return q, dq, ddq
    raise IlcValueError(f'unknown trajectory {name!r}; known: {list(TRAJECTORIES)}')


def sample_reference(n_links=3, name='quadratic', t_f=8.0, dt=0.005, q0=DEFAULT_START,
                     delta=DEFAULT_DELTA):
    """Sample the desired ``y`` on ``t_k = k dt``, k = 0..round(t_f / dt).

    Parameters
    ----------
    n_links : int
        Arm joints n; the reference has n + 3 channels.
    name : str
        One of :data:`TRAJECTORIES`.
    t_f, dt : float
        Duration and sample period (s); t_f must be a whole number of samples.
    q0, delta : sequence of float
        Start and total motion of the arm joints (rad), cycled to n joints.

    Returns
    -------
    Reference
    """
    if not (np.isfinite(dt) and dt > 0.0):
        raise IlcValueError(f'dt must be finite and > 0; got {dt}')
    if not (np.isfinite(t_f) and t_f >= dt):
        raise IlcValueError(f't_f must be finite and >= dt; got t_f={t_f}, dt={dt}')
    n_steps = int(round(t_f / dt))
    if abs(n_steps * dt - t_f) > 1e-9 * max(1.0, t_f):
        raise IlcValueError(f't_f ({t_f} s) must be a whole number of samples dt ({dt} s)')
    t = np.arange(n_steps + 1) * dt
    q, dq, ddq = arm_trajectory(name, t, t_f, cycle(q0, n_links), cycle(delta, n_links))
    zeros = np.zeros((len(t), 3))
    return Reference(dt=float(dt), q=np.hstack((zeros, q)), dq=np.hstack((zeros, dq)),
                     ddq=np.hstack((zeros, ddq)))
