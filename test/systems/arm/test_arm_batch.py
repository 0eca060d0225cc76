"""The arm system in-process (batch runs and the checks before a run).

The URDF path equals the hand-built kuc1991 arm, every law learns on the bundled robots with
both engines, gains are sized from the model, the memory is keyed by robot, bad input is one
line.
"""

import numpy as np
import pytest

from ilc_ros.core.errors import IlcConfigError, MemoryFileError
from ilc_ros.core.joint_space import LearningMemory
from ilc_ros.core.joint_space.gains import mass_diagonals, sampled_rate
from ilc_ros.core.models.robot import robot_available
from ilc_ros.systems.arm import SYSTEM
from ilc_ros.systems.arm.core.batch import ArmExperiment, run
from ilc_ros.systems.arm.core.setup import memory_identity, robot_from, validate
from ilc_ros.systems.kuc1991 import SYSTEM as KUC
from ilc_ros.systems.kuc1991.core.batch import run as kuc_run

KUC_GAINS = {'K': [100.0, 200.0, 100.0], 'L': [30.0, 70.0, 30.0], 'beta': [0.6, 0.6, 0.6]}


def settings(plant=None, ctrl=None, both=None):
    return SYSTEM.settings({'plant': {**(both or {}), **(plant or {})},
                            'controller': {**(both or {}), **(ctrl or {})}})


def ratios(rows):
    e = np.array([r['rms_e'] for r in rows])
    de = np.array([r['rms_de'] for r in rows])
    return (e / e[0]).max(axis=1), (de / de[0]).max(axis=1)


@pytest.mark.parametrize('law', ['kuc', 'pd_q'])
def test_puma560_urdf_with_kuc1991_trajectory_and_gains_is_the_kuc1991_experiment(law):
    """``arm --robot puma560 --trajectory kuc1991`` with kuc1991's gains: its curve to 1e-9.

    The bundled puma560 is a URDF the package writes from Table I; the kuc1991 system builds
    the same arm by hand in Pinocchio (payload aside: kuc1991 without its payload).
    """
    arm = run(settings({'trajectory': 'kuc1991', 't_f': 2.0}, {**KUC_GAINS, 'law': law}),
              iterations=6)
    kuc = kuc_run(KUC.settings({'plant': {'payload_first_trial': 0, 't_f': 2.0},
                                'controller': {'law': law}}), iterations=6)
    for a, b in zip(arm, kuc):
        for name in ('rms_e', 'rms_de', 'sum_Te2', 'peak_torque'):
            np.testing.assert_allclose(a[name], b[name], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize('engine', ['pinocchio', 'mujoco'])
@pytest.mark.parametrize('law', ['kuc', 'pd_q', 'norm_optimal'])
def test_every_law_learns_on_the_bundled_6dof_puma(law, engine):
    """Default trajectory and sized gains: every rms error by trial 8 < 5 % of trial 1's.

    Measured: 0.1-0.5 % for kuc and pd_q, 0.02 % for norm_optimal.
    """
    rows = run(settings({'engine': engine}, {'law': law}, {'robot': 'puma560_6dof'}),
               iterations=8)
    e, de = ratios(rows)
    assert e[-1] < 0.05 and de[-1] < 0.05, (e, de)
    assert all(r['completed'] for r in rows) if 'completed' in rows[0] else True


def test_both_engines_give_the_same_learning_curve():
    """The MuJoCo plant re-simulates the Pinocchio one: the figures agree to 1e-9."""
    a = run(settings({'engine': 'pinocchio'}, both={'robot': 'planar3'}), iterations=4)
    b = run(settings({'engine': 'mujoco'}, both={'robot': 'planar3'}), iterations=4)
    for x, y in zip(a, b):
        np.testing.assert_allclose(x['rms_e'], y['rms_e'], rtol=1e-9)


@pytest.mark.parametrize('robot', ['puma560', 'puma560_6dof', 'planar3', 'panda', 'ur5'])
def test_sized_gains_keep_the_sampled_loop_stable(robot):
    """K = m w^2 (w D where damping dominates), L = 2 z m w; lambda_max(M^-1 L) dt <= 1."""
    ok, why = robot_available(robot)
    if not ok:
        pytest.skip(why)
    exp = ArmExperiment.from_settings(settings(both={'robot': robot}), 1)
    sizing, g = exp.sizing, exp.gains
    masses = mass_diagonals(exp.arm.model, exp.reference.q, max(1, exp.reference.n_samples // 100))
    assert sampled_rate(masses, g.L, exp.reference.dt) <= 1.0 + 1e-12
    w = 2 * np.pi * np.asarray(sizing['bandwidth_hz'])
    m = np.asarray(sizing['m_max'])
    np.testing.assert_allclose(g.K, np.maximum(m * w ** 2, w * exp.arm.damping), rtol=1e-12)
    np.testing.assert_allclose(g.L, 2 * sizing['damping'] * m * w, rtol=1e-12)
    assert np.all(np.asarray(sizing['bandwidth_hz']) <= 2.0)


def test_given_gains_are_used_and_half_given_is_refused():
    exp = ArmExperiment.from_settings(settings({'trajectory': 'kuc1991'}, KUC_GAINS), 1)
    np.testing.assert_array_equal(exp.gains.K, KUC_GAINS['K']) and exp.sizing is None
    with pytest.raises(IlcConfigError, match='give both K and L'):
        ArmExperiment.from_settings(settings(ctrl={'K': [1.0, 1.0, 1.0]}), 1)


def test_memory_of_another_robot_or_trajectory_is_refused():
    """The memory is keyed by the robot's digest, the joints, the trajectory and dt."""
    puma = robot_from(settings()['arm_plant'])
    exp = ArmExperiment.from_settings(settings(), 1)
    memory = LearningMemory.empty(exp.reference, puma.joint_names, memory_identity(puma))
    memory.check_compatible(exp.reference, puma.joint_names, memory_identity(puma))
    heavier = robot_from({**settings()['arm_plant'], 'armature': [2.0, 5.0, 1.0]})
    with pytest.raises(MemoryFileError, match='robot'):
        memory.check_compatible(exp.reference, puma.joint_names, memory_identity(heavier))
    other = ArmExperiment.from_settings(settings({'trajectory': 'kuc1991'}), 1).reference
    with pytest.raises(MemoryFileError, match='trajectory fingerprint'):
        memory.check_compatible(other, puma.joint_names, memory_identity(puma))


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


BOMB = ('<?xml version="1.0"?><!DOCTYPE l [<!ENTITY a "aaaa"><!ENTITY b "&a;&a;&a;&a;">]>'
        '<robot name="x"><link name="l">&b;</link></robot>')
FLOATING = ('<robot name="f"><link name="world"/><link name="base"><inertial><mass value="1"/>'
            '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>'
            '<joint name="float" type="floating"><parent link="world"/><child link="base"/>'
            '</joint></robot>')


@pytest.mark.parametrize('case, pattern', [
    ({'urdf_path': '/etc/hostname'}, 'not XML|no <robot>'),
    ({'urdf_path': 'BOMB'}, 'DTD'),
    ({'urdf_path': 'FLOATING'}, 'floating'),
    ({'urdf_path': '/nonexistent.urdf'}, 'no such file'),
    ({'joints': ['joint1', 'elbow']}, "no joint 'elbow'"),
    ({'robot': 'nope'}, 'unknown robot'),
])
def test_a_bad_robot_is_refused_in_one_line(case, pattern, tmp_path):
    """validate() is what ilc_experiment runs before any node starts (exit 2, no bag)."""
    value = case.get('urdf_path')
    if value == 'BOMB':
        case = {'urdf_path': write(tmp_path, 'bomb.urdf', BOMB)}
    elif value == 'FLOATING':
        case = {'urdf_path': write(tmp_path, 'f.urdf', FLOATING)}
    with pytest.raises(IlcConfigError, match=pattern) as err:
        validate(settings(both=case))
    assert '\n' not in str(err.value)


TRAJ = """joint_names: [{names}]
points:
  - positions: [0.0, 0.0, 0.0]
    time_from_start: {{sec: 0, nanosec: 0}}
  - positions: {second}
    time_from_start: {{sec: {sec}, nanosec: {nanosec}}}
"""


@pytest.mark.parametrize('names, second, sec, nanosec, pattern', [
    ('joint1, joint2, elbow', '[0.1, 0.2, 0.3]', 2, 0, "names joint.*'elbow'"),
    ('joint1, joint2, joint3', '[0.1, 0.2, 0.3]', 0, 0, 'strictly increase'),
    ('joint1, joint2, joint3', '[3.0, 2.0, 3.0]', 0, 200000000, 'exceeds its effort limit at t ='),
    ('joint1, joint2, joint3', '[.nan, 0.0, 0.0]', 2, 0, 'NaN|finite'),
])
def test_a_bad_trajectory_is_refused_with_the_joint_time_and_value(
        tmp_path, names, second, sec, nanosec, pattern):
    text = TRAJ.format(names=names, second=second, sec=sec, nanosec=nanosec)
    path = write(tmp_path, 't.yaml', text)
    with pytest.raises(IlcConfigError, match=pattern) as err:
        validate(settings({'trajectory': path}))
    assert '\n' not in str(err.value)


def test_a_trajectory_moving_a_locked_joint_is_refused(tmp_path):
    path = write(tmp_path, 't.yaml', TRAJ.format(names='joint1, joint2, joint3',
                                                 second='[0.1, 0.2, 0.3]', sec=2, nanosec=0))
    with pytest.raises(IlcConfigError, match='joint3') as err:
        validate(settings({'trajectory': path}, both={'joints': ['joint1', 'joint2']}))
    assert '\n' not in str(err.value)


def test_stacked_runs_equal_the_runs_one_by_one():
    """run_many stacks Pinocchio configurations (PinocchioStack): equal to the serial runs."""
    from ilc_ros.systems.arm.core.batch import run_many
    configs = [settings(both={'robot': 'planar3'}),
               settings(ctrl={'bandwidth': 1.0}, both={'robot': 'planar3'}),
               settings(ctrl={'law': 'pd_q'}, both={'robot': 'planar3'})]
    stacked = run_many(configs, iterations=3)
    for rows, s in zip(stacked, configs):
        for a, b in zip(rows, run(s, iterations=3)):
            np.testing.assert_allclose(a['rms_e'], b['rms_e'], rtol=1e-12)
            np.testing.assert_allclose(a['sum_Te2'], b['sum_Te2'], rtol=1e-12)


def test_initial_feedforward_from_the_model_starts_the_learning_closer():
    """Gravity or inverse dynamics as H^1: the first trial has a smaller error than zero."""
    first = {}
    for kind in ('zero', 'gravity', 'inverse_dynamics'):
        rows = run(settings(ctrl={'initial_feedforward': kind},
                            both={'robot': 'puma560_6dof'}), iterations=2)
        first[kind] = max(rows[0]['rms_e'])
    assert first['inverse_dynamics'] < first['gravity'] < first['zero'], first
    assert first['inverse_dynamics'] < 0.05 * first['zero'], first


def test_a_joint_dominated_by_its_damping_still_learns():
    """z1 (URDF damping 1 N m s/rad and friction 1 N m on a 0.001 kg m^2 wrist): K = w D there.

    Sized on the inertia alone the wrist learned 7 % in 10 trials (ratio 0.935); with K = w D
    it is 0.027. Every joint by trial 10 below 0.1 of trial 1 (worst measured: 0.085).
    """
    ok, why = robot_available('z1')
    if not ok:
        pytest.skip(why)
    rows = run(settings(both={'robot': 'z1'}), iterations=10)
    e = np.array([r['rms_e'] for r in rows])
    assert np.all(e[-1] < 0.1 * e[0]), e[-1] / e[0]
