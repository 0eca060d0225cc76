"""The renderer's ground truth against first principles (tseng1991)."""

import cv2
import numpy as np
import pytest

from ilc_ros.core.errors import IlcValueError
from ilc_ros.core.models.camera import PinholeCamera
from ilc_ros.core.scenes.cube import cube_corners, teacher_pose
from ilc_ros.systems.tseng1991.core.projector import GridProjector
from ilc_ros.systems.tseng1991.core.render import BACKGROUND, face_grid_points, render
from ilc_ros.systems.tseng1991.core.scene import (box, Polyhedron, truncated_pyramid, vs_cube)

CAM = PinholeCamera.from_lens()
PROJ = GridProjector.from_settings()


@pytest.fixture(scope='module')
def cube():
    R, p = teacher_pose(0.0)
    obj = vs_cube().posed(R, p)
    return obj, render([obj], CAM, PROJ)


def test_vs_cube_is_the_visual_servoings_box():
    """Its corners are cube_corners(TRUE_POINTS) and its faces are mutually orthogonal."""
    shape = vs_cube()
    np.testing.assert_allclose(np.sort(shape.vertices, axis=0),
                               np.sort(cube_corners(np.asarray(
                                   [[0.12, 0.07, 0.01], [0.075, 0.02, 0.13],
                                    [0.03, 0.11, 0.08]])), axis=0), atol=1e-12)
    N = shape.normals
    G = np.abs(N @ N.T)
    assert np.all((G < 1e-9) | (G > 1 - 1e-9))


def test_face_ids_match_the_ray_geometry(cube):
    """The pixel's face id is the face its ray enters first (checked by point-in-polygon)."""
    obj, res = cube
    rng = np.random.default_rng(0)
    ys, xs = np.nonzero(res.face_id >= 0)
    pick = rng.choice(len(ys), 300, replace=False)
    n, h = obj.planes()
    for y, x in zip(ys[pick], xs[pick]):
        fid = res.face_id[y, x]
        r = np.append(CAM.normalize([[x, y]])[0], 1.0)
        if fid == res.background_id:
            assert res.faces[fid].object_index == -1
            continue
        t = -h[fid] / (n[fid] @ r)
        X = t * r
        assert np.all(X @ n.T + h <= 1e-9)           # on the surface of the convex box
        assert n[fid] @ r < 0                        # a face turned towards the camera


def test_grid_points_lie_on_sheets_and_face(cube):
    """Exact grid points: on their face plane and on sheets k, l of the two families."""
    obj, res = cube
    for fid, ft in enumerate(res.faces):
        if ft.object_index < 0 or not (ft.facing_camera and ft.facing_projector):
            continue
        lab, px, X = face_grid_points(res, fid, [obj], CAM, PROJ)
        if not len(lab):
            continue
        np.testing.assert_allclose(X @ ft.normal + ft.distance, 0.0, atol=1e-12)
        u = PROJ.plate_coordinates(X) / PROJ.pitch
        np.testing.assert_allclose(u, lab, atol=1e-9)
        np.testing.assert_allclose(CAM.project(X), px, atol=1e-9)


def test_lit_faces_and_cast_shadow(cube):
    """Faces turned from the projector are unlit; the cube's shadow darkens the background."""
    obj, res = cube
    for fid, ft in enumerate(res.faces):
        sel = res.face_id == fid
        if not np.any(sel):
            continue
        if not ft.facing_projector:
            assert not np.any(res.lit[sel])
    # Independent shadow test: along the beam the cube covers the convex hull of its
    # vertices' plate coordinates; a background point behind it (further along z_r) with plate
    # coordinates inside that hull is in the shadow.
    bg = res.face_id == res.background_id
    ys, xs = np.nonzero(bg)
    rays = np.column_stack((CAM.normalize(np.column_stack((xs, ys))), np.ones(len(xs))))
    X = rays * (res.faces[res.background_id].distance / rays[:, 2:3])
    in_beam = PROJ.in_beam(X)
    hull = cv2.convexHull((obj.vertices @ PROJ.R[:, :2]).astype(np.float32))
    uv = (X @ PROJ.R[:, :2]).astype(np.float32)
    inside = np.array([cv2.pointPolygonTest(hull, (float(a), float(b)), True) for a, b in uv])
    behind = X @ PROJ.direction > np.max(obj.vertices @ PROJ.direction)
    shadow = in_beam & behind & (inside > 1e-4)
    clear = in_beam & (inside < -1e-4)
    assert shadow.sum() > 1000 and clear.sum() > 1000
    assert not np.any(res.lit[ys[shadow], xs[shadow]])
    assert np.all(res.lit[ys[clear], xs[clear]])


def test_noise_needs_a_seed_and_repeats():
    """Noise without an rng is refused; with a seed the image repeats exactly."""
    obj = truncated_pyramid().posed(np.eye(3), [0.0, 0.0, 1.0])
    with pytest.raises(IlcValueError, match='rng'):
        render([obj], CAM, PROJ, {'noise_sigma': 2.0})
    a = render([obj], CAM, PROJ, {'noise_sigma': 2.0}, rng=3).image
    b = render([obj], CAM, PROJ, {'noise_sigma': 2.0}, rng=3).image
    assert np.array_equal(a, b)


def test_shapes_are_checked():
    """A non-convex or badly ordered polyhedron is refused."""
    b = box((0.1, 0.1, 0.1))
    bad_faces = (tuple(reversed(b.faces[0])),) + b.faces[1:]
    with pytest.raises(IlcValueError, match='convex'):
        Polyhedron(b.vertices, bad_faces)
    with pytest.raises(IlcValueError):
        truncated_pyramid(0.05, 0.06, 0.02)
    assert BACKGROUND < 0
