"""The transforms robot_state_publisher would publish for a URDF, from joint positions (ROS-free).

For every URDF joint, the pose of its child link in its parent link: fixed joints once (what goes
on ``/tf_static``), movable ones per joint state (``/tf``). Per joint state (the recorder's hot
path) each movable joint's transform is computed in closed form, as robot_state_publisher does:
the joint's origin composed with its motion (a rotation about the axis by q, or a translation along
it). :meth:`TreePoses.world` and :meth:`TreePoses.pinocchio_moving` give the same from Pinocchio's
forward kinematics of the URDF (``pin.buildModelFromXML``, ``T_parent_child = oMf(parent)^-1
oMf(child)``), and the tests hold all of them equal to MuJoCo's link poses. Rotations are unit
quaternions ``(x, y, z, w)``, as geometry_msgs/Quaternion orders them.

Joints a joint state does not name stay where the arm system locks them by default
(:mod:`ilc_ros.core.models.robot`: 0, or the middle of the range when 0 is outside it); a
``<mimic>`` joint follows its leader (``multiplier * leader + offset``), as in
robot_state_publisher. Continuous joints are Pinocchio's ``(cos, sin)`` pairs; planar and
floating joints stay at their neutral configuration.
"""

from dataclasses import dataclass
import math

import numpy as np
import pinocchio as pin

from ilc_ros.core.models.urdf import parse_urdf


@dataclass(frozen=True)
class Transform:
    """The pose of ``child`` in ``parent``: translation (m) and unit quaternion (x, y, z, w)."""

    parent: str
    child: str
    translation: tuple
    rotation: tuple


def _qmul(a, b):
    """Hamilton product of quaternions ``(x, y, z, w)``."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def _default_position(joint):
    """Return the default locked position of a joint: 0, or its range's middle if 0 is out."""
    lo, hi = joint.lower, joint.upper
    if lo is not None and hi is not None and not lo <= 0.0 <= hi:
        return 0.5 * (lo + hi)
    return 0.0


class TreePoses:
    """The link transforms of one URDF (see the module docstring).

    Parameters
    ----------
    urdf_text : str
        The URDF (a ``robot_description``).

    Attributes
    ----------
    root : str
        The root link (the frame everything else hangs from).
    joint_names : tuple of str
        The movable joints that joint states may name.
    """

    def __init__(self, urdf_text):
        self.urdf = parse_urdf(urdf_text)
        self.model = pin.buildModelFromXML(urdf_text)
        self.data = self.model.createData()
        self.root = self.urdf.root
        frame = {}
        for link in self.urdf.links:
            if self.model.existFrame(link.name, pin.BODY):
                frame[link.name] = self.model.getFrameId(link.name, pin.BODY)
        self._frame = frame
        self._fixed = [j for j in self.urdf.joints if j.kind == 'fixed'
                       and j.parent in frame and j.child in frame]
        self._moving = [j for j in self.urdf.joints if j.kind != 'fixed'
                        and j.parent in frame and j.child in frame]
        self.joint_names = tuple(j.name for j in self._moving if j.mimic is None)
        self._mimics = [j for j in self._moving if j.mimic is not None]
        self._neutral = pin.neutral(self.model)
        self._slots = []              # (name, idx_q, nq) of each movable Pinocchio joint
        for j in self._moving:
            if self.model.existJointName(j.name):
                pj = self.model.joints[self.model.getJointId(j.name)]
                self._slots.append((j.name, pj.idx_q, pj.nq))
        self._defaults = {j.name: _default_position(j) for j in self._moving}
        self._closed = []             # (joint, origin xyz, origin quaternion, unit axis, R axis)
        for j in self._moving:
            rot = pin.rpy.rpyToMatrix(*(float(a) for a in j.rpy))
            quat = tuple(pin.Quaternion(rot).coeffs().tolist())
            axis = np.asarray(j.axis, dtype=float)
            axis = axis / np.linalg.norm(axis)
            self._closed.append((j, tuple(float(v) for v in j.xyz), quat, tuple(axis.tolist()),
                                 tuple((rot @ axis).tolist())))

    def configuration(self, positions):
        """Return Pinocchio's q for ``{joint name: position}`` (others at their defaults)."""
        values = dict(self._defaults)
        values.update({k: float(v) for k, v in positions.items() if k in values})
        for j in self._mimics:
            if j.mimic.joint in values:
                values[j.name] = j.mimic.multiplier * values[j.mimic.joint] + j.mimic.offset
        q = self._neutral.copy()
        for name, idx, nq in self._slots:
            if nq == 1:
                q[idx] = values[name]
            elif nq == 2:             # continuous: (cos, sin)
                q[idx], q[idx + 1] = np.cos(values[name]), np.sin(values[name])
        return q

    def _relative(self, joint):
        placement = self.data.oMf[self._frame[joint.parent]].actInv(
            self.data.oMf[self._frame[joint.child]])
        quat = pin.Quaternion(placement.rotation).coeffs()      # x, y, z, w
        return Transform(joint.parent, joint.child, tuple(placement.translation.tolist()),
                         tuple(quat.tolist()))

    def static(self):
        """Return the transforms of the fixed joints (``/tf_static``)."""
        pin.framesForwardKinematics(self.model, self.data, pin.neutral(self.model))
        return [self._relative(j) for j in self._fixed]

    def _values(self, names, positions):
        values = dict(self._defaults)
        if hasattr(positions, 'tolist'):
            positions = positions.tolist()          # Python floats: cheaper than numpy scalars
        values.update({k: float(v) for k, v in zip(names, positions) if k in values})
        for j in self._mimics:
            if j.mimic.joint in values:
                values[j.name] = j.mimic.multiplier * values[j.mimic.joint] + j.mimic.offset
        return values

    def moving(self, names, positions):
        """Return the transforms of the movable joints for one joint state (``/tf``).

        Parameters
        ----------
        names : sequence of str
            The joint state's names (unknown ones are ignored).
        positions : sequence of float
            Their positions (rad, m), as many as names.
        """
        values = self._values(names, positions)
        out = []
        for j, xyz, quat, axis, moved in self._closed:
            q = values[j.name]
            if j.kind == 'prismatic':
                out.append(Transform(j.parent, j.child, (xyz[0] + moved[0] * q,
                                                         xyz[1] + moved[1] * q,
                                                         xyz[2] + moved[2] * q), quat))
            else:
                s = math.sin(0.5 * q)
                out.append(Transform(j.parent, j.child, xyz, _qmul(quat, (
                    axis[0] * s, axis[1] * s, axis[2] * s, math.cos(0.5 * q)))))
        return out

    def pinocchio_moving(self, names, positions):
        """Return :meth:`moving`'s transforms from Pinocchio's forward kinematics instead."""
        pin.framesForwardKinematics(self.model, self.data,
                                    self.configuration(dict(zip(names, positions))))
        return [self._relative(j) for j in self._moving]

    def world(self, names, positions):
        """Return ``{link: (4, 4) homogeneous pose in the root frame}`` of every link."""
        pin.framesForwardKinematics(self.model, self.data,
                                    self.configuration(dict(zip(names, positions))))
        return {link: self.data.oMf[f].homogeneous.copy() for link, f in self._frame.items()}


def compose(transforms, root, link):
    """Return the (4, 4) pose of ``link`` in ``root`` by chaining parent-child transforms."""
    by_child = {t.child: t for t in transforms}
    pose = np.eye(4)
    while link != root:
        t = by_child[link]
        x, y, z, w = t.rotation
        step = np.eye(4)
        step[:3, :3] = pin.Quaternion(w, x, y, z).toRotationMatrix()
        step[:3, 3] = t.translation
        pose = step @ pose
        link = t.parent
    return pose
