"""Core of the Jiang-Unbehauen visual servoing (issue 3): camera, Jacobian, laws, plant."""

import numpy as np
import pytest

from ilc_ros.core.errors import IlcConfigError, IlcValueError
from ilc_ros.core.models.camera import (image_jacobian, PinholeCamera, point_jacobian,
                                        theta_inverse, theta_matrix)
from ilc_ros.systems.jiang2002.core.batch import (image_error_metrics, record_demonstration,
                                                  run_visual_batch, VisualExperiment)
from ilc_ros.systems.jiang2002.core.law import (kernel_check, positive_real, SingularJacobian,
                                                VisualIlcConfig, VisualLearningController)
from ilc_ros.systems.jiang2002.core.tool_plant import rotation_exp, ToolPlant


def test_camera_projection_matches_pinhole_formula():
    """cv2.projectPoints (no distortion) equals u = fx X/Z + cx; normalize inverts it."""
    cam = PinholeCamera.from_lens(16.0, 10.0, 640, 480)
    assert cam.fx == pytest.approx(1600.0)
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.2, -0.2, 0.8], [0.2, 0.2, 1.5], (20, 3))
    px = cam.project(pts)
    np.testing.assert_allclose(px[:, 0], 1600 * pts[:, 0] / pts[:, 2] + cam.cx, atol=1e-9)
    np.testing.assert_allclose(px[:, 1], 1600 * pts[:, 1] / pts[:, 2] + cam.cy, atol=1e-9)
    np.testing.assert_allclose(cam.normalize(px), pts[:, :2] / pts[:, 2:], atol=1e-12)
    with pytest.raises(IlcValueError, match='behind'):
        cam.project([[0.0, 0.0, -1.0]])


def test_normalize_undoes_distortion():
    """With lens distortion, normalize(project(P)) still gives X/Z, Y/Z."""
    cam = PinholeCamera.from_lens(distortion=(-0.2, 0.05, 0.001, -0.001, 0.0))
    pts = np.array([[0.1, -0.05, 1.0], [-0.15, 0.1, 1.2], [0.0, 0.0, 0.9]])
    np.testing.assert_allclose(cam.normalize(cam.project(pts)), pts[:, :2] / pts[:, 2:],
                               atol=1e-6)


def test_point_jacobian_matches_finite_differences():
    """Eq. (24): d(x, y)/dt = J [V', omega] for dP/dt = omega x P + V' (central differences)."""
    rng = np.random.default_rng(1)
    for _ in range(10):
        P = rng.uniform([-0.3, -0.3, 0.7], [0.3, 0.3, 1.4])
        twist = rng.normal(size=6)
        V, w = twist[:3], twist[3:]
        h = 1e-6

        def xy(tau):
            Pt = rotation_exp(w * tau) @ P + V * tau      # exact motion with dP/dt = w x P + V
            return Pt[:2] / Pt[2]
        numeric = (xy(h) - xy(-h)) / (2 * h)
        x, y = P[:2] / P[2]
        np.testing.assert_allclose(point_jacobian(x, y, P[2]) @ twist, numeric, rtol=1e-6,
                                   atol=1e-8)
    J = image_jacobian([[0.1, 0.2], [-0.1, 0.0], [0.05, -0.2]], [1.0, 1.1, 0.9])
    assert J.shape == (6, 6)


def test_theta_maps_tool_twist_to_point_twist():
    """T' = Theta T (V' = V + p x omega), and Theta^{-1} inverts it."""
    p = np.array([0.1, -0.2, 1.0])
    T = np.array([0.1, 0.2, -0.1, 0.3, -0.2, 0.5])
    Tp = theta_matrix(p) @ T
    np.testing.assert_allclose(Tp[:3], T[:3] + np.cross(p, T[3:]))
    np.testing.assert_allclose(theta_inverse(p) @ Tp, T, atol=1e-15)


def test_tool_plant_moves_points_as_eq_23():
    """Point velocity of the tool plant equals omega x P + V' with V' = V + p x omega."""
    plant = ToolPlant(np.eye(3) * 0.1, max_speed=(10.0, 10.0), substeps=1)
    plant.reset(rotation_exp([0.1, 0.2, 0.3]), [0.05, -0.02, 1.0])
    P0 = plant.feature_points()
    T = np.array([0.05, -0.1, 0.02, 0.3, -0.1, 0.2])
    h = 1e-6
    plant.step(T, h)
    vel = (plant.feature_points() - P0) / h
    Vp = T[:3] + np.cross(np.array([0.05, -0.02, 1.0]), T[3:])
    np.testing.assert_allclose(vel, np.cross(T[3:], P0) + Vp, rtol=1e-4, atol=1e-6)


def test_tool_plant_limits_and_rejects():
    """A NaN twist is refused; a fast one is scaled to the speed limits."""
    plant = ToolPlant(np.eye(3) * 0.1, max_speed=(1.0, 2.0))
    with pytest.raises(IlcValueError):
        plant.step([np.nan, 0, 0, 0, 0, 0], 0.02)
    out = plant.limit([10.0, 0, 0, 0, 0, 20.0])
    np.testing.assert_allclose(out, [1.0, 0, 0, 0, 0, 2.0])


@pytest.mark.parametrize('a, ok', [(0.1, True), (0.3, True), (0.34, False), (0.6, False)])
def test_lowpass_kernel_positive_real_iff_a_below_one_third(a, ok):
    """F(z) = (1-a) z^2 / ((z-1)(z-a)) is positive real exactly for 0 < a < 1/3."""
    assert kernel_check('lowpass', a)[0] is ok
    if not ok:
        with pytest.raises(IlcConfigError, match='positive real'):
            VisualIlcConfig(a=a).validate()


def test_other_kernels():
    """P-type is positive real; (12) with the previous error is not; a pole outside fails."""
    assert kernel_check('p', 0.0)[0]
    assert not kernel_check('lowpass', 0.2, 'previous')[0]
    assert not positive_real([1.0], [1.0, -1.5])[0]
    assert not kernel_check('pid', 0.2)[0]


def test_deadzone_exponential_and_quadratic():
    """Eq. (2): zero inside the width; the widths follow (16) and (21)."""
    p_d = np.zeros((51, 6))
    ctrl = VisualLearningController(p_d, VisualIlcConfig(eps0=0.1))
    np.testing.assert_allclose(ctrl.eps, 0.1 * np.exp(-10.0 * np.arange(51) * 0.02))
    s = np.array([0.05, -0.05, 0.2, -0.2, 0.0, 0.1])
    np.testing.assert_allclose(ctrl.deadzone(s, 0), [0, 0, 0.1, -0.1, 0, 0], atol=1e-15)
    quad = VisualLearningController(p_d, VisualIlcConfig(deadzone='quadratic', eps0=0.1,
                                                         T_quadratic=0.5))
    t = np.arange(51) * 0.02
    np.testing.assert_allclose(quad.eps, np.where(t <= 0.5, 0.1 * (t - 0.5) ** 2 / 0.25, 0.0))


def test_singular_jacobian_stops():
    """|det J-hat| below det_min (collinear image points): the controller raises, names t."""
    p_d = np.zeros((5, 6))
    ctrl = VisualLearningController(p_d, VisualIlcConfig(det_min=1e-3))
    ctrl.begin_trial()
    with pytest.raises(SingularJacobian, match='t = 0.00 s'):
        ctrl.command(0, [[0.0, 0.0], [0.1, 0.1], [0.2, 0.2]], np.eye(3), [0.0, 0.0, 1.0])
    assert ctrl._buf['det_J'][0] < 1e-3


def test_learning_reduces_image_error_far_below_feedback_only():
    """Paper settings: error after 1 s falls ~geometrically over 5 trials, far below PD only."""
    for seed in (0, 1):
        learn = run_visual_batch(VisualExperiment(n_iterations=6, seed=seed))
        e = [image_error_metrics(r, 0.02)['rms_px_after'] for r in learn]
        assert all(r.completed for r in learn)
        assert all(e[i + 1] < 0.7 * e[i] for i in range(4)), e
        assert e[5] < 0.05 * e[0]
    fb = run_visual_batch(VisualExperiment(config=VisualIlcConfig(learning=False),
                                           n_iterations=2, seed=0))
    assert e[5] < 0.02 * image_error_metrics(fb[-1], 0.02)['rms_px_after']


def test_paper_law_drifts_and_robust_variant_holds_for_60_trials():
    """60 trials: the paper's law lets the floor drift; Q-filter + depth leak holds it."""
    paper = run_visual_batch(VisualExperiment(n_iterations=60, seed=0))
    ep = np.array([image_error_metrics(r, 0.02)['rms_px_after'] for r in paper])
    assert ep[59] > 10 * ep[9]                      # the drift, as reported in the README
    robust = run_visual_batch(VisualExperiment(
        config=VisualIlcConfig(q_cutoff=5.0, depth_leak=0.3), n_iterations=60, seed=1))
    er = np.array([image_error_metrics(r, 0.02)['rms_px_after'] for r in robust])
    assert all(r.completed for r in robust)
    assert er[20:].max() < 0.1 and er[59] <= 1.05 * er[20]


def test_ideal_jacobian_keeps_decaying():
    """True depths in J: the error keeps falling geometrically (to 1e-3 of trial 1)."""
    ideal = run_visual_batch(VisualExperiment(n_iterations=12, ideal_jacobian=True))
    e = [image_error_metrics(r, 0.02)['rms_px_after'] for r in ideal]
    assert e[11] < 1e-2 * e[0]


def test_demonstration_stays_in_the_image():
    """The teacher's 5 s demonstration: 251 samples, every point inside 640x480."""
    cam = PinholeCamera.from_lens()
    demo = record_demonstration(cam)
    assert demo.shape == (251, 6)
    assert np.all(cam.in_image(demo.reshape(-1, 2), margin=20))


def test_bad_pose_and_exactly_singular_j_stop_cleanly():
    """Z_o <= 0, or coinciding points with det_min = 0: SingularJacobian, never a crash."""
    ctrl = VisualLearningController(np.zeros((5, 6)), VisualIlcConfig(det_min=0.0))
    ctrl.begin_trial()
    with pytest.raises(SingularJacobian, match='Z_o'):
        ctrl.command(0, [[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]], np.eye(3), [0.0, 0.0, 0.0])
    with pytest.raises(SingularJacobian):
        ctrl.command(0, [[0.1, 0.1]] * 3, np.eye(3), [0.0, 0.0, 1.0])


def test_puma_carrier_follows_twists_and_learning_still_works():
    """6-DOF PUMA carrier: IK reaches the start pose, twists are followed, learning converges."""
    from ilc_ros.systems.jiang2002.core.carrier import JOINT_LIMITS, RobotToolCarrier
    from ilc_ros.systems.jiang2002.core.batch import teacher_pose, TRUE_POINTS
    R0, p0 = teacher_pose(0.0)
    rob, free = RobotToolCarrier(TRUE_POINTS, (R0, p0)), ToolPlant(TRUE_POINTS)
    start = p0 + np.array([0.03, -0.02, 0.04])
    rob.reset(R0, start)
    free.reset(R0, start)
    np.testing.assert_allclose(rob.p, start, atol=1e-9)
    np.testing.assert_allclose(rob.R, R0, atol=1e-9)
    twist = np.array([0.05, -0.02, 0.03, 0.2, -0.1, 0.3])
    for _ in range(50):
        rob.step(twist, 0.02)
        free.step(twist, 0.02)
    assert np.abs(rob.p - free.p).max() < 1e-3 and np.abs(rob.R - free.R).max() < 1e-3
    assert np.all(rob.q >= JOINT_LIMITS[:, 0]) and np.all(rob.q <= JOINT_LIMITS[:, 1])
    recs = run_visual_batch(VisualExperiment(n_iterations=5, carrier='puma560'))
    e = [image_error_metrics(r, 0.02)['rms_px_after'] for r in recs]
    assert all(r.completed for r in recs) and e[4] < 0.1 * e[0]


def test_pixel_coordinates_equal_normalized_with_rescaled_settings():
    """Pixels = normalized with eps0 x f and G / f^2; with the paper's G it fails to learn."""
    base = run_visual_batch(VisualExperiment(n_iterations=4))
    px = run_visual_batch(VisualExperiment(config=VisualIlcConfig(
        coordinates='pixel', eps0=0.12 * 1600, G=50.0 / 1600 ** 2), n_iterations=4))
    e0 = [image_error_metrics(r, 0.02)['rms_px_after'] for r in base]
    e1 = [image_error_metrics(r, 0.02)['rms_px_after'] for r in px]
    # Equal up to rounding, which the sign(g) of the robust term amplifies a little.
    np.testing.assert_allclose(e1, e0, rtol=1e-3)
    literal = run_visual_batch(VisualExperiment(config=VisualIlcConfig(
        coordinates='pixel', eps0=0.12 * 1600), n_iterations=4))
    e2 = [image_error_metrics(r, 0.02)['rms_px_after'] for r in literal]
    assert e2[3] > 10 * e0[3]


def test_fig5_less_prior_knowledge_is_caught_by_the_monitor():
    """Delta = 0.2 (Fig. 5): with the paper's threshold some trials stop at |det J| < 5e-8."""
    stops = []
    for seed in (0, 5, 9):
        recs = run_visual_batch(VisualExperiment(
            config=VisualIlcConfig(box=0.2, det_min=5e-8), n_iterations=20, seed=seed))
        stops += [r.stop_reason for r in recs if not r.completed]
        assert all(r.completed == (r.stop_reason == '') for r in recs)
    assert any('det J-hat' in why for why in stops)
