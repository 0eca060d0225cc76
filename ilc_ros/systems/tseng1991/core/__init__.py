"""ROS-free core of the Tseng-Chen laser-grid vision system (IEEE T-RA 1991).

A collimated beam through a plate of equally spaced vertical and horizontal lines casts two
orthogonal families of parallel dark sheets (pitch ``d``) on a polyhedron; the camera sees the
grid lines; each planar face's orientation follows from its lines and its distance from the
pitch, without point correspondences. Only the paper's first pages survive (camera model
``a = q x / z``, ``b = q y / z``; projector axes; the start of grid extraction): everything else
here is derived and documented in the modules, which say which parts are the paper's.

Modules: :mod:`.settings` (the parameter table with units), :mod:`.scene` (polyhedra, poses),
:mod:`.projector` (the projector and its calibration record), :mod:`.render` (ray-cast renderer
with ground truth), :mod:`.grid` (image pipeline; its stages :mod:`.stripes`, :mod:`.junctions`,
:mod:`.subpixel`, :mod:`.lattice`, :mod:`.faces`), :mod:`.orientation` (vanishing points and
direct line directions), :mod:`.depth` (distance from the pitch), :mod:`.refine` (full
grid-model least squares, shared-rotation object constraint), :mod:`.calibration` (projector
axes from one image), :mod:`.pipeline` (the entry point), :mod:`.prior` (the visual servoing's
feature-point prior), :mod:`.accuracy` (measurements against ground truth).

Entry points::

    faces = measure(image, camera, calibration, settings=None, shape=None)
    report = measure_report(image, camera, calibration, settings=None, shape=None, routes=None)
    batch = run_batch(settings=None, n_poses=20, seed=0, shape='vs_cube')
    prior = feature_point_prior(faces, marker_pixels, camera, (c_R_t, c_p_t))
    image = render_laser_image(camera, (c_R_t, c_p_t), noise_sigma=0.0)
    prior = measure_prior(image, marker_pixels, camera, (c_R_t, c_p_t))   # .as_params()

The ROS scenario (one random pose per trial, its frames, the per-pose figures, geometric
matching against the ground truth) is :mod:`.scenario`; its in-process run :mod:`.batch`.
"""

from ilc_ros.systems.tseng1991.core.accuracy import run_batch, summarize
from ilc_ros.systems.tseng1991.core.calibration import calibrate_known_plane, calibrate_parallel
from ilc_ros.systems.tseng1991.core.grid import extract_grid, GridNotFound
from ilc_ros.systems.tseng1991.core.pipeline import (FaceEstimate, measure, measure_report,
                                                     MeasureReport, ROUTES)
from ilc_ros.systems.tseng1991.core.prior import (feature_point_prior, measure_prior, PointPrior,
                                                  render_laser_image)
from ilc_ros.systems.tseng1991.core.projector import GridProjector, ProjectorCalibration
from ilc_ros.systems.tseng1991.core.settings import default_settings, merge_settings, SETTINGS

__all__ = ['calibrate_known_plane', 'calibrate_parallel', 'default_settings', 'extract_grid',
           'FaceEstimate', 'feature_point_prior', 'GridNotFound', 'GridProjector',
           'measure', 'measure_prior', 'measure_report', 'MeasureReport', 'merge_settings',
           'PointPrior', 'ProjectorCalibration', 'render_laser_image', 'ROUTES', 'run_batch',
           'SETTINGS', 'summarize']
