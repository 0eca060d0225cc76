"""One face's lattice (:class:`FaceGrid`): line-centre samples, rectified lines, noise.

Step 5 of :mod:`.grid`. **Rectification.** Line-centre samples between adjacent grid points
(intensity centroids of ``B`` across the line, ``samples_per_edge`` per edge) and the grid
points of each line are fitted with one straight line in undistorted normalized coordinates
(total least squares, one pass of 3-sigma rejection). The rectified grid points are the
intersections of the rectified lines.

Coordinates: ``pixels`` are image pixels; ``points``, ``samples`` and ``lines`` are undistorted
normalized coordinates (``x = X/Z``), ``lines[(axis, index)] = (a, b, c)`` with
``a x + b y + c = 0`` and ``a^2 + b^2 = 1``. A line of axis 0 holds the grid points of one
``k`` (it is the image of one sheet of the family indexed by ``k``).
"""

from dataclasses import dataclass, field, replace

import numpy as np

from ilc_ros.core.errors import IlcValueError
from ilc_ros.systems.tseng1991.core.stripes import profile_centres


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

    def flip(self, axis, lines=True):
        """Return a copy with the labels of ``axis`` negated (lines and samples follow).

        With ``lines`` false the copy has no rectified lines (empty dicts): for a caller that
        carries the line arrays itself (:func:`flip_line_array`).
        """
        lab = self.labels.copy()
        lab[:, axis] *= -1
        idx = self.sample_index.copy()
        idx[self.sample_axis == axis] *= -1
        if not lines:
            return replace(self, labels=lab, sample_index=idx, lines={}, line_sigma={},
                           line_centre={})
        lines = {(a, -i if a == axis else i): v for (a, i), v in self.lines.items()}
        sig = {(a, -i if a == axis else i): v for (a, i), v in self.line_sigma.items()}
        cen = {(a, -i if a == axis else i): v for (a, i), v in self.line_centre.items()}
        return replace(self, labels=lab, sample_index=idx, lines=lines, line_sigma=sig,
                       line_centre=cen)


def flip_line_array(arrays):
    """:meth:`FaceGrid.line_array` of an axis after :meth:`FaceGrid.flip` of that axis.

    The indices negated, so their sorted order reversed; each line's values unchanged.
    """
    keys, L, S, C = arrays
    return -keys[::-1], L[::-1].copy(), S[::-1].copy(), C[::-1].copy()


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


_KEY_SPAN = 1 << 32          # (axis, index) -> axis * _KEY_SPAN + index (|index| < 2^31)


def _group_fit(P, g, keep, G, direction=True):
    """Per group of ``g`` (kept points only): counts, centroids and TLS line normals."""
    w = keep.astype(float)
    cnt = np.bincount(g, w, G)
    c = np.column_stack((np.bincount(g, w * P[:, 0], G), np.bincount(g, w * P[:, 1], G))) \
        / np.maximum(cnt, 1)[:, None]
    if not direction:
        return cnt, c, None
    d = P - c[g]
    sxx = np.bincount(g, w * d[:, 0] ** 2, G)
    syy = np.bincount(g, w * d[:, 1] ** 2, G)
    sxy = np.bincount(g, w * d[:, 0] * d[:, 1], G)
    ang = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)        # direction of the line
    return cnt, c, np.column_stack((-np.sin(ang), np.cos(ang)))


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
    return rectify_many([face], min_points, scale)[0]


_FACE_SPAN = 1 << 34         # face * _FACE_SPAN + line key: the faces' lines in one sort


def rectify_many(faces, min_points=2, scale=1600.0):
    """:func:`rectify` of several faces at once (each line its own group: the same fits)."""
    if not faces:
        return []
    # Every line at once (grouped moments; the same fit as :func:`fit_line`, line by line).
    pts, gkey, grid_pt = [], [], []
    for fi, face in enumerate(faces):
        lab = np.asarray(face.labels, dtype=np.int64).reshape(-1, 2)
        smp_key = face.sample_axis.astype(np.int64) * _KEY_SPAN + face.sample_index
        for axis in (0, 1):
            pts.append(face.points)
            gkey.append(fi * _FACE_SPAN + axis * _KEY_SPAN + lab[:, axis])
            grid_pt.append(np.ones(len(lab), dtype=bool))
        pts.append(face.samples.reshape(-1, 2))
        gkey.append(fi * _FACE_SPAN + smp_key)
        grid_pt.append(np.zeros(len(smp_key), dtype=bool))
    keys_all = np.concatenate(gkey)
    P = np.vstack(pts)
    uniq, g = np.unique(keys_all, return_inverse=True)
    G = len(uniq)
    if G == 0:
        return [replace(f, lines={}, line_sigma={}, line_centre={}) for f in faces]
    n_grid = np.bincount(g[np.concatenate(grid_pt)], minlength=G)
    n_all = np.bincount(g, minlength=G)
    ok_g = (n_grid >= min_points) & (n_all >= 3)
    keep = ok_g[g]
    done = ~ok_g
    line = np.zeros((G, 3))
    for _ in range(2):
        cnt, c, nrm = _group_fit(P, g, keep, G)
        ln = np.column_stack((nrm, -(nrm[:, 0] * c[:, 0] + nrm[:, 1] * c[:, 1])))
        line = np.where(done[:, None], line, ln)
        lg = line[g]          # (the products summed by column: NumPy reduces a 2-axis slowly)
        dist = np.abs((P[:, 0] * lg[:, 0] + P[:, 1] * lg[:, 1]) + lg[:, 2])
        rms = np.sqrt(np.bincount(g, np.where(keep, dist ** 2, 0.0), G) / np.maximum(cnt, 1))
        if _ == 0:
            rms_out = rms.copy()
        else:
            rms_out = np.where(done, rms_out, rms)
        done = done | (n_all <= 4) | (rms == 0)
        new = dist <= np.maximum(3.0 * rms, 1e-12)[g]
        changed = np.bincount(g, new != keep, G) > 0
        enough = np.bincount(g, new, G) >= 3
        upd = ~done & changed & enough
        done = done | ~upd
        keep = np.where(upd[g], new, keep)
        if np.all(done):
            break
    cnt, c, _n = _group_fit(P, g, keep, G, direction=False)
    t = np.column_stack((-line[:, 1], line[:, 0]))
    cg, tg = c[g], t[g]
    along = (P[:, 0] - cg[:, 0]) * tg[:, 0] + (P[:, 1] - cg[:, 1]) * tg[:, 1]
    spread = np.bincount(g, np.where(keep, along ** 2, 0.0), G)
    dof = np.maximum(cnt - 2, 1)
    sigma = np.maximum(rms_out * np.sqrt(cnt / dof), LINE_SIGMA_FLOOR_PX / scale)
    sg = sigma / np.sqrt(np.maximum(spread, 1e-30))
    ctr = c - ((c[:, 0] * line[:, 0] + c[:, 1] * line[:, 1]) + line[:, 2])[:, None] \
        * line[:, :2]
    out = [({}, {}, {}) for _ in faces]
    fid = (uniq + _FACE_SPAN // 2) // _FACE_SPAN          # (a line key lies within +-2^33)
    rel = uniq - fid * _FACE_SPAN
    for j, f, k in zip(np.flatnonzero(ok_g).tolist(), fid[ok_g].tolist(), rel[ok_g].tolist()):
        key = (k // _KEY_SPAN, k % _KEY_SPAN)
        if key[1] >= _KEY_SPAN // 2:
            key = (key[0] + 1, key[1] - _KEY_SPAN)
        lines, sig, cen = out[f]
        lines[key] = line[j].copy()
        sig[key] = float(sg[j])
        cen[key] = ctr[j].copy()
    return [replace(f, lines=lines, line_sigma=sig, line_centre=cen)
            for f, (lines, sig, cen) in zip(faces, out)]


def _edge_profiles(labels, px, nodes, nbr, n_smp):
    """Where one face's line-centre samples are taken: its edges between adjacent labels.

    Returns ``(p0, p1, half, across, ax, ix)`` for :func:`.stripes.profile_centres` and the
    line (axis, index) of each edge, or None without edges.
    """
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
    if not len(p0):
        return None
    # Mean step vectors of the two label axes (affine fit), for the profile direction.
    A, *_ = np.linalg.lstsq(np.column_stack((labels, np.ones(len(labels)))), px, rcond=None)
    step = A[:2]                                   # rows: d px / d k, d px / d l
    other = step[ax]                               # the other family's direction
    olen = np.linalg.norm(other, axis=1)
    across = other / np.maximum(olen, 1e-9)[:, None]
    half = np.clip(0.35 * olen, 1.5, 8.0)
    return p0, p1, half, across, ax, ix


def faces_with_samples(items, nbr, dark, camera, s):
    """:func:`face_with_samples` of several faces, their line profiles sampled in one call.

    ``items``: per face ``(labels, px, pn, nodes, rms)``. The profiles are independent (each
    sample its own column of :func:`.stripes.profile_centres`): the same samples as face by
    face, with one call's overhead.
    """
    n_smp = int(s['samples_per_edge'])
    edges = [_edge_profiles(lab, px, nodes, nbr, n_smp) if n_smp > 0 else None
             for lab, px, _, nodes, _ in items]
    have = [e for e in edges if e is not None]
    if have:
        fracs = 0.3 + 0.4 * (np.arange(n_smp) + 0.5) / n_smp
        smp_px, ok = profile_centres(dark, np.concatenate([e[0] for e in have]),
                                     np.concatenate([e[1] for e in have]), fracs,
                                     np.concatenate([e[2] for e in have]),
                                     np.concatenate([e[3] for e in have]))
        smp_n = camera.normalize(smp_px)
    out, at = [], 0
    for (labels, px, pn, _, rms), e in zip(items, edges):
        samples = np.zeros((0, 2))
        s_axis = np.zeros(0, int)
        s_index = np.zeros(0, int)
        if e is not None:
            sl = slice(at, at + n_smp * len(e[0]))
            at = sl.stop
            okf = ok[sl]
            samples = smp_n[sl][okf]
            s_axis = np.repeat(e[4], n_smp)[okf]
            s_index = np.repeat(e[5], n_smp)[okf]
        out.append(FaceGrid(labels, px.copy(), pn.copy(), samples, s_axis, s_index, {}, {},
                            {}, rms))
    return rectify_many(out, scale=camera.fx)


def face_with_samples(labels, px, pn, nodes, nbr, dark, camera, s, rms):
    """Build a FaceGrid with line-centre samples along its edges and rectified lines."""
    return faces_with_samples([(labels, px, pn, nodes, rms)], nbr, dark, camera, s)[0]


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
