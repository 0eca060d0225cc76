"""Laser calibration: the projector's axes in the camera frame from one image of a plane.

The paper (section II-B) determines the axes ``x_r``, ``y_r``, ``z_r`` "based on the same method
... that is used to determine the orientation of an unknown polyhedral surface", with "a planar
surface with a known orientation (say, parallel to the grid plate)". The procedure and the
analysis below are ours.

**Plane parallel to the plate** (:func:`calibrate_parallel`). Its normal is ``z_r`` and on it
the two families of lines are a *square* lattice of pitch ``d`` aligned with ``x_r`` and
``y_r``: grid point ``(k, l)`` is at ``o' + k d x_r + l d y_r`` (unknown origin ``o'``). That
is a planar calibration target of known metric geometry, so its pose follows from the image
by planar PnP (``cv2.solvePnP`` with IPPE, then Levenberg-Marquardt on all grid points); the
pose's rotation columns are ``x_r``, ``y_r`` and the plane normal ``z_r``. Label axes and signs
are fixed by convention (``z_r`` along the beam, away from the camera; ``x_r`` the axis closer to
the camera's x; right-handed) or by rough ``prior`` axes.

**Why a plane of generic known orientation is not enough for the paper's method.** The
orientation method sees each family only through its line direction on the plane,
``t_j = n_j x n``. With ``n`` known and fixed, each ``t_j`` is a unit vector in the plane: one
angle per family, two numbers for the three parameters of the projector's rotation. The
missing one is a rotation of the projector that turns both sheet normals within the planes
``span(n, n_j)``: it leaves every line direction unchanged and only changes the spacings
``d / sin(theta_j)``. With the plane parallel to the plate the constraint ``n = z_r`` ties the
plane to the projector, ``t_1 = -y_r`` and ``t_2 = x_r`` are the axes themselves, and all three
parameters are determined. :func:`observability` gives the singular values of the observables'
Jacobian: for the default set-up and a plane 30 degrees off the plate, directions only
``(1.42, 0.069, 3e-11)`` (rank 2) against ``(1.41, 1, 1)`` for the parallel plane.

**With the pitch it is enough.** Adding the ratio of the two families' spacings (known pitch,
unknown distance) restores rank 3 (``(1.42, 0.098, 0.069)``), and :func:`calibrate_known_plane`
fits the full grid model with the plane's normal fixed. Measured
(:func:`ilc_ros.systems.tseng1991.core.accuracy.calibration_accuracy`, 10 random set-ups,
0.5 px grid-point noise, largest axis error): parallel plane 0.055 deg median (0.079 p95),
generic known plane 0.041 deg (0.106). The generic plane is not worse conditioned here: the
parallel plane has to find its own tilt from the foreshortening of a square lattice seen
nearly head-on, which the known normal supplies. Each method passes its assumption's error on:
the parallel plane tilted by 0.5 deg gives 0.44 deg axis error, a generic plane whose normal is
known to 0.5 deg gives 0.25 deg. So the paper's choice is the practical one (parallelism to the
plate is a mechanical property of the set-up, the orientation of a generic plane in the camera
frame is one more thing to measure), not the only possible one.
"""

from dataclasses import dataclass

import cv2
import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.systems.tseng1991.core.projector import ProjectorCalibration
from ilc_ros.systems.tseng1991.core.scene import as_rotation

MAX_CALIBRATION_POINTS = 400    # grid points used by the known-plane fit at most


@dataclass(frozen=True)
class CalibrationResult:
    """Outcome of a laser calibration.

    Attributes
    ----------
    calibration : ProjectorCalibration
        The axes ``x_r``, ``y_r`` (camera frame) and the pitch.
    R : numpy.ndarray, shape (3, 3)
        Columns ``x_r``, ``y_r``, ``z_r``.
    plane_normal : numpy.ndarray, shape (3,)
        Normal of the calibration plane (towards the camera).
    plane_distance : float
        Its distance from the camera centre (m).
    rms_px : float
        Rms reprojection error of the grid points (px).
    sigma_axes : float
        Standard error of the axes' directions (rad), from the fit's covariance.
    n_points : int
        Grid points used.
    """

    calibration: ProjectorCalibration
    R: np.ndarray
    plane_normal: np.ndarray
    plane_distance: float
    rms_px: float
    sigma_axes: float
    n_points: int


def _check_face(face, min_points=8):
    labels = np.asarray(face.labels)
    if len(labels) < min_points:
        raise IlcValueError(f'calibration needs at least {min_points} grid points on the plane; '
                            f'got {len(labels)}')
    if len(np.unique(labels[:, 0])) < 3 or len(np.unique(labels[:, 1])) < 3:
        raise IlcValueError('calibration needs at least 3 lines of each family on the plane')
    return labels.astype(float), np.asarray(face.points, dtype=float)


def _fix_axes(R, prior=None):
    """Choose the labelling of the lattice axes (swap, signs) that gives the projector axes.

    Candidates are the 8 right-handed frames ``(+-r_a, +-r_b, z)`` with ``z`` the plane normal
    sign that points away from the camera (along the beam).
    """
    r1, r2, r3 = R[:, 0], R[:, 1], R[:, 2]
    z = r3 if r3[2] > 0 else -r3
    cands = []
    for a, b in ((r1, r2), (r2, r1)):
        for sa in (1.0, -1.0):
            x = sa * a
            cands.append(np.column_stack((x, np.cross(z, x), z)))
    if prior is not None:
        P = as_rotation(prior, 'prior')
        return max(cands, key=lambda C: np.trace(C.T @ P))
    return max(cands, key=lambda C: C[0, 0])


def _pose_fit(obj, img, R0, t0, scale):
    def fun(x):
        R = pin.exp3(x[:3]) @ R0
        X = obj @ R.T + x[3:]
        return ((X[:, :2] / X[:, 2:3]) - img).ravel() * scale
    res = least_squares(fun, np.concatenate((np.zeros(3), t0)), method='lm', xtol=1e-14,
                        ftol=1e-14, gtol=1e-14)
    R = pin.exp3(res.x[:3]) @ R0
    m = len(res.fun)
    s2 = 2 * res.cost / max(m - 6, 1)
    try:
        cov = s2 * np.linalg.inv(res.jac.T @ res.jac)
        sig = float(np.sqrt(max(np.max(np.linalg.eigvalsh(cov[:3, :3])), 0.0)))
    except np.linalg.LinAlgError:
        sig = float('nan')
    return R, res.x[3:], float(np.sqrt(s2)), sig


def calibrate_parallel(face, camera, pitch, prior=None):
    """Projector axes from the grid on a plane parallel to the plate (module docstring).

    Parameters
    ----------
    face : FaceGrid
        The calibration plane's lattice (the largest face of
        :func:`ilc_ros.systems.tseng1991.core.grid.extract_grid` on its image).
    camera : PinholeCamera
        Intrinsics (for the pixel scale).
    pitch : float
        ``d`` (m).
    prior : array_like, shape (3, 3), optional
        Rough projector axes (columns); only used to pick among the lattice's symmetric
        labellings (any prior within 45 degrees works).

    Returns
    -------
    CalibrationResult

    Raises
    ------
    IlcValueError
        Too few grid points or lines, or a failed pose fit.
    """
    if not (np.isfinite(pitch) and pitch > 0):
        raise IlcValueError(f'pitch must be > 0; got {pitch} m')
    labels, pts = _check_face(face)
    obj = np.column_stack((labels * pitch, np.zeros(len(labels))))
    ok, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, pts.reshape(-1, 1, 2), np.eye(3), None,
                                              flags=cv2.SOLVEPNP_IPPE)
    if not ok or len(rvecs) == 0:
        raise IlcValueError('planar pose (IPPE) failed on the calibration grid')
    best = None
    for rv, tv in zip(rvecs, tvecs):
        R0, _ = cv2.Rodrigues(rv)
        R, t, rms, sig = _pose_fit(obj, pts, R0, tv.ravel(), camera.fx)
        if best is None or rms < best[2]:
            best = (R, t, rms, sig)
    R, t, rms, sig = best
    n = R[:, 2] if R[:, 2] @ t < 0 else -R[:, 2]
    h = float(-n @ t)
    Rp = _fix_axes(R, prior)
    return CalibrationResult(ProjectorCalibration(Rp[:, 0], Rp[:, 1], pitch), Rp, n, h, rms,
                             sig, len(labels))


def calibrate_known_plane(face, camera, pitch, plane_normal, prior):
    """Projector axes from the grid on a plane of known, generic orientation (module docstring).

    The grid model (R1) of :mod:`.refine` with the plane's normal fixed is fitted for the
    projector rotation (3 parameters), the plane's distance and the two sheet offsets, from
    every labelling of the lattice (which axis is which family, signs); the sheets being
    invariant under quarter turns of the plate, the result is the equivalent rotation closest
    to ``prior``. Unlike :func:`calibrate_parallel` it needs a starting rotation (``prior``,
    e.g. the mechanical design, within a few degrees).

    Parameters
    ----------
    face : FaceGrid
        The plane's lattice.
    camera : PinholeCamera
        Intrinsics.
    pitch : float
        ``d`` (m).
    plane_normal : array_like, shape (3,)
        The plane's known unit normal in the camera frame (towards the camera).
    prior : array_like, shape (3, 3)
        Starting projector axes (columns).

    Returns
    -------
    CalibrationResult
    """
    labels, pts = _check_face(face)
    n = np.asarray(plane_normal, dtype=float).reshape(-1)
    if n.shape != (3,):
        raise IlcDimensionError(f'plane_normal must have 3 values; got {n.shape}')
    if not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-12:
        raise IlcValueError(f'plane_normal must be finite and non-zero; got {n.tolist()}')
    n = n / np.linalg.norm(n)
    R0 = as_rotation(prior, 'prior')
    if len(labels) > MAX_CALIBRATION_POINTS:        # plenty: keep an even subset
        step = int(np.ceil(len(labels) / MAX_CALIBRATION_POINTS))
        labels, pts = labels[::step], pts[::step]
    x = np.column_stack((pts, np.ones(len(pts))))
    starts = []
    for perm in ((0, 1), (1, 0)):
        for signs in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
            lab = labels * signs
            # Linear start: n_a . X = k d + c_a with X = -h x / (n . x), for (h, c_a, c_b).
            rows, rhs = [], []
            for axis in (0, 1):
                g = -(x @ R0[:, perm[axis]]) / (x @ n)
                one = np.zeros((len(x), 2))
                one[:, axis] = -1.0
                rows.append(np.column_stack((g, one)))
                rhs.append(lab[:, axis] * pitch)
            A, b = np.vstack(rows), np.concatenate(rhs)
            sol, *_ = np.linalg.lstsq(A, b, rcond=None)
            if sol[0] > 0:
                starts.append((float(np.sum((A @ sol - b) ** 2)), perm, lab, sol))
    best = None
    for _, perm, lab, sol in sorted(starts, key=lambda st: st[0])[:2]:   # the two best starts
        def fun(p, lab=lab, perm=perm):
            R = pin.exp3(p[:3]) @ R0
            A = np.vstack((n, R[:, perm[0]], R[:, perm[1]]))
            rhs = np.column_stack((np.full(len(lab), -p[3]), lab * pitch + p[4:6]))
            X = np.linalg.solve(A, rhs.T)
            return ((X[:2] / X[2]).T - pts).ravel() * camera.fx
        try:
            res = least_squares(fun, np.concatenate((np.zeros(3), sol)), method='lm',
                                max_nfev=2000)
        except (ValueError, np.linalg.LinAlgError):
            continue
        if not np.all(np.isfinite(res.x)) or res.x[3] <= 0:
            continue
        if best is None or res.cost < best.cost:
            best = res
    if best is None:
        raise IlcValueError('the known-plane calibration fit failed for every labelling')
    R = pin.exp3(best.x[:3]) @ R0
    # The sheets are invariant under quarter turns of the plate about z_r: take the one
    # closest to the prior.
    quarter = [R @ pin.exp3(np.array([0.0, 0.0, k * np.pi / 2])) for k in range(4)]
    R = max(quarter, key=lambda C: np.trace(C.T @ R0))
    s2 = 2 * best.cost / max(len(best.fun) - 6, 1)
    try:
        cov = s2 * np.linalg.inv(best.jac.T @ best.jac)
        sig = float(np.sqrt(max(np.max(np.linalg.eigvalsh(cov[:3, :3])), 0.0)))
    except np.linalg.LinAlgError:
        sig = float('nan')
    return CalibrationResult(ProjectorCalibration(R[:, 0], R[:, 1], pitch), R, n,
                             float(best.x[3]), float(np.sqrt(s2)), sig, len(labels))


def observability(projector_R, plane_normal=None, spacing=False, eps=1e-6):
    """Singular values of the calibration observables' Jacobian w.r.t. the projector rotation.

    Observables: the unit line directions ``t_j = n_j x n / |n_j x n|`` of both families on the
    calibration plane (what the orientation method measures) and, with ``spacing``, the ratio
    ``sin(theta_2) / sin(theta_1)`` of the families' spacings (what the pitch adds when the
    plane's distance is unknown).

    Parameters
    ----------
    projector_R : array_like, shape (3, 3)
        True projector axes (columns).
    plane_normal : array_like, shape (3,), optional
        A known, fixed plane normal (camera frame); None for the plane parallel to the plate
        (``n = z_r``, moving with the projector).
    spacing : bool
        Include the spacing ratio.
    eps : float
        Finite-difference step (rad).

    Returns
    -------
    numpy.ndarray, shape (3,)
        Singular values, descending; a (numerically) zero last one means a rotation of the
        projector that the observables cannot see.
    """
    R = as_rotation(projector_R, 'projector_R')

    def obs(w):
        Rw = pin.exp3(w) @ R
        n = Rw[:, 2] if plane_normal is None else np.asarray(plane_normal, float)
        n = n / np.linalg.norm(n)
        out = []
        sins = []
        for j in (0, 1):
            t = np.cross(Rw[:, j], n)
            sins.append(np.linalg.norm(t))
            out.append(t / np.linalg.norm(t))
        v = np.concatenate(out)
        return np.append(v, sins[1] / sins[0]) if spacing else v
    J = np.column_stack([(obs(eps * e) - obs(-eps * e)) / (2 * eps) for e in np.eye(3)])
    return np.linalg.svd(J, compute_uv=False)
