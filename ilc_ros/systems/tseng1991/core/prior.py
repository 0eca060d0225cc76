"""A measured prior for the visual servoing's feature points P1, P2, P3 (ours).

The Jiang-Unbehauen controller (jiang2002's ``VisualIlcConfig``, from its package face
:mod:`ilc_ros.systems.jiang2002`) starts from a prior of the three feature points in the tool
frame (eq. (28): 9 values) and a box ``+-Delta`` that the depth learning keeps them in. The
laser grid measures the cube's visible faces (planes in the camera frame); the camera sees the
markers at the points' pixels; the robot knows the tool's pose ``(c_R_t, c_p_t)``. Then:

* each marker's ray ``X = t x`` (``x = (a/q, b/q, 1)``) meets the cube where it enters it: for a
  convex polyhedron, the entry is the largest ray parameter over the faces turned towards the
  camera, ``t = max_f h_f / (-n_f . x)`` (a corner lies on up to three faces; they agree there);
* the point in the tool frame is ``P = c_R_t^T (X - c_p_t)``;
* its covariance comes from the face's plane uncertainty (``sigma_normal``, ``sigma_distance``
  of the estimate), the marker's pixel noise and the tool pose's noise, by first-order
  propagation (finite differences); the box is ``Delta = max(min_delta, n_sigma * largest
  standard deviation)``, so the controller's projection box contains the true points with
  about ``n_sigma``-sigma confidence if the model holds (bias is not covered; see
  :func:`ilc_ros.systems.tseng1991.core.accuracy.prior_accuracy` for measured errors).

The box applies per coordinate of every point, as ``VisualIlcConfig.box`` does.
"""

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.systems.tseng1991.core.scene import as_rotation

# Used when an estimate carries no standard error (the vp and direct routes).
FALLBACK_SIGMA_NORMAL = np.radians(0.5)      # rad
FALLBACK_SIGMA_DISTANCE = 0.005              # fraction of the distance


@dataclass(frozen=True)
class PointPrior:
    """The measured prior of the feature points.

    Attributes
    ----------
    points_t : numpy.ndarray, shape (3, 3)
        P1, P2, P3 in the tool frame (m), one per row: ``VisualIlcConfig.prior``.
    sigma_t : numpy.ndarray, shape (3, 3)
        Standard deviations of each coordinate (m).
    delta : float
        The box half width (m): ``VisualIlcConfig.box``.
    points_c : numpy.ndarray, shape (3, 3)
        The points in the camera frame (m).
    faces : tuple of int
        Per point, the index (into the faces given) of the face its ray entered.
    """

    points_t: np.ndarray
    sigma_t: np.ndarray
    delta: float
    points_c: np.ndarray
    faces: tuple

    def as_config(self):
        """Return ``{'prior': ((x, y, z),) * 3, 'box': delta}`` for ``VisualIlcConfig``."""
        return {'prior': tuple(tuple(float(v) for v in row) for row in self.points_t),
                'box': float(self.delta)}

    def as_params(self):
        """Return ``{'prior': [9 values], 'box': delta}``: jiang2002 controller parameters."""
        return {'prior': [float(v) for v in self.points_t.reshape(-1)], 'box': float(self.delta)}


def _entry(x, normals, dists):
    """Entry parameter ``t`` and face index of the ray ``t x`` into the convex set of faces."""
    den = normals @ x
    front = den < -1e-9
    if not np.any(front):
        raise IlcValueError(f'the ray {x.round(4).tolist()} meets no measured face from the front')
    t = np.where(front, dists / np.where(front, -den, 1.0), -np.inf)
    f = int(np.argmax(t))
    return float(t[f]), f


def _tangent(n):
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(n, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def feature_point_prior(faces, marker_pixels, camera, tool_pose, pixel_sigma=0.2,
                        tool_sigma=(0.0, 0.0), n_sigma=3.0, min_delta=0.005):
    """Turn a laser-grid measurement of the cube into the controller's prior and box.

    Parameters
    ----------
    faces : sequence of FaceEstimate
        The cube's measured faces (camera frame), e.g. ``measure(..., route='object')``;
        only faces of the cube should be given (not the background).
    marker_pixels : array_like, shape (3, 2)
        Pixels of P1, P2, P3 in the same camera (e.g. the demonstration's first frame).
    camera : PinholeCamera
        The camera.
    tool_pose : (array_like (3, 3), array_like (3,))
        ``(c_R_t, c_p_t)``: the tool's pose in the camera frame (m) when the image was taken.
    pixel_sigma : float
        Standard deviation of the marker pixels (px).
    tool_sigma : (float, float)
        Standard deviations of the tool pose: rotation (rad, each axis) and position (m).
    n_sigma : float
        Width of the box in standard deviations.
    min_delta : float
        Smallest box half width (m).

    Returns
    -------
    PointPrior

    Raises
    ------
    IlcDimensionError
        Wrong shapes.
    IlcValueError
        No face, non-finite input, or a marker ray that meets no measured face.
    """
    if len(faces) == 0:
        raise IlcValueError('no measured face to build the prior from')
    px = np.asarray(marker_pixels, dtype=float)
    if px.shape != (3, 2):
        raise IlcDimensionError(f'marker_pixels must be (3, 2); got {px.shape}')
    if not np.all(np.isfinite(px)):
        raise IlcValueError(f'marker pixels must be finite; got {px.tolist()}')
    R_t = as_rotation(tool_pose[0], 'tool rotation')
    p_t = np.asarray(tool_pose[1], dtype=float).reshape(-1)
    if p_t.shape != (3,) or not np.all(np.isfinite(p_t)):
        raise IlcDimensionError(f'tool position must be 3 finite values; got {p_t.tolist()}')
    for name, v in (('pixel_sigma', pixel_sigma), ('n_sigma', n_sigma),
                    ('min_delta', min_delta)):
        if not (np.isfinite(v) and v >= 0):
            raise IlcValueError(f'{name} must be finite and >= 0; got {v}')
    N = np.array([f.normal for f in faces], dtype=float)
    H = np.array([f.distance for f in faces], dtype=float)
    if not (np.all(np.isfinite(N)) and np.all(np.isfinite(H))):
        raise IlcValueError('a face estimate is not finite')
    sn = np.array([f.sigma_normal if np.isfinite(f.sigma_normal) else FALLBACK_SIGMA_NORMAL
                   for f in faces])
    sh = np.array([f.sigma_distance if np.isfinite(f.sigma_distance)
                   else FALLBACK_SIGMA_DISTANCE * f.distance for f in faces])
    rot_sigma, pos_sigma = (float(v) for v in tool_sigma)

    def point_t(pix, N_, H_, R_, p_):
        x = np.append(camera.normalize(pix.reshape(1, 2))[0], 1.0)
        t, f = _entry(x, N_, H_)
        return R_.T @ (t * x - p_), f, t * x

    pts_t, pts_c, used, sig = [], [], [], []
    for j in range(3):
        P, f, Xc = point_t(px[j], N, H, R_t, p_t)
        cols = []
        eps = 1e-6
        # Parameters: pixel (2), plane f tilt (2) and distance, tool rotation (3), position (3).
        e1, e2 = _tangent(N[f])
        perturb = [(s, 'px', i) for i, s in enumerate((pixel_sigma, pixel_sigma))]
        perturb += [(sn[f], 'tilt', e) for e in (e1, e2)] + [(sh[f], 'h', None)]
        perturb += [(rot_sigma, 'rot', e) for e in np.eye(3)]
        perturb += [(pos_sigma, 'pos', e) for e in np.eye(3)]
        for s, kind, e in perturb:
            if s == 0:
                continue
            out = []
            for sign in (1.0, -1.0):
                pix, N_, H_, R_, p_ = px[j].copy(), N.copy(), H.copy(), R_t, p_t
                if kind == 'px':
                    pix[e] += sign * eps
                elif kind == 'tilt':
                    N_[f] = pin.exp3(sign * eps * e) @ N_[f]
                elif kind == 'h':
                    H_[f] += sign * eps
                elif kind == 'rot':
                    R_ = pin.exp3(sign * eps * e) @ R_t
                else:
                    p_ = p_t + sign * eps * e
                out.append(point_t(pix, N_, H_, R_, p_)[0])
            cols.append((out[0] - out[1]) / (2 * eps) * s)
        J = np.column_stack(cols) if cols else np.zeros((3, 1))
        sig.append(np.sqrt(np.sum(J ** 2, axis=1)))
        pts_t.append(P)
        pts_c.append(Xc)
        used.append(f)
    sig = np.array(sig)
    delta = max(float(min_delta), float(n_sigma) * float(np.max(sig)))
    return PointPrior(np.array(pts_t), sig, delta, np.array(pts_c), tuple(used))


def paper_prior():
    """Return the hand-set prior (28) and box of :class:`VisualIlcConfig` ((3, 3) m, m)."""
    from ilc_ros.systems.jiang2002 import VisualIlcConfig
    cfg = VisualIlcConfig()
    return np.array(cfg.prior, dtype=float), float(cfg.box)


def render_laser_image(camera, tool_pose, points_t=None, settings=None, noise_sigma=0.0,
                       rng=None):
    """Render the laser-grid image of the visual servoing's cube held at ``tool_pose``.

    The simulated laser shot a demonstration starts with: the cube whose corners hold the
    feature points (:func:`.scene.vs_cube`), at the tool pose, under the default projector of
    :mod:`.settings` (or ``settings``), with the background plane.

    Parameters
    ----------
    camera : PinholeCamera
        The static camera (e.g. the visual servoing's ``PinholeCamera.from_lens()``).
    tool_pose : (array_like (3, 3), array_like (3,))
        ``(c_R_t, c_p_t)`` (m), e.g. ``teacher_pose(0.0)``.
    points_t : array_like, shape (3, 3), optional
        The cube's true feature points in the tool frame (default: the visual servoing's).
    settings : dict, optional
        :mod:`.settings` (projector, renderer); ``noise_sigma`` is taken from the argument.
    noise_sigma : float
        Gaussian image noise (grey levels).
    rng : numpy.random.Generator or int, optional
        Needed when ``noise_sigma > 0``.

    Returns
    -------
    numpy.ndarray, shape (H, W), uint8
        The mono8 image.
    """
    from ilc_ros.core.scenes.cube import TRUE_POINTS
    from ilc_ros.systems.tseng1991.core.projector import GridProjector
    from ilc_ros.systems.tseng1991.core.render import render
    from ilc_ros.systems.tseng1991.core.scene import vs_cube
    from ilc_ros.systems.tseng1991.core.settings import merge_settings
    s = merge_settings(dict(settings or {}, noise_sigma=float(noise_sigma)))
    R = as_rotation(tool_pose[0], 'tool rotation')
    cube = vs_cube(TRUE_POINTS if points_t is None else points_t)
    return render([cube.posed(R, np.asarray(tool_pose[1], dtype=float))], camera,
                  GridProjector.from_settings(s), s, rng=rng).image


def measure_prior(laser_image, marker_pixels, camera, tool_pose, calibration=None,
                  settings=None, max_distance=0.3, **prior_options):
    """Measure the cube in a laser-grid image and return the feature points' prior and box.

    The faces are measured by the ``object`` route with a box model (the cube's faces share
    one rotation); only the faces the box model accepted and whose centroid lies within
    ``max_distance`` of the tool origin are used (the background plane, which the grid also
    lights, is neither), then :func:`feature_point_prior`.

    Parameters
    ----------
    laser_image : numpy.ndarray, shape (H, W), uint8
        The projector-lit mono8 image at the demonstration's start (e.g.
        :func:`render_laser_image`).
    marker_pixels : array_like, shape (3, 2)
        P1, P2, P3 in the same camera at the same instant (px): the demonstration's first
        ``camera/features`` sample.
    camera : PinholeCamera
        The camera of both.
    tool_pose : (array_like (3, 3), array_like (3,))
        ``(c_R_t, c_p_t)``: the tool's pose in the camera frame (m) at that instant.
    calibration : ProjectorCalibration, optional
        The projector's calibrated axes and pitch (default: the default projector's exact
        ones, as the laser_grid node's default parameters).
    settings : dict, optional
        :mod:`.settings` of the pipeline (``route`` is set to ``object``).
    max_distance : float
        Largest distance (m) of a face centroid from the tool origin.
    **prior_options
        ``pixel_sigma``, ``tool_sigma``, ``n_sigma``, ``min_delta`` of
        :func:`feature_point_prior`.

    Returns
    -------
    PointPrior
        ``.as_params()`` gives ``{'prior': [9 values, m], 'box': Delta (m)}`` for the jiang2002
        controller; ``.as_config()`` the same for ``VisualIlcConfig``.

    Raises
    ------
    GridNotFound
        No face in the image.
    IlcValueError
        No face of the cube near the tool, or a marker ray meets none of them.
    """
    from ilc_ros.systems.tseng1991.core.pipeline import measure
    from ilc_ros.systems.tseng1991.core.projector import GridProjector
    from ilc_ros.systems.tseng1991.core.scene import box
    from ilc_ros.systems.tseng1991.core.settings import merge_settings
    s = merge_settings(dict(settings or {}, route='object'))
    if calibration is None:
        calibration = GridProjector.from_settings(s).calibration()
    p_t = np.asarray(tool_pose[1], dtype=float).reshape(-1)
    faces = measure(laser_image, camera, calibration, s, shape=box((1.0, 1.0, 1.0)))
    cube = [f for f in faces if f.object_face >= 0
            and np.linalg.norm(f.centroid - p_t) <= max_distance]
    if not cube:
        raise IlcValueError(f'no face of the cube within {max_distance} m of the tool origin '
                            f'among the {len(faces)} faces measured')
    return feature_point_prior(cube, marker_pixels, camera, tool_pose, **prior_options)
