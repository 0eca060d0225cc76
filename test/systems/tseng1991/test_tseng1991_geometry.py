"""Closed forms of the orientation and depth estimators on exact image lines (tseng1991)."""

import numpy as np
import pinocchio as pin
import pytest

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.systems.tseng1991.core import depth, orientation
from ilc_ros.systems.tseng1991.core.projector import GridProjector


def _projector(position=(0.22, -0.18, 0.0), phase=(0.0013, 0.0041), roll=0.0):
    return GridProjector.look_at(position, (0.0, 0.0, 1.1), roll, pitch=0.008,
                                 line_width=0.002, phase=phase)


def _face(rng):
    """Draw a random plane n . X + h = 0 facing the camera and the projector, about 1 m away."""
    while True:
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        if n[2] < -0.5 and n @ _projector().direction < -0.3:
            return n, rng.uniform(0.6, 1.2)


def _exact_lines(n, h, proj, family, ks):
    """Image lines (normalized coordinates) of sheets ``ks`` on the plane, from two 3-D points."""
    nj = proj.sheet_normals[family]
    c = proj.sheet_offsets[family]
    t = np.cross(nj, n)
    out = []
    for k in ks:
        A = np.vstack((n, nj))
        X0 = np.linalg.lstsq(A, np.array([-h, k * proj.pitch + c]), rcond=None)[0]
        X1 = X0 + 0.05 * t / np.linalg.norm(t)
        x0, x1 = np.append(X0[:2] / X0[2], 1.0), np.append(X1[:2] / X1[2], 1.0)
        line = np.cross(x0, x1)
        out.append(line / np.linalg.norm(line[:2]))
        del X1
    return np.array(out)


def _centres(n, h, proj, family, ks):
    nj, c = proj.sheet_normals[family], proj.sheet_offsets[family]
    pts = []
    for k in ks:
        X = np.linalg.lstsq(np.vstack((n, nj)), np.array([-h, k * proj.pitch + c]),
                            rcond=None)[0]
        pts.append(X[:2] / X[2])
    return np.array(pts)


def test_image_line_lies_in_span_of_face_and_sheet_normals():
    """(O1): each exact image line is proportional to s_k n + h n_j."""
    rng = np.random.default_rng(1)
    proj = _projector()
    n, h = _face(rng)
    ks = np.arange(-4, 5)
    L = _exact_lines(n, h, proj, 0, ks)
    s = ks * proj.pitch + proj.sheet_offsets[0]
    model = s[:, None] * n + h * proj.sheet_normals[0]
    model /= np.linalg.norm(model[:, :2], axis=1, keepdims=True)
    norms = np.linalg.norm(L, axis=1) * np.linalg.norm(model, axis=1)
    cos = np.abs(np.sum(L * model, axis=1)) / norms
    np.testing.assert_allclose(cos, 1.0, atol=1e-12)


@pytest.mark.parametrize('seed', [0, 1, 2, 3])
def test_both_routes_recover_the_normal_from_exact_lines(seed):
    """Vanishing points and calibrated directions both give n exactly on exact data."""
    rng = np.random.default_rng(seed)
    proj = _projector()
    n, h = _face(rng)
    La = _exact_lines(n, h, proj, 0, range(-3, 4))
    Lb = _exact_lines(n, h, proj, 1, range(-2, 5))
    ray = np.append(_centres(n, h, proj, 0, [0])[0], 1.0)
    n_vp, info = orientation.normal_from_vanishing_points(La, Lb, ray)
    n_dir, _ = orientation.normal_from_directions(La, Lb, proj.sheet_normals[0],
                                                  proj.sheet_normals[1], ray)
    np.testing.assert_allclose(n_vp, n, atol=1e-7)
    np.testing.assert_allclose(n_dir, n, atol=1e-9)
    # The vanishing direction of family j is t_j = n_j x n.
    t = np.cross(proj.sheet_normals[0], n)
    assert abs(abs(info['t_a'] @ t) / np.linalg.norm(t) - 1.0) < 1e-9
    perm, ratio = orientation.assign_families(La, Lb, proj.sheet_normals)
    assert perm == (0, 1) and ratio > 1e6
    perm, _ = orientation.assign_families(Lb, La, proj.sheet_normals)
    assert perm == (1, 0)


def test_spacing_on_face_is_pitch_over_sin_theta():
    """Adjacent lines of a family lie d / sin(theta_j) apart on the face (3-D check)."""
    rng = np.random.default_rng(5)
    proj = _projector()
    n, h = _face(rng)
    for j in (0, 1):
        nj, c = proj.sheet_normals[j], proj.sheet_offsets[j]
        t = np.cross(nj, n)
        t /= np.linalg.norm(t)
        P = [np.linalg.lstsq(np.vstack((n, nj)), np.array([-h, k * proj.pitch + c]),
                             rcond=None)[0] for k in (0, 1)]
        gap = P[1] - P[0]
        gap -= (gap @ t) * t            # distance between the two parallel 3-D lines
        sin_t = np.linalg.norm(np.cross(n, nj))
        assert np.linalg.norm(gap) == pytest.approx(proj.pitch / sin_t, rel=1e-12)
        assert depth.spacing_on_face(proj.pitch, n, nj) == pytest.approx(np.linalg.norm(gap),
                                                                         rel=1e-12)


def test_distance_estimator_exact_and_both_forms_agree():
    """(D2) recovers h exactly; the d / (sin theta D1) form and the centre form agree."""
    rng = np.random.default_rng(7)
    proj = _projector()
    n, h = _face(rng)
    ks = np.arange(-5, 6)
    for j in (0, 1):
        L = _exact_lines(n, h, proj, j, ks)
        a = depth.distance_from_pitch(ks, L, n, proj.sheet_normals[j], proj.pitch)
        b = depth.distance_from_spacing(ks, L, n, proj.sheet_normals[j], proj.pitch)
        c = depth.distance_from_pitch(ks, L, n, proj.sheet_normals[j], proj.pitch,
                                      _centres(n, h, proj, j, ks))
        assert a['distance'] == pytest.approx(h, rel=1e-10)
        assert b['distance'] == pytest.approx(h, rel=1e-10)
        assert c['distance'] == pytest.approx(h, rel=1e-10)
        assert a['slope'] == pytest.approx(proj.pitch / h, rel=1e-10)


def test_distance_needs_no_projector_position_phase_or_absolute_index():
    """Moving the projector along its axes, changing the phases, offsetting the labels: same h.

    The sheets' offsets c_j change (so the image lines do); the estimate does not.
    """
    rng = np.random.default_rng(11)
    n, h = _face(rng)
    ks = np.arange(0, 9)
    base = _projector()
    results, offsets = [], []
    for shift, phase, k_off in (((0, 0, 0), (0.0013, 0.0041), 0),
                                ((0.037, 0.0, 0.0), (0.0013, 0.0041), 0),
                                ((0.0, -0.052, 0.1), (0.0, 0.0), 0),
                                ((0.01, 0.02, -0.03), (0.0061, 0.0007), 17),
                                ((0.0, 0.0, 0.0), (0.0013, 0.0041), -40)):
        proj = GridProjector(base.R, base.origin + np.asarray(shift), base.pitch,
                             base.line_width, phase, base.aperture)
        for j in (0, 1):
            L = _exact_lines(n, h, proj, j, ks)
            r = depth.distance_from_pitch(ks + k_off, L, n, proj.sheet_normals[j], proj.pitch,
                                          _centres(n, h, proj, j, ks))
            results.append(r['distance'])
        offsets.append(proj.sheet_offsets.copy())
    np.testing.assert_allclose(results, h, rtol=1e-10)
    assert np.ptp(np.array(offsets)[:, 0]) > 0.02      # the set-ups really differ


def test_direct_route_degrades_when_a_family_contains_the_camera_centre():
    """A family whose sheets pass near the camera centre carries no direction information.

    With the projector on the camera's x axis and no roll, the family-2 sheets (normal ~ y)
    contain the baseline: their t = l x n_2 shrink towards zero (|s_k| -> 0).
    """
    rng = np.random.default_rng(3)
    n, h = _face(rng)
    good = _projector()
    bad = GridProjector.look_at((0.25, 0.0, 0.0), (0.0, 0.0, 1.1), 0.0, pitch=0.008,
                                line_width=0.002, phase=(0.0, 0.0))
    norms = []
    for proj in (good, bad):
        L = _exact_lines(n, h, proj, 1, range(-3, 4))
        norms.append(np.median(np.linalg.norm(orientation.line_directions(
            L, proj.sheet_normals[1]), axis=1)))
    assert norms[1] < 0.2 * norms[0]


def test_bad_input_raises_named_errors():
    """NaN, wrong shapes and degenerate geometry raise, never return a guess."""
    n = np.array([0.0, 0.0, -1.0])
    with pytest.raises(IlcValueError, match='non-finite'):
        orientation.vanishing_point([[np.nan, 0, 1], [1, 0, 0], [0, 1, 0]])
    with pytest.raises(IlcDimensionError, match=r'\(K, 3\)'):
        orientation.vanishing_point(np.zeros((3, 2)))
    with pytest.raises(IlcValueError, match='at least 2 lines'):
        orientation.vanishing_point([[1.0, 0.0, 0.0]])
    with pytest.raises(IlcValueError, match='parallel to the sheets'):
        depth.spacing_on_face(0.008, n, n)
    with pytest.raises(IlcValueError, match='at least 2 indices'):
        depth.distance_from_pitch([3, 3], np.eye(3)[:2], n, [1.0, 0.0, 0.0], 0.008)
    with pytest.raises(IlcValueError, match='pitch must be > 0'):
        depth.distance_from_pitch([0, 1], np.eye(3)[:2], n, [1.0, 0.0, 0.0], -1.0)
    with pytest.raises(IlcValueError, match='non-zero 3-vector'):
        depth.line_ratios(np.eye(3), [0.0, 0.0, 0.0], [1.0, 0.0, 0.0])
    with pytest.raises(IlcValueError, match='undetermined'):
        L = np.array([[1.0, 0.0, 0.1], [1.0, 0.0, 0.1]])     # one line, twice
        orientation.normal_from_directions(L, L, [0.0, 1.0, 0.0], [0.0, 1.0, 0.0],
                                           [0.0, 0.0, 1.0])


def test_rotation_helpers_are_pinocchio_consistent():
    """The projector's roll is pin.exp3 about the beam axis (orthonormal, right-handed)."""
    proj = _projector(roll=0.3)
    R = proj.R
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    p0 = _projector(roll=0.0)
    np.testing.assert_allclose(pin.exp3(0.3 * p0.direction) @ p0.R[:, 0], R[:, 0], atol=1e-12)
