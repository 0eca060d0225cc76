"""What the external-robot pieces need of an arm: limits, gravity, the joint-space PD law.

An *arm* is anything shaped like :class:`ilc_ros.core.models.robot.ArmModel`: ``model`` (a
fixed-base ``pinocchio.Model`` with ``nq == nv``), ``lower``, ``upper`` (position limits, rad or
m, +-inf where none), ``velocity_limits`` (rad/s or m/s, inf where none) and ``effort_limits``
(N m or N, finite and > 0), each of shape ``(n,)`` in the model's joint order, and optionally
``joint_names`` (else the model's). Only these members are read, so tests build a stand-in from
any Pinocchio model.
"""

import math

import numpy as np
import pinocchio as pin

from ilc_ros.core.errors import IlcConfigError, IlcValueError


class ArmDynamics:
    """The checked limits of an arm and the model terms the PD laws use (gravity, mass diagonal).

    Parameters
    ----------
    arm : ArmModel-like
        See the module docstring.
    who : str
        Name used in error messages (``'homing'``, ``'hold'``, ...).
    """

    def __init__(self, arm, who='arm'):
        model = getattr(arm, 'model', None)
        if model is None or not hasattr(model, 'nv'):
            raise IlcConfigError(f'{who}: the arm has no Pinocchio model')
        if model.nq != model.nv:
            raise IlcConfigError(f'{who}: the arm model must have nq == nv; got nq = {model.nq},'
                                 f' nv = {model.nv}')
        self.model = model
        self.data = model.createData()
        self.n = n = int(model.nv)
        names = getattr(arm, 'joint_names', None) or tuple(model.names[1:])
        self.joint_names = tuple(str(name) for name in names)
        if len(self.joint_names) != n:
            raise IlcConfigError(f'{who}: the arm names {len(self.joint_names)} joints for '
                                 f'{n} model velocities')
        self.lower = self._vector(arm, 'lower', who, allow_inf=True)
        self.upper = self._vector(arm, 'upper', who, allow_inf=True)
        self.velocity_limits = self._vector(arm, 'velocity_limits', who, allow_inf=True)
        self.effort_limits = self._vector(arm, 'effort_limits', who, allow_inf=False)
        for name, values in (('velocity_limits', self.velocity_limits),
                             ('effort_limits', self.effort_limits)):
            bad = np.nonzero(~(values > 0.0))[0]
            if bad.size:
                j = int(bad[0])
                raise IlcConfigError(f'{who}: {name} of {self.joint_names[j]} must be > 0; '
                                     f'got {values[j]}')
        self._neg_limits = -self.effort_limits
        bad = np.nonzero(self.lower > self.upper)[0]
        if bad.size:
            j = int(bad[0])
            raise IlcConfigError(f'{who}: {self.joint_names[j]} has lower limit {self.lower[j]}'
                                 f' above its upper limit {self.upper[j]}')

    def _vector(self, arm, name, who, allow_inf):
        value = getattr(arm, name, None)
        if value is None:
            raise IlcConfigError(f'{who}: the arm has no {name}')
        try:
            arr = np.array(value, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise IlcConfigError(f'{who}: arm {name} is not numeric: {value!r}') from None
        if arr.shape != (self.n,):
            raise IlcConfigError(f'{who}: arm {name} must have {self.n} values; got {arr.size}')
        # pinocchio writes "no limit" as +-DBL_MAX: treat it as infinite
        huge = np.abs(arr) >= 1e300
        arr[huge] = np.sign(arr[huge]) * np.inf
        if np.any(np.isnan(arr)) or (not allow_inf and not np.all(np.isfinite(arr))):
            raise IlcConfigError(f'{who}: arm {name} must be finite numbers; got {arr.tolist()}')
        arr.setflags(write=False)
        return arr

    # ------------------------------------------------------------------ checks
    def gains(self, name, value, who, allow_zero=False):
        """Return a per-joint gain vector (a scalar is repeated), finite and > 0 (or >= 0)."""
        try:
            arr = np.array(value, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise IlcConfigError(f'{who}: {name} is not numeric: {value!r}') from None
        if arr.size == 1:
            arr = np.repeat(arr, self.n)
        if arr.shape != (self.n,):
            raise IlcConfigError(f'{who}: {name} must have 1 or {self.n} values; got {arr.size}')
        ok = (arr >= 0.0) if allow_zero else (arr > 0.0)
        bad = np.nonzero(~(ok & np.isfinite(arr)))[0]
        if bad.size:
            j = int(bad[0])
            need = '>= 0' if allow_zero else '> 0'
            raise IlcConfigError(f'{who}: {name} of {self.joint_names[j]} must be finite and '
                                 f'{need}; got {arr[j]}')
        return arr

    def state(self, who, q, dq=None):
        """Return ``q`` (and ``dq``) as float arrays of shape (n,), finite, else IlcValueError.

        Float64 arrays of the right shape are returned as they are (not copied): copy what you
        keep.
        """
        n = self.n
        if (type(q) is np.ndarray and q.dtype == np.float64 and q.shape == (n,)
                and math.isfinite(q.dot(q))):
            if dq is None:
                return q
            if (type(dq) is np.ndarray and dq.dtype == np.float64 and dq.shape == (n,)
                    and math.isfinite(dq.dot(dq))):
                return q, dq             # fast path: the arrays as given (not copies)
        out = []
        for label, value in (('position', q), ('velocity', dq)):
            if label == 'velocity' and dq is None:
                break
            try:
                arr = np.array(value, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise IlcValueError(f'{who}: {label} is not numeric: {value!r}') from None
            if arr.shape != (self.n,):
                raise IlcValueError(f'{who}: {label} has {arr.size} values, expected {self.n}')
            bad = np.nonzero(~np.isfinite(arr))[0]
            if bad.size:
                j = int(bad[0])
                raise IlcValueError(f'{who}: {label} of {self.joint_names[j]} is {arr[j]}')
            out.append(arr)
        return out[0] if len(out) == 1 else tuple(out)

    def within_position_limits(self, who, q, what):
        """Refuse (IlcConfigError) a position outside the arm's limits, naming the joint."""
        bad = np.nonzero((q < self.lower) | (q > self.upper))[0]
        if bad.size:
            j = int(bad[0])
            raise IlcConfigError(f'{who}: {what} of {self.joint_names[j]} is {q[j]:.6g}, outside'
                                 f' its limits [{self.lower[j]:.6g}, {self.upper[j]:.6g}]')

    # ------------------------------------------------------------------ model terms
    def gravity(self, q):
        """Generalized gravity torque ``g(q)`` (N m), a new array."""
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, q), dtype=float)

    def mass_diagonal(self, q):
        """Diagonal of the joint-space inertia matrix ``M(q)`` (kg m^2), armature included."""
        return np.array(np.diag(pin.crba(self.model, self.data, q)), dtype=float)

    def clip(self, tau):
        """Clip an effort to the limits; returns ``(clipped, saturated_mask)``."""
        clipped = np.minimum(np.maximum(tau, self._neg_limits), self.effort_limits)
        return clipped, clipped != tau

    def pd_gravity(self, q, dq, q_d, dq_d, kp, kd):
        """``g(q) + kp (q_d - q) + kd (dq_d - dq)`` clipped to the effort limits (N m)."""
        tau = self.gravity(q) + kp * (q_d - q) + kd * (dq_d - dq)
        return self.clip(tau)


def sized_pd(arm, q, bandwidth=2.0, damping=1.0):
    """PD gains placing each joint's decoupled loop at ``bandwidth`` Hz with ``damping``.

    ``kp_i = M_ii(q) w^2`` and ``kd_i = 2 zeta M_ii(q) w`` with ``w = 2 pi bandwidth`` rad/s and
    ``M_ii`` the inertia matrix diagonal at ``q`` (armature included): the loop
    ``M_ii de'' + kd de' + kp e = 0`` of a joint that sees only its own inertia. Keep the
    bandwidth well below the loop's rate (``w dt`` << 1) and the arm's resonances.

    Returns
    -------
    kp : ndarray, shape (n,)
        N m/rad.
    kd : ndarray, shape (n,)
        N m s/rad.
    """
    dyn = arm if isinstance(arm, ArmDynamics) else ArmDynamics(arm, 'sized_pd')
    if not (np.isfinite(bandwidth) and bandwidth > 0.0):
        raise IlcConfigError(f'sized_pd: bandwidth must be finite and > 0 Hz; got {bandwidth}')
    if not (np.isfinite(damping) and damping > 0.0):
        raise IlcConfigError(f'sized_pd: damping must be finite and > 0; got {damping}')
    q = dyn.state('sized_pd', q)
    m = dyn.mass_diagonal(q)
    w = 2.0 * np.pi * float(bandwidth)
    return m * w * w, 2.0 * float(damping) * m * w
