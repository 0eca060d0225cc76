"""The desired trajectory of Kuc, Nam and Lee (1991), section IV, sampled on a uniform grid.

:func:`kuc_trajectory` lives in :mod:`ilc_ros.core.trajectories` (the ``arm`` system's named
trajectory ``kuc1991`` is the same function); it is imported here under its old name.
"""

import numpy as np

from ilc_ros.core.errors import IlcValueError
from ilc_ros.core.trajectories import kuc_trajectory
from ilc_ros.core.trajectory import Reference

__all__ = ['TRAJECTORIES', 'kuc_trajectory', 'sample_reference']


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
