"""Pinhole camera (OpenCV projection) and the image Jacobian of Jiang and Unbehauen (eq. 24).

Frames: the static camera frame F_c has z along the optical axis, x right, y down (OpenCV).
Normalized image coordinates are ``x = X/Z, y = Y/Z`` (unit focal length); pixels are
``u = fx x + cx, v = fy y + cy`` (plus lens distortion, if any).
"""

from dataclasses import dataclass

import cv2
import numpy as np

from ilc_ros.core.errors import IlcValueError


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics (pixels) and distortion (OpenCV's k1, k2, p1, p2, k3) of a camera."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int = 640
    height: int = 480
    distortion: tuple = (0.0, 0.0, 0.0, 0.0, 0.0)

    @classmethod
    def from_lens(cls, focal_mm=16.0, pixel_um=10.0, width=640, height=480,
                  distortion=(0.0, 0.0, 0.0, 0.0, 0.0)):
        """Build a camera with square pixels of ``pixel_um``, principal point at the centre."""
        if not (focal_mm > 0 and pixel_um > 0):
            raise IlcValueError(f'focal length and pixel size must be > 0; got {focal_mm} mm, '
                                f'{pixel_um} um')
        f = focal_mm * 1e-3 / (pixel_um * 1e-6)
        return cls(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height,
                   tuple(float(d) for d in distortion))

    @property
    def K(self):
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist(self):
        """Distortion coefficients as an array."""
        return np.asarray(self.distortion, dtype=float)

    def project(self, points_c):
        """Pixels (N, 2) of points (N, 3) given in the camera frame (m); all must have Z > 0."""
        pts = np.asarray(points_c, dtype=float).reshape(-1, 3)
        if np.any(pts[:, 2] <= 1e-9):
            raise IlcValueError(f'point behind or on the camera plane: Z = {pts[:, 2].tolist()}')
        px, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), self.K, self.dist)
        return px.reshape(-1, 2)

    def normalize(self, pixels):
        """Return normalized coordinates (N, 2) of pixels (N, 2), undoing the distortion."""
        px = np.asarray(pixels, dtype=float).reshape(-1, 1, 2)
        if not np.any(self.dist):
            return np.column_stack(((px[:, 0, 0] - self.cx) / self.fx,
                                    (px[:, 0, 1] - self.cy) / self.fy))
        return cv2.undistortPoints(px, self.K, self.dist).reshape(-1, 2)

    def in_image(self, pixels, margin=0.0):
        """Per point: whether it lies inside the image (with ``margin`` pixels to spare)."""
        px = np.asarray(pixels, dtype=float).reshape(-1, 2)
        return ((px[:, 0] >= margin) & (px[:, 0] <= self.width - 1 - margin)
                & (px[:, 1] >= margin) & (px[:, 1] <= self.height - 1 - margin))


def point_jacobian(x, y, Z):
    """2x6 image Jacobian of one point (eq. 24): ``d(x, y)/dt = J [V', omega]``.

    ``V'`` and ``omega`` describe the motion of the point in the camera frame,
    ``dP/dt = omega x P + V'``; ``(x, y)`` normalized coordinates, ``Z`` depth (m).
    """
    return np.array([[1.0 / Z, 0.0, -x / Z, -x * y, 1.0 + x * x, -y],
                     [0.0, 1.0 / Z, -y / Z, -1.0 - y * y, x * y, x]])


def image_jacobian(xy, Z):
    """6x6 Jacobian of three points: rows (x1, y1, x2, y2, x3, y3); ``xy`` (3, 2), ``Z`` (3,)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return np.vstack([point_jacobian(x, y, z) for (x, y), z in zip(xy, np.asarray(Z, float))])


def skew(v):
    """Cross-product matrix ``[v x]``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def theta_matrix(p_origin):
    """``Theta`` of eq. (23): ``T' = Theta T`` with ``V' = V + p x omega``."""
    th = np.eye(6)
    th[:3, 3:] = skew(np.asarray(p_origin, dtype=float))
    return th


def theta_inverse(p_origin):
    """``Theta^{-1}``: ``V = V' - p x omega``."""
    th = np.eye(6)
    th[:3, 3:] = -skew(np.asarray(p_origin, dtype=float))
    return th
