"""The desired trajectory of Kuc, Nam and Lee (1991), section IV, sampled on a uniform grid."""

import numpy as np

from ilc_ros.core.errors import IlcValueError
from ilc_ros.core.trajectory import Reference


def kuc_trajectory(t):
    """Desired joint trajectory of Kuc, Nam and Lee, section IV.

    Parameters
    ----------
    t : array_like, shape (n,)
        Time since the trial start (s), 0 <= t <= 6 in the paper.

    Returns
    -------
    q, dq, ddq : ndarray, shape (n, 3)
        Position (rad), velocity (rad/s), acceleration (rad/s^2).
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    w = 4.0 * np.pi / 3.0
    amp = np.array([np.pi / 3, -np.pi / 3, np.pi / 2])
    offset = np.array([0.0, -np.pi / 4, 0.0])
    c = np.cos(w * t)[:, None]
    s = np.sin(w * t)[:, None]
    return amp * c + offset, -w * amp * s, -w * w * amp * c


TRAJECTORIES = {'kuc1991': kuc_trajectory}


def sample_reference(name='kuc1991', t_f=6.0, dt=0.005):
    """Sample a named trajectory on ``t_k = k dt``, k = 0..round(t_f/dt)."""
    if name not in TRAJECTORIES:
        raise IlcValueError(f'unknown trajectory {name!r}; known: {sorted(TRAJECTORIES)}')
    if not (np.isfinite(dt) and dt > 0.0):
        raise IlcValueError(f'dt must be finite and > 0; got {dt}')
    if not (np.isfinite(t_f) and t_f >= dt):
        raise IlcValueError(f't_f must be finite and >= dt; got t_f={t_f}, dt={dt}')
    n = int(round(t_f / dt))
    if abs(n * dt - t_f) > 1e-9 * max(1.0, t_f):
        raise IlcValueError(f't_f ({t_f} s) must be a whole number of samples dt ({dt} s)')
    q, dq, ddq = TRAJECTORIES[name](np.arange(n + 1) * dt)
    return Reference(dt=float(dt), q=q, dq=dq, ddq=ddq)
