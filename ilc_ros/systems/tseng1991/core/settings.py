"""Default settings of the laser-grid system: one table of ParamSpec rows, with its check.

:data:`SETTINGS` is the single table every other module reads its defaults from: a
:class:`~ilc_ros.core.params.ParamTable` of :class:`~ilc_ros.core.params.ParamSpec` rows (default,
description with the unit, range or choices), checked by the one check every parameter table
uses (:func:`~ilc_ros.core.params.check_value`) and by :func:`check_across` (the pitch and the
line width, odd kernels, the depth range). The ROS tables
(:mod:`ilc_ros.systems.tseng1991.params`) are made of its rows, each node taking the rows it
uses. Only the camera model (``a = q x / z``) and the projector's structure (two orthogonal
families of parallel sheets of pitch ``d``) are the paper's; the numbers are ours, chosen for
the visual servoing's scene of :mod:`ilc_ros.core.scenes.cube` (16 mm lens,
10 um pixels, 640x480, the cube about 1.1 m away) and explained in the descriptions.

The core takes vectors as tuples: :func:`default_settings` and :func:`merge_settings` return
the list rows as tuples of floats.
"""

import math

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.params import check_value, coerce_value, ParamSpec, ParamTable, spec_table


def check_across(values):
    """Return why settings that must agree do not (None if they do).

    Parameters
    ----------
    values : dict
        Every setting, each valid for its row.
    """
    if values['line_width'] >= values['pitch']:
        return (f'line_width ({values["line_width"]} m) must be smaller than the pitch '
                f'({values["pitch"]} m)')
    if values['line_kernel'] % 2 == 0 or values['reference_kernel'] % 2 == 0:
        return (f'line_kernel and reference_kernel must be odd; got {values["line_kernel"]}, '
                f'{values["reference_kernel"]}')
    lo, hi = values['distance_range']
    if not 0 < lo <= hi:
        return (f'distance_range must satisfy 0 < low <= high; got '
                f'{tuple(values["distance_range"])}')
    return None


SETTINGS = ParamTable((
    # --- projector (collimated beam through a grid plate) ---
    ParamSpec('pitch', 0.008,
              'Grid pitch d on the plate (spacing of parallel light sheets) (m).',
              low=1e-4, high=1.0),
    ParamSpec('line_width', 0.002,
              'Width of the opaque lines on the plate (dark sheets) (m).', low=1e-5, high=0.5),
    ParamSpec('projector_position', [0.22, -0.18, 0.0],
              'Plate centre in the camera frame; the baseline is diagonal to both sheet '
              'families so that neither family contains it (a family containing the baseline '
              'carries no depth or direct-route information) (m).', length=3),
    ParamSpec('projector_target', [0.0, 0.0, 1.1],
              'Point the beam axis z_r passes through (converging set-up) (m).', length=3),
    ParamSpec('projector_roll', 0.0,
              'Rotation of the plate about z_r from the orientation whose x_r is closest to the '
              'camera x axis (rad).', low=-math.pi, high=math.pi),
    ParamSpec('projector_phase', [0.0013, 0.0041],
              'Offsets of the line pattern on the plate along x_r, y_r (unknown to the '
              'estimators) (m).', length=2),
    ParamSpec('aperture', 0.16, 'Half width of the square collimated beam (m).',
              low=1e-3, high=10.0),
    # --- renderer ---
    ParamSpec('ambient', 0.22, 'Room light irradiance (Lambertian, from the camera side).',
              low=0.0, high=1.0),
    ParamSpec('projector_power', 0.78, 'Projector irradiance on a surface facing the beam.',
              low=0.0, high=10.0),
    ParamSpec('albedo', 0.9, 'Albedo of the objects.', low=0.0, high=1.0),
    ParamSpec('background_albedo', 0.6, 'Albedo of the background plane.', low=0.0, high=1.0),
    ParamSpec('background_distance', 1.5,
              'Depth of the background plane z = const facing the camera, which receives the '
              'grid and the cast shadows (0: no background, black) (m).', low=0.0, high=100.0),
    ParamSpec('gain', 240.0,
              'Grey level of a white surface under unit irradiance (grey/1).',
              low=1.0, high=1e4),
    ParamSpec('blur_sigma', 0.6, 'Gaussian optical blur of the camera (px).',
              low=0.0, high=10.0),
    ParamSpec('noise_sigma', 0.0, 'Gaussian image noise (then rounded to uint8) (grey).',
              low=0.0, high=100.0),
    ParamSpec('supersample', 1, 'Rays per pixel side (area-averaged).', low=1, high=4),
    # --- image pipeline ---
    ParamSpec('smooth_sigma', 0.7, 'Gaussian pre-smoothing before line extraction (px).',
              low=0.0, high=5.0),
    ParamSpec('line_kernel', 11, 'Black-hat kernel (wider than the widest dark line) (px).',
              low=3, high=51),
    ParamSpec('reference_kernel', 21,
              'Window of the local line-contrast reference (about two grid cells) (px).',
              low=3, high=201),
    ParamSpec('threshold_ratio', 0.3,
              'A pixel is a line pixel where its darkness exceeds this share of the local '
              'maximum darkness.', low=0.05, high=0.95),
    ParamSpec('min_contrast', 12.0,
              'Least line darkness (absolute floor of the local threshold; rejects unlit '
              'regions) (grey).', low=0.0, high=255.0),
    ParamSpec('prune', 2, 'Skeleton spurs shorter than this are removed (px).', low=0, high=20),
    ParamSpec('face_tolerance_px', 0.8,
              'Largest distance of a grid point from its face homography (segmentation: a '
              'crease bends the lattice) (px).', low=0.05, high=20.0),
    ParamSpec('background_depth', 0.0,
              'Depth of a known background plane z = const facing the camera (opt-in scene '
              'knowledge; 0: none, the background is then measured as a face). Grid points whose '
              'edges follow the lattice the calibrated projector casts on that plane (within '
              '15 % of a lattice step) are set aside before the sub-pixel and lattice '
              'steps; a face parallel to it within about 15 % of its depth goes with it (m).',
              low=0.0, high=100.0),
    ParamSpec('min_points', 12, 'Fewest grid points of a face.', low=4, high=100000),
    ParamSpec('min_lines', 3, 'Fewest rectified lines per family of a face.', low=2, high=1000),
    ParamSpec('samples_per_edge', 3,
              'Sub-pixel line-centre samples between adjacent grid points (0: grid points '
              'only).', low=0, high=20),
    ParamSpec('family_ratio', 3.0,
              'Least ratio of the residuals of the two family assignments of a face (below: '
              'ambiguous, the face is rejected).', low=1.0, high=1e6),
    # --- estimators ---
    ParamSpec('route', 'refine',
              'Orientation/depth estimator: vanishing points, direct line directions, full '
              'grid-model least squares, or that with a shared rotation of a known '
              'polyhedron.', choices=('vp', 'direct', 'refine', 'object')),
    ParamSpec('object_tolerance', 0.1,
              'Largest angle between a refined face normal and the polyhedron model for the '
              'object constraint (rad).', low=1e-4, high=1.0),
    # --- accuracy batch ---
    ParamSpec('distance_range', [0.95, 1.25], 'Range of the object centre depth (m).',
              length=2),
    ParamSpec('lateral_range', 0.05, '+- range of the object centre x and y (m).',
              low=0.0, high=1.0),
    ParamSpec('eligible_min_points', 12,
              'A true face is eligible with at least this many lit, visible grid points.',
              low=1, high=100000),
    ParamSpec('eligible_min_cos', 0.25,
              'A true face is eligible when the cosines of its viewing and lighting angles both '
              'exceed this.', low=0.0, high=1.0),
), cross_check=check_across)

#: ``{name: ParamSpec}`` of :data:`SETTINGS`.
ROWS = spec_table(SETTINGS)


def _core_value(spec, value):
    """Return the value as the core takes it (list rows: tuples of floats; ints widened)."""
    value = coerce_value(spec, value)
    return tuple(float(v) for v in value) if spec.is_list else value


def default_settings():
    """Return a fresh dict ``{name: default}`` of every setting.

    Returns
    -------
    dict
        One entry per row of :data:`SETTINGS` (list rows as tuples of floats).
    """
    return dict(_DEFAULTS)


#: The defaults as the core takes them, coerced once (values immutable: numbers, strings,
#: tuples); :func:`default_settings` hands out shallow copies.
_DEFAULTS = {s.name: _core_value(s, s.default) for s in SETTINGS}


def merge_settings(overrides=None):
    """Return the defaults updated with ``overrides``, each value checked.

    Parameters
    ----------
    overrides : dict, optional
        ``{name: value}``; names must be rows of :data:`SETTINGS`.

    Returns
    -------
    dict
        A complete settings dict (list rows as tuples of floats, integers given for a float
        row as floats).

    Raises
    ------
    IlcConfigError
        An unknown name, a value its row refuses (the message names it), or settings that do
        not agree (:func:`check_across`).
    """
    out = default_settings()
    for name, value in (overrides or {}).items():
        spec = ROWS.get(name)
        if spec is None:
            raise IlcConfigError(f'unknown tseng1991 setting {name!r}; known: {sorted(ROWS)}')
        if value is out[name]:
            continue          # the default object itself (an already merged dict passed on)
        reason = check_value(spec, coerce_value(spec, value))
        if reason:
            raise IlcConfigError(reason)
        out[name] = _core_value(spec, value)
    reason = check_across(out)
    if reason:
        raise IlcConfigError(reason)
    return out
