"""Teaching by showing, in-process: the teacher's demonstration and the learning trials.

The simulated teacher moves the cube for ``t_f`` = 5 s; the static camera records the pixel
trajectories of its corners P1, P2, P3 (:func:`record_demonstration`). The robot then holds the
same cube (its tool frame starts each trial with a random offset of the origin) and learns to
replay them (:func:`run_visual_batch`).
"""

from dataclasses import dataclass, field

import numpy as np

from ilc_ros.core.camera import PinholeCamera
from ilc_ros.core.tool_plant import rotation_exp, ToolPlant
from ilc_ros.core.visual_ilc import SingularJacobian, VisualIlcConfig, VisualLearningController

# True positions of the cube corners in the tool frame (m): the prior (28) plus an offset the
# controller does not know (inside the +-0.05 m box).
TRUE_POINTS = ((0.12, 0.07, 0.01), (0.075, 0.02, 0.13), (0.03, 0.11, 0.08))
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


def trial_offset(seed, trial, bound):
    """Return the random initial error of the tool origin in trial ``trial`` (m, (3,)).

    Drawn from its own stream per (seed, trial), so a run repeats whatever trials aborted.
    """
    return np.random.default_rng([int(seed), int(trial)]).uniform(-bound, bound, 3)


def record_demonstration(camera, points_t=TRUE_POINTS, t_f=5.0, dt=0.02):
    """Pixel trajectories (n_samples, 6) of P1, P2, P3 while the teacher moves the cube."""
    n = int(round(t_f / dt)) + 1
    out = np.zeros((n, 6))
    pts = np.asarray(points_t, dtype=float)
    for k in range(n):
        R, p = teacher_pose(k * dt, t_f)
        out[k] = camera.project(pts @ R.T + p).reshape(6)
    return out


@dataclass
class VisualExperiment:
    """Settings of one teaching-by-showing run (defaults: the paper's section IV)."""

    config: VisualIlcConfig = field(default_factory=VisualIlcConfig)
    camera: PinholeCamera = field(default_factory=PinholeCamera.from_lens)
    points_t: tuple = TRUE_POINTS
    t_f: float = 5.0
    n_iterations: int = 10
    initial_error: float = 0.05       # +- m on each axis of the tool origin, per trial
    seed: int = 0
    ideal_jacobian: bool = False      # baseline: true depths in J
    carrier: str = 'free'             # free (SE(3) twist) or puma560 (6-DOF arm)


def run_visual_batch(exp, progress=None, demo=None):
    """Run the trials; returns a list of :class:`VisualTrialRecord` (with per-trial extras)."""
    cam = exp.camera
    demo = record_demonstration(cam, exp.points_t, exp.t_f, exp.config.dt) if demo is None \
        else np.asarray(demo, dtype=float)
    p_d = cam.normalize(demo.reshape(-1, 2)).reshape(-1, 6)
    ctrl = VisualLearningController(p_d, exp.config)
    R_start, p_start = teacher_pose(0.0, exp.t_f)
    if exp.carrier == 'puma560':
        from ilc_ros.core.robot_carrier import RobotToolCarrier
        plant = RobotToolCarrier(exp.points_t, (R_start, p_start))
    else:
        plant = ToolPlant(exp.points_t)
    records = []
    for trial in range(1, exp.n_iterations + 1):
        offset = trial_offset(exp.seed, trial, exp.initial_error)
        plant.reset(R_start, p_start + offset)
        ctrl.begin_trial()
        reason = ''
        completed = True
        for k in range(ctrl.n_samples):
            pts = plant.feature_points()
            px = cam.project(pts)
            if not np.all(cam.in_image(px)):
                completed, reason = False, f'a feature point left the image at sample {k}'
                break
            xy = cam.normalize(px)
            try:
                twist = ctrl.command(k, xy, plant.R, plant.p,
                                     Z_true=pts[:, 2] if exp.ideal_jacobian else None)
            except SingularJacobian as exc:
                completed, reason = False, str(exc)
                break
            if k < ctrl.n_samples - 1:
                plant.step(twist, exp.config.dt)
        rec = ctrl.end_trial(completed, reason)
        rec.extra['offset'] = offset
        records.append(rec)
        if progress is not None:
            progress(trial, rec)
    return records


def image_error_metrics(rec, dt, fx=1600.0, t_min=1.0):
    """Compute the rms image error (pixels, all six coordinates) after ``t_min`` and overall.

    ``fx`` converts normalized errors to pixels; a record in pixel coordinates is used as is.
    """
    if rec.extra.get('coordinates') == 'pixel':
        fx = 1.0
    s = rec.s
    n = len(s)
    k0 = min(int(round(t_min / dt)), n - 1)
    return {'rms_px_after': float(np.sqrt(np.mean(s[k0:] ** 2)) * fx),
            'rms_px': float(np.sqrt(np.mean(s ** 2)) * fx),
            'min_det': float(np.min(rec.det_J[rec.det_J > 0])) if np.any(rec.det_J > 0)
            else float('nan')}
