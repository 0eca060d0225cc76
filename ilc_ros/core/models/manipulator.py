"""Rigid-body plant: zero-order-hold torque, RK4 integration, actuator limits, disturbances.

The plant is ``D(q) ddq + B(q, dq) + G(q) + T_a(t) = T`` (eq. 1 of Kuc, Nam and Lee), solved for
``ddq`` with Pinocchio's ABA. The commanded torque is clipped to the actuator limits, whatever it
is, and held over each sample period ``dt``; ``substeps`` RK4 steps integrate one period.
"""

from dataclasses import dataclass
import math

import numpy as np
import pinocchio as pin

from ilc_ros.core.errors import IlcDimensionError, IlcValueError

_aba = pin.aba      # forward dynamics; returns a new array each call (no aliasing of data.ddq)


def rk4_stages(accel, q, v, tau1, tau2, tau4, h):
    """One classical RK4 step of ``ddq = accel(q, dq, tau)`` over ``h`` with a held torque.

    ``tau1``, ``tau2``, ``tau4``: the torque at the start, the middle and the end of the step (they
    differ only by a time-varying disturbance). Element-wise on arrays of any shape, so the
    single plant and the stacked plants do the very same operations. Returns ``(q, dq)``.
    """
    half = 0.5 * h
    a1 = accel(q, v, tau1)
    v2 = v + half * a1
    a2 = accel(q + half * v, v2, tau2)
    v3 = v + half * a2
    a3 = accel(q + half * v2, v3, tau2)
    v4 = v + h * a3
    a4 = accel(q + h * v3, v4, tau4)
    h6 = h / 6.0
    return q + h6 * (v + 2.0 * (v2 + v3) + v4), v + h6 * (a1 + 2.0 * (a2 + a3) + a4)


class _HeldTorque:
    """Hold a saturated torque over one sample period: ``substeps`` RK4 steps of ``_rk4``."""

    def _hold(self, applied):
        q, dq, t, h = self.q, self.dq, self.t, self._h
        for _ in range(self.substeps):
            q, dq = self._rk4(q, dq, applied, t, h)
            t += h
        self.q, self.dq = q, dq
        self.t += self.dt


@dataclass(frozen=True)
class SinusoidalDisturbance:
    """Repetitive disturbance torque ``T_a(t) = offset + amplitude * sin(2 pi f t + phase)``.

    All fields are per-joint tuples (N m, N m, Hz, rad); ``t`` is time since the trial start (s),
    so the disturbance repeats identically every trial.
    """

    amplitude: tuple
    frequency: tuple
    phase: tuple
    offset: tuple

    def __call__(self, t):
        """Disturbance torque (N m) at trial time ``t`` (s)."""
        return (np.asarray(self.offset) + np.asarray(self.amplitude)
                * np.sin(2.0 * np.pi * np.asarray(self.frequency) * t + np.asarray(self.phase)))

    @property
    def is_zero(self):
        """Whether the disturbance vanishes identically."""
        return not (np.any(self.amplitude) or np.any(self.offset))


@dataclass(frozen=True)
class PayloadSchedule:
    """A payload of ``mass`` kg from trial ``first_trial`` (1-based) on; none before."""

    mass: float = 0.0
    first_trial: int = 0     # 0: never

    def mass_at(self, trial):
        """Payload mass (kg) during trial number ``trial`` (1-based)."""
        if self.first_trial > 0 and trial >= self.first_trial:
            return float(self.mass)
        return 0.0


def _rk4_values(model, data, q, v, qa, va, tau, h):
    """:func:`rk4_stages` without a disturbance, element by element on Python floats.

    ``q``, ``v``: the state as lists of floats, ``qa``, ``va`` the same as arrays (for the first
    ABA call), ``tau`` an array. The same operations in the same order on the same float64
    values as rk4_stages on arrays: the same results bit for bit. Returns ``(q, v, qa, va)``.
    """
    array = np.array
    half = 0.5 * h
    a1 = _aba(model, data, qa, va, tau).tolist()
    v2 = [vi + half * ai for vi, ai in zip(v, a1)]
    a2 = _aba(model, data, array([qi + half * vi for qi, vi in zip(q, v)]), array(v2),
              tau).tolist()
    v3 = [vi + half * ai for vi, ai in zip(v, a2)]
    a3 = _aba(model, data, array([qi + half * vi for qi, vi in zip(q, v2)]), array(v3),
              tau).tolist()
    v4 = [vi + h * ai for vi, ai in zip(v, a3)]
    a4 = _aba(model, data, array([qi + h * vi for qi, vi in zip(q, v3)]), array(v4),
              tau).tolist()
    h6 = h / 6.0
    q = [qi + h6 * (vi + 2.0 * (v2i + v3i) + v4i)
         for qi, vi, v2i, v3i, v4i in zip(q, v, v2, v3, v4)]
    v = [vi + h6 * (a1i + 2.0 * (a2i + a3i) + a4i)
         for vi, a1i, a2i, a3i, a4i in zip(v, a1, a2, a3, a4)]
    return q, v, array(q), array(v)


def _rk4_values3(model, data, q, v, qa, va, tau, h):
    """:func:`_rk4_values` written out for 3 joints (no list building per operation)."""
    array = np.array
    half = 0.5 * h
    q0, q1, q2 = q
    v0, v1, v2 = v
    a10, a11, a12 = _aba(model, data, qa, va, tau).tolist()
    u0, u1, u2 = v0 + half * a10, v1 + half * a11, v2 + half * a12               # v2 of RK4
    a20, a21, a22 = _aba(model, data, array((q0 + half * v0, q1 + half * v1, q2 + half * v2)),
                         array((u0, u1, u2)), tau).tolist()
    w0, w1, w2 = v0 + half * a20, v1 + half * a21, v2 + half * a22               # v3
    a30, a31, a32 = _aba(model, data, array((q0 + half * u0, q1 + half * u1, q2 + half * u2)),
                         array((w0, w1, w2)), tau).tolist()
    x0, x1, x2 = v0 + h * a30, v1 + h * a31, v2 + h * a32                        # v4
    a40, a41, a42 = _aba(model, data, array((q0 + h * w0, q1 + h * w1, q2 + h * w2)),
                         array((x0, x1, x2)), tau).tolist()
    h6 = h / 6.0
    q = [q0 + h6 * (v0 + 2.0 * (u0 + w0) + x0), q1 + h6 * (v1 + 2.0 * (u1 + w1) + x1),
         q2 + h6 * (v2 + 2.0 * (u2 + w2) + x2)]
    v = [v0 + h6 * (a10 + 2.0 * (a20 + a30) + a40), v1 + h6 * (a11 + 2.0 * (a21 + a31) + a41),
         v2 + h6 * (a12 + 2.0 * (a22 + a32) + a42)]
    return q, v, array(q), array(v)


class ManipulatorPlant(_HeldTorque):
    """A Pinocchio manipulator integrated with RK4 under a held, saturated torque.

    Parameters
    ----------
    model : pinocchio.Model
        The arm (nq == nv, revolute joints).
    torque_limits : array_like, shape (n,)
        Symmetric actuator limits (N m), > 0.
    dt : float
        Sample period (s) over which each command is held.
    substeps : int
        RK4 steps per sample period (>= 1).
    disturbance : callable or None
        ``T_a(t)`` in N m, with ``t`` the time since the trial start (s).
    """

    FLOATS_UNROLLED = True          # step_values: 3 joints written out (_rk4_values3)

    def __init__(self, model, torque_limits, dt, substeps=1, disturbance=None):
        self.model = model
        self.data = model.createData()
        n = model.nv
        self.torque_limits = np.asarray(torque_limits, dtype=float).reshape(-1)
        if self.torque_limits.shape != (n,) or not np.all(self.torque_limits > 0):
            raise IlcValueError(f'torque_limits must be {n} positive values; '
                                f'got {self.torque_limits.tolist()}')
        if not (np.isfinite(dt) and dt > 0):
            raise IlcValueError(f'dt must be finite and > 0; got {dt}')
        if int(substeps) != substeps or substeps < 1:
            raise IlcValueError(f'substeps must be an integer >= 1; got {substeps}')
        self.dt = float(dt)
        self.substeps = int(substeps)
        self._h = self.dt / self.substeps
        self._neg_limits = -self.torque_limits
        self._limit_values = tuple(self.torque_limits.tolist())
        if disturbance is not None and getattr(disturbance, 'is_zero', False):
            disturbance = None
        self.disturbance = disturbance
        self.q = np.zeros(n)
        self.dq = np.zeros(n)
        self._values = None            # (q, dq, their values) after step_values
        self.t = 0.0

    def set_model(self, model):
        """Swap the model (e.g. a payload change); only between trials."""
        self.model = model
        self.data = model.createData()

    def reset(self, q0, dq0):
        """Put the arm at ``(q0, dq0)`` and the trial clock at 0."""
        self.q = np.array(q0, dtype=float).reshape(-1)
        self.dq = np.array(dq0, dtype=float).reshape(-1)
        if self.q.shape != (self.model.nq,) or self.dq.shape != (self.model.nv,):
            raise IlcDimensionError(f'initial state must have {self.model.nq} joints')
        if not (np.all(np.isfinite(self.q)) and np.all(np.isfinite(self.dq))):
            raise IlcValueError('initial state contains NaN or Inf')
        self.t = 0.0

    def step(self, tau_cmd):
        """Hold ``tau_cmd`` (saturated) over one sample period and integrate.

        Returns
        -------
        applied : ndarray, shape (n,)
            The torque actually applied (N m), after the actuator limits.
        saturated : ndarray of bool, shape (n,)
            Joints whose command exceeded its limit.
        """
        if type(tau_cmd) is not np.ndarray or tau_cmd.dtype != np.float64:
            tau_cmd = np.asarray(tau_cmd, dtype=float)
        if tau_cmd.shape != self.torque_limits.shape:
            raise IlcDimensionError(f'torque command must have shape {self.torque_limits.shape};'
                                    f' got {tau_cmd.shape}')
        # Fast path: a finite dot product means finite elements; only a non-finite one (NaN,
        # Inf, or an overflow of huge finite values) needs the element-wise check.
        if not math.isfinite(tau_cmd.dot(tau_cmd)) and not np.all(np.isfinite(tau_cmd)):
            raise IlcValueError(f'torque command contains NaN or Inf: {tau_cmd.tolist()}')
        applied = np.minimum(np.maximum(tau_cmd, self._neg_limits), self.torque_limits)
        saturated = applied != tau_cmd
        self._hold(applied)
        return applied, saturated

    def step_values(self, tau_cmd):
        """:meth:`step` for a tuple of n Python floats (a command read off the wire).

        Returns ``(applied, saturated)``: the applied torque (a tuple of floats) and whether
        any joint's command exceeded its limit. Without a disturbance, the clipping and the RK4
        arithmetic run on Python floats (:func:`_rk4_values`), the very operations of
        :meth:`step` in its order on the same float64 values, so the state is the same bit for
        bit (only the ABA calls take arrays); anything else (another type or length, a
        disturbance) takes :meth:`step`. The same checks and errors.
        """
        limits = self._limit_values
        if type(tau_cmd) is not tuple or len(tau_cmd) != len(limits) \
                or self.disturbance is not None:
            applied, saturated = self.step(tau_cmd)
            return tuple(applied.tolist()), bool(saturated.any())
        if not math.isfinite(sum([t * t for t in tau_cmd])) \
                and not all(map(math.isfinite, tau_cmd)):
            raise IlcValueError(f'torque command contains NaN or Inf: {list(tau_cmd)}')
        clipped = [min(max(t, -lim), lim) for t, lim in zip(tau_cmd, limits)]
        applied = np.array(clipped, dtype=float)
        rk4 = _rk4_values3 if len(limits) == 3 and self.FLOATS_UNROLLED else _rk4_values
        q, v = self.q.tolist(), self.dq.tolist()
        qa, va = self.q, self.dq
        model, data, h = self.model, self.data, self._h
        for _ in range(self.substeps):
            q, v, qa, va = rk4(model, data, q, v, qa, va, applied, h)
        self.q, self.dq = qa, va
        self._values = (qa, va, tuple(q), tuple(v))
        self.t += self.dt
        return tuple(clipped), clipped != list(tau_cmd)

    def state_values(self):
        """Return ``(q, dq)`` as tuples of Python floats (kept by :meth:`step_values`)."""
        kept = self._values
        if kept is not None and kept[0] is self.q and kept[1] is self.dq:
            return kept[2], kept[3]
        return tuple(self.q.tolist()), tuple(self.dq.tolist())

    def _accel(self, q, v, tau):
        return _aba(self.model, self.data, q, v, tau)

    def _rk4(self, q, v, tau, t, h):
        dist = self.disturbance
        if dist is None:
            return rk4_stages(self._accel, q, v, tau, tau, tau, h)
        return rk4_stages(self._accel, q, v, tau - dist(t), tau - dist(t + 0.5 * h),
                          tau - dist(t + h), h)


class ManipulatorStack(_HeldTorque):
    """Several :class:`ManipulatorPlant` stepped together, one numpy expression per RK4 stage.

    For many configurations of one experiment (a sweep, a seed study) the per-sample Python cost
    of the RK4 arithmetic is paid once for the stack, not once per plant; only the ABA calls
    remain per plant. Each plant keeps its own model, limits and disturbance, and every step
    does exactly the element-wise operations of :meth:`ManipulatorPlant.step`, so a stacked run
    equals the plants run one by one bit for bit (a test checks it).

    Parameters
    ----------
    plants : sequence of ManipulatorPlant
        Plants with one joint count, ``dt`` and ``substeps``.
    """

    def __init__(self, plants):
        self.plants = list(plants)
        if not self.plants:
            raise IlcValueError('a plant stack needs at least one plant')
        first = self.plants[0]
        for p in self.plants[1:]:
            if (p.model.nv, p.dt, p.substeps) != (first.model.nv, first.dt, first.substeps):
                raise IlcValueError('stacked plants must share the joint count, dt and substeps')
        self.dt, self.substeps, self._h = first.dt, first.substeps, first._h
        self.torque_limits = np.array([p.torque_limits for p in self.plants])
        self._neg_limits = -self.torque_limits
        shape = self.torque_limits.shape
        self.q = np.zeros(shape)
        self.dq = np.zeros(shape)
        self.t = 0.0
        self._disturbed = any(p.disturbance is not None for p in self.plants)

    def __len__(self):
        return len(self.plants)

    def reset(self, q0, dq0):
        """Put every arm at its row of ``(q0, dq0)`` (shape (m, n), or (n,) for all)."""
        shape = self.torque_limits.shape
        q0 = np.broadcast_to(np.asarray(q0, dtype=float), shape)
        dq0 = np.broadcast_to(np.asarray(dq0, dtype=float), shape)
        for p, qi, dqi in zip(self.plants, q0, dq0):
            p.reset(qi, dqi)        # validates each row
        self.q = np.array([p.q for p in self.plants])
        self.dq = np.array([p.dq for p in self.plants])
        self.t = 0.0

    def step(self, tau_cmd):
        """Hold each row of ``tau_cmd`` (shape (m, n), saturated per plant) over one period.

        Returns the applied torques and the saturation mask, both shape (m, n).
        """
        tau_cmd = np.asarray(tau_cmd, dtype=float)
        if tau_cmd.shape != self.torque_limits.shape:
            raise IlcDimensionError(f'torque commands must have shape {self.torque_limits.shape};'
                                    f' got {tau_cmd.shape}')
        if not math.isfinite(np.vdot(tau_cmd, tau_cmd)) and not np.all(np.isfinite(tau_cmd)):
            bad = sorted({int(i) for i in np.nonzero(~np.isfinite(tau_cmd))[0]})
            raise IlcValueError(f'torque commands of stacked plants {bad} contain NaN or Inf')
        applied = np.minimum(np.maximum(tau_cmd, self._neg_limits), self.torque_limits)
        saturated = applied != tau_cmd
        self._hold(applied)
        return applied, saturated

    def sync(self):
        """Copy the stacked state back into each plant (``plant.q``, ``plant.dq``, ``plant.t``)."""
        for p, qi, dqi in zip(self.plants, self.q, self.dq):
            p.q, p.dq, p.t = qi.copy(), dqi.copy(), self.t

    def _disturbance(self, t):
        return np.array([np.zeros(p.model.nv) if p.disturbance is None else p.disturbance(t)
                         for p in self.plants])

    def _accel(self, q, v, tau):
        out = np.empty_like(q)
        for i, (p, qi, vi, ti) in enumerate(zip(self.plants, q, v, tau)):
            out[i] = _aba(p.model, p.data, qi, vi, ti)
        return out

    def _rk4(self, q, v, tau, t, h):
        if not self._disturbed:
            return rk4_stages(self._accel, q, v, tau, tau, tau, h)
        return rk4_stages(self._accel, q, v, tau - self._disturbance(t),
                          tau - self._disturbance(t + 0.5 * h), tau - self._disturbance(t + h), h)
