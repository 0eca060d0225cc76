"""Default settings of the laser-grid system, with units, ranges and descriptions.

:data:`SETTINGS` is the single table every other module reads its defaults from, and the one a
ROS parameter table can be generated from (one row per name: ``default``, ``unit``,
``description`` and, where they apply, ``low``/``high`` bounds or ``choices``). Only the
camera model (``a = q x / z``) and the projector's structure (two orthogonal families of
parallel sheets of pitch ``d``) are the paper's; the numbers are ours, chosen for the visual
servoing's scene of :mod:`ilc_ros.systems.jiang2002.core.batch` (16 mm lens, 10 um pixels,
640x480, the cube about 1.1 m away) and explained in the descriptions.
"""

import math

from ilc_ros.core.errors import IlcConfigError


def _row(default, unit, description, **limits):
    """One table row: default, unit, description, optional low/high (inclusive) or choices."""
    return {'default': default, 'unit': unit, 'description': description, **limits}


SETTINGS = {
    # --- projector (collimated beam through a grid plate) ---
    'pitch': _row(default=0.008, unit='m', low=1e-4, high=1.0,
                  description='grid pitch d on the plate (spacing of parallel light sheets)'),
    'line_width': _row(default=0.002, unit='m', low=1e-5, high=0.5,
                       description='width of the opaque lines on the plate (dark sheets)'),
    'projector_position': _row(default=(0.22, -0.18, 0.0), unit='m',
                               description='plate centre in the camera frame; the baseline '
                               'is diagonal to both sheet families so that neither family '
                               'contains it (a family containing the baseline carries no '
                               'depth or direct-route information)'),
    'projector_target': _row(default=(0.0, 0.0, 1.1), unit='m',
                             description='point the beam axis z_r passes through (converging '
                             'set-up)'),
    'projector_roll': _row(default=0.0, unit='rad', low=-math.pi, high=math.pi,
                           description='rotation of the plate about z_r from the orientation '
                           'whose x_r is closest to the camera x axis'),
    'projector_phase': _row(default=(0.0013, 0.0041), unit='m',
                            description='offsets of the line pattern on the plate along x_r, '
                            'y_r (unknown to the estimators)'),
    'aperture': _row(default=0.16, unit='m', low=1e-3, high=10.0,
                     description='half width of the square collimated beam'),
    # --- renderer ---
    'ambient': _row(default=0.22, unit='1', low=0.0, high=1.0,
                    description='room light irradiance (Lambertian, from the camera side)'),
    'projector_power': _row(default=0.78, unit='1', low=0.0, high=10.0,
                            description='projector irradiance on a surface facing the beam'),
    'albedo': _row(default=0.9, unit='1', low=0.0, high=1.0,
                   description='albedo of the objects'),
    'background_albedo': _row(default=0.6, unit='1', low=0.0, high=1.0,
                              description='albedo of the background plane'),
    'background_distance': _row(default=1.5, unit='m', low=0.0, high=100.0,
                                description='depth of the background plane z = const facing '
                                'the camera, which receives the grid and the cast shadows '
                                '(0: no background, black)'),
    'gain': _row(default=240.0, unit='grey/1', low=1.0, high=1e4,
                 description='grey level of a white surface under unit irradiance'),
    'blur_sigma': _row(default=0.6, unit='px', low=0.0, high=10.0,
                       description='Gaussian optical blur of the camera'),
    'noise_sigma': _row(default=0.0, unit='grey', low=0.0, high=100.0,
                        description='Gaussian image noise (then rounded to uint8)'),
    'supersample': _row(default=1, unit='1', low=1, high=4,
                        description='rays per pixel side (area-averaged)'),
    # --- image pipeline ---
    'smooth_sigma': _row(default=0.7, unit='px', low=0.0, high=5.0,
                         description='Gaussian pre-smoothing before line extraction'),
    'line_kernel': _row(default=11, unit='px', low=3, high=51,
                        description='black-hat kernel (wider than the widest dark line)'),
    'reference_kernel': _row(default=21, unit='px', low=3, high=201,
                             description='window of the local line-contrast reference '
                             '(about two grid cells)'),
    'threshold_ratio': _row(default=0.3, unit='1', low=0.05, high=0.95,
                            description='a pixel is a line pixel where its darkness exceeds '
                            'this share of the local maximum darkness'),
    'min_contrast': _row(default=12.0, unit='grey', low=0.0, high=255.0,
                         description='least line darkness (absolute floor of the local '
                         'threshold; rejects unlit regions)'),
    'prune': _row(default=2, unit='px', low=0, high=20,
                  description='skeleton spurs shorter than this are removed'),
    'face_tolerance_px': _row(default=0.8, unit='px', low=0.05, high=20.0,
                              description='largest distance of a grid point from its face '
                              'homography (segmentation: a crease bends the lattice)'),
    'min_points': _row(default=12, unit='1', low=4, high=100000,
                       description='fewest grid points of a face'),
    'min_lines': _row(default=3, unit='1', low=2, high=1000,
                      description='fewest rectified lines per family of a face'),
    'samples_per_edge': _row(default=3, unit='1', low=0, high=20,
                             description='sub-pixel line-centre samples between adjacent grid '
                             'points (0: grid points only)'),
    'family_ratio': _row(default=3.0, unit='1', low=1.0, high=1e6,
                         description='least ratio of the residuals of the two family '
                         'assignments of a face (below: ambiguous, the face is rejected)'),
    # --- estimators ---
    'route': _row(default='refine', unit='', choices=('vp', 'direct', 'refine', 'object'),
                  description='orientation/depth estimator: vanishing points, direct line '
                  'directions, full grid-model least squares, or that with a shared '
                  'rotation of a known polyhedron'),
    'object_tolerance': _row(default=0.1, unit='rad', low=1e-4, high=1.0,
                             description='largest angle between a refined face normal and the '
                             'polyhedron model for the object constraint'),
    # --- accuracy batch ---
    'distance_range': _row(default=(0.95, 1.25), unit='m',
                           description='range of the object centre depth'),
    'lateral_range': _row(default=0.05, unit='m', low=0.0, high=1.0,
                          description='+- range of the object centre x and y'),
    'eligible_min_points': _row(default=12, unit='1', low=1, high=100000,
                                description='a true face is eligible with at least this many '
                                'lit, visible grid points'),
    'eligible_min_cos': _row(default=0.25, unit='1', low=0.0, high=1.0,
                             description='a true face is eligible when the cosines of its '
                             'viewing and lighting angles both exceed this'),
}


def default_settings():
    """Return a fresh dict ``{name: default}`` of every setting.

    Returns
    -------
    dict
        One entry per row of :data:`SETTINGS`.
    """
    return {name: row['default'] for name, row in SETTINGS.items()}


def _check(name, value):
    row = SETTINGS[name]
    default = row['default']
    if isinstance(default, tuple):
        try:
            vals = tuple(float(v) for v in value)
        except (TypeError, ValueError):
            raise IlcConfigError(f'{name} must be a sequence of {len(default)} numbers; '
                                 f'got {value!r}') from None
        if len(vals) != len(default) or not all(math.isfinite(v) for v in vals):
            raise IlcConfigError(f'{name} must be {len(default)} finite numbers; got {value!r}')
        return vals
    if 'choices' in row:
        if value not in row['choices']:
            raise IlcConfigError(f'{name} must be one of {list(row["choices"])}; got {value!r}')
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise IlcConfigError(f'{name} must be a number; got {value!r}')
    if isinstance(default, int) and int(value) != value:
        raise IlcConfigError(f'{name} must be an integer; got {value!r}')
    if not math.isfinite(value):
        raise IlcConfigError(f'{name} must be finite; got {value!r}')
    if 'low' in row and value < row['low']:
        raise IlcConfigError(f'{name} must be >= {row["low"]} {row["unit"]}; got {value!r}')
    if 'high' in row and value > row['high']:
        raise IlcConfigError(f'{name} must be <= {row["high"]} {row["unit"]}; got {value!r}')
    return type(default)(value)


def merge_settings(overrides=None):
    """Return the defaults updated with ``overrides``, each value checked.

    Parameters
    ----------
    overrides : dict, optional
        ``{name: value}``; names must be rows of :data:`SETTINGS`.

    Returns
    -------
    dict
        A complete settings dict.

    Raises
    ------
    IlcConfigError
        An unknown name, or a value of the wrong type or out of range (the message names it).
    """
    out = default_settings()
    for name, value in (overrides or {}).items():
        if name not in SETTINGS:
            raise IlcConfigError(f'unknown tseng1991 setting {name!r}; known: '
                                 f'{sorted(SETTINGS)}')
        out[name] = _check(name, value)
    if out['line_width'] >= out['pitch']:
        raise IlcConfigError(f'line_width ({out["line_width"]} m) must be smaller than the '
                             f'pitch ({out["pitch"]} m)')
    if out['line_kernel'] % 2 == 0 or out['reference_kernel'] % 2 == 0:
        raise IlcConfigError(f'line_kernel and reference_kernel must be odd; got '
                             f'{out["line_kernel"]}, {out["reference_kernel"]}')
    lo, hi = out['distance_range']
    if not 0 < lo <= hi:
        raise IlcConfigError(f'distance_range must satisfy 0 < low <= high; got '
                             f'{out["distance_range"]}')
    return out
