"""The two engines of ilc_ros.core.engines (Pinocchio and MuJoCo) on the same URDFs.

The arms are built here by a small stand-in for ``ilc_ros.core.models.robot.load_arm`` (URDF
text -> the ArmModel attributes the engines read): a hand-written 3-joint arm with damping, an
off-diagonal inertia and a fixed tool link, the PUMA 560 joints 1-3 exported to URDF from
``ilc_ros.core.models.puma560.build_model(0.0)`` and, with the example-robot-data extra, the
UR5, the Panda (fingers locked) and the Z1 (URDF damping and friction).

Checks: both engines equal on the same torques (one step, one closed-loop trial) with friction
off; MuJoCo's ``mj_inverse`` against Pinocchio's RNEA plus armature and damping; energy
conservation of both, computed independently of either integrator; effort clipping; bad torques
refused without a state change; limit reports; payload in both engines; and what friction does.
"""

import importlib.metadata
import os
from types import SimpleNamespace
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from ilc_ros.core.engines import (ENGINES, LimitViolation, make_plant, min_substeps,
                                  mujoco_model, Plant, TorqueCommandError, TorqueShapeError)
from ilc_ros.core.engines._common import max_minv_diagonal, velocity_eigenvalue
from ilc_ros.core.engines.pinocchio import PinocchioStack
from ilc_ros.core.errors import IlcConfigError, IlcDimensionError, IlcValueError
from ilc_ros.core.models.manipulator import ManipulatorPlant
from ilc_ros.core.models.puma560 import build_model, PUMA560_KUC

mujoco = pytest.importorskip('mujoco')

DT = 0.005


# ----------------------------------------------------------------------------- the stand-in


def standin_arm(urdf, armature=None, lock=(), damping=None, friction=None, name=None):
    """ArmModel-like namespace from URDF text (what section A's ``load_arm`` returns).

    ``<visual>``/``<collision>``/``<transmission>`` removed, joints in ``lock`` and any joint
    with ``<mimic>`` turned into fixed joints at 0, limits/damping/friction read by Pinocchio.
    ``damping``/``friction`` (n,) override the URDF's (in the URDF text too, so that MuJoCo's
    own parse is what the engine overrides).
    """
    root = ET.fromstring(urdf)
    for link in root.iter('link'):
        for tag in ('visual', 'collision'):
            for el in link.findall(tag):
                link.remove(el)
    for tag in ('transmission', 'gazebo'):
        for el in root.findall(tag):
            root.remove(el)
    for joint in root.findall('joint'):
        if joint.find('mimic') is not None or joint.get('name') in lock:
            joint.set('type', 'fixed')
            for tag in ('mimic', 'limit', 'dynamics', 'axis', 'safety_controller'):
                for el in joint.findall(tag):
                    joint.remove(el)
    text = ET.tostring(root, encoding='unicode')
    model = pin.buildModelFromXML(text)
    n = model.nv
    arm_armature = np.zeros(n) if armature is None else np.array(armature, dtype=float)
    model.armature = arm_armature.copy()
    return SimpleNamespace(
        name=name or model.name, urdf=text, joint_names=tuple(model.names)[1:], locked={},
        model=model, lower=model.lowerPositionLimit.copy(),
        upper=model.upperPositionLimit.copy(), velocity_limits=model.velocityLimit.copy(),
        effort_limits=model.effortLimit.copy(),
        damping=model.damping.copy() if damping is None else np.array(damping, dtype=float),
        friction=model.friction.copy() if friction is None else np.array(friction, dtype=float),
        armature=arm_armature, digest='')


def replace(arm, **changes):
    """Copy the stand-in arm with some attributes changed."""
    return SimpleNamespace(**{**vars(arm), **changes})


def _xyz(v):
    return ' '.join(repr(float(x)) for x in v)


def puma_urdf(params=PUMA560_KUC):
    """Export the PUMA 560 of build_model(0.0) as URDF, with a fixed wrist_centre link."""
    model = build_model(0.0, params)
    parts = ['<robot name="puma560">', '<link name="base_link"/>']
    parent = 'base_link'
    for j in range(1, model.njoints):
        place, inertia = model.jointPlacements[j], model.inertias[j]
        link = f'link{j}'
        rpy = pin.rpy.matrixToRpy(place.rotation)
        parts.append(
            f'<joint name="{model.names[j]}" type="revolute"><parent link="{parent}"/>'
            f'<child link="{link}"/><origin xyz="{_xyz(place.translation)}" rpy="{_xyz(rpy)}"/>'
            f'<axis xyz="0 0 1"/><limit lower="-3.1" upper="3.1" effort='
            f'"{float(model.effortLimit[j - 1])!r}" velocity="8"/></joint>')
        c = [float(x) for x in inertia.inertia.reshape(-1)]
        parts.append(
            f'<link name="{link}"><inertial><origin xyz="{_xyz(inertia.lever)}" rpy="0 0 0"/>'
            f'<mass value="{float(inertia.mass)!r}"/><inertia ixx="{c[0]!r}" ixy="{c[1]!r}" '
            f'ixz="{c[2]!r}" iyy="{c[4]!r}" iyz="{c[5]!r}" izz="{c[8]!r}"/>'
            '</inertial></link>')
        parent = link
    wrist = model.frames[model.getFrameId('wrist_centre')].placement
    parts.append(
        f'<joint name="wrist_centre_joint" type="fixed"><parent link="{parent}"/>'
        f'<child link="wrist_centre"/><origin xyz="{_xyz(wrist.translation)}" '
        f'rpy="{_xyz(pin.rpy.matrixToRpy(wrist.rotation))}"/></joint>'
        '<link name="wrist_centre"/></robot>')
    return '\n'.join(parts)


ARM3 = """<?xml version="1.0"?>
<robot name="arm3">
  <link name="base_link"/>
  <joint name="j1" type="revolute">
    <parent link="base_link"/><child link="l1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="60" velocity="4"/>
    <dynamics damping="0.5" friction="0.8"/>
  </joint>
  <link name="l1">
    <inertial><origin xyz="0.01 0.02 0.15" rpy="0.1 -0.2 0.3"/><mass value="3.0"/>
      <inertia ixx="0.05" ixy="0.002" ixz="-0.001" iyy="0.04" iyz="0.003" izz="0.02"/>
    </inertial>
  </link>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.3" rpy="0.2 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="50" velocity="4"/>
    <dynamics damping="0.3" friction="0.5"/>
  </joint>
  <link name="l2">
    <inertial><origin xyz="0.2 0 0" rpy="0 0 0"/><mass value="2.0"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.03"/>
    </inertial>
  </link>
  <joint name="j3" type="revolute">
    <parent link="l2"/><child link="l3"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-2.5" upper="2.5" effort="25" velocity="5"/>
    <dynamics damping="0.1" friction="0.2"/>
  </joint>
  <link name="l3">
    <inertial><origin xyz="0.15 0 0.01" rpy="0 0 0"/><mass value="1.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.008" iyz="0" izz="0.008"/>
    </inertial>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="l3"/><child link="tool"/><origin xyz="0.3 0 0" rpy="0 0.5 0"/>
  </joint>
  <link name="tool">
    <inertial><origin xyz="0.02 0 0" rpy="0 0 0"/><mass value="0.5"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0004"/>
    </inertial>
  </link>
</robot>
"""

SLIDER2 = """<?xml version="1.0"?>
<robot name="slider2">
  <link name="base_link"/>
  <joint name="turn" type="revolute">
    <parent link="base_link"/><child link="carriage"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-2.0" upper="2.0" effort="80" velocity="3"/>
    <dynamics damping="0.4"/>
  </joint>
  <link name="carriage">
    <inertial><origin xyz="0 0 0.1" rpy="0 0 0"/><mass value="2.0"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="slide" type="prismatic">
    <parent link="carriage"/><child link="ram"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-0.3" upper="0.3" effort="100" velocity="1"/>
    <dynamics damping="5.0"/>
  </joint>
  <link name="ram">
    <inertial><origin xyz="0.1 0 0" rpy="0 0 0"/><mass value="1.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>
</robot>
"""


def _erd_robots():
    """Find the example-robot-data wheel's robots folder (URDF files only), or None."""
    try:
        dist = importlib.metadata.distribution('example-robot-data')
    except importlib.metadata.PackageNotFoundError:
        return None
    path = str(dist.locate_file('cmeel.prefix/share/example-robot-data/robots'))
    return path if os.path.isdir(path) else None


ERD = _erd_robots()
ERD_REASON = 'needs the example-robot-data extra (pip install ".[robots]")'
EXTRA_FILES = {
    'ur5': ('ur_description/urdf/ur5_robot.urdf', (), [0.1] * 6),
    'panda': ('panda_description/urdf/panda.urdf',
              ('panda_finger_joint1', 'panda_finger_joint2'), [0.05] * 7),
    'z1': ('z1_description/urdf/z1.urdf', (), [0.02] * 7),
}


def make_arm(name, friction_off=True):
    """Build a test robot as a stand-in ArmModel; friction zeroed unless asked (equality)."""
    if name == 'arm3':
        arm = standin_arm(ARM3, armature=[0.02, 0.01, 0.005])
    elif name == 'puma560':
        arm = standin_arm(puma_urdf(), armature=PUMA560_KUC.armature)
    elif name == 'slider2':
        arm = standin_arm(SLIDER2, armature=[0.01, 0.2])
    else:
        if ERD is None:
            pytest.skip(ERD_REASON)
        path, lock, armature = EXTRA_FILES[name]
        with open(os.path.join(ERD, path)) as f:
            arm = standin_arm(f.read(), armature=armature, lock=lock)
    if friction_off:
        arm = replace(arm, friction=np.zeros(len(arm.joint_names)))
    return arm


ROBOTS = ['arm3', 'slider2', 'puma560', 'ur5', 'panda', 'z1']


@pytest.fixture(params=ROBOTS)
def robot(request):
    """Each test robot, friction off."""
    return make_arm(request.param)


def box(arm, shrink=0.8):
    """Finite position bounds inside the limits (a middle fraction ``shrink`` of them)."""
    lo = np.where(np.isfinite(arm.lower), arm.lower, -np.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, np.pi)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * shrink
    return mid - half, mid + half


def random_states(arm, count, seed):
    """Seeded (q, dq, tau) inside the limits: velocities up to 1 rad/s, torques half the limit."""
    rng = np.random.default_rng(seed)
    lo, hi = box(arm)
    lim = np.asarray(arm.effort_limits)
    for _ in range(count):
        yield (rng.uniform(lo, hi), rng.uniform(-1.0, 1.0, lo.size),
               rng.uniform(-0.5, 0.5, lo.size) * lim)


def pd_trial(arm, plants, samples=200, amplitude=0.2, period=1.0):
    """Run a PD + feedforward loop on each plant: tau = g(r) + m_i (w^2 e + 2 zeta w de).

    The reference moves every joint by ``amplitude`` (rad) on a cosine from the middle of its
    range; each plant is driven by its own state. Returns the largest |q_a - q_b| between the
    first two plants over the trial and the largest excursion of the first from the start
    (rad).
    """
    lo, hi = box(arm, 0.5)
    q0 = 0.5 * (lo + hi)
    model = arm.model
    data = model.createData()
    # Gains per joint from its smallest effective inertia 1 / (M^-1)_ii: the sampled loop's
    # bandwidth stays near w whatever the coupling.
    mass = 1.0 / pin.computeMinverse(model, data, q0).diagonal()
    w, zeta = 20.0, 0.8
    kp, kd = mass * w * w, 2.0 * zeta * w * mass
    zero = np.zeros_like(q0)
    for p in plants:
        p.reset(q0, zero)
    worst = excursion = 0.0
    for k in range(samples):
        phase = 2.0 * np.pi * k * DT / period
        r = q0 + amplitude * (1.0 - np.cos(phase))
        dr = amplitude * 2.0 * np.pi / period * np.sin(phase) * np.ones_like(q0)
        ff = pin.rnea(model, data, r, zero, zero)
        for p in plants:
            p.step(ff + kp * (r - p.q) + kd * (dr - p.dq))
        if len(plants) > 1:
            worst = max(worst, float(np.max(np.abs(plants[0].q - plants[1].q))))
        excursion = max(excursion, float(np.max(np.abs(plants[0].q - q0))))
    return worst, excursion


# ----------------------------------------------------------------------------- construction


def test_make_plant_returns_each_engine():
    """make_plant gives a Plant per engine with the same limits and step; bad engines refused."""
    arm = make_arm('arm3')
    for engine in ENGINES:
        p = make_plant(arm, engine, DT, 2)
        assert isinstance(p, Plant)
        assert p.engine == engine and (p.dt, p.substeps) == (DT, 2)
        assert p.joint_names == arm.joint_names
        np.testing.assert_array_equal(p.torque_limits, [60.0, 50.0, 25.0])
    with pytest.raises(IlcConfigError, match="unknown engine 'bullet'"):
        make_plant(arm, 'bullet', DT)
    assert min_substeps(arm, 'pinocchio', DT) == min_substeps(arm, 'mujoco', DT) == 1
    with pytest.raises(IlcConfigError, match='mujoco engine takes no options'):
        make_plant(arm, 'mujoco', DT, friction_velocity=0.1)
    for bad in (0.0, -1.0, float('nan')):
        for engine in ENGINES:
            with pytest.raises(IlcValueError, match='dt must be'):
                make_plant(arm, engine, bad)
    for engine in ENGINES:
        with pytest.raises(IlcValueError, match='substeps'):
            make_plant(arm, engine, DT, 0)
        with pytest.raises(IlcValueError, match="effort limit of joint 'j2'"):
            make_plant(replace(arm, effort_limits=np.array([1.0, 0.0, 1.0])), engine, DT)


def test_mujoco_model_settings():
    """Check RK4, dt/substeps, limits/contacts/equality off, gravity, per-dof values by name."""
    arm = make_arm('arm3', friction_off=False)
    arm = replace(arm, damping=np.array([0.7, 0.6, 0.4]))   # the arm's numbers, not the URDF's
    m = mujoco_model(arm, DT, 4)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert m.opt.timestep == DT / 4
    np.testing.assert_array_equal(m.opt.gravity, [0.0, 0.0, -9.81])
    for bit in ('mjDSBL_CONTACT', 'mjDSBL_LIMIT', 'mjDSBL_EQUALITY', 'mjDSBL_AUTORESET'):
        assert m.opt.disableflags & int(getattr(mujoco.mjtDisableBit, bit)), bit
    assert not m.jnt_limited.any()
    assert (m.nq, m.nv, m.nu) == (3, 3, 0)
    for i, name in enumerate(arm.joint_names):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        dof = m.jnt_dofadr[j]
        assert m.dof_damping[dof] == arm.damping[i]
        assert m.dof_armature[dof] == arm.armature[i]
        assert m.dof_frictionloss[dof] == arm.friction[i]
    assert mujoco_model(arm).opt.timestep == 0.002       # no dt: MuJoCo's default


def test_mujoco_refuses_what_it_cannot_load():
    """A URDF MuJoCo cannot read, or joints that differ from the arm's, is one line."""
    arm = make_arm('arm3')
    with pytest.raises(IlcConfigError, match='MuJoCo cannot load the URDF') as exc:
        mujoco_model(replace(arm, urdf='<robot name="x"><link name="a"></robot>'))
    assert '\n' not in str(exc.value)
    with pytest.raises(IlcConfigError, match='MuJoCo sees the joints'):
        mujoco_model(replace(arm, joint_names=('j1', 'j2')))


def test_joint_order_is_mapped_by_name(robot):
    """Every MuJoCo joint the plant reads is the arm's joint of that index, by name."""
    p = make_plant(robot, 'mujoco', DT)
    for i, name in enumerate(robot.joint_names):
        j = mujoco.mj_name2id(p.model, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert p._qadr[i] == p.model.jnt_qposadr[j] and p._vadr[i] == p.model.jnt_dofadr[j]
    # Serial chains: MuJoCo orders the joints as Pinocchio does (the maps are identities).
    np.testing.assert_array_equal(p._qadr, np.arange(len(robot.joint_names)))
    assert p._in_order
    # The general (indexed) path gives the same numbers as the in-order one.
    general = make_plant(robot, 'mujoco', DT)
    general._in_order = False
    assert pd_trial(robot, [p, general], samples=20)[0] == 0.0


def test_joints_listed_out_of_order_in_the_file():
    """URDF elements in another order: both engines still follow the tree, matched by name."""
    root = ET.fromstring(ARM3)
    joints = root.findall('joint')
    for j in joints:
        root.remove(j)
    for j in reversed(joints):
        root.append(j)
    arm = standin_arm(ET.tostring(root, encoding='unicode'), armature=[0.02, 0.01, 0.005])
    arm = replace(arm, friction=np.zeros(3))
    assert arm.joint_names == ('j1', 'j2', 'j3')
    worst, _ = pd_trial(arm, [make_plant(arm, e, DT) for e in ENGINES], samples=50)
    assert worst <= 1e-12


# ----------------------------------------------------------------------------- equality


@pytest.mark.parametrize('substeps', [1, 4])
def test_one_step_equal(robot, substeps):
    """Same state, same torque, one sample: the engines agree to 1e-12 rad, 1e-10 rad/s."""
    pp, mp = (make_plant(robot, e, DT, substeps) for e in ENGINES)
    worst_q = worst_dq = 0.0
    for q, dq, tau in random_states(robot, 10, seed=substeps):
        pp.reset(q, dq)
        mp.reset(q, dq)
        a1, s1 = pp.step(tau)
        a2, s2 = mp.step(tau)
        np.testing.assert_array_equal(a1, a2)
        np.testing.assert_array_equal(s1, s2)
        assert np.abs(pp.q - q).max() > 1e-6           # the step moved the arm
        worst_q = max(worst_q, np.abs(pp.q - mp.q).max())
        worst_dq = max(worst_dq, np.abs(pp.dq - mp.dq).max())
    assert worst_q <= 1e-12, worst_q
    assert worst_dq <= 1e-10, worst_dq


@pytest.mark.parametrize('substeps', [1, 4])
def test_one_trial_equal(robot, substeps):
    """200 samples of a PD + feedforward loop at 5 ms, each engine on its own state.

    Asked: <= 1e-9 rad. Measured here: <= 8e-16 rad on every robot at 1 and 4 substeps (the
    round-off of two RK4 implementations of one model); asserted: <= 1e-12 rad.
    """
    plants = [make_plant(robot, e, DT, substeps) for e in ENGINES]
    worst, excursion = pd_trial(robot, plants)
    assert worst <= 1e-12, worst
    assert excursion > 0.3                                # the trial did move the arm
    assert plants[0].limit_violation() is None


def test_substeps_change_the_result():
    """1 and 4 RK4 substeps differ (the equality above is not two copies of one number)."""
    arm = make_arm('arm3')
    p1, p4 = make_plant(arm, 'pinocchio', DT, 1), make_plant(arm, 'pinocchio', DT, 4)
    q, dq, tau = next(random_states(arm, 1, seed=3))
    for p in (p1, p4):
        p.reset(q, dq)
        p.step(tau)
    assert 1e-10 < np.abs(p1.q - p4.q).max() < 1e-4


def test_inverse_dynamics_match(robot):
    """Check mj_inverse = Pinocchio's RNEA (no armature) + armature * ddq + damping * dq.

    Measured: <= 2.5e-14 N m for torques up to 63 N m (4e-16 of the scale); asserted 1e-12.
    """
    arm = replace(robot, damping=np.linspace(0.1, 0.9, len(robot.joint_names)))
    m = mujoco_model(arm, DT)
    d = mujoco.MjData(m)
    bare = pin.Model(arm.model)
    bare.armature = np.zeros(bare.nv)
    data = bare.createData()
    rng = np.random.default_rng(5)
    worst = scale = 0.0
    for q, dq, _ in random_states(arm, 20, seed=6):
        ddq = rng.uniform(-3.0, 3.0, q.size)
        d.qpos[:], d.qvel[:], d.qacc[:] = q, dq, ddq
        mujoco.mj_inverse(m, d)
        want = pin.rnea(bare, data, q, dq, ddq) + arm.armature * ddq + arm.damping * dq
        worst = max(worst, np.abs(d.qfrc_inverse - want).max())
        scale = max(scale, np.abs(want).max())
    assert worst <= 1e-12 * max(scale, 1.0), (worst, scale)


# ----------------------------------------------------------------------------- the PUMA


def test_pinocchio_plant_without_damping_is_the_manipulator_plant():
    """No damping, no friction: bit for bit ManipulatorPlant (what kuc1991 runs) on its model."""
    model = build_model(0.0)
    arm = SimpleNamespace(name='puma560', urdf='', joint_names=tuple(model.names)[1:],
                          model=model, lower=-np.inf * np.ones(3), upper=np.inf * np.ones(3),
                          velocity_limits=np.inf * np.ones(3),
                          effort_limits=np.array(PUMA560_KUC.torque_limits),
                          damping=np.zeros(3), friction=np.zeros(3),
                          armature=np.array(PUMA560_KUC.armature))
    for substeps in (1, 3):
        new = make_plant(arm, 'pinocchio', DT, substeps)
        old = ManipulatorPlant(model, PUMA560_KUC.torque_limits, DT, substeps)
        rng = np.random.default_rng(substeps)
        q0 = rng.uniform(-1, 1, 3)
        new.reset(q0, np.zeros(3))
        old.reset(q0, np.zeros(3))
        for _ in range(300):
            tau = rng.uniform(-150, 150, 3)
            a_new, s_new = new.step(tau)
            a_old, s_old = old.step(tau)
            np.testing.assert_array_equal(a_new, a_old)
            np.testing.assert_array_equal(s_new, s_old)
            np.testing.assert_array_equal(new.q, old.q)
            np.testing.assert_array_equal(new.dq, old.dq)


@pytest.mark.parametrize('engine', ENGINES)
def test_puma_urdf_equals_the_hand_built_model(engine):
    """The PUMA exported to URDF, on either engine, follows ManipulatorPlant(build_model(0))."""
    arm = make_arm('puma560')
    plant = make_plant(arm, engine, DT, 2)
    ref = ManipulatorPlant(build_model(0.0), PUMA560_KUC.torque_limits, DT, 2)
    assert pd_trial(arm, [plant, ref], samples=300, amplitude=0.4)[0] <= 1e-9


def test_mujoco_takes_the_inertias_its_compiler_refuses():
    """PUMA link 1 (only Izz) and link 3 (0.066 + 0.0125 < 0.086) load with their true values."""
    arm = make_arm('puma560')
    with pytest.raises(ValueError, match='inertia'):
        mujoco.MjSpec.from_string(arm.urdf).compile()      # what MuJoCo alone says
    m = mujoco_model(arm)
    for link, jname in (('link1', 'joint1'), ('link3', 'joint3')):
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link)
        want = arm.model.inertias[arm.model.getJointId(jname)]
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, m.body_iquat[bid])
        rot = rot.reshape(3, 3)
        assert m.body_mass[bid] == want.mass
        np.testing.assert_allclose(m.body_ipos[bid], want.lever, atol=1e-15)
        np.testing.assert_allclose(rot @ np.diag(m.body_inertia[bid]) @ rot.T, want.inertia,
                                   atol=1e-14)


# ----------------------------------------------------------------------------- energy


def energy_drift(arm, engine, substeps, samples=400):
    """Largest |E - E0| (J) and the kinetic energy's swing (J) of a free, undamped swing."""
    n = len(arm.joint_names)
    arm = replace(arm, damping=np.zeros(n), effort_limits=np.full(n, 1e3))
    model = arm.model
    data = model.createData()
    plant = make_plant(arm, engine, DT, substeps)
    q0 = 0.5 * np.array(box(arm)).sum(axis=0)
    plant.reset(q0 + 0.3, np.full(n, 1.5))

    def energy(q, dq):
        mass = pin.crba(model, data, q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        return 0.5 * dq @ mass @ dq + pin.computePotentialEnergy(model, data, q)

    e0 = energy(plant.q, plant.dq)
    kinetic = []
    drift = 0.0
    for _ in range(samples):
        plant.step(np.zeros(n))
        drift = max(drift, abs(energy(plant.q, plant.dq) - e0))
        kinetic.append(pin.computeKineticEnergy(model, data, plant.q, plant.dq))
    return drift, max(kinetic) - min(kinetic)


@pytest.mark.parametrize('engine', ENGINES)
@pytest.mark.parametrize('name', ['arm3', 'slider2', 'puma560', 'ur5', 'panda'])
def test_energy_is_conserved(engine, name):
    """No damping, friction or torque: kinetic + potential energy is kept, to RK4's order.

    The energy is 1/2 dq' M(q) dq (CRBA, armature included) + Pinocchio's potential energy,
    computed from each plant's state, independent of both integrators; 400 samples at 5 ms
    from a swinging state. Measured drift / kinetic swing at 4 substeps: 1e-9 (arm3), 3e-13
    (slider2), 4e-13 (PUMA), 1e-10 (UR5), 1.8e-8 (Panda); asserted < 1e-7. From 1 to 4
    substeps the drift falls by 231-265 (RK4: 4^4 = 256); asserted between 4^3.5 and 4^4.5.
    """
    arm = make_arm(name)
    drift4, swing = energy_drift(arm, engine, 4)
    drift1, _ = energy_drift(arm, engine, 1)
    assert swing > 1.0                      # energy did move between kinetic and potential
    assert drift4 < 1e-7 * swing, (drift4, swing)
    assert 4 ** 3.5 < drift1 / drift4 < 4 ** 4.5, (drift1, drift4)


# ----------------------------------------------------------------------------- clipping, errors


@pytest.mark.parametrize('engine', ENGINES)
def test_huge_command_applies_exactly_the_limit(engine):
    """A command of +-1e12 gives exactly +-limit as applied, and the motion of the limit."""
    arm = make_arm('arm3')
    lim = np.asarray(arm.effort_limits)
    plant, other = make_plant(arm, engine, DT), make_plant(arm, engine, DT)
    q, dq, _ = next(random_states(arm, 1, seed=9))
    cmd = np.array([1e12, -1e12, 3.0])
    plant.reset(q, dq)
    applied, saturated = plant.step(cmd)
    np.testing.assert_array_equal(applied, [lim[0], -lim[1], 3.0])
    np.testing.assert_array_equal(saturated, [True, True, False])
    other.reset(q, dq)
    other.step(applied)
    np.testing.assert_array_equal(plant.q, other.q)
    np.testing.assert_array_equal(plant.dq, other.dq)


@pytest.mark.parametrize('engine', ENGINES)
@pytest.mark.parametrize('cmd, exc, text', [
    ((np.nan, 0.0, 0.0), TorqueCommandError, "'j1'=nan"),
    ((0.0, 0.0, -np.inf), TorqueCommandError, "'j3'=-inf"),
    ((0.0, 0.0), TorqueShapeError, 'must have 3 values'),
    ((0.0, 0.0, 0.0, 0.0), TorqueShapeError, 'must have 3 values'),
    (np.zeros((3, 1)), TorqueShapeError, 'got shape'),
    ('abc', TorqueShapeError, 'must be 3 numbers'),
])
def test_bad_torque_is_refused_and_changes_nothing(engine, cmd, exc, text):
    """NaN/Inf/wrong length: an IlcValueError naming it; q, dq, t (and MuJoCo's data) kept."""
    arm = make_arm('arm3')
    plant = make_plant(arm, engine, DT)
    q, dq, tau = next(random_states(arm, 1, seed=2))
    plant.reset(q, dq)
    plant.step(tau)
    before = (plant.q.copy(), plant.dq.copy(), plant.t)
    if engine == 'mujoco':
        qpos, qvel = plant.data.qpos.copy(), plant.data.qvel.copy()
    with pytest.raises(exc, match=text) as info:
        plant.step(cmd)
    assert isinstance(info.value, IlcValueError)
    assert '\n' not in str(info.value)
    if exc is TorqueShapeError:
        assert isinstance(info.value, IlcDimensionError)
    np.testing.assert_array_equal(plant.q, before[0])
    np.testing.assert_array_equal(plant.dq, before[1])
    assert plant.t == before[2]
    if engine == 'mujoco':
        np.testing.assert_array_equal(plant.data.qpos, qpos)
        np.testing.assert_array_equal(plant.data.qvel, qvel)


@pytest.mark.parametrize('engine', ENGINES)
def test_bad_initial_state_is_refused(engine):
    """Refuse, on reset, a wrong length or a NaN, naming the arm."""
    plant = make_plant(make_arm('arm3'), engine, DT)
    with pytest.raises(IlcDimensionError, match='arm3'):
        plant.reset(np.zeros(2), np.zeros(2))
    with pytest.raises(IlcValueError, match='NaN'):
        plant.reset(np.array([0.0, np.nan, 0.0]), np.zeros(3))


# ----------------------------------------------------------------------------- limits


@pytest.mark.parametrize('engine', ENGINES)
def test_limit_violation(engine):
    """None inside; the first joint past a position or velocity bound, with value and limit."""
    arm = make_arm('arm3')
    plant = make_plant(arm, engine, DT)
    plant.reset(np.zeros(3), np.zeros(3))
    plant.step(np.zeros(3))
    assert plant.limit_violation() is None
    # j2 starts just inside its upper limit, moving up at 1 rad/s: past it after one sample.
    plant.reset(np.array([0.0, 1.999, 0.0]), np.array([0.0, 1.0, 0.0]))
    plant.step(np.zeros(3))
    v = plant.limit_violation()
    assert isinstance(v, LimitViolation)
    assert (v.joint, v.which, v.limit) == ('j2', 'upper', 2.0) and v.value > 2.0
    assert "joint 'j2'" in str(v) and 'upper limit 2' in str(v)
    # j3 beyond its velocity limit (5 rad/s); j1 first if both are violated.
    plant.reset(np.zeros(3), np.array([0.0, 0.0, -6.0]))
    plant.step(np.zeros(3))
    v = plant.limit_violation()
    assert (v.joint, v.which, v.limit) == ('j3', 'velocity', 5.0) and v.value < -5.0
    plant.reset(np.array([-2.49, 0.0, 0.0]), np.array([-3.0, 0.0, -6.0]))
    plant.step(np.zeros(3))
    assert plant.limit_violation()[:1] == ('j1',)
    assert plant.limit_violation().which == 'lower'


@pytest.mark.parametrize('engine', ENGINES)
def test_diverged_state_is_reported(engine, tmp_path, monkeypatch):
    """A state that blows up (absurd effort limits) is a 'not finite' violation, no reset."""
    monkeypatch.chdir(tmp_path)         # MuJoCo logs its warning to ./MUJOCO_LOG.TXT
    arm = replace(make_arm('arm3'), effort_limits=np.full(3, 1e308))
    plant = make_plant(arm, engine, DT)
    plant.reset(np.zeros(3), np.zeros(3))
    for _ in range(3):
        plant.step(np.array([1e308, -1e308, 1e308]))
    v = plant.limit_violation()
    assert v is not None and v.which == 'not finite'
    assert 'not finite' in str(v)
    if engine == 'mujoco':
        assert plant.warnings > 0        # MuJoCo warned; no automatic reset hid the state


# ----------------------------------------------------------------------------- payload


def test_payload_equal_between_engines():
    """A 2 kg point at the tool frame: both engines agree over a trial; 0 kg restores exactly."""
    arm = make_arm('arm3')
    plants = [make_plant(arm, e, DT, 2) for e in ENGINES]
    fresh = [make_plant(arm, e, DT, 2) for e in ENGINES]
    for p in plants:
        p.set_payload(2.0, 'tool')
    assert pd_trial(arm, plants, samples=200)[0] <= 1e-9
    loaded_q = plants[0].q.copy()
    for p in plants:
        p.set_payload(0.0)
    pd_trial(arm, plants, samples=100)
    for p, f in zip(plants, fresh):
        pd_trial(arm, [f], samples=100)
        np.testing.assert_array_equal(p.q, f.q)          # 0 kg: the unloaded arm, bit for bit
    ref = make_plant(arm, 'pinocchio', DT, 2)
    pd_trial(arm, [ref], samples=200)
    assert np.abs(ref.q - loaded_q).max() > 1e-4         # the payload did change the motion


def test_payload_default_frame_and_refusals():
    """frame=None is the last link's origin (frame 'l3'); bad frames and masses are refused."""
    arm = make_arm('arm3')
    for engine in ENGINES:
        a, b, c = (make_plant(arm, engine, DT) for _ in range(3))
        a.set_payload(1.5)
        b.set_payload(1.5, 'l3')
        c.set_payload(1.5, 'tool')
        pd_trial(arm, [a], samples=50)
        pd_trial(arm, [b], samples=50)
        pd_trial(arm, [c], samples=50)
        np.testing.assert_array_equal(a.q, b.q)
        assert np.abs(a.q - c.q).max() > 1e-4
    for engine in ENGINES:
        p = make_plant(arm, engine, DT)
        with pytest.raises(IlcValueError, match="payload frame 'nowhere'"):
            p.set_payload(1.0, 'nowhere')
        with pytest.raises(IlcValueError, match='fixed to the base'):
            p.set_payload(1.0, 'base_link')
        for mass in (-1.0, float('nan')):
            with pytest.raises(IlcValueError, match='payload mass'):
                p.set_payload(mass)


def test_puma_payload_matches_the_kuc_model():
    """set_payload(m, 'wrist_centre') on the URDF PUMA = build_model(m) (kuc1991's payload)."""
    arm = make_arm('puma560')
    for engine in ENGINES:
        plant = make_plant(arm, engine, DT)
        plant.set_payload(5.0, 'wrist_centre')
        ref = ManipulatorPlant(build_model(5.0), PUMA560_KUC.torque_limits, DT)
        assert pd_trial(arm, [plant, ref], samples=200, amplitude=0.4)[0] <= 1e-9


# ----------------------------------------------------------------------------- damping, friction


def test_pinocchio_friction_law():
    """F tanh(v / v_s): the Coulomb torque beyond a few v_s, a viscous slope F / v_s at rest.

    The default v_s is per joint: slopes in proportion to each joint's effective inertia, the
    friction's h * lambda at 0.5; a given v_s (one or per joint) is kept unless unstable.
    """
    arm = make_arm('arm3', friction_off=False)
    p = make_plant(arm, 'pinocchio', DT)
    vs = p.friction_velocity
    assert vs.shape == (3,) and np.all((vs > 0.0) & (vs < 1.0))
    f = np.asarray(arm.friction)
    np.testing.assert_allclose(p.friction_torque(20.0 * vs * np.array([1, -1, 1])),
                               f * [1, -1, 1], rtol=1e-15)
    np.testing.assert_allclose(p.friction_torque(1e-6 * vs), f * 1e-6, rtol=1e-9)
    # h * lambda_max(M^-1 diag(F / v_s)) = 0.5 at the worst sampled configuration.
    assert abs(DT * velocity_eigenvalue(p.model, f / vs, p.lower, p.upper) - 0.5) < 1e-12
    slope = f / vs
    heavy = 1.0 / max_minv_diagonal(p.model, p.lower, p.upper)
    np.testing.assert_allclose(slope / heavy, slope[0] / heavy[0], rtol=1e-12)
    assert slope[0] > slope[2]                   # j1 moves more inertia: a sharper friction
    np.testing.assert_allclose(make_plant(arm, 'pinocchio', DT, 4).friction_velocity, vs / 4,
                               rtol=1e-12)
    with pytest.raises(IlcConfigError, match='friction_velocity .* unstable .* use >='):
        make_plant(arm, 'pinocchio', DT, friction_velocity=vs / 10)
    np.testing.assert_array_equal(
        make_plant(arm, 'pinocchio', DT, friction_velocity=2 * vs).friction_velocity, 2 * vs)
    np.testing.assert_array_equal(
        make_plant(arm, 'pinocchio', DT, friction_velocity=0.7).friction_velocity, 0.7)
    for bad in (0.0, -1.0, [0.1, 0.2], float('nan')):
        with pytest.raises(IlcConfigError, match='friction_velocity must be'):
            make_plant(arm, 'pinocchio', DT, friction_velocity=bad)
    assert np.all(no_friction_plant(arm).friction_velocity == np.inf)


def no_friction_plant(arm):
    """Pinocchio plant of ``arm`` with its friction off."""
    return make_plant(replace(arm, friction=np.zeros(len(arm.joint_names))), 'pinocchio', DT)


@pytest.mark.parametrize('engine', ENGINES)
def test_friction_and_damping_only_dissipate(engine):
    """Zero torque, damping and friction on: the energy never rises, and does fall."""
    arm = make_arm('arm3', friction_off=False)
    model = arm.model
    data = model.createData()
    plant = make_plant(arm, engine, DT, 2)
    plant.reset(np.array([0.2, 0.5, -0.3]), np.array([2.0, -1.0, 1.5]))

    def energy():
        mass = pin.crba(model, data, plant.q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        potential = pin.computePotentialEnergy(model, data, plant.q)
        return 0.5 * plant.dq @ mass @ plant.dq + potential

    e = [energy()]
    for _ in range(400):
        plant.step(np.zeros(3))
        e.append(energy())
    rises = np.diff(e)
    assert rises.max() <= 1e-9 * (max(e) - min(e)), rises.max()
    assert e[-1] < e[0] - 0.5 * (e[0] - min(e))


def test_engines_with_friction_on_differ_by_a_measured_amount():
    """Friction on: tanh Coulomb torque against MuJoCo's frictionloss constraint.

    Not a tolerance of one model but the gap between two: measured here at 2.7e-3 rad over the
    200-sample PD trial of the 3-joint arm at 1 substep, 1.9e-3 at 4 (1.7e-3 at 16: MuJoCo's
    soft constraint has its own smoothing); bounded at twice that, and far above the
    friction-off agreement (1e-15).
    """
    arm = make_arm('arm3', friction_off=False)
    gaps = {}
    for substeps in (1, 4):
        gaps[substeps] = pd_trial(arm, [make_plant(arm, e, DT, substeps) for e in ENGINES])[0]
    assert 1e-4 < gaps[4] < 2 * 1.9e-3, gaps
    assert 1e-4 < gaps[1] < 2 * 2.7e-3, gaps


@pytest.mark.parametrize('friction', ['off', 'default v_s', 'given v_s'])
def test_damping_too_stiff_for_the_step_is_refused(friction):
    """Z1-like: URDF damping on a light link, no armature, 5 ms: refused naming the substeps.

    The substeps named are the fewest that pass (one fewer is refused), with friction off, on
    with its default scale (sized with the step) or on with a given scale.
    """
    arm = make_arm('arm3', friction_off=friction == 'off')
    light = replace(arm, damping=np.array([0.5, 0.3, 200.0]), armature=np.zeros(3))
    light.model = pin.Model(arm.model)
    light.model.armature = np.zeros(3)
    options = {'friction_velocity': 0.5} if friction == 'given v_s' else {}
    for engine in ENGINES:
        opts = options if engine == 'pinocchio' else {}
        with pytest.raises(IlcConfigError, match=r'damping makes an RK4 step .* use substeps '
                                                 r'>= (\d+)') as info:
            make_plant(light, engine, DT, **opts)
        need = int(str(info.value).split('substeps >= ')[1].split(',')[0])
        assert need > 2
        if not opts:
            assert min_substeps(light, engine, DT) == need
        with pytest.raises(IlcConfigError, match='unstable'):
            make_plant(light, engine, DT, need - 1, **opts)     # the advice is the fewest
        plant = make_plant(light, engine, DT, need, **opts)     # and it works
        plant.reset(np.zeros(3), np.array([0.0, 0.0, 3.0]))
        for _ in range(50):
            plant.step(np.zeros(3))
        assert np.all(np.isfinite(plant.dq)) and abs(plant.dq[2]) < 3.0


def test_z1_friction_engines_gap_shrinks_with_substeps():
    """The Z1 (URDF damping 1-2, friction 1-2, armature 0.02): friction on, the engines' gap.

    Measured over the 200-sample PD trial: 4.9e-2 rad (1 substep), 2.4e-2 (2), 1.1e-2 (4),
    4.9e-3 (8), 1.5e-3 (16); the tanh scale v_s shrinks with the step, so the gap does too.
    """
    arm = make_arm('z1', friction_off=False)
    assert np.asarray(arm.friction).min() >= 1.0
    gaps = [pd_trial(arm, [make_plant(arm, e, DT, s) for e in ENGINES])[0] for s in (4, 8, 16)]
    assert gaps[0] > gaps[1] > gaps[2] > 1e-6, gaps
    assert gaps[0] < 2 * 1.1e-2 and gaps[2] < 2 * 1.5e-3, gaps


def test_pinocchio_stack_equals_the_plants_one_by_one():
    """A stack of plants (friction, damping, a payload on one) = each plant alone."""
    arm = make_arm('arm3', friction_off=False)
    singles = [make_plant(arm, 'pinocchio', DT, 2) for _ in range(3)]
    stacked = [make_plant(arm, 'pinocchio', DT, 2) for _ in range(3)]
    for group in (singles, stacked):
        group[1].set_payload(1.0)
    stack = PinocchioStack(stacked)
    rng = np.random.default_rng(4)
    q0 = rng.uniform(-1.0, 1.0, (3, 3))
    stack.reset(q0, np.zeros((3, 3)))
    for p, qi in zip(singles, q0):
        p.reset(qi, np.zeros(3))
    for _ in range(100):
        tau = rng.uniform(-30.0, 30.0, (3, 3))
        applied, _ = stack.step(tau)
        for i, p in enumerate(singles):
            np.testing.assert_array_equal(p.step(tau[i])[0], applied[i])
    stack.sync()
    for p, s in zip(singles, stacked):
        # Bit for bit on the machine this was written on; np.tanh may take a SIMD path on
        # stacked arrays elsewhere, so round-off is what is asserted.
        np.testing.assert_allclose(s.q, p.q, rtol=0, atol=1e-13)
        np.testing.assert_allclose(s.dq, p.dq, rtol=0, atol=1e-12)
    assert np.abs(singles[0].q - singles[1].q).max() > 1e-3     # the payload mattered
    with pytest.raises(IlcValueError, match='PinocchioPlants'):
        PinocchioStack([ManipulatorPlant(build_model(0.0), PUMA560_KUC.torque_limits, DT)])
