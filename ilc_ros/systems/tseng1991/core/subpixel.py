"""Sub-pixel grid points: each junction moved to the crossing of its two fitted lines.

The last part of step 3 of :mod:`.grid`: the junctions of :mod:`.junctions` lie on the
skeleton, within a pixel or so of the crossing; :func:`refine_junctions` fits the two lines
through each from line-centre samples (:func:`.stripes.profile_centres`) on its edges.
"""

import math

import numpy as np

from ilc_ros.systems.tseng1991.core.stripes import profile_centres


def _pair(vec):
    """Split a node's edge vectors (D, 2) into up to two lines: ``[[i, j] or [i], [..]]``.

    Plain Python floats (a node has at most a handful of edges): ``vec`` is any sequence of
    ``(x, y)``.
    """
    u = []
    for x, y in vec:
        r = math.sqrt(x * x + y * y)
        u.append((x / r, y / r))
    D = len(u)
    C = [[a[0] * b[0] + a[1] * b[1] for b in u] for a in u]
    best = None
    for i in range(D):
        for j in range(i + 1, D):
            if C[i][j] < -0.8 and (best is None or C[i][j] < C[best[0]][best[1]]):
                best = (i, j)
    groups = [list(best)] if best else [[0]]
    rest = [i for i in range(D) if i not in groups[0]]
    first = u[groups[0][0]]
    rest = [i for i in rest if abs(first[0] * u[i][1] - first[1] * u[i][0]) > 0.5]
    if not rest:
        return groups
    best = None
    for a in range(len(rest)):
        for b in range(a + 1, len(rest)):
            c = C[rest[a]][rest[b]]
            if c < -0.8 and (best is None or c < C[best[0]][best[1]]):
                best = (rest[a], rest[b])
    groups.append(list(best) if best else [rest[0]])
    return groups


def _degree(adj, nbr=None):
    """Each node's degree (J,): from the padded neighbour table if given (the same counts)."""
    if nbr is not None:
        return np.count_nonzero(nbr >= 0, axis=1)
    return np.fromiter(map(len, adj), dtype=np.int64, count=len(adj))


def _pair_quads(pos, adj, nbr=None, skip=None, deg=None):
    """:func:`_pair` for all nodes of degree 4 at once.

    Returns ``(nodes (Q,), sorted neighbours (Q, 4), pairs (Q, 2, 2))``: per node, ascending,
    its two lines as pairs of indices into its sorted neighbours (nodes whose split is not two
    crossing lines are left out). ``deg``: :func:`_degree` (computed here if not given).
    """
    v4 = np.flatnonzero((_degree(adj, nbr) if deg is None else deg) == 4)
    if skip is not None and len(v4):
        v4 = v4[~skip[v4]]
    if len(v4) == 0:
        return np.zeros(0, int), np.zeros((0, 4), int), np.zeros((0, 2, 2), int)
    nb = np.array([sorted(adj[v]) for v in v4]) if nbr is None else nbr[v4, :4]
    # x and y as separate (Q, 4) arrays: the same numbers as over (Q, 4, 2) (whose short last
    # axis NumPy reduces and broadcasts slowly).
    vx = pos[nb, 0] - pos[v4, 0][:, None]
    vy = pos[nb, 1] - pos[v4, 1][:, None]
    r = np.sqrt(vx * vx + vy * vy)
    ux, uy = vx / r, vy / r
    order = np.argsort(np.arctan2(uy, ux), axis=1)
    ux, uy = np.take_along_axis(ux, order, axis=1), np.take_along_axis(uy, order, axis=1)
    c02 = ux[:, 0] * ux[:, 2] + uy[:, 0] * uy[:, 2]
    c13 = ux[:, 1] * ux[:, 3] + uy[:, 1] * uy[:, 3]
    cross = np.abs(ux[:, 0] * uy[:, 1] - uy[:, 0] * ux[:, 1])
    good = (c02 < -0.8) & (c13 < -0.8) & (cross > 0.5)
    o = order[good]
    return v4[good], nb[good], np.stack((o[:, [0, 2]], o[:, [1, 3]]), axis=1)


def _pair_triples(pos, adj, nbr=None, skip=None, deg=None):
    """:func:`_pair` for the degree-3 nodes whose split is a line and one more edge.

    Returns ``(nodes (T,), sorted neighbours (T, 3), pair (T, 2), single (T,))``: the
    opposite pair (the most negative cosine, below -0.8) and the remaining edge, which must
    cross the pair's line (|sin| > 0.5); other degree-3 nodes are left to :func:`_pair`.
    ``deg``: :func:`_degree` (computed here if not given).
    """
    v3 = np.flatnonzero((_degree(adj, nbr) if deg is None else deg) == 3)
    if skip is not None and len(v3):
        v3 = v3[~skip[v3]]
    empty = (np.zeros(0, int), np.zeros((0, 3), int), np.zeros((0, 2), int), np.zeros(0, int))
    if len(v3) == 0:
        return empty
    nb = np.array([sorted(adj[v]) for v in v3]) if nbr is None else nbr[v3, :3]
    vec = pos[nb] - pos[v3][:, None, :]
    u = vec / np.linalg.norm(vec, axis=2, keepdims=True)
    pairs = np.array([(0, 1), (0, 2), (1, 2)])
    third = np.array([2, 1, 0])
    C = np.stack([np.sum(u[:, i] * u[:, j], axis=1) for i, j in pairs], axis=1)   # (T, 3)
    best = np.argmin(C, axis=1)          # first of equal minima, as _pair's strict '<'
    T = np.arange(len(v3))
    p, t = pairs[best], third[best]
    f, o = u[T, p[:, 0]], u[T, t]
    good = (C[T, best] < -0.8) & (np.abs(f[:, 0] * o[:, 1] - f[:, 1] * o[:, 0]) > 0.5)
    return v3[good], nb[good], p[good], t[good]


def refine_junctions(pos, adj, darkness, fracs=(0.3, 0.42, 0.54), nbr=None, skip=None):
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
    nbr : numpy.ndarray, shape (J, D), optional
        Sorted neighbours padded with -1 (:func:`.junctions.neighbour_table`).
    skip : numpy.ndarray, shape (J,), bool, optional
        Points left where they are (their neighbours' refinement still sees them).

    Returns
    -------
    numpy.ndarray, shape (J, 2)
    """
    fr = np.asarray(fracs, dtype=float)
    src, dst, grp, acr, half = [], [], [], [], []
    n_groups = 0
    node_groups = -np.ones((len(pos), 2), dtype=int)
    deg = _degree(adj, nbr)
    qv, nb, pairs = _pair_quads(pos, adj, nbr, skip, deg)
    if len(qv):                                # degree-4 nodes, vectorized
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
    tri = _pair_triples(pos, adj, nbr, skip, deg)
    if len(tri[0]):                            # degree-3 nodes: a line and a line's end
        tv, tnb, tpair, tsingle = tri
        T = np.arange(len(tv))
        vec = pos[tnb] - pos[tv][:, None, :]                       # (T, 3, 2)
        v_single = vec[T, tsingle]
        v_pair = (vec[T, tpair[:, 0]] - vec[T, tpair[:, 1]]) / 2.0
        for gi, ov, ends in ((0, v_single, (tpair[:, 0], tpair[:, 1])),
                             (1, v_pair, (tsingle,))):
            olen = np.linalg.norm(ov, axis=1)
            gid = n_groups + T
            node_groups[tv, gi] = gid
            for e in ends:
                src.append(tv)
                dst.append(tnb[T, e])
                grp.append(gid)
                acr.append(ov / np.maximum(olen, 1e-9)[:, None])
                half.append(np.clip(0.35 * olen, 1.5, 8.0))
            n_groups += len(tv)
    done = np.zeros(len(adj), dtype=bool)
    done[qv] = True
    done[tri[0]] = True
    if skip is not None:
        done |= np.asarray(skip, dtype=bool)
    rest = np.flatnonzero((deg >= 2) & ~done).tolist()
    if rest:                                   # the other nodes, one by one in plain Python
        pos_l = pos.tolist()
        r_src, r_dst, r_grp, r_acr, r_half = [], [], [], [], []
        for v in rest:
            nb = sorted(adj[v])
            pvx, pvy = pos_l[v]
            vec = [(pos_l[w][0] - pvx, pos_l[w][1] - pvy) for w in nb]
            groups = _pair(vec)
            if len(groups) < 2:
                continue
            for gi, g in enumerate(groups):
                other = groups[1 - gi]
                if len(other) == 1:
                    ox, oy = vec[other[0]]
                else:
                    ox = (vec[other[0]][0] - vec[other[1]][0]) / 2.0
                    oy = (vec[other[0]][1] - vec[other[1]][1]) / 2.0
                olen = math.sqrt(ox * ox + oy * oy)
                node_groups[v, gi] = n_groups
                o = max(olen, 1e-9)
                for i in g:
                    r_src.append(v)
                    r_dst.append(nb[i])
                    r_grp.append(n_groups)
                    r_acr.append((ox / o, oy / o))
                    r_half.append(min(max(0.35 * olen, 1.5), 8.0))
                n_groups += 1
        if r_src:
            src.append(np.array(r_src, dtype=int))
            dst.append(np.array(r_dst, dtype=int))
            grp.append(np.array(r_grp, dtype=int))
            acr.append(np.array(r_acr, dtype=float).reshape(-1, 2))
            half.append(np.array(r_half, dtype=float))
    if not src:
        return pos
    src, dst, grp = np.concatenate(src), np.concatenate(dst), np.concatenate(grp)
    acr, half = np.concatenate(acr), np.concatenate(half)
    p0, p1 = pos[src], pos[dst]
    smp, ok = profile_centres(darkness, p0, p1, fr, half, acr)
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
