"""The tool frame carried by the 6-DOF PUMA 560 (Table I with the wrist), driven by twists.

A twist ``[V, omega]`` of the tool frame (in the camera frame F_c, V the velocity of the tool
origin) is turned into joint velocities by a damped least-squares resolved-rate step with the
frame Jacobian (Pinocchio, LOCAL_WORLD_ALIGNED: ``[v_origin; omega]`` in base axes),
``dq = J^T (J J^T + lambda^2 I)^{-1} T_b``, integrated in ``substeps`` steps per servo period
with the joint limits enforced. The robot base is placed so that the teacher's initial tool
pose is reached at a comfortable nominal configuration.
"""

import numpy as np
import pinocchio as pin

from ilc_ros.core.errors import IlcValueError
from ilc_ros.core.models.puma560 import mdh_placement, MdhRow
from ilc_ros.systems.jiang2002.core.tool_plant import ToolPlant

# Table I, rows 1-6 (alpha_{i-1} rad, a_{i-1} m, d_i m).
TABLE_I = (MdhRow(0.0, 0.0, 0.0), MdhRow(-np.pi / 2, 0.0, 0.2435),
           MdhRow(0.0, 0.4318, -0.0934), MdhRow(np.pi / 2, -0.0203, 0.4331),
           MdhRow(-np.pi / 2, 0.0, 0.0), MdhRow(np.pi / 2, 0.0, 0.0))
JOINT_LIMITS = np.radians([[-160, 160], [-225, 45], [-45, 225], [-110, 170], [-100, 100],
                           [-266, 266]])            # PUMA 560 ranges (deg)
# Chosen away from the elbow and wrist singularities along the demonstration (smallest singular
# value of the frame Jacobian 0.17 over the teacher's path).
Q_NOMINAL = np.array([0.0, -0.3, 0.0, 0.0, 1.2, 0.0])
NAMES_6 = tuple(f'joint{i}' for i in range(1, 7))


def build_kinematic_model(flange_to_tool=0.1):
    """Return the 6-joint PUMA 560 (kinematics) with a ``tool`` frame on the flange."""
    model = pin.Model()
    parent = 0
    for i, row in enumerate(TABLE_I):
        parent = model.addJoint(parent, pin.JointModelRZ(), mdh_placement(row), NAMES_6[i])
        model.appendBodyToJoint(parent, pin.Inertia(1.0, np.zeros(3), np.eye(3) * 0.01),
                                pin.SE3.Identity())
    frame = model.addJointFrame(parent, -1)
    model.addFrame(pin.Frame('tool', parent, frame,
                             pin.SE3(np.eye(3), np.array([0.0, 0.0, flange_to_tool])),
                             pin.FrameType.OP_FRAME))
    model.lowerPositionLimit = JOINT_LIMITS[:, 0].copy()
    model.upperPositionLimit = JOINT_LIMITS[:, 1].copy()
    return model


class RobotToolCarrier(ToolPlant):
    """A :class:`ToolPlant` whose tool frame is the PUMA 560's; see the module docstring."""

    def __init__(self, points_t, reference_pose, max_speed=(2.0, 6.0), substeps=10,
                 damping=0.01, max_joint_speed=4.0):
        super().__init__(points_t, max_speed, substeps)
        self.model = build_kinematic_model()
        self.data = self.model.createData()
        self.tool_id = self.model.getFrameId('tool')
        self.damping = float(damping)
        self.max_joint_speed = float(max_joint_speed)
        self.q = Q_NOMINAL.copy()
        R_ref, p_ref = reference_pose
        b_T_tool = self._fk(self.q)
        c_T_tool = pin.SE3(np.asarray(R_ref, float), np.asarray(p_ref, float))
        self.c_T_b = c_T_tool * b_T_tool.inverse()        # where the base stands in F_c
        self._sync()

    def _fk(self, q):
        pin.framesForwardKinematics(self.model, self.data, q)
        return pin.SE3(self.data.oMf[self.tool_id])

    def _sync(self):
        c_T_tool = self.c_T_b * self._fk(self.q)
        self.R, self.p = c_T_tool.rotation.copy(), c_T_tool.translation.copy()

    def _joint_velocity(self, twist_b):
        J = pin.computeFrameJacobian(self.model, self.data, self.q, self.tool_id,
                                     pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        lam2 = self.damping ** 2
        dq = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(6), twist_b)
        top = np.max(np.abs(dq))
        if top > self.max_joint_speed:
            dq *= self.max_joint_speed / top
        return dq

    def reset(self, R, p, iterations=200):
        """Move the arm (inverse kinematics by resolved rate) to put the tool at ``(R, p)``."""
        goal = self.c_T_b.inverse() * pin.SE3(np.asarray(R, float), np.asarray(p, float))
        self.q = Q_NOMINAL.copy()
        for _ in range(iterations):
            cur = self._fk(self.q)
            err = np.concatenate((goal.translation - cur.translation,
                                  pin.log3(goal.rotation @ cur.rotation.T)))
            if np.linalg.norm(err) < 1e-10:
                break
            self.q = np.clip(self.q + self._joint_velocity(err),
                             JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])
        self._sync()
        residual = np.linalg.norm(self.p - np.asarray(p, float))
        if residual > 1e-6:
            raise IlcValueError(f'the arm cannot reach the initial tool pose (off by '
                                f'{residual:.3g} m)')

    def step(self, twist, dt):
        """Hold the twist (in F_c) for ``dt``: resolved rate in substeps, joint limits."""
        applied = self.limit(twist)
        Rb = self.c_T_b.rotation.T          # camera axes -> base axes
        twist_b = np.concatenate((Rb @ applied[:3], Rb @ applied[3:]))
        h = dt / self.substeps
        for _ in range(self.substeps):
            self.q = np.clip(self.q + h * self._joint_velocity(twist_b),
                             JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])
        self._sync()
        return applied
