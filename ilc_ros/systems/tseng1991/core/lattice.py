"""Lattice labels and faces: which grid points lie on one planar face, and their labels.

Step 4 of :mod:`.grid`. A planar face images the lattice of sheet intersections through one
homography ``(k, l) -> image``; at a crease the lattice bends. Faces are grown from interior
seeds along graph edges: a neighbour's label step is the rounded solution of
``dq = J(k, l) dlabel`` with ``J`` the Jacobian of the face's current model (affine, then its
homography refitted as the face grows), and it joins if it lies within ``face_tolerance_px`` of
the model's prediction; members farther than that from the final homography are released.
Pieces of one lattice (split where grid points are missing) are merged when one homography fits
their union. Labels are relative to each face (an unknown offset per axis).
"""

import math

import cv2
import numpy as np

from ilc_ros.systems.tseng1991.core.junctions import neighbour_table


def _dist(a, b):
    """Row distances of two (N, 2) arrays: ``np.linalg.norm(a - b, axis=1)``, the same numbers.

    (Two columns, not a reduction over the short last axis, which NumPy runs slowly.)
    """
    d = a - b
    x, y = d[:, 0], d[:, 1]
    return np.sqrt(x * x + y * y)


def _interior(x):
    """Whether some value of ``x`` (N,) lies strictly between its extremes."""
    lo, hi = x.min(), x.max()
    return bool(((x > lo) & (x < hi)).any())


class LatticeModel:
    """Lattice-to-image model of a face: affine until a homography is well posed."""

    def __init__(self, labels, q):
        labels = np.asarray(labels, dtype=float)
        self.H = None
        # At least three distinct labels per axis: some label strictly between its extremes.
        if len(labels) >= 8 and _interior(labels[:, 0]) and _interior(labels[:, 1]):
            H, _ = cv2.findHomography(labels, q, 0)
            if H is not None and np.isfinite(H).all():
                self.H = H
        if self.H is None:
            A = np.column_stack((labels, np.ones(len(labels))))
            M, *_ = np.linalg.lstsq(A, q, rcond=None)
            self.H = np.vstack((M.T, [0.0, 0.0, 1.0]))

    def __call__(self, labels):
        lab = np.asarray(labels, dtype=float).reshape(-1, 2)
        p = np.column_stack((lab, np.ones(len(lab)))) @ self.H.T
        return p[:, :2] / p[:, 2:3]

    def jacobian_at(self, k, m):
        """``d q / d (k, l)`` at one label ``(k, m)``, as tuples ``((j00, j01), (j10, j11))``."""
        (h00, h01, h02), (h10, h11, h12), (h20, h21, h22) = self.H.tolist()
        w = h20 * k + h21 * m + h22
        qx = (h00 * k + h01 * m + h02) / w
        qy = (h10 * k + h11 * m + h12) / w
        return (((h00 - qx * h20) / w, (h01 - qx * h21) / w),
                ((h10 - qy * h20) / w, (h11 - qy * h21) / w))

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


def _grow(seed, pos, nbr, free, tol, pos_l=None, nbr_l=None):
    """Grow one face from ``seed``: ``(nodes (N,), labels (N, 2), model)`` (empty if unusable).

    ``nbr`` (J, D) holds each node's neighbours, padded with -1; ``pos_l`` and ``nbr_l`` are
    the same as Python lists (``pos.tolist()``, each node's valid neighbours in order), built
    once per image by :func:`grow_faces`. The waves run in plain Python: a face's frontier is
    a few dozen candidates, for which NumPy's per-call overhead dominated (as it does over the
    waves of the largest face, measured). ``model`` is the :class:`LatticeModel` of exactly
    the returned points (None if the last fit was not).
    """
    empty = (np.zeros(0, int), np.zeros((0, 2), int), None)
    if pos_l is None:
        pos_l = pos.tolist()
    if nbr_l is None:
        nbr_l = [[int(v) for v in row if v >= 0] for row in nbr]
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
    avail = free.tolist()              # free and not yet a member of this face
    init = [seed, int(nb[0]), int(nb[i1]), int(nb[rest[0]]), int(nb[rest[1]])]
    lab = dict(zip(init, [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)]))
    for v in init:
        avail[v] = False
    taken = set(lab.values())
    # The members' labels also as an array (J, 2), filled a wave at a time from flat lists.
    lab_a = np.zeros((len(pos), 2), dtype=np.int64)
    new_v, new_k, new_l = [], [], []
    frontier = init
    for v in init:
        new_v.append(v)
        new_k.append(lab[v][0])
        new_l.append(lab[v][1])
    wave = 0
    fitted = 0
    sqrt, rnd, isfinite = math.sqrt, round, math.isfinite
    while frontier:
        n_mem = len(lab)
        if wave < 3 or n_mem > 1.5 * fitted:      # refit when the face has grown enough
            if new_v:
                lab_a[new_v, 0] = new_k
                lab_a[new_v, 1] = new_l
                new_v, new_k, new_l = [], [], []
            nodes = np.array(sorted(lab), dtype=np.int64)
            model = LatticeModel(lab_a[nodes], pos[nodes])
            fitted = n_mem
            (h00, h01, h02), (h10, h11, h12), (h20, h21, h22) = model.H.tolist()
        wave_tol = tol * (2.0 if wave < 2 else 1.0)
        # Per candidate node only its best (least residual, then first found) proposal can
        # join (the rest are skipped once it is seen): keep that one, (r, order, label). A
        # node proposed again with the same label has the same residual (the model is the
        # wave's), so only a different label is evaluated.
        best = {}
        order = 0
        for uu in frontier:
            ku, lu = lab[uu]
            pux, puy = pos_l[uu]
            w = h20 * ku + h21 * lu + h22
            if w == 0.0:
                continue
            qx = (h00 * ku + h01 * lu + h02) / w
            qy = (h10 * ku + h11 * lu + h12) / w
            j00 = (h00 - qx * h20) / w
            j01 = (h01 - qx * h21) / w
            j10 = (h10 - qy * h20) / w
            j11 = (h11 - qy * h21) / w
            det = j00 * j11 - j01 * j10
            if det == 0.0 or not isfinite(det):
                continue
            for vv in nbr_l[uu]:
                if not avail[vv]:
                    continue
                pvx, pvy = pos_l[vv]
                dqx, dqy = pvx - pux, pvy - puy
                d0 = (j11 * dqx - j01 * dqy) / det
                d1 = (-j10 * dqx + j00 * dqy) / det
                # |step| <= 2 within 0.3 means |d| <= 2.3 (false for NaN, as is '>' below).
                if not (-2.3 <= d0 <= 2.3 and -2.3 <= d1 <= 2.3):
                    continue
                s0, s1 = rnd(d0), rnd(d1)
                if abs(d0 - s0) > 0.3 or abs(d1 - s1) > 0.3 or (s0 != 0) == (s1 != 0):
                    continue
                kv, mv = ku + s0, lu + s1
                lv = (kv, mv)
                if lv in taken:
                    continue
                b = best.get(vv)
                if b is not None and b[2] == lv:
                    continue
                wv = h20 * kv + h21 * mv + h22
                if wv == 0.0:
                    continue
                ex = pvx - (h00 * kv + h01 * mv + h02) / wv
                ey = pvy - (h10 * kv + h11 * mv + h12) / wv
                r = sqrt(ex * ex + ey * ey)
                if r < wave_tol:
                    if b is None or r < b[0]:
                        best[vv] = (r, order, lv)
                    order += 1
        if not best:
            break
        cand = sorted([(r, o, vv, lv) for vv, (r, o, lv) in best.items()])
        seen_k, frontier = set(), []
        for _, _, vv, lv in cand:
            if lv in seen_k:
                continue
            seen_k.add(lv)
            frontier.append(vv)
            lab[vv] = lv
            avail[vv] = False
            new_v.append(vv)
            new_k.append(lv[0])
            new_l.append(lv[1])
        taken |= seen_k
        wave += 1
    if new_v:
        lab_a[new_v, 0] = new_k
        lab_a[new_v, 1] = new_l
    member = np.zeros(len(pos), dtype=bool)
    nodes = np.fromiter(lab, dtype=np.int64, count=len(lab))
    member[nodes] = True
    lab = lab_a
    # Release members far from the final homography (refit after releasing).
    final = None
    for _ in range(3):
        nodes = np.flatnonzero(member)
        model = LatticeModel(lab[nodes], pos[nodes])
        bad = _dist(pos[nodes], model(lab[nodes])) > tol
        if not np.any(bad):
            final = model
            break
        member[nodes[bad]] = False
        if member.sum() < 5:
            return empty
    nodes = np.flatnonzero(member)
    return nodes, lab[nodes].astype(int), final


_SIGNED_PERMS = [np.array(m) for m in (
    ((1, 0), (0, 1)), ((-1, 0), (0, 1)), ((1, 0), (0, -1)), ((-1, 0), (0, -1)),
    ((0, 1), (1, 0)), ((0, -1), (1, 0)), ((0, 1), (-1, 0)), ((0, -1), (-1, 0)))]


_SIGNED_PERMS_T = [tuple(tuple(row) for row in M.tolist()) for M in _SIGNED_PERMS]


def _perm_misfit(Ja, M, Jb):
    """Squared Frobenius norm of ``Ja @ M - Jb`` (2 x 2, nested sequences; M signed perm)."""
    (m00, m01), (m10, m11) = M
    s = 0.0
    for (a0, a1), (b0, b1) in zip(Ja, Jb):
        e0 = a0 * m00 + a1 * m10 - b0
        e1 = a0 * m01 + a1 * m11 - b1
        s += e0 * e0 + e1 * e1
    return s


def _merge_faces(grown, q, nbr, tol):
    """Merge grown faces that are pieces of one lattice homography (a face split by a gap).

    Two faces joined by a graph edge are merged when the second's labels, mapped into the
    first's frame (signed axis permutation from the models' Jacobians, offset from the
    joining edge), give a union that one homography fits within ``tol`` everywhere.
    """
    models = {(len(n), int(n[0])): m for n, _, m in grown if m is not None}
    grown = [(np.asarray(n), np.asarray(lab)) for n, lab, _ in grown]

    def model_of(i):
        # Faces are disjoint: size and first node identify one across merges (which shift
        # the list's indices).
        key = (len(grown[i][0]), int(grown[i][0][0]))
        if key not in models:
            models[key] = LatticeModel(grown[i][1], q[grown[i][0]])
        return models[key]
    tried = set()          # pairs (by their faces' size and first node) whose union failed
    changed = True
    while changed and len(grown) > 1:
        changed = False
        key_sets = {}      # label keys per face (indices valid until the next merge)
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
            touched = np.bincount(ow[ow >= 0], minlength=len(grown)) > 0
            touched[a] = False
            others = np.flatnonzero(touched).tolist()          # ascending, as sorted()
            for b in others:
                nbn, lb = grown[b]
                pair = (len(na), int(na[0]), len(nbn), int(nbn[0]))
                if len(nbn) < 3 or pair in tried:
                    continue
                tried.add(pair)
                rows, cols = np.nonzero(ow == b)
                u, v = na[rows[0]], nb[rows[0], cols[0]]
                lu = la[rows[0]]
                (j00, j01), (j10, j11) = ma.jacobian_at(*lu.tolist())
                det = j00 * j11 - j01 * j10
                if det == 0.0 or not math.isfinite(det):
                    continue
                dqx, dqy = (q[v] - q[u]).tolist()
                lv_a = lu + np.array([round((j11 * dqx - j01 * dqy) / det),
                                      round((-j10 * dqx + j00 * dqy) / det)])
                lv_b = lb[int(np.flatnonzero(nbn == v)[0])]
                if len(lb) >= 5:
                    Jb = model_of(b).jacobian_at(*lv_b.tolist())
                    Ja = ma.jacobian_at(*lv_a.tolist())
                    P = _SIGNED_PERMS[min(range(len(_SIGNED_PERMS_T)), key=lambda i: _perm_misfit(
                        Ja, _SIGNED_PERMS_T[i], Jb))]
                else:
                    P = np.eye(2, dtype=int)
                mapped = lb @ P.T + (lv_a - P @ lv_b)
                if a not in key_sets:
                    key_sets[a] = set(_key(la).tolist())
                if not key_sets[a].isdisjoint(_key(mapped).tolist()):
                    continue
                # A face three times the other's size fixes the union's homography: if its
                # own model misses the smaller face by that much, their union cannot fit
                # within tol (saves the union's fit, the bulk of the merging time).
                if len(na) >= 3 * len(nbn) and np.median(_dist(q[nbn], ma(mapped))) > 3.0 * tol:
                    continue
                if len(nbn) >= 3 * len(na) and len(lb) >= 5 and np.median(_dist(
                        q[na], model_of(b)((la - (lv_a - P @ lv_b)) @ P))) > 3.0 * tol:
                    continue
                labels = np.vstack((la, mapped))
                nodes = np.concatenate((na, nbn))
                m = LatticeModel(labels, q[nodes])
                if np.max(_dist(q[nodes], m(labels))) < tol:
                    grown[a] = (nodes, labels)
                    models[(len(nodes), int(nodes[0]))] = m
                    del grown[b]
                    changed = True
                    break
            if changed:
                break
    return [(n, lab, models.get((len(n), int(n[0])))) for n, lab in grown]


def grow_faces(q, adj, deg, tol, table=None, exclude=None):
    """Group the grid points into faces and label them (module docstring).

    Parameters
    ----------
    q : numpy.ndarray, shape (J, 2)
        Grid points, undistorted and pixel-scaled (normalized coordinates times ``fx``), so
        that ``tol`` is in pixels.
    adj : list of set
        Graph neighbours per point.
    deg : numpy.ndarray, shape (J,), int
        Degree of each point (``len(adj[v])``).
    tol : float
        ``face_tolerance_px``.
    table : (list, numpy.ndarray), optional
        :func:`.junctions.neighbour_table` of ``adj`` (built here if not given).
    exclude : numpy.ndarray, shape (J,), bool, optional
        Points no face may take (a known background's, :func:`.junctions.background_nodes`).

    Returns
    -------
    grown : list of (numpy.ndarray (N,), numpy.ndarray (N, 2), LatticeModel or None)
        Per face its grid points (indices into ``q``), their lattice labels and the lattice
        model fitted to exactly those (None where none was).
    nbr : numpy.ndarray, shape (J, D), int
        Each point's neighbours, sorted, padded with -1.
    """
    free = np.ones(len(q), dtype=bool) if exclude is None else ~np.asarray(exclude, bool)
    nbr_l, nbr = neighbour_table(adj) if table is None else table
    score = deg + np.where(nbr >= 0, deg[np.maximum(nbr, 0)], 0).sum(axis=1)
    order = _seed_order(q, nbr, deg, score)
    pos_l = q.tolist()
    grown = []
    for seed in order:
        if not free[seed]:
            continue
        nodes, labels, model = _grow(int(seed), q, nbr, free, tol, pos_l, nbr_l)
        if len(nodes) == 0:
            continue
        free[nodes] = False
        grown.append((nodes, labels, model))
    return _merge_faces(grown, q, nbr, tol), nbr
