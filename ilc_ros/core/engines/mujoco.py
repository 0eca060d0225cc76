"""The MuJoCo engine: the same URDF stepped by MuJoCo's RK4, torque held in ``qfrc_applied``.

:func:`mujoco_model` loads ``arm.urdf`` with ``mujoco.MjSpec.from_string`` and sets what the
URDF cannot say, so that MuJoCo simulates the rigid-body model Pinocchio builds from the same
text:

- integrator RK4, ``timestep = dt / substeps`` (one :meth:`MujocoPlant.step` is ``substeps``
  ``mj_step`` calls with the clipped torque held in ``qfrc_applied``);
- ``dof_armature`` = ``arm.armature``, ``dof_damping`` = ``arm.damping`` (MuJoCo's passive
  ``-D v``, inside every RK4 stage like the Pinocchio plant's), ``dof_frictionloss`` =
  ``arm.friction`` (MuJoCo's dry friction, a soft constraint: *not* the Pinocchio plant's
  smooth Coulomb torque, so the engines differ when friction is on);
- joint limits off (a soft constraint would act only in MuJoCo; the plant reports a limit
  instead, :meth:`MujocoPlant.limit_violation`), contacts and equality constraints off (a
  ``<mimic>`` would be one; Pinocchio ignores it), no automatic reset on a diverged state;
- gravity = ``arm.model.gravity`` (the URDF convention, -9.81 m/s^2 along the base z);
- inertias MuJoCo's compiler refuses (an eigenvalue <= 0, or principal moments violating the
  triangle inequality ``A + B >= C``, as in the PUMA 560 of Armstrong et al. whose link 3 has
  0.066 + 0.0125 < 0.086 kg m^2 and link 1 only Izz): compiled with a placeholder, then the
  body's mass, centre of mass and inertia are written into the compiled model from Pinocchio's
  model of the same URDF. MuJoCo's dynamics take any symmetric inertia; only its compiler
  checks physical realisability.
"""

import numpy as np

from ilc_ros.core.engines._common import (as_torque, check_damping_step, check_dt,
                                          check_mass, clip, effort_limits, first_violation,
                                          limit_arrays, payload_point, per_joint)
from ilc_ros.core.errors import IlcConfigError, IlcDimensionError, IlcValueError


def _mujoco():
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - mujoco is a dependency
        raise IlcConfigError(f'the mujoco engine needs the mujoco package: {exc}') from None
    return mujoco


def _refused_inertia(full):
    """Tell whether MuJoCo's compiler would refuse this inertia (3x3, about the COM)."""
    eig = np.linalg.eigvalsh(full)
    scale = max(float(eig[-1]), 1e-300)
    return bool(eig[0] <= 1e-9 * scale or eig[0] + eig[1] < eig[2] * (1.0 + 1e-9))


def _full_inertia(body):
    """Return the spec body's inertia as a 3x3 matrix in its inertial frame (kg m^2)."""
    full = np.asarray(body.fullinertia, dtype=float)
    if not np.isnan(full[0]):
        ixx, iyy, izz, ixy, ixz, iyz = full
        return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    return np.diag(np.asarray(body.inertia, dtype=float))


def _principal(mujoco, inertia):
    """Return the principal moments (3,) of a 3x3 inertia and the quaternion of their axes."""
    w, vecs = np.linalg.eigh(0.5 * (inertia + inertia.T))
    if np.linalg.det(vecs) < 0:
        vecs[:, 2] = -vecs[:, 2]
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(vecs).reshape(-1))
    return w, quat


def _body_inertia(mujoco, mass, com, inertia, m, bid):
    """Write mass (kg), COM (m, body frame) and inertia about it (3x3) into body ``bid``."""
    w, quat = _principal(mujoco, inertia)
    m.body_mass[bid] = mass
    m.body_ipos[bid] = com
    m.body_iquat[bid] = quat
    m.body_inertia[bid] = w


def mujoco_model(arm, dt=None, substeps=1):
    """Build the MuJoCo model of ``arm`` (module docstring: what is set and why).

    Parameters
    ----------
    arm : ilc_ros.core.models.robot.ArmModel
        The arm; ``arm.urdf`` must load in MuJoCo (no meshes).
    dt : float or None
        Sample period (s); None keeps MuJoCo's default timestep (0.002 s).
    substeps : int
        RK4 steps per sample: ``timestep = dt / substeps``.

    Returns
    -------
    mujoco.MjModel
        Joints in ``arm.joint_names`` (verified by name), every one a hinge or slide joint.
    """
    mujoco = _mujoco()
    names = tuple(arm.joint_names)
    try:
        spec = mujoco.MjSpec.from_string(arm.urdf)
    except Exception as exc:    # mujoco raises ValueError with its parser's message
        raise IlcConfigError(f'{arm.name}: MuJoCo cannot load the URDF: '
                             f'{" ".join(str(exc).split())}') from None
    spec.compiler.fusestatic = True     # fixed links merge into their parent, as in Pinocchio
    spec_joints = [j.name for j in spec.joints]
    if sorted(spec_joints) != sorted(names):
        raise IlcConfigError(f'{arm.name}: MuJoCo sees the joints {spec_joints}, the arm has '
                             f'{list(names)}')
    damping = per_joint(arm, 'damping')
    friction = per_joint(arm, 'friction')
    armature = per_joint(arm, 'armature')
    for i, name in enumerate(names):
        j = spec.joint(name)
        if j.type not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            raise IlcConfigError(f'{arm.name}: joint {name!r} is not a revolute or prismatic '
                                 'joint in MuJoCo')
        j.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        j.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
        # damping/stiffness: [linear, higher-order polynomial terms] (mjNPOLY + 1)
        j.damping = np.array([damping[i]] + [0.0] * (len(j.damping) - 1))
        j.stiffness = np.zeros(len(j.stiffness))
        j.frictionloss = float(friction[i])
        j.armature = float(armature[i])
    repaired = []
    for body in spec.bodies:
        if body.joints and body.explicitinertial and _refused_inertia(_full_inertia(body)):
            repaired.append((body.name, body.joints[0].name))
            body.fullinertia = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]
            body.mass = max(float(body.mass), 1.0)
    opt = spec.option
    opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    if dt is not None:
        dt, substeps = check_dt(dt, substeps)
        opt.timestep = dt / substeps
    opt.gravity = np.array(arm.model.gravity.linear, dtype=float)
    dsbl = mujoco.mjtDisableBit
    opt.disableflags |= int(dsbl.mjDSBL_CONTACT | dsbl.mjDSBL_LIMIT | dsbl.mjDSBL_EQUALITY
                            | dsbl.mjDSBL_AUTORESET)
    try:
        m = spec.compile()
    except Exception as exc:
        raise IlcConfigError(f'{arm.name}: MuJoCo cannot compile the URDF: '
                             f'{" ".join(str(exc).split())}') from None
    if repaired:
        model = arm.model
        for body_name, joint_name in repaired:
            inertia = model.inertias[model.getJointId(joint_name)]
            bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body_name)
            _body_inertia(mujoco, inertia.mass, inertia.lever, inertia.inertia, m, bid)
        mujoco.mj_setConst(m, mujoco.MjData(m))
    return m


class MujocoPlant:
    """An :class:`ArmModel` stepped by MuJoCo (RK4), same interface as the Pinocchio plant.

    Parameters
    ----------
    arm : ilc_ros.core.models.robot.ArmModel
        The arm.
    dt : float
        Sample period (s) over which each command is held.
    substeps : int
        ``mj_step`` calls (RK4 steps) per sample (>= 1).

    Attributes
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
        The MuJoCo model (:func:`mujoco_model`) and its state.
    q, dq : ndarray, shape (n,)
        State after the last step (rad, rad/s), in ``joint_names`` order.
    """

    engine = 'mujoco'

    def __init__(self, arm, dt, substeps=1):
        mujoco = self._mj = _mujoco()
        self.dt, self.substeps = check_dt(dt, substeps)
        self._h = self.dt / self.substeps
        self.arm = arm
        self.joint_names = tuple(arm.joint_names)
        self.torque_limits = effort_limits(arm)
        self._neg_limits = -self.torque_limits
        self.damping = per_joint(arm, 'damping')
        self.friction = per_joint(arm, 'friction')
        self.armature = per_joint(arm, 'armature')
        self.lower, self.upper, self.velocity_limits = limit_arrays(arm)
        check_damping_step(arm, self.armature, self.damping, self.lower, self.upper, self.dt,
                           self.substeps)
        self.model = mujoco_model(arm, self.dt, self.substeps)
        self.data = mujoco.MjData(self.model)
        jids = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, n)
                for n in self.joint_names]
        self._qadr = np.array([self.model.jnt_qposadr[j] for j in jids])
        self._vadr = np.array([self.model.jnt_dofadr[j] for j in jids])
        self._bodies = [int(self.model.jnt_bodyid[j]) for j in jids]
        n = len(self.joint_names)
        if self.model.nq != n or self.model.nv != n:
            raise IlcConfigError(f'{arm.name}: MuJoCo model has nq {self.model.nq}, nv '
                                 f'{self.model.nv}; the arm has {n} joints')
        self._inertial0 = (self.model.body_mass.copy(), self.model.body_ipos.copy(),
                           self.model.body_iquat.copy(), self.model.body_inertia.copy())
        self.payload = (0.0, None)
        self.q = np.zeros(n)
        self.dq = np.zeros(n)
        self.t = 0.0
        self._in_order = bool(np.array_equal(self._qadr, np.arange(n))
                              and np.array_equal(self._vadr, np.arange(n)))
        self.reset(self.q, self.dq)

    def reset(self, q0, dq0):
        """Put the arm at ``(q0, dq0)`` (rad, rad/s, shape (n,)) and the trial clock at 0."""
        n = len(self.joint_names)
        q = np.array(q0, dtype=float).reshape(-1)
        dq = np.array(dq0, dtype=float).reshape(-1)
        if q.shape != (n,) or dq.shape != (n,):
            raise IlcDimensionError(f'{self.arm.name}: initial state must have {n} joints '
                                    f'({list(self.joint_names)})')
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
            raise IlcValueError(f'{self.arm.name}: initial state contains NaN or Inf')
        mj, m, d = self._mj, self.model, self.data
        mj.mj_resetData(m, d)
        d.qpos[self._qadr] = q
        d.qvel[self._vadr] = dq
        self.q, self.dq, self.t = q, dq, 0.0
        self._warn0 = int(d.warning[mj.mjtWarning.mjWARN_BADQACC].number)

    def step(self, tau_cmd):
        """Hold ``tau_cmd`` (N m, shape (n,)), clipped to the effort limits, over one sample.

        Returns ``(applied, saturated)`` as the Pinocchio plant does; a NaN/Inf or a wrong
        length raises (naming the joint) before anything changes. A diverging state is not
        reset (MuJoCo's automatic reset is off): it shows in ``q``/``dq`` and
        :meth:`limit_violation`, as in the Pinocchio plant.
        """
        tau = as_torque(tau_cmd, self.joint_names)
        applied, saturated = clip(tau, self.torque_limits, self._neg_limits)
        d = self.data
        if self._in_order:
            d.qfrc_applied[:] = applied
            self._mj.mj_step(self.model, d, self.substeps)
            self.q = d.qpos.copy()
            self.dq = d.qvel.copy()
        else:
            d.qfrc_applied[self._vadr] = applied
            self._mj.mj_step(self.model, d, self.substeps)
            self.q = d.qpos[self._qadr]
            self.dq = d.qvel[self._vadr]
        self.t += self.dt
        return applied, saturated

    @property
    def warnings(self):
        """Count the bad-acceleration warnings of MuJoCo (NaN, Inf, > 1e10) since the reset."""
        return int(self.data.warning[self._mj.mjtWarning.mjWARN_BADQACC].number) - self._warn0

    def limit_violation(self):
        """Return the first joint outside its position or velocity limit now, or None."""
        return first_violation(self.q, self.dq, self.joint_names, self.lower, self.upper,
                               self.velocity_limits)

    def set_payload(self, mass, frame=None):
        """Attach a point mass (kg) at ``frame`` (None: the last link's origin); 0 removes it.

        The point is located with the arm's Pinocchio model (the frame's placement in its
        joint's frame, which is the MuJoCo body frame of that joint); the body's mass, centre
        of mass and inertia are updated and ``mj_setConst`` recomputes what depends on them.
        """
        mj, m = self._mj, self.model
        mass = check_mass(mass)
        jid, point = payload_point(self.arm.model, frame, self.joint_names)
        mass0, ipos0, iquat0, inertia0 = self._inertial0
        m.body_mass[:] = mass0
        m.body_ipos[:] = ipos0
        m.body_iquat[:] = iquat0
        m.body_inertia[:] = inertia0
        if mass > 0.0:
            bid = self._bodies[self.joint_names.index(self.arm.model.names[jid])]
            rot = np.zeros(9)
            mj.mju_quat2Mat(rot, iquat0[bid])
            rot = rot.reshape(3, 3)
            m0, c0 = float(mass0[bid]), ipos0[bid]
            total = m0 + mass
            com = (m0 * c0 + mass * point) / total
            inertia = rot @ np.diag(inertia0[bid]) @ rot.T
            for mi, ci in ((m0, c0), (mass, point)):
                r = ci - com
                inertia = inertia + mi * (r.dot(r) * np.eye(3) - np.outer(r, r))
            _body_inertia(mj, total, com, inertia, m, bid)
        mj.mj_setConst(m, mj.MjData(m))     # a scratch MjData: the state is kept
        self.payload = (mass, frame)
