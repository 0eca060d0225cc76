"""The shared cube scene (ilc_ros.core.scenes.cube): true points, teacher's motion, renderer.

Moved here from the jiang2002 tests when the scene moved to core (issue 14); the marker
extractor's tests on these images stay with jiang2002.
"""

import cv2
import numpy as np
import pytest

from ilc_ros.core.errors import IlcValueError
from ilc_ros.core.models.camera import PinholeCamera
from ilc_ros.core.scenes.cube import (box_through_points, cube_corners, FACES, MARKER_COLORS, P0,
                                      R0, render_cube, rotation_exp, teacher_pose, TRUE_POINTS)

CAM = PinholeCamera.from_lens()
POINTS = np.array(TRUE_POINTS)
BACKGROUND = 40


def truth(R, p):
    """Exact pixels (3, 2) of the marker centres at tool pose (R, p)."""
    return CAM.project(POINTS @ R.T + p)


def frame0():
    """Image, true pixels and pose of the demonstration's first sample."""
    R, p = teacher_pose(0.0)
    return render_cube(CAM, R, p, POINTS), truth(R, p), R, p


# ----------------------------------------------------------------------------- scene


def test_rotation_exp_is_the_exponential_map():
    """A rotation about a unit axis by an angle: orthonormal, det 1, axis fixed, angle kept."""
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    R = rotation_exp(0.7 * axis)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert abs(np.linalg.det(R) - 1.0) < 1e-12
    np.testing.assert_allclose(R @ axis, axis, atol=1e-12)
    assert abs(np.arccos((np.trace(R) - 1.0) / 2.0) - 0.7) < 1e-12
    np.testing.assert_allclose(rotation_exp(np.zeros(3)), np.eye(3), atol=0)


def test_teacher_pose_starts_at_r0_p0_and_is_periodic():
    """The demonstration starts at (R0, P0), returns there after t_f, and keeps R a rotation."""
    R, p = teacher_pose(0.0)
    np.testing.assert_allclose(R, R0, atol=1e-15)
    np.testing.assert_allclose(p, P0, atol=1e-15)
    for t_f in (5.0, 3.0):
        R1, p1 = teacher_pose(t_f, t_f)     # R need not return: sin(0.5 w t)
        np.testing.assert_allclose(p1, P0, atol=1e-12)
        np.testing.assert_allclose(R1.T @ R1, np.eye(3), atol=1e-12)
    for t in np.linspace(0.0, 5.0, 11):
        R, p = teacher_pose(t)
        assert np.all((POINTS @ R.T + p)[:, 2] > 0.5)            # in front of the camera
        assert np.all(CAM.in_image(truth(R, p)))                  # every corner in the image


def test_faces_are_the_six_faces_of_the_corner_numbering():
    """Each face holds four corners sharing one bit of ``i + 2 j + 4 k``; all six are there."""
    assert len(FACES) == 6 and all(len(f) == 4 for f in FACES)
    planes = set()
    for f in FACES:
        common = [(bit, f[0] >> bit & 1) for bit in range(3)
                  if len({c >> bit & 1 for c in f}) == 1]
        assert len(common) == 1
        planes.add(common[0])
    assert len(planes) == 6


def test_box_has_the_points_as_corners():
    """The drawn box is rectangular, has P1, P2, P3 as corners, is gripped near the origin."""
    D, E = box_through_points(POINTS)
    np.testing.assert_allclose(E @ E.T, np.diag(np.sum(E ** 2, axis=1)), atol=1e-12)
    corners = cube_corners(POINTS)
    for P in POINTS:
        assert np.min(np.linalg.norm(corners - P, axis=1)) < 1e-12
    n = np.cross(POINTS[1] - POINTS[0], POINTS[2] - POINTS[0])
    mirror = D + 2.0 * ((POINTS[0] - D) @ n) * n / (n @ n)      # the other solution
    Em = POINTS - mirror
    np.testing.assert_allclose(Em @ Em.T, np.diag(np.sum(Em ** 2, axis=1)), atol=1e-12)
    assert np.linalg.norm(D) < np.linalg.norm(mirror)


def test_obtuse_triangle_falls_back_to_the_axis_cube():
    """No box through an obtuse triangle: the cube [0, s]^3, s the largest coordinate."""
    pts = [(0.0, 0.0, 0.05), (0.1, 0.0, 0.05), (0.05, 0.01, 0.05)]
    assert box_through_points(pts) is None
    corners = cube_corners(pts)
    np.testing.assert_allclose(corners.min(axis=0), 0.0)
    np.testing.assert_allclose(corners.max(axis=0), 0.1)
    np.testing.assert_allclose(cube_corners(POINTS, cube_size=0.2).max(axis=0), 0.2)


def test_render_image_and_colours():
    """BGR uint8 at the camera size; markers pure-colour at their centres; the rest grey."""
    img, px, _, _ = frame0()
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    for (u, v), colour in zip(px, MARKER_COLORS):
        assert tuple(img[int(round(v)), int(round(u))]) == colour
        assert sorted(colour) == [0, 0, 255]                     # one pure channel each
    assert tuple(img[0, 0]) == (BACKGROUND,) * 3
    mask = np.ones(img.shape[:2], bool)
    for u, v in px:
        cv2.circle(mask.view(np.uint8), (int(round(u)), int(round(v))), 9, 0, -1)
    grey = img[mask]
    assert np.all(grey.max(axis=1) == grey.min(axis=1))       # cube and background: grey
    assert len(np.unique(grey[:, 0])) > 5                      # shaded faces and edges


def test_render_noise_is_seeded():
    """The same seed gives the same noisy image, another seed another one."""
    R, p = teacher_pose(1.0)
    a = render_cube(CAM, R, p, POINTS, noise_sigma=5.0, rng=np.random.default_rng(3))
    b = render_cube(CAM, R, p, POINTS, noise_sigma=5.0, rng=3)
    c = render_cube(CAM, R, p, POINTS, noise_sigma=5.0, rng=4)
    np.testing.assert_array_equal(a, b)
    assert np.any(a != c)
    clean = render_cube(CAM, R, p, POINTS).astype(float)
    assert 4.0 < np.std(a.astype(float) - clean) < 6.0


def test_render_rejects_points_behind_the_camera():
    """A pose with part of the cube behind the camera plane raises IlcValueError."""
    with pytest.raises(IlcValueError, match='behind the camera'):
        render_cube(CAM, np.eye(3), np.array([0.0, 0.0, -0.05]), POINTS)
    with pytest.raises(IlcValueError):
        render_cube(CAM, np.eye(3), np.array([0.0, 0.0, 1.0]), POINTS, noise_sigma=-1.0)
