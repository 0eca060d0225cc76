"""Convex polyhedra and their poses in the camera frame.

Frames: everything is expressed in the camera frame of
:class:`ilc_ros.core.models.camera.PinholeCamera` (x right, y down, z along the optical axis,
metres). A polyhedron is described in its own object frame by its vertices and its faces (vertex
indices, counter-clockwise seen from outside); posed at ``(R, p)`` (``c_R_o``, ``c_p_o``) a
vertex ``Y`` is at ``X = R Y + p``.

Planes: face ``f`` has the outward unit normal ``N_f`` and offset ``e_f`` (``N_f . Y = e_f`` on
the face) in the object frame. In the camera frame the convention of the whole package is
``n . X + h = 0`` with ``n`` the outward normal and ``h`` the distance of the plane from the
camera centre; a face turned towards the camera has ``h > 0``.

Shapes: :func:`box` (any rectangular box), :func:`vs_cube` (the box the visual servoing's
feature points P1, P2, P3 are corners of,
:func:`ilc_ros.core.scenes.cube.cube_corners`, in the tool frame) and
:func:`truncated_pyramid`.
"""

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.core.scenes.cube import cube_corners, FACES as BOX_FACES, TRUE_POINTS


def _as_finite(x, shape, name):
    arr = np.asarray(x, dtype=float)
    if arr.shape != shape:
        raise IlcDimensionError(f'{name} must have shape {shape}; got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise IlcValueError(f'{name} must be finite; got {arr.tolist()}')
    return arr


def as_rotation(R, name='R'):
    """Return ``R`` as a (3, 3) float rotation matrix, checked.

    Parameters
    ----------
    R : array_like, shape (3, 3)
        A rotation matrix.
    name : str
        Name used in the error message.

    Returns
    -------
    numpy.ndarray, shape (3, 3)

    Raises
    ------
    IlcDimensionError, IlcValueError
        Wrong shape, non-finite, or not orthonormal with determinant +1 (tolerance 1e-6).
    """
    R = _as_finite(R, (3, 3), name)
    dev = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if dev > 1e-6 or np.linalg.det(R) < 0:
        raise IlcValueError(f'{name} is not a rotation matrix: R^T R - I has max {dev:.3g}, '
                            f'det {np.linalg.det(R):.3g}')
    return R


@dataclass(frozen=True)
class Polyhedron:
    """A convex polyhedron in its object frame.

    Parameters
    ----------
    vertices : numpy.ndarray, shape (V, 3)
        Vertex coordinates (m).
    faces : tuple of tuple of int
        Per face, its vertex indices counter-clockwise seen from outside.
    name : str
        A label for reports.
    """

    vertices: np.ndarray
    faces: tuple
    name: str = 'polyhedron'

    def __post_init__(self):
        V = np.asarray(self.vertices, dtype=float)
        if V.ndim != 2 or V.shape[1] != 3 or V.shape[0] < 4:
            raise IlcDimensionError(f'vertices must be (V >= 4, 3); got {V.shape}')
        if not np.all(np.isfinite(V)):
            raise IlcValueError('polyhedron vertices must be finite')
        object.__setattr__(self, 'vertices', V)
        object.__setattr__(self, 'faces', tuple(tuple(int(i) for i in f) for f in self.faces))
        N, e = self.planes()
        if np.any(V @ N.T - e > 1e-9 * max(1.0, float(np.max(np.abs(V))))):
            raise IlcValueError(f'polyhedron {self.name!r} is not convex or a face is not '
                                'ordered counter-clockwise from outside')

    def planes(self):
        """Outward unit normals ``N`` (F, 3) and offsets ``e`` (F,), ``N_f . Y = e_f``."""
        N, e = [], []
        for f in self.faces:
            P = self.vertices[list(f)]
            n = np.zeros(3)
            for a, b in zip(P, np.roll(P, -1, axis=0)):       # Newell's method
                n += np.cross(a, b)
            norm = np.linalg.norm(n)
            if norm < 1e-15:
                raise IlcValueError(f'face {f} of {self.name!r} is degenerate (zero area)')
            n /= norm
            N.append(n)
            e.append(float(n @ P.mean(axis=0)))
        return np.array(N), np.array(e)

    @property
    def normals(self):
        """Return the outward unit normal of every face, object frame, shape (F, 3)."""
        return self.planes()[0]

    def posed(self, R, p):
        """Return this polyhedron at pose ``(R, p)`` in the camera frame (a PosedObject)."""
        return PosedObject(self, as_rotation(R), _as_finite(np.reshape(p, -1), (3,), 'p'))


@dataclass(frozen=True)
class PosedObject:
    """A polyhedron at a pose ``(R, p)`` (``c_R_o``, ``c_p_o`` in m)."""

    shape: Polyhedron
    R: np.ndarray
    p: np.ndarray

    @property
    def vertices(self):
        """Vertices (V, 3) in the camera frame (m)."""
        return self.shape.vertices @ self.R.T + self.p

    def planes(self):
        """Return the faces' planes, camera frame: ``n`` (F, 3), ``h`` (F,), ``n.X + h = 0``."""
        N, e = self.shape.planes()
        n = N @ self.R.T
        return n, -(e + n @ self.p)


def _orient(vertices, faces):
    """Order every face counter-clockwise seen from outside (about the centroid)."""
    V = np.asarray(vertices, dtype=float)
    c = V.mean(axis=0)
    out = []
    for f in faces:
        P = V[list(f)]
        n = np.cross(P[1] - P[0], P[2] - P[0])
        out.append(tuple(f) if n @ (P.mean(axis=0) - c) > 0 else tuple(reversed(f)))
    return tuple(out)


def box_from_corners(corners, name='box'):
    """Return the box whose corner ``i + 2 j + 4 k`` is ``corners[i + 2 j + 4 k]``.

    Parameters
    ----------
    corners : array_like, shape (8, 3)
        Corners ordered as in :func:`ilc_ros.core.scenes.cube.cube_corners`
        (``D + i e1 + j e2 + k e3``), m.
    name : str
        Label.

    Returns
    -------
    Polyhedron
    """
    C = _as_finite(corners, (8, 3), 'corners')
    return Polyhedron(C, _orient(C, BOX_FACES), name)


def box(size, name='box'):
    """Return a box of edge lengths ``size`` (3,) (m) centred on its frame's origin."""
    s = _as_finite(np.reshape(size, -1), (3,), 'size')
    if np.any(s <= 0):
        raise IlcValueError(f'box edge lengths must be > 0; got {s.tolist()} m')
    idx = np.arange(8)
    corners = (np.column_stack((idx & 1, (idx >> 1) & 1, (idx >> 2) & 1)) - 0.5) * s
    return box_from_corners(corners, name)


def vs_cube(points_t=TRUE_POINTS):
    """Return the visual servoing's box in the tool frame (its corners hold P1, P2, P3).

    Parameters
    ----------
    points_t : array_like, shape (3, 3)
        The feature points in the tool frame (m); default the true points of
        :data:`ilc_ros.core.scenes.cube.TRUE_POINTS`.

    Returns
    -------
    Polyhedron
        Its frame is the tool frame: pose it with the tool pose ``(c_R_t, c_p_t)``.
    """
    return box_from_corners(cube_corners(_as_finite(points_t, (3, 3), 'points_t')), 'vs_cube')


def truncated_pyramid(base=0.12, top=0.06, height=0.06, name='truncated_pyramid'):
    """Return a square frustum: base ``base`` x ``base`` at z = 0, top at z = ``height`` (m).

    The frame's origin is the centre of the base; z points to the top. Side faces are inclined
    at ``atan(2 height / (base - top))`` to the base.
    """
    if not (base > top > 0 and height > 0):
        raise IlcValueError(f'need base > top > 0 and height > 0; got base {base}, top {top}, '
                            f'height {height} m')
    b, t = base / 2.0, top / 2.0
    sq = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)
    V = np.vstack([np.column_stack((sq * b, np.zeros(4))),
                   np.column_stack((sq * t, np.full(4, height)))])
    faces = [(0, 1, 2, 3), (4, 5, 6, 7)] + [(i, (i + 1) % 4, 4 + (i + 1) % 4, 4 + i)
                                            for i in range(4)]
    return Polyhedron(V, _orient(V, faces), name)


def shape_by_name(name):
    """Return ``vs_cube`` or ``truncated_pyramid`` (default dimensions) by name."""
    shapes = {'vs_cube': vs_cube, 'truncated_pyramid': truncated_pyramid}
    if name not in shapes:
        raise IlcValueError(f'unknown shape {name!r}; use one of {sorted(shapes)}')
    return shapes[name]()


def random_rotation(rng):
    """Return a rotation matrix drawn uniformly (Haar) with the generator ``rng``."""
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    return pin.Quaternion(q[3], q[0], q[1], q[2]).toRotationMatrix()


def random_pose(rng, shape, distance_range=(0.95, 1.25), lateral=0.05):
    """Return a random pose ``(R, p)`` that puts the shape's centroid in front of the camera.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of randomness.
    shape : Polyhedron
        The object; its vertex centroid is placed at depth ``U(distance_range)`` and lateral
        offsets ``U(-lateral, lateral)`` (m).
    distance_range : (float, float)
        Depth range (m).
    lateral : float
        Half range of x and y (m).

    Returns
    -------
    R : numpy.ndarray, shape (3, 3)
    p : numpy.ndarray, shape (3,)
    """
    R = random_rotation(rng)
    centre = np.array([rng.uniform(-lateral, lateral), rng.uniform(-lateral, lateral),
                       rng.uniform(*distance_range)])
    return R, centre - R @ shape.vertices.mean(axis=0)
