"""The laser-grid scenario in-process: what the scene and laser_grid nodes do, without ROS.

:func:`run` draws the pose of every trial, renders its frames and measures each with the same
core functions and the same settings the nodes use (:mod:`.scenario`), so its per-pose figures
equal the ``<laser_grid>/iteration`` reports of a lockstep run over ROS (the images cross ROS
as exact bytes, the intrinsics and axes as float64).
"""

from ilc_ros.core.errors import IlcValueError
from ilc_ros.systems.tseng1991.core.scenario import (calibration_of, camera_of, draw_scene,
                                                     estimator_settings, frame_figures,
                                                     frame_image, measure_frame,
                                                     noise_schedule, projector_of, routes_of,
                                                     scene_settings, shape_of, trial_figures,
                                                     truth_values)
from ilc_ros.systems.tseng1991.core.scene import shape_by_name

PLANT = 'tseng1991_scene'
GRID = 'tseng1991_laser_grid'


def run(settings, iterations=None, progress=None, images=False):
    """Run the scenario with ``settings`` (``{executable: {param: value}}``) as the nodes would.

    Parameters
    ----------
    settings : dict
        :meth:`SystemSpec.settings` of tseng1991.
    iterations : int, optional
        Number of poses (default: the scene's ``n_trials``).
    progress : callable, optional
        ``progress(trial, figures)`` after each pose.
    images : bool
        Also return the frames (``images``: list of uint8 arrays) in each dict.

    Returns
    -------
    list of dict
        Per trial: ``trial``, ``completed``, ``reason``. A pose with an eligible face adds
        ``iteration``, the figures of :func:`.scenario.trial_figures` and ``failures`` (what
        the laser_grid node reports), plus the ground truth (:func:`.scenario.truth_values`)
        and the pose ``pose_R``, ``pose_p``. A trial whose pose cannot be drawn (the scene
        aborts it) has ``completed`` false, ``iteration`` None, its ``reason`` and no figures.
    """
    plant, grid = settings[PLANT], settings[GRID]
    camera = camera_of(plant)
    s_scene = scene_settings(plant)
    projector = projector_of(plant)
    shape = shape_by_name(plant['shape'])
    n_frames = int(round(plant['t_f'] / plant['dt'])) + 1
    noise = noise_schedule(plant['frame_noise'], n_frames)
    calibration = calibration_of(grid)
    s_est = estimator_settings(grid)
    obj = shape_of(grid['shape'])
    routes = routes_of(grid)
    n = plant['n_trials'] if iterations is None else int(iterations)
    out = []
    for trial in range(1, n + 1):
        try:
            scene = draw_scene(plant['seed'], trial, shape, camera, projector, s_scene)
        except IlcValueError as exc:
            out.append({'iteration': None, 'trial': trial, 'completed': False,
                        'reason': f'aborted: cannot start: {exc}'})
            continue
        frames, failures, imgs = [], [], []
        for k in range(n_frames):
            img = frame_image(scene, noise[k], plant['seed'], k)
            report, failure = measure_frame(img, camera, calibration, s_est, obj, routes)
            frames.append(frame_figures(report, routes))
            failures.append(failure or '')
            imgs.append(img)
        fig = {'iteration': sum(r['completed'] for r in out) + 1, 'trial': trial,
               'completed': True, 'reason': '',
               **trial_figures(frames, noise, routes), 'failures': failures,
               'pose_R': scene.R.reshape(-1).tolist(), 'pose_p': scene.p.tolist(),
               **truth_values(scene.truths)}
        if images:
            fig['images'] = imgs
        out.append(fig)
        if progress is not None:
            progress(trial, fig)
    return out
