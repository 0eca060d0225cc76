"""Tests of ilc_ros.core.models.robot and .urdf: URDF input, the reduced arm, the bundled arms.

Independent references: a hand derivation of the planar arm, a hand computation of the UR5's
gravity torques, ``build_model`` of kuc1991 for the exported PUMA 560, ``pin.buildReducedModel``
for the reduction, and a small numpy model (forward kinematics from the URDF text, energies,
complex-step derivatives) for the mass matrix and gravity torques of every arm.
"""

import math
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from ilc_ros.core.errors import IlcConfigError, RobotModelError
from ilc_ros.core.models import robot as robot_mod
from ilc_ros.core.models.bundled import puma
from ilc_ros.core.models.puma560 import build_model, PUMA560_KUC
from ilc_ros.core.models.robot import bundled_robots, load_arm, robot_available
from ilc_ros.core.models.urdf import (inertial_from_pinocchio, matrix_rpy, origin_from_placement,
                                      parse_urdf, rpy_matrix, write_urdf)

BUILT_IN = ('puma560', 'puma560_6dof', 'planar3')
EXTRAS = ('ur3', 'ur5', 'ur10', 'panda', 'kinova', 'z1', 'so100', 'so101', 'xarm7')
HAVE_EXTRA, EXTRA_REASON = robot_available('ur5')
needs_extra = pytest.mark.skipif(not HAVE_EXTRA, reason=EXTRA_REASON)


def available(names):
    """Return pytest params of ``names``, each skipped with the reason when it cannot load."""
    out = []
    for name in names:
        ok, reason = robot_available(name)
        out.append(pytest.param(name, marks=pytest.mark.skipif(not ok, reason=reason or 'n/a')))
    return out


ALL = available(BUILT_IN + EXTRAS)

# A URDF this package has never seen: a rail (prismatic) carrying a 3-joint arm, a camera welded
# to the upper arm (a side branch with mass), a non-unit elbow axis, a continuous wrist, offsets
# and rotations everywhere, off-diagonal inertias, and the joints listed out of chain order.
LAB_ARM = """<?xml version="1.0"?>
<robot name="lab_arm" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <material name="grey"><color rgba="0.5 0.5 0.5 1"/></material>
  <link name="world"/>
  <link name="rail">
    <inertial><mass value="5.0"/><inertia ixx="0.1" iyy="0.2" izz="0.2" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual><geometry><mesh filename="package://lab_arm/meshes/rail.dae"/></geometry></visual>
  </link>
  <link name="carriage">
    <inertial><origin xyz="0.01 -0.02 0.05" rpy="0 0 0"/><mass value="3.0"/>
      <inertia ixx="0.02" iyy="0.03" izz="0.025" ixy="0.001" ixz="-0.002" iyz="0.0015"/>
    </inertial>
    <collision><geometry><mesh filename="package://lab_arm/meshes/carriage.stl"/></geometry>
    </collision>
  </link>
  <link name="upper">
    <inertial><origin xyz="0.15 0.01 0" rpy="0.1 0.2 0.3"/><mass value="2.0"/>
      <inertia ixx="0.004" iyy="0.02" izz="0.021" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="camera">
    <inertial><origin xyz="0.02 0 0.01"/><mass value="0.4"/>
      <inertia ixx="2e-4" iyy="3e-4" izz="3e-4" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="fore">
    <inertial><origin xyz="0.12 0 0.01" rpy="0 0.3 0"/><mass value="1.2"/>
      <inertia ixx="0.002" iyy="0.008" izz="0.009" ixy="0.0002" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="hand">
    <inertial><origin xyz="0.03 0.01 0"/><mass value="0.5"/>
      <inertia ixx="5e-4" iyy="6e-4" izz="7e-4" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="elbow" type="revolute">
    <origin xyz="0.3 0 0" rpy="0 0 0.2"/>
    <parent link="upper"/><child link="fore"/>
    <axis xyz="0 1 1"/>
    <limit lower="-2.5" upper="2.5" effort="40" velocity="3"/>
  </joint>
  <joint name="world_rail" type="fixed">
    <origin xyz="0 0 0.8" rpy="0 0 0.5"/>
    <parent link="world"/><child link="rail"/>
  </joint>
  <joint name="slide" type="prismatic">
    <parent link="rail"/><child link="carriage"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" effort="200" velocity="1"/>
    <dynamics damping="5" friction="2"/>
  </joint>
  <joint name="shoulder" type="revolute">
    <origin xyz="0 0 0.1" rpy="1.5707963267948966 0 0"/>
    <parent link="carriage"/><child link="upper"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="80" velocity="2"/>
    <dynamics damping="0.5"/>
  </joint>
  <joint name="camera_mount" type="fixed">
    <origin xyz="0.1 0.05 0" rpy="0 0.4 0"/>
    <parent link="upper"/><child link="camera"/>
  </joint>
  <joint name="wrist" type="continuous">
    <origin xyz="0.25 0 0" rpy="0.3 -0.2 0.1"/>
    <parent link="fore"/><child link="hand"/>
    <axis xyz="1 0 0"/>
    <limit effort="10" velocity="5"/>
  </joint>
  <transmission name="t"><type>transmission_interface/SimpleTransmission</type></transmission>
</robot>
"""


def lab_arm(**kwargs):
    """Load the never-seen arm from text."""
    return load_arm(urdf=LAB_ARM, **kwargs)


def robot_file(name):
    """Return the original URDF text of a bundled robot."""
    entry = robot_mod.ROBOTS[name]
    if entry.extra_file is None:
        return entry.text()
    return (robot_mod.example_robot_data_dir() / entry.extra_file).read_text()


def random_q(arm, rng):
    """Draw a configuration inside the limits ([-pi, pi] where there are none)."""
    lo = np.where(np.isfinite(arm.lower), arm.lower, -np.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, np.pi)
    return rng.uniform(lo, hi)


def sym(mass):
    """Return the full symmetric matrix from Pinocchio's upper triangle."""
    return np.triu(mass) + np.triu(mass, 1).T


# ------------------------------------------------------------------------ an independent model

def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=complex)


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=complex)


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=complex)


def _rot(axis, angle):
    """Rodrigues' formula (complex angles allowed)."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


class NumpyArm:
    """Forward kinematics, gravity torques and mass matrix from URDF text, with numpy only.

    Reads the reduced text (fixed, revolute and prismatic joints) with plain ElementTree, walks
    the tree from the root, and differentiates energies by complex steps (exact to rounding).
    """

    def __init__(self, text, joint_names, g=9.81):
        root = ET.fromstring(text)
        self.g = g
        self.names = list(joint_names)
        self.links = {}
        for link in root.findall('link'):
            inertial = link.find('inertial')
            if inertial is None:
                continue
            origin = inertial.find('origin')
            xyz = np.array([float(v) for v in origin.get('xyz').split()])
            rpy = [float(v) for v in origin.get('rpy').split()]
            rot = (_rz(rpy[2]) @ _ry(rpy[1]) @ _rx(rpy[0])).real
            t = {k: float(v) for k, v in inertial.find('inertia').attrib.items()}
            tensor = np.array([[t['ixx'], t['ixy'], t['ixz']], [t['ixy'], t['iyy'], t['iyz']],
                               [t['ixz'], t['iyz'], t['izz']]])
            self.links[link.get('name')] = (float(inertial.find('mass').get('value')), xyz,
                                            rot @ tensor @ rot.T)
        self.children = {}
        childs = set()
        for joint in root.findall('joint'):
            origin = joint.find('origin')
            xyz = np.array([float(v) for v in origin.get('xyz').split()])
            rpy = [float(v) for v in origin.get('rpy').split()]
            axis = joint.find('axis')
            axis = None if axis is None else np.array([float(v) for v in
                                                       axis.get('xyz').split()])
            entry = (joint.get('name'), joint.get('type'), xyz, _rz(rpy[2]) @ _ry(rpy[1])
                     @ _rx(rpy[0]), None if axis is None else axis / np.linalg.norm(axis),
                     joint.find('child').get('link'))
            self.children.setdefault(joint.find('parent').get('link'), []).append(entry)
            childs.add(entry[-1])
        self.root = next(link.get('name') for link in root.findall('link')
                         if link.get('name') not in childs)

    def poses(self, q):
        """``{link: (R, p)}`` in the root frame (complex when q is)."""
        out = {self.root: (np.eye(3, dtype=complex), np.zeros(3, dtype=complex))}
        stack = [self.root]
        while stack:
            parent = stack.pop()
            r0, p0 = out[parent]
            for name, kind, xyz, rot, axis, child in self.children.get(parent, ()):
                r, p = r0 @ rot, p0 + r0 @ xyz
                if kind == 'revolute':
                    r = r @ _rot(axis, q[self.names.index(name)])
                elif kind == 'prismatic':
                    p = p + r @ (axis * q[self.names.index(name)])
                out[child] = (r, p)
                stack.append(child)
        return out

    def potential(self, q):
        """Gravity potential energy (J), gravity -g along the root z."""
        poses = self.poses(q)
        return sum(m * self.g * (poses[k][1] + poses[k][0] @ c)[2]
                   for k, (m, c, _) in self.links.items())

    def gravity(self, q, h=1e-30):
        """``dV/dq`` by complex steps: the torques that hold the arm still."""
        q = np.asarray(q, complex)
        return np.array([(self.potential(q + 1j * h * e)).imag / h for e in np.eye(len(q))])

    def mass_matrix(self, q, h=1e-30):
        """``sum m Jv^T Jv + Jw^T I Jw`` over links, Jacobians by complex steps."""
        q = np.asarray(q, complex)
        n = len(q)
        base = self.poses(q.real)
        steps = [self.poses(q + 1j * h * e) for e in np.eye(n)]
        mass = np.zeros((n, n))
        for link, (m, c, inertia) in self.links.items():
            r, p = (x.real for x in base[link])
            jv = np.array([(s[link][1] + s[link][0] @ c).imag / h for s in steps]).T
            jw = np.zeros((3, n))
            for j, s in enumerate(steps):
                w = (s[link][0].imag / h) @ r.T
                jw[:, j] = (w[2, 1], w[0, 2], w[1, 0])
            mass += m * jv.T @ jv + jw.T @ (r @ inertia @ r.T) @ jw
        return mass


# ----------------------------------------------------------------------------- the URDF writer

def test_rpy_round_trip_including_the_gimbal_lock():
    """``matrix_rpy`` inverts ``rpy_matrix`` to rounding, at and near pitch +-pi/2 too."""
    rng = np.random.default_rng(3)
    worst = 0.0
    rotations = [pin.exp3(rng.normal(size=3)) for _ in range(200)]
    for pitch in (np.pi / 2, -np.pi / 2, np.pi / 2 - 1e-9, np.pi / 2 + 1e-5, 1.57079632679,
                  np.pi / 2 - 1e-13):
        for _ in range(20):
            rotations.append(rpy_matrix((rng.uniform(-3, 3), pitch, rng.uniform(-3, 3))))
    for rot in rotations:
        worst = max(worst, np.abs(rpy_matrix(matrix_rpy(rot)) - rot).max())
    assert worst < 2e-15


def test_origin_and_inertial_export_round_trip():
    """An SE3 and a spatial inertia written as URDF blocks read back equal."""
    rng = np.random.default_rng(4)
    for _ in range(50):
        placement = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3))
        xyz, rpy = origin_from_placement(placement)
        back = pin.SE3(rpy_matrix(rpy), np.array(xyz))
        assert np.abs(back.homogeneous - placement.homogeneous).max() < 2e-15
        a = rng.normal(size=(3, 3))
        inertia = pin.Inertia(rng.uniform(0.1, 5), rng.normal(size=3), a @ a.T + np.eye(3))
        back = inertial_from_pinocchio(inertia).pinocchio()
        assert np.abs(back.matrix() - inertia.matrix()).max() < 1e-14


def test_write_parse_write_is_a_fixed_point():
    """Parsing what the writer wrote and writing it again gives the same text, bit for bit."""
    for text in (LAB_ARM, puma.puma560_6dof_urdf(), lab_arm().urdf):
        once = write_urdf(parse_urdf(text))
        assert write_urdf(parse_urdf(once)) == once


@pytest.mark.parametrize('name', ALL)
def test_reloading_the_reduced_urdf_gives_the_same_arm(name):
    """``load_arm(urdf=arm.urdf)`` is the same model (the reduced text is self-contained)."""
    arm = load_arm(robot=name)
    again = load_arm(urdf=arm.urdf, armature=arm.armature)
    assert again.joint_names == arm.joint_names
    rng = np.random.default_rng(5)
    d1, d2 = arm.model.createData(), again.model.createData()
    for _ in range(3):
        q = random_q(arm, rng)
        np.testing.assert_array_equal(pin.crba(arm.model, d1, q), pin.crba(again.model, d2, q))
    for field in ('lower', 'upper', 'velocity_limits', 'effort_limits', 'damping', 'friction'):
        np.testing.assert_array_equal(getattr(again, field), getattr(arm, field))
    if not arm.locked:                  # with nothing locked even the digest is the same
        assert again.urdf == arm.urdf and again.digest == arm.digest


# ----------------------------------------------------------------------------- PUMA 560

def test_puma560_urdf_equals_build_model():
    """The exported kuc1991 arm: mass matrix, RNEA, ABA as build_model(0.0) to ~1e-14."""
    arm = load_arm(robot='puma560')
    ref = build_model(0.0)
    assert arm.joint_names == ('joint1', 'joint2', 'joint3') and arm.locked == {}
    np.testing.assert_array_equal(arm.effort_limits, [97.6, 186.4, 89.4])
    np.testing.assert_array_equal(arm.armature, [1.14, 4.71, 0.827])
    np.testing.assert_array_equal(arm.model.armature, ref.armature)
    assert np.all(np.isinf(arm.lower)) and np.all(np.isinf(arm.velocity_limits))
    d, rd = arm.model.createData(), ref.createData()
    rng = np.random.default_rng(6)
    worst = np.zeros(4)
    for _ in range(100):
        q, v = rng.uniform(-np.pi, np.pi, 3), rng.normal(0, 3, 3)
        acc, tau = rng.normal(0, 5, 3), rng.normal(0, 50, 3)
        worst = np.maximum(worst, [
            np.abs(sym(pin.crba(arm.model, d, q)) - sym(pin.crba(ref, rd, q))).max(),
            np.abs(pin.rnea(arm.model, d, q, v, acc) - pin.rnea(ref, rd, q, v, acc)).max(),
            np.abs(pin.aba(arm.model, d, q, v, tau) - pin.aba(ref, rd, q, v, tau)).max(),
            0.0])
        pin.framesForwardKinematics(arm.model, d, q)
        pin.framesForwardKinematics(ref, rd, q)
        wc = d.oMf[arm.model.getFrameId('wrist_centre', pin.FrameType.BODY)]
        wc_ref = rd.oMf[ref.getFrameId('wrist_centre')]
        worst[3] = max(worst[3], np.abs(wc.homogeneous - wc_ref.homogeneous).max())
    # Mass matrix (kg m^2, ~10), torques (N m, ~300), accelerations (rad/s^2, ~100), frame (m).
    assert worst[0] < 1e-13 and worst[1] < 1e-12 and worst[2] < 1e-12 and worst[3] < 1e-14, worst
    assert arm.payload_frame == 'wrist_centre'


def test_puma560_rewrites_are_physical_and_change_no_torque():
    """Link 1 gets mass, links 2-3 a regrouped tensor: all satisfy the triangle inequality."""
    for inertial in puma.urdf_links(tuple(PUMA560_KUC.links) + puma.WRIST_LINKS):
        eig = np.linalg.eigvalsh(inertial.matrix())
        assert inertial.mass > 0 and eig[0] > 0 and eig[0] + eig[1] >= eig[2]
    # The published link-3 tensor breaks it: the reason for the regrouping.
    ixx, iyy, izz = PUMA560_KUC.links[2].inertia_diag
    assert ixx + iyy < izz


def _puma6_by_hand():
    """Build the 6-joint PUMA with the Pinocchio API from the published numbers (no rewrite)."""
    model = pin.Model()
    parent = 0
    links = tuple(PUMA560_KUC.links) + puma.WRIST_LINKS
    for i, (row, link) in enumerate(zip(puma.TABLE_I_6, links)):
        parent = model.addJoint(parent, pin.JointModelRZ(), puma.mdh_placement(row), f'j{i}')
        inertia = pin.Inertia(link.mass, np.array(link.com), np.diag(link.inertia_diag))
        model.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
    return model


def test_puma560_6dof_dynamics_and_kinematics():
    """Six joints: the published model's dynamics, the jiang2002 carrier's Table I and limits."""
    from ilc_ros.systems.jiang2002.core import carrier
    for mine, theirs in zip(puma.TABLE_I_6, carrier.TABLE_I):
        assert (mine.alpha, mine.a, mine.d) == (theirs.alpha, theirs.a, theirs.d)
    np.testing.assert_array_equal(puma.JOINT_LIMITS_6, carrier.JOINT_LIMITS)
    arm = load_arm(robot='puma560_6dof')
    np.testing.assert_array_equal(arm.lower, carrier.JOINT_LIMITS[:, 0])
    np.testing.assert_array_equal(arm.upper, carrier.JOINT_LIMITS[:, 1])
    np.testing.assert_array_equal(arm.effort_limits, [97.6, 186.4, 89.4, 24.2, 20.1, 21.3])
    np.testing.assert_allclose(arm.armature[3:], [0.2024, 0.1811, 0.2058], atol=1e-4)
    ref, kin = _puma6_by_hand(), carrier.build_kinematic_model()
    d, rd, kd = arm.model.createData(), ref.createData(), kin.createData()
    rng = np.random.default_rng(7)
    for _ in range(30):
        q, v, acc = random_q(arm, rng), rng.normal(0, 2, 6), rng.normal(0, 5, 6)
        np.testing.assert_allclose(sym(pin.crba(arm.model, d, q)) - np.diag(arm.armature),
                                   sym(pin.crba(ref, rd, q)), rtol=0, atol=1e-13)
        np.testing.assert_allclose(pin.rnea(arm.model, d, q, v, acc) - arm.armature * acc,
                                   pin.rnea(ref, rd, q, v, acc), rtol=0, atol=1e-12)
        pin.framesForwardKinematics(arm.model, d, q)
        pin.framesForwardKinematics(kin, kd, q)
        np.testing.assert_allclose(
            d.oMf[arm.model.getFrameId('tool', pin.FrameType.BODY)].homogeneous,
            kd.oMf[kin.getFrameId('tool')].homogeneous, rtol=0, atol=1e-15)


# ----------------------------------------------------------------------------- planar3 by hand

def planar3_closed_form(q):
    """Mass matrix and gravity torques of planar3, derived by hand from its parameters.

    Link i: length l_i, centre of mass at c_i along it, mass m_i, inertia I_i about the centre
    of mass and the joint axis; absolute angles th1 = q1, th2 = q1 + q2, th3 = q1 + q2 + q3 from
    the horizontal. With the centre-of-mass velocities written out, the kinetic energy gives
    ``M = sum_i m_i J_i^T J_i + I_i w_i w_i^T`` where ``w_1 = (1, 0, 0)``, ``w_2 = (1, 1, 0)``,
    ``w_3 = (1, 1, 1)``; the heights ``z = sum l sin th`` give ``G = dV/dq``.
    """
    l1, l2 = 0.4, 0.3
    c = (0.2, 0.15, 0.1)
    m = (2.0, 1.5, 0.5)
    inertia = (0.03, 0.012, 0.002)
    g = 9.81
    th = np.cumsum(q)
    s, co = np.sin(th), np.cos(th)
    # Jacobians of the centres of mass (x, z) in the plane, columns dq1..dq3.
    j1 = np.array([[-c[0] * s[0], 0, 0], [c[0] * co[0], 0, 0]])
    j2 = np.array([[-l1 * s[0] - c[1] * s[1], -c[1] * s[1], 0],
                   [l1 * co[0] + c[1] * co[1], c[1] * co[1], 0]])
    j3 = np.array([[-l1 * s[0] - l2 * s[1] - c[2] * s[2], -l2 * s[1] - c[2] * s[2],
                    -c[2] * s[2]],
                   [l1 * co[0] + l2 * co[1] + c[2] * co[2], l2 * co[1] + c[2] * co[2],
                    c[2] * co[2]]])
    w = (np.array([1.0, 0, 0]), np.array([1.0, 1, 0]), np.array([1.0, 1, 1]))
    mass = sum(mi * ji.T @ ji + ii * np.outer(wi, wi)
               for mi, ji, ii, wi in zip(m, (j1, j2, j3), inertia, w))
    gravity = g * np.array([
        m[0] * c[0] * co[0] + m[1] * (l1 * co[0] + c[1] * co[1])
        + m[2] * (l1 * co[0] + l2 * co[1] + c[2] * co[2]),
        m[1] * c[1] * co[1] + m[2] * (l2 * co[1] + c[2] * co[2]),
        m[2] * c[2] * co[2]])
    return mass, gravity


def test_planar3_against_the_hand_derivation():
    """Mass matrix, gravity and Coriolis (Christoffel symbols of the hand M) to rounding."""
    arm = load_arm(robot='planar3')
    np.testing.assert_array_equal(arm.damping, [0.1, 0.05, 0.02])
    np.testing.assert_array_equal(arm.effort_limits, [30.0, 15.0, 5.0])
    model, data = arm.model, arm.model.createData()
    rng = np.random.default_rng(8)
    worst = np.zeros(3)
    for _ in range(50):
        q, v = random_q(arm, rng), rng.normal(0, 2, 3)
        mass, gravity = planar3_closed_form(q)
        worst[0] = max(worst[0], np.abs(sym(pin.crba(model, data, q)) - mass).max())
        worst[1] = max(worst[1], np.abs(pin.computeGeneralizedGravity(model, data, q)
                                        - gravity).max())
        # c_i = sum_jk (dM_ij/dq_k - 0.5 dM_jk/dq_i) v_j v_k, dM by complex steps of the hand M.
        h = 1e-30
        dm = [planar3_closed_form(q + 1j * h * e)[0].imag / h for e in np.eye(3)]
        coriolis = np.array([sum((dm[k][i, j] - 0.5 * dm[i][j, k]) * v[j] * v[k]
                                 for j in range(3) for k in range(3)) for i in range(3)])
        worst[2] = max(worst[2], np.abs(pin.rnea(model, data, q, v, np.zeros(3))
                                        - gravity - coriolis).max())
    assert np.all(worst < 1e-14), worst


# -------------------------------------------------------------------- every arm, independently

@pytest.mark.parametrize('name', ALL + [pytest.param('lab_arm')])
def test_mass_matrix_and_gravity_against_numpy_model(name):
    """Pinocchio on the reduced URDF against the numpy model of the same text."""
    arm = lab_arm() if name == 'lab_arm' else load_arm(robot=name)
    ref = NumpyArm(arm.urdf, arm.joint_names)
    data = arm.model.createData()
    rng = np.random.default_rng(9)
    for _ in range(3):
        q = random_q(arm, rng)
        mass = sym(pin.crba(arm.model, data, q)) - np.diag(arm.armature)
        scale = max(1.0, np.abs(mass).max())
        np.testing.assert_allclose(mass, ref.mass_matrix(q), rtol=0, atol=1e-13 * scale)
        gravity = pin.computeGeneralizedGravity(arm.model, data, q)
        scale = max(1.0, np.abs(gravity).max())
        np.testing.assert_allclose(gravity, ref.gravity(q), rtol=0, atol=1e-13 * scale)


@needs_extra
def test_ur5_gravity_torques_by_hand():
    """UR5 stretched out (q = 0): shoulder-lift and elbow hold the links' moments, others 0.

    At q = 0 the upper arm and forearm point along +x (shoulder_lift's origin turns z onto x),
    joint axes 2 and 3 along y: G_i = -g sum_k m_k (x_k - x_i) over the links below joint i,
    with centres of mass x = 0.28 (upper arm, 8.393 kg), 0.425 + 0.25 (forearm, 2.275 kg) and
    0.425 + 0.39225 (the three wrist links, 1.219 + 1.219 + 0.1879 kg, centred on that axis).
    Joints 1 and 5 turn about the vertical, joints 4 and 6 carry masses centred on their axes.
    """
    arm = load_arm(robot='ur5')
    g, wrist = 9.81, 1.219 + 1.219 + 0.1879
    x_wrist = 0.425 + 0.39225
    g2 = -g * (8.393 * 0.28 + 2.275 * (0.425 + 0.25) + wrist * x_wrist)
    g3 = -g * (2.275 * 0.25 + wrist * (x_wrist - 0.425))
    gravity = pin.computeGeneralizedGravity(arm.model, arm.model.createData(), np.zeros(6))
    # The URDF's pi/2 is 1.57079632679 (5e-12 short): a 1e-10 N m effect.
    np.testing.assert_allclose(gravity, [0.0, g2, g3, 0.0, 0.0, 0.0], rtol=0, atol=1e-9)
    assert g2 == pytest.approx(-59.17, abs=0.01)


# ----------------------------------------------------------------------------- the reduction

def _full_configuration(full, values):
    """Return a full-model configuration from ``{joint: angle or offset}`` ((cos, sin) pairs)."""
    q = pin.neutral(full)
    for jid in range(1, full.njoints):
        joint, x = full.joints[jid], values[full.names[jid]]
        if joint.nq == 2:
            q[joint.idx_q:joint.idx_q + 2] = np.cos(x), np.sin(x)
        else:
            q[joint.idx_q] = x
    return q


REDUCTIONS = [
    ('lab_arm', None, None),
    ('lab_arm', ('slide', 'elbow'), {'shoulder': 0.7, 'wrist': -1.2}),
    ('lab_arm', ('shoulder', 'wrist'), {'slide': -0.3, 'elbow': 2.0}),
    ('panda', None, None),
    ('panda', tuple(f'panda_joint{i}' for i in (1, 2, 4, 6)),
     {'panda_joint3': 0.4, 'panda_joint5': -1.1, 'panda_joint7': 0.3,
      'panda_finger_joint1': 0.03}),
    # shoulder_lift's origin pitch is 1.57079632679: locked at 0 the gimbal lock is 5e-12 away.
    ('ur5', ('shoulder_pan_joint', 'elbow_joint', 'wrist_1_joint'),
     {'shoulder_lift_joint': 0.0, 'wrist_2_joint': 0.8, 'wrist_3_joint': -2.0}),
    ('kinova', None, None),
    ('kinova', tuple(f'j2s6s200_joint_{i}' for i in (2, 3, 4, 5)),
     {'j2s6s200_joint_1': 2.5, 'j2s6s200_joint_6': -0.4}),
    ('z1', None, None), ('so101', None, None), ('xarm7', None, None),
]
REDUCTIONS = [pytest.param(*case, marks=pytest.mark.skipif(
    case[0] != 'lab_arm' and not robot_available(case[0])[0],
    reason=robot_available(case[0])[1] or 'n/a')) for case in REDUCTIONS]


@pytest.mark.parametrize('name, joints, locked', REDUCTIONS)
def test_reduced_model_equals_pinocchio_build_reduced_model(name, joints, locked):
    """The reduced URDF's model is ``buildReducedModel`` of the full one: M, RNEA, frames."""
    text = LAB_ARM if name == 'lab_arm' else robot_file(name)
    if name == 'lab_arm':
        arm = load_arm(urdf=text, joints=joints, locked_positions=locked)
    else:
        arm = load_arm(robot=name, joints=joints, locked_positions=locked)
    full = pin.buildModelFromXML(text)
    values = dict(arm.locked)
    locked_ids = [full.getJointId(n) for n in arm.locked]
    rng = np.random.default_rng(10)
    model, data = arm.model, arm.model.createData()
    model.armature = np.zeros(arm.n)
    for trial in range(4):
        q, v, acc = random_q(arm, rng), rng.normal(0, 1, arm.n), rng.normal(0, 3, arm.n)
        values.update(zip(arm.joint_names, q))
        ref = pin.buildReducedModel(full, locked_ids, _full_configuration(full, values))
        assert tuple(ref.names[1:]) == arm.joint_names
        rd = ref.createData()
        qr = _full_configuration(ref, dict(zip(arm.joint_names, q)))
        mass = sym(pin.crba(model, data, q))
        np.testing.assert_allclose(mass, sym(pin.crba(ref, rd, qr)), rtol=0,
                                   atol=1e-13 * max(1.0, np.abs(mass).max()))
        tau = pin.rnea(model, data, q, v, acc)
        np.testing.assert_allclose(tau, pin.rnea(ref, rd, qr, v, acc), rtol=0,
                                   atol=1e-13 * max(1.0, np.abs(tau).max()))
        pin.framesForwardKinematics(model, data, q)
        pin.framesForwardKinematics(ref, rd, qr)
        mine = {(f.name, f.type): i for i, f in enumerate(model.frames) if f.name != 'universe'}
        theirs = {(f.name, f.type): i for i, f in enumerate(ref.frames) if f.name != 'universe'}
        bodies = {k for k in theirs if k[1] == pin.FrameType.BODY}
        assert bodies <= set(mine)          # every link is a frame of both
        for key in set(mine) & set(theirs):
            np.testing.assert_allclose(data.oMf[mine[key]].homogeneous,
                                       rd.oMf[theirs[key]].homogeneous, rtol=0, atol=1e-13)


def test_lab_arm_as_a_new_user_loads_it():
    """Chain order, limits, damping and friction of a URDF this package has never seen."""
    arm = lab_arm()
    assert arm.name == 'lab_arm' and arm.source == 'URDF text'
    assert arm.joint_names == ('slide', 'shoulder', 'elbow', 'wrist')      # not file order
    assert arm.joint_types == ('prismatic', 'revolute', 'revolute', 'revolute')
    assert arm.continuous == (False, False, False, True)
    np.testing.assert_array_equal(arm.lower, [-0.5, -2.0, -2.5, -np.inf])
    np.testing.assert_array_equal(arm.upper, [0.5, 2.0, 2.5, np.inf])
    np.testing.assert_array_equal(arm.velocity_limits, [1.0, 2.0, 3.0, 5.0])
    np.testing.assert_array_equal(arm.effort_limits, [200.0, 80.0, 40.0, 10.0])
    np.testing.assert_array_equal(arm.damping, [5.0, 0.5, 0.0, 0.0])
    np.testing.assert_array_equal(arm.friction, [2.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(arm.armature, np.zeros(4))
    assert arm.model.nq == 4 and arm.payload_frame == 'hand'
    assert 'package://' not in arm.urdf and '<visual' not in arm.urdf
    assert '<transmission' not in arm.urdf and 'type="continuous"' not in arm.urdf
    with pytest.raises(ValueError):
        arm.lower[0] = 1.0                  # read-only arrays


def test_locking_and_mimic():
    """Locked joints become fixed at their positions; a mimic joint follows its locked leader."""
    arm = lab_arm(joints=['elbow', 'slide'], locked_positions={'shoulder': 0.5})
    assert arm.joint_names == ('slide', 'elbow')
    assert arm.locked == {'shoulder': 0.5, 'wrist': 0.0}
    reduced = parse_urdf(arm.urdf)
    assert reduced.joint['shoulder'].kind == 'fixed' and reduced.joint['wrist'].kind == 'fixed'
    text = LAB_ARM.replace('<limit effort="10" velocity="5"/>',
                           '<limit effort="10" velocity="5"/><mimic joint="shoulder" '
                           'multiplier="-2" offset="0.1"/>')
    arm = load_arm(urdf=text, joints=['slide', 'elbow'], locked_positions={'shoulder': 0.5})
    assert arm.locked == {'shoulder': 0.5, 'wrist': -0.9}
    assert '<mimic' not in arm.urdf
    with pytest.raises(RobotModelError, match="'wrist' mimics the controlled joint 'shoulder'"):
        load_arm(urdf=text)
    with pytest.raises(RobotModelError, match="'wrist' mimics 'shoulder'.*cannot be controlled"):
        load_arm(urdf=text, joints=['slide', 'wrist'], locked_positions={'shoulder': 0.5})
    with pytest.raises(RobotModelError, match='so sits at -0.9'):
        load_arm(urdf=text, joints=['slide', 'elbow'],
                 locked_positions={'shoulder': 0.5, 'wrist': 0.0})


@needs_extra
def test_panda_fingers_locked_by_mimic():
    """The bundled Panda locks finger 1 and, through its <mimic>, finger 2 at the same place."""
    arm = load_arm(robot='panda')
    assert arm.locked == {'panda_finger_joint1': 0.0, 'panda_finger_joint2': 0.0}
    opened = load_arm(robot='panda', locked_positions={'panda_finger_joint1': 0.04})
    assert opened.locked['panda_finger_joint2'] == 0.04 and opened.digest != arm.digest
    as_list = load_arm(robot='panda', locked_positions=[0.04])     # finger 2 takes no value
    assert as_list.digest == opened.digest
    with pytest.raises(RobotModelError, match='panda_finger_joint2.*mimics the controlled'):
        load_arm(path=robot_mod.example_robot_data_dir() / robot_mod.ROBOTS['panda'].extra_file)


@needs_extra
def test_urdf_damping_and_friction_are_read():
    """Z1 and xArm7 carry <dynamics damping friction>; the arm reports them per joint."""
    z1 = load_arm(robot='z1')
    np.testing.assert_array_equal(z1.damping, [1, 2, 1, 1, 1, 1])
    np.testing.assert_array_equal(z1.friction, [1, 2, 1, 1, 1, 1])
    np.testing.assert_array_equal(z1.model.damping, z1.damping)
    xarm = load_arm(robot='xarm7')
    np.testing.assert_array_equal(xarm.damping, [10, 10, 5, 5, 5, 2, 2])
    np.testing.assert_array_equal(xarm.friction, np.ones(7))


@needs_extra
def test_kinova_continuous_joints_are_one_angle():
    """Kinova's three continuous joints: revolute without limits, nq = nv = 6."""
    arm = load_arm(robot='kinova')
    assert arm.model.nq == arm.model.nv == 6
    assert arm.continuous == (True, False, False, True, False, True)
    assert np.all(np.isinf(arm.lower[[0, 3, 5]])) and np.all(np.isfinite(arm.lower[[1, 2, 4]]))
    assert pin.buildModelFromXML(robot_file('kinova')).nq == 9


@pytest.mark.parametrize('name', ALL + [pytest.param('lab_arm')])
def test_mujoco_loads_the_same_text(name):
    """Check MuJoCo compiles the reduced URDF: same joints, same order, same mass matrix."""
    arm = lab_arm() if name == 'lab_arm' else load_arm(robot=name)
    mj = mujoco.MjModel.from_xml_string(arm.urdf)
    assert mj.nv == arm.n
    assert [mj.joint(i).name for i in range(mj.njnt)] == list(arm.joint_names)
    mjd = mujoco.MjData(mj)
    data = arm.model.createData()
    rng = np.random.default_rng(11)
    for _ in range(2):
        q = random_q(arm, rng)
        mjd.qpos[:] = q
        mujoco.mj_forward(mj, mjd)
        full = np.zeros((mj.nv, mj.nv))
        mujoco.mj_fullM(mj, mjd, full)
        mass = sym(pin.crba(arm.model, data, q)) - np.diag(arm.armature)
        np.testing.assert_allclose(full, mass, rtol=0, atol=1e-12 * max(1.0, np.abs(mass).max()))


# ------------------------------------------------------------------------ the caller's numbers

def test_armature_and_effort_limits_from_the_caller():
    """Per-joint armature and effort limits, as a sequence or by name; refused when invalid."""
    arm = lab_arm(armature=[0.1, 0.2, 0.3, 0.4], effort_limits={'wrist': 3.0})
    np.testing.assert_array_equal(arm.armature, [0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(arm.model.armature, arm.armature)
    np.testing.assert_array_equal(arm.effort_limits, [200.0, 80.0, 40.0, 3.0])
    assert 'effort="3.0"' in arm.urdf                     # the URDF both engines load says so
    puma3 = load_arm(robot='puma560', armature={'joint2': 0.0})
    np.testing.assert_array_equal(puma3.armature, [1.14, 0.0, 0.827])
    for kwargs, match in (
            ({'armature': [0.1, 0.2]}, '2 values for 4 joints'),
            ({'armature': [0.1, -0.2, 0, 0]}, "armature 'shoulder' = -0.2"),
            ({'armature': {'nope': 1.0}}, "'nope' is not a controlled joint"),
            ({'armature': [np.nan, 0, 0, 0]}, 'not finite'),
            ({'effort_limits': {'slide': 0.0}}, "effort_limits 'slide' = 0.0: must be > 0"),
            ({'effort_limits': 'abc'}, 'must be 4 numbers'),
            ({'effort_limits': [1, 2, 3, 'x']}, "effort_limits 'wrist': 'x' is not a number")):
        with pytest.raises(RobotModelError, match=match):
            lab_arm(**kwargs)


def test_lists_follow_the_callers_joint_order():
    """Armature, effort limits (the given joints' order) and locked positions (URDF order)."""
    arm = lab_arm(joints=['elbow', 'slide'], armature=[0.3, 0.1], effort_limits=[33.0, 111.0],
                  locked_positions=[0.7, -1.2])
    assert arm.joint_names == ('slide', 'elbow')
    np.testing.assert_array_equal(arm.armature, [0.1, 0.3])
    np.testing.assert_array_equal(arm.effort_limits, [111.0, 33.0])
    assert arm.locked == {'shoulder': 0.7, 'wrist': -1.2}
    assert robot_mod.lockable_joints(parse_urdf(LAB_ARM), ('slide', 'elbow')) == [
        'shoulder', 'wrist']
    six = load_arm(robot='puma560_6dof', joints=['joint1', 'joint2', 'joint3'],
                   locked_positions=[0.1, 0.2, 0.3])
    assert six.locked == {'joint4': 0.1, 'joint5': 0.2, 'joint6': 0.3}


def test_digest_is_the_dynamics_not_the_source():
    """Same robot from text or any file path: same digest; another armature or lock: another."""
    base = lab_arm()
    assert lab_arm().digest == base.digest and len(base.digest) == 64
    assert lab_arm(armature=[0, 0, 0, 1e-3]).digest != base.digest
    assert lab_arm(locked_positions={'wrist': 0.1},
                   joints=['slide', 'shoulder', 'elbow']).digest != lab_arm(
        locked_positions={'wrist': 0.2}, joints=['slide', 'shoulder', 'elbow']).digest
    assert lab_arm(effort_limits={'slide': 100.0}).digest != base.digest
    assert load_arm(robot='puma560').digest != load_arm(robot='puma560', armature=[0, 0, 0]).digest


def test_digest_from_a_file(tmp_path):
    """A file anywhere gives the text's digest (the key is the dynamics, not the path)."""
    path = tmp_path / 'somewhere' / 'my_robot.urdf'
    path.parent.mkdir()
    path.write_text(LAB_ARM)
    arm = load_arm(path=path)
    assert arm.digest == lab_arm().digest and arm.source == str(path)


# ----------------------------------------------------------------------------- bundled and extras

def test_bundled_listing_and_availability():
    """The built-ins are always there; each listed robot loads; unknown names give the list."""
    listed = bundled_robots()
    assert set(BUILT_IN) <= set(listed)
    assert all(isinstance(d, str) and '\n' not in d for d in listed.values())
    ok, reason = robot_available('no_such_arm')
    assert not ok and 'unknown robot' in reason and 'puma560' in reason
    with pytest.raises(RobotModelError, match="unknown robot 'no_such_arm'"):
        load_arm(robot='no_such_arm')
    assert set(listed) - set(BUILT_IN) == ({n for n in EXTRAS if robot_available(n)[0]})


def test_without_the_extra_the_extras_say_why(monkeypatch):
    """With example-robot-data absent: not listed, and the reason names the pip extra."""
    monkeypatch.setattr(robot_mod, 'example_robot_data_dir', lambda: None)
    assert set(bundled_robots()) == set(BUILT_IN)
    ok, reason = robot_available('ur5')
    assert not ok and 'pip install ".[robots]"' in reason
    with pytest.raises(RobotModelError, match=r'robot .ur5. needs the optional extra'):
        load_arm(robot='ur5')
    assert load_arm(robot='planar3').n == 3          # the built-ins need nothing


@needs_extra
def test_extra_robots_have_their_defaults():
    """Panda 7 joints, Z1 and SO-101 grippers locked, UR5 six joints with effort limits."""
    assert load_arm(robot='panda').n == 7
    assert load_arm(robot='z1').locked == {'jointGripper': 0.0}
    assert load_arm(robot='so101').joint_names[0] == 'shoulder_pan'       # chain, not file order
    ur5 = load_arm(robot='ur5')
    np.testing.assert_array_equal(ur5.effort_limits, [150, 150, 150, 28, 28, 28])
    np.testing.assert_array_equal(ur5.velocity_limits, [3.15, 3.15, 3.15, 3.2, 3.2, 3.2])


# ----------------------------------------------------------------------------- bad input

BOMB = """<?xml version="1.0"?>
<!DOCTYPE lolz [
 <!ENTITY lol "lol">
 <!ENTITY lol1 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
 <!ENTITY lol2 "&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;&lol1;">
 <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
 <!ENTITY lol9 "&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;">
]>
<robot name="&lol9;"><link name="a"/></robot>
"""
EXTERNAL = """<?xml version="1.0"?>
<!DOCTYPE robot [<!ENTITY secret SYSTEM "file:///etc/passwd">]>
<robot name="x"><link name="&secret;"/></robot>
"""
LINK = ('<link name="{0}"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" '
        'ixy="0" ixz="0" iyz="0"/></inertial></link>')
JOINT = ('<joint name="{0}" type="{1}"><parent link="{2}"/><child link="{3}"/>'
         '<origin xyz="{4}" rpy="0 0 0"/><axis xyz="0 0 1"/>'
         '<limit lower="-1" upper="1" effort="10" velocity="1"/></joint>')


def small(*joints, links=None):
    """Write a small URDF from joint tuples (name, type, parent, child, xyz)."""
    if links is None:
        links = list(dict.fromkeys(['base'] + [x for j in joints for x in j[2:4]]))
    body = ''.join(LINK.format(name) for name in links)
    body += ''.join(JOINT.format(*j) for j in joints)
    return f'<robot name="small">{body}</robot>'


CHAIN = small(('j1', 'revolute', 'base', 'a', '0 0 0.1'), ('j2', 'revolute', 'a', 'b', '0.2 0 0'))
BAD_TEXT = [
    ('', 'empty'),
    ('just words', 'not XML'),
    ('<sdf version="1.7"><model name="m"/></sdf>', 'not a URDF: the root element is <sdf>'),
    (BOMB, 'refused: it declares a DTD'),
    (EXTERNAL, 'refused: it declares a DTD'),
    ('<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro"><xacro:property name="a" '
     'value="1"/><link name="a"/></robot>', 'is a xacro file'),
    ('<robot name="r"/>', 'has no <link>'),
    (small(('float', 'floating', 'base', 'a', '0 0 0')), "joint 'float' is floating: only "
     'fixed-base'),
    (small(('p', 'planar', 'base', 'a', '0 0 0')), "joint 'p' is planar"),
    (small(('j1', 'revolute', 'base', 'a', '0 0 0'), ('j2', 'revolute', 'base', 'b', '0 0 0')),
     "joints 'j1' and 'j2' are not on one serial chain"),
    (small(('j1', 'revolute', 'base', 'a', 'nan 0 0')), r"joint 'j1' <origin xyz>: 'nan 0 0' "
     'is not finite'),
    (small(('j1', 'revolute', 'base', 'a', '0 inf 0')), 'is not finite'),
    (small(('j1', 'revolute', 'base', 'a', '0 0')), 'expected 3 number'),
    (small(('j1', 'revolute', 'base', 'a', '0 zero 0')), 'not a number'),
    (small(('j1', 'revolute', 'base', 'zz', '0 0 0'), links=('base', 'a')),
     "child link 'zz' is not a <link>"),
    (small(('j1', 'revolute', 'base', 'a', '0 0 0'), ('j1', 'revolute', 'a', 'b', '0 0 0')),
     "two joints named 'j1'"),
    (small(('j1', 'revolute', 'base', 'a', '0 0 0'), ('j2', 'revolute', 'b', 'a', '0 0 0')),
     "link 'a' is the child of two joints"),
    (small(('j1', 'revolute', 'base', 'a', '0 0 0'), ('j2', 'revolute', 'a', 'b', '0 0 0'),
           ('j3', 'fixed', 'b', 'c', '0 0 0'), links=('base', 'a', 'b', 'c', 'd')),
     r'2 root links \(base, d\)'),
    (small(('j1', 'revolute', 'a', 'b', '0 0 0'), ('j2', 'revolute', 'b', 'a', '0 0 0'),
           links=('base', 'a', 'b')), 'are not connected to the root'),
    (small(('j1', 'revolute', 'base', 'a', '0 0 0'), links=('base', 'a', 'a')),
     "two links named 'a'"),
    (small(('j1', 'revolute', 'base', 'a', '0 0 0')).replace('<mass value="1"/>',
                                                             '<mass value="-1"/>', 1),
     'negative mass'),
    (small(('j1', 'revolute', 'base', 'a', '0 0 0')).replace('ixx="0.01"', 'ixx="-0.5"', 1),
     'negative eigenvalue'),
    (small(('j1', 'revolute', 'base', 'a', '0 0 0')).replace('<axis xyz="0 0 1"/>',
                                                             '<axis xyz="0 0 0"/>'),
     'zero <axis xyz>'),
    (small(('j1', 'revolute', 'base', 'a', '0 0 0')).replace('effort="10" ', ''),
     "joint 'j1' has no effort limit"),
    (small(('j1', 'revolute', 'base', 'a', '0 0 0')).replace('lower="-1" upper="1"',
                                                             'lower="0" upper="0"'),
     r"joint 'j1' has an empty range \[0.0, 0.0\]"),
    (small(('j1', 'revolute', 'base', 'a', '0 0 0')).replace(
        '<limit', '<dynamics damping="-1"/><limit'), 'negative <dynamics damping>'),
    (small(('j1', 'fixed', 'base', 'a', '0 0 0')), 'no movable joint to control'),
    (small(('j1', 'revolute', 'base', 'a', '0 0 0')).replace(
        LINK.format('a'), '<link name="a"/>'), "joint 'j1' moves link\\(s\\) a with no mass"),
    # A point mass on the axis, no inertia about it: nothing resists joint 1.
    (small(('j1', 'revolute', 'base', 'a', '0 0 0')).replace(
        'ixx="0.01" iyy="0.01" izz="0.01"', 'ixx="0.01" iyy="0.01" izz="0"'),
     "the mass matrix is singular .* joint 'j1' moves no inertia"),
]


@pytest.mark.parametrize('text, match', BAD_TEXT)
def test_bad_urdf_is_one_line(text, match):
    """Each malformed or unsafe URDF is refused with one line naming the problem."""
    with pytest.raises(RobotModelError, match=match) as err:
        load_arm(urdf=text)
    assert '\n' not in str(err.value) and isinstance(err.value, IlcConfigError)


BAD_REQUESTS = [
    ({'joints': ['j1', 'nope']}, "no joint 'nope'; its movable joints: j1, j2"),
    ({'joints': ['j1', 'j1']}, "'j1' is given twice"),
    ({'joints': 'j1'}, 'joints must be a list of joint names'),
    ({'joints': []}, 'joints is empty'),
    ({'joints': ['j1'], 'locked_positions': {'j9': 0.0}}, "names no joint 'j9'"),
    ({'joints': ['j1'], 'locked_positions': {'j1': 0.0}}, "'j1' is both controlled"),
    ({'joints': ['j1'], 'locked_positions': {'j2': np.nan}}, 'is not a finite number'),
    ({'joints': ['j1'], 'locked_positions': {'j2': 3.0}}, "'j2' locked at 3.0, outside"),
    ({'joints': ['j1'], 'locked_positions': [0.0, 1.0]},
     r'locked_positions: 2 values for the 1 joints not controlled \(j2, in URDF order\)'),
    ({'joints': ['j1'], 'locked_positions': 'abc'}, 'locked_positions must be a mapping'),
]


@pytest.mark.parametrize('kwargs, match', BAD_REQUESTS)
def test_bad_joint_requests_are_one_line(kwargs, match):
    """Unknown, repeated, locked-and-controlled or out-of-range joints: one line each."""
    with pytest.raises(RobotModelError, match=match) as err:
        load_arm(urdf=CHAIN, **kwargs)
    assert '\n' not in str(err.value)


def test_more_refusals():
    """A fixed joint asked for, a default lock outside the limits, the source arguments."""
    text = small(('j1', 'revolute', 'base', 'a', '0 0 0'), ('f', 'fixed', 'a', 'b', '0 0 0'),
                 ('j2', 'revolute', 'b', 'c', '0 0 0'))
    with pytest.raises(RobotModelError, match="joint 'f' is fixed: it cannot be controlled"):
        load_arm(urdf=text, joints=['j1', 'f'])
    with pytest.raises(RobotModelError, match="locked_positions: joint 'f' is fixed already"):
        load_arm(urdf=text, joints=['j1'], locked_positions={'f': 0.0})
    shifted = text.replace('lower="-1" upper="1"', 'lower="0.5" upper="1"')
    # Unset, a locked joint sits at 0, or mid-range when 0 is outside its limits.
    assert load_arm(urdf=shifted, joints=['j1']).locked == {'j2': 0.75}
    assert load_arm(urdf=shifted, joints=['j1'], locked_positions={'j2': 0.7}).locked == {
        'j2': 0.7}
    with pytest.raises(RobotModelError, match='give exactly one of urdf'):
        load_arm()
    with pytest.raises(RobotModelError, match='got urdf, robot'):
        load_arm(urdf=text, robot='planar3')


def test_file_errors(tmp_path):
    """A missing file, a directory and a file that is not a URDF: one line with the path."""
    with pytest.raises(RobotModelError, match='no such file'):
        load_arm(path=tmp_path / 'missing.urdf')
    with pytest.raises(RobotModelError, match='is a directory'):
        load_arm(path=tmp_path)
    path = tmp_path / 'notes.urdf'
    path.write_text('<html><body>hello</body></html>')
    with pytest.raises(RobotModelError, match=f'{path}: not a URDF'):
        load_arm(path=path)
    path.write_bytes(b'\x89PNG\r\n\x1a\n\x00\x00')
    with pytest.raises(RobotModelError, match='not XML'):
        load_arm(path=path)


def test_locked_positions_of_a_bundled_robot_update_its_defaults():
    """A joint the caller controls is no longer locked by the bundled default."""
    arm = load_arm(robot='puma560_6dof', joints=['joint1', 'joint2', 'joint3'],
                   locked_positions={'joint5': 0.5})
    assert arm.locked == {'joint4': 0.0, 'joint5': 0.5, 'joint6': 0.0}
    np.testing.assert_array_equal(arm.armature, puma.ARMATURE_6[:3])
    assert math.isfinite(arm.model.lowerPositionLimit[0])
