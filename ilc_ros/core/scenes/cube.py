"""The marked cube of teaching by showing: its geometry, the teacher's motion and its image.

Shared by the visual servoing (jiang2002: the demonstration it learns to replay, the images its
marker extractor reads) and the laser grid (tseng1991: the same cube as a polyhedron, measured
for the servoing's feature-point prior), so it lives here and not in either paper's folder.

Frames: the tool frame ``F_t`` holds the cube; a pose ``(R, p)`` is ``c_R_t``, ``c_p_t`` (m) of
the tool in the camera frame of :class:`ilc_ros.core.models.camera.PinholeCamera` (x right,
y down, z along the optical axis).

- :data:`TRUE_POINTS`: the corners P1, P2, P3 in the tool frame (m); :func:`teacher_pose`: the
  teacher's 5 s demonstration.
- :func:`box_through_points`, :func:`cube_corners`, :data:`FACES`: the box the three points are
  corners of.
- :func:`render_cube` draws, with OpenCV, what the static camera sees: a shaded box held by the
  tool and three coloured markers on its corners P1, P2, P3 (red, green, blue; identity comes
  from colour). Everything but the markers is neutral grey (equal B, G and R), so a marker's
  colour difference ``I_c - max(I_other)`` is zero off the markers and proportional to the
  marker's coverage of the pixel on its anti-aliased rim; the sub-pixel centroids of jiang2002's
  ``MarkerExtractor`` rely on that.

The box: the three points are three corners of a rectangular box when the triangle they form
is acute: they are then the neighbours of a fourth corner ``D`` with ``D P1``, ``D P2``, ``D P3``
mutually orthogonal. Of the two mirror solutions (one each side of the plane P1 P2 P3) the one
with ``D`` nearer the tool origin is drawn: the tool grips the box at ``D``, and the marked
corners, D's neighbours, face away from it (for :data:`TRUE_POINTS` all three stay visible
throughout the teacher's demonstration). Otherwise (or with ``cube_size``) the cube spanned by
the tool-frame axes, ``[0, s]^3`` with ``s`` the largest coordinate of the points, is drawn; the
markers then need not lie on its corners.
"""

import cv2
import numpy as np

from ilc_ros.core.errors import IlcDimensionError, IlcValueError

# True positions of the cube corners in the tool frame (m): jiang2002's prior (28) plus an offset
# its controller does not know (inside the +-0.05 m box).
TRUE_POINTS = ((0.12, 0.07, 0.01), (0.075, 0.02, 0.13), (0.03, 0.11, 0.08))


def rotation_exp(omega_h):
    """Rotation matrix ``exp([omega_h x])`` (Rodrigues) of a rotation vector (3,) (rad)."""
    R, _ = cv2.Rodrigues(np.asarray(omega_h, dtype=float).reshape(3, 1))
    return R


# The teacher's pose at t = 0: ``teacher_pose(0.0) == (R0, P0)`` (m).
R0 = rotation_exp(np.array([0.35, -0.25, 0.1]))
P0 = np.array([-0.06, -0.05, 1.0])


def teacher_pose(t, t_f=5.0):
    """Return the teacher's tool pose ``(R, p)`` in the camera frame at time ``t`` (s)."""
    w = 2.0 * np.pi / t_f
    p = P0 + np.array([0.06 * np.sin(w * t), 0.04 * np.sin(2 * w * t),
                       0.05 * (1.0 - np.cos(w * t))])
    R = rotation_exp(np.array([0.25 * np.sin(w * t), 0.2 * np.sin(0.5 * w * t),
                               0.3 * np.sin(w * t)])) @ R0
    return R, p


# Marker colours (BGR) of P1, P2, P3: pure red, green, blue.
MARKER_COLORS = ((0, 0, 255), (0, 255, 0), (255, 0, 0))
FACE_GREY = 205            # grey level of a face lit head-on
EDGE_GREY = 25             # grey level of the box's edges
AMBIENT = 0.35             # share of the face grey level without direct light
LIGHT_DIR = np.array([-0.35, -0.55, -1.0]) / np.linalg.norm([-0.35, -0.55, -1.0])  # to light
SHIFT = 8                  # fixed-point bits of OpenCV's drawing coordinates (1/256 px)
# Faces of the box as corner indices; corner ``i + 2 j + 4 k`` is ``D + i e1 + j e2 + k e3``.
FACES = ((0, 2, 6, 4), (1, 3, 7, 5), (0, 1, 5, 4), (2, 3, 7, 6), (0, 1, 3, 2), (4, 5, 7, 6))


def box_through_points(points_t):
    """Return the box with ``points_t`` (3, 3) as three corners: ``(D, E)``, or None.

    ``D`` (3,) is the corner next to all three points and the rows of ``E`` (3, 3) the edges
    ``P_j - D``; None if the triangle P1 P2 P3 is not acute (no such box).
    """
    P = np.asarray(points_t, dtype=float).reshape(3, 3)
    d2 = [float(np.sum((P[(j + 1) % 3] - P[(j + 2) % 3]) ** 2)) for j in range(3)]
    # Squared edge lengths a_j^2 = |D P_j|^2 from a_i^2 + a_k^2 = |P_i P_k|^2.
    a2 = np.array([(d2[(j + 1) % 3] + d2[(j + 2) % 3] - d2[j]) / 2.0 for j in range(3)])
    if np.any(a2 <= 1e-12 * max(d2)):
        return None
    # D = P1 + s (P2 - P1) + t (P3 - P1) + h n: the foot in the triangle's plane, then height.
    u, v = P[1] - P[0], P[2] - P[0]
    n = np.cross(u, v)
    n /= np.linalg.norm(n)
    # |D - P_j|^2 = a_j^2 for j = 2, 3 minus that for j = 1 gives two linear equations.
    G = np.array([[u @ u, u @ v], [u @ v, v @ v]])
    rhs = 0.5 * np.array([u @ u - a2[1] + a2[0], v @ v - a2[2] + a2[0]])
    s, t = np.linalg.solve(G, rhs)
    foot = P[0] + s * u + t * v
    h = np.sqrt(max(a2[0] - float(np.sum((foot - P[0]) ** 2)), 0.0))
    # The mirror solutions foot +- h n: the tool grips the box at the corner D nearer its origin.
    D = min((foot + h * n, foot - h * n), key=np.linalg.norm)
    return D, P - D


def cube_corners(points_t, cube_size=None):
    """Return the 8 corners (8, 3) of the drawn box in the tool frame (see the module doc)."""
    box = None if cube_size is not None else box_through_points(points_t)
    if box is None:
        s = float(np.max(points_t)) if cube_size is None else float(cube_size)
        if not (np.isfinite(s) and s > 0):
            raise IlcValueError(f'cube size must be finite and > 0; got {s}')
        D, E = np.zeros(3), s * np.eye(3)
    else:
        D, E = box
    idx = np.arange(8)
    return D + np.column_stack((idx & 1, (idx >> 1) & 1, (idx >> 2) & 1)).astype(float) @ E


def _fixed(px):
    """Pixels (N, 2) as OpenCV fixed-point integer coordinates (``SHIFT`` fractional bits)."""
    return np.round(np.asarray(px, dtype=float) * (1 << SHIFT)).astype(np.int32)


def render_cube(camera, R, p, points_t, cube_size=None, marker_radius_px=6, background=40,
                noise_sigma=0.0, rng=None, occlude_markers=True):
    """Render the camera's view of the marked cube held by the tool at pose ``(R, p)``.

    Parameters
    ----------
    camera : PinholeCamera
        The static camera (image size, intrinsics, distortion).
    R, p : array_like, shapes (3, 3) and (3,)
        The tool pose in the camera frame (``c_R_t``, ``c_p_t`` in m).
    points_t : array_like, shape (3, 3)
        P1, P2, P3 in the tool frame (m), one per row; the markers' centres.
    cube_size : float, optional
        Draw the cube ``[0, cube_size]^3`` of the tool frame instead of the box through the
        three points.
    marker_radius_px : float
        Radius of the markers (pixels); drawn as filled anti-aliased discs, sub-pixel centred
        on the exact projections of P1, P2, P3.
    background : int
        Grey level of the background.
    noise_sigma : float
        Standard deviation of Gaussian noise added to every channel of every pixel (grey
        levels); the result is rounded and clipped to 0..255.
    rng : numpy.random.Generator or int, optional
        Source (or seed) of the noise; None draws from fresh OS entropy.
    occlude_markers : bool
        Leave out a marker whose corner the box hides (all three faces at it turned away).

    Returns
    -------
    numpy.ndarray, shape (height, width, 3), uint8
        The BGR image.

    Raises
    ------
    IlcValueError
        A corner of the box (or a marker) lies behind or on the camera plane, or a parameter
        is out of range.
    """
    if not (np.isfinite(marker_radius_px) and marker_radius_px > 0):
        raise IlcValueError(f'marker_radius_px must be > 0; got {marker_radius_px}')
    if not (np.isfinite(noise_sigma) and noise_sigma >= 0):
        raise IlcValueError(f'noise_sigma must be >= 0; got {noise_sigma}')
    R = np.asarray(R, dtype=float)
    p = np.asarray(p, dtype=float).reshape(3)
    if R.shape != (3, 3):
        raise IlcDimensionError(f'R must be 3x3; got shape {R.shape}')
    pts_t = np.asarray(points_t, dtype=float)
    if pts_t.shape != (3, 3):
        raise IlcDimensionError(f'points_t must be (3, 3); got shape {pts_t.shape}')
    corners_c = cube_corners(pts_t, cube_size) @ R.T + p
    markers_c = pts_t @ R.T + p
    behind = np.concatenate((corners_c[:, 2], markers_c[:, 2])) <= 1e-6
    if np.any(behind):
        raise IlcValueError('the cube is (partly) behind the camera: corner depths Z = '
                            f'{corners_c[:, 2].round(4).tolist()}, marker depths '
                            f'{markers_c[:, 2].round(4).tolist()} (m)')
    img = np.full((camera.height, camera.width, 3), int(background), dtype=np.uint8)
    corners_px = camera.project(corners_c)
    centre = corners_c.mean(axis=0)
    visible = np.zeros(8, dtype=bool)
    for face in FACES:
        fc = corners_c[list(face)].mean(axis=0)
        normal = fc - centre
        normal /= np.linalg.norm(normal)
        if normal @ fc >= 0.0:          # turned away from the camera (at the origin)
            continue
        visible[list(face)] = True
        shade = AMBIENT + (1.0 - AMBIENT) * max(0.0, float(normal @ LIGHT_DIR))
        grey = int(round(FACE_GREY * shade))
        poly = _fixed(corners_px[list(face)])
        cv2.fillConvexPoly(img, poly, (grey, grey, grey), cv2.LINE_AA, SHIFT)
        cv2.polylines(img, [poly], True, (EDGE_GREY,) * 3, 1, cv2.LINE_AA, SHIFT)
    markers_px = camera.project(markers_c)
    corners_t = cube_corners(pts_t, cube_size)
    radius = int(round(marker_radius_px * (1 << SHIFT)))
    for j, (px, colour) in enumerate(zip(markers_px, MARKER_COLORS)):
        if occlude_markers:
            at = np.flatnonzero(np.all(np.isclose(corners_t, pts_t[j], atol=1e-9), axis=1))
            if at.size and not visible[at[0]]:
                continue
        if not np.all(np.abs(px) < 1e6):
            continue
        centre_px = tuple(int(c) for c in _fixed(px))
        cv2.circle(img, centre_px, radius, colour, -1, cv2.LINE_AA, SHIFT)
    if noise_sigma > 0:
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        noisy = img.astype(np.float32)
        noisy += gen.standard_normal(img.shape, dtype=np.float32) * np.float32(noise_sigma)
        img = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
    return img
