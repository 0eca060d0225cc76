"""Parameter tables of the laser-grid system: the one source of every setting.

The core's settings are rows of :data:`ilc_ros.systems.tseng1991.core.settings.SETTINGS`, the
very ParamSpec rows these tables hold, each node taking the rows it uses: the scene the
projector, the renderer and the pose draw; ``laser_grid`` the pitch, the image pipeline and the
estimators. Rows that only ROS needs (the trial flow, the camera, the calibrated axes, ...) are
added here. Both tables are :class:`~ilc_ros.core.params.ParamTable` objects whose checks
across rows (:func:`scene_cross_check`, :func:`laser_grid_cross_check`) run in the nodes and in
:meth:`ilc_ros.systems.base.SystemSpec.settings` alike. ``config/tseng1991.yaml`` equals these
defaults (a test checks it).
"""

import dataclasses

import numpy as np

from ilc_ros.core.errors import IlcError
from ilc_ros.core.params import ParamSpec, ParamTable, trial_params
from ilc_ros.systems.tseng1991.core.projector import GridProjector
from ilc_ros.systems.tseng1991.core.scenario import (ESTIMATOR_KEYS, estimator_settings,
                                                     projector_of, SCENE_KEYS)
from ilc_ros.systems.tseng1991.core.settings import default_settings, ROWS


def _true_axes():
    """Return the default projector's axes x_r, y_r in the camera frame (exact calibration)."""
    R = GridProjector.from_settings(default_settings()).R
    return [float(v) for v in R[:, 0]], [float(v) for v in R[:, 1]]


_X_AXIS, _Y_AXIS = _true_axes()
SHAPES = ('vs_cube', 'truncated_pyramid')


def _scene_trial_params():
    """Return the shared trial rows, with a command timeout for images that take seconds."""
    rows = trial_params(0.5, 0.5, 20, 'laser/image_raw', 'laser/faces')
    return tuple(dataclasses.replace(r, default=10.0, description=(
        'Lockstep: seconds (wall) to wait for the faces of a frame before aborting the trial '
        '(measuring one 640x480 image takes 0.2-1.5 s on two busy cores); the frame is sent '
        'once more after half of it.')) if r.name == 'command_timeout' else r for r in rows)


def scene_cross_check(values):
    """Check the noise schedule and the projector/renderer settings (reason, or None).

    The check across rows of :data:`PLANT_PARAMS` (the scene node adds the time-slot check).
    """
    if not values['frame_noise']:
        return 'frame_noise must hold at least one value (grey levels)'
    try:
        projector_of(values)
    except IlcError as exc:
        return str(exc)
    return None


def laser_grid_cross_check(values):
    """Check what the rows cannot: axes, object route, pipeline settings (reason, or None).

    The check across rows of :data:`CONTROLLER_PARAMS`.
    """
    reason = axes_are_orthonormal(values['projector_x_axis'], values['projector_y_axis'])
    if reason:
        return reason
    if values['route'] == 'object' and values['shape'] == 'none':
        return 'route object needs the polyhedron: set shape (vs_cube, truncated_pyramid)'
    try:
        estimator_settings(values)
    except IlcError as exc:
        return str(exc)
    return None


def axes_are_orthonormal(x_axis, y_axis):
    """Return None if the two axes are non-zero and orthogonal within 1 degree, else a reason."""
    x, y = np.asarray(x_axis, dtype=float), np.asarray(y_axis, dtype=float)
    nx, ny = np.linalg.norm(x), np.linalg.norm(y)
    if nx < 1e-12 or ny < 1e-12:
        return 'projector_x_axis and projector_y_axis must be non-zero vectors'
    cos = abs(float(x @ y)) / (nx * ny)
    if cos > np.sin(np.radians(1.0)):
        return (f'projector_x_axis and projector_y_axis must be orthogonal (within 1 degree); '
                f'they are {np.degrees(np.arccos(min(cos, 1.0))):.3f} degrees apart')
    return None


PLANT_PARAMS = ParamTable(_scene_trial_params() + (
    ParamSpec('camera_frame', 'laser_camera', 'Frame id of the camera (images, faces, truth).',
              read_only=True),
    ParamSpec('focal_mm', 16.0, 'Lens focal length (mm).', low=0.0, open_low=True, high=1000.0),
    ParamSpec('pixel_um', 10.0, 'Pixel pitch (um).', low=0.0, open_low=True, high=1000.0),
    ParamSpec('image_width', 640, 'Image width (px).', low=16, high=10000),
    ParamSpec('image_height', 480, 'Image height (px).', low=16, high=10000),
    ParamSpec('shape', 'vs_cube', 'The object posed at random in each trial (one pose per '
              'trial).', choices=SHAPES),
    ParamSpec('seed', 0, 'Seed of the poses and the image noise (trial i draws from (seed, i), '
              'frame k of it from (seed, i, k)).', low=0, high=2 ** 31 - 1),
    ParamSpec('frame_noise', [0.0, 4.0],
              'Gaussian image noise of the frames of a pose (grey levels), cycled: frame k gets '
              'frame_noise[k % len]; t_f / dt + 1 frames per pose.', low=0.0),
    *(ROWS[name] for name in SCENE_KEYS),
), cross_check=scene_cross_check)

CONTROLLER_PARAMS = ParamTable((
    ParamSpec('projector_x_axis', list(_X_AXIS),
              'Calibrated projector axis x_r (normal of the family-1 sheets), a unit vector in '
              "the camera frame (default: the scene's projector exactly).", length=3),
    ParamSpec('projector_y_axis', list(_Y_AXIS),
              'Calibrated projector axis y_r (normal of the family-2 sheets), a unit vector in '
              'the camera frame, orthogonal to x_r within 1 degree.', length=3),
    ParamSpec('shape', 'vs_cube', 'Known polyhedron for the object route (none: no object '
              'route).', choices=('none',) + SHAPES),
    ParamSpec('all_routes', True, 'Also measure every other route on each image and report it '
              'in the figures (laser/faces carries only route).'),
    ParamSpec('marker_lifetime', 0.0, 'Lifetime of the laser/markers (s of the image clock; 0: '
              'until replaced by the next image).', low=0.0, high=3600.0),
    *(ROWS[name] for name in ESTIMATOR_KEYS),
), cross_check=laser_grid_cross_check)
