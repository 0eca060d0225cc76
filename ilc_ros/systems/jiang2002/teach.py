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


def record(bag, t_f=5.0, dt=0.02, noise=0.0, images=False, exact=False, seed=0):
    """Write the demonstration bag; returns (bag path, extraction error px (mean, max))."""
    from ilc_ros.ros import conversions as conv
    from ilc_ros.core.models.camera import PinholeCamera
    from ilc_ros.systems.jiang2002.core.features import MarkerExtractor, require_all
    from ilc_ros.systems.jiang2002.core.render import render_cube
    from ilc_ros.systems.jiang2002.core.batch import teacher_pose, TRUE_POINTS
    from ilc_ros.bag import BagWriter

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
            w.write_message('/camera/features', conv.polygon_msg(ns, 'camera', px), ns)
            w.write_message('/tool_pose', conv.pose_msg(ns, 'camera', R, p), ns)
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
    args = parser.parse_args(argv)
    from ilc_ros.core.errors import IlcError
    from ilc_ros.ros.recorder import default_bag_path
    bag = args.bag or default_bag_path('teach')
    try:
        bag, (mean, worst) = record(bag, noise=args.noise, images=args.images,
                                    exact=args.exact, seed=args.seed)
    except IlcError as exc:
        print(f'ilc_teach: error: {exc}', file=sys.stderr)
        return 2
    print(f'demonstration: {bag} (251 samples; extraction error vs exact projection: mean '
          f'{mean:.4f} px, max {worst:.4f} px)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
