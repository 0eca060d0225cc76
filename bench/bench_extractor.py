"""Marker extraction: time per 640x480 frame of ``MarkerExtractor.extract``.

    python bench/bench_extractor.py [--frames 300] [--noise 0] [--rounds 3]

Frames are rendered along the teacher's demonstration (5 s, cycled to ``--frames`` samples) by
``render_cube``, whose time per frame, measured in the same run, is printed as the baseline;
also printed: the bare colour-difference step (``cv2.split``, ``max``, ``subtract`` and
``threshold`` per marker, no blob analysis) that any per-colour extractor pays, and the
accuracy over the frames (pixel error against the exact projections), and what a frame
costs on its way between the processes besides the transport: building and reading it as CDR
bytes (``nodes/wire.py``, what the nodes do) against rclpy's message objects (``Image`` built
and serialized, deserialized and parsed). Each figure is the median (and 90th percentile) over
all frames of the best of ``--rounds`` rounds.
"""

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def per_frame(fn, items, rounds):
    """Median and p90 (ms) over ``items`` of the per-item best of ``rounds`` timings of fn."""
    best = np.full(len(items), np.inf)
    out = [None] * len(items)
    for _ in range(rounds):
        for i, item in enumerate(items):
            t0 = time.perf_counter()
            out[i] = fn(item)
            best[i] = min(best[i], time.perf_counter() - t0)
    return 1e3 * float(np.median(best)), 1e3 * float(np.percentile(best, 90)), out


def colour_step(img):
    """Colour-difference weights and threshold masks of the three markers (no blobs)."""
    import cv2
    planes = cv2.split(img)
    for c in (2, 1, 0):
        others = [planes[k] for k in range(3) if k != c]
        w = cv2.subtract(planes[c], cv2.max(others[0], others[1]))
        cv2.threshold(w, 100, 255, cv2.THRESH_BINARY)


def main():
    """Measure and print."""
    import cv2
    from ilc_ros.core.models.camera import PinholeCamera
    from ilc_ros.core.scenes.cube import render_cube, teacher_pose, TRUE_POINTS
    from ilc_ros.systems.jiang2002.core.features import MarkerExtractor

    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--frames', type=int, default=300)
    parser.add_argument('--noise', type=float, default=0.0, help='noise sigma (grey levels)')
    parser.add_argument('--rounds', type=int, default=3)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    cam = PinholeCamera.from_lens()
    points = np.asarray(TRUE_POINTS)
    dt, n_demo = 0.02, 251
    poses = [teacher_pose((k % n_demo) * dt) for k in range(args.frames)]
    rng = np.random.default_rng(0)
    r_med, r_p90, images = per_frame(
        lambda pose: render_cube(cam, pose[0], pose[1], points, noise_sigma=args.noise, rng=rng),
        poses, args.rounds)
    extractor = MarkerExtractor()

    def extract(img):
        return extractor.extract(img)

    e_med, e_p90, results = per_frame(extract, images, args.rounds)
    c_med, c_p90, _ = per_frame(colour_step, images, args.rounds)
    err = np.array([np.hypot(*(px - cam.project(points @ R.T + p)).T)
                    for (px, _), (R, p) in zip(results, poses)])
    n_found = int(sum(int(f.sum()) for _, f in results))
    print(f'{args.frames} frames of {cam.width}x{cam.height}, noise sigma {args.noise:g}, '
          f'best of {args.rounds} rounds, OpenCV {cv2.__version__}, 1 thread')
    print(f'extractor: median {e_med:.3f} ms per {cam.width}x{cam.height} frame '
          f'(p90 {e_p90:.3f}), render: median {r_med:.3f} ms (p90 {r_p90:.3f}), '
          f'ratio {e_med / r_med:.2f}')
    print(f'colour-difference step alone: median {c_med:.3f} ms (p90 {c_p90:.3f}), '
          f'{100 * c_med / e_med:.0f}% of the extractor')
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Image
    from ilc_ros.ros import conversions as conv
    from ilc_ros.systems.jiang2002.nodes import wire
    few = images[:min(len(images), 50)]
    b_med, _, blobs = per_frame(lambda img: wire.image_bytes(0, 'camera', img), few, args.rounds)
    d_med, _, _ = per_frame(wire.decode_image, blobs, args.rounds)
    mb_med, _, _ = per_frame(lambda img: serialize_message(conv.image_msg(0, 'camera', img)),
                             few, args.rounds)
    md_med, _, _ = per_frame(lambda b: conv.parse_image(deserialize_message(b, Image)), blobs,
                             args.rounds)
    print(f'a frame on the wire ({len(blobs[0])} bytes): as CDR bytes {b_med:.3f} ms to build, '
          f'{d_med:.3f} ms to read; as rclpy messages {mb_med:.3f} ms to build and serialize, '
          f'{md_med:.3f} ms to deserialize and parse')
    print(f'accuracy: {n_found}/{3 * args.frames} markers found, error mean '
          f'{np.nanmean(err):.4f} px, max {np.nanmax(err):.4f} px')


if __name__ == '__main__':
    main()
