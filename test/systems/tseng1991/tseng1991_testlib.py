"""An independent, simpler renderer of grid-lit planes for the tseng1991 tests.

It shares nothing with :mod:`ilc_ros.systems.tseng1991.core.render` (no ray casting, no plate
coordinates): each sheet's line on a convex planar polygon is clipped in 3-D, its end points are
projected with the pinhole model and drawn by ``cv2.line`` (anti-aliased, fixed pixel width)
over the polygon filled by ``cv2.fillConvexPoly``; then Gaussian blur and optional noise.
"""

import cv2
import numpy as np

SHIFT = 8


def square(n, centre, side):
    """Return corners (4, 3) of a square of ``side`` (m) through ``centre``, normal ``n``."""
    n = np.asarray(n, float) / np.linalg.norm(n)
    e1 = np.cross(n, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    c = np.asarray(centre, float)
    h = side / 2.0
    return np.array([c - h * e1 - h * e2, c + h * e1 - h * e2, c + h * e1 + h * e2,
                     c - h * e1 + h * e2])


def _clip(X0, u, poly, n):
    """Parameter range [t0, t1] of the line X0 + t u inside the convex polygon."""
    lo, hi = -np.inf, np.inf
    c = poly.mean(axis=0)
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        m = np.cross(n, b - a)
        if m @ (c - a) < 0:
            m = -m
        den = u @ m
        num = (a - X0) @ m
        if abs(den) < 1e-15:
            if num > 0:
                return None
            continue
        t = num / den
        if den > 0:
            lo = max(lo, t)
        else:
            hi = min(hi, t)
    return (lo, hi) if lo < hi else None


def draw_plane(camera, poly, sheet_normals, offsets, pitch, line_px=2, bright=200, dark=45,
               background=25, blur=0.7, noise=0.0, rng=None):
    """Render a grid-lit convex polygon; returns ``(image uint8, exact junctions dict)``.

    The junction dict maps ``(k, l)`` (absolute sheet indices) to the exact pixel of the
    intersection of sheet ``k`` of family 0 and sheet ``l`` of family 1 on the plane, for the
    junctions inside the polygon.
    """
    poly = np.asarray(poly, float)
    n = np.cross(poly[1] - poly[0], poly[2] - poly[0])
    n /= np.linalg.norm(n)
    if n @ poly[0] > 0:
        n = -n
    h = -n @ poly[0]
    img = np.full((camera.height, camera.width), float(background), np.float32)
    canvas = np.full((camera.height, camera.width), background, np.uint8)
    px = camera.project(poly)
    cv2.fillConvexPoly(canvas, np.round(px * (1 << SHIFT)).astype(np.int32), int(bright),
                       cv2.LINE_AA, SHIFT)
    N = np.asarray(sheet_normals, float)
    for j in (0, 1):
        nj, c = N[j], offsets[j]
        u = np.cross(n, nj)
        u /= np.linalg.norm(u)
        s = (poly @ nj - c) / pitch
        for k in range(int(np.floor(s.min())) - 1, int(np.ceil(s.max())) + 2):
            X0 = np.linalg.lstsq(np.vstack((n, nj)), np.array([-h, k * pitch + c]),
                                 rcond=None)[0]
            rng_t = _clip(X0, u, poly, n)
            if rng_t is None:
                continue
            ends = camera.project(np.array([X0 + rng_t[0] * u, X0 + rng_t[1] * u]))
            p0, p1 = (tuple(int(v) for v in np.round(e * (1 << SHIFT))) for e in ends)
            cv2.line(canvas, p0, p1, int(dark), int(line_px), cv2.LINE_AA, SHIFT)
    img = canvas.astype(np.float32)
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    if noise > 0:
        img = img + rng.normal(0.0, noise, img.shape).astype(np.float32)
    junctions = {}
    s0, s1 = ((poly @ N[j] - offsets[j]) / pitch for j in (0, 1))
    for k in range(int(np.floor(s0.min())), int(np.ceil(s0.max())) + 1):
        for m in range(int(np.floor(s1.min())), int(np.ceil(s1.max())) + 1):
            rhs = np.array([-h, k * pitch + offsets[0], m * pitch + offsets[1]])
            X = np.linalg.solve(np.vstack((n, N)), rhs)
            inside = all(np.cross(n, b - a) @ (X - a) * np.cross(n, b - a) @ (poly.mean(0) - a)
                         >= 0 for a, b in zip(poly, np.roll(poly, -1, axis=0)))
            if inside:
                junctions[(k, m)] = camera.project(X[None])[0]
    return np.clip(np.rint(img), 0, 255).astype(np.uint8), junctions, (n, h)
