"""The collimated grid projector (Tseng and Chen, section II-B) and its calibration record.

An expanded, collimated laser beam passes through a plate marked with equally spaced vertical
and horizontal lines. The plate's two line directions are the projector axes ``x_r``, ``y_r``
and its normal (the beam direction) is ``z_r`` (the paper's section II-B). The opaque lines cast
two orthogonal families of parallel dark sheets into the beam:

* family 1 (the plate's lines parallel to ``y_r``): the planes ``n_1 . X = k d + c_1`` with
  ``n_1 = x_r``,
* family 2 (lines parallel to ``x_r``): ``n_2 . X = l d + c_2`` with ``n_2 = y_r``,

with ``d`` the pitch on the plate (a collimated beam keeps it in space) and
``c_j = n_j . o + phi_j`` set by the plate's position ``o`` and the pattern's phase ``phi_j``
on it. The estimators need only ``n_1``, ``n_2`` and ``d`` (:class:`ProjectorCalibration`); ``o``
and ``phi`` (hence ``c_j``) and the absolute indices ``k``, ``l`` are never used (see
:mod:`ilc_ros.systems.tseng1991.core.depth`). The beam is a square of half width ``aperture``
about the axis through ``o``.
"""

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ilc_ros.core.errors import IlcValueError
from ilc_ros.systems.tseng1991.core.scene import _as_finite, as_rotation
from ilc_ros.systems.tseng1991.core.settings import merge_settings


def _unit(v, name):
    v = _as_finite(np.reshape(v, -1), (3,), name)
    n = np.linalg.norm(v)
    if n < 1e-12:
        raise IlcValueError(f'{name} must be a non-zero vector; got {v.tolist()}')
    return v / n


@dataclass(frozen=True)
class ProjectorCalibration:
    """What the estimators know of the projector: its two sheet normals and the pitch.

    Parameters
    ----------
    x_axis, y_axis : array_like, shape (3,)
        The projector axes ``x_r`` (normal of the family-1 sheets) and ``y_r`` (family 2) in the
        camera frame; normalised on construction. Their signs are immaterial (a sheet's normal
        is defined up to sign) and so is their order (both families have the same pitch).
    pitch : float
        The grid pitch ``d`` (m).

    Raises
    ------
    IlcValueError
        Non-finite or zero axes, axes more than 1 degree from orthogonal, or pitch <= 0.
    """

    x_axis: np.ndarray
    y_axis: np.ndarray
    pitch: float

    def __post_init__(self):
        x, y = _unit(self.x_axis, 'x_axis'), _unit(self.y_axis, 'y_axis')
        if abs(float(x @ y)) > np.sin(np.radians(1.0)):
            raise IlcValueError(f'projector axes must be orthogonal; the angle between them is '
                                f'{np.degrees(np.arccos(np.clip(x @ y, -1, 1))):.3f} deg')
        if not (np.isfinite(self.pitch) and self.pitch > 0):
            raise IlcValueError(f'pitch must be finite and > 0; got {self.pitch} m')
        object.__setattr__(self, 'x_axis', x)
        object.__setattr__(self, 'y_axis', y)
        object.__setattr__(self, 'pitch', float(self.pitch))

    @property
    def normals(self):
        """Return rows ``n_1 = x_r``, ``n_2 = y_r`` (camera frame), shape (2, 3)."""
        return np.vstack((self.x_axis, self.y_axis))


@dataclass(frozen=True)
class GridProjector:
    """A collimated grid projector at a known pose (the renderer's ground truth).

    Parameters
    ----------
    R : numpy.ndarray, shape (3, 3)
        Columns ``x_r``, ``y_r``, ``z_r`` in the camera frame (``c_R_r``); ``z_r`` is the beam's
        direction of travel.
    origin : numpy.ndarray, shape (3,)
        Plate centre ``o`` in the camera frame (m).
    pitch : float
        Line pitch ``d`` on the plate (m).
    line_width : float
        Width of the opaque lines (m), ``< pitch``.
    phase : numpy.ndarray, shape (2,)
        Position of line 0 of each family on the plate (m), along ``x_r`` and ``y_r``.
    aperture : float
        Half width of the square beam (m).
    """

    R: np.ndarray
    origin: np.ndarray
    pitch: float = 0.008
    line_width: float = 0.002
    phase: np.ndarray = (0.0, 0.0)
    aperture: float = 0.16

    def __post_init__(self):
        object.__setattr__(self, 'R', as_rotation(self.R, 'projector R'))
        object.__setattr__(self, 'origin', _as_finite(np.reshape(self.origin, -1), (3,),
                                                      'projector origin'))
        object.__setattr__(self, 'phase', _as_finite(np.reshape(self.phase, -1), (2,),
                                                     'projector phase'))
        if not (np.isfinite(self.pitch) and self.pitch > 0):
            raise IlcValueError(f'pitch must be finite and > 0; got {self.pitch} m')
        if not (0 < self.line_width < self.pitch):
            raise IlcValueError(f'line_width must lie in (0, pitch = {self.pitch}); got '
                                f'{self.line_width} m')
        if not (np.isfinite(self.aperture) and self.aperture > 0):
            raise IlcValueError(f'aperture must be > 0; got {self.aperture} m')

    @classmethod
    def look_at(cls, position, target, roll=0.0, **kwargs):
        """Build a projector at ``position`` whose beam axis passes through ``target``.

        Parameters
        ----------
        position, target : array_like, shape (3,)
            Plate centre and a point on the beam axis, camera frame (m).
        roll : float
            Rotation of the plate about ``z_r`` (rad) from the orientation whose ``x_r`` is
            closest to the camera's x axis.
        **kwargs
            ``pitch``, ``line_width``, ``phase``, ``aperture``.

        Returns
        -------
        GridProjector
        """
        o = _as_finite(np.reshape(position, -1), (3,), 'position')
        z = _unit(_as_finite(np.reshape(target, -1), (3,), 'target') - o, 'target - position')
        x = np.array([1.0, 0.0, 0.0]) - z[0] * z
        if np.linalg.norm(x) < 1e-6:
            raise IlcValueError('the beam axis must not be parallel to the camera x axis')
        x /= np.linalg.norm(x)
        x = pin.exp3(float(roll) * z) @ x
        R = np.column_stack((x, np.cross(z, x), z))
        return cls(R, o, **kwargs)

    @classmethod
    def from_settings(cls, settings=None):
        """Build the projector of a settings dict (:mod:`.settings`; defaults if None)."""
        s = merge_settings(settings)
        return cls.look_at(s['projector_position'], s['projector_target'], s['projector_roll'],
                           pitch=s['pitch'], line_width=s['line_width'],
                           phase=s['projector_phase'], aperture=s['aperture'])

    @property
    def sheet_normals(self):
        """Rows ``n_1 = x_r``, ``n_2 = y_r`` (2, 3) in the camera frame."""
        return self.R[:, :2].T.copy()

    @property
    def sheet_offsets(self):
        """``c_j`` (2,) (m): sheet ``k`` of family ``j`` is ``n_j . X = k d + c_j``."""
        return self.sheet_normals @ self.origin + self.phase

    @property
    def direction(self):
        """Beam direction of travel ``z_r`` (3,)."""
        return self.R[:, 2].copy()

    def plate_coordinates(self, X):
        """Return plate coordinates (N, 2) (m) of points ``X`` (N, 3): lines at multiples of ``d``.

        ``u_j = n_j . X - c_j``: sheet ``k`` of family ``j`` is ``u_j = k d``.
        """
        X = np.asarray(X, dtype=float).reshape(-1, 3)
        return X @ self.sheet_normals.T - self.sheet_offsets

    def in_beam(self, X):
        """Per point of ``X`` (N, 3): whether it lies inside the beam's square cross-section."""
        X = np.asarray(X, dtype=float).reshape(-1, 3)
        uv = (X - self.origin) @ self.R[:, :2]
        return np.all(np.abs(uv) <= self.aperture, axis=1) & ((X - self.origin) @ self.direction
                                                              > 0)

    def calibration(self):
        """Return the exact :class:`ProjectorCalibration` (the ground truth)."""
        return ProjectorCalibration(self.R[:, 0], self.R[:, 1], self.pitch)
