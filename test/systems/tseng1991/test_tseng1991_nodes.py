"""tseng1991_scene and tseng1991_laser_grid in-process (own Context and domain per test)."""

import math

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Pose, PoseArray
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image
from trajectory_msgs.msg import JointTrajectory
from tseng1991_testlib import draw_plane, square

from ilc_ros.core.models.camera import PinholeCamera
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.systems.tseng1991 import SYSTEM
from ilc_ros.systems.tseng1991.core.batch import run as run_batch
from ilc_ros.systems.tseng1991.core.projector import GridProjector
from ilc_ros.systems.tseng1991.core.scenario import (accuracy_rows, faces_of_figures,
                                                     summarize_rows, truths_from_values)
from ilc_ros.systems.tseng1991.nodes.conversions import parse_pose_array, pose_array_msg
from ilc_ros.systems.tseng1991.nodes.laser_grid import Tseng1991LaserGridNode
from ilc_ros.systems.tseng1991.nodes.scene import Tseng1991SceneNode

CAM = PinholeCamera.from_lens()
PROJ = GridProjector.from_settings()
FRAME = 'laser_camera'


def params(**kw):
    return [Parameter(k, value=v) for k, v in kw.items()]


class Probe:
    """A test node: publishes images and camera info, collects faces and metrics."""

    def __init__(self, ros):
        self.node = ros.add(rclpy.create_node('probe', context=ros.context))
        self.faces, self.statuses = [], []
        self.pub_image = self.node.create_publisher(Image, '/laser/image_raw', qos.IMAGES)
        self.pub_info = self.node.create_publisher(CameraInfo, '/laser/camera_info',
                                                   qos.LATCHED)
        self.node.create_subscription(PoseArray, '/laser/faces', self.faces.append, qos.STREAM)
        self.node.create_subscription(
            DiagnosticArray, '/ilc/metrics',
            lambda m: self.statuses.extend((s.name, conv.status_level(s), s.message,
                                            conv.parse_values(s)) for s in m.status),
            qos.PER_TRIAL_READER)

    def image_statuses(self):
        return [s for s in self.statuses if s[0].endswith('/image')]


def _normal(R):
    return np.asarray(R)[:, 2]


def test_lockstep_run_equals_batch_and_the_bag_gives_the_same_accuracy(ros, tmp_path):
    """2 poses over DDS, recorded: the node's figures equal the batch run's exactly."""
    from ilc_ros.ros.recorder import TrialRecorderNode
    from ilc_ros.systems.tseng1991 import analysis
    recorder = ros.add(TrialRecorderNode(context=ros.context, parameter_overrides=params(
        bag_path=str(tmp_path / 'bag'), system='tseng1991')))
    scene = ros.add(Tseng1991SceneNode(context=ros.context, parameter_overrides=params(
        n_trials=2, min_subscribers=2, exit_when_done=True)))
    grid = ros.add(Tseng1991LaserGridNode(context=ros.context))
    probe = Probe(ros)
    assert ros.spin_until(lambda: scene.done and grid.n_reported == 2
                          and recorder.n_iterations == 2 and recorder.settings_recorded,
                          timeout=60)
    assert scene.n_complete == 2 and scene.n_aborted == 0
    ros.spin_for(0.2)
    recorder.close()
    reports = [s[3] for s in probe.statuses if s[0].endswith('/iteration')]
    batch = run_batch(SYSTEM.settings({'plant': {'n_trials': 2}}))
    assert [r['iteration'] for r in reports] == [b['iteration'] for b in batch] == [1, 2]
    for ros_fig, want in zip(reports, batch):
        common = (set(ros_fig) & set(want)) - {'iteration', 'start_ns'}
        assert {'refine_normal', 'object_centroid', 'vp_distance', 'n_faces'} <= common
        for key in common:
            assert ros_fig[key] == want[key], key       # the same float64 numbers
        assert ros_fig['frames'] == 2 and ros_fig['noise_sigma'] == [0.0, 4.0]
        assert all(0 < t < 10_000 for t in ros_fig['time_ms'])
    # The bag's analysis (laser/faces against laser/ground_truth) equals the batch's numbers.
    data = analysis.load(str(tmp_path / 'bag'))
    frames = []
    for pose, b in enumerate(batch, start=1):
        truths = truths_from_values(b)
        for k in range(b['frames']):
            frames.append({'pose': pose, 'frame': k, 'noise_sigma': b['noise_sigma'][k],
                           'truths': truths,
                           'found': {r: faces_of_figures(b, r, k) for r in b['routes']}})
    want = summarize_rows(*accuracy_rows(frames))
    got = data['summary']
    # laser/faces carries each normal as a quaternion: the matrix -> quaternion -> matrix round
    # trip (~1e-16) is magnified by the arccos of errors of a few hundredths of a degree.
    assert set(got) == set(want) == {0.0, 4.0}
    for sigma in want:
        for route, entry in want[sigma].items():
            for key, value in entry.items():
                assert got[sigma][route][key] == pytest.approx(value, rel=1e-6, nan_ok=True), \
                    (sigma, route, key)
    assert got[0.0]['refine']['found_share'] > 0.5
    assert got[0.0]['refine']['normal_deg_median'] < 0.5
    text = analysis.table(data)
    assert 'refine' in text and 'time per image' in text
    c = analysis.claims(data)
    assert c['published_vs_figures_max'] < 1e-12


def test_images_without_faces_get_an_empty_answer_and_an_error(ros):
    """bgr8, wrong size, no grid, a face of too few points, no camera info: empty + ERROR."""
    grid = ros.add(Tseng1991LaserGridNode(context=ros.context, parameter_overrides=params(
        min_points=40)))
    probe = Probe(ros)
    ros.spin_until(lambda: grid.count_publishers('/laser/image_raw') > 0, timeout=5)
    grey = np.full((CAM.height, CAM.width), 120, np.uint8)
    probe.pub_image.publish(conv.mono8_image_msg(10, FRAME, grey))      # before camera info
    ros.spin_for(0.2)
    assert grid.stats['images'] == 0                                     # held
    probe.pub_info.publish(conv.camera_info_msg(0, FRAME, CAM))
    assert ros.spin_until(lambda: len(probe.faces) == 1, timeout=5)      # measured: no grid
    n = np.array([0.2, -0.1, -1.0])
    n /= np.linalg.norm(n)
    tiny, truth, _ = draw_plane(CAM, square(n, (0.0, 0.0, 1.0), 0.03), PROJ.sheet_normals,
                                PROJ.sheet_offsets, PROJ.pitch)
    assert 4 <= len(truth) < 40
    bgr = conv.image_msg(20, FRAME, np.zeros((CAM.height, CAM.width, 3), np.uint8))
    small = conv.mono8_image_msg(30, FRAME, np.zeros((100, 120), np.uint8))
    short = conv.mono8_image_msg(50, FRAME, grey)
    short.data = bytes(short.data)[:-7]
    for msg in (bgr, small, conv.mono8_image_msg(40, FRAME, tiny), short):
        probe.pub_image.publish(msg)
    assert ros.spin_until(lambda: len(probe.faces) == 5 and len(probe.image_statuses()) == 5,
                          timeout=10)
    assert [conv.stamp_ns(f.header.stamp) for f in probe.faces] == [10, 20, 30, 40, 50]
    assert all(len(f.poses) == 0 and f.header.frame_id == FRAME for f in probe.faces)
    statuses = probe.image_statuses()
    assert all(s[1] == 2 for s in statuses)                              # ERROR
    reasons = [s[3]['reason'] for s in statuses]
    assert 'no grid line pixels' in reasons[0] or 'too few' in reasons[0]
    assert "encoding 'bgr8'" in reasons[1]
    assert '120x100 but the camera is 640x480' in reasons[2]
    assert '< min_points 40' in reasons[3]
    assert 'bytes for 480 rows' in reasons[4]
    assert grid.stats['failed'] == 5 and grid.stats['faces'] == 0


def test_independent_renderer_images_over_ros(ros):
    """Planes drawn by the simple renderer (clean; noise 4 and 1 px blur): faces within 0.3 deg."""
    grid = ros.add(Tseng1991LaserGridNode(context=ros.context, parameter_overrides=params(
        all_routes=False)))
    probe = Probe(ros)
    probe.pub_info.publish(conv.camera_info_msg(0, FRAME, CAM))
    ros.spin_until(lambda: grid.camera is not None, timeout=5)
    rng = np.random.default_rng(3)
    cases = []
    for i, (nv, centre, noise, blur) in enumerate((((0.25, -0.3, -1.0), (0.01, 0.0, 1.05), 0, .7),
                                                   ((-0.2, 0.35, -1.0), (0.0, 0.02, 0.95), 4, 1.),
                                                   ((0.1, 0.1, -1.0), (-0.02, 0.0, 1.2), 2, .7))):
        n = np.asarray(nv) / np.linalg.norm(nv)
        img, _, (n_true, h_true) = draw_plane(CAM, square(n, centre, 0.15), PROJ.sheet_normals,
                                              PROJ.sheet_offsets, PROJ.pitch, blur=blur,
                                              noise=noise, rng=rng)
        probe.pub_image.publish(conv.mono8_image_msg((i + 1) * 10**9, FRAME, img))
        cases.append((n_true, h_true))
    assert ros.spin_until(lambda: len(probe.faces) == 3, timeout=15)
    for msg, (n_true, h_true) in zip(probe.faces, cases):
        assert len(msg.poses) == 1
        _, R, p = parse_pose_array(msg)
        n = _normal(R[0])
        ang = math.degrees(math.acos(min(1.0, float(n @ n_true))))
        assert ang < 0.3, ang
        assert abs(n @ p[0] + h_true) / h_true < 0.005      # the centroid on the true plane
        assert n @ p[0] < 0                                  # the normal points to the camera
    assert all(s[1] == 0 for s in probe.image_statuses())


def test_junk_on_the_inputs_never_stops_a_run(ros):
    """Junk images, camera infos and references, then a real pose: measured and reported."""
    grid = ros.add(Tseng1991LaserGridNode(context=ros.context, parameter_overrides=params(
        all_routes=False)))
    probe = Probe(ros)
    pub_ref = probe.node.create_publisher(JointTrajectory, '/ilc/reference', qos.REFERENCE)
    probe.pub_info.publish(conv.camera_info_msg(0, FRAME, CAM))
    ros.spin_until(lambda: grid.camera is not None, timeout=5)
    bad_info = conv.camera_info_msg(0, FRAME, CAM)
    bad_info.k = [math.nan] * 9
    probe.pub_info.publish(bad_info)
    bad_d = conv.camera_info_msg(0, FRAME, CAM)
    bad_d.d = [0.1, math.inf]
    probe.pub_info.publish(bad_d)
    rng = np.random.default_rng(0)
    junk = []
    for i, enc in enumerate(('mono16', 'rgb8', 'mono8', 'mono8', '8UC1')):
        m = Image(encoding=enc, height=int(rng.integers(0, 5)), width=int(rng.integers(0, 5)),
                  step=int(rng.integers(0, 9)))
        m.data = bytes(rng.integers(0, 255, int(rng.integers(0, 40)), dtype=np.uint8))
        m.header.stamp = conv.to_time(10**6 + i)
        junk.append(m)
    noise = conv.mono8_image_msg(10**6 + 9, FRAME,
                                 rng.integers(0, 255, (CAM.height, CAM.width), dtype=np.uint8))
    for m in junk + [noise]:
        probe.pub_image.publish(m)
    one = JointTrajectory(joint_names=['noise_sigma'])
    pub_ref.publish(one)                                      # one point: malformed
    other = JointTrajectory(joint_names=['joint1'])
    pub_ref.publish(other)
    assert ros.spin_until(lambda: len(probe.faces) == len(junk) + 1, timeout=15)
    assert all(len(f.poses) == 0 for f in probe.faces)
    assert grid.stats['rejected_camera_info'] == 2 and grid.camera == CAM
    assert ros.spin_until(lambda: grid.stats['ignored_references'] == 2, timeout=5)
    # A real run afterwards: one pose, both frames measured, one report.
    scene = ros.add(Tseng1991SceneNode(context=ros.context, parameter_overrides=params(
        n_trials=1, exit_when_done=True)))
    assert ros.spin_until(lambda: scene.done, timeout=30)
    assert scene.n_complete == 1 and grid.n_reported == 1
    assert ros.spin_until(lambda: any(s[0].endswith('/iteration') for s in probe.statuses),
                          timeout=5)
    report = next(s[3] for s in probe.statuses if s[0].endswith('/iteration'))
    assert min(report['n_faces']) >= 1


def test_scene_aborts_on_bad_faces_and_ignores_stray_stamps(ros):
    """Faces with NaN or in another frame abort the pose; other stamps are ignored."""
    scene = ros.add(Tseng1991SceneNode(context=ros.context, parameter_overrides=params(
        n_trials=3, min_subscribers=0, command_timeout=5.0, max_consecutive_aborts=0)))
    probe = ros.add(rclpy.create_node('probe', context=ros.context))
    pub = probe.create_publisher(PoseArray, '/laser/faces', qos.STREAM)
    truths = []
    probe.create_subscription(PoseArray, '/laser/ground_truth', truths.append, qos.STREAM)
    assert ros.spin_until(lambda: scene.k == 0 and truths, timeout=10)
    assert truths[0].header.frame_id == FRAME and len(truths[0].poses) >= 1
    _, R, p = parse_pose_array(truths[0])
    assert all(_normal(R[i]) @ p[i] < 0 for i in range(len(p)))     # towards the camera
    pub.publish(pose_array_msg(scene.start_ns + 7, FRAME, [], []))     # off the grid
    ros.spin_for(0.2)
    assert scene.n_ignored == 1 and scene.k == 0
    bad = PoseArray()
    bad.header.stamp = conv.to_time(scene.start_ns)
    bad.header.frame_id = FRAME
    bad.poses = [Pose()]
    bad.poses[0].position.x = math.nan
    bad.poses[0].orientation.w = 1.0
    pub.publish(bad)
    assert ros.spin_until(lambda: scene.n_aborted == 1, timeout=5)
    assert 'NaN' in scene.last_abort_reason
    assert ros.spin_until(lambda: scene.k == 0, timeout=10)
    pub.publish(pose_array_msg(scene.start_ns, 'world', [], []))
    assert ros.spin_until(lambda: scene.n_aborted == 2, timeout=5)
    assert "frame_id 'world'" in scene.last_abort_reason
