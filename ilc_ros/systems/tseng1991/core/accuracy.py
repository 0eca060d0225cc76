"""Accuracy against ground truth: random poses, each route, clean and noisy (all ours).

:func:`run_batch` draws random poses of a shape (uniform rotation; centre at depth
``distance_range``, lateral ``+-lateral_range``), renders each (:mod:`.render`, background plane
with the cast shadow), runs the pipeline and every route, and compares each found face with
the renderer's ground truth. Conditions (:data:`CONDITIONS`): ``clean`` (optical blur 0.6 px,
no noise), ``image_noise`` (Gaussian grey-level noise and more blur, re-rendered), and
``grid_noise_<s>``: Gaussian noise of ``s`` px added to the clean image's grid points, the
estimators then using grid points only (no line samples).

A true face of the object is *eligible* when it faces both the camera and the projector with
cosines above ``eligible_min_cos`` and carries at least ``eligible_min_points`` lit, visible
grid points. A found face is matched to the true face that at least 80 % of its grid points
fall on (the renderer's face-id image); faces of the background are not counted, faces that
straddle two true faces count as ``mixed``. Errors: the angle between normals (deg), the plane
distance error (m and % of the true distance ``h``), and the depth error at the face's grid
centroid (mm; the error a point prior would see). Everything returned is numbers.
"""

import time

import numpy as np

from ilc_ros.core.errors import IlcValueError
from ilc_ros.core.models.camera import PinholeCamera
from ilc_ros.core.scenes.cube import render_cube, teacher_pose, TRUE_POINTS
from ilc_ros.systems.tseng1991.core.calibration import calibrate_known_plane, calibrate_parallel
from ilc_ros.systems.tseng1991.core.grid import extract_grid, GridNotFound, perturb
from ilc_ros.systems.tseng1991.core.pipeline import estimate_faces, measure, ROUTES
from ilc_ros.systems.tseng1991.core.prior import feature_point_prior, paper_prior
from ilc_ros.systems.tseng1991.core.projector import GridProjector
from ilc_ros.systems.tseng1991.core.render import face_grid_points, render
from ilc_ros.systems.tseng1991.core.scene import box, random_pose, shape_by_name, vs_cube
from ilc_ros.systems.tseng1991.core.settings import merge_settings

CONDITIONS = {
    'clean': ({}, 0.0),
    'image_noise': ({'noise_sigma': 4.0, 'blur_sigma': 1.0}, 0.0),
    'grid_noise_0.5': ({}, 0.5),
    'grid_noise_1': ({}, 1.0),
    'grid_noise_2': ({}, 2.0),
}
SHAPES = ('vs_cube', 'truncated_pyramid')
_RENDER_KEYS = ('ambient', 'projector_power', 'albedo', 'background_albedo',
                'background_distance', 'gain', 'blur_sigma', 'noise_sigma', 'supersample')


def eligible_faces(result, objects, camera, projector, settings):
    """Ground truth: ``{face id: number of lit, visible grid points}`` of the eligible faces."""
    s = merge_settings(settings)
    out = {}
    for fid, ft in enumerate(result.faces):
        if ft.object_index < 0 or not (ft.facing_camera and ft.facing_projector):
            continue
        centre = ft.polygon.mean(axis=0)
        cos_v = -ft.normal @ centre / np.linalg.norm(centre)
        cos_l = -ft.normal @ projector.direction
        if min(cos_v, cos_l) < s['eligible_min_cos']:
            continue
        labels, _, _ = face_grid_points(result, fid, objects, camera, projector)
        if len(labels) >= s['eligible_min_points']:
            out[fid] = len(labels)
    return out


def _match(est, result, min_share=0.8):
    px = np.round(est.pixels).astype(int)
    H, W = result.face_id.shape
    px[:, 0] = np.clip(px[:, 0], 0, W - 1)
    px[:, 1] = np.clip(px[:, 1], 0, H - 1)
    ids = result.face_id[px[:, 1], px[:, 0]]
    vals, cnt = np.unique(ids, return_counts=True)
    best = int(np.argmax(cnt))
    if cnt[best] < min_share * len(ids):
        return 'mixed'
    return int(vals[best])


def face_errors(est, truth):
    """Errors of one face estimate against its true plane.

    Parameters
    ----------
    est : FaceEstimate
        The estimate.
    truth : FaceTruth
        The renderer's ground truth of the face.

    Returns
    -------
    dict
        ``normal_deg``, ``distance_mm``, ``distance_pct`` (of the true ``h``), ``depth_mm``
        (depth error at the grid centroid) -- absolute values.
    """
    ang = float(np.degrees(np.arccos(np.clip(est.normal @ truth.normal, -1.0, 1.0))))
    c = est.centroid
    ray = c / c[2]
    z_true = truth.distance / -(truth.normal @ ray)
    return {'normal_deg': ang, 'distance_mm': abs(est.distance - truth.distance) * 1e3,
            'distance_pct': abs(est.distance - truth.distance) / truth.distance * 100.0,
            'depth_mm': abs(c[2] - z_true) * 1e3}


def draw_pose(rng, shape, camera, projector, s, tries=60):
    """Draw random poses until one shows an eligible face; render it.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the poses (:func:`.scene.random_pose`).
    shape : Polyhedron
        The object.
    camera : PinholeCamera
        The camera (every vertex must project inside the image, 2 px margin).
    projector : GridProjector
        The projector.
    s : dict
        Settings (:mod:`.settings`: ranges, renderer, eligibility).
    tries : int
        Draws before giving up.

    Returns
    -------
    objects : list of PosedObject
        The one posed object.
    result : RenderResult
        Its noise-free render.
    eligible : dict
        ``{face id: lit, visible grid points}`` (:func:`eligible_faces`), not empty.

    Raises
    ------
    IlcValueError
        No pose with an eligible face in ``tries`` draws.
    """
    for _ in range(tries):
        R, p = random_pose(rng, shape, s['distance_range'], s['lateral_range'])
        obj = shape.posed(R, p)
        if np.any(obj.vertices[:, 2] < 0.2):
            continue
        if not np.all(camera.in_image(camera.project(obj.vertices), 2.0)):
            continue
        res = render([obj], camera, projector, {k: s[k] for k in _RENDER_KEYS})
        elig = eligible_faces(res, [obj], camera, projector, s)
        if elig:
            return [obj], res, elig
    raise IlcValueError(f'no pose with an eligible face in {tries} draws')


def run_batch(settings=None, n_poses=20, seed=0, shape='vs_cube', conditions=None,
              routes=ROUTES, camera=None):
    """Render random poses, measure them by every route, return per-face errors (numbers).

    Parameters
    ----------
    settings : dict, optional
        :mod:`.settings` (projector, renderer, pipeline, batch ranges).
    n_poses : int
        Number of random poses (>= 1).
    seed : int
        Seed of everything random (poses, image noise, grid-point noise).
    shape : str
        ``vs_cube`` or ``truncated_pyramid``.
    conditions : dict, optional
        Name -> (renderer overrides, grid-point noise px); default :data:`CONDITIONS`.
    routes : sequence of str
        Routes to evaluate.
    camera : PinholeCamera, optional
        Default: the visual servoing's 16 mm, 10 um, 640x480 camera.

    Returns
    -------
    dict
        ``rows``: one dict per (pose, condition, route, eligible face) with keys ``pose``,
        ``condition``, ``route``, ``face``, ``true_points``, ``found`` (0/1) and, when found,
        ``normal_deg``, ``distance_mm``, ``distance_pct``, ``depth_mm``, ``n_points``;
        ``extra``: per (pose, condition, route) counts of ``mixed`` and non-eligible object
        faces found; ``times``: per (pose, condition) ``grid_ms`` and ``refine_ms``
        (pipeline + refine route of one face set), ``shape``, ``n_poses``, ``seed``.
    """
    if int(n_poses) < 1:
        raise IlcValueError(f'n_poses must be >= 1; got {n_poses}')
    s = merge_settings(settings)
    conditions = CONDITIONS if conditions is None else conditions
    camera = PinholeCamera.from_lens() if camera is None else camera
    projector = GridProjector.from_settings(s)
    cal = projector.calibration()
    poly = shape_by_name(shape)
    rng = np.random.default_rng(seed)
    rows, extra, times = [], [], []
    for pose in range(int(n_poses)):
        objects, clean, elig = draw_pose(rng, poly, camera, projector, s)
        clean_grid = None
        for cname, (overrides, grid_sigma) in conditions.items():
            if overrides:
                rs = {k: s[k] for k in _RENDER_KEYS}
                rs.update(overrides)
                res = render(objects, camera, projector, rs, rng=rng)
            else:
                res = clean
            t0 = time.perf_counter()
            try:
                if overrides or clean_grid is None:
                    grid = extract_grid(res.image, camera, s, cal)
                    if not overrides:
                        clean_grid = grid
                else:
                    grid = clean_grid
                faces = grid.faces
            except GridNotFound:
                faces = []
            t1 = time.perf_counter()
            if grid_sigma > 0:
                faces = [perturb(f, grid_sigma, rng, camera) for f in faces]
            if faces:
                t2 = time.perf_counter()
                estimate_faces(faces, camera, cal, s, ('refine',), use_samples=grid_sigma == 0)
                t3 = time.perf_counter()
                per, _ = estimate_faces(faces, camera, cal, s, routes, poly,
                                        use_samples=grid_sigma == 0)
            else:
                t2 = t3 = t1
                per = {r: [] for r in routes}
            times.append({'pose': pose, 'condition': cname, 'grid_ms': (t1 - t0) * 1e3,
                          'refine_ms': (t3 - t2) * 1e3})
            for route in routes:
                best = {}
                n_mixed = n_other = 0
                for est in per[route]:
                    if est is None:
                        continue
                    m = _match(est, res)
                    if m == 'mixed':
                        n_mixed += 1
                    elif m in elig:
                        if m not in best or est.n_points > best[m].n_points:
                            best[m] = est
                    elif m >= 0 and res.faces[m].object_index >= 0:
                        n_other += 1
                extra.append({'pose': pose, 'condition': cname, 'route': route,
                              'mixed': n_mixed, 'other_object_faces': n_other})
                for fid, n_true in elig.items():
                    row = {'pose': pose, 'condition': cname, 'route': route, 'face': fid,
                           'true_points': n_true, 'found': int(fid in best)}
                    if fid in best:
                        row.update(face_errors(best[fid], res.faces[fid]))
                        row['n_points'] = best[fid].n_points
                    rows.append(row)
    return {'rows': rows, 'extra': extra, 'times': times, 'shape': shape,
            'n_poses': int(n_poses), 'seed': int(seed)}


def summarize(batch):
    """Median and 95th percentile of each error per (condition, route), share of faces found.

    Parameters
    ----------
    batch : dict
        From :func:`run_batch`.

    Returns
    -------
    dict
        ``{condition: {route: {'n_eligible', 'found_share', 'mixed', 'normal_deg_median',
        'normal_deg_p95', 'distance_pct_median', 'distance_pct_p95', 'depth_mm_median',
        'depth_mm_p95'}}}`` plus ``'times'``: ``{condition: {'grid_ms_median',
        'refine_ms_median'}}``.
    """
    out = {}
    rows = batch['rows']
    conds = list(dict.fromkeys(r['condition'] for r in rows))
    for c in conds:
        out[c] = {}
        for route in dict.fromkeys(r['route'] for r in rows if r['condition'] == c):
            sel = [r for r in rows if r['condition'] == c and r['route'] == route]
            found = [r for r in sel if r['found']]
            ent = {'n_eligible': len(sel), 'found_share': len(found) / max(len(sel), 1),
                   'mixed': sum(e['mixed'] for e in batch['extra']
                                if e['condition'] == c and e['route'] == route)}
            for key in ('normal_deg', 'distance_pct', 'depth_mm', 'distance_mm'):
                vals = np.array([r[key] for r in found])
                ent[f'{key}_median'] = float(np.median(vals)) if len(vals) else float('nan')
                ent[f'{key}_p95'] = float(np.percentile(vals, 95)) if len(vals) else float('nan')
            out[c][route] = ent
    out['times'] = {}
    for c in conds:
        t = [x for x in batch['times'] if x['condition'] == c]
        out['times'][c] = {'grid_ms_median': float(np.median([x['grid_ms'] for x in t])),
                           'refine_ms_median': float(np.median([x['refine_ms'] for x in t]))}
    return out


def format_summary(summary, title=''):
    """Return a plain-text table of :func:`summarize`'s output."""
    lines = [title] if title else []
    head = (f'{"condition":<15} {"route":<7} {"found":>7} {"normal deg":>17} '
            f'{"distance %":>17} {"depth mm":>17} {"mixed":>5}')
    lines += [head, f'{"":<15} {"":<7} {"":>7} {"median":>8} {"p95":>8} {"median":>8} '
              f'{"p95":>8} {"median":>8} {"p95":>8}']
    for c, per in summary.items():
        if c == 'times':
            continue
        for route, e in per.items():
            lines.append(f'{c:<15} {route:<7} {e["found_share"] * 100:6.1f}% '
                         f'{e["normal_deg_median"]:8.3f} {e["normal_deg_p95"]:8.3f} '
                         f'{e["distance_pct_median"]:8.3f} {e["distance_pct_p95"]:8.3f} '
                         f'{e["depth_mm_median"]:8.3f} {e["depth_mm_p95"]:8.3f} {e["mixed"]:5d}')
    for c, t in summary.get('times', {}).items():
        lines.append(f'time {c:<15} grid {t["grid_ms_median"]:6.1f} ms, refine '
                     f'{t["refine_ms_median"]:6.1f} ms (median per image)')
    return '\n'.join(lines)


def calibration_plane(projector, normal, distance=1.1, size=0.3):
    """Return a thin square slab whose front face is a calibration plane on the beam axis.

    Parameters
    ----------
    projector : GridProjector
        The projector (its axis sets where the plane is).
    normal : array_like, shape (3,)
        The plane's normal towards the camera.
    distance : float
        Distance from the plate along the beam axis (m).
    size : float
        Side (m).

    Returns
    -------
    PosedObject
    """
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    e1 = np.cross(n, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    R = np.column_stack((e1, np.cross(n, e1), n))
    point = projector.origin + distance * projector.direction
    return box((size, size, 0.01)).posed(R, point - 0.005 * n)


def calibration_accuracy(n_trials=20, seed=0, grid_sigma=0.5, settings=None, tilt_deg=0.0,
                         normal_error_deg=0.0, camera=None):
    """Axis errors of both calibrations over random projector set-ups (numbers).

    Each trial perturbs the projector's orientation randomly (5 degrees), renders a plane
    parallel to the plate (tilted by ``tilt_deg``, i.e. a mounting error) and a plane of
    generic orientation (30 degrees off the plate), adds ``grid_sigma`` px of noise to the
    extracted grid points, and calibrates: parallel plane by :func:`calibrate_parallel`,
    generic plane by :func:`calibrate_known_plane` given its normal (with an error of
    ``normal_error_deg``) and the unperturbed axes as prior.

    Returns
    -------
    dict
        ``parallel_deg`` and ``generic_deg``: arrays (n_trials,) of the largest axis error
        (deg) per trial, and their medians.
    """
    s = merge_settings(settings)
    camera = PinholeCamera.from_lens() if camera is None else camera
    rng = np.random.default_rng(seed)
    nominal = GridProjector.from_settings(s)
    par, gen = [], []
    import pinocchio as pin
    for _ in range(int(n_trials)):
        w = rng.normal(size=3)
        R = pin.exp3(np.radians(5.0) * w / np.linalg.norm(w)) @ nominal.R
        proj = GridProjector(R, nominal.origin, nominal.pitch, nominal.line_width,
                             rng.uniform(0, nominal.pitch, 2), nominal.aperture)
        bg = {'background_distance': 0.0}
        tilt = rng.normal(size=3)
        tilt -= (tilt @ R[:, 2]) * R[:, 2]
        n_par = pin.exp3(np.radians(tilt_deg) * tilt / np.linalg.norm(tilt)) @ (-R[:, 2])
        g = extract_grid(render([calibration_plane(proj, n_par)], camera, proj, bg).image,
                         camera, s)
        face = perturb(g.faces[0], grid_sigma, rng, camera)
        c = calibrate_parallel(face, camera, proj.pitch, prior=nominal.R)
        par.append(_axis_error(c.R, R))
        a = rng.normal(size=3)
        a -= (a @ R[:, 2]) * R[:, 2]
        n_gen = pin.exp3(np.radians(30.0) * a / np.linalg.norm(a)) @ (-R[:, 2])
        g = extract_grid(render([calibration_plane(proj, n_gen)], camera, proj, bg).image,
                         camera, s)
        face = perturb(g.faces[0], grid_sigma, rng, camera)
        b = rng.normal(size=3)
        b -= (b @ n_gen) * n_gen
        n_known = pin.exp3(np.radians(normal_error_deg) * b / np.linalg.norm(b)) @ n_gen
        c = calibrate_known_plane(face, camera, proj.pitch, n_known, nominal.R)
        gen.append(_axis_error(c.R, R))
    par, gen = np.array(par), np.array(gen)
    return {'parallel_deg': par, 'generic_deg': gen, 'parallel_median_deg': float(np.median(par)),
            'generic_median_deg': float(np.median(gen))}


def _axis_error(R_est, R_true):
    """Largest angle (deg) between corresponding sheet normals, each up to sign."""
    return float(max(np.degrees(np.arccos(np.clip(abs(R_est[:, j] @ R_true[:, j]), 0, 1)))
                     for j in (0, 1)))


def prior_accuracy(n_seeds=5, seed=0, settings=None, route='object', noise_sigma=3.0,
                   pose_jitter=(0.0, 0.0), camera=None):
    """Measured feature-point prior against the true points, over seeds (numbers).

    Per seed: the cube of :func:`vs_cube` at the demonstration's start pose (``teacher_pose(0)``,
    optionally jittered by ``pose_jitter`` = (rad, m) uniformly per axis), one laser image
    with ``noise_sigma`` grey levels of noise, the markers located by the visual servoing's
    own :class:`MarkerExtractor` on its own marker image (same noise), the faces of the cube
    measured by ``route``, and :func:`.prior.feature_point_prior` with the exact tool pose.
    With ``route='object'`` the cube's faces are those the box model accepted; other routes
    cannot tell the cube from the background, so the renderer's ground truth selects them.

    Returns
    -------
    dict
        ``error_mm`` (n_seeds, 3): per point |prior - true| (mm); ``paper_error_mm`` (3,): the
        hand-set prior's; ``delta`` (n_seeds,) (m); ``inside`` (n_seeds,): whether every true
        coordinate lies inside the measured box; ``paper_delta``.
    """
    import pinocchio as pin
    from ilc_ros.systems.jiang2002 import MarkerExtractor
    s = merge_settings(settings)
    camera = PinholeCamera.from_lens() if camera is None else camera
    projector = GridProjector.from_settings(s)
    cal = projector.calibration()
    shape = vs_cube()
    true = np.asarray(TRUE_POINTS, dtype=float)
    errs, deltas, inside = [], [], []
    for k in range(int(n_seeds)):
        rng = np.random.default_rng([int(seed), k])
        R, p = teacher_pose(0.0)
        R = pin.exp3(rng.uniform(-1, 1, 3) * pose_jitter[0]) @ R
        p = p + rng.uniform(-1, 1, 3) * pose_jitter[1]
        rs = {key: s[key] for key in _RENDER_KEYS}
        rs['noise_sigma'] = noise_sigma
        res = render([shape.posed(R, p)], camera, projector, rs, rng=rng)
        faces = measure(res.image, camera, cal, dict(s, route=route), shape=shape)
        if route == 'object':      # the faces the cube's model accepted (no ground truth used)
            cube = [f for f in faces if f.object_face >= 0]
        else:                      # other routes cannot tell the cube from the background
            cube = [f for f in faces if _match(f, res) != 'mixed' and _match(f, res) >= 0
                    and res.faces[_match(f, res)].object_index == 0]
        img = render_cube(camera, R, p, true, noise_sigma=noise_sigma, rng=rng)
        px, found = MarkerExtractor().extract(img)
        if not np.all(found):
            raise IlcValueError(f'seed {k}: markers not found')
        pr = feature_point_prior(cube, px, camera, (R, p))
        errs.append(np.linalg.norm(pr.points_t - true, axis=1) * 1e3)
        deltas.append(pr.delta)
        inside.append(bool(np.all(np.abs(pr.points_t - true) <= pr.delta)))
    P28, box28 = paper_prior()
    return {'error_mm': np.array(errs), 'paper_error_mm': np.linalg.norm(P28 - true, axis=1) * 1e3,
            'delta': np.array(deltas), 'inside': np.array(inside), 'paper_delta': box28}


def limit_sweep(kind, values, settings=None, camera=None, size=0.12):
    """Where the method stops working: one square face, one parameter swept (numbers).

    ``kind='spacing_px'``: a face 1 m away facing the bisector of the camera and beam
    directions, the pitch set so that adjacent lines are ``value`` px apart in the image
    (line width a quarter of the pitch). ``kind='tilt_deg'``: the default pitch, the face turned
    by ``value`` degrees about the camera's x axis from that bisector, so that it becomes
    oblique to the camera and to the light (foreshortened, denser, dimmer lines; note that a
    face nearly parallel to a sheet family contains the beam direction, so it is always grazed
    by the light: ``sin(theta_j) >= cos(light angle)``).

    Returns
    -------
    list of dict
        Per value: ``value``, ``cos_view``, ``cos_light``, ``true_points``, ``found`` (0/1) and,
        when found, ``n_points``, ``normal_deg``, ``distance_pct`` of the refine route.
    """
    import pinocchio as pin
    s = merge_settings(settings)
    camera = PinholeCamera.from_lens() if camera is None else camera
    out = []
    for v in values:
        ov = dict(s)
        if kind == 'spacing_px':
            ov['pitch'] = float(v) / camera.fx * 1.0
            ov['line_width'] = ov['pitch'] / 4.0
        projector = GridProjector.from_settings(ov)
        bis = -(np.array([0.0, 0.0, 1.0]) + projector.direction)
        bis /= np.linalg.norm(bis)
        n = bis if kind == 'spacing_px' else pin.exp3(np.radians(v) * np.array([1.0, 0, 0])) @ bis
        centre = np.array([0.0, 0.0, 1.0])
        e1 = np.cross(n, [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        obj = box((size, size, 0.005)).posed(np.column_stack((e1, np.cross(n, e1), n)),
                                             centre - 0.0025 * n)
        rs = {k: ov[k] for k in _RENDER_KEYS}
        rs['background_distance'] = 0.0
        res = render([obj], camera, projector, rs)
        fid = int(np.argmax([f.facing_camera and f.normal @ n > 0.99 for f in res.faces]))
        labels, _, _ = face_grid_points(res, fid, [obj], camera, projector)
        row = {'value': float(v), 'cos_view': float(-n @ centre / np.linalg.norm(centre)),
               'cos_light': float(-n @ projector.direction), 'true_points': len(labels),
               'found': 0}
        try:
            faces = measure(res.image, camera, projector.calibration(), ov)
        except IlcValueError:
            faces = []
        mine = [f for f in faces if _match(f, res) == fid]
        if mine:
            f = max(mine, key=lambda e: e.n_points)
            row.update(found=1, n_points=f.n_points, **{
                k: face_errors(f, res.faces[fid])[k] for k in ('normal_deg', 'distance_pct')})
        out.append(row)
    return out
