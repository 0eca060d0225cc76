"""ilc_ros.core.tf against MuJoCo and hand-derived kinematics; the TFMessage CDR."""

from mujoco_reference import mujoco_link_poses
import numpy as np
import pytest

from ilc_ros.bag.definitions import message_definition
from ilc_ros.bag.tf import tf_message_bytes, TF_TYPE
from ilc_ros.core.models.bundled.puma import puma560_urdf
from ilc_ros.core.models.robot import ROBOTS
from ilc_ros.core.tf import compose, Transform, TreePoses

RNG = np.random.default_rng(18)


@pytest.mark.parametrize('robot', ['puma560', 'puma560_6dof'])
def test_transforms_compose_to_mujocos_link_poses(robot):
    """Chained parent-child transforms equal MuJoCo's xpos/xquat of every link (1e-9 m, rad)."""
    urdf = ROBOTS[robot].text()
    tree = TreePoses(urdf)
    names = tree.joint_names
    for _ in range(5):
        q = RNG.uniform(-2.5, 2.5, len(names))
        transforms = tree.moving(names, q) + tree.static()
        mj = mujoco_link_poses(urdf, names, q)
        checked = 0
        for link, pose in mj.items():
            if link == tree.root:
                continue
            ours = compose(transforms, tree.root, link)
            assert np.abs(ours[:3, 3] - pose[:3, 3]).max() < 1e-9, link
            assert np.abs(ours[:3, :3] - pose[:3, :3]).max() < 1e-9, link
            checked += 1
        assert checked >= len(names) + 1          # every moving link and the fixed end frame


def test_planar_arm_against_hand_derived_kinematics():
    """planar3 (x-z plane, links 0.4, 0.3, 0.2 m): frame k at sum l_i (cos, 0, sin)(q_1..i)."""
    tree = TreePoses(ROBOTS['planar3'].text())
    q = np.array([0.3, -0.7, 1.1])
    world = tree.world(tree.joint_names, q)
    angles, lengths = np.cumsum(q), (0.4, 0.3, 0.2)
    point = np.zeros(3)
    turned = (angles[1], angles[2], angles[2])     # link2, link3 turn with their joint; tip fixed
    for link, angle, length, own in zip(('link2', 'link3', 'tip'), angles, lengths, turned):
        point = point + length * np.array([np.cos(angle), 0.0, np.sin(angle)])
        assert np.allclose(world[link][:3, 3], point, atol=1e-12), link
        # The link's x axis points along it, at the partial sum of the angles up to its joint.
        assert np.allclose(world[link][:3, 0], [np.cos(own), 0.0, np.sin(own)], atol=1e-12)


def test_untold_joints_stay_at_their_locked_default_and_mimic_follows():
    """A joint state naming only joint1 leaves joint2/3 at 0 (their default lock position)."""
    tree = TreePoses(puma560_urdf())
    partial = tree.world(['joint1'], [0.4])
    full = tree.world(['joint1', 'joint2', 'joint3'], [0.4, 0.0, 0.0])
    for link in partial:
        assert np.allclose(partial[link], full[link], atol=1e-15)


def test_tf_message_cdr_decodes_by_its_definition_text():
    """The CDR of a TFMessage decodes (mcap_ros2, by the built-in definition) to the same poses."""
    from ilc_ros.bag.codec import decode_message
    transforms = [Transform('base_link', 'link1', (0.1, -2.0, 3.5), (0.0, 0.0, 0.6, 0.8)),
                  Transform('link1', 'a_longer_child_name', (1e-3, 0.0, 7.0), (1.0, 0, 0, 0))]
    data = tf_message_bytes(12 * 10**9 + 345, transforms)
    msg = decode_message(TF_TYPE, data, message_definition(TF_TYPE))
    assert len(msg.transforms) == 2
    for got, want in zip(msg.transforms, transforms):
        assert (got.header.stamp.sec, got.header.stamp.nanosec) == (12, 345)
        assert (got.header.frame_id, got.child_frame_id) == (want.parent, want.child)
        t, r = got.transform.translation, got.transform.rotation
        assert (t.x, t.y, t.z) == want.translation and (r.x, r.y, r.z, r.w) == want.rotation
    assert 'MSG: geometry_msgs/TransformStamped' in message_definition(TF_TYPE)


@pytest.mark.parametrize('robot', ['puma560', 'puma560_6dof', 'planar3'])
def test_closed_form_transforms_equal_pinocchios(robot):
    """The per-sample closed form (origin, then the joint's motion) is Pinocchio's FK, to 1e-12."""
    tree = TreePoses(ROBOTS[robot].text())
    for _ in range(20):
        q = RNG.uniform(-3.0, 3.0, len(tree.joint_names))
        ours, theirs = tree.moving(tree.joint_names, q), tree.pinocchio_moving(tree.joint_names, q)
        assert [(t.parent, t.child) for t in ours] == [(t.parent, t.child) for t in theirs]
        for a, b in zip(ours, theirs):
            assert np.allclose(a.translation, b.translation, atol=1e-12)
            sign = 1.0 if np.dot(a.rotation, b.rotation) >= 0 else -1.0   # q and -q: one turn
            assert np.allclose(a.rotation, sign * np.asarray(b.rotation), atol=1e-12)
