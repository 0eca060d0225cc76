"""The tool frame F_t seen by a static camera, moved by a commanded twist (Jiang-Unbehauen).

State: the pose of F_t in the camera frame F_c, ``c_R_t`` (3x3) and the origin ``c_p_t`` (m).
The commanded twist ``T = [V, omega]`` (m/s, rad/s, in F_c) moves the origin with velocity V
and rotates the frame about its origin with angular velocity omega:
``dp/dt = V, dR/dt = [omega x] R``. With the twist held over a period the motion is integrated
on SE(3) exactly (``R <- exp([omega x] h) R``, ``p <- p + V h``) in ``substeps`` steps.
"""

import math

import numpy as np

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.core.scenes.cube import rotation_exp


class ToolPlant:
    """A rigid tool holding feature points, moved by twists; see the module docstring.

    Parameters
    ----------
    points_t : array_like, shape (3, 3)
        The feature points P1, P2, P3 in the tool frame (m), one per row: the true, unknown
        ``F_t P_j`` of the paper.
    max_speed : (float, float)
        Limits on |V| (m/s) and |omega| (rad/s); a twist above them is scaled down.
    """

    def __init__(self, points_t, max_speed=(2.0, 6.0), substeps=10):
        self.points_t = np.array(points_t, dtype=float)
        if self.points_t.shape != (3, 3):
            raise IlcDimensionError(f'points_t must be 3x3 (three points); got '
                                    f'{self.points_t.shape}')
        self.max_speed = tuple(float(x) for x in max_speed)
        self.substeps = int(substeps)
        self.R = np.eye(3)
        self.p = np.zeros(3)

    def reset(self, R, p):
        """Place the tool: ``R`` (3x3 rotation) and ``p`` (3,) in the camera frame."""
        self.R = np.array(R, dtype=float)
        self.p = np.array(p, dtype=float)

    def feature_points(self):
        """Return the three feature points in the camera frame (3, 3)."""
        return self.points_t @ self.R.T + self.p

    def limit(self, twist):
        """Return the twist after the speed limits (scaled, direction kept)."""
        twist = np.asarray(twist, dtype=float)
        if twist.shape != (6,) or not np.isfinite(twist).all():
            raise IlcValueError(f'twist must be 6 finite values; got {twist.tolist()}')
        out = twist.copy()
        for sl, lim in ((slice(0, 3), self.max_speed[0]), (slice(3, 6), self.max_speed[1])):
            part = out[sl]
            n = math.sqrt(part.dot(part))        # np.linalg.norm's own sum, one call less
            if n > lim:
                part *= lim / n
        return out

    def step(self, twist, dt):
        """Hold ``twist`` (after the limits) for ``dt`` seconds; returns the applied twist."""
        applied = self.limit(twist)
        h = dt / self.substeps
        dR = rotation_exp(applied[3:] * h)
        R = self.R
        for _ in range(self.substeps):
            R = dR @ R
        self.R = R
        # The origin: the same sequence of additions, in floats (no array per substep).
        vx, vy, vz = (float(v) for v in applied[:3] * h)
        x, y, z = (float(c) for c in self.p)
        for _ in range(self.substeps):
            x, y, z = x + vx, y + vy, z + vz
        self.p = np.array([x, y, z])
        return applied
