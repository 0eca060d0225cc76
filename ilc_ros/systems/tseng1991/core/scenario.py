"""The ROS scenario of the laser-grid system, ROS-free: poses, frames, figures, accuracy.

One *trial* of the trial protocol is one random pose of the object. The scene holds the pose
for ``t_f`` and the camera takes a frame at every sample ``k = 0..N`` (``N = t_f / dt``; the
protocol's trials have at least two samples, so the default ``t_f = dt`` gives two frames).
Frame ``k`` is the pose's noise-free render plus Gaussian grey-level noise of
``frame_noise[k % len(frame_noise)]`` (rounded, clipped to uint8), so every pose is seen under
every noise level of the schedule (default: clean, then 4 grey levels).

The same functions serve the scene node (:mod:`..nodes.scene`), the ``laser_grid`` node (the
per-frame figures it reports), the in-process batch run (:mod:`.batch`) and the analysis of a
bag (:mod:`ilc_ros.systems.tseng1991.analysis`), so all of them compute the same numbers:

* :func:`draw_scene`: the pose of trial ``i`` from its own random stream ``(seed, i)`` (so a run
  repeats whatever trials aborted), its render and its ground truth (:class:`TrueFace`: the
  eligible faces of :func:`.accuracy.eligible_faces`);
* :func:`frame_image`: the frame ``k`` of a pose;
* :func:`frame_figures` / :func:`trial_figures`: a measurement as numbers (the keys of the
  ``<laser_grid>/iteration`` report);
* :func:`match_frame`, :func:`accuracy_rows`, :func:`summarize_rows`: found faces against the
  ground truth, by geometry only (what a bag holds: poses, not pixel labels).

Matching rule (ours): a found face (centroid ``c``, unit normal ``n``, largest first) belongs to
the eligible true face whose plane is nearest to ``c``, among those whose plane passes within
``plane_gate`` (2 cm) of ``c`` and whose lit grid points' centroid lies within their radius plus
``radius_gate`` (1 cm) of ``c``; a true face claimed by a larger found face before makes this
one a duplicate. Found faces matching no eligible face (the background, faces with too few
lit points, faces straddling a crease) are counted as ``unmatched``. The core batch
(:func:`.accuracy.run_batch`) matches by the renderer's pixel labels instead; both agree on
clean images of the cube (a test checks it), not necessarily on every face.
"""

from dataclasses import dataclass

import numpy as np

from ilc_ros.core.errors import IlcError, IlcValueError
from ilc_ros.core.models.camera import PinholeCamera
from ilc_ros.systems.tseng1991.core.accuracy import draw_pose
from ilc_ros.systems.tseng1991.core.grid import GridNotFound
from ilc_ros.systems.tseng1991.core.pipeline import measure_report, ROUTES
from ilc_ros.systems.tseng1991.core.projector import GridProjector, ProjectorCalibration
from ilc_ros.systems.tseng1991.core.render import face_grid_points
from ilc_ros.systems.tseng1991.core.scene import shape_by_name
from ilc_ros.systems.tseng1991.core.settings import merge_settings

#: Settings rows the scene (renderer, projector, pose draw) uses; the rest are the estimator's.
SCENE_KEYS = ('pitch', 'line_width', 'projector_position', 'projector_target', 'projector_roll',
              'projector_phase', 'aperture', 'ambient', 'projector_power', 'albedo',
              'background_albedo', 'background_distance', 'gain', 'blur_sigma', 'supersample',
              'distance_range', 'lateral_range', 'eligible_min_points', 'eligible_min_cos')
#: Settings rows the laser_grid node uses (pipeline and estimators).
ESTIMATOR_KEYS = ('pitch', 'smooth_sigma', 'line_kernel', 'reference_kernel', 'threshold_ratio',
                  'min_contrast', 'prune', 'face_tolerance_px', 'min_points', 'min_lines',
                  'samples_per_edge', 'family_ratio', 'route', 'object_tolerance')
#: Per-face numbers of the figures, with their width (values per face).
FACE_FIELDS = (('frame', 1), ('normal', 3), ('centroid', 3), ('distance', 1), ('n_points', 1),
               ('residual_px', 1), ('object_face', 1))
PLANE_GATE = 0.02       # m
RADIUS_GATE = 0.01      # m


@dataclass(frozen=True)
class TrueFace:
    """Ground truth of one eligible face (camera frame).

    Attributes
    ----------
    face_id : int
        Index into the render's faces.
    normal : numpy.ndarray, shape (3,)
        Outward unit normal (towards the camera).
    distance : float
        ``h`` of the plane ``normal . X + h = 0`` (m).
    centroid : numpy.ndarray, shape (3,)
        Centroid of the face's lit, visible lattice points (m), on the plane.
    line_direction : numpy.ndarray, shape (3,)
        Unit direction of the family-0 grid lines on the face (``x_r x normal``).
    n_points : int
        Number of lit, visible lattice points.
    radius : float
        Largest distance of those points from the centroid (m).
    """

    face_id: int
    normal: np.ndarray
    distance: float
    centroid: np.ndarray
    line_direction: np.ndarray
    n_points: int
    radius: float

    def frame(self):
        """Rotation (3, 3) with z = normal and x = line direction; the centroid (3,)."""
        return face_frame(self.normal, self.line_direction), self.centroid.copy()


@dataclass
class PoseScene:
    """One trial's pose: the object, its noise-free render and its ground truth."""

    trial: int
    R: np.ndarray              # c_R_o (3, 3)
    p: np.ndarray              # c_p_o (3,) m
    result: object             # RenderResult (noise-free)
    truths: list               # TrueFace per eligible face, face id order


def face_frame(normal, line_direction):
    """Return the rotation whose z axis is ``normal`` and x axis the line direction (projected).

    Parameters
    ----------
    normal, line_direction : array_like, shape (3,)
        Unit normal; a direction not parallel to it.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        Columns x, y = z x x, z.
    """
    z = np.asarray(normal, dtype=float)
    x = np.asarray(line_direction, dtype=float)
    x = x - (x @ z) * z
    n = np.linalg.norm(x)
    if n < 1e-12:
        raise IlcValueError('line direction parallel to the normal')
    x = x / n
    return np.column_stack((x, np.cross(z, x), z))


def scene_settings(values):
    """Return the full core settings of the scene from its parameter values (checked).

    Image noise is per frame (:func:`frame_image`), so the renderer's ``noise_sigma`` is 0.
    """
    return merge_settings(dict({k: values[k] for k in SCENE_KEYS}, noise_sigma=0.0))


def estimator_settings(values):
    """Return the full core settings of the estimator from the laser_grid's parameter values.

    The renderer's rows keep their defaults, except ``line_width`` (not used by the
    estimators), which is set to a quarter of ``pitch`` so that any valid pitch passes the
    settings' check ``line_width < pitch``.
    """
    s = {k: values[k] for k in ESTIMATOR_KEYS}
    s['line_width'] = 0.25 * float(s['pitch'])
    return merge_settings(s)


def camera_of(values):
    """Return the scene's :class:`PinholeCamera` from its parameter values."""
    return PinholeCamera.from_lens(values['focal_mm'], values['pixel_um'],
                                   values['image_width'], values['image_height'])


def calibration_of(values):
    """Return the laser_grid's :class:`ProjectorCalibration` from its parameter values."""
    return ProjectorCalibration(np.asarray(values['projector_x_axis'], dtype=float),
                                np.asarray(values['projector_y_axis'], dtype=float),
                                float(values['pitch']))


def shape_of(name):
    """Return the polyhedron named ``name``, or None for ``'none'``."""
    return None if name == 'none' else shape_by_name(name)


def routes_of(values):
    """Return the routes the laser_grid measures: ``route`` first, then the others if asked."""
    main = values['route']
    if not values['all_routes']:
        return (main,)
    others = [r for r in ROUTES if r != main and (r != 'object' or values['shape'] != 'none')]
    return (main, *others)


def true_faces(result, objects, camera, projector, eligible):
    """Return a :class:`TrueFace` per eligible face id (sorted)."""
    out = []
    x_r = projector.sheet_normals[0]
    for fid in sorted(eligible):
        ft = result.faces[fid]
        _, _, X = face_grid_points(result, fid, objects, camera, projector)
        c = X.mean(axis=0)
        line = np.cross(x_r, ft.normal)
        line /= np.linalg.norm(line)
        out.append(TrueFace(int(fid), ft.normal.copy(), float(ft.distance), c, line,
                            int(len(X)), float(np.max(np.linalg.norm(X - c, axis=1)))))
    return out


def draw_scene(seed, trial, shape, camera, projector, settings):
    """Draw and render the pose of trial ``trial`` (1-based) from its stream ``(seed, trial)``.

    Parameters
    ----------
    seed, trial : int
        Seed of the run and the trial number.
    shape : Polyhedron
        The object.
    camera : PinholeCamera
        The camera.
    projector : GridProjector
        The projector (the scene's true one).
    settings : dict
        :func:`scene_settings`.

    Returns
    -------
    PoseScene

    Raises
    ------
    IlcValueError
        No pose with an eligible face in 60 draws.
    """
    rng = np.random.default_rng([int(seed), int(trial)])
    objects, result, eligible = draw_pose(rng, shape, camera, projector, settings)
    return PoseScene(int(trial), objects[0].R.copy(), objects[0].p.copy(), result,
                     true_faces(result, objects, camera, projector, eligible))


def noise_schedule(levels, n_frames):
    """Return the noise (grey levels) of each of ``n_frames`` frames: ``levels`` cycled."""
    levels = [float(v) for v in levels] or [0.0]
    return [levels[k % len(levels)] for k in range(int(n_frames))]


def frame_image(scene, sigma, seed, k):
    """Return frame ``k`` of a pose: its render plus noise of ``sigma`` grey levels (uint8).

    The noise comes from the stream ``(seed, trial, k)``; ``sigma = 0`` returns the render.
    """
    clean = scene.result.image
    if sigma <= 0:
        return clean
    rng = np.random.default_rng([int(seed), int(scene.trial), int(k)])
    noisy = clean.astype(np.float32) + rng.standard_normal(clean.shape, dtype=np.float32) \
        * np.float32(sigma)
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def projector_of(values):
    """Return the scene's :class:`GridProjector` from its parameter values."""
    return GridProjector.from_settings(scene_settings(values))


# ---------------------------------------------------------------------------------- figures

def measure_frame(image, camera, calibration, settings, shape, routes):
    """Measure one image by ``routes`` (the first is the published one), never raising.

    Parameters
    ----------
    image : numpy.ndarray, shape (H, W), uint8
        The frame.
    camera : PinholeCamera
        Its intrinsics.
    calibration : ProjectorCalibration
        The projector's axes and pitch.
    settings : dict
        :func:`estimator_settings`.
    shape : Polyhedron or None
        For the object route.
    routes : sequence of str
        Routes to compute.

    Returns
    -------
    report : MeasureReport or None
        None when nothing could be measured.
    failure : str or None
        Why no face of the first route was found (None: at least one was).
    """
    try:
        report = measure_report(image, camera, calibration, settings, shape, routes)
    except GridNotFound as exc:
        return None, str(exc)
    except IlcError as exc:
        return None, f'cannot measure the image: {exc}'
    except (ValueError, ArithmeticError) as exc:      # an image far outside the model
        return None, f'cannot measure the image ({type(exc).__name__}): {exc}'
    if not report.faces[routes[0]]:
        return report, (f'no face survived the {routes[0]} estimator: '
                        + '; '.join(report.rejected[-3:]))
    return report, None


def frame_figures(report, routes):
    """Per-route faces of one measured frame as plain numbers.

    Parameters
    ----------
    report : MeasureReport or None
        :func:`.pipeline.measure_report`'s result, or None when nothing was found.
    routes : sequence of str
        Routes to take from it (the first is the published one).

    Returns
    -------
    dict
        ``grid_points`` and, per route, a list of per-face dicts with the keys of
        :data:`FACE_FIELDS` (``frame`` left 0; :func:`trial_figures` sets it).
    """
    out = {'grid_points': 0 if report is None else int(len(report.grid.junctions)),
           'faces': {r: [] for r in routes}}
    if report is None:
        return out
    for r in routes:
        for f in report.faces.get(r, []):
            out['faces'][r].append({
                'normal': [float(v) for v in f.normal],
                'centroid': [float(v) for v in f.centroid],
                'distance': float(f.distance), 'n_points': int(f.n_points),
                'residual_px': float(f.residual_px), 'object_face': int(f.object_face)})
    return out


def trial_figures(frames, noise, routes):
    """Flatten the frames of one pose into the figures of its ``<laser_grid>/iteration`` report.

    Parameters
    ----------
    frames : list of dict
        :func:`frame_figures` per frame, in frame order.
    noise : sequence of float
        Noise of each frame (grey levels).
    routes : sequence of str
        The routes (first: the published one).

    Returns
    -------
    dict
        ``frames``, ``noise_sigma`` (per frame), ``n_faces`` (per frame, the published route),
        ``grid_points`` (per frame), ``route``, ``routes`` and per route ``<route>_<field>``
        flat lists (faces of all frames, frame-major; ``normal`` and ``centroid`` 3 values per
        face).
    """
    out = {'frames': len(frames), 'noise_sigma': [float(v) for v in noise],
           'n_faces': [len(f['faces'].get(routes[0], [])) for f in frames],
           'grid_points': [f['grid_points'] for f in frames], 'route': routes[0],
           'routes': list(routes)}
    for r in routes:
        cols = {name: [] for name, _ in FACE_FIELDS}
        for k, fr in enumerate(frames):
            for face in fr['faces'].get(r, []):
                for name, width in FACE_FIELDS:
                    value = k if name == 'frame' else face[name]
                    cols[name].extend(value if width > 1 else [value])
        for name, _ in FACE_FIELDS:
            out[f'{r}_{name}'] = cols[name]
    return out


def faces_of_figures(figures, route, frame):
    """Return ``[(normal (3,), centroid (3,))]`` of one route and frame from trial figures."""
    fr = np.asarray(figures.get(f'{route}_frame') or [], dtype=int)
    if not len(fr):
        return []
    N = np.asarray(figures[f'{route}_normal'], dtype=float).reshape(-1, 3)
    C = np.asarray(figures[f'{route}_centroid'], dtype=float).reshape(-1, 3)
    return [(N[i], C[i]) for i in np.flatnonzero(fr == frame)]


# ---------------------------------------------------------------------------------- accuracy

def match_frame(found, truths, plane_gate=PLANE_GATE, radius_gate=RADIUS_GATE):
    """Match found faces to the true faces of one frame (module docstring's rule).

    Parameters
    ----------
    found : sequence of (normal (3,), centroid (3,))
        Found faces, largest first.
    truths : sequence of TrueFace-like
        With ``normal``, ``distance``, ``centroid``, ``radius``.
    plane_gate, radius_gate : float
        Gates (m).

    Returns
    -------
    matched : list of int
        Per true face, the index of its found face, or -1.
    unmatched : int
        Found faces that match no true face (or a true face already matched).
    """
    matched = [-1] * len(truths)
    unmatched = 0
    for i, (n_f, c_f) in enumerate(found):
        c_f = np.asarray(c_f, dtype=float)
        best, best_d = None, np.inf
        for t, tf in enumerate(truths):
            d = abs(float(np.asarray(tf.normal) @ c_f + tf.distance))
            near = np.linalg.norm(c_f - np.asarray(tf.centroid)) <= tf.radius + radius_gate
            if d <= plane_gate and near and d < best_d:
                best, best_d = t, d
        if best is None or matched[best] >= 0:
            unmatched += 1
        else:
            matched[best] = i
    return matched, unmatched


def plane_errors(normal, centroid, truth):
    """Errors of a found plane (normal, centroid on it) against a true face (absolute values).

    Returns
    -------
    dict
        ``normal_deg``, ``distance_mm``, ``distance_pct`` (of the true distance) and
        ``depth_mm`` (depth error at the centroid), as :func:`.accuracy.face_errors`.
    """
    n = np.asarray(normal, dtype=float)
    c = np.asarray(centroid, dtype=float)
    n_t = np.asarray(truth.normal, dtype=float)
    h = -float(n @ c)
    ang = float(np.degrees(np.arccos(np.clip(n @ n_t, -1.0, 1.0))))
    ray = c / c[2]
    z_true = truth.distance / -(n_t @ ray)
    return {'normal_deg': ang, 'distance_mm': abs(h - truth.distance) * 1e3,
            'distance_pct': abs(h - truth.distance) / truth.distance * 100.0,
            'depth_mm': abs(c[2] - z_true) * 1e3}


def accuracy_rows(frames):
    """Rows of errors: one per (frame, route, true face).

    Parameters
    ----------
    frames : iterable of dict
        Per measured frame: ``pose`` (trial number), ``frame`` (k), ``noise_sigma``,
        ``truths`` (TrueFace-like list) and ``found`` (``{route: [(normal, centroid)]}``).

    Returns
    -------
    rows : list of dict
        ``pose``, ``frame``, ``noise_sigma``, ``route``, ``face`` (index of the truth),
        ``true_points``, ``found`` (0/1) and, when found, the errors of :func:`plane_errors`.
    extra : list of dict
        Per (frame, route): ``pose``, ``frame``, ``noise_sigma``, ``route``, ``unmatched``.
    """
    rows, extra = [], []
    for fr in frames:
        for route, found in fr['found'].items():
            matched, unmatched = match_frame(found, fr['truths'])
            extra.append({'pose': fr['pose'], 'frame': fr['frame'],
                          'noise_sigma': fr['noise_sigma'], 'route': route,
                          'unmatched': unmatched})
            for t, (tf, i) in enumerate(zip(fr['truths'], matched)):
                row = {'pose': fr['pose'], 'frame': fr['frame'],
                       'noise_sigma': fr['noise_sigma'], 'route': route, 'face': t,
                       'true_points': int(tf.n_points), 'found': int(i >= 0)}
                if i >= 0:
                    row.update(plane_errors(found[i][0], found[i][1], tf))
                rows.append(row)
    return rows, extra


def summarize_rows(rows, extra):
    """Median and 95th percentile of each error per (noise, route) and the share found.

    Returns
    -------
    dict
        ``{noise_sigma: {route: {'n_eligible', 'found_share', 'unmatched',
        'normal_deg_median', 'normal_deg_p95', 'distance_pct_median', 'distance_pct_p95',
        'depth_mm_median', 'depth_mm_p95', 'distance_mm_median', 'distance_mm_p95'}}}``
        (NaN where nothing was found).
    """
    out = {}
    for sigma in sorted({r['noise_sigma'] for r in rows} | {e['noise_sigma'] for e in extra}):
        out[sigma] = {}
        routes = dict.fromkeys(e['route'] for e in extra if e['noise_sigma'] == sigma)
        for route in routes:
            sel = [r for r in rows if r['noise_sigma'] == sigma and r['route'] == route]
            found = [r for r in sel if r['found']]
            ent = {'n_eligible': len(sel), 'found_share': len(found) / max(len(sel), 1),
                   'unmatched': sum(e['unmatched'] for e in extra
                                    if e['noise_sigma'] == sigma and e['route'] == route)}
            for key in ('normal_deg', 'distance_pct', 'depth_mm', 'distance_mm'):
                vals = np.array([r[key] for r in found])
                ent[f'{key}_median'] = float(np.median(vals)) if len(vals) else float('nan')
                ent[f'{key}_p95'] = float(np.percentile(vals, 95)) if len(vals) else float('nan')
            out[sigma][route] = ent
    return out


def format_rows_summary(summary):
    """Return the accuracy table of :func:`summarize_rows` as text."""
    lines = [f'{"noise":>6} {"route":<7} {"faces":>5} {"found":>7} {"normal deg":>17} '
             f'{"distance %":>17} {"depth mm":>17} {"unmatched":>9}',
             f'{"grey":>6} {"":<7} {"":>5} {"":>7} {"median":>8} {"p95":>8} {"median":>8} '
             f'{"p95":>8} {"median":>8} {"p95":>8}']
    for sigma, per in summary.items():
        for route, e in per.items():
            lines.append(f'{sigma:6.2f} {route:<7} {e["n_eligible"]:5d} '
                         f'{e["found_share"] * 100:6.1f}% '
                         f'{e["normal_deg_median"]:8.3f} {e["normal_deg_p95"]:8.3f} '
                         f'{e["distance_pct_median"]:8.3f} {e["distance_pct_p95"]:8.3f} '
                         f'{e["depth_mm_median"]:8.3f} {e["depth_mm_p95"]:8.3f} '
                         f'{e["unmatched"]:9d}')
    return '\n'.join(lines)


def truth_values(truths):
    """Return the ground truth of a pose as plain numbers (for the trial status and the batch)."""
    return {'truth_face_id': [t.face_id for t in truths],
            'truth_normal': [float(v) for t in truths for v in t.normal],
            'truth_distance': [t.distance for t in truths],
            'truth_centroid': [float(v) for t in truths for v in t.centroid],
            'truth_points': [t.n_points for t in truths],
            'truth_radius': [t.radius for t in truths]}


def truths_from_values(values):
    """Inverse of :func:`truth_values` (TrueFace list; line direction unknown: zeros)."""
    n = len(values.get('truth_distance') or [])
    N = np.asarray(values.get('truth_normal') or [], dtype=float).reshape(n, 3)
    C = np.asarray(values.get('truth_centroid') or [], dtype=float).reshape(n, 3)
    return [TrueFace(int(values['truth_face_id'][i]), N[i], float(values['truth_distance'][i]),
                     C[i], np.zeros(3), int(values['truth_points'][i]),
                     float(values['truth_radius'][i])) for i in range(n)]
