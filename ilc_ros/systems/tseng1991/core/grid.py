"""Grid extraction: dark lines, thinning, grid points, lattice labels, faces, rectified lines.

The paper (section III-A) extracts the perceived grid lines as the darkest pixels by "a regular
thresholding method", thins them with "a regular four-connected thinning algorithm" and scans
the thin lines row by row for branching pixels (grid points); the text breaks off there. The
steps below are ours where the paper is silent or says more than a rendered, shaded image
allows:

1. **Local thresholding.** The projector's irradiance (hence the lines' contrast) varies from
   face to face with the angle of incidence, so a global threshold fails. The line darkness is
   the grey-level black-hat ``B = close(I) - I`` (closing with a disc wider than the lines fills
   them; a step edge is left unchanged); a pixel is a line pixel where
   ``B > threshold_ratio * max_local(B)`` and the local line contrast ``max_local(B)`` (over
   ``reference_kernel``) exceeds ``min_contrast`` (unlit faces, shadows and the dark background
   have none).
2. **Thinning** (Zhang-Suen, two sub-iterations per pass, as look-up tables over the 8-neighbour
   code) to an 8-connected skeleton, and pruning of spurs shorter than ``prune`` pixels.
3. **Grid points.** Branching pixels (crossing number >= 3) are merged into junctions; skeleton
   segments between two junctions become edges of a graph. Nodes joined by an edge much
   shorter than the typical one are merged (a crossing thinned into two branch points), and
   nodes with two collinear edges are removed (a spur's root). The junctions are refined to
   sub-pixel accuracy by ``cv2.cornerSubPix``, whose fixed point (gradients orthogonal to
   ``q - p`` over a window) is the centre of any point-symmetric pattern such as a crossing of
   two dark lines.
4. **Lattice labels and faces.** A planar face images the lattice of sheet intersections
   through one homography ``(k, l) -> image``; at a crease the lattice bends. Faces are grown
   from interior seeds along graph edges: a neighbour's label step is the rounded solution of
   ``dq = J(k, l) dlabel`` with ``J`` the Jacobian of the face's current model (affine, then its
   homography refitted as the face grows), and it joins if it lies within
   ``face_tolerance_px`` of the model's prediction; members farther than that from the final
   homography are released. Pieces of one lattice (split where grid points are missing) are
   merged when one homography fits their union. Labels are relative to each face (an unknown
   offset per axis).
5. **Rectification.** Line-centre samples between adjacent grid points (intensity centroids of
   ``B`` across the line, ``samples_per_edge`` per edge) and the grid points of each line are
   fitted with one straight line in undistorted normalized coordinates (total least squares,
   one pass of 3-sigma rejection). The rectified grid points are the intersections of the
   rectified lines.

Coordinates: ``pixels`` are image pixels; ``points``, ``samples`` and ``lines`` are undistorted
normalized coordinates (``x = X/Z``), ``lines[(axis, index)] = (a, b, c)`` with
``a x + b y + c = 0`` and ``a^2 + b^2 = 1``. A line of axis 0 holds the grid points of one
``k`` (it is the image of one sheet of the family indexed by ``k``).
"""

from dataclasses import dataclass, field, replace
import time

import cv2
import numpy as np

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.systems.tseng1991.core.settings import merge_settings

# 8-neighbour weights for cv2.filter2D: P2 (N) = 1, P3 (NE) = 2, ... P9 (NW) = 128.
_NEIGHBOUR_KERNEL = np.array([[128, 1, 2], [64, 0, 4], [32, 16, 8]], dtype=np.float32)


def _tables():
    bits = (np.arange(256)[:, None] >> np.arange(8)) & 1        # columns P2..P9
    B = bits.sum(axis=1)
    A = np.sum((bits == 0) & (np.roll(bits, -1, axis=1) == 1), axis=1)
    p2, p4, p6, p8 = bits[:, 0], bits[:, 2], bits[:, 4], bits[:, 6]
    common = (B >= 2) & (B <= 6) & (A == 1)
    step1 = common & (p2 * p4 * p6 == 0) & (p4 * p6 * p8 == 0)
    step2 = common & (p2 * p4 * p8 == 0) & (p2 * p6 * p8 == 0)
    return step1, step2, B, A


_STEP1, _STEP2, _COUNT, _CROSSINGS = _tables()


class GridNotFound(IlcValueError):
    """No usable grid (no lines, no grid points or no face) was found in the image."""


@dataclass
class FaceGrid:
    """The lattice seen on one planar face.

    Attributes
    ----------
    labels : numpy.ndarray, shape (N, 2), int
        Relative lattice labels ``(k, l)`` of the grid points.
    pixels : numpy.ndarray, shape (N, 2)
        Sub-pixel grid points (px).
    points : numpy.ndarray, shape (N, 2)
        The same, undistorted normalized coordinates.
    samples : numpy.ndarray, shape (M, 2)
        Line-centre samples, normalized coordinates.
    sample_axis, sample_index : numpy.ndarray, shape (M,), int
        The line each sample lies on: axis (0: a line of constant ``k``) and index.
    lines : dict
        ``(axis, index) -> (3,)`` rectified line, normalized coordinates (module docstring).
    line_centre : dict
        ``(axis, index) -> (2,)`` centroid of the points the line was fitted to (normalized
        coordinates): where the fitted line is most accurate.
    line_sigma : dict
        ``(axis, index) ->`` standard error of the line's direction (rad), from its fit:
        ``sigma / sqrt(sum of squared positions along the line)``, ``sigma`` the rms residual
        (at least ``LINE_SIGMA_FLOOR_PX``).
    homography_rms_px : float
        Rms distance of the grid points from the face's homography (px).
    """

    labels: np.ndarray
    pixels: np.ndarray
    points: np.ndarray
    samples: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    sample_axis: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    sample_index: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    lines: dict = field(default_factory=dict)
    line_sigma: dict = field(default_factory=dict)
    line_centre: dict = field(default_factory=dict)
    homography_rms_px: float = float('nan')

    def line_keys(self, axis):
        """Sorted indices of the rectified lines of ``axis`` (0 or 1)."""
        return sorted(i for a, i in self.lines if a == axis)

    def line_array(self, axis):
        """Return ``(indices (K,), lines (K, 3), sigmas (K,), centres (K, 2))`` of ``axis``."""
        keys = self.line_keys(axis)
        return (np.array(keys, dtype=int),
                np.array([self.lines[(axis, i)] for i in keys]).reshape(-1, 3),
                np.array([self.line_sigma.get((axis, i), np.nan) for i in keys]),
                np.array([self.line_centre.get((axis, i), (np.nan, np.nan)) for i in keys]
                         ).reshape(-1, 2))

    def rectified_points(self):
        """Intersections of the rectified lines at the labelled grid points.

        Returns
        -------
        labels : numpy.ndarray, shape (N', 2), int
        points : numpy.ndarray, shape (N', 2)
            Normalized coordinates of the labelled points whose two lines were both rectified.
        """
        out_l, out_p = [], []
        for k, l in self.labels:
            a, b = self.lines.get((0, int(k))), self.lines.get((1, int(l)))
            if a is None or b is None:
                continue
            x = np.cross(a, b)
            if abs(x[2]) < 1e-12:
                continue
            out_l.append((k, l))
            out_p.append(x[:2] / x[2])
        return np.array(out_l, dtype=int).reshape(-1, 2), np.array(out_p).reshape(-1, 2)

    def flip(self, axis):
        """Return a copy with the labels of ``axis`` negated (lines and samples follow)."""
        lab = self.labels.copy()
        lab[:, axis] *= -1
        idx = self.sample_index.copy()
        idx[self.sample_axis == axis] *= -1
        lines = {(a, -i if a == axis else i): v for (a, i), v in self.lines.items()}
        sig = {(a, -i if a == axis else i): v for (a, i), v in self.line_sigma.items()}
        cen = {(a, -i if a == axis else i): v for (a, i), v in self.line_centre.items()}
        return replace(self, labels=lab, sample_index=idx, lines=lines, line_sigma=sig,
                       line_centre=cen)


@dataclass
class GridResult:
    """Everything :func:`extract_grid` found."""

    faces: list                       # FaceGrid, largest first
    junctions: np.ndarray             # all grid points (J, 2) px
    n_edges: int
    rejected: list                    # reasons for candidate faces that were dropped
    line_pixels: int
    timings: dict
    darkness: np.ndarray = None       # black-hat image (float32), kept for sampling


def thin(mask):
    """Zhang-Suen thinning of a binary image to an 8-connected skeleton.

    Parameters
    ----------
    mask : numpy.ndarray, shape (H, W)
        Non-zero = foreground.

    Returns
    -------
    numpy.ndarray, shape (H, W), uint8
        The skeleton (0 or 1).
    """
    img = (np.asarray(mask) > 0).astype(np.uint8)
    if img.ndim != 2:
        raise IlcDimensionError(f'mask must be 2-D; got shape {img.shape}')
    while True:
        changed = False
        for table in (_STEP1, _STEP2):
            code = cv2.filter2D(img.astype(np.float32), -1, _NEIGHBOUR_KERNEL,
                                borderType=cv2.BORDER_CONSTANT).astype(np.int32)
            kill = (img == 1) & table[code]
            if np.any(kill):
                img[kill] = 0
                changed = True
        if not changed:
            return img


def neighbour_code(skel):
    """8-neighbour code (0..255) of every pixel of a 0/1 image (P2 = N is bit 0, clockwise)."""
    return cv2.filter2D(skel.astype(np.float32), -1, _NEIGHBOUR_KERNEL,
                        borderType=cv2.BORDER_CONSTANT).astype(np.int32)


def prune(skel, length):
    """Remove end pixels ``length`` times (spurs shorter than that disappear)."""
    sk = skel.copy()
    for _ in range(int(length)):
        ends = (sk == 1) & (_COUNT[neighbour_code(sk)] <= 1)
        if not np.any(ends):
            break
        sk[ends] = 0
    return sk


def line_darkness(image, settings):
    """Return ``(smoothed image, black-hat darkness B)``, both float32 (H, W)."""
    img = image.astype(np.float32)
    if settings['smooth_sigma'] > 0:
        img = cv2.GaussianBlur(img, (0, 0), settings['smooth_sigma'])
    k = int(settings['line_kernel'])
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    return img, cv2.morphologyEx(img, cv2.MORPH_BLACKHAT, disc)


def line_mask(darkness, settings):
    """Local threshold of the darkness: see step 1 of the module docstring; uint8 0/1."""
    k = int(settings['reference_kernel'])
    ref = cv2.dilate(darkness, cv2.getStructuringElement(cv2.MORPH_RECT, (k, k)))
    return ((darkness > settings['threshold_ratio'] * ref)
            & (ref > settings['min_contrast'])).astype(np.uint8)


def _square_ring(r):
    """Offsets (dy, dx) of the boundary of the (2r+1)^2 square, in cyclic order."""
    top = [(-r, x) for x in range(-r, r)]
    right = [(y, r) for y in range(-r, r)]
    bottom = [(r, x) for x in range(r, -r, -1)]
    left = [(y, -r) for y in range(r, -r, -1)]
    return np.array(top + right + bottom + left)


def branch_pixels(skel, radius=2):
    """Skeleton pixels where three or more skeleton branches leave a small square around them.

    The crossing number of the 8-neighbourhood (radius 1) is fooled by the thinning's local
    artefacts at oblique crossings of thick lines (two lines sharing a few pixels, 2x2 blocks);
    counting the runs of skeleton pixels on the 4-connected boundary of the ``(2r+1)^2`` square
    (which any 8-connected curve leaving the square must touch) looks past them. Returns a 0/1
    uint8 image.
    """
    ring = _square_ring(int(radius))
    H, W = skel.shape
    pad = np.pad(skel, radius)
    ys, xs = np.nonzero(skel)
    vals = pad[ys[:, None] + radius + ring[None, :, 0], xs[:, None] + radius + ring[None, :, 1]]
    runs = np.sum((vals == 1) & (np.roll(vals, 1, axis=1) == 0), axis=1)
    out = np.zeros_like(skel, dtype=np.uint8)
    out[ys[runs >= 3], xs[runs >= 3]] = 1
    code = neighbour_code(skel)
    out |= ((skel == 1) & (_CROSSINGS[code] >= 3)).astype(np.uint8)
    return out


def _graph(skel):
    """Junction centroids (J, 2) px and edges (E, 3) ``(a, b, length_px)`` of a skeleton."""
    branch = branch_pixels(skel)
    merged = branch
    n_j, jl = cv2.connectedComponents(merged, connectivity=8)
    if n_j <= 1:
        return np.zeros((0, 2)), np.zeros((0, 3), int)
    ys, xs = np.nonzero(branch)
    lab = jl[ys, xs]
    cnt = np.bincount(lab, minlength=n_j).astype(float)
    cx = np.bincount(lab, xs, minlength=n_j) / np.maximum(cnt, 1)
    cy = np.bincount(lab, ys, minlength=n_j) / np.maximum(cnt, 1)
    seg = ((skel == 1) & (jl == 0)).astype(np.uint8)
    n_s, sl = cv2.connectedComponents(seg, connectivity=8)
    jl_d = cv2.dilate(jl.astype(np.uint16), np.ones((3, 3), np.uint8)).astype(np.int64)
    ys, xs = np.nonzero(seg & (jl_d > 0))
    pairs = np.unique(np.column_stack((sl[ys, xs], jl_d[ys, xs])), axis=0)
    lengths = np.bincount(sl.ravel(), minlength=n_s)
    edges = []
    if len(pairs):
        segs, starts, counts = np.unique(pairs[:, 0], return_index=True, return_counts=True)
        for s_id, st, c in zip(segs, starts, counts):
            if c == 2:
                a, b = pairs[st, 1], pairs[st + 1, 1]
                edges.append((a - 1, b - 1, lengths[s_id]))
    return np.column_stack((cx[1:], cy[1:])), np.array(edges, dtype=int).reshape(-1, 3)


def _clean_graph(pos, edges):
    """Merge nodes joined by short edges, drop nodes with two collinear edges: (pos, adj)."""
    n = len(pos)
    if len(edges) == 0:
        return pos, [set() for _ in range(n)]
    chord = np.linalg.norm(pos[edges[:, 0]] - pos[edges[:, 1]], axis=1)
    typical = float(np.median(chord))
    parent = np.arange(n)

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i
    for (a, b, _), c in zip(edges, chord):
        if c < max(2.5, 0.3 * typical):
            ra, rb = root(a), root(b)
            if ra != rb:
                parent[rb] = ra
    roots = np.array([root(i) for i in range(n)])
    uniq, inv = np.unique(roots, return_inverse=True)
    cnt = np.bincount(inv).astype(float)
    new_pos = np.column_stack((np.bincount(inv, pos[:, 0]), np.bincount(inv, pos[:, 1]))) \
        / cnt[:, None]
    adj = [set() for _ in range(len(uniq))]
    for a, b, _ in edges:
        a, b = inv[a], inv[b]
        if a != b:
            adj[a].add(b)
            adj[b].add(a)
    # Contract degree-2 nodes with collinear edges (spur roots, broken crossings).
    alive = np.ones(len(uniq), dtype=bool)
    changed = True
    while changed:
        changed = False
        for v in range(len(uniq)):
            if not alive[v] or len(adj[v]) != 2:
                continue
            a, b = tuple(adj[v])
            da, db = new_pos[a] - new_pos[v], new_pos[b] - new_pos[v]
            cos = da @ db / (np.linalg.norm(da) * np.linalg.norm(db) + 1e-12)
            if cos < -0.94:
                adj[a].discard(v)
                adj[b].discard(v)
                adj[a].add(b)
                adj[b].add(a)
                adj[v] = set()
                alive[v] = False
                changed = True
    keep = np.flatnonzero(alive)
    remap = -np.ones(len(uniq), dtype=int)
    remap[keep] = np.arange(len(keep))
    adj2 = [{int(remap[w]) for w in adj[v] if alive[w]} for v in keep]
    return new_pos[keep], adj2


def _pair(vec):
    """Split a node's edge vectors (D, 2) into up to two lines: ``[[i, j] or [i], [..]]``."""
    u = vec / np.linalg.norm(vec, axis=1, keepdims=True)
    C = u @ u.T
    D = len(u)
    best = None
    for i in range(D):
        for j in range(i + 1, D):
            if C[i, j] < -0.8 and (best is None or C[i, j] < C[best[0], best[1]]):
                best = (i, j)
    groups = [list(best)] if best else [[0]]
    rest = [i for i in range(D) if i not in groups[0]]
    first = u[groups[0][0]]
    rest = [i for i in rest if abs(first[0] * u[i, 1] - first[1] * u[i, 0]) > 0.5]
    if not rest:
        return groups
    best = None
    for a in range(len(rest)):
        for b in range(a + 1, len(rest)):
            c = C[rest[a], rest[b]]
            if c < -0.8 and (best is None or c < C[best[0], best[1]]):
                best = (rest[a], rest[b])
    groups.append(list(best) if best else [rest[0]])
    return groups


def _pair_quads(pos, adj):
    """:func:`_pair` for all nodes of degree 4 at once: ``{node: [[i, j], [m, n]]}``."""
    v4 = np.array([v for v, nb in enumerate(adj) if len(nb) == 4], dtype=int)
    if len(v4) == 0:
        return {}
    nb = np.array([sorted(adj[v]) for v in v4])
    vec = pos[nb] - pos[v4][:, None, :]
    u = vec / np.linalg.norm(vec, axis=2, keepdims=True)
    order = np.argsort(np.arctan2(u[..., 1], u[..., 0]), axis=1)
    uo = np.take_along_axis(u, order[..., None], axis=1)
    c02 = np.sum(uo[:, 0] * uo[:, 2], axis=1)
    c13 = np.sum(uo[:, 1] * uo[:, 3], axis=1)
    cross = np.abs(uo[:, 0, 0] * uo[:, 1, 1] - uo[:, 0, 1] * uo[:, 1, 0])
    good = (c02 < -0.8) & (c13 < -0.8) & (cross > 0.5)
    return {int(v): [[int(o[0]), int(o[2])], [int(o[1]), int(o[3])]]
            for v, o in zip(v4[good], order[good])}


def refine_junctions(pos, adj, darkness, fracs=(0.3, 0.42, 0.54)):
    """Sub-pixel grid points: intersections of two lines fitted to nearby line-centre samples.

    For each grid point the incident edges are paired into its two lines (opposite edges); on
    each edge, line-centre samples (the darkness-weighted centroid across the line at
    ``fracs`` of the way to the neighbour) are taken, each line is fitted (total least
    squares) to the samples of its edges, and the grid point moves to the lines' intersection.
    Points with fewer than two lines, or that would move by more than 2 px, keep their
    skeleton position.

    Parameters
    ----------
    pos : numpy.ndarray, shape (J, 2)
        Skeleton grid points (px).
    adj : list of set
        Graph neighbours per point.
    darkness : numpy.ndarray, shape (H, W), float32
        Line darkness (black-hat) image.
    fracs : sequence of float
        Where along each edge to sample.

    Returns
    -------
    numpy.ndarray, shape (J, 2)
    """
    fr = np.asarray(fracs, dtype=float)
    src, dst, grp, acr, half = [], [], [], [], []
    n_groups = 0
    node_groups = -np.ones((len(pos), 2), dtype=int)
    quads = _pair_quads(pos, adj)
    if quads:                                  # degree-4 nodes, vectorized
        qv = np.array(sorted(quads))
        nb = np.array([sorted(adj[v]) for v in qv])
        pairs = np.array([quads[v] for v in qv])                     # (Q, 2, 2)
        vec = pos[nb] - pos[qv][:, None, :]                          # (Q, 4, 2)
        for gi in (0, 1):
            other = pairs[:, 1 - gi]
            ov = (vec[np.arange(len(qv)), other[:, 0]] - vec[np.arange(len(qv)), other[:, 1]]) / 2
            olen = np.linalg.norm(ov, axis=1)
            gid = n_groups + np.arange(len(qv))
            node_groups[qv, gi] = gid
            for e in (0, 1):
                src.append(qv)
                dst.append(nb[np.arange(len(qv)), pairs[:, gi, e]])
                grp.append(gid)
                acr.append(ov / np.maximum(olen, 1e-9)[:, None])
                half.append(np.clip(0.35 * olen, 1.5, 8.0))
            n_groups += len(qv)
    for v, nb in enumerate(adj):
        if len(nb) < 2 or v in quads:
            continue
        nb = sorted(nb)
        vec = pos[nb] - pos[v]
        groups = _pair(vec)
        if len(groups) < 2:
            continue
        for gi, g in enumerate(groups):
            other = groups[1 - gi]
            ov = vec[other[0]] if len(other) == 1 else (vec[other[0]] - vec[other[1]]) / 2.0
            olen = float(np.linalg.norm(ov))
            node_groups[v, gi] = n_groups
            src.append(np.full(len(g), v))
            dst.append(np.array([nb[i] for i in g]))
            grp.append(np.full(len(g), n_groups))
            acr.append(np.tile(ov / max(olen, 1e-9), (len(g), 1)))
            half.append(np.full(len(g), min(max(0.35 * olen, 1.5), 8.0)))
            n_groups += 1
    if not src:
        return pos
    src, dst, grp = np.concatenate(src), np.concatenate(dst), np.concatenate(grp)
    acr, half = np.concatenate(acr), np.concatenate(half)
    p0, p1 = pos[src], pos[dst]
    smp, ok = _profile_centres(darkness, p0, p1, fr, half, acr)
    g = np.repeat(grp, len(fr))[ok]
    smp = smp[ok]
    cnt = np.bincount(g, minlength=n_groups).astype(float)
    m = np.column_stack((np.bincount(g, smp[:, 0], n_groups), np.bincount(g, smp[:, 1], n_groups)))
    m /= np.maximum(cnt, 1)[:, None]
    d = smp - m[g]
    sxx = np.bincount(g, d[:, 0] ** 2, n_groups)
    syy = np.bincount(g, d[:, 1] ** 2, n_groups)
    sxy = np.bincount(g, d[:, 0] * d[:, 1], n_groups)
    ang = 0.5 * np.arctan2(2 * sxy, sxx - syy)          # direction of the fitted line
    t = np.column_stack((np.cos(ang), np.sin(ang)))
    out = pos.copy()
    has = np.all(node_groups >= 0, axis=1)
    v = np.flatnonzero(has)
    ga, gb = node_groups[v, 0], node_groups[v, 1]
    good = (cnt[ga] >= 2) & (cnt[gb] >= 2)
    v, ga, gb = v[good], ga[good], gb[good]
    # m_a + s t_a = m_b + u t_b
    ta, tb = t[ga], t[gb]
    det = ta[:, 0] * (-tb[:, 1]) - ta[:, 1] * (-tb[:, 0])
    rhs = m[gb] - m[ga]
    with np.errstate(divide='ignore', invalid='ignore'):
        s_ = (rhs[:, 0] * (-tb[:, 1]) - rhs[:, 1] * (-tb[:, 0])) / det
    x = m[ga] + s_[:, None] * ta
    fine = (np.abs(det) > 0.3) & np.all(np.isfinite(x), axis=1) \
        & (np.linalg.norm(x - pos[v], axis=1) < 2.0)
    out[v[fine]] = x[fine]
    return out


class _Model:
    """Lattice-to-image model of a face: affine until a homography is well posed."""

    def __init__(self, labels, q):
        labels = np.asarray(labels, dtype=float)
        self.H = None
        if len(labels) >= 8 and len(np.unique(labels[:, 0])) >= 3 \
                and len(np.unique(labels[:, 1])) >= 3:
            H, _ = cv2.findHomography(labels, q, 0)
            if H is not None and np.all(np.isfinite(H)):
                self.H = H
        if self.H is None:
            A = np.column_stack((labels, np.ones(len(labels))))
            M, *_ = np.linalg.lstsq(A, q, rcond=None)
            self.H = np.vstack((M.T, [0.0, 0.0, 1.0]))

    def __call__(self, labels):
        lab = np.asarray(labels, dtype=float).reshape(-1, 2)
        p = np.column_stack((lab, np.ones(len(lab)))) @ self.H.T
        return p[:, :2] / p[:, 2:3]

    def jacobians(self, labels):
        """``d q / d (k, l)`` (N, 2, 2) at labels (N, 2)."""
        h = self.H
        lab = np.asarray(labels, dtype=float).reshape(-1, 2)
        x = np.column_stack((lab, np.ones(len(lab))))
        w = x @ h[2]
        q = (x @ h[:2].T) / w[:, None]
        return (h[None, :2, :2] - q[:, :, None] * h[None, 2, :2][:, None, :]) / w[:, None, None]


def _seed_order(q, nbr, deg, score):
    """Seeds for face growing, best first: interior nodes whose cross is most regular.

    A seed must have 4 neighbours, most of which have 4 as well (``score >= 16``). Its
    regularity is ``(|e_a+ + e_a-| + |e_b+ + e_b-|) / mean |e|`` over its two pairs of
    opposite edges: zero for an affine lattice, small under perspective, large where the
    lattice bends at a crease or where an edge is spurious.
    """
    cand = np.flatnonzero((deg == 4) & (score >= 16))
    if len(cand) == 0:
        return cand
    vec = q[nbr[cand, :4]] - q[cand][:, None, :]
    ang = np.arctan2(vec[..., 1], vec[..., 0])
    order = np.argsort(ang, axis=1)
    v = np.take_along_axis(vec, order[..., None], axis=1)
    irr = (np.linalg.norm(v[:, 0] + v[:, 2], axis=1) + np.linalg.norm(v[:, 1] + v[:, 3], axis=1)) \
        / np.maximum(np.mean(np.linalg.norm(v, axis=2), axis=1), 1e-9)
    return cand[np.argsort(irr - 0.01 * score[cand], kind='stable')]


def _key(lab):
    """Integer key of labels (N, 2) (|k|, |l| < 2^20)."""
    lab = np.asarray(lab, dtype=np.int64).reshape(-1, 2)
    return (lab[:, 0] << 21) + lab[:, 1]


def _grow(seed, pos, nbr, free, tol):
    """Grow one face from ``seed``; returns ``(nodes (N,), labels (N, 2))`` (empty if unusable).

    ``nbr`` (J, D) holds each node's neighbours, padded with -1.
    """
    empty = (np.zeros(0, int), np.zeros((0, 2), int))
    nb = nbr[seed][nbr[seed] >= 0]
    nb = nb[free[nb]]
    if len(nb) != 4:
        return empty
    vec = pos[nb] - pos[seed]
    u = vec / np.linalg.norm(vec, axis=1, keepdims=True)
    i1 = 1 + int(np.argmin(u[1:] @ u[0]))
    rest = [i for i in range(1, 4) if i != i1]
    if u[0] @ u[i1] > -0.8 or u[rest[0]] @ u[rest[1]] > -0.8:
        return empty
    a = (vec[0] - vec[i1]) / 2.0
    b = (vec[rest[0]] - vec[rest[1]]) / 2.0
    if abs(a[0] * b[1] - a[1] * b[0]) < 0.2 * np.linalg.norm(a) * np.linalg.norm(b):
        return empty
    J_all = len(pos)
    member = np.zeros(J_all, dtype=bool)
    lab = np.zeros((J_all, 2), dtype=np.int64)
    init = [seed, nb[0], nb[i1], nb[rest[0]], nb[rest[1]]]
    lab[init] = [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)]
    member[init] = True
    taken = set(_key(lab[init]).tolist())
    frontier = np.array(init)
    wave = 0
    fitted = 0
    while len(frontier):
        n_mem = int(member.sum())
        if wave < 3 or n_mem > 1.5 * fitted:      # refit when the face has grown enough
            nodes = np.flatnonzero(member)
            model = _Model(lab[nodes], pos[nodes])
            fitted = n_mem
        wave_tol = tol * (2.0 if wave < 2 else 1.0)
        uu = np.repeat(frontier, nbr.shape[1])
        vv = nbr[frontier].ravel()
        ok = vv >= 0
        uu, vv = uu[ok], vv[ok]
        ok = free[vv] & ~member[vv]
        uu, vv = uu[ok], vv[ok]
        if len(uu) == 0:
            break
        Jm = model.jacobians(lab[uu])                                    # (P, 2, 2)
        det = Jm[:, 0, 0] * Jm[:, 1, 1] - Jm[:, 0, 1] * Jm[:, 1, 0]
        dq = pos[vv] - pos[uu]
        with np.errstate(divide='ignore', invalid='ignore'):
            dl = np.column_stack((Jm[:, 1, 1] * dq[:, 0] - Jm[:, 0, 1] * dq[:, 1],
                                  -Jm[:, 1, 0] * dq[:, 0] + Jm[:, 0, 0] * dq[:, 1])) / det[:,
                                                                                           None]
        step = np.round(dl)
        ok = np.all(np.isfinite(dl), axis=1) & np.all(np.abs(dl - step) <= 0.3, axis=1) \
            & (np.count_nonzero(step, axis=1) == 1) & (np.max(np.abs(step), axis=1) <= 2)
        uu, vv, step = uu[ok], vv[ok], step[ok].astype(np.int64)
        lv = lab[uu] + step
        keys = _key(lv)
        ok = ~np.isin(keys, np.fromiter(taken, dtype=np.int64, count=len(taken)))
        uu, vv, lv, keys = uu[ok], vv[ok], lv[ok], keys[ok]
        r = np.linalg.norm(pos[vv] - model(lv), axis=1)
        ok = r < wave_tol
        vv, lv, keys, r = vv[ok], lv[ok], keys[ok], r[ok]
        order = np.argsort(r, kind='stable')
        vv, lv, keys = vv[order], lv[order], keys[order]
        _, first_v = np.unique(vv, return_index=True)
        sel = np.zeros(len(vv), dtype=bool)
        sel[first_v] = True
        _, first_k = np.unique(np.where(sel, keys, -1 - np.arange(len(keys))), return_index=True)
        sel2 = np.zeros(len(vv), dtype=bool)
        sel2[first_k] = True
        sel &= sel2
        frontier = vv[sel]
        member[frontier] = True
        lab[frontier] = lv[sel]
        taken.update(keys[sel].tolist())
        wave += 1
    # Release members far from the final homography (refit after releasing).
    for _ in range(3):
        nodes = np.flatnonzero(member)
        model = _Model(lab[nodes], pos[nodes])
        bad = np.linalg.norm(pos[nodes] - model(lab[nodes]), axis=1) > tol
        if not np.any(bad):
            break
        member[nodes[bad]] = False
        if member.sum() < 5:
            return empty
    nodes = np.flatnonzero(member)
    return nodes, lab[nodes].astype(int)


_SIGNED_PERMS = [np.array(m) for m in (
    ((1, 0), (0, 1)), ((-1, 0), (0, 1)), ((1, 0), (0, -1)), ((-1, 0), (0, -1)),
    ((0, 1), (1, 0)), ((0, -1), (1, 0)), ((0, 1), (-1, 0)), ((0, -1), (-1, 0)))]


def _merge_faces(grown, q, nbr, tol):
    """Merge grown faces that are pieces of one lattice homography (a face split by a gap).

    Two faces joined by a graph edge are merged when the second's labels, mapped into the
    first's frame (signed axis permutation from the models' Jacobians, offset from the
    joining edge), give a union that one homography fits within ``tol`` everywhere.
    """
    grown = [(np.asarray(n), np.asarray(lab)) for n, lab in grown]
    models = {}

    def model_of(i):
        key = (i, len(grown[i][0]), int(grown[i][0][0]))
        if key not in models:
            models[key] = _Model(grown[i][1], q[grown[i][0]])
        return models[key]
    changed = True
    while changed and len(grown) > 1:
        changed = False
        owner = -np.ones(len(q), dtype=int)
        for fi, (n, _) in enumerate(grown):
            owner[n] = fi
        for a in range(len(grown)):
            na, la = grown[a]
            if len(na) < 5:
                continue
            ma = model_of(a)
            # Edges from face a to other faces.
            nb = nbr[na]
            ow = np.where(nb >= 0, owner[np.maximum(nb, 0)], -1)
            others = {int(b) for b in np.unique(ow) if b >= 0 and b != a}
            for b in sorted(others):
                nbn, lb = grown[b]
                if len(nbn) < 3:
                    continue
                rows, cols = np.nonzero(ow == b)
                u, v = na[rows[0]], nb[rows[0], cols[0]]
                lu = la[rows[0]]
                J = ma.jacobians([lu])[0]
                try:
                    step = np.round(np.linalg.solve(J, q[v] - q[u])).astype(int)
                except np.linalg.LinAlgError:
                    continue
                lv_a = lu + step
                lv_b = lb[int(np.flatnonzero(nbn == v)[0])]
                if len(lb) >= 5:
                    Jb = model_of(b).jacobians([lv_b])[0]
                    Ja = ma.jacobians([lv_a])[0]
                    P = min(_SIGNED_PERMS, key=lambda M: np.linalg.norm(Ja @ M - Jb))
                else:
                    P = np.eye(2, dtype=int)
                mapped = lb @ P.T + (lv_a - P @ lv_b)
                if len(set(map(tuple, mapped.tolist())) & set(map(tuple, la.tolist()))):
                    continue
                labels = np.vstack((la, mapped))
                nodes = np.concatenate((na, nbn))
                m = _Model(labels, q[nodes])
                if np.max(np.linalg.norm(q[nodes] - m(labels), axis=1)) < tol:
                    grown[a] = (nodes, labels)
                    del grown[b]
                    changed = True
                    break
            if changed:
                break
    return grown


def _profile_centres(darkness, p0, p1, fracs, half, across=None):
    """Sub-pixel centres of a dark line between grid points ``p0``, ``p1`` (px, arrays (E, 2)).

    At ``fracs`` of the way from ``p0`` to ``p1`` the darkness is sampled along ``across``
    (E, 2) unit directions (default: perpendicular to the edge) over ``+-half`` (E,) px, and
    the darkness-weighted centroid (minimum subtracted) is taken, twice. Sampling parallel to
    the *other* family's lines keeps the profile off the crossing lines in a skewed lattice;
    the centroid of an oblique cut through a symmetric line still lies on its centre line.

    Returns samples (E * len(fracs), 2) px and a validity mask.
    """
    d = p1 - p0
    L = np.linalg.norm(d, axis=1, keepdims=True)
    t = d / np.maximum(L, 1e-9)
    nrm = np.column_stack((-t[:, 1], t[:, 0])) if across is None else np.asarray(across, float)
    base = (p0[:, None, :] + fracs[None, :, None] * d[:, None, :]).reshape(-1, 2)
    nrm = np.repeat(nrm, len(fracs), axis=0)
    half = np.repeat(half, len(fracs))
    offs = np.linspace(-1.0, 1.0, 13)
    centre = np.zeros(len(base))
    valid = np.ones(len(base), dtype=bool)
    for _ in range(2):
        s = centre[:, None] + offs[None, :] * half[:, None]                 # (P, 13)
        pts = base[:, None, :] + s[..., None] * nrm[:, None, :]
        mx = pts[..., 0].astype(np.float32)
        my = pts[..., 1].astype(np.float32)
        w = cv2.remap(darkness, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        w = np.maximum(w - w.min(axis=1, keepdims=True), 0.0)
        tot = w.sum(axis=1)
        valid &= tot > 1e-6
        centre = np.where(valid, (w * s).sum(axis=1) / np.maximum(tot, 1e-9), centre)
    valid &= np.abs(centre) < 0.6 * half
    return base + centre[:, None] * nrm, valid


def fit_line(points, reject=3.0):
    """Total-least-squares line ``(a, b, c)``, ``a^2 + b^2 = 1``, through points (N, 2).

    One pass of rejection drops points farther than ``reject`` times the rms distance
    (when N > 4). Returns ``(line (3,), rms, n_used, spread, centre (2,))`` with ``spread``
    the sum of squared positions of the used points along the line about their centroid
    ``centre``.
    """
    P = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(P) < 2:
        raise IlcValueError(f'a line needs at least 2 points; got {len(P)}')
    keep = np.ones(len(P), dtype=bool)
    for _ in range(2):
        c = P[keep].mean(axis=0)
        _, _, vt = np.linalg.svd(P[keep] - c, full_matrices=False)
        nrm = vt[-1]
        line = np.array([nrm[0], nrm[1], -nrm @ c])
        dist = np.abs(P @ nrm + line[2])
        rms = float(np.sqrt(np.mean(dist[keep] ** 2)))
        if len(P) <= 4 or rms == 0:
            break
        new = dist <= max(reject * rms, 1e-12)
        if np.array_equal(new, keep) or new.sum() < 3:
            break
        keep = new
    along = (P[keep] - P[keep].mean(axis=0)) @ np.array([-line[1], line[0]])
    return line, rms, int(keep.sum()), float(along @ along), P[keep].mean(axis=0)


LINE_SIGMA_FLOOR_PX = 0.05   # least residual assumed for a line's direction error (px)


def rectify(face, min_points=2, scale=1600.0):
    """Fit every line of a face (its grid points and samples); returns ``face`` with ``lines``.

    Parameters
    ----------
    face : FaceGrid
        Labels, points and samples.
    min_points : int
        Fewest grid points (not samples) a line needs.
    scale : float
        Pixels per normalized unit (``fx``), for the residual floor.

    Returns
    -------
    FaceGrid
        A copy with ``lines``, ``line_sigma`` and ``line_centre`` filled.
    """
    lines, sig, cen = {}, {}, {}
    for axis in (0, 1):
        for idx in np.unique(face.labels[:, axis]):
            on = face.labels[:, axis] == idx
            if on.sum() < min_points:
                continue
            smp = face.samples[(face.sample_axis == axis) & (face.sample_index == idx)]
            pts = np.vstack((face.points[on], smp))
            if len(pts) < 3:
                continue
            line, rms, n_used, spread, centre = fit_line(pts)
            dof = max(n_used - 2, 1)
            sigma = max(rms * np.sqrt(n_used / dof), LINE_SIGMA_FLOOR_PX / scale)
            key = (axis, int(idx))
            lines[key] = line
            sig[key] = sigma / np.sqrt(max(spread, 1e-30))
            cen[key] = centre - (centre @ line[:2] + line[2]) * line[:2]
    return replace(face, lines=lines, line_sigma=sig, line_centre=cen)


def extract_grid(image, camera, settings=None):
    """Run the whole image pipeline (module docstring) on a mono8 image.

    Parameters
    ----------
    image : numpy.ndarray, shape (H, W), uint8
        The projector-lit image (mono8; matching ``camera``'s size).
    camera : PinholeCamera
        Intrinsics (for undistorted normalized coordinates).
    settings : dict, optional
        Pipeline settings of :mod:`.settings`.

    Returns
    -------
    GridResult
        Faces largest first.

    Raises
    ------
    IlcDimensionError
        Not a 2-D image, or its size differs from the camera's.
    IlcValueError
        Not uint8.
    GridNotFound
        No line pixels, no grid points or no face.
    """
    s = merge_settings(settings)
    img = np.asarray(image)
    if img.ndim != 2:
        raise IlcDimensionError(f'image must be mono8, 2-D (H, W); got shape {img.shape}')
    if img.dtype != np.uint8:
        raise IlcValueError(f'image must be mono8 (uint8); got dtype {img.dtype}')
    if img.shape != (camera.height, camera.width):
        raise IlcDimensionError(f'image is {img.shape[1]}x{img.shape[0]} but the camera is '
                                f'{camera.width}x{camera.height}')
    times = {}
    t0 = time.perf_counter()
    smooth, dark = line_darkness(img, s)
    mask = line_mask(dark, s)
    n_line = int(mask.sum())
    times['threshold'] = time.perf_counter() - t0
    if n_line == 0:
        raise GridNotFound(f'no grid line pixels: no local line contrast above min_contrast '
                           f'= {s["min_contrast"]} grey levels')
    t0 = time.perf_counter()
    skel = prune(thin(mask), s['prune'])
    times['thinning'] = time.perf_counter() - t0
    t0 = time.perf_counter()
    pos_px, edges = _graph(skel)
    if len(pos_px) < 5 or len(edges) < 4:
        raise GridNotFound(f'too few grid points: {len(pos_px)} junctions and {len(edges)} '
                           f'edges in {n_line} line pixels')
    pos_px, adj = _clean_graph(pos_px, edges)
    deg = np.array([len(a) for a in adj])
    pos_px = refine_junctions(pos_px, adj, dark)
    times['grid_points'] = time.perf_counter() - t0
    t0 = time.perf_counter()
    pos_n = camera.normalize(pos_px)
    q = pos_n * camera.fx                    # undistorted, pixel-scaled: tolerances in px
    free = np.ones(len(q), dtype=bool)
    deg_max = max(1, int(deg.max()))
    nbr = -np.ones((len(q), deg_max), dtype=int)
    for v, nb in enumerate(adj):
        nbr[v, :len(nb)] = sorted(nb)
    score = deg + np.where(nbr >= 0, deg[np.maximum(nbr, 0)], 0).sum(axis=1)
    order = _seed_order(q, nbr, deg, score)
    rejected, faces, grown = [], [], []
    for seed in order:
        if not free[seed]:
            continue
        nodes, labels = _grow(int(seed), q, nbr, free, s['face_tolerance_px'])
        if len(nodes) == 0:
            continue
        free[nodes] = False
        grown.append((nodes, labels))
    grown = _merge_faces(grown, q, nbr, s['face_tolerance_px'])
    for nodes, labels in grown:
        if len(nodes) < s['min_points']:
            if len(nodes) >= 6:
                rejected.append(f'face with {len(nodes)} grid points < min_points '
                                f'{s["min_points"]}')
            continue
        labels = labels - labels.min(axis=0)
        model = _Model(labels, q[nodes])
        rms = float(np.sqrt(np.mean(np.sum((q[nodes] - model(labels)) ** 2, axis=1))))
        faces.append(_face_with_samples(labels, pos_px[nodes], pos_n[nodes], nodes, nbr,
                                        dark, camera, s, rms))
    times['faces'] = time.perf_counter() - t0
    faces = [f for f in faces if f is not None]
    out = []
    for f in faces:
        n_lines = [len(f.line_keys(0)), len(f.line_keys(1))]
        if min(n_lines) < s['min_lines']:
            rejected.append(f'face with {len(f.labels)} grid points has {n_lines} rectified '
                            f'lines per family < min_lines {s["min_lines"]}')
            continue
        out.append(f)
    out.sort(key=lambda f: -len(f.labels))
    return GridResult(out, pos_px, int(sum(deg) // 2), rejected, n_line, times, dark)


def _face_with_samples(labels, px, pn, nodes, nbr, dark, camera, s, rms):
    """Build a FaceGrid with line-centre samples along its edges and rectified lines."""
    n_smp = int(s['samples_per_edge'])
    samples = np.zeros((0, 2))
    s_axis = np.zeros(0, int)
    s_index = np.zeros(0, int)
    if n_smp > 0:
        local = -np.ones(len(nbr), dtype=int)
        local[nodes] = np.arange(len(nodes))
        ii = np.repeat(np.arange(len(nodes)), nbr.shape[1])
        ww = nbr[nodes].ravel()
        jj = np.where(ww >= 0, local[np.maximum(ww, 0)], -1)
        keep = jj > ii
        ii, jj = ii[keep], jj[keep]
        dl = labels[jj] - labels[ii]
        keep = np.abs(dl).sum(axis=1) == 1
        ii, jj, dl = ii[keep], jj[keep], dl[keep]
        moving = np.where(dl[:, 0] != 0, 0, 1)      # the edge lies on a line of the other axis
        ax = 1 - moving
        ix = labels[ii, ax]
        p0, p1 = px[ii], px[jj]
        if len(p0):
            # Mean step vectors of the two label axes (affine fit), for the profile direction.
            A, *_ = np.linalg.lstsq(np.column_stack((labels, np.ones(len(labels)))), px,
                                    rcond=None)
            step = A[:2]                                   # rows: d px / d k, d px / d l
            other = step[ax]                               # the other family's direction
            olen = np.linalg.norm(other, axis=1)
            across = other / np.maximum(olen, 1e-9)[:, None]
            half = np.clip(0.35 * olen, 1.5, 8.0)
            fracs = 0.3 + 0.4 * (np.arange(n_smp) + 0.5) / n_smp
            smp_px, ok = _profile_centres(dark, p0, p1, fracs, half, across)
            samples = camera.normalize(smp_px[ok])
            s_axis = np.repeat(ax, n_smp)[ok]
            s_index = np.repeat(ix, n_smp)[ok]
    face = FaceGrid(labels, px.copy(), pn.copy(), samples, s_axis, s_index, {}, {}, {}, rms)
    return rectify(face, scale=camera.fx)


def perturb(face, sigma_px, rng, camera):
    """Return a copy of a face whose grid points carry Gaussian noise, without line samples.

    Parameters
    ----------
    face : FaceGrid
        A face from :func:`extract_grid`.
    sigma_px : float
        Standard deviation of the noise added to each pixel coordinate (px).
    rng : numpy.random.Generator
        Noise source.
    camera : PinholeCamera
        For the normalized coordinates.

    Returns
    -------
    FaceGrid
        Lines re-rectified from the noisy grid points alone.
    """
    if not (np.isfinite(sigma_px) and sigma_px >= 0):
        raise IlcValueError(f'sigma_px must be finite and >= 0; got {sigma_px}')
    px = face.pixels + rng.normal(0.0, sigma_px, face.pixels.shape)
    out = replace(face, pixels=px, points=camera.normalize(px), samples=np.zeros((0, 2)),
                  sample_axis=np.zeros(0, int), sample_index=np.zeros(0, int), lines={},
                  line_sigma={}, line_centre={})
    return rectify(out, scale=camera.fx)
