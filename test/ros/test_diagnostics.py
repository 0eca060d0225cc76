"""Standard diagnostics on /diagnostics, and the viewer topics of a bag (/tf, robot_description).

One short kuc1991 run in process (plant, controller, recorder): what ``ros2 topic echo
/diagnostics`` shows, then the bag: its TF against MuJoCo's kinematics of the same URDF at the
recorded joint states, and the shipped Foxglove layout against the recorded topics.
"""

import json
from pathlib import Path
import re

from mujoco_reference import mujoco_link_poses
import numpy as np
from rclpy.parameter import Parameter

from ilc_ros import interface
from ilc_ros.bag import open_bag
from ilc_ros.core.models.bundled.puma import puma560_urdf
from ilc_ros.core.tf import compose, Transform
from ilc_ros.ros import conversions as conv
from ilc_ros.ros import diagnostics
from ilc_ros.ros.recorder import TrialRecorderNode, viewer_topics
from ilc_ros.systems import get as get_system
from ilc_ros.systems.kuc1991.nodes.controller import Kuc1991ControllerNode
from ilc_ros.systems.kuc1991.nodes.plant import Kuc1991PlantNode

ROOT = Path(__file__).resolve().parents[2]
LAYOUT = ROOT / 'config' / 'foxglove_layout.json'


def params(**values):
    """Parameter overrides."""
    return [Parameter(k, value=v) for k, v in values.items()]


def layout_topics(layout):
    """Every topic a Foxglove layout reads (message paths cut at their first field)."""
    found = set()

    def walk(node, key=None):
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, k)
        elif isinstance(node, list):
            for v in node:
                walk(v, key)
        elif isinstance(node, str) and key in ('value', 'topic', 'topicToRender') \
                and node.startswith('/'):
            found.add(re.split(r'[.\[{]', node, maxsplit=1)[0])
    walk(layout)
    return found


def test_the_layout_is_valid_and_reads_only_topics_the_arm_bags_record():
    """Valid JSON; every panel of the tree configured; 3D, plots, diagnostics; known topics."""
    layout = json.loads(LAYOUT.read_text(encoding='utf-8'))
    panels = set()

    def leaves(node):
        if isinstance(node, str):
            panels.add(node)
        else:
            assert node['direction'] in ('row', 'column')
            leaves(node['first'])
            leaves(node['second'])
    leaves(layout['layout'])
    assert panels == set(layout['configById'])
    kinds = {p.split('!')[0] for p in panels}
    assert {'3D', 'Plot', 'DiagnosticSummary'} <= kinds
    for name in ('kuc1991', 'arm'):
        system = get_system(name)
        recorded = {'/' + t.name.lstrip('/') for t in system.topics} | set(viewer_topics(system))
        assert layout_topics(layout) <= recorded, (name, layout_topics(layout) - recorded)
    assert set(viewer_topics(get_system('arm'))) == {'/diagnostics', '/tf', '/tf_static'}


def test_diagnostics_live_and_tf_in_the_bag(ros, tmp_path):
    """Per-trial statuses and heartbeats on /diagnostics; the bag's TF is MuJoCo's kinematics."""
    from diagnostic_msgs.msg import DiagnosticArray
    bag = str(tmp_path / 'bag')
    rec = ros.add(TrialRecorderNode(context=ros.context, parameter_overrides=params(
        bag_path=bag, system='kuc1991')))
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context))
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=params(
        t_f=0.5, n_trials=2, payload_first_trial=0, exit_when_done=True)))
    probe = ros.add(rclpy_node(ros, 'diag_probe'))
    seen = []
    probe.create_subscription(DiagnosticArray, '/diagnostics', seen.append, diagnostics.QOS)

    def statuses(kind):
        return [s for m in seen for s in m.status if s.name.endswith(f': {kind}')]

    assert ros.spin_until(lambda: plant.done and ctrl.stats['learned'] == 2, timeout=60)
    states = {'kuc1991_plant: state', 'kuc1991_controller: state', 'trial_recorder: state'}
    assert ros.spin_until(lambda: states <= {s.name for s in statuses('state')}, timeout=5)
    trials = {}
    for s in statuses(interface.TRIAL):
        assert s.name == 'kuc1991_plant: trial' and s.hardware_id == 'kuc1991'
        values = {kv.key: interface.decode_value(kv.value) for kv in s.values}
        trials[values['trial']] = (conv.status_level(s), s.message, values)
    assert sorted(trials) == [1, 2]
    assert all(level == diagnostics.OK and msg == 'complete' and v['samples'] == 101
               for level, msg, v in trials.values())
    iterations = {interface.decode_value(kv.value) for s in statuses(interface.ITERATION)
                  for kv in s.values if kv.key == 'iteration'}
    assert iterations == {1, 2}
    rms = [interface.decode_value(kv.value) for s in statuses(interface.ITERATION)
           for kv in s.values if kv.key == 'rms_e']
    assert all(len(r) == 3 and all(x > 0 for x in r) for r in rms)
    run = statuses(interface.RUN)
    assert run and run[0].message == 'done' and conv.status_level(run[0]) == diagnostics.OK
    rec.close()

    reader = open_bag(bag)
    assert set(viewer_topics(get_system('kuc1991'))) | {'/robot_description'} <= set(
        reader.topics)
    description = [m.data for *_, m in reader.messages('/robot_description')]
    assert description == [puma560_urdf()]
    recorded_status = [s for *_, m in reader.messages('/diagnostics') for s in m.status]
    assert {'kuc1991_plant: trial', 'kuc1991_controller: iteration'} <= {
        s.name for s in recorded_status}
    states = {}
    for *_, m in reader.messages('/joint_states'):
        states[m.header.stamp.sec * 10**9 + m.header.stamp.nanosec] = (m.name, m.position)
    static = [t for *_, m in reader.messages('/tf_static') for t in m.transforms]
    assert [(t.header.frame_id, t.child_frame_id) for t in static] == [('link3', 'wrist_centre')]

    def ours(t):
        r, p = t.transform.rotation, t.transform.translation
        return Transform(t.header.frame_id, t.child_frame_id, (p.x, p.y, p.z),
                         (r.x, r.y, r.z, r.w))

    tf = [(m.transforms[0].header.stamp, m.transforms) for *_, m in reader.messages('/tf')]
    stamps = [s.sec * 10**9 + s.nanosec for s, _ in tf]
    assert len(tf) >= 2 * 25 and all(s in states for s in stamps)
    gaps = np.diff(stamps)
    assert gaps.min() >= 20_000_000 and np.median(gaps) == 20_000_000
    moved = 0.0
    for stamp, (_, transforms) in list(zip(stamps, tf))[::7]:
        names, q = states[stamp]
        chain = [ours(t) for t in transforms] + [ours(t) for t in static]
        mj = mujoco_link_poses(puma560_urdf(), names, q)
        for link in ('link1', 'link2', 'link3', 'wrist_centre'):
            pose = compose(chain, 'base_link', link)
            assert np.abs(pose[:3, 3] - mj[link][:3, 3]).max() < 1e-9, (stamp, link)
            assert np.abs(pose[:3, :3] - mj[link][:3, :3]).max() < 1e-9, (stamp, link)
        moved = max(moved, float(np.linalg.norm(np.subtract(q, states[stamps[0]][1]))))
    assert moved > 0.05                            # the arm moves in the bag
    # The shipped layout reads topics this bag holds, and the error plot the right numbers.
    layout = json.loads(LAYOUT.read_text(encoding='utf-8'))
    assert layout_topics(layout) <= set(reader.topics)
    labels = [d.label for *_, m in reader.messages('/ilc/metrics_values') for d in m.layout.dim]
    paths = [p['value'] for p in layout['configById']['Plot!ilc_error']['paths']]
    index = [int(re.search(r'data\[(\d+)\]', p).group(1)) for p in paths]
    assert [labels[i] for i in index] == ['rms_e.1', 'rms_e.2', 'rms_e.3']
    x_path = layout['configById']['Plot!ilc_error']['xAxisPath']['value']
    assert labels[int(re.search(r'data\[(\d+)\]', x_path).group(1))] == 'iteration'
    # Our matplotlib preview of the bag (labelled as ours, not a Foxglove screenshot) draws.
    from ilc_ros.bag.preview import errors, render_preview, stick_figures
    figures = stick_figures(reader, n_frames=3)
    assert len(figures) == 3 and all(len(segments) == 4 for _, segments in figures)
    its, rms = errors(reader)
    assert list(its) == [1, 2] and rms.shape == (2, 3)
    out = tmp_path / 'preview.png'
    render_preview(bag, str(out))
    assert out.stat().st_size > 10_000


def rclpy_node(ros, name, namespace=None):
    """Return a plain node in the test graph."""
    import rclpy
    return rclpy.create_node(name, context=ros.context, namespace=namespace)


def test_a_namespaced_recorder_keeps_only_its_namespaces_diagnostics(ros, tmp_path):
    """Two robots share the absolute /diagnostics: the bag of r1 holds r1's statuses only."""
    bag = str(tmp_path / 'bag')
    rec = ros.add(TrialRecorderNode(context=ros.context, namespace='r1',
                                    parameter_overrides=params(bag_path=bag, system='kuc1991')))
    ours = ros.add(rclpy_node(ros, 'kuc1991_plant', namespace='r1'))
    theirs = ros.add(rclpy_node(ros, 'kuc1991_plant'))
    pubs = [diagnostics.Diagnostics(n, 'kuc1991', period=0) for n in (ours, theirs)]
    assert pubs[0].prefix == 'r1/kuc1991_plant' and pubs[1].prefix == 'kuc1991_plant'
    assert ros.spin_until(lambda: all(p.pub.get_subscription_count() for p in pubs), timeout=10)
    for k in range(3):
        for p in pubs:
            p.report(diagnostics.OK, interface.TRIAL, 'complete', {'trial': k + 1})
    assert ros.spin_until(lambda: rec.writer.message_counts.get('/diagnostics', 0) >= 3,
                          timeout=10)
    ros.spin_for(0.3)
    rec.close()
    names = [s.name for *_, m in open_bag(bag).messages('/diagnostics') for s in m.status]
    assert names.count('r1/kuc1991_plant: trial') == 3
    assert all(n.startswith('r1/') for n in names), names
