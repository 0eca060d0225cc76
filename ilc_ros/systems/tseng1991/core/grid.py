"""Grid extraction: dark lines, thinning, grid points, lattice labels, faces, rectified lines.

The paper (section III-A) extracts the perceived grid lines as the darkest pixels by "a regular
thresholding method", thins them with "a regular four-connected thinning algorithm" and scans
the thin lines row by row for branching pixels (grid points); the text breaks off there. The
steps below are ours where the paper is silent or says more than a rendered, shaded image
allows. :func:`extract_grid` runs them in order; each lives in its own module, whose docstring
says how:

1. **Local thresholding** of the line darkness (black-hat) and 2. **thinning** to a pruned
   8-connected skeleton: :mod:`.stripes`.
3. **Grid points.** Branching pixels merged into junctions, the junction graph and its
   cleaning: :mod:`.junctions`; each junction refined to the intersection of its two lines
   fitted to line-centre samples: :mod:`.subpixel`. With ``background_depth`` (opt-in) the
   grid points of that known background plane are set aside first (:mod:`.junctions`).
4. **Lattice labels and faces.** Faces grown from interior seeds along graph edges, each with
   one lattice homography; pieces of one lattice merged: :mod:`.lattice`.
5. **Rectification.** Per face (:class:`.faces.FaceGrid`), every line fitted to its grid points
   and line-centre samples in undistorted normalized coordinates: :mod:`.faces`, which also
   says the coordinates of a face.

``FaceGrid``, ``perturb`` and ``thin`` are importable from here as well.
"""

from dataclasses import dataclass
import time

import cv2
import numpy as np

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.systems.tseng1991.core.faces import FaceGrid, faces_with_samples, perturb
from ilc_ros.systems.tseng1991.core.junctions import background_nodes, background_steps, \
    clean_graph_table, junction_graph
from ilc_ros.systems.tseng1991.core.lattice import grow_faces, LatticeModel
from ilc_ros.systems.tseng1991.core.settings import merge_settings
from ilc_ros.systems.tseng1991.core.stripes import line_darkness, line_mask, prune, thin
from ilc_ros.systems.tseng1991.core.subpixel import refine_junctions

__all__ = ['extract_grid', 'FaceGrid', 'GridNotFound', 'GridResult', 'perturb', 'thin']


class GridNotFound(IlcValueError):
    """No usable grid (no lines, no grid points or no face) was found in the image."""


@dataclass
class GridResult:
    """Everything :func:`extract_grid` found."""

    faces: list                       # FaceGrid, largest first
    junctions: np.ndarray             # all grid points (J, 2) px
    n_edges: int
    rejected: list                    # reasons for candidate faces that were dropped
    line_pixels: int
    timings: dict
    darkness: np.ndarray = None       # black-hat image (float32), kept for sampling
    background: np.ndarray = None     # (J,) bool: set aside as a known background's points


def extract_grid(image, camera, settings=None, calibration=None):
    """Run the whole image pipeline (module docstring) on a mono8 image.

    Parameters
    ----------
    image : numpy.ndarray, shape (H, W), uint8
        The projector-lit image (mono8; matching ``camera``'s size).
    camera : PinholeCamera
        Intrinsics (for undistorted normalized coordinates).
    settings : dict, optional
        Pipeline settings of :mod:`.settings`.
    calibration : ProjectorCalibration, optional
        Needed only with ``background_depth`` > 0 (the lattice cast on that plane).

    Returns
    -------
    GridResult
        Faces largest first.

    Raises
    ------
    IlcDimensionError
        Not a 2-D image, or its size differs from the camera's.
    IlcValueError
        Not uint8, or ``background_depth`` without a calibration.
    GridNotFound
        No line pixels, no grid points or no face.
    """
    s = merge_settings(settings)
    img = np.asarray(image)
    if img.ndim != 2:
        raise IlcDimensionError(f'image must be mono8, 2-D (H, W); got shape {img.shape}')
    if img.dtype != np.uint8:
        raise IlcValueError(f'image must be mono8 (uint8); got dtype {img.dtype}')
    if img.shape != (camera.height, camera.width):
        raise IlcDimensionError(f'image is {img.shape[1]}x{img.shape[0]} but the camera is '
                                f'{camera.width}x{camera.height}')
    times = {}
    t0 = time.perf_counter()
    smooth, dark = line_darkness(img, s)
    mask = line_mask(dark, s)
    n_line = int(cv2.countNonZero(mask))           # mask is 0/1
    times['threshold'] = time.perf_counter() - t0
    if n_line == 0:
        raise GridNotFound(f'no grid line pixels: no local line contrast above min_contrast '
                           f'= {s["min_contrast"]} grey levels')
    t0 = time.perf_counter()
    skel = prune(thin(mask), s['prune'])
    times['thinning'] = time.perf_counter() - t0
    t0 = time.perf_counter()
    pos_px, edges = junction_graph(skel)
    if len(pos_px) < 5 or len(edges) < 4:
        raise GridNotFound(f'too few grid points: {len(pos_px)} junctions and {len(edges)} '
                           f'edges in {n_line} line pixels')
    pos_px, adj, table = clean_graph_table(pos_px, edges)
    deg = np.count_nonzero(table[1] >= 0, axis=1)          # len(adj[v]): the table's entries
    background = None
    if s['background_depth'] > 0:
        # A known background plane: its grid points are set aside (module docstring of
        # :mod:`.junctions`), before the sub-pixel and lattice work.
        if calibration is None:
            raise IlcValueError('background_depth needs the projector calibration')
        steps = background_steps(calibration.normals, calibration.pitch,
                                 s['background_depth'], camera.fx)
        background = background_nodes(camera.normalize(pos_px) * camera.fx, table[1], steps)
    t1 = time.perf_counter()
    times['junctions'] = t1 - t0
    pos_px = refine_junctions(pos_px, adj, dark, nbr=table[1], skip=background)
    times['subpixel'] = time.perf_counter() - t1
    times['grid_points'] = time.perf_counter() - t0
    t0 = time.perf_counter()
    pos_n = camera.normalize(pos_px)
    q = pos_n * camera.fx                    # undistorted, pixel-scaled: tolerances in px
    grown, nbr = grow_faces(q, adj, deg, s['face_tolerance_px'], table, exclude=background)
    times['lattice'] = time.perf_counter() - t0
    rejected, faces = [], []
    for nodes, labels, model in grown:
        if len(nodes) < s['min_points']:
            if len(nodes) >= 6:
                rejected.append(f'face with {len(nodes)} grid points < min_points '
                                f'{s["min_points"]}')
            continue
        if model is None:
            model = LatticeModel(labels, q[nodes])
        rms = float(np.sqrt(np.mean(np.sum((q[nodes] - model(labels)) ** 2, axis=1))))
        labels = labels - labels.min(axis=0)
        faces.append((labels, pos_px[nodes], pos_n[nodes], nodes, rms))
    faces = faces_with_samples(faces, nbr, dark, camera, s)
    times['faces'] = time.perf_counter() - t0
    times['lines'] = times['faces'] - times['lattice']
    faces = [f for f in faces if f is not None]
    out = []
    for f in faces:
        n_lines = [len(f.line_keys(0)), len(f.line_keys(1))]
        if min(n_lines) < s['min_lines']:
            rejected.append(f'face with {len(f.labels)} grid points has {n_lines} rectified '
                            f'lines per family < min_lines {s["min_lines"]}')
            continue
        out.append(f)
    out.sort(key=lambda f: -len(f.labels))
    return GridResult(out, pos_px, int(sum(deg) // 2), rejected, n_line, times, dark,
                      background)
