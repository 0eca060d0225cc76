"""Tests of jiang2002.core.features (markers) on the shared cube renderer's images.

The renderer itself (:mod:`ilc_ros.core.scenes.cube`) is tested in ``test/core/test_cube.py``.

Accuracy is measured against the exact projections ``camera.project`` of P1, P2, P3 on frames
rendered along the teacher's demonstration (30 of the 251 samples, 5 s at 0.02 s). Measured
with the default extractor (seeds 0..2 for the noise): without noise mean 0.014 px, max 0.036
px, no bias (mean error vector below 0.001 px): the residual is OpenCV's anti-aliased
rasterisation of the disc (a plain binary-mask centroid of the same frames is off by 0.08 px
mean, 0.19 px max); with Gaussian noise sigma = 5 grey levels mean 0.017-0.018 px, max 0.038-
0.053 px. The bounds below leave a factor of about 2 to 3 on those figures while staying well
under the quarter pixel a marker tracker is usually asked for.
"""

import cv2
import numpy as np
import pytest

from ilc_ros.core.errors import IlcError, IlcValueError
from ilc_ros.core.models.camera import PinholeCamera
from ilc_ros.core.scenes.cube import (cube_corners, MARKER_COLORS, render_cube, rotation_exp,
                                      teacher_pose, TRUE_POINTS)
from ilc_ros.systems.jiang2002.core.features import (FeatureError, MARKER_CHANNELS, MARKER_NAMES,
                                                     MarkerExtractor, require_all)

CAM = PinholeCamera.from_lens()
POINTS = np.array(TRUE_POINTS)
FRAMES = np.linspace(0, 250, 30).round().astype(int)     # samples of the 5 s / 0.02 s demo
DT = 0.02
BACKGROUND = 40


def truth(R, p):
    """Exact pixels (3, 2) of the marker centres at tool pose (R, p)."""
    return CAM.project(POINTS @ R.T + p)


def run_demo(sigma=0.0, seed=0, extractor=None):
    """Extract the markers along the demonstration subset; return (errors (n, 3, 2), found)."""
    ex = MarkerExtractor() if extractor is None else extractor
    rng = np.random.default_rng(seed)
    errors, found = [], []
    for k in FRAMES:
        R, p = teacher_pose(k * DT)
        px, f = ex.extract(render_cube(CAM, R, p, POINTS, noise_sigma=sigma, rng=rng))
        errors.append(px - truth(R, p))
        found.append(f)
    return np.array(errors), np.array(found)


def frame0():
    """Image, true pixels and pose of the demonstration's first sample."""
    R, p = teacher_pose(0.0)
    return render_cube(CAM, R, p, POINTS), truth(R, p), R, p


# ------------------------------------------------------- renderer (tests in test/core/test_cube)


def test_marker_channels_are_the_renderers_colours():
    """The extractor looks for each marker in the dominant channel the shared renderer draws."""
    img, px, _, _ = frame0()
    for (u, v), colour, c in zip(px, MARKER_COLORS, MARKER_CHANNELS):
        assert int(np.argmax(colour)) == c
        assert tuple(img[int(round(v)), int(round(u))]) == colour


# ----------------------------------------------------------------------------- accuracy


def test_accuracy_without_noise():
    """Mean error < 0.03 px, max < 0.1 px, no bias; every marker found in every frame."""
    err, found = run_demo()
    assert found.all()
    dist = np.hypot(err[..., 0], err[..., 1])
    assert dist.mean() < 0.03, dist.mean()
    assert dist.max() < 0.1, dist.max()
    assert np.all(np.abs(err.reshape(-1, 2).mean(axis=0)) < 0.01)


@pytest.mark.parametrize('seed', [0, 1])
def test_accuracy_with_noise(seed):
    """Gaussian noise sigma = 5 grey levels: mean error < 0.05 px, max < 0.15 px."""
    err, found = run_demo(sigma=5.0, seed=seed)
    assert found.all()
    dist = np.hypot(err[..., 0], err[..., 1])
    assert dist.mean() < 0.05, dist.mean()
    assert dist.max() < 0.15, dist.max()


def test_identity_never_swapped():
    """Each extracted marker is nearest its own true projection, markers far apart."""
    ex = MarkerExtractor()
    rng = np.random.default_rng(5)
    for k in FRAMES:
        R, p = teacher_pose(k * DT)
        px, found = ex.extract(render_cube(CAM, R, p, POINTS, noise_sigma=5.0, rng=rng))
        true = truth(R, p)
        dist = np.linalg.norm(px[:, None, :] - true[None, :, :], axis=2)
        assert found.all()
        np.testing.assert_array_equal(np.argmin(dist, axis=1), [0, 1, 2])
        assert np.min(dist + 1e3 * np.eye(3)) > 50.0


# ----------------------------------------------------------------------------- not found


def test_marker_painted_over_is_not_found():
    """A marker painted over with the background: found False, NaN, require_all names it."""
    img, px, _, _ = frame0()
    u, v = px[1]
    cv2.circle(img, (int(round(u)), int(round(v))), 10, (BACKGROUND,) * 3, -1)
    pixels, found = MarkerExtractor().extract(img)
    np.testing.assert_array_equal(found, [True, False, True])
    assert np.all(np.isnan(pixels[1]))
    assert np.all(np.hypot(*(pixels[[0, 2]] - px[[0, 2]]).T) < 0.1)
    with pytest.raises(FeatureError, match='P2') as info:
        require_all(pixels, found)
    assert isinstance(info.value, IlcError)
    assert info.value.missing == (1,) and info.value.names == ('P2',)


def test_require_all_passes_and_names_several():
    """All found: the pixels come back; two missing: both named."""
    img, px, _, _ = frame0()
    np.testing.assert_allclose(require_all(*MarkerExtractor().extract(img)), px, atol=0.1)
    with pytest.raises(FeatureError, match=r'P1 \(marker 0\), P3 \(marker 2\)'):
        require_all(np.zeros((3, 2)), [False, True, False])


def test_half_occluded_marker_is_not_found():
    """Half a marker covered: area below min_area_ratio, rejected (found with a lower one)."""
    img, px, _, _ = frame0()
    u, v = px[0]
    cv2.rectangle(img, (int(u) - 10, int(v) - 10), (int(u) + 10, int(v)), (128,) * 3, -1)
    _, found = MarkerExtractor().extract(img)
    np.testing.assert_array_equal(found, [False, True, True])
    _, found = MarkerExtractor(min_area_ratio=0.3).extract(img)
    assert found.all()


def shifted_so_red_is_at(u_target):
    """Image with the tool moved along x so that P1 (red) projects at column ``u_target``."""
    R, p = teacher_pose(0.0)
    P1 = POINTS[0] @ R.T + p
    p = p + np.array([(u_target - CAM.project(P1)[0, 0]) * P1[2] / CAM.fx, 0.0, 0.0])
    return render_cube(CAM, R, p, POINTS), truth(R, p)


def test_marker_outside_the_image_is_not_found():
    """P1 projected beyond the right border: not found; the two others are."""
    img, px = shifted_so_red_is_at(CAM.width + 20.0)
    assert not CAM.in_image(px[:1])[0] and CAM.in_image(px[1:]).all()
    pixels, found = MarkerExtractor().extract(img)
    np.testing.assert_array_equal(found, [False, True, True])
    assert np.all(np.isnan(pixels[0]))


def test_marker_cut_off_at_the_border():
    """Centre 2 px inside the border: cut off, rejected; accepted only if allowed (biased)."""
    img, px = shifted_so_red_is_at(CAM.width - 1 - 2.0)
    assert CAM.in_image(px).all()
    _, found = MarkerExtractor().extract(img)
    np.testing.assert_array_equal(found, [False, True, True])
    pixels, found = MarkerExtractor(reject_border=False, min_area_ratio=0.3).extract(img)
    assert found.all() and pixels[0, 0] < px[0, 0] - 0.5     # pulled inwards
    img, px = shifted_so_red_is_at(CAM.width - 1 - 10.0)     # clear of the border: fine
    pixels, found = MarkerExtractor().extract(img)
    assert found.all() and np.hypot(*(pixels[0] - px[0])) < 0.1


def test_marker_hidden_behind_the_cube_is_not_found():
    """Turned so that P1 is the box's farthest corner: hidden, not drawn, not found."""
    centre = cube_corners(POINTS).mean(axis=0)
    d = (POINTS[0] - centre) / np.linalg.norm(POINTS[0] - centre)
    axis = np.cross(d, [0.0, 0.0, 1.0])
    R = rotation_exp(axis / np.linalg.norm(axis) * np.arccos(d[2]))
    p = np.array([0.0, 0.0, 1.0]) - R @ centre
    _, found = MarkerExtractor().extract(render_cube(CAM, R, p, POINTS))
    np.testing.assert_array_equal(found, [False, True, True])
    _, found = MarkerExtractor().extract(render_cube(CAM, R, p, POINTS, occlude_markers=False))
    assert found.all()


def test_black_image_finds_nothing():
    """An all-black image: no marker found, all NaN; a grey noisy one neither."""
    pixels, found = MarkerExtractor().extract(np.zeros((480, 640, 3), np.uint8))
    assert not found.any() and np.all(np.isnan(pixels))
    rng = np.random.default_rng(0)
    noise = np.clip(rng.normal(BACKGROUND, 10.0, (480, 640, 3)), 0, 255).astype(np.uint8)
    assert not MarkerExtractor().extract(noise)[1].any()


# ----------------------------------------------------------------------------- identity


def with_distractor(img, centre, radius=8):
    """Copy of ``img`` with an extra (larger) red disc at ``centre``."""
    out = img.copy()
    cv2.circle(out, centre, radius, MARKER_COLORS[0], -1, cv2.LINE_AA)
    return out


def test_several_blobs_nearest_previous_wins():
    """Two red blobs: the one nearest the previous position; without one, the largest."""
    img, px, _, _ = frame0()
    ex = MarkerExtractor()
    ex.extract(img)                                  # previous positions from a clean frame
    extra = with_distractor(img, (560, 60))
    pixels, found = ex.extract(extra)
    assert found.all() and np.hypot(*(pixels[0] - px[0])) < 0.1
    ex.reset()
    pixels, _ = ex.extract(extra)
    assert np.hypot(pixels[0, 0] - 560, pixels[0, 1] - 60) < 0.1
    # The marker itself gone: with max_jump_px the far distractor is not taken for it.
    u, v = px[0]
    cv2.circle(extra, (int(round(u)), int(round(v))), 10, (BACKGROUND,) * 3, -1)
    ex = MarkerExtractor(max_jump_px=20.0)
    ex.reset(px)
    pixels, found = ex.extract(extra)
    np.testing.assert_array_equal(found, [False, True, True])
    np.testing.assert_array_equal(ex.previous[0], px[0])         # last known kept


def test_bad_input_is_rejected():
    """Wrong image shape or dtype, bad parameters: IlcError subclasses."""
    with pytest.raises(IlcError):
        MarkerExtractor().extract(np.zeros((480, 640), np.uint8))
    with pytest.raises(IlcValueError):
        MarkerExtractor().extract(np.zeros((480, 640, 3), np.float32))
    with pytest.raises(IlcValueError):
        MarkerExtractor(min_area_ratio=2.0, max_area_ratio=1.0)
    assert MARKER_NAMES == ('P1', 'P2', 'P3')
