"""PUMA 560, joints 1-3, as simulated by Kuc, Nam and Lee (1991), built in Pinocchio.

Kinematics: Table I of the paper (modified Denavit-Hartenberg, Craig's convention): the
transform from frame i-1 to frame i is ``RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(theta_i)
TransZ(d_i)``. The base frame has z0 up along the joint-1 axis; gravity is along -z0.

Inertial parameters: Armstrong, Khatib and Burdick (1986), expressed in the Table I link frames,
about each link's centre of mass. The reflected rotor inertias enter as Pinocchio armature. The
wrist (links 4-6) is not simulated; a payload is a point mass at the wrist centre, the origin of
frame 4, rigidly attached to link 3.
"""

from dataclasses import dataclass, field
import functools

import numpy as np
import pinocchio as pin

JOINT_NAMES = ('joint1', 'joint2', 'joint3')
GRAVITY = 9.81  # m/s^2, along -z0


@dataclass(frozen=True)
class MdhRow:
    """One row of a modified DH table: alpha_{i-1} (rad), a_{i-1} (m), d_i (m)."""

    alpha: float
    a: float
    d: float


@dataclass(frozen=True)
class LinkInertia:
    """Mass (kg), centre of mass (m, link frame) and inertia about the COM (kg m^2, link axes)."""

    mass: float
    com: tuple
    inertia_diag: tuple


@dataclass(frozen=True)
class Puma560Params:
    """Every number that defines the simulated arm (SI units)."""

    mdh: tuple = (
        MdhRow(0.0, 0.0, 0.0),
        MdhRow(-np.pi / 2, 0.0, 0.2435),
        MdhRow(0.0, 0.4318, -0.0934),
    )
    frame4: MdhRow = MdhRow(np.pi / 2, -0.0203, 0.4331)
    links: tuple = (
        # Link 1 turns about its own z axis only: just Izz enters, its mass does not.
        LinkInertia(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.35)),
        LinkInertia(17.40, (0.068, 0.006, -0.016), (0.130, 0.524, 0.539)),
        LinkInertia(4.80, (0.0, -0.070, 0.014), (0.066, 0.0125, 0.086)),
    )
    armature: tuple = (1.14, 4.71, 0.827)          # reflected rotor inertia, kg m^2
    torque_limits: tuple = (97.6, 186.4, 89.4)     # N m
    joint_names: tuple = field(default=JOINT_NAMES)


PUMA560_KUC = Puma560Params()


def mdh_placement(row):
    """Return the fixed part ``RotX(alpha) TransX(a) TransZ(d)`` of a modified DH transform."""
    ca, sa = np.cos(row.alpha), np.sin(row.alpha)
    rot = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    # TransZ(d) after the rotation: the offset d along the new z axis.
    trans = np.array([row.a, 0.0, 0.0]) + rot @ np.array([0.0, 0.0, row.d])
    return pin.SE3(rot, trans)


def wrist_centre_in_frame3(params=PUMA560_KUC):
    """Origin of frame 4 expressed in frame 3 (m); (-0.0203, -0.4331, 0) for Table I."""
    return mdh_placement(params.frame4).translation.copy()


@functools.lru_cache(maxsize=16)
def build_model(payload_mass=0.0, params=PUMA560_KUC):
    """Build the 3-joint Pinocchio model, optionally with a point payload at the wrist centre.

    Parameters
    ----------
    payload_mass : float
        Point mass (kg) at the origin of frame 4, attached to link 3. Must be >= 0.
    params : Puma560Params
        Kinematic and inertial parameters.

    Returns
    -------
    pinocchio.Model
        Three revolute joints named ``joint1..joint3`` (rad), armature set, gravity -9.81 z0.
        Cached: treat the returned model as read-only.
    """
    payload_mass = float(payload_mass)
    if not np.isfinite(payload_mass) or payload_mass < 0.0:
        raise ValueError(f'payload_mass must be finite and >= 0; got {payload_mass}')
    model = pin.Model()
    model.name = 'puma560_joints123'
    parent = 0
    for i, (row, link) in enumerate(zip(params.mdh, params.links)):
        parent = model.addJoint(parent, pin.JointModelRZ(), mdh_placement(row),
                                params.joint_names[i])
        joint_frame = model.addJointFrame(parent, -1)
        inertia = pin.Inertia(link.mass, np.array(link.com, dtype=float),
                              np.diag(np.array(link.inertia_diag, dtype=float)))
        if i == 2 and payload_mass > 0.0:
            inertia = inertia + pin.Inertia(payload_mass, wrist_centre_in_frame3(params),
                                            np.zeros((3, 3)))
        model.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
    model.addFrame(pin.Frame('wrist_centre', parent, joint_frame,
                             mdh_placement(params.frame4), pin.FrameType.OP_FRAME))
    model.armature = np.array(params.armature, dtype=float)
    model.gravity = pin.Motion(np.array([0.0, 0.0, -GRAVITY]), np.zeros(3))
    model.effortLimit = np.array(params.torque_limits, dtype=float)
    return model
