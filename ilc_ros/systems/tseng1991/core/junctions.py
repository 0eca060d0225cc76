"""Grid points on the thin lines: branch pixels, the junction graph and its cleaning.

Step 3 of :mod:`.grid` (the paper scans the thin lines row by row for branching pixels; the
text breaks off there): branching pixels (crossing number >= 3, or three or more branches
leaving a small square) are merged into junctions; skeleton segments between two junctions
become edges of a graph. Nodes joined by an edge much shorter than the typical one are merged (a
crossing thinned into two branch points), and nodes with two collinear edges are removed (a
spur's root). :mod:`.subpixel` then refines the junctions to sub-pixel accuracy.

**A known background (opt-in, ``background_depth``).** The calibrated projector casts on a plane
``z = D`` facing the camera an affine lattice of known steps (:func:`background_steps`); grid
points whose edges are those steps (:func:`background_nodes`) are set aside before
the sub-pixel and lattice work, which the background (most of the grid points when it is in
view) would otherwise dominate. It is scene knowledge the pipeline does not otherwise assume,
so it is off by default: the background is then measured as a face like any other.
"""

from itertools import chain
import math

import cv2
import numpy as np

from ilc_ros.systems.tseng1991.core.stripes import _CROSSINGS, _NEIGHBOUR_KERNEL

_CROSSING3_U8 = (_CROSSINGS >= 3).astype(np.uint8)     # crossing number >= 3, by the code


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
    # Only pixels with at least three skeleton pixels on their ring can have three runs.
    k = 2 * int(radius) + 1
    box = cv2.boxFilter(skel, cv2.CV_16U, (k, k), normalize=False,
                        borderType=cv2.BORDER_CONSTANT)
    inner = cv2.boxFilter(skel, cv2.CV_16U, (k - 2, k - 2), normalize=False,
                          borderType=cv2.BORDER_CONSTANT)
    cand = cv2.bitwise_and(skel, (cv2.subtract(box, inner) >= 3).view(np.uint8))
    pts = cv2.findNonZero(cand)
    pts = np.zeros((0, 2), int) if pts is None else pts.reshape(-1, 2)
    ys, xs = pts[:, 1], pts[:, 0]
    # The ring's pixels as rows (R, N), gathered by flat index: the count of runs then
    # reduces along contiguous rows.
    Wp = pad.shape[1]
    flat = (ys + radius) * Wp + (xs + radius)
    vals = pad.ravel()[flat[None, :] + (ring[:, 0] * Wp + ring[:, 1])[:, None]]
    runs = np.count_nonzero((vals == 1) & (np.roll(vals, 1, axis=0) == 0), axis=0)
    out = np.zeros_like(skel, dtype=np.uint8)
    out[ys[runs >= 3], xs[runs >= 3]] = 1
    # Or a crossing number of at least 3 (skel is 0/1: and-ing with it keeps its pixels).
    code = cv2.filter2D(skel, cv2.CV_8U, _NEIGHBOUR_KERNEL, borderType=cv2.BORDER_CONSTANT)
    cv2.bitwise_or(out, cv2.bitwise_and(cv2.LUT(code, _CROSSING3_U8), skel), dst=out)
    return out


def junction_graph(skel):
    """Junction centroids (J, 2) px and edges (E, 3) ``(a, b, length_px)`` of a skeleton."""
    skel = np.ascontiguousarray(skel, dtype=np.uint8)
    pts = cv2.findNonZero(skel)
    if pts is None:
        return np.zeros((0, 2)), np.zeros((0, 3), int)
    # Work on the skeleton's bounding box (3 px of margin: the ring and the dilation).
    x0, y0, w, h = cv2.boundingRect(pts)
    x0, y0 = max(x0 - 3, 0), max(y0 - 3, 0)
    x1, y1 = min(x0 + w + 7, skel.shape[1]), min(y0 + h + 7, skel.shape[0])
    pos, edges = _junction_graph(np.ascontiguousarray(skel[y0:y1, x0:x1]))
    return pos + np.array([x0, y0], dtype=float), edges


def _junction_graph(skel):
    branch = branch_pixels(skel)
    # Labels without OpenCV's statistics (which cost several times the labelling here); the
    # centroids and areas from the pixels, the same numbers: exact integer sums over the area.
    n_j, jl = cv2.connectedComponents(branch, connectivity=8, ltype=cv2.CV_32S)
    if n_j <= 1:
        return np.zeros((0, 2)), np.zeros((0, 3), int)
    bp = cv2.findNonZero(branch).reshape(-1, 2)
    lab = jl[bp[:, 1], bp[:, 0]]
    area = np.bincount(lab, minlength=n_j)[1:].astype(float)     # label 0: the rest
    cx = np.concatenate(([0.0], np.bincount(lab, bp[:, 0].astype(float), n_j)[1:] / area))
    cy = np.concatenate(([0.0], np.bincount(lab, bp[:, 1].astype(float), n_j)[1:] / area))
    seg = cv2.subtract(skel.astype(np.uint8), branch)        # skeleton minus branch pixels
    n_s, sl = cv2.connectedComponents(seg, connectivity=8, ltype=cv2.CV_32S)
    sp = cv2.findNonZero(seg)
    sp = np.zeros((0, 2), int) if sp is None else sp.reshape(-1, 2)
    jl_d = cv2.dilate(jl.astype(np.uint16), np.ones((3, 3), np.uint8))
    touch = cv2.bitwise_and(seg, (jl_d > 0).view(np.uint8))
    pts = cv2.findNonZero(touch)
    pts = np.zeros((0, 2), int) if pts is None else pts.reshape(-1, 2)
    ys, xs = pts[:, 1], pts[:, 0]
    # Unique (segment, junction) pairs, in lexicographic order, through one integer key
    # (np.unique(axis=0) sorts structured rows, several times slower).
    base = np.int64(n_j + 1)
    key = np.unique(sl[ys, xs].astype(np.int64) * base + jl_d[ys, xs].astype(np.int64))
    pairs = np.column_stack((key // base, key % base))
    lengths = np.bincount(sl[sp[:, 1], sp[:, 0]], minlength=n_s)    # pixels per segment
    edges = np.zeros((0, 3), dtype=int)
    if len(pairs):
        segs, starts, counts = np.unique(pairs[:, 0], return_index=True, return_counts=True)
        two = counts == 2                      # a segment joining exactly two junctions
        st = starts[two]
        edges = np.column_stack((pairs[st, 1] - 1, pairs[st + 1, 1] - 1,
                                 lengths[segs[two]])).astype(int)
    return np.column_stack((cx[1:], cy[1:])), edges.reshape(-1, 3)


def neighbour_table(adj):
    """Each node's neighbours sorted: as lists, and as an array (J, D) padded with -1.

    ``D`` is the largest degree (at least 1). Built once per image for :mod:`.subpixel` and
    :mod:`.lattice`.
    """
    n = len(adj)
    deg = np.fromiter(map(len, adj), dtype=np.int64, count=n)
    flat = np.fromiter(chain.from_iterable(adj), dtype=np.int64, count=int(deg.sum()))
    row = np.repeat(np.arange(n, dtype=np.int64), deg)
    # One sort of (row, neighbour) keys: rows stay grouped, each row's neighbours ascending.
    nb = np.sort(row * max(n, 1) + flat) - row * max(n, 1)
    return _table(n, row, nb, deg)


def _table(n, row, nb, deg):
    """:func:`neighbour_table` from the directed pairs ``(row, nb)`` sorted by (row, nb)."""
    start = np.cumsum(deg) - deg
    deg_max = max(1, int(deg.max(initial=0)))
    nbr = -np.ones((n, deg_max), dtype=int)
    nbr[row, np.arange(len(nb)) - start[row]] = nb
    nb_l = nb.tolist()
    nbr_l = [nb_l[a:a + d] for a, d in zip(start.tolist(), deg.tolist())]
    return nbr_l, nbr


def clean_graph(pos, edges):
    """Merge nodes joined by short edges, drop nodes with two collinear edges: (pos, adj)."""
    new_pos, adj, _ = clean_graph_table(pos, edges)
    return new_pos, adj


def clean_graph_table(pos, edges):
    """:func:`clean_graph` and the :func:`neighbour_table` of its graph: (pos, adj, table).

    The adjacency is kept as sorted directed pairs; only the nodes the contraction of
    collinear degree-2 nodes touches get a set while it runs (the same graph as one set per
    node throughout).
    """
    n = len(pos)
    if len(edges) == 0:
        adj = [set() for _ in range(n)]
        return pos, adj, neighbour_table(adj)
    chord = np.linalg.norm(pos[edges[:, 0]] - pos[edges[:, 1]], axis=1)
    typical = float(np.median(chord))
    parent = np.arange(n)

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i
    short = chord < max(2.5, 0.3 * typical)
    for a, b in edges[short, :2].tolist():
        ra, rb = root(a), root(b)
        if ra != rb:
            parent[rb] = ra
    roots = parent.copy()
    while True:                                  # pointer jumping: every node to its root
        nxt = roots[roots]
        if np.array_equal(nxt, roots):
            break
        roots = nxt
    uniq, inv = np.unique(roots, return_inverse=True)
    cnt = np.bincount(inv).astype(float)
    new_pos = np.column_stack((np.bincount(inv, pos[:, 0]), np.bincount(inv, pos[:, 1]))) \
        / cnt[:, None]
    m = len(uniq)
    ea, eb = inv[edges[:, 0]], inv[edges[:, 1]]
    on = ea != eb
    # Both directions of every edge, unique, sorted by (node, neighbour).
    key = np.unique(np.concatenate((ea[on] * m + eb[on], eb[on] * m + ea[on])))
    src, dst = key // m, key % m
    deg = np.bincount(src, minlength=m)
    start = (np.cumsum(deg) - deg).tolist()
    dst_l = dst.tolist()
    degl = deg.tolist()
    sets = {}                                    # the nodes the contraction touched

    def nbs(v):
        if v not in sets:
            sets[v] = set(dst_l[start[v]:start[v] + degl[v]])
        return sets[v]
    # Contract degree-2 nodes with collinear edges (spur roots, broken crossings).
    alive = np.ones(m, dtype=bool)
    pl = new_pos.tolist()                       # plain floats: a few 2-vectors per node
    changed = True
    while changed:
        changed = False
        for v in [v for v, d in enumerate(degl) if d == 2]:
            if not alive[v] or degl[v] != 2:
                continue
            a, b = tuple(nbs(v))
            dax, day = pl[a][0] - pl[v][0], pl[a][1] - pl[v][1]
            dbx, dby = pl[b][0] - pl[v][0], pl[b][1] - pl[v][1]
            cos = (dax * dbx + day * dby) / (math.sqrt(dax * dax + day * day)
                                             * math.sqrt(dbx * dbx + dby * dby) + 1e-12)
            if cos < -0.94:
                sa, sb = nbs(a), nbs(b)
                sa.discard(v)
                sb.discard(v)
                sa.add(b)
                sb.add(a)
                sets[v] = set()
                degl[a], degl[b], degl[v] = len(sa), len(sb), 0
                alive[v] = False
                changed = True
    if sets:
        # The touched nodes' pairs from their sets (an untouched node never neighboured a
        # contracted one: those were all touched).
        touched = np.zeros(m, dtype=bool)
        touched[list(sets)] = True
        t_src = [v for v, st in sets.items() for _ in st]
        t_dst = [w for st in sets.values() for w in st]
        keep = ~touched[src]
        key = np.sort(np.concatenate((src[keep] * m + dst[keep],
                                      np.array(t_src, dtype=np.int64) * m
                                      + np.array(t_dst, dtype=np.int64))))
        src, dst = key // m, key % m
    if not alive.all():
        # A contracted node was removed from its neighbours' sets: the living reference only
        # the living. Renumbering them keeps the pairs' order.
        remap = np.cumsum(alive) - 1
        src, dst = remap[src], remap[dst]
        new_pos = new_pos[alive]
    n_new = len(new_pos)
    deg = np.bincount(src, minlength=n_new)
    table = _table(n_new, src, dst, deg)
    adj = [set(x) for x in table[0]]
    return new_pos, adj, table


BACKGROUND_TOLERANCE = 0.15      # share of the shortest lattice step (background_nodes)


def background_steps(normals, pitch, depth, scale):
    """Lattice steps (2, 2) of the grid cast on the plane ``z = depth`` (pixel-scaled units).

    On that plane ``X = depth x`` (``x = (x, y, 1)`` normalized), so sheet ``j``'s offset
    ``n_j . X`` grows by ``depth n_j,12`` per unit of ``(x, y)``: an affine lattice whose step
    from one grid point to the next (one sheet of family 0, or of family 1, further) is a
    column of ``pitch (depth N_12)^-1``, times ``scale`` (``fx``). Row ``j``: the step across
    the sheets of family ``j``.
    """
    A = float(depth) * np.asarray(normals, dtype=float).reshape(2, 3)[:, :2]
    return float(pitch) * float(scale) * np.linalg.inv(A).T


def background_nodes(q, nbr, steps, tol=BACKGROUND_TOLERANCE):
    """Grid points on a known background plane: their edges are its lattice steps.

    Parameters
    ----------
    q : numpy.ndarray, shape (J, 2)
        Grid points, undistorted and pixel-scaled.
    nbr : numpy.ndarray, shape (J, D), int
        Neighbours, padded with -1 (:func:`neighbour_table`).
    steps : numpy.ndarray, shape (2, 2)
        :func:`background_steps`.
    tol : float
        Largest distance of an edge from a step (+-), as a share of the shorter step.

    Returns
    -------
    numpy.ndarray, shape (J,), bool
        Points with at least two edges each within ``tol`` of a step and no other edge, or
        with at least three such edges and one other (a spur, a broken line).
    """
    steps = np.asarray(steps, dtype=float).reshape(2, 2)
    vecs = np.vstack((steps, -steps))                                  # (4, 2)
    valid = nbr >= 0
    dq = q[np.maximum(nbr, 0)] - q[:, None, :]                         # (J, D, 2)
    dx = dq[:, :, None, 0] - vecs[None, None, :, 0]
    dy = dq[:, :, None, 1] - vecs[None, None, :, 1]
    err2 = np.min(dx * dx + dy * dy, axis=2)                           # (J, D)
    lim = tol * float(np.min(np.hypot(steps[:, 0], steps[:, 1])))
    match = valid & (err2 < lim * lim)
    n_match = np.count_nonzero(match, axis=1)
    n_edge = np.count_nonzero(valid, axis=1)
    return ((n_match >= 2) & (n_match == n_edge)) | ((n_match >= 3) & (n_match >= n_edge - 1))
