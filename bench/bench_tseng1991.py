"""Laser-grid system (Tseng-Chen): accuracy per route and condition, calibration, prior, speed.

    python bench/bench_tseng1991.py timing [--rounds 15] [--before TREE]
    python bench/bench_tseng1991.py detection [--images 10] [--seed 0] [--shapes vs_cube]
    nice -n 10 python bench/bench_tseng1991.py [--poses 20] [--seed 0]
        [--shapes vs_cube truncated_pyramid] [--calibration-trials 10] [--prior-seeds 5]
        [--timing-rounds 5] [--ros-poses 10]

Prints, per shape, the median and 95th percentile of the normal error (deg), the plane
distance error (% of the true distance) and the depth error at each face's grid centroid (mm),
per route (vp, direct, refine, object) and condition (clean, image noise, grid-point noise
0.5/1/2 px), with the share of eligible faces found, over ``--poses`` random poses
(:func:`ilc_ros.systems.tseng1991.core.accuracy.run_batch`); then the laser calibration's axis
errors (plane parallel to the plate against a known generic plane, 0.5 px grid noise), the
measured feature-point prior against the true points and the hand-set prior (28), and the
pipeline's time per 640x480 image (best of ``--timing-rounds``, with and without the lit
background plane); then the ROS scenario in-process (``--ros-poses`` poses, two frames each:
clean and 4 grey levels of noise): the scene and laser_grid nodes in lockstep against the same
poses measured by the batch run (:func:`ilc_ros.systems.tseng1991.core.batch.run`), wall time
per pose and the node's time per image, with every route and with the refine route only.

``timing`` prints only the time per image by stage (median of ``--rounds``; with ``--before``
a source tree, e.g. ``git archive <commit> ilc_ros | tar -x -C /tmp/before``, the same for it)
and the line ``ratio grid / baseline, background in view: R`` (and the same with the opt-in
known background plane, ``background_depth`` = 1.5 m, and for the cube alone) against one
``cv2.adaptiveThreshold`` plus one ``cv2.connectedComponentsWithStats`` pass on the same image,
measured in the same rounds. ``detection`` prints the share of eligible faces found per
condition on varied images (:mod:`ilc_ros.systems.tseng1991.core.variation`; the tests use
other seeds).
"""

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def timing(rounds):
    """Best-of-rounds times (ms) of grid extraction and the refine route on the cube image."""
    from ilc_ros.core.models.camera import PinholeCamera
    from ilc_ros.core.scenes.cube import teacher_pose
    from ilc_ros.systems.tseng1991.core.pipeline import measure_report
    from ilc_ros.systems.tseng1991.core.projector import GridProjector
    from ilc_ros.systems.tseng1991.core.render import render
    from ilc_ros.systems.tseng1991.core.scene import vs_cube
    cam = PinholeCamera.from_lens()
    proj = GridProjector.from_settings()
    R, p = teacher_pose(0.0)
    out = {}
    for bg in (1.5, 0.0):
        t0 = time.perf_counter()
        img = render([vs_cube().posed(R, p)], cam, proj, {'background_distance': bg}).image
        t_render = time.perf_counter() - t0
        best = None
        for _ in range(rounds):
            rep = measure_report(img, cam, proj.calibration(), routes=('refine',))
            t = rep.timings
            if best is None or t['total'] < best['total']:
                best = dict(t, points=len(rep.grid.junctions))
        out[bg] = dict(best, render=t_render)
    return out


STAGES = (('threshold', 'black-hat and local threshold'), ('thinning', 'thinning and pruning'),
          ('junctions', 'junction graph and its cleaning'),
          ('subpixel', 'sub-pixel grid points'), ('lattice', 'lattice labels, faces'),
          ('lines', 'line samples, rectification'), ('estimate', 'orientation and depth'))


def baseline_once(img):
    """One cv2.adaptiveThreshold plus one cv2.connectedComponentsWithStats pass (s)."""
    import cv2
    t0 = time.perf_counter()
    th = cv2.adaptiveThreshold(img, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV,
                               11, 5)
    cv2.connectedComponentsWithStats(th)
    return time.perf_counter() - t0


def timing_breakdown(rounds, background=1.5, settings=None):
    """Median per-stage times (s) of the whole pipeline (refine route) and of the baseline.

    The image is the cube at the teacher's start pose, rendered with the lit background plane
    at ``background`` m (0: none); ``settings`` are the pipeline's (e.g. the opt-in
    ``background_depth``). The baseline and the pipeline alternate, round by round.
    """
    from ilc_ros.core.models.camera import PinholeCamera
    from ilc_ros.core.scenes.cube import teacher_pose
    from ilc_ros.systems.tseng1991.core.pipeline import measure_report
    from ilc_ros.systems.tseng1991.core.projector import GridProjector
    from ilc_ros.systems.tseng1991.core.render import render
    from ilc_ros.systems.tseng1991.core.scene import vs_cube
    cam = PinholeCamera.from_lens()
    proj = GridProjector.from_settings()
    cal = proj.calibration()
    R, p = teacher_pose(0.0)
    img = render([vs_cube().posed(R, p)], cam, proj, {'background_distance': background}).image
    for _ in range(2):                                 # warm-up (imports, caches)
        measure_report(img, cam, cal, settings, routes=('refine',))
        baseline_once(img)
    rows = []
    for _ in range(rounds):
        c0 = time.process_time()
        b = baseline_once(img)
        c1 = time.process_time()
        rep = measure_report(img, cam, cal, settings, routes=('refine',))
        c2 = time.process_time()
        row = dict(rep.grid.timings, estimate=rep.timings['estimate'],
                   total=rep.timings['total'], baseline=b, total_cpu=c2 - c1,
                   baseline_cpu=c1 - c0)
        rows.append(row)
    keys = set.intersection(*(set(r) for r in rows))
    out = {k: float(np.median([r[k] for r in rows])) for k in keys}
    out['total_min'] = float(min(r['total'] for r in rows))
    out['ratio'] = out['total'] / out['baseline']
    out['n_faces'] = len(rep.faces['refine'])
    out['points'] = int(len(rep.grid.junctions))
    bg = getattr(rep.grid, 'background', None)
    out['set_aside'] = int(bg.sum()) if bg is not None else 0
    return out


def _timing_subprocess(tree, rounds, background):
    """Run :func:`timing_breakdown` on another source tree (``tree`` first on sys.path)."""
    import json
    import subprocess
    code = ('import json, sys; sys.path.insert(0, sys.argv[2]); import bench_tseng1991 as b; '
            'sys.path.insert(0, sys.argv[1]); '
            'out = b.timing_breakdown(int(sys.argv[3]), float(sys.argv[4])); '
            'import ilc_ros; out["source"] = ilc_ros.__file__; print(json.dumps(out))')
    env = dict(os.environ, PYTHONPATH=tree)
    res = subprocess.run([sys.executable, '-c', code, tree, os.path.dirname(
        os.path.abspath(__file__)), str(rounds), str(background)], capture_output=True,
        text=True, env=env, check=True)
    out = json.loads(res.stdout.strip().splitlines()[-1])
    if not os.path.abspath(out['source']).startswith(os.path.abspath(tree)):
        raise RuntimeError(f'--before {tree}: the pipeline came from {out["source"]}')
    return out


KNOWN_BACKGROUND = {'background_depth': 1.5}     # the opt-in: the scene's background plane


def print_timing(rounds, before=None):
    """Print the per-stage breakdown (and of ``before``, a source tree) and the ratio lines.

    Three cases: the background in view (the default pipeline: the background is measured as a
    face), the same image with the opt-in known background plane (``background_depth``; not
    timed for ``before``), and the cube alone.
    """
    print(f'== time per 640x480 image, refine route (median of {rounds} rounds; wall clock; '
          f'load average {os.getloadavg()[0]:.2f}, 2 cores) ==')
    for bg, settings, what in (
            (1.5, None, 'background in view'),
            (1.5, KNOWN_BACKGROUND, 'background in view, known background plane (opt-in '
             'background_depth = 1.5 m)'),
            (0.0, None, 'cube only, no background')):
        after = timing_breakdown(rounds, bg, settings)
        prev = _timing_subprocess(before, rounds, bg) if before and not settings else None
        if prev:
            print(f'before: {os.path.dirname(os.path.dirname(prev["source"]))}')
        aside = f', {after["set_aside"]} set aside' if settings else ''
        print(f'\n-- {what}: {after["points"]} grid points{aside}, {after["n_faces"]} faces --')
        head = f'{"stage":<34} {"after ms":>9}'
        print(head + (f' {"before ms":>10}' if prev else ''))
        for key, label in STAGES + (('grid_points', 'subtotal: grid points'),
                                    ('faces', 'subtotal: faces and lines'),
                                    ('total', 'total (median)'), ('baseline', 'baseline')):
            a = f'{after[key] * 1e3:9.1f}' if key in after else f'{"-":>9}'
            line = f'{label:<34} {a}'
            if prev:
                line += (f' {prev[key] * 1e3:10.1f}' if key in prev else f' {"-":>10}')
            print(line)
        if prev:
            print(f'{"ratio to the baseline":<34} {after["ratio"]:9.1f} {prev["ratio"]:10.1f}')
        cpu = f'{after["total_cpu"] * 1e3:.1f} ms against {after["baseline_cpu"] * 1e3:.1f} ms'
        if prev and 'total_cpu' in prev:
            cpu += (f' (before: {prev["total_cpu"] * 1e3:.1f} ms against '
                    f'{prev["baseline_cpu"] * 1e3:.1f} ms)')
        print(f'process CPU time (all threads), median: {cpu}')
        if bg and settings:
            print(f'ratio grid / baseline, background in view, known background plane (opt-in): '
                  f'{after["ratio"]:.1f}')
        elif bg:
            print(f'ratio grid / baseline, background in view: {after["ratio"]:.1f}')
        else:
            print(f'ratio grid / baseline, cube only: {after["ratio"]:.1f}')


def print_detection(n_images, seed, shape):
    """Print the share of eligible faces found per varied condition (a table)."""
    from ilc_ros.systems.tseng1991.core import variation
    t0 = time.perf_counter()
    rates = variation.detection_rates(n_images, seed, shape=shape)
    print(f'== detection on varied images ({shape}, {n_images} images per condition, seed '
          f'{seed}; {time.perf_counter() - t0:.0f} s) ==')
    print(f'{"condition":<11} {"varies":<44} {"found":>9} {"rate":>7} {"blank":>6}')
    special = {'nominal': 'nothing', 'all': 'all at once', 'overall': 'every varied image'}
    for name, r in rates.items():
        if name in special:
            what = special[name]
        else:
            what = ', '.join(f'{f} {variation.RANGES[f][0]:g} to {variation.RANGES[f][1]:g}'
                             for f in variation.CONDITIONS[name])
        print(f'{name:<11} {what:<44} {r["found"]:4d}/{r["eligible"]:<4d} '
              f'{100 * r["rate"]:6.1f}% {r["blank_with_full_face"]:6d}')
    print('blank: images with a fully visible eligible face answered by no face at all')


def ros_timing(n_poses):
    """Lockstep over DDS (in-process nodes) against the batch run: seconds and ms per image."""
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(
        __file__))), 'test'))
    from conftest import RosGraph
    from rclpy.parameter import Parameter

    from ilc_ros.systems.tseng1991 import SYSTEM
    from ilc_ros.systems.tseng1991.core.batch import run
    from ilc_ros.systems.tseng1991.nodes.laser_grid import Tseng1991LaserGridNode
    from ilc_ros.systems.tseng1991.nodes.scene import Tseng1991SceneNode
    out = {}
    for all_routes in (True, False):
        settings = SYSTEM.settings({'plant': {'n_trials': n_poses},
                                    'controller': {'all_routes': all_routes}})
        t0 = time.perf_counter()
        batch = run(settings)
        t_batch = time.perf_counter() - t0
        ros = RosGraph()
        try:
            scene = ros.add(Tseng1991SceneNode(context=ros.context, parameter_overrides=[
                Parameter('n_trials', value=n_poses), Parameter('exit_when_done', value=True)]))
            grid = ros.add(Tseng1991LaserGridNode(context=ros.context, parameter_overrides=[
                Parameter('all_routes', value=all_routes)]))
            t0 = time.perf_counter()
            ros.spin_until(lambda: scene.done, timeout=600)
            t_ros = time.perf_counter() - t0
            out[all_routes] = {'batch_s': t_batch, 'ros_s': t_ros, 'poses': len(batch),
                               'complete': scene.n_complete, 'times': list(grid.times_ms),
                               'cpu': list(grid.cpu_ms)}
        finally:
            ros.close()
    return out


def main():
    """Measure and print."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('mode', nargs='?', default='all', choices=('all', 'timing', 'detection'),
                        help='timing: the per-image time breakdown and ratio only (< 1 min); '
                             'detection: eligible faces found on varied images, per condition')
    parser.add_argument('--images', type=int, default=10,
                        help='detection mode: images per condition')
    parser.add_argument('--before', metavar='TREE',
                        help='timing mode: also time the pipeline of this source tree (a '
                             'checkout of an earlier commit, e.g. from git archive)')
    parser.add_argument('--rounds', type=int, default=15, help='timing mode: rounds')
    parser.add_argument('--poses', type=int, default=20)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--shapes', nargs='+', default=['vs_cube', 'truncated_pyramid'])
    parser.add_argument('--calibration-trials', type=int, default=10)
    parser.add_argument('--prior-seeds', type=int, default=5)
    parser.add_argument('--timing-rounds', type=int, default=5)
    parser.add_argument('--ros-poses', type=int, default=10)
    args = parser.parse_args()
    if args.mode in ('timing', 'detection'):
        print(f'load average at start: {os.getloadavg()[0]:.2f} (2 cores)')
        if args.mode == 'timing':
            print_timing(args.rounds, args.before)
        else:
            print_detection(args.images, args.seed, args.shapes[0])
        print(f'load average at end: {os.getloadavg()[0]:.2f}')
        return
    from ilc_ros.systems.tseng1991.core import accuracy
    print(f'load average at start: {os.getloadavg()[0]:.2f} (2 cores)')
    for shape in args.shapes if args.poses > 0 else ():
        t0 = time.perf_counter()
        batch = accuracy.run_batch(n_poses=args.poses, seed=args.seed, shape=shape)
        summary = accuracy.summarize(batch)
        n_faces = summary['clean']['refine']['n_eligible']
        print(accuracy.format_summary(
            summary, f'\n== {shape}: {args.poses} random poses, seed {args.seed}, '
            f'{n_faces} eligible faces ({time.perf_counter() - t0:.0f} s) =='))
    if args.calibration_trials > 0:
        print(f'\n== laser calibration, {args.calibration_trials} random set-ups, '
              '0.5 px grid noise: largest axis error (deg) ==')
        for label, kw in (('exact assumptions', {}),
                          ('parallel plane tilted 0.5 deg', {'tilt_deg': 0.5}),
                          ('generic normal known to 0.5 deg', {'normal_error_deg': 0.5})):
            c = accuracy.calibration_accuracy(args.calibration_trials, args.seed, 0.5, **kw)
            print(f'{label:<34} parallel plane: median {np.median(c["parallel_deg"]):.4f} '
                  f'p95 {np.percentile(c["parallel_deg"], 95):.4f}; generic known plane: '
                  f'median {np.median(c["generic_deg"]):.4f} '
                  f'p95 {np.percentile(c["generic_deg"], 95):.4f}')
    if args.prior_seeds > 0:
        print(f'\n== feature-point prior, {args.prior_seeds} seeds (image noise 3 grey levels, '
              'markers by MarkerExtractor) ==')
        for label, jit in (('start pose', (0.0, 0.0)),
                           ('start pose jittered 0.1 rad / 2 cm', (0.1, 0.02))):
            pr = accuracy.prior_accuracy(args.prior_seeds, args.seed, pose_jitter=jit)
            e = pr['error_mm']
            print(f'{label}: |prior - true| mm per point, median {np.median(e, axis=0).round(3)},'
                  f' max {e.max():.3f}; box Delta {np.median(pr["delta"]) * 1e3:.1f} mm, '
                  f'truth inside in {pr["inside"].sum()}/{len(pr["inside"])}; hand-set (28): '
                  f'{pr["paper_error_mm"].round(1)} mm, Delta {pr["paper_delta"] * 1e3:.0f} mm')
    if args.timing_rounds > 0:
        print(f'\n== time per 640x480 image (best of {args.timing_rounds}, refine route) ==')
        for bg, t in timing(args.timing_rounds).items():
            what = 'with the lit background plane' if bg else 'cube only, no background'
            print(f'{what:<31}: {t["points"]:5d} grid points, grid {t["grid"] * 1e3:6.1f} ms, '
                  f'estimate {t["estimate"] * 1e3:6.1f} ms, total {t["total"] * 1e3:6.1f} ms '
                  f'(render {t["render"] * 1e3:.0f} ms)')
    if args.ros_poses > 0:
        print(f'\n== ROS scenario in-process, {args.ros_poses} poses x 2 frames (lockstep) ==')
        for all_routes, r in ros_timing(args.ros_poses).items():
            t, c = np.asarray(r['times']), np.asarray(r['cpu'])
            what = 'every route' if all_routes else 'refine only'
            print(f'{what:<12}: lockstep {r["ros_s"]:5.1f} s ({r["complete"]} poses complete), '
                  f'batch {r["batch_s"]:5.1f} s ({r["poses"]} poses); node per image: wall '
                  f'median {np.median(t):.0f} ms, p95 {np.percentile(t, 95):.0f} ms, CPU median '
                  f'{np.median(c):.0f} ms, p95 {np.percentile(c, 95):.0f} ms over {t.size}')
    print(f'load average at end: {os.getloadavg()[0]:.2f}')


if __name__ == '__main__':
    main()
