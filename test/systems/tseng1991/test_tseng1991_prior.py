"""The measured prior of the visual servoing's feature points (tseng1991)."""

import numpy as np
import pytest

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.core.models.camera import PinholeCamera
from ilc_ros.core.scenes.cube import teacher_pose, TRUE_POINTS
from ilc_ros.systems.jiang2002 import VisualIlcConfig
from ilc_ros.systems.tseng1991.core.accuracy import prior_accuracy
from ilc_ros.systems.tseng1991.core.pipeline import measure
from ilc_ros.systems.tseng1991.core.prior import feature_point_prior, paper_prior
from ilc_ros.systems.tseng1991.core.projector import GridProjector
from ilc_ros.systems.tseng1991.core.render import render
from ilc_ros.systems.tseng1991.core.scene import vs_cube

CAM = PinholeCamera.from_lens()
PROJ = GridProjector.from_settings()
TRUE = np.asarray(TRUE_POINTS)


@pytest.fixture(scope='module')
def measured():
    R, p = teacher_pose(0.0)
    res = render([vs_cube().posed(R, p)], CAM, PROJ, {'noise_sigma': 3.0}, rng=5)
    faces = measure(res.image, CAM, PROJ.calibration(), {'route': 'object'}, shape=vs_cube())
    return [f for f in faces if f.object_face >= 0], (R, p)


def test_prior_within_a_millimetre(measured):
    """Exact marker pixels: the measured points are within 1 mm; the paper's (28) is 37-44 mm."""
    faces, pose = measured
    px = CAM.project(TRUE @ pose[0].T + pose[1])
    pr = feature_point_prior(faces, px, CAM, pose)
    err = np.linalg.norm(pr.points_t - TRUE, axis=1)
    assert np.all(err < 1e-3), err
    P28, _ = paper_prior()
    assert np.all(np.linalg.norm(P28 - TRUE, axis=1) > 0.03)
    assert np.all(np.abs(pr.points_t - TRUE) <= pr.delta)
    cfg = VisualIlcConfig(**pr.as_config()).validate()
    assert np.asarray(cfg.prior).shape == (3, 3) and cfg.box == pr.delta


def test_prior_accuracy_over_seeds():
    """Markers by the visual servoing's extractor, 3 seeds: every point within 2 mm."""
    out = prior_accuracy(n_seeds=3, seed=0)
    assert out['error_mm'].shape == (3, 3)
    assert np.all(out['error_mm'] < 2.0), out['error_mm']
    assert np.all(out['inside'])
    assert np.all(out['paper_error_mm'] > 30.0)


def test_prior_uncertainty_grows_with_pixel_noise(measured):
    """A larger marker pixel sigma gives a larger coordinate sigma (first-order propagation)."""
    faces, pose = measured
    px = CAM.project(TRUE @ pose[0].T + pose[1])
    a = feature_point_prior(faces, px, CAM, pose, pixel_sigma=0.1)
    b = feature_point_prior(faces, px, CAM, pose, pixel_sigma=2.0)
    assert np.all(b.sigma_t >= a.sigma_t) and b.sigma_t.max() > 2 * a.sigma_t.max()
    c = feature_point_prior(faces, px, CAM, pose, tool_sigma=(0.0, 0.01))
    assert c.delta >= 0.03 - 1e-9          # 3 sigma of 1 cm tool position noise


def test_prior_bad_input(measured):
    """Wrong shapes, NaN, no face, a ray missing every face: errors, not a made-up prior."""
    faces, pose = measured
    px = CAM.project(TRUE @ pose[0].T + pose[1])
    with pytest.raises(IlcDimensionError):
        feature_point_prior(faces, px[:2], CAM, pose)
    with pytest.raises(IlcValueError, match='finite'):
        feature_point_prior(faces, np.full((3, 2), np.nan), CAM, pose)
    with pytest.raises(IlcValueError, match='no measured face'):
        feature_point_prior([], px, CAM, pose)
    away = [type(f)(**{**f.__dict__, 'normal': -f.normal}) for f in faces]
    with pytest.raises(IlcValueError, match='meets no measured face'):
        feature_point_prior(away, px, CAM, pose)
