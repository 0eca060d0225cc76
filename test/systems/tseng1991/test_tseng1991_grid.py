"""Image pipeline: thinning, grid points, lattice labels, segmentation (tseng1991)."""

import numpy as np
import pytest
from scipy.spatial import cKDTree
from tseng1991_testlib import draw_plane, square

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.core.models.camera import PinholeCamera
from ilc_ros.core.scenes.cube import teacher_pose
from ilc_ros.systems.tseng1991.core import grid as grid_mod
from ilc_ros.systems.tseng1991.core.grid import extract_grid, GridNotFound
from ilc_ros.systems.tseng1991.core.projector import GridProjector
from ilc_ros.systems.tseng1991.core.render import render
from ilc_ros.systems.tseng1991.core.scene import vs_cube

CAM = PinholeCamera.from_lens()
PROJ = GridProjector.from_settings()


@pytest.fixture(scope='module')
def plane_image():
    """Draw a grid-lit square 1 m away, tilted 25 degrees, with the independent renderer."""
    n = pin_normal(25.0)
    poly = square(n, (0.0, 0.01, 1.0), 0.16)
    return draw_plane(CAM, poly, PROJ.sheet_normals, PROJ.sheet_offsets, PROJ.pitch)


def pin_normal(tilt_deg):
    t = np.radians(tilt_deg)
    return np.array([np.sin(t) * 0.6, -np.sin(t) * 0.8, -np.cos(t)])


@pytest.fixture(scope='module')
def cube_render():
    R, p = teacher_pose(0.0)
    return render([vs_cube().posed(R, p)], CAM, PROJ)


def test_thinning_leaves_a_one_pixel_line():
    """A 5-pixel bar thins to a single row of its length (minus the ends)."""
    mask = np.zeros((30, 60), np.uint8)
    mask[12:17, 5:55] = 1
    sk = grid_mod.thin(mask)
    cols = sk.sum(axis=0)
    assert cols.max() == 1
    assert 40 <= sk.sum() <= 50
    assert set(np.nonzero(sk)[0]) <= set(range(12, 17))


def test_grid_points_are_subpixel_on_an_independent_image(plane_image):
    """Grid points of the simple renderer's plane: median error < 0.1 px against the truth."""
    img, truth, _ = plane_image
    g = extract_grid(img, CAM)
    assert len(g.faces) >= 1
    face = g.faces[0]
    true_px = np.array(list(truth.values()))
    d, _ = cKDTree(face.pixels).query(true_px)
    inner = d < 1.0
    assert inner.mean() > 0.7, f'only {inner.mean():.0%} of the true grid points found'
    assert np.median(d[inner]) < 0.1
    assert np.percentile(d[inner], 90) < 0.25


def test_labels_follow_the_sheet_indices(plane_image):
    """Each label axis is one sheet family; labels differ from sheet indices by a constant."""
    img, truth, _ = plane_image
    face = extract_grid(img, CAM).faces[0]
    keys = np.array(list(truth.keys()))
    tree = cKDTree(np.array(list(truth.values())))
    d, i = tree.query(face.pixels)
    ok = d < 1.0
    true_kl = keys[i[ok]]
    lab = face.labels[ok]
    found = False
    for perm in ((0, 1), (1, 0)):
        for s0 in (1, -1):
            for s1 in (1, -1):
                diff = true_kl[:, perm] * [s0, s1] - lab
                if np.all(diff == diff[0]):
                    found = True
    assert found, 'labels are not a signed permutation of the sheet indices plus an offset'


def test_faces_do_not_straddle_creases(cube_render):
    """Every face found on the cube image lies on one true face (>= 97 % of its points)."""
    res = cube_render
    g = extract_grid(res.image, CAM)
    on_cube = 0
    for f in g.faces:
        px = np.round(f.pixels).astype(int)
        ids = res.face_id[px[:, 1], px[:, 0]]
        _, cnt = np.unique(ids, return_counts=True)
        assert cnt.max() >= 0.97 * len(ids)
        top = np.unique(ids)[np.argmax(cnt)]
        on_cube += res.faces[top].object_index == 0
    assert on_cube >= 2


def test_rectified_lines_pass_through_the_line_samples(plane_image):
    """Rectified lines fit their samples to a few hundredths of a pixel."""
    img, _, _ = plane_image
    face = extract_grid(img, CAM).faces[0]
    res = []
    for (axis, idx), line in face.lines.items():
        sel = (face.sample_axis == axis) & (face.sample_index == idx)
        res.append((face.samples[sel] @ line[:2] + line[2]) * CAM.fx)
    res = np.concatenate(res)
    assert np.sqrt(np.mean(res ** 2)) < 0.1
    labels, pts = face.rectified_points()
    assert len(labels) >= 0.9 * len(face.labels)


def test_no_grid_raises_grid_not_found():
    """A blank image, or noise alone, has no grid: a clear error, no made-up face."""
    with pytest.raises(GridNotFound, match='no grid line pixels'):
        extract_grid(np.full((480, 640), 90, np.uint8), CAM)
    noise = np.random.default_rng(0).normal(90, 3, (480, 640)).clip(0, 255).astype(np.uint8)
    with pytest.raises(GridNotFound):
        extract_grid(noise, CAM)


def test_bad_images_raise():
    """Colour, float, or wrongly sized images are refused with the reason."""
    with pytest.raises(IlcDimensionError, match='mono8'):
        extract_grid(np.zeros((480, 640, 3), np.uint8), CAM)
    with pytest.raises(IlcValueError, match='uint8'):
        extract_grid(np.zeros((480, 640), np.float32), CAM)
    with pytest.raises(IlcDimensionError, match='320x240'):
        extract_grid(np.zeros((240, 320), np.uint8), CAM)


def test_perturb_adds_the_requested_noise(plane_image):
    """Grid-point noise: the requested sigma, no samples, lines refitted."""
    img, _, _ = plane_image
    face = extract_grid(img, CAM).faces[0]
    rng = np.random.default_rng(4)
    noisy = grid_mod.perturb(face, 1.0, rng, CAM)
    d = noisy.pixels - face.pixels
    assert d.std() == pytest.approx(1.0, rel=0.15)
    assert len(noisy.samples) == 0 and len(noisy.lines) > 0
    with pytest.raises(IlcValueError):
        grid_mod.perturb(face, float('nan'), rng, CAM)


def _owner(res, pixels):
    """Return the renderer face id of most of ``pixels`` (-1: none)."""
    px = np.clip(np.round(pixels).astype(int), 0, [CAM.width - 1, CAM.height - 1])
    ids, cnt = np.unique(res.face_id[px[:, 1], px[:, 0]], return_counts=True)
    return int(ids[np.argmax(cnt)])


def _on_object(res, fid):
    return fid >= 0 and res.faces[fid].object_index >= 0


def test_a_known_background_is_set_aside_before_the_lattice(cube_render):
    """background_depth (opt-in): the plane's grid points set aside, the cube's faces kept."""
    res, cal = cube_render, PROJ.calibration()
    full = extract_grid(res.image, CAM)
    known = extract_grid(res.image, CAM, {'background_depth': 1.5}, cal)
    assert full.background is None
    # Without it the background plane is measured as a face (the largest); with it, no face
    # lies on the background, and the cube's faces are the same faces (within a few points at
    # the silhouette, where the background's face had taken some).
    bg_full = [f for f in full.faces if not _on_object(res, _owner(res, f.pixels))]
    assert bg_full and max(len(f.labels) for f in bg_full) > 500
    obj_full = {_owner(res, f.pixels): len(f.labels) for f in full.faces
                if _on_object(res, _owner(res, f.pixels))}
    obj_known = {_owner(res, f.pixels): len(f.labels) for f in known.faces}
    assert set(obj_known) == set(obj_full) and len(obj_full) >= 2
    for fid, n in obj_full.items():
        assert abs(obj_known[fid] - n) <= 3, (fid, n, obj_known[fid])
    # Most of the points are set aside, none of them on the cube.
    aside = known.junctions[known.background]
    assert known.background.mean() > 0.6
    px = np.round(aside).astype(int)
    ids = res.face_id[px[:, 1], px[:, 0]]
    assert not any(_on_object(res, int(i)) for i in np.unique(ids))
    # A background plane at another depth has another lattice: nothing set aside.
    other = extract_grid(res.image, CAM, {'background_depth': 1.1}, cal)
    assert other.background.mean() < 0.02
    with pytest.raises(IlcValueError, match='calibration'):
        extract_grid(res.image, CAM, {'background_depth': 1.5})
