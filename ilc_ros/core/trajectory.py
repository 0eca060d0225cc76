"""Desired trajectories, sampled on a uniform grid.

A :class:`Reference` holds ``n_samples = round(t_f / dt) + 1`` samples, k = 0..N, at times
``t_k = k dt`` (s, relative to the trial start), with positions (rad), velocities (rad/s) and
accelerations (rad/s^2), each of shape ``(n_samples, n_joints)``.
"""

from dataclasses import dataclass
import hashlib

import numpy as np

from ilc_ros.core.errors import IlcDimensionError, IlcValueError


@dataclass(frozen=True)
class Reference:
    """A sampled desired trajectory (arrays are read-only)."""

    dt: float
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray

    def __post_init__(self):
        if not (np.isfinite(self.dt) and self.dt > 0.0):
            raise IlcValueError(f'reference dt must be finite and > 0; got {self.dt}')
        shapes = {a.shape for a in (self.q, self.dq, self.ddq)}
        if len(shapes) != 1 or self.q.ndim != 2 or self.q.shape[0] < 2:
            raise IlcDimensionError(
                'reference q, dq, ddq must share one shape (n_samples >= 2, n_joints); '
                f'got {[a.shape for a in (self.q, self.dq, self.ddq)]}')
        for name in ('q', 'dq', 'ddq'):
            arr = np.array(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(arr)):
                raise IlcValueError(f'reference {name} contains NaN or Inf')
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def n_samples(self):
        """Return the number of samples N + 1 (the trial runs from sample 0 to sample N)."""
        return self.q.shape[0]

    @property
    def n_joints(self):
        """Return the number of joints."""
        return self.q.shape[1]

    @property
    def t_f(self):
        """Trial duration (s)."""
        return self.dt * (self.n_samples - 1)

    @property
    def times(self):
        """Sample times relative to the trial start (s), shape (n_samples,)."""
        return np.arange(self.n_samples) * self.dt

    def fingerprint(self):
        """Return a short hash identifying the trajectory and its sample time."""
        h = hashlib.sha256()
        h.update(np.float64(self.dt).tobytes())
        for arr in (self.q, self.dq):
            h.update(np.ascontiguousarray(np.round(arr, 9)).tobytes())
        return h.hexdigest()[:16]
