"""Ray-cast renderer of polyhedra lit by the collimated grid projector (for simulation and tests).

Per pixel (``supersample`` x ``supersample`` rays, area-averaged) the ray through the pinhole
(the paper's ``a = q x / z``, ``b = q y / z``; :meth:`PinholeCamera.normalize` undoes lens
distortion) is intersected with every convex polyhedron (slab test over its face planes) and the
optional background plane ``z = background_distance``; the nearest hit is shaded:

``I = albedo (ambient (0.3 + 0.7 max(0, -n . r)) + E)``, with the projector's irradiance
``E = power max(0, -n . z_r) (1 - c_1) (1 - c_2)`` where the point is in the beam, faces it and
is not in a cast shadow (a ray from the point towards the source, ``-z_r``, meets no object);
``c_j`` is the share of the pixel's footprint covered by an opaque line of family ``j`` (a box
filter of the footprint's width in plate coordinates over the periodic line pattern, so lines
are anti-aliased and their centres unbiased). Room light comes from the camera side (the
``0.3 + 0.7 cos`` term), so unlit faces and shadows are dim but not black. The grey image
``gain I`` is blurred (Gaussian, ``blur_sigma``), given Gaussian noise (``noise_sigma``),
rounded and clipped to uint8.

The result carries the ground truth: the face hit by every pixel, and per face its plane
``n . X + h = 0`` (camera frame), whether it faces the camera and the projector, and (by
:func:`face_grid_points`) the exact lattice points of the sheets on it. All of it is ours; the
paper describes only the physical set-up.
"""

from dataclasses import dataclass, field

import cv2
import numpy as np

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.systems.tseng1991.core.settings import merge_settings

BACKGROUND = -2      # face_id of the background plane
NOTHING = -1         # face_id of a pixel that hits nothing
_EPS = 1e-9


@dataclass(frozen=True)
class FaceTruth:
    """Ground truth of one face: plane ``normal . X + distance = 0`` in the camera frame."""

    object_index: int          # index into the scene's objects (-1: background)
    face_index: int            # index into the object's faces
    normal: np.ndarray         # outward unit normal (3,)
    distance: float            # h (m); > 0 when the face is turned towards the camera
    polygon: np.ndarray        # vertices (M, 3), camera frame (m); empty for the background
    facing_camera: bool
    facing_projector: bool


@dataclass
class RenderResult:
    """Rendered image and the ground truth of its pixels."""

    image: np.ndarray          # (H, W) uint8
    face_id: np.ndarray        # (H, W) int32, index into ``faces``, NOTHING or BACKGROUND
    lit: np.ndarray            # (H, W) bool, the pixel centre's point is lit by the projector
    faces: list = field(default_factory=list)     # FaceTruth per face id (background last)
    background_id: int = NOTHING


def _pixel_rays(camera, ss):
    """Rays (H*ss, W*ss, 3) (z = 1) through the centres of the supersampled pixels."""
    W, H = camera.width * ss, camera.height * ss
    u = (np.arange(W) + 0.5) / ss - 0.5
    v = (np.arange(H) + 0.5) / ss - 0.5
    uu, vv = np.meshgrid(u, v)
    xy = camera.normalize(np.column_stack((uu.ravel(), vv.ravel())))
    return np.dstack((xy.reshape(H, W, 2), np.ones((H, W))))


def cast(rays, objects, background_distance=0.0):
    """Intersect rays from the camera centre with convex polyhedra and a background plane.

    Parameters
    ----------
    rays : numpy.ndarray, shape (P, 3)
        Ray directions (any positive scale; ``X = t r``).
    objects : sequence of PosedObject
        The polyhedra, camera frame.
    background_distance : float
        Depth of the background plane ``z = const`` (m); 0 for none.

    Returns
    -------
    t : numpy.ndarray, shape (P,)
        Ray parameter of the nearest hit (inf where none).
    face_id : numpy.ndarray, shape (P,), int
        Global face index (objects' faces numbered in order), BACKGROUND, or NOTHING.
    """
    rays = np.asarray(rays, dtype=float).reshape(-1, 3)
    t_best = np.full(len(rays), np.inf)
    fid = np.full(len(rays), NOTHING, dtype=np.int32)
    base = 0
    for obj in objects:
        n, h = obj.planes()
        D = rays @ n.T                                          # (P, F)
        with np.errstate(divide='ignore', invalid='ignore'):
            T = -h / D
        front, back = D < -_EPS, D > _EPS
        t_in = np.where(front, T, -np.inf)
        arg = np.argmax(t_in, axis=1)
        t_in = t_in[np.arange(len(rays)), arg]
        t_out = np.min(np.where(back, T, np.inf), axis=1)
        miss_parallel = np.any(~front & ~back & (h > 0), axis=1)
        hit = (t_in <= t_out) & (t_in > 0) & ~miss_parallel & (t_in < t_best)
        t_best[hit] = t_in[hit]
        fid[hit] = base + arg[hit]
        base += len(h)
    if background_distance > 0:
        with np.errstate(divide='ignore', invalid='ignore'):
            tb = background_distance / rays[:, 2]
        hit = (rays[:, 2] > _EPS) & (tb < t_best)
        t_best[hit] = tb[hit]
        fid[hit] = BACKGROUND
    return t_best, fid


def shadowed(X, objects, direction, eps=1e-7):
    """Per point of ``X`` (N, 3): whether the ray ``X - s direction`` (s > eps) meets an object.

    ``direction`` is the beam's direction of travel ``z_r``; the ray goes towards the source.
    """
    X = np.asarray(X, dtype=float).reshape(-1, 3)
    out = np.zeros(len(X), dtype=bool)
    to_src = -np.asarray(direction, dtype=float)
    for obj in objects:
        n, h = obj.planes()
        g0 = X @ n.T + h                     # (N, F), <= 0 inside
        Dp = n @ to_src                      # (F,)
        with np.errstate(divide='ignore', invalid='ignore'):
            S = -g0 / Dp
        s_in = np.max(np.where(Dp < -_EPS, S, -np.inf), axis=1, initial=-np.inf)
        s_out = np.min(np.where(Dp > _EPS, S, np.inf), axis=1, initial=np.inf)
        par_out = np.any((np.abs(Dp) <= _EPS) & (g0 > 0), axis=1)
        out |= (np.maximum(s_in, eps) < s_out) & ~par_out
    return out


def _coverage(u, width, pitch, line_width):
    """Share of ``[u - width/2, u + width/2]`` covered by the lines ``|u - k d| < w/2``."""
    def F(x):   # integral of the line indicator from 0 to x
        s = x + line_width / 2.0
        return np.floor(s / pitch) * line_width + np.minimum(np.mod(s, pitch), line_width) \
            - line_width / 2.0
    width = np.maximum(width, 1e-4 * pitch)
    return np.clip((F(u + width / 2.0) - F(u - width / 2.0)) / width, 0.0, 1.0)


def render(objects, camera, projector, settings=None, rng=None):
    """Render the camera's view of posed polyhedra under the grid projector.

    Parameters
    ----------
    objects : sequence of PosedObject
        The polyhedra in the camera frame (:meth:`Polyhedron.posed`).
    camera : PinholeCamera
        Intrinsics and image size.
    projector : GridProjector
        The projector (pose, pitch, line width, phase, aperture).
    settings : dict, optional
        Renderer settings of :mod:`.settings` (``ambient``, ``projector_power``, ``albedo``,
        ``background_albedo``, ``background_distance``, ``gain``, ``blur_sigma``,
        ``noise_sigma``, ``supersample``); defaults if None.
    rng : numpy.random.Generator or int, optional
        Noise source (or seed); required when ``noise_sigma > 0`` so runs repeat.

    Returns
    -------
    RenderResult
        The uint8 image (H, W) and the ground truth.

    Raises
    ------
    IlcValueError
        Noise requested without ``rng``, or a setting out of range.
    """
    s = merge_settings(settings)
    if s['noise_sigma'] > 0 and rng is None:
        raise IlcValueError('noise_sigma > 0 needs rng (a Generator or a seed) so that runs '
                            'repeat')
    objects = list(objects)
    ss = int(s['supersample'])
    rays = _pixel_rays(camera, ss)
    Hs, Ws = rays.shape[:2]
    flat = rays.reshape(-1, 3)
    t, fid = cast(flat, objects, s['background_distance'])
    # Per-face planes, in global face order; the background last.
    normals, dists, faces = [], [], []
    for oi, obj in enumerate(objects):
        n, h = obj.planes()
        Vc = obj.vertices
        for fi, f in enumerate(obj.shape.faces):
            normals.append(n[fi])
            dists.append(h[fi])
            faces.append(FaceTruth(oi, fi, n[fi].copy(), float(h[fi]), Vc[list(f)].copy(),
                                   bool(h[fi] > 0), bool(n[fi] @ projector.direction < 0)))
    bg_id = NOTHING
    if s['background_distance'] > 0:
        bg_id = len(faces)
        normals.append(np.array([0.0, 0.0, -1.0]))
        dists.append(s['background_distance'])
        faces.append(FaceTruth(-1, 0, np.array([0.0, 0.0, -1.0]), s['background_distance'],
                               np.zeros((0, 3)), True,
                               bool(-projector.direction[2] < 0)))
    normals, dists = np.array(normals).reshape(-1, 3), np.array(dists)
    fid = np.where(fid == BACKGROUND, bg_id, fid)
    hit = fid >= 0
    idx = np.flatnonzero(hit)
    radiance = np.zeros(len(flat))
    lit_flat = np.zeros(len(flat), dtype=bool)
    if idx.size:
        r = flat[idx]
        X = r * t[idx, None]
        n = normals[fid[idx]]
        h = dists[fid[idx]]
        rn = r / np.linalg.norm(r, axis=1, keepdims=True)
        albedo = np.where(fid[idx] == bg_id, s['background_albedo'], s['albedo'])
        room = s['ambient'] * (0.3 + 0.7 * np.maximum(0.0, -np.sum(n * rn, axis=1)))
        cos_l = -n @ projector.direction
        lit = (cos_l > 0) & projector.in_beam(X)
        cand = np.flatnonzero(lit)
        lit[cand] = ~shadowed(X[cand], objects, projector.direction)
        # Footprint of the pixel in plate coordinates, on the hit plane.
        dr_x = np.diff(rays, axis=1, append=2 * rays[:, -1:] - rays[:, -2:-1]).reshape(-1, 3)
        dr_y = np.diff(rays, axis=0, append=2 * rays[-1:] - rays[-2:-1]).reshape(-1, 3)
        uv = projector.plate_coordinates(X)
        E = np.zeros(len(idx))
        li = np.flatnonzero(lit)
        if li.size:
            nr = np.sum(n[li] * r[li], axis=1)
            tt = t[idx[li]]
            trans = np.ones(li.size)
            for j in range(2):
                nj = projector.sheet_normals[j]
                du = []
                for dr in (dr_x[idx[li]], dr_y[idx[li]]):
                    dt = -tt * np.sum(n[li] * dr, axis=1) / nr
                    du.append((r[li] @ nj) * dt + tt * (dr @ nj))
                width = np.abs(du[0]) + np.abs(du[1])
                trans *= 1.0 - _coverage(uv[li, j], width, projector.pitch,
                                         projector.line_width)
            E[li] = s['projector_power'] * cos_l[li] * trans
        del h
        radiance[idx] = albedo * (room + E)
        lit_flat[idx] = lit
    grey = (s['gain'] * radiance).reshape(Hs, Ws).astype(np.float32)
    face_id = fid.reshape(Hs, Ws)
    lit_map = lit_flat.reshape(Hs, Ws)
    if ss > 1:
        grey = cv2.resize(grey, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
        face_id = face_id[ss // 2::ss, ss // 2::ss]
        lit_map = lit_map[ss // 2::ss, ss // 2::ss]
    if s['blur_sigma'] > 0:
        grey = cv2.GaussianBlur(grey, (0, 0), s['blur_sigma'])
    if s['noise_sigma'] > 0:
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        grey = grey + gen.standard_normal(grey.shape, dtype=np.float32) * np.float32(
            s['noise_sigma'])
    image = np.clip(np.rint(grey), 0, 255).astype(np.uint8)
    return RenderResult(image, face_id.astype(np.int32), lit_map, faces, bg_id)


def face_grid_points(result, face, objects, camera, projector, margin=1.0):
    """Exact lattice points of the two sheet families on one face, where the camera sees them lit.

    Parameters
    ----------
    result : RenderResult
        The render (for its faces' ground truth and background).
    face : int
        Face id (index into ``result.faces``).
    objects : sequence of PosedObject
        The rendered objects (for occlusion and shadows).
    camera : PinholeCamera
        The camera.
    projector : GridProjector
        The projector.
    margin : float
        Points closer than this to the image border (px) are left out.

    Returns
    -------
    labels : numpy.ndarray, shape (N, 2), int
        Absolute sheet indices ``(k, l)``.
    pixels : numpy.ndarray, shape (N, 2)
        Image positions (px).
    points : numpy.ndarray, shape (N, 3)
        Positions in the camera frame (m).
    """
    if not 0 <= face < len(result.faces):
        raise IlcDimensionError(f'face id {face} outside 0..{len(result.faces) - 1}')
    ft = result.faces[face]
    n, h = ft.normal, ft.distance
    N = projector.sheet_normals
    c = projector.sheet_offsets
    d = projector.pitch
    A = np.vstack((n, N))
    if abs(np.linalg.det(A)) < 1e-9:
        return np.zeros((0, 2), int), np.zeros((0, 2)), np.zeros((0, 3))
    if ft.object_index < 0:    # background: the part of the plane inside the beam
        a = projector.aperture
        corners = np.array([[sx * a, sy * a] for sx in (-1, 1) for sy in (-1, 1)])
        ray_pts = []
        for uv in corners:      # beam edge lines hit the plane
            p0 = projector.origin + projector.R[:, :2] @ uv
            tt = -(n @ p0 + h) / (n @ projector.direction)
            ray_pts.append(p0 + tt * projector.direction)
        poly = np.array(ray_pts)
    else:
        poly = ft.polygon
    su = (poly @ N.T - c) / d
    lo, hi = np.floor(su.min(axis=0)).astype(int), np.ceil(su.max(axis=0)).astype(int)
    kk, ll = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing='ij')
    labels = np.column_stack((kk.ravel(), ll.ravel()))
    rhs = np.column_stack((np.full(len(labels), -h), labels * d + c))
    X = np.linalg.solve(A, rhs.T).T
    ok = X[:, 2] > 1e-6
    if ft.object_index >= 0:   # inside the polygon: on the inner side of every edge
        P = poly
        for a_, b_ in zip(P, np.roll(P, -1, axis=0)):
            inward = np.cross(n, b_ - a_)
            ok &= (X - a_) @ inward >= -1e-12
    ok &= projector.in_beam(X) & (n @ projector.direction < 0)
    ok[ok] &= ~shadowed(X[ok], objects, projector.direction)
    px = np.full((len(X), 2), np.nan)
    if np.any(ok):
        px[ok] = camera.project(X[ok])
        ok &= camera.in_image(px, margin)
    if np.any(ok):
        t, fid = cast(X[ok], objects, result.faces[result.background_id].distance
                      if result.background_id >= 0 else 0.0)
        fid = np.where(fid == BACKGROUND, result.background_id, fid)
        vis = (fid == face) & (np.abs(t - 1.0) < 1e-6)
        sel = np.flatnonzero(ok)
        ok[sel[~vis]] = False
    return labels[ok], px[ok], X[ok]
