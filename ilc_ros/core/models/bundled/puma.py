"""The PUMA 560 as URDF, written by the package from its published parameters.

``puma560`` (:func:`puma560_urdf`): joints 1-3 exactly as
:func:`ilc_ros.core.models.puma560.build_model` builds them for Kuc, Nam and Lee (1991): Table I
(modified Denavit-Hartenberg), Armstrong, Khatib and Burdick's (1986) inertias about each centre
of mass, torque limits (97.6, 186.4, 89.4) N m, no position or velocity limits (the paper has
none), and a ``wrist_centre`` frame at the origin of frame 4 (the kuc1991 payload point). The
default armature is Kuc's reflected rotor inertias, :data:`ARMATURE_3`.

``puma560_6dof`` (:func:`puma560_6dof_urdf`): the six rows of Table I as the jiang2002 carrier
uses them (``ilc_ros/systems/jiang2002/core/carrier.py``: ``TABLE_I``, ``JOINT_LIMITS``; copied
here because the core does not import a system, a test holds them equal), links 1-3 as above and
the wrist links 4-6 of Armstrong, Khatib and Burdick as Corke's Robotics Toolbox gives them in
modified DH, in these same Table I frames (MATLAB ``mdl_puma560akb.m``, and its port in
robotics-toolbox-python, ``robot/puma560akb.py``):
m = (0.82, 0.34, 0.09) kg, centres of mass (0, 0, -0.019), (0, 0, 0), (0, 0, 0.032) m and
(Ixx, Iyy, Izz) = (1.8e-3, 1.8e-3, 1.3e-3), (0.3e-3, 0.3e-3, 0.4e-3), (0.15e-3, 0.15e-3,
0.04e-3) kg m^2. Torque limits (97.6, 186.4, 89.4, 24.2, 20.1, 21.3) N m: the PUMA 560 maximum
joint torques of Armstrong, Khatib and Burdick (1986, Table 7), the first three those of
kuc1991. Armature :data:`ARMATURE_6`: Kuc's rotor inertias for joints 1-3 and, for the wrist,
``Jm G^2`` of the same toolbox file (Jm = 35e-6 kg m^2, gear ratios 76.0364, 71.923, 76.686).
A ``tool`` frame 0.1 m along z6, as the carrier's.

Two rewrites that change no joint torque, because MuJoCo loads the same URDF and refuses a
massless moving body and a tensor breaking the triangle inequality ``Ixx + Iyy >= Izz``:

- Link 1: Armstrong et al. identify only its Izz = 0.35 kg m^2; its mass, Ixx and Iyy enter no
  joint torque (link 1 turns only about the fixed joint-1 axis, with its centre of mass on it).
  The URDF gives it :data:`LINK1_MASS` at the frame origin and Ixx = Iyy = 0.35 kg m^2.
- Links 2 and 3: link 3's tensor (0.066, 0.0125, 0.086) has Ixx + Iyy < Izz. Adding
  ``delta (I - z z^T)`` to link 3's tensor and removing it from link 2's leaves the kinetic
  energy of every motion unchanged, since the joint 2 and 3 axes are parallel (alpha_2 = 0, so
  z is the same unit vector in both frames) and ``omega_3 = omega_2 + dq_3 z`` gives
  ``|omega_3|^2 - (z . omega_3)^2 = |omega_2|^2 - (z . omega_2)^2``; no mass moves, so the
  potential energy is unchanged too. With :data:`REGROUP_DELTA` = 0.01 kg m^2 link 2 becomes
  (0.120, 0.514, 0.539) and link 3 (0.076, 0.0225, 0.086), both physical. A test holds the URDF
  model's mass matrix, RNEA and ABA equal to ``build_model(0.0)`` to rounding.
"""

import numpy as np
import pinocchio as pin

from ilc_ros.core.models.puma560 import LinkInertia, mdh_placement, MdhRow, PUMA560_KUC
from ilc_ros.core.models.urdf import (inertial_from_pinocchio, Joint, Link, origin_from_placement,
                                      Urdf, write_urdf)

LINK1_MASS = 1e-3            # kg, nominal (see the module doc): it enters no joint torque
REGROUP_DELTA = 0.01         # kg m^2 moved between links 2 and 3 (see the module doc)

# jiang2002 carrier's Table I (rows 1-6: alpha_{i-1} rad, a_{i-1} m, d_i m) and joint ranges.
TABLE_I_6 = (MdhRow(0.0, 0.0, 0.0), MdhRow(-np.pi / 2, 0.0, 0.2435),
             MdhRow(0.0, 0.4318, -0.0934), MdhRow(np.pi / 2, -0.0203, 0.4331),
             MdhRow(-np.pi / 2, 0.0, 0.0), MdhRow(np.pi / 2, 0.0, 0.0))
JOINT_LIMITS_6 = np.radians([[-160, 160], [-225, 45], [-45, 225], [-110, 170], [-100, 100],
                             [-266, 266]])
# Corke's mdl_puma560akb, links 4-6 (Armstrong, Khatib and Burdick 1986).
WRIST_LINKS = (
    LinkInertia(0.82, (0.0, 0.0, -0.019), (1.8e-3, 1.8e-3, 1.3e-3)),
    LinkInertia(0.34, (0.0, 0.0, 0.0), (0.3e-3, 0.3e-3, 0.4e-3)),
    LinkInertia(0.09, (0.0, 0.0, 0.032), (0.15e-3, 0.15e-3, 0.04e-3)),
)
TORQUE_LIMITS_6 = (97.6, 186.4, 89.4, 24.2, 20.1, 21.3)          # N m
WRIST_MOTOR_INERTIA = 35e-6                                     # kg m^2, Jm
WRIST_GEAR_RATIOS = (76.0364, 71.923, 76.686)
ARMATURE_3 = tuple(PUMA560_KUC.armature)                         # (1.14, 4.71, 0.827)
ARMATURE_6 = ARMATURE_3 + tuple(WRIST_MOTOR_INERTIA * g * g for g in WRIST_GEAR_RATIOS)
FLANGE_TO_TOOL = 0.1                                            # m along z6


def _link_inertia(link):
    return pin.Inertia(link.mass, np.array(link.com, float),
                       np.diag(np.array(link.inertia_diag, float)))


def urdf_links(links):
    """Return the URDF inertials of Table I links 1.. (the two rewrites of the module doc)."""
    out = []
    for i, link in enumerate(links):
        diag = np.array(link.inertia_diag, float)
        if i == 0:
            link = LinkInertia(LINK1_MASS, link.com, (diag[2], diag[2], diag[2]))
            if any(link.com):
                raise ValueError('link 1 centre of mass must be on the joint-1 axis')
        elif i in (1, 2):
            shift = REGROUP_DELTA * (1.0 if i == 2 else -1.0)
            link = LinkInertia(link.mass, link.com, (diag[0] + shift, diag[1] + shift, diag[2]))
        out.append(inertial_from_pinocchio(_link_inertia(link)))
    return out


def _revolute(i, row, effort, limits=None):
    xyz, rpy = origin_from_placement(mdh_placement(row))
    lower, upper = (None, None) if limits is None else (float(limits[0]), float(limits[1]))
    parent = 'base_link' if i == 0 else f'link{i}'
    return Joint(f'joint{i + 1}', 'revolute', parent, f'link{i + 1}', xyz, rpy, (0.0, 0.0, 1.0),
                 lower, upper, float(effort), None)


def puma560_urdf(params=PUMA560_KUC):
    """URDF text of the kuc1991 arm (joints 1-3 of Table I); see the module doc."""
    inertials = urdf_links(params.links)
    links = [Link('base_link')] + [Link(f'link{i + 1}', inertial)
                                   for i, inertial in enumerate(inertials)]
    joints = [_revolute(i, row, effort) for i, (row, effort)
              in enumerate(zip(params.mdh, params.torque_limits))]
    xyz, rpy = origin_from_placement(mdh_placement(params.frame4))
    links.append(Link('wrist_centre'))
    joints.append(Joint('wrist_centre_joint', 'fixed', 'link3', 'wrist_centre', xyz, rpy))
    return write_urdf(Urdf('puma560', tuple(links), tuple(joints)),
                      'PUMA 560 joints 1-3, Kuc, Nam and Lee (1991): written by ilc_ros from '
                      'ilc_ros.core.models.puma560 (ilc_ros/core/models/bundled/puma.py)')


def puma560_6dof_urdf(params=PUMA560_KUC):
    """URDF text of the six-joint PUMA 560 (Table I with the wrist); see the module doc."""
    inertials = urdf_links(tuple(params.links) + WRIST_LINKS)
    links = [Link('base_link')] + [Link(f'link{i + 1}', inertial)
                                   for i, inertial in enumerate(inertials)]
    joints = [_revolute(i, row, effort, JOINT_LIMITS_6[i]) for i, (row, effort)
              in enumerate(zip(TABLE_I_6, TORQUE_LIMITS_6))]
    links.append(Link('tool'))
    joints.append(Joint('tool_joint', 'fixed', 'link6', 'tool', (0.0, 0.0, FLANGE_TO_TOOL),
                        (0.0, 0.0, 0.0)))
    return write_urdf(Urdf('puma560_6dof', tuple(links), tuple(joints)),
                      'PUMA 560, six joints: Table I, Armstrong, Khatib and Burdick (1986) '
                      'inertias and torque limits; written by ilc_ros '
                      '(ilc_ros/core/models/bundled/puma.py)')
