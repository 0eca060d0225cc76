"""The ROS scenario's ROS-free parts: poses, frames, matching, parameters, options, prior."""

import argparse

import numpy as np
import pytest

from ilc_ros.core.errors import IlcConfigError, IlcValueError
from ilc_ros.core.models.camera import PinholeCamera
from ilc_ros.core.scenes.cube import teacher_pose, TRUE_POINTS
from ilc_ros.systems.jiang2002 import VisualIlcConfig
from ilc_ros.systems.tseng1991 import cli, SYSTEM
from ilc_ros.systems.tseng1991.core.accuracy import _match
from ilc_ros.systems.tseng1991.core.pipeline import measure_report
from ilc_ros.systems.tseng1991.core.prior import measure_prior, render_laser_image
from ilc_ros.systems.tseng1991.core.projector import GridProjector
from ilc_ros.systems.tseng1991.core.scenario import (calibration_of, camera_of, draw_scene,
                                                     estimator_settings, frame_image,
                                                     match_frame, noise_schedule,
                                                     projector_of, scene_settings)
from ilc_ros.systems.tseng1991.core.scene import shape_by_name
from ilc_ros.systems.tseng1991.core.settings import ROWS
from ilc_ros.systems.tseng1991.params import (CONTROLLER_PARAMS, laser_grid_cross_check,
                                              PLANT_PARAMS, scene_cross_check)

PLANT = {s.name: s.default for s in PLANT_PARAMS}
GRID = {s.name: s.default for s in CONTROLLER_PARAMS}
CAM, PROJ = camera_of(PLANT), projector_of(PLANT)
SCENE = scene_settings(PLANT)


@pytest.fixture(scope='module')
def scenes():
    """Return the poses of trials 1-3 (seed 0) of the default scene."""
    return [draw_scene(0, trial, shape_by_name('vs_cube'), CAM, PROJ, SCENE)
            for trial in (1, 2, 3)]


def test_default_axes_are_the_scenes_projector_and_settings_come_from_one_table():
    """laser_grid's default axes and pitch are the scene's projector; rows are SETTINGS'."""
    proj = projector_of(PLANT)
    cal = calibration_of(GRID)
    np.testing.assert_allclose(cal.normals, proj.sheet_normals, atol=1e-15)
    assert cal.pitch == proj.pitch == GRID['pitch'] == PLANT['pitch']
    np.testing.assert_allclose(proj.R, GridProjector.from_settings().R)
    assert scene_settings(PLANT)['noise_sigma'] == 0.0
    assert estimator_settings(dict(GRID, pitch=0.001))['line_width'] < 0.001
    for table in (PLANT_PARAMS, CONTROLLER_PARAMS):       # the core's rows, the same objects
        assert all(s is ROWS[s.name] for s in table if s.name in ROWS
                   and s.name not in ('shape', 'seed'))
    assert ROWS['pitch'] in PLANT_PARAMS and ROWS['route'] in CONTROLLER_PARAMS


def test_laser_grid_cross_check_names_the_problem():
    """Non-orthogonal axes, the object route without a shape, an even kernel: reasons."""
    assert laser_grid_cross_check(GRID) is None
    assert 'orthogonal' in laser_grid_cross_check(dict(GRID, projector_y_axis=[0.3, 1.0, 0.0]))
    assert 'non-zero' in laser_grid_cross_check(dict(GRID, projector_x_axis=[0.0, 0.0, 0.0]))
    assert 'needs the polyhedron' in laser_grid_cross_check(dict(GRID, route='object',
                                                                 shape='none'))
    assert 'odd' in laser_grid_cross_check(dict(GRID, line_kernel=12))
    with pytest.raises(IlcConfigError, match='tseng1991_laser_grid has no parameter'):
        SYSTEM.settings({'controller': {'learning_enabled': False}})
    assert CONTROLLER_PARAMS.cross_check is laser_grid_cross_check
    assert PLANT_PARAMS.cross_check is scene_cross_check


def test_the_batch_path_runs_the_tables_checks_across_rows():
    """SystemSpec.settings refuses what the nodes refuse: an even kernel, no noise level."""
    with pytest.raises(IlcConfigError, match='tseng1991_laser_grid: line_kernel and '
                                             'reference_kernel must be odd'):
        SYSTEM.settings({'controller': {'line_kernel': 12}})
    with pytest.raises(IlcConfigError, match='tseng1991_laser_grid: projector_x_axis and '
                                             'projector_y_axis must be orthogonal'):
        SYSTEM.settings({'controller': {'projector_y_axis': [0.3, 1.0, 0.0]}})
    with pytest.raises(IlcConfigError, match='tseng1991_scene: frame_noise must hold'):
        SYSTEM.settings({'plant': {'frame_noise': []}})
    with pytest.raises(IlcConfigError, match='tseng1991_scene: line_width'):
        SYSTEM.settings({'plant': {'line_width': 0.01}})
    assert 'distance_range' in scene_cross_check(dict(PLANT, distance_range=[1.2, 1.0]))
    SYSTEM.settings({'plant': {'line_width': 0.001}, 'controller': {'line_kernel': 13}})


def test_poses_repeat_per_trial_and_frames_cycle_the_noise(scenes):
    """Trial i's pose depends on (seed, i) only; frame k gets noise[k % len]."""
    a = scenes[1]
    b = draw_scene(0, 2, shape_by_name('vs_cube'), CAM, PROJ, SCENE)
    np.testing.assert_array_equal(a.result.image, b.result.image)
    assert not np.array_equal(a.R, scenes[0].R)
    assert a.truths and all(t.n_points >= 12 for t in a.truths)
    assert noise_schedule([0.0, 4.0], 5) == [0.0, 4.0, 0.0, 4.0, 0.0]
    assert frame_image(a, 0.0, 0, 0) is a.result.image
    noisy = frame_image(a, 4.0, 0, 1).astype(float) - a.result.image
    assert 3.0 < noisy.std() < 5.0
    np.testing.assert_array_equal(frame_image(a, 4.0, 0, 1), frame_image(b, 4.0, 0, 1))


def test_geometric_matching_agrees_with_the_pixel_labels(scenes):
    """On clean frames of 3 poses: the same true faces found, each by its own pixels."""
    cal = calibration_of(GRID)
    n_matched = 0
    for sc in scenes:
        faces = measure_report(sc.result.image, CAM, cal, estimator_settings(GRID),
                               routes=('refine',)).faces['refine']
        matched, unmatched = match_frame([(f.normal, f.centroid) for f in faces], sc.truths)
        for t, i in enumerate(matched):
            if i >= 0:
                assert _match(faces[i], sc.result) == sc.truths[t].face_id
                n_matched += 1
        eligible = {t.face_id for t in sc.truths}
        by_label = {_match(f, sc.result) for f in faces} & eligible
        assert {sc.truths[t].face_id for t, i in enumerate(matched) if i >= 0} == by_label
        assert unmatched >= 1                          # at least the background
    assert n_matched >= 4


def test_cli_options_map_to_the_parameters():
    """--poses is the scene's n_trials; --shape both nodes'; --noise the frame schedule."""
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    args = parser.parse_args(['--poses', '7', '--seed', '4', '--shape', 'truncated_pyramid',
                              '--route', 'direct', '--noise', '0', '2', '8'])
    ov = cli.overrides(args)
    assert ov == {'plant': {'n_trials': 7, 'seed': 4, 'shape': 'truncated_pyramid',
                            'frame_noise': [0.0, 2.0, 8.0]},
                  'controller': {'shape': 'truncated_pyramid', 'route': 'direct'}}
    SYSTEM.settings(ov)                                # every value passes the tables
    assert 'pose 3' in cli.progress_text({'iteration': 3, 'n_faces': [2, 2],
                                          'time_ms': [200.0, 210.0]})


def test_measured_prior_for_the_visual_servoing():
    """From a laser image at the demonstration's start: 9 values within 1 mm, a valid box."""
    cam = PinholeCamera.from_lens()
    pose = teacher_pose(0.0)
    true = np.asarray(TRUE_POINTS)
    img = render_laser_image(cam, pose, noise_sigma=3.0, rng=2)
    px = cam.project(true @ pose[0].T + pose[1])
    pr = measure_prior(img, px, cam, pose)
    assert np.all(np.linalg.norm(pr.points_t - true, axis=1) < 1e-3)
    p = pr.as_params()
    assert len(p['prior']) == 9 and 0.005 <= p['box'] < 0.05
    VisualIlcConfig(**pr.as_config()).validate()
    with pytest.raises(IlcValueError, match='no face of the cube'):
        measure_prior(img, px, cam, (pose[0], pose[1] + [0.0, 0.0, 2.0]))
