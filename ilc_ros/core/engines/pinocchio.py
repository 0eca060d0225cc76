"""The Pinocchio engine: :class:`ManipulatorPlant`'s RK4 with joint damping and friction.

The arm is ``M(q) ddq + C(q, dq) dq + g(q) = tau - D dq - f(dq)`` with ``M`` including the
armature (``model.armature``, rotor inertia on the diagonal), ``D`` the URDF's viscous
``<dynamics damping>`` and ``f`` its Coulomb ``<dynamics friction>``. Both joint torques are
evaluated inside every RK4 stage (they depend on the stage's velocity), the command is clipped
to the effort limits and held over the sample, exactly as :class:`ManipulatorPlant` does; with
no damping and no friction the plant *is* a :class:`ManipulatorPlant` (the same operations, bit
for bit).

Friction's discontinuity
------------------------
Coulomb friction ``F sign(v)`` is discontinuous at ``v = 0``: an explicit RK4 step across a
velocity reversal, or at rest under a torque below ``F``, would chatter. This plant uses the
smooth model ``f(v) = F tanh(v / v_s)`` per joint: the Coulomb torque for ``|v| >> v_s``, a
steep viscous friction ``(F / v_s) v`` near rest (so an arm under a small torque creeps at
``v ~ v_s tau / F`` instead of sticking). Its slope ``F / v_s`` is a stiffness for the explicit
integrator: the linearised velocity dynamics ``-M(q)^-1 (D + diag(F / v_s))`` must keep
``h lambda`` inside RK4's stability interval (about 2.785 on the negative real axis).

By default ``v_s`` is sized per joint from the model: the slopes ``F_i / v_s,i`` are in
proportion to each joint's smallest effective inertia ``1 / max_q (M(q)^-1)_ii`` (a heavy
proximal joint gets a sharp friction, a light wrist a blunt one), scaled so that the friction's
``h lambda_max(M^-1 diag(F / v_s))`` is ``FRICTION_STIFFNESS`` (0.5) at the worst of 65 seeded
configurations inside the position limits (``_common.velocity_eigenvalue``). ``v_s`` is
proportional to the RK4 step ``h = dt / substeps``: more substeps (or armature) give a sharper
friction. For example at 5 ms, the bundled Z1 (no armature, 6 substeps) gets
``v_s = 0.08 .. 0.33`` rad/s on joints 1-3 and 5.4 rad/s on its light last link (one scale
for all joints would be 2.6 rad/s). A given ``friction_velocity`` (one or per joint) is kept
unless the friction's ``h lambda`` would exceed 2.0.

A plant whose damping plus friction share exceeds ``h lambda = 2.0`` (``_common.RK4_BOUND``)
is refused with the fewest substeps that would do (``min_substeps``): light links with URDF
damping cannot be stepped explicitly at 5 ms (without armature the bundled Z1 needs 4 substeps
on MuJoCo, 6 here with friction; the xArm7, damping 10 N m s/rad, 38 and 50). The same check
guards the MuJoCo plant (its RK4 steps the same damping explicitly).

MuJoCo's ``frictionloss`` (what the MuJoCo engine uses for the same URDF number) is a
different model: a dry friction solved as a soft constraint. The engines agree only with
friction off.
"""

import numpy as np
import pinocchio as pin

from ilc_ros.core.engines._common import (as_torque, check_damping_step, check_dt,
                                          check_mass, clip, effort_limits, first_violation,
                                          limit_arrays, max_minv_diagonal, payload_point,
                                          per_joint, RK4_BOUND, velocity_eigenvalue)
from ilc_ros.core.errors import IlcConfigError, IlcDimensionError, IlcValueError
from ilc_ros.core.models.manipulator import ManipulatorPlant, ManipulatorStack

_aba = pin.aba

FRICTION_STIFFNESS = 0.5    # the friction slope's share of h * lambda by default


class PinocchioPlant(ManipulatorPlant):
    """An :class:`ArmModel` integrated by Pinocchio's ABA and RK4, damping and friction inside.

    Parameters
    ----------
    arm : ilc_ros.core.models.robot.ArmModel
        The arm (``model`` with nq == nv, ``joint_names`` its joints in model order).
    dt : float
        Sample period (s) over which each command is held.
    substeps : int
        RK4 steps per sample (>= 1); the RK4 step is ``h = dt / substeps``.
    friction_velocity : float, array_like (n,) or None
        ``v_s`` (rad/s, or m/s for a prismatic joint) of the smooth Coulomb friction
        ``F tanh(v / v_s)``, one for all joints or one per joint; None sizes it per joint from
        the model (module docstring).

    Attributes
    ----------
    q, dq : ndarray, shape (n,)
        State after the last step (rad, rad/s).
    damping, friction, armature : ndarray, shape (n,)
        N m s/rad, N m, kg m^2 (N s/m, N, kg for prismatic joints).
    friction_velocity : ndarray, shape (n,)
        The ``v_s`` in use per joint (inf where there is no friction).
    """

    engine = 'pinocchio'

    def __init__(self, arm, dt, substeps=1, friction_velocity=None):
        dt, substeps = check_dt(dt, substeps)
        self.arm = arm
        self.joint_names = tuple(arm.joint_names)
        model = pin.Model(arm.model)        # own copy: a payload edits it
        names = tuple(model.names)[1:]
        if model.nq != model.nv or names != self.joint_names:
            raise IlcConfigError(f'{arm.name}: the Pinocchio model must have exactly the joints '
                                 f'{list(self.joint_names)} with nq == nv; it has {list(names)}'
                                 f' (nq {model.nq}, nv {model.nv})')
        self.damping = per_joint(arm, 'damping')
        self.friction = per_joint(arm, 'friction')
        self.armature = per_joint(arm, 'armature')
        model.armature = self.armature.copy()
        self._base_model = model
        super().__init__(pin.Model(model), effort_limits(arm), dt, substeps)
        self.lower, self.upper, self.velocity_limits = limit_arrays(arm)
        self.payload = (0.0, None)
        h = self._h
        self.friction_velocity = self._friction_scale(model, h, friction_velocity)
        self._inv_vs = 1.0 / self.friction_velocity       # 0 where there is no friction
        share = h * velocity_eigenvalue(model, self.friction * self._inv_vs, self.lower,
                                        self.upper)
        if share > RK4_BOUND:
            raise IlcConfigError(
                f'{arm.name}: friction_velocity {friction_velocity!r} rad/s makes the RK4 step '
                f'of {h:g} s unstable (h * lambda = {share:.3g} > {RK4_BOUND}); use >= '
                f'{share / RK4_BOUND:.3g} times it')
        check_damping_step(arm, self.armature, self.damping, self.lower, self.upper, dt, substeps,
                           extra=share, extra_scales=friction_velocity is not None)
        if np.any(self.friction):
            self._accel = self._accel_friction
        elif np.any(self.damping):
            self._accel = self._accel_damped
        # else: ManipulatorPlant._accel, the bare ABA (bit for bit the old plant)

    def _friction_scale(self, model, h, given):
        """Per-joint ``v_s`` (n,): given (scalar or (n,)), or sized from the model."""
        n = model.nv
        has = self.friction > 0.0
        if given is not None:
            v_s = np.broadcast_to(np.asarray(given, dtype=float), (n,)).copy() \
                if np.ndim(given) <= 1 and np.size(given) in (1, n) else None
            if v_s is None or not np.all(np.isfinite(v_s) & (v_s > 0.0)):
                raise IlcConfigError(f'{self.arm.name}: friction_velocity must be one or {n} '
                                     f'finite values > 0 (rad/s); got {given!r}')
            return np.where(has, v_s, np.inf)
        if not has.any():
            return np.full(n, np.inf)
        # Each joint's slope F_i / v_s,i in proportion to its effective inertia 1 / (M^-1)_ii
        # (the largest (M^-1)_ii over the sampled configurations), scaled so that the worst
        # h * lambda_max(M^-1 diag(F / v_s)) is FRICTION_STIFFNESS: a heavy joint gets a
        # sharper friction than a light one, every one within the same stability margin.
        minv_ii = max_minv_diagonal(model, self.lower, self.upper)
        slope = np.where(has, 1.0 / minv_ii, 0.0)
        lam = velocity_eigenvalue(model, slope, self.lower, self.upper)
        slope *= FRICTION_STIFFNESS / (h * lam)
        with np.errstate(divide='ignore'):
            return np.where(has, self.friction / slope, np.inf)

    def friction_torque(self, dq):
        """Return the friction torque ``F tanh(dq / v_s)`` (N m) applied at velocity ``dq``."""
        return self.friction * np.tanh(np.asarray(dq, dtype=float) * self._inv_vs)

    def _accel_damped(self, q, v, tau):
        return _aba(self.model, self.data, q, v, tau - self.damping * v)

    def _accel_friction(self, q, v, tau):
        return _aba(self.model, self.data, q, v,
                    tau - self.damping * v - self.friction * np.tanh(v * self._inv_vs))

    def reset(self, q0, dq0):
        """Put the arm at ``(q0, dq0)`` (rad, rad/s, shape (n,)) and the trial clock at 0."""
        try:
            super().reset(q0, dq0)
        except (IlcDimensionError, IlcValueError) as exc:
            raise type(exc)(f'{self.arm.name}: {exc} ({list(self.joint_names)})') from None

    def step(self, tau_cmd):
        """Hold ``tau_cmd`` (N m, shape (n,)), clipped to the effort limits, over one sample.

        Returns
        -------
        applied : ndarray, shape (n,)
            The torque that acted over the sample (after the effort limits).
        saturated : ndarray of bool, shape (n,)
            Joints whose command exceeded its limit.

        Raises
        ------
        TorqueCommandError, TorqueShapeError
            NaN/Inf or a wrong length, naming the joint; the state is not changed.
        """
        tau = as_torque(tau_cmd, self.joint_names)
        applied, saturated = clip(tau, self.torque_limits, self._neg_limits)
        self._hold(applied)
        return applied, saturated

    def limit_violation(self):
        """Return the first joint outside its position or velocity limit now, or None."""
        return first_violation(self.q, self.dq, self.joint_names, self.lower, self.upper,
                               self.velocity_limits)

    def set_payload(self, mass, frame=None):
        """Attach a point mass (kg) at ``frame`` (None: the last link's origin); 0 removes it.

        The mass is added to the inertia of the joint body carrying the frame (between trials
        only; the friction scale is kept: a payload only makes the arm heavier).
        """
        mass = check_mass(mass)
        model = pin.Model(self._base_model)
        jid, point = payload_point(model, frame, self.joint_names)
        if mass > 0.0:
            model.inertias[jid] = model.inertias[jid] + pin.Inertia(mass, point,
                                                                    np.zeros((3, 3)))
        self.set_model(model)
        self.payload = (mass, frame)


class PinocchioStack(ManipulatorStack):
    """Several :class:`PinocchioPlant` stepped together (a sweep), damping and friction kept.

    :class:`ManipulatorStack` steps bare ABA (it would drop the damping and friction of a
    :class:`PinocchioPlant`); this stack adds ``-D v - F tanh(v / v_s)`` per plant inside every
    RK4 stage, one numpy expression for the whole stack, so a stacked run equals the plants run
    one by one (to round-off: the same operations on stacked arrays). ``sync()`` copies the
    state back into each plant, whose ``limit_violation()`` then reports.

    Parameters
    ----------
    plants : sequence of PinocchioPlant
        Plants with one joint count, ``dt`` and ``substeps`` (each with its own arm, payload).
    """

    def __init__(self, plants):
        plants = list(plants)
        for p in plants:
            if not isinstance(p, PinocchioPlant):
                raise IlcValueError(f'a PinocchioStack takes PinocchioPlants; got {type(p)}')
        super().__init__(plants)
        self.damping = np.array([p.damping for p in plants])
        self.friction = np.array([p.friction for p in plants])
        self._inv_vs = np.array([p._inv_vs for p in plants])
        if self.friction.any():
            self._accel = self._accel_friction
        elif self.damping.any():
            self._accel = self._accel_damped

    def _accel_damped(self, q, v, tau):
        return ManipulatorStack._accel(self, q, v, tau - self.damping * v)

    def _accel_friction(self, q, v, tau):
        return ManipulatorStack._accel(
            self, q, v, tau - self.damping * v - self.friction * np.tanh(v * self._inv_vs))
