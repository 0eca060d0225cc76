"""Sub-pixel image positions of the three coloured markers P1, P2, P3 (red, green, blue).

Per marker ``j`` of dominant BGR channel ``c`` the weight image is the colour difference
``w = max(0, I_c - max(I_other))`` (OpenCV's saturating ``subtract``): zero on anything grey
(background, the cube's faces and edges, see :mod:`ilc_ros.core.scenes.cube`),
255 inside a pure marker and ``255 alpha`` where the marker covers a fraction ``alpha`` of a
pixel on its anti-aliased rim. The blobs are the connected components of ``w > threshold``; a
blob's position is the ``w``-weighted centroid over the component grown by ``rim_px`` pixels (which
takes in the faint rim), its area ``sum(w) / 255`` pixels.

Identity comes from colour. With several acceptable blobs of one colour the one nearest the
marker's previous position is taken (the largest if there is none yet). A marker is not found
(``found[j]`` False, its pixels NaN: never a made-up position) when no blob of its colour is
acceptable: area outside ``[min_area_ratio, max_area_ratio]`` times the expected ``pi r^2``
(partly occluded, or not a marker), or touching the image border (cut off, so its centroid
would be biased inwards) unless ``reject_border`` is False, or, with ``max_jump_px``, farther
than that from the previous position.
"""

import cv2
import numpy as np

from ilc_ros.core.errors import IlcDimensionError, IlcError, IlcValueError

MARKER_NAMES = ('P1', 'P2', 'P3')
MARKER_CHANNELS = (2, 1, 0)        # BGR channel of P1 (red), P2 (green), P3 (blue)


class FeatureError(IlcError):
    """A marker needed by the controller was not found in the image."""

    def __init__(self, missing, names=MARKER_NAMES):
        self.missing = tuple(int(j) for j in missing)
        self.names = tuple(names[j] for j in self.missing)
        what = ', '.join(f'{names[j]} (marker {j})' for j in self.missing)
        super().__init__(f'feature point{"s" if len(self.missing) > 1 else ""} {what} not '
                         'found in the image (occluded, outside the image or cut off at its '
                         'border)')


def require_all(pixels, found, names=MARKER_NAMES):
    """Return ``pixels`` (3, 2) if every marker was found; raise :class:`FeatureError` if not.

    Parameters
    ----------
    pixels : array_like, shape (n, 2)
        Positions from :meth:`MarkerExtractor.extract`.
    found : array_like of bool, shape (n,)
        Which markers were found.
    names : sequence of str
        Marker names for the message.

    Returns
    -------
    numpy.ndarray, shape (n, 2)
        The pixels, as floats.

    Raises
    ------
    FeatureError
        Naming the missing markers (``.missing`` holds their indices, ``.names`` their names).
    """
    found = np.asarray(found, dtype=bool).reshape(-1)
    missing = np.flatnonzero(~found)
    if missing.size:
        raise FeatureError(missing, names)
    return np.asarray(pixels, dtype=float).reshape(-1, 2)


class MarkerExtractor:
    """Find the three markers in BGR images, frame after frame; see the module docstring.

    Parameters
    ----------
    marker_radius_px : float
        Expected marker radius (pixels); sets the expected area ``pi r^2``.
    threshold : int
        Colour difference (0..255) above which a pixel seeds a blob (half coverage: 128).
    min_area_ratio, max_area_ratio : float
        Accepted blob area, as a fraction of the expected one.
    rim_px : int
        Pixels by which a blob is grown for its centroid, to take in the anti-aliased rim.
    reject_border : bool
        Reject blobs within ``rim_px`` of the image border (cut off, biased centroids).
    max_jump_px : float, optional
        Reject a blob farther than this from the marker's previous position.
    channels : sequence of int
        Dominant BGR channel of each marker (default: red, green, blue as drawn by
        :func:`ilc_ros.core.scenes.cube.render_cube`).
    """

    def __init__(self, marker_radius_px=6.0, threshold=100, min_area_ratio=0.6,
                 max_area_ratio=3.0, rim_px=2, reject_border=True, max_jump_px=None,
                 channels=MARKER_CHANNELS):
        if not (np.isfinite(marker_radius_px) and marker_radius_px > 0):
            raise IlcValueError(f'marker_radius_px must be > 0; got {marker_radius_px}')
        if not 0 < threshold < 255:
            raise IlcValueError(f'threshold must be in 1..254; got {threshold}')
        if not 0 <= min_area_ratio < max_area_ratio:
            raise IlcValueError('need 0 <= min_area_ratio < max_area_ratio; got '
                                f'{min_area_ratio}, {max_area_ratio}')
        if int(rim_px) < 0:
            raise IlcValueError(f'rim_px must be >= 0; got {rim_px}')
        if max_jump_px is not None and not max_jump_px > 0:
            raise IlcValueError(f'max_jump_px must be > 0 or None; got {max_jump_px}')
        channels = tuple(int(c) for c in channels)
        if any(c not in (0, 1, 2) for c in channels):
            raise IlcValueError(f'channels must be BGR indices 0..2; got {channels}')
        self.marker_radius_px = float(marker_radius_px)
        self.threshold = int(threshold)
        self.min_area_ratio = float(min_area_ratio)
        self.max_area_ratio = float(max_area_ratio)
        self.rim_px = int(rim_px)
        self.reject_border = bool(reject_border)
        self.max_jump_px = None if max_jump_px is None else float(max_jump_px)
        self.channels = channels
        self.expected_area = np.pi * self.marker_radius_px ** 2
        self._kernel = cv2.getStructuringElement(
            cv2.MORPH_RECT, (2 * self.rim_px + 1, 2 * self.rim_px + 1))
        self.reset()

    @property
    def n_markers(self):
        """Return the number of markers tracked."""
        return len(self.channels)

    def reset(self, previous=None):
        """Forget the markers' previous positions (or set them, (n, 2), NaN for unknown)."""
        if previous is None:
            self.previous = np.full((self.n_markers, 2), np.nan)
        else:
            prev = np.asarray(previous, dtype=float)
            if prev.shape != (self.n_markers, 2):
                raise IlcDimensionError(f'previous must be ({self.n_markers}, 2); got '
                                        f'{prev.shape}')
            self.previous = prev.copy()

    def extract(self, image):
        """Locate the markers in one BGR image.

        Parameters
        ----------
        image : numpy.ndarray, shape (H, W, 3), uint8
            The camera image (BGR).

        Returns
        -------
        pixels : numpy.ndarray, shape (n, 2)
            Sub-pixel ``(u, v)`` of each marker; NaN where not found.
        found : numpy.ndarray of bool, shape (n,)
            Which markers were found. The positions of the found ones become the previous
            positions for the next call (a lost marker keeps its last known one).
        """
        img = np.asarray(image)
        if img.ndim != 3 or img.shape[2] != 3:
            raise IlcDimensionError(f'image must be (H, W, 3) BGR; got shape {img.shape}')
        if img.dtype != np.uint8:
            raise IlcValueError(f'image must be uint8; got {img.dtype}')
        planes = cv2.split(img)
        pixels = np.full((self.n_markers, 2), np.nan)
        found = np.zeros(self.n_markers, dtype=bool)
        for j, c in enumerate(self.channels):
            others = [planes[k] for k in range(3) if k != c]
            weight = cv2.subtract(planes[c], cv2.max(others[0], others[1]))
            best = self._best_blob(weight, self.previous[j])
            if best is not None:
                pixels[j] = best
                found[j] = True
                self.previous[j] = best
        return pixels, found

    def _blobs(self, weight):
        """Yield ``(centroid (2,), area, touches_border)`` of each blob of one weight image."""
        _, mask = cv2.threshold(weight, self.threshold, 255, cv2.THRESH_BINARY)
        H, W = weight.shape
        r = self.rim_px
        # Label only the bounding box of the seeds (grown by the rim): a few hundred pixels
        # for one marker instead of the whole frame.
        bx, by, bw, bh = cv2.boundingRect(mask)
        if bw == 0 or bh == 0:
            return
        ox, oy = max(bx - r, 0), max(by - r, 0)
        sub = mask[oy:min(by + bh + r, H), ox:min(bx + bw + r, W)]
        n, labels, stats, _ = cv2.connectedComponentsWithStats(sub, connectivity=8)
        # Seeds (coverage > threshold / 255) make up most of a blob's area: skip specks early.
        min_seeds = 0.5 * self.min_area_ratio * self.expected_area
        for i in range(1, n):
            x, y, w, h, seeds = (int(v) for v in stats[i, :5])
            if seeds < min_seeds:
                continue
            x, y = x + ox, y + oy
            x0, y0, x1, y1 = max(x - r, 0), max(y - r, 0), min(x + w + r, W), min(y + h + r, H)
            touches = x - r < 0 or y - r < 0 or x + w + r > W or y + h + r > H
            region = (labels[y0 - oy:y1 - oy, x0 - ox:x1 - ox] == i).astype(np.uint8)
            if r:
                region = cv2.dilate(region, self._kernel)
            wts = weight[y0:y1, x0:x1].astype(np.float64) * region
            total = wts.sum()
            if total <= 0:
                continue
            vs, us = np.mgrid[y0:y1, x0:x1]
            centroid = np.array([(wts * us).sum() / total, (wts * vs).sum() / total])
            yield centroid, total / 255.0, touches

    def _best_blob(self, weight, previous):
        """Return the centroid of the blob chosen for one marker, or None."""
        lo, hi = self.min_area_ratio * self.expected_area, self.max_area_ratio * self.expected_area
        candidates = [(c, a) for c, a, touches in self._blobs(weight)
                      if lo <= a <= hi and not (touches and self.reject_border)]
        if not candidates:
            return None
        if np.all(np.isfinite(previous)):
            dist = [float(np.hypot(*(c - previous))) for c, _ in candidates]
            k = int(np.argmin(dist))
            if self.max_jump_px is not None and dist[k] > self.max_jump_px:
                return None
            return candidates[k][0]
        return max(candidates, key=lambda ca: ca[1])[0]
