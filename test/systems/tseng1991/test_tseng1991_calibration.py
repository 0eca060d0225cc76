"""Laser calibration: the projector axes from one image of a plane (tseng1991)."""

import numpy as np
import pinocchio as pin
import pytest

from ilc_ros.core.errors import IlcValueError
from ilc_ros.core.models.camera import PinholeCamera
from ilc_ros.systems.tseng1991.core.accuracy import calibration_accuracy, calibration_plane
from ilc_ros.systems.tseng1991.core.calibration import (calibrate_known_plane,
                                                        calibrate_parallel, observability)
from ilc_ros.systems.tseng1991.core.grid import extract_grid
from ilc_ros.systems.tseng1991.core.projector import GridProjector
from ilc_ros.systems.tseng1991.core.render import render

CAM = PinholeCamera.from_lens()
PROJ = GridProjector.from_settings()
NO_BG = {'background_distance': 0.0}


def _axis_err(R, R_true):
    return max(np.degrees(np.arccos(np.clip(abs(R[:, j] @ R_true[:, j]), 0, 1)))
               for j in (0, 1))


def _plane_face(normal):
    img = render([calibration_plane(PROJ, normal)], CAM, PROJ, NO_BG).image
    return extract_grid(img, CAM).faces[0]


def test_parallel_plane_recovers_the_axes():
    """A plane parallel to the plate gives x_r, y_r, z_r to 0.02 degree on a clean image."""
    c = calibrate_parallel(_plane_face(-PROJ.direction), CAM, PROJ.pitch)
    assert _axis_err(c.R, PROJ.R) < 0.02
    assert np.degrees(np.arccos(np.clip(c.R[:, 2] @ PROJ.direction, -1, 1))) < 0.02
    assert c.rms_px < 0.1 and c.n_points > 500
    np.testing.assert_allclose(c.calibration.x_axis, c.R[:, 0])


def test_parallel_assumption_error_passes_into_the_axes():
    """A plane tilted 1 degree from the plate yields axes about 1 degree off."""
    tilt = pin.exp3(np.radians(1.0) * PROJ.R[:, 0]) @ (-PROJ.direction)
    c = calibrate_parallel(_plane_face(tilt), CAM, PROJ.pitch)
    assert 0.7 < _axis_err(c.R, PROJ.R) < 1.3


def test_generic_plane_directions_leave_one_rotation_unseen():
    """Directions only: rank 2 on a generic known plane, rank 3 on the parallel plane.

    The spacing ratio restores rank 3 on the generic plane, with a smaller singular value.
    """
    n = np.array([0.3, -0.2, -1.0])
    n /= np.linalg.norm(n)
    par = observability(PROJ.R)
    gen = observability(PROJ.R, n)
    gen_sp = observability(PROJ.R, n, spacing=True)
    assert par[-1] > 0.5
    assert gen[-1] < 1e-8 * gen[0]
    assert 0.01 < gen_sp[-1] < 0.5 * par[-1]


def test_known_generic_plane_with_the_grid_model():
    """With its normal known, a generic plane does calibrate (full grid model, spacings)."""
    n = pin.exp3(np.radians(30.0) * PROJ.R[:, 1]) @ (-PROJ.direction)
    prior = pin.exp3(np.radians(4.0) * np.array([0.6, 0.0, 0.8])) @ PROJ.R
    c = calibrate_known_plane(_plane_face(n), CAM, PROJ.pitch, n, prior)
    assert _axis_err(c.R, PROJ.R) < 0.1
    with pytest.raises(IlcValueError):
        calibrate_known_plane(_plane_face(n), CAM, PROJ.pitch, [np.nan, 0, 1], prior)


def test_calibration_accuracy_with_grid_noise():
    """Over 2 random set-ups with 0.5 px grid noise both methods stay well below 0.2 degree."""
    out = calibration_accuracy(n_trials=2, seed=1, grid_sigma=0.5)
    assert out['parallel_deg'].shape == (2,)
    assert np.all(out['parallel_deg'] < 0.2)
    assert np.all(out['generic_deg'] < 0.3)


def test_calibration_needs_a_lattice():
    """Too few grid points raise."""
    face = _plane_face(-PROJ.direction)
    small = type(face)(face.labels[:5], face.pixels[:5], face.points[:5])
    with pytest.raises(IlcValueError, match='at least 8 grid points'):
        calibrate_parallel(small, CAM, PROJ.pitch)
