"""Teaching by showing, in-process: the teacher's demonstration and the learning trials.

The simulated teacher moves the cube for ``t_f`` = 5 s; the static camera records the pixel
trajectories of its corners P1, P2, P3 (:func:`record_demonstration`). The robot then holds the
same cube (its tool frame starts each trial with a random offset of the origin) and learns to
replay them (:func:`run_visual_batch`).
"""

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from ilc_ros.core.errors import IlcValueError
from ilc_ros.core.models.camera import PinholeCamera
from ilc_ros.core.scenes.cube import teacher_pose, TRUE_POINTS
from ilc_ros.systems.jiang2002.core.law import (SingularJacobian, VisualIlcConfig,
                                                VisualLearningController)
from ilc_ros.systems.jiang2002.core.tool_plant import ToolPlant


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


def demonstration_from_bag(path, n_samples):
    """Read the taught pixel trajectories (n_samples, 6) from a bag's camera/features.

    Raises BagError for an unreadable bag and IlcValueError when it does not hold
    ``n_samples`` samples of three finite points.
    """
    from ilc_ros.bag import open_bag
    reader = open_bag(path)
    topic = next((t for t in reader.topics if t.endswith('camera/features')), None)
    if topic is None:
        raise IlcValueError(f'{path}: no camera/features topic (topics: {sorted(reader.topics)})')
    rows = [[c for p in msg.polygon.points for c in (p.x, p.y)]
            for _, _, _, msg in reader.messages([topic])]
    if len(rows) < n_samples:
        raise IlcValueError(f'{path}: {len(rows)} feature samples, the trial needs {n_samples}')
    rows = rows[:n_samples]
    if any(len(r) != 6 for r in rows):
        raise IlcValueError(f'{path}: features are not 3 points per sample')
    demo = np.array(rows, dtype=float)
    if not np.all(np.isfinite(demo)):
        raise IlcValueError(f'{path}: features contain NaN or Inf')
    return demo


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
    max_speed: tuple = (2.0, 6.0)     # limits on |V| (m/s) and |omega| (rad/s)
    substeps: int = 10                # integration steps per servo period
    float32_features: bool = False    # round the pixels to float32, as the ROS messages do
    random_prior: bool = False        # initial estimates drawn uniformly inside the box (Fig. 5)

    @classmethod
    def from_settings(cls, settings, n_iterations=None):
        """Build the run the nodes make of ``settings`` (``{executable: {param: value}}``)."""
        plant, ctrl = settings['jiang2002_plant'], settings['jiang2002_controller']
        camera = PinholeCamera.from_lens(plant['focal_mm'], plant['pixel_um'],
                                         plant['image_width'], plant['image_height'],
                                         tuple(plant['distortion']))
        config = VisualIlcConfig.from_params(ctrl, dt=plant['dt'],
                                             focal=(camera.fx, camera.fy))
        points = tuple(tuple(r) for r in np.reshape(plant['points_t'], (3, 3)).tolist())
        return cls(config=config, camera=camera, points_t=points, t_f=plant['t_f'],
                   n_iterations=plant['n_trials'] if n_iterations is None else n_iterations,
                   initial_error=plant['initial_error'], seed=plant['seed'],
                   carrier=plant['carrier'], max_speed=tuple(plant['max_speed']),
                   substeps=plant['substeps'], ideal_jacobian=ctrl['jacobian'] == 'true',
                   random_prior=False)


def random_initial_points(config, seed):
    """Return initial estimates (3x3, m) drawn uniformly inside the prior box, seeded.

    Drawn from a stream of its own (not the one of the initial errors of the trials); the same
    draw as the controller's ``random_prior`` with ``prior_seed = seed``.
    """
    rng = np.random.default_rng([int(seed), 0x9E3779B9])
    prior = np.asarray(config.prior, dtype=float)
    return prior + rng.uniform(-config.box, config.box, prior.shape)


def run_visual_batch(exp, progress=None, demo=None):
    """Run the trials; returns a list of :class:`VisualTrialRecord` (with per-trial extras)."""
    cam = exp.camera
    demo = record_demonstration(cam, exp.points_t, exp.t_f, exp.config.dt) if demo is None \
        else np.asarray(demo, dtype=float)
    p_d = cam.normalize(demo.reshape(-1, 2)).reshape(-1, 6)
    config = exp.config
    if exp.random_prior:
        config = dataclasses.replace(config, initial_points=tuple(
            map(tuple, random_initial_points(config, exp.seed).tolist())))
    ctrl = VisualLearningController(p_d, config)
    R_start, p_start = teacher_pose(0.0, exp.t_f)
    if exp.carrier == 'puma560':
        from ilc_ros.systems.jiang2002.core.carrier import RobotToolCarrier
        plant = RobotToolCarrier(exp.points_t, (R_start, p_start), exp.max_speed,
                                 exp.substeps)
    else:
        plant = ToolPlant(exp.points_t, exp.max_speed, exp.substeps)
    records = []
    for trial in range(1, exp.n_iterations + 1):
        offset = trial_offset(exp.seed, trial, exp.initial_error)
        plant.reset(R_start, p_start + offset)
        ctrl.begin_trial()
        reason = ''
        completed = True
        z_true = np.full((ctrl.n_samples, 3), np.nan)
        for k in range(ctrl.n_samples):
            pts = plant.feature_points()
            z_true[k] = pts[:, 2]
            px = cam.project(pts)
            if exp.float32_features:          # what camera/features (PolygonStamped) carries
                px = px.astype(np.float32).astype(float)
            if not np.all(cam.in_image(px)):
                # (the ROS plant aborts the trial; the reasons read as the bag analysis says them)
                completed, reason = False, f'aborted: a feature point left the image at sample {k}'
                break
            xy = cam.normalize(px)
            try:
                twist = ctrl.command(k, xy, plant.R, plant.p,
                                     Z_true=pts[:, 2] if exp.ideal_jacobian else None)
            except SingularJacobian as exc:
                completed, reason = False, f'stopped by the controller: {exc}'
                break
            if k < ctrl.n_samples - 1:
                plant.step(twist, exp.config.dt)
        rec = ctrl.end_trial(completed, reason)
        rec.extra['offset'] = offset
        rec.extra['Z_true'] = z_true
        records.append(rec)
        if progress is not None:
            progress(trial, rec)
    return records


def image_error_metrics(rec, dt, fx=1600.0, t_min=1.0):
    """Compute the rms image error (pixels, all six coordinates) after ``t_min`` and overall.

    ``fx`` converts normalized errors to pixels; a record in pixel coordinates is used as is.
    A trial that did not complete (stopped by the monitor, a point left the image) has no
    figures: every one is NaN (its samples after the stop were never measured), and
    ``completed``/``reason`` say why.
    """
    if not rec.completed:
        nan = float('nan')
        return {'rms_px_after': nan, 'rms_px': nan, 'min_det': nan, 'completed': False,
                'reason': rec.stop_reason or 'not completed'}
    if rec.extra.get('coordinates') == 'pixel':
        fx = 1.0
    s = rec.s
    n = len(s)
    k0 = min(int(round(t_min / dt)), n - 1)
    return {'rms_px_after': float(np.sqrt(np.mean(s[k0:] ** 2)) * fx),
            'rms_px': float(np.sqrt(np.mean(s ** 2)) * fx),
            'min_det': float(np.min(rec.det_J[rec.det_J > 0])) if np.any(rec.det_J > 0)
            else float('nan'), 'completed': True, 'reason': ''}


def run(settings, iterations=None, progress=None):
    """Run the system in-process with ``settings`` as the nodes would run them.

    A ``demonstration_bag`` setting is read like the plant reads it, and the pixels are rounded
    to float32 as camera/features carries them, so the figures are the ROS run's. Returns one
    dict of figures per trial (what the controller publishes for a learned trial), with the
    plant's ``trial`` number, ``completed`` and ``reason``; a trial that did not complete has
    ``iteration`` None and NaN figures.
    """
    exp = dataclasses.replace(VisualExperiment.from_settings(settings, iterations),
                              float32_features=True)
    demo = None
    bag = settings['jiang2002_plant']['demonstration_bag']
    if bag:
        demo = demonstration_from_bag(bag, int(round(exp.t_f / exp.config.dt)) + 1)
    out = []
    fx = exp.camera.fx
    for trial, rec in enumerate(run_visual_batch(exp, progress=progress, demo=demo), start=1):
        fig = image_error_metrics(rec, exp.config.dt, fx=fx)
        out.append({'iteration': rec.iteration if rec.completed else None, 'trial': trial,
                    **fig})
    return out
