"""World poses of a URDF's links computed by MuJoCo: the independent reference for our TF."""

import numpy as np
import pinocchio as pin
import pytest


def mujoco_link_poses(urdf, names, q):
    """Return ``{body: (4, 4) world pose}`` of ``urdf`` at joint positions ``q`` (by name).

    MuJoCo's own kinematics (``mj_kinematics``: ``xpos``, ``xquat``), static bodies kept.
    """
    mujoco = pytest.importorskip('mujoco')
    spec = mujoco.MjSpec.from_string(urdf)
    spec.compiler.fusestatic = False
    model = spec.compile()
    data = mujoco.MjData(model)
    for name, value in zip(names, q):
        data.qpos[model.joint(name).qposadr[0]] = value
    mujoco.mj_kinematics(model, data)
    out = {}
    for b in range(1, model.nbody):
        pose = np.eye(4)
        w, x, y, z = data.xquat[b]
        pose[:3, :3] = pin.Quaternion(w, x, y, z).toRotationMatrix()
        pose[:3, 3] = data.xpos[b]
        out[model.body(b).name] = pose
    return out
