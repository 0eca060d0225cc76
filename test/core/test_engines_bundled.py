"""Both engines on every bundled robot, as load_arm builds it (the arm system's plants).

One step and one whole trial of the same torques agree to 1e-9 rad (measured about 1e-14);
MuJoCo's inverse dynamics equals Pinocchio's RNEA plus damping at random states. URDF friction
(z1, xarm7) is compared off: MuJoCo's ``frictionloss`` is a dry-friction constraint, the
Pinocchio plant's a smoothed Coulomb torque, so with it on the engines differ by the model
(README, "Any arm"). Robots of the optional extra skip with the reason when it is absent.
"""

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from ilc_ros.core.engines import make_plant, min_substeps
from ilc_ros.core.models.robot import load_arm, robot_available, ROBOTS

NAMES = list(ROBOTS)


def arm_of(name):
    ok, why = robot_available(name)
    if not ok:
        pytest.skip(why)
    arm = load_arm(robot=name)
    return dataclasses.replace(arm, friction=np.zeros(len(arm.joint_names)))


def start(arm):
    lo = np.where(np.isfinite(arm.lower), arm.lower, -np.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, np.pi)
    return 0.5 * (lo + hi) if arm.home is None else np.asarray(arm.home)


@pytest.mark.parametrize('name', NAMES)
def test_one_step_and_one_trial_agree(name):
    """The same torques (PD about the start plus gravity) on both engines: <= 1e-9 rad."""
    arm = arm_of(name)
    dt = 0.005
    substeps = max(min_substeps(arm, e, dt) for e in ('pinocchio', 'mujoco'))
    plants = [make_plant(arm, e, dt, substeps) for e in ('pinocchio', 'mujoco')]
    q0 = start(arm)
    for p in plants:
        p.reset(q0, np.zeros_like(q0))
    data = arm.model.createData()
    # A 2 Hz, critically damped loop through the mass matrix at the start (decoupled near
    # it): stable and well inside the effort limits on every robot, small and large.
    M = pin.crba(arm.model, data, q0)
    M = np.triu(M) + np.triu(M, 1).T
    w = 2 * np.pi * 2.0
    worst = 0.0
    for k in range(200):
        q, dq = plants[0].q, plants[0].dq
        g = pin.computeGeneralizedGravity(arm.model, data, q)
        wave = 0.2 * np.sin(2 * np.pi * k * dt * (1 + np.arange(len(q0))))
        tau = g + M @ (w * w * (q0 + wave - q) - 2 * w * dq)
        for p in plants:
            p.step(tau)
        worst = max(worst, float(np.abs(plants[0].q - plants[1].q).max()))
        if k == 0:
            assert worst <= 1e-12, (name, worst)
    assert worst <= 1e-9, (name, worst)


@pytest.mark.parametrize('name', NAMES)
def test_mujoco_inverse_dynamics_is_rnea_plus_damping(name):
    """``mj_inverse`` = RNEA (armature included) + D v at random states, to 1e-9 N m."""
    import mujoco
    from ilc_ros.core.engines import mujoco_model
    arm = arm_of(name)
    m = mujoco_model(arm, 0.005, 1)
    d = mujoco.MjData(m)
    data = arm.model.createData()
    rng = np.random.default_rng(1)
    q0 = start(arm)
    for _ in range(5):
        q = q0 + 0.2 * rng.standard_normal(len(q0))
        v, a = rng.standard_normal(len(q0)), rng.standard_normal(len(q0))
        d.qpos[:], d.qvel[:], d.qacc[:] = q, v, a
        mujoco.mj_inverse(m, d)
        want = pin.rnea(arm.model, data, q, v, a) + arm.damping * v
        np.testing.assert_allclose(d.qfrc_inverse, want, rtol=1e-9, atol=1e-9)
