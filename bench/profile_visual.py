"""Per-stage cost of one lockstep sample of the jiang2002 loop, in one process (no transport).

    python bench/profile_visual.py [--samples 2000] [--images]

Each stage is the code the nodes run for one sample (plant -> features -> controller -> twist
-> plant), timed on its own over the samples of real trials (median µs per sample):

- plant: decode the twist, step the tool, project and check the points, encode the features,
  the tool pose and /clock (and, with ``--images``, render the frame and encode it);
- features node (``--images``): decode the frame, extract the markers, encode the features;
- controller: decode features and pose, pair them by stamp, normalize, the law (26), encode
  the twist;
- rclpy: one publish of each per-sample message's bytes on a topic without subscribers, and
  the /clock callback of the controller's time source.

The transport (DDS write, wake-up of the other process, the executor's dispatch) is not in
here: it is what ``bench/bench_visual.py`` measures as a whole against the ping-pong.
"""

import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
# --tree DIR: profile another checkout's ilc_ros (e.g. the code before a change), same script
TREE = sys.argv[sys.argv.index('--tree') + 1] if '--tree' in sys.argv else os.path.dirname(HERE)
sys.path.insert(0, TREE)


def _median_us(samples):
    return float(np.median(samples)) * 1e6 if samples else float('nan')


class Stages:
    """Accumulates per-sample times by stage name (s)."""

    def __init__(self):
        self.times = {}
        self.order = []

    def add(self, name, t):
        if name not in self.times:
            self.times[name] = []
            self.order.append(name)
        self.times[name].append(t)

    def timed(self, name, fn, *args, **kwargs):
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        self.add(name, time.perf_counter() - t0)
        return out


def profile(n_samples, images):
    """Run trials through the nodes' per-sample code; return the Stages."""
    from ilc_ros.core.models.camera import PinholeCamera
    from ilc_ros.core.scenes.cube import render_cube, teacher_pose
    from ilc_ros.core.trials import StampPairing
    from ilc_ros.ros import cdr
    from ilc_ros.systems.jiang2002.core.batch import record_demonstration, trial_offset
    from ilc_ros.systems.jiang2002.core.features import MarkerExtractor, require_all
    from ilc_ros.systems.jiang2002.core.law import VisualIlcConfig, VisualLearningController
    from ilc_ros.systems.jiang2002.core.tool_plant import ToolPlant
    from ilc_ros.systems.jiang2002.nodes import wire
    from ilc_ros.systems.jiang2002.params import PLANT_PARAMS
    from ilc_ros.systems.jiang2002.nodes.conversions import parse_twist
    from rclpy.serialization import deserialize_message, serialize_message
    from geometry_msgs.msg import TwistStamped

    defaults = {s.name: s.default for s in PLANT_PARAMS}
    cam = PinholeCamera.from_lens(defaults['focal_mm'], defaults['pixel_um'])
    points = np.reshape(defaults['points_t'], (3, 3))
    tool = ToolPlant(points, tuple(defaults['max_speed']), defaults['substeps'])
    dt, t_f, frame = defaults['dt'], defaults['t_f'], defaults['camera_frame']
    demo = record_demonstration(cam, points, t_f, dt)
    p_d = cam.normalize(demo.reshape(-1, 2)).reshape(-1, 6)
    ctrl = VisualLearningController(p_d, VisualIlcConfig(dt=dt, focal=(cam.fx, cam.fy)))
    extractor = MarkerExtractor()
    raw_twist = hasattr(wire, 'decode_twist_view')
    if raw_twist:         # this tree's plant and controller: cached camera arrays
        import cv2
        K, dist, zero3 = cam.K, cam.dist, np.zeros(3)
        max_px = np.array([cam.width - 1, cam.height - 1], dtype=float)
        c, f = np.array([cam.cx, cam.cy]), np.array([cam.fx, cam.fy])

        def check_visible(pts):
            if (pts[:, 2] <= 1e-9).any():
                cam.project(pts)
            px = cv2.projectPoints(pts, zero3, zero3, K, dist)[0].reshape(-1, 2)
            return px if ((px >= 0.0) & (px <= max_px)).all() else None

        def normalize(px):
            return (px - c) / f
    else:                 # the nodes before: the camera's methods
        def check_visible(pts):
            px = cam.project(pts)
            return px if np.all(cam.in_image(px)) else None

        normalize = cam.normalize
    rng = np.random.default_rng(0)
    st = Stages()
    paired = []
    pairing = StampPairing(('px', 'pose'), lambda s, e: paired.append(e), print)
    dt_ns = round(dt * 1e9)
    done, trial = 0, 0
    while done < n_samples:
        trial += 1
        R0, p0 = teacher_pose(0.0, t_f)
        tool.reset(R0, p0 + trial_offset(0, trial, defaults['initial_error']))
        ctrl.begin_trial()
        pixels = cam.project(tool.feature_points())
        twist_data = None
        for k in range(ctrl.n_samples):
            ns = trial * 10 ** 10 + k * dt_ns
            if twist_data is not None:              # the plant: the command, the step
                t0 = time.perf_counter()
                if raw_twist:       # the plant's raw subscription and parser
                    twist = wire.check_twist(wire.decode_twist_view(twist_data), frame)
                else:               # rclpy's message, then the parser
                    twist = parse_twist(deserialize_message(twist_data, TwistStamped), frame)[1]
                st.add('plant: decode + check the twist', time.perf_counter() - t0)
                st.timed('plant: tool.step', tool.step, twist, dt)
                t0 = time.perf_counter()
                pixels = check_visible(tool.feature_points())
                st.add('plant: project + in-image check', time.perf_counter() - t0)
                if pixels is None:
                    break
            feat = st.timed('plant: polygon_bytes', wire.polygon_bytes, ns, frame, pixels)
            pose = st.timed('plant: pose_bytes', wire.pose_bytes, ns, frame, tool.R, tool.p)
            st.timed('plant: clock_bytes', cdr.clock_bytes, ns)
            if images:
                img = st.timed('plant: render_cube', render_cube, cam, tool.R, tool.p,
                               tool.points_t, noise_sigma=0.0, rng=rng)
                data = st.timed('plant: image_bytes', wire.image_bytes, ns, frame, img)
                data = bytes(data)   # what the subscriber gets
                stamp, fid, view = st.timed('features: decode_image', wire.decode_image, data)
                t0 = time.perf_counter()
                px, found = extractor.extract(view)
                px = require_all(px, found)
                st.add('features: extract', time.perf_counter() - t0)
                feat = st.timed('features: polygon_bytes', wire.polygon_bytes, stamp, fid, px)
            stamp, px = st.timed('ctrl: decode_polygon', wire.decode_polygon, feat)
            stamp, R, p = st.timed('ctrl: decode_pose', wire.decode_pose, pose)
            t0 = time.perf_counter()
            pairing.add('px', stamp, px)
            pairing.add('pose', stamp, (R, p))
            entry = paired.pop()
            st.add('ctrl: pairing', time.perf_counter() - t0)
            xy = st.timed('ctrl: normalize', normalize, entry['px'])
            twist = st.timed('ctrl: law command', ctrl.command, k, xy, R, p, allow_gap=True)
            twist_data = st.timed('ctrl: twist_bytes', wire.twist_bytes, ns, frame, twist)
            done += 1
        else:
            t0 = time.perf_counter()
            rec = ctrl.close_trial()
            ctrl.learn(rec)
            st.add('ctrl: close + learn (per trial)', time.perf_counter() - t0)
            continue
        ctrl.abort_trial()
    # rclpy costs of the per-sample messages (no subscriber: the call's own overhead).
    import rclpy
    from geometry_msgs.msg import PolygonStamped, PoseStamped
    from rosgraph_msgs.msg import Clock
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=int(os.environ.get('ROS_DOMAIN_ID', '0')))
    try:
        node = rclpy.create_node('profile_visual', context=context)
        from ilc_ros.ros import qos
        pubs = [(node.create_publisher(t, f'/profile_visual/{n}', qos.STREAM), d)
                for n, t, d in (('features', PolygonStamped, feat), ('pose', PoseStamped, pose),
                                ('clock', Clock, cdr.clock_bytes(1)),
                                ('twist', TwistStamped, twist_data))]
        for _ in range(min(n_samples, 2000)):
            for (pub, data), name in zip(pubs, ('features', 'pose', 'clock', 'twist')):
                st.timed(f'rclpy: publish {name} bytes', pub.publish, data)
        clock_msg = Clock()
        clock_msg.clock.sec = 1
        ts = node._time_source
        for i in range(min(n_samples, 2000)):
            clock_msg.clock.nanosec = i
            st.timed('ctrl: /clock callback (TimeSource)', ts.clock_callback, clock_msg)
        cmsg = deserialize_message(serialize_message(clock_msg), Clock)
        for _ in range(min(n_samples, 2000)):
            st.timed('ctrl: rclpy deserialize Clock', deserialize_message,
                     serialize_message(cmsg), Clock)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    return st


def main():
    """Profile and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--samples', type=int, default=2000)
    parser.add_argument('--images', action='store_true', help='the rendered-image route')
    parser.add_argument('--tree', default=TREE, help='the checkout whose ilc_ros is profiled')
    args = parser.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    load = os.getloadavg()
    st = profile(args.samples, args.images)
    print(f'{args.tree}: load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; median us '
          'per call')
    total = {}
    for name in st.order:
        us = _median_us(st.times[name])
        side = name.split(':')[0]
        if 'per trial' not in name:
            total[side] = total.get(side, 0.0) + us
        print(f'  {name:44s} {us:9.1f}')
    for side, us in total.items():
        print(f'  sum {side:40s} {us:9.1f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
