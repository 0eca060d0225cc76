"""ilc_teach: record a demonstration ("teaching by showing") into a bag.

The simulated teacher moves the cube for t_f = 5 s; every servo period the camera image is
rendered (OpenCV) and the marker extractor turns it into the three feature points. The bag
(rosbag2 layout, MCAP) holds /camera/features (the taught trajectory), /camera/camera_info,
/tool_pose (the teacher's tool pose, for reference) and, with --images, /camera/image_raw.
A learning run takes it with ``demonstration_bag:=<bag>`` (or ``ilc_experiment jiang2002
--demonstration <bag>``).

    ilc_teach [--bag bags/<time>_teach] [--noise 0] [--images] [--exact]
"""

import argparse
import json
import sys

import numpy as np


def laser_prior(camera, tool_pose, marker_pixels, noise=0.0, seed=0):
    """Measure the cube with the laser grid (tseng1991) at the demonstration's start.

    Renders the projector-lit mono8 image of the cube at ``tool_pose`` (the teacher's start
    pose, which the robot knows), measures its faces and turns them, with the first sample of
    the markers, into the tool-frame feature points and their box. Returns
    ``(image, {'prior': [9 values, m], 'box': Delta, 'error_mm': [per point]})`` (errors
    against the true points, for the record; the controller never sees them).
    """
    from ilc_ros.core.scenes.cube import TRUE_POINTS
    from ilc_ros.systems.tseng1991 import measure_prior, render_laser_image
    image = render_laser_image(camera, tool_pose, noise_sigma=noise,
                               rng=np.random.default_rng([int(seed), 7]))
    prior = measure_prior(image, marker_pixels, camera, tool_pose)
    values = prior.as_params()
    err = np.linalg.norm(np.reshape(values['prior'], (3, 3)) - np.asarray(TRUE_POINTS), axis=1)
    values['error_mm'] = (1000.0 * err).tolist()
    return image, values


def record(bag, t_f=5.0, dt=0.02, noise=0.0, images=False, exact=False, seed=0,
           laser=False):
    """Write the demonstration bag; returns (bag path, extraction error px (mean, max)).

    With ``laser``, the cube is first measured by the laser grid (:func:`laser_prior`): the
    lit image goes to /laser/image_raw (with /laser/camera_info) and the measured prior to the
    bag's custom data (``teach.laser_prior``), for ``ilc_experiment jiang2002 --prior laser``.
    """
    from ilc_ros.bag import BagWriter
    from ilc_ros.core.models.camera import PinholeCamera
    from ilc_ros.core.scenes.cube import render_cube, teacher_pose, TRUE_POINTS
    from ilc_ros.ros import conversions as conv
    from ilc_ros.systems.jiang2002.core.features import MarkerExtractor, require_all
    from ilc_ros.systems.jiang2002.nodes.conversions import polygon_msg, pose_msg

    cam = PinholeCamera.from_lens()
    pts = np.asarray(TRUE_POINTS, dtype=float)
    rng = np.random.default_rng(seed)
    extractor = MarkerExtractor()
    n = int(round(t_f / dt)) + 1
    dt_ns = int(round(dt * 1e9))
    errors = []
    custom = {'ilc_ros.system': 'jiang2002', 'ilc_ros.kind': 'demonstration',
              'teach.settings': json.dumps({'t_f': t_f, 'dt': dt, 'noise': noise,
                                            'exact': exact, 'seed': seed})}
    with BagWriter(bag, custom_data=custom) as w:
        w.add_topic('/camera/features', 'geometry_msgs/msg/PolygonStamped')
        w.add_topic('/camera/camera_info', 'sensor_msgs/msg/CameraInfo',
                    {'durability': 'transient_local', 'depth': 1})
        w.add_topic('/tool_pose', 'geometry_msgs/msg/PoseStamped')
        if images:
            w.add_topic('/camera/image_raw', 'sensor_msgs/msg/Image')
        w.write_message('/camera/camera_info', conv.camera_info_msg(0, 'camera', cam), 0)
        first_px = None
        for k in range(n):
            ns = k * dt_ns
            R, p = teacher_pose(k * dt, t_f)
            truth = cam.project(pts @ R.T + p)
            if exact:
                px = truth
            else:
                img = render_cube(cam, R, p, pts, noise_sigma=noise, rng=rng)
                found_px, found = extractor.extract(img)
                px = require_all(found_px, found)
                errors.append(np.linalg.norm(px - truth, axis=1))
                if images:
                    w.write_message('/camera/image_raw', conv.image_msg(ns, 'camera', img), ns)
            w.write_message('/camera/features', polygon_msg(ns, 'camera', px), ns)
            w.write_message('/tool_pose', pose_msg(ns, 'camera', R, p), ns)
            if k == 0:
                first_px = px
        if laser:
            image, values = laser_prior(cam, teacher_pose(0.0, t_f), first_px, noise, seed)
            w.add_topic('/laser/image_raw', 'sensor_msgs/msg/Image')
            w.add_topic('/laser/camera_info', 'sensor_msgs/msg/CameraInfo',
                        {'durability': 'transient_local', 'depth': 1})
            w.write_message('/laser/camera_info', conv.camera_info_msg(0, 'camera', cam), 0)
            w.write_message('/laser/image_raw', conv.mono8_image_msg(0, 'camera', image), 0)
            w.set_custom_data('teach.laser_prior', json.dumps(values))
    err = np.concatenate(errors) if errors else np.zeros(1)
    return bag, (float(err.mean()), float(err.max()))


def main(argv=None):
    """Console script ``ilc_teach``."""
    parser = argparse.ArgumentParser(prog='ilc_teach', description=__doc__.split('\n')[0])
    parser.add_argument('--bag')
    parser.add_argument('--noise', type=float, default=0.0, help='pixel noise (grey levels)')
    parser.add_argument('--images', action='store_true', help='also store the images')
    parser.add_argument('--exact', action='store_true',
                        help='exact projections instead of extracted features')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--laser-prior', action='store_true',
                        help='measure the cube with the laser grid (tseng1991) at the start and '
                        'store the prior of its feature points in the bag')
    args = parser.parse_args(argv)
    from ilc_ros.core.errors import IlcError
    from ilc_ros.ros.recorder import default_bag_path
    bag = args.bag or default_bag_path('teach')
    try:
        bag, (mean, worst) = record(bag, noise=args.noise, images=args.images,
                                    exact=args.exact, seed=args.seed, laser=args.laser_prior)
    except IlcError as exc:
        print(f'ilc_teach: error: {exc}', file=sys.stderr)
        return 2
    print(f'demonstration: {bag} (251 samples; extraction error vs exact projection: mean '
          f'{mean:.4f} px, max {worst:.4f} px)')
    if args.laser_prior:
        from ilc_ros.bag import open_bag
        values = json.loads(open_bag(bag).custom_data['teach.laser_prior'])
        err = ', '.join(f'{e:.3f}' for e in values['error_mm'])
        print(f'laser prior: box {1000 * values["box"]:.1f} mm; error against the true points '
              f'[{err}] mm (use: ilc_experiment jiang2002 --demonstration {bag} --prior laser)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
