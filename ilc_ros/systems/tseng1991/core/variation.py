"""Detection on images the pipeline was not tuned on: what a real camera varies (all ours).

:func:`varied_image` renders a random pose of a shape (:func:`.accuracy.draw_pose`'s ranges)
with the renderer of :mod:`.render` and then varies, each drawn from ``rng`` within its range
(:data:`RANGES`):

- ``stripe``: the dark lines' width in the image, 1-4 px (the plate's ``line_width`` set for
  the object's depth);
- ``blur``: the optical blur, Gaussian sigma 0.5-1.5 px;
- ``noise``: sensor noise, Gaussian sigma 1-6 grey levels (added before the gamma);
- ``gamma``: the camera's response curve ``255 (I / 255)^g``, g 0.5-2.0;
- ``exposure``: the gain, x 0.45-1.6 of the nominal one (saturating at 255);
- ``texture``: the background's albedo multiplied by a random texture (blobs of 2-40 px,
  contrast up to 60 %);
- ``pitch``: the projector's true pitch off its calibration by up to +-10 % (the estimators
  keep the calibrated one, so depths are off by as much; detection is what is measured);
- ``occlusion``: a bar in front of the scene covering part of one eligible face.

A condition (:data:`CONDITIONS`) varies one of them, or all at once (``all``); ``nominal``
varies none. :func:`detection_rates` measures per condition the share of the eligible faces
the pipeline finds (the rule of :mod:`.accuracy`: a found face is matched to the true face that
80 % of its grid points fall on; a face half hidden by the occluder is eligible if it keeps
``eligible_min_points`` visible grid points) and the images answered by nothing although an
eligible face is fully visible. Everything returned is numbers.
"""

import cv2
import numpy as np

from ilc_ros.core.models.camera import PinholeCamera
from ilc_ros.systems.tseng1991.core.accuracy import _match, _RENDER_KEYS, eligible_faces
from ilc_ros.systems.tseng1991.core.grid import GridNotFound
from ilc_ros.systems.tseng1991.core.pipeline import measure_report
from ilc_ros.systems.tseng1991.core.projector import GridProjector
from ilc_ros.systems.tseng1991.core.render import face_grid_points, render
from ilc_ros.systems.tseng1991.core.scene import random_pose, truncated_pyramid, vs_cube
from ilc_ros.systems.tseng1991.core.settings import merge_settings

#: Range of each varied factor (see the module docstring).
RANGES = {'stripe': (1.0, 4.0), 'blur': (0.5, 1.5), 'noise': (1.0, 6.0), 'gamma': (0.5, 2.0),
          'exposure': (0.45, 1.6), 'texture': (0.2, 0.6), 'pitch': (-0.1, 0.1),
          'occlusion': (0.2, 0.6)}
FACTORS = tuple(RANGES)
#: Condition name -> the factors it varies.
CONDITIONS = dict([('nominal', ())] + [(f, (f,)) for f in FACTORS] + [('all', FACTORS)])
OCCLUDED = -7            # face id of the occluder's pixels


def draw_factors(rng, factors):
    """Draw a value of each factor of ``factors`` in its range; the others are nominal."""
    out = {'stripe': None, 'blur': 0.6, 'noise': 0.0, 'gamma': 1.0, 'exposure': 1.0,
           'texture': 0.0, 'pitch': 0.0, 'occlusion': 0.0}
    for f in FACTORS:                 # always draw all, so a seed's poses match across runs
        v = float(rng.uniform(*RANGES[f]))
        if f in factors:
            out[f] = v
    return out


def _texture(rng, shape, contrast):
    """Return a multiplicative random texture (mean 1) of blobs from 2 to 40 px."""
    H, W = shape
    tex = np.zeros(shape, np.float32)
    for size in (2.0, 6.0, 15.0, 40.0):
        t = rng.normal(0.0, 1.0, shape).astype(np.float32)
        t = cv2.GaussianBlur(t, (0, 0), size)
        tex += t / max(float(t.std()), 1e-6)
    tex /= max(float(np.abs(tex).max()), 1e-6)
    return 1.0 + contrast * tex


def _occluder(rng, camera, res, elig, cover):
    """Return a bar mask (H, W) bool over about ``cover`` of one eligible face (or None)."""
    if not elig:
        return None
    fid = int(rng.choice(sorted(elig)))
    ys, xs = np.nonzero(res.face_id == fid)
    if len(xs) < 50:
        return None
    c = np.array([xs.mean(), ys.mean()])
    ang = rng.uniform(0, np.pi)
    d = np.array([np.cos(ang), np.sin(ang)])
    t = (np.column_stack((xs, ys)) - c) @ d          # across the bar
    lo = np.quantile(t, 0.0)
    cut = np.quantile(t, cover)
    yy, xx = np.mgrid[0:camera.height, 0:camera.width]
    tt = (xx - c[0]) * d[0] + (yy - c[1]) * d[1]
    return (tt >= lo - 1e3) & (tt <= cut)


def varied_image(rng, factors, shape='vs_cube', settings=None, camera=None):
    """Render one random pose with the factors varied (module docstring).

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of the pose and of every varied factor.
    factors : sequence of str
        Which of :data:`FACTORS` to vary (the others stay nominal).
    shape : str
        ``vs_cube`` or ``truncated_pyramid``.
    settings : dict, optional
        :mod:`.settings` (the calibrated projector, the nominal renderer, eligibility).
    camera : PinholeCamera, optional
        Default :meth:`PinholeCamera.from_lens`.

    Returns
    -------
    dict
        ``image`` (H, W) uint8, ``result`` (the RenderResult, with the occluder's pixels'
        face id set to :data:`OCCLUDED`), ``eligible`` ``{face id: visible lit grid points}``,
        ``fully_visible`` (eligible face ids the occluder does not touch), ``calibration``
        (the nominal projector's) and ``values`` (the factors drawn).
    """
    s = merge_settings(settings)
    camera = PinholeCamera.from_lens() if camera is None else camera
    poly = {'vs_cube': vs_cube, 'truncated_pyramid': truncated_pyramid}[shape]()
    v = draw_factors(rng, factors)
    nominal = GridProjector.from_settings(s)
    for _ in range(60):
        R, p = random_pose(rng, poly, s['distance_range'], s['lateral_range'])
        obj = poly.posed(R, p)
        if np.any(obj.vertices[:, 2] < 0.2) or \
                not np.all(camera.in_image(camera.project(obj.vertices), 2.0)):
            continue
        ps = dict(s)
        ps['pitch'] = s['pitch'] * (1.0 + v['pitch'])
        if v['stripe'] is not None:      # the line width that images as ``stripe`` px here
            ps['line_width'] = v['stripe'] * float(p[2]) / camera.fx
        else:
            ps['line_width'] = s['line_width'] * (1.0 + v['pitch'])
        proj = GridProjector.from_settings(ps)
        rs = {k: s[k] for k in _RENDER_KEYS}
        rs.update(blur_sigma=v['blur'], noise_sigma=0.0, gain=s['gain'] * v['exposure'])
        res = render([obj], camera, proj, rs)
        elig = eligible_faces(res, [obj], camera, proj, s)
        if elig:
            break
    else:
        raise GridNotFound('no pose with an eligible face in 60 draws')
    img = res.image.astype(np.float32)
    if v['texture'] > 0:
        bg = res.face_id == res.background_id
        tex = _texture(rng, img.shape, v['texture'])
        img = np.where(bg, img * tex, img)
    mask = _occluder(rng, camera, res, elig, v['occlusion']) if v['occlusion'] > 0 else None
    if mask is not None:
        grey = float(rng.uniform(10, 160))
        img[mask] = grey
        res.face_id = np.where(mask, OCCLUDED, res.face_id).astype(res.face_id.dtype)
    if v['noise'] > 0:
        img = img + rng.normal(0.0, v['noise'], img.shape).astype(np.float32)
    img = np.clip(img, 0.0, 255.0)
    if v['gamma'] != 1.0:
        img = 255.0 * (img / 255.0) ** v['gamma']
    image = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    # Eligibility after the occlusion: the visible lit grid points that remain.
    eligible, full = {}, []
    for fid, n in elig.items():
        _, px, _ = face_grid_points(res, fid, [obj], camera, proj)
        if mask is not None and len(px):
            ij = np.clip(np.round(px).astype(int), 0, [camera.width - 1, camera.height - 1])
            hidden = mask[ij[:, 1], ij[:, 0]]
            n = int(np.sum(~hidden))
            if not np.any(hidden):
                full.append(fid)
        else:
            full.append(fid)
        if n >= s['eligible_min_points']:
            eligible[fid] = n
    return {'image': image, 'result': res, 'eligible': eligible,
            'fully_visible': [f for f in full if f in eligible],
            'calibration': nominal.calibration(), 'values': v}


def detect(sample, settings=None, camera=None):
    """Run the pipeline (refine route) on a :func:`varied_image`; found eligible face ids."""
    camera = PinholeCamera.from_lens() if camera is None else camera
    try:
        rep = measure_report(sample['image'], camera, sample['calibration'], settings,
                             routes=('refine',))
    except GridNotFound:
        return set(), 0
    found = set()
    for est in rep.faces['refine']:
        m = _match(est, sample['result'])
        if m != 'mixed' and m in sample['eligible']:
            found.add(m)
    return found, len(rep.faces['refine'])


def detection_rates(n_images=10, seed=0, conditions=None, shape='vs_cube', settings=None):
    """Share of eligible faces found per condition, over ``n_images`` varied images each.

    Parameters
    ----------
    n_images : int
        Images per condition.
    seed : int
        Seed of the draws (``numpy.random.default_rng([seed, condition index, image])``).
    conditions : sequence of str, optional
        Names of :data:`CONDITIONS` (default all).
    shape : str
        The object.
    settings : dict, optional
        :mod:`.settings`.

    Returns
    -------
    dict
        ``{condition: {'eligible', 'found', 'rate', 'images', 'blank_with_full_face'}}``
        (``blank_with_full_face``: images with a fully visible eligible face and no face
        found at all), plus ``'overall'`` over the varied conditions (not ``nominal``).
    """
    names = list(CONDITIONS) if conditions is None else list(conditions)
    camera = PinholeCamera.from_lens()
    out = {}
    for ci, name in enumerate(names):
        elig = found = blank = 0
        for k in range(int(n_images)):
            rng = np.random.default_rng([int(seed), list(CONDITIONS).index(name), k])
            smp = varied_image(rng, CONDITIONS[name], shape, settings, camera)
            hit, n_any = detect(smp, settings, camera)
            elig += len(smp['eligible'])
            found += len(hit)
            if smp['fully_visible'] and n_any == 0:
                blank += 1
        out[name] = {'eligible': elig, 'found': found, 'rate': found / max(elig, 1),
                     'images': int(n_images), 'blank_with_full_face': blank}
    varied = [n for n in names if n != 'nominal']
    e = sum(out[n]['eligible'] for n in varied)
    f = sum(out[n]['found'] for n in varied)
    out['overall'] = {'eligible': e, 'found': f, 'rate': f / max(e, 1),
                      'images': sum(out[n]['images'] for n in varied),
                      'blank_with_full_face': sum(out[n]['blank_with_full_face'] for n in varied)}
    return out
