"""The free-floating plant: zero-order-hold torques, RK4 on the configuration manifold, limits.

The state is the Pinocchio free-flyer model's ``(q, v)`` (:func:`~.model.build_plant_model`):
``q = [base position (3, m, world), base quaternion (x, y, z, w), arm (n, rad), wheels (3,
rad)]`` and ``v = [base linear velocity (3, m/s, base frame), base angular velocity (3, rad/s,
base frame), arm rates (n, rad/s), wheel rates relative to the base (3, rad/s)]``. Torques act on
the arm joints and the wheels only (``[arm (n), wheels (3)]``, N m); nothing acts on the base.

Each command is saturated (torque limits, always), held over the sample ``dt`` and integrated by
``substeps`` steps of the Runge-Kutta-Munthe-Kaas method of order 4: classical RK4 on the local
coordinates ``xi = difference(q0, q)`` of the configuration, whose derivative is
``d xi/dt = dexp^-1_xi(v) = dDifference(q0, q, ARG1) v`` (Pinocchio's exact Jacobian), so the
base's SE(3) motion keeps order 4 (plain RK4 on body velocities would drop to order 2). Stage
configurations are formed with ``pin.integrate``, so the quaternion stays unit length.

A wheel at its speed limit cannot be driven faster: a torque that would raise ``|wheel rate|``
beyond ``speed_limit`` is zeroed for that sample (checked at the start of each sample).
"""

import math

import numpy as np
import pinocchio as pin

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.systems.spacearm.core.model import build_plant_model

_aba = pin.aba
_integrate = pin.integrate
_ddiff = pin.dDifference
_ARG1 = pin.ARG1


class SpaceArmPlant:
    """The space manipulator, integrated under held, saturated torques.

    Parameters
    ----------
    params : SpaceArmParams
        The true system (payload included).
    dt : float
        Sample period (s) over which each command is held.
    substeps : int
        RKMK4 steps per sample (>= 1).
    """

    def __init__(self, params, dt, substeps=1):
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise IlcValueError(f'dt must be finite and > 0 s; got {dt!r}')
        if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
            raise IlcValueError(f'substeps must be an integer >= 1; got {substeps!r}')
        self.params = params
        self.model = build_plant_model(params)
        self.data = self.model.createData()
        self.n_links = params.n_links
        self.dt = float(dt)
        self.substeps = int(substeps)
        self._h = self.dt / self.substeps
        self.torque_limits = params.torque_limits
        self.speed_limits = params.wheel_speed_limits
        self.joint_names = params.joint_names
        n = self.n_links
        self._arm_q = slice(7, 7 + n)
        self._wheel_q = slice(7 + n, 10 + n)
        self._arm_v = slice(6, 6 + n)
        self._wheel_v = slice(6 + n, 9 + n)
        self._tau = np.zeros(self.model.nv)
        self.effort = np.zeros(n + 3)
        self.q = pin.neutral(self.model)
        self.v = np.zeros(self.model.nv)
        self.t = 0.0

    # --- state ---------------------------------------------------------------------------

    def reset(self, arm_q, arm_dq=None, base_q=None, base_v=None, wheel_q=None, wheel_dq=None):
        """Set the state; the trial clock goes to 0.

        Parameters
        ----------
        arm_q, arm_dq : array_like, shape (n,)
            Arm joints (rad, rad/s); ``arm_dq`` defaults to 0.
        base_q : array_like, shape (7,), optional
            Base position (m, world) and quaternion (x, y, z, w); default identity at the origin.
        base_v : array_like, shape (6,), optional
            Base twist in the base frame (m/s, rad/s); default 0.
        wheel_q, wheel_dq : array_like, shape (3,), optional
            Wheel angles and rates relative to the base (rad, rad/s); default 0.
        """
        n = self.n_links
        parts = [('arm_q', arm_q, n), ('arm_dq', arm_dq, n), ('base_q', base_q, 7),
                 ('base_v', base_v, 6), ('wheel_q', wheel_q, 3), ('wheel_dq', wheel_dq, 3)]
        values = {}
        for name, value, size in parts:
            if value is None:
                arr = np.zeros(size)
                if name == 'base_q':
                    arr[6] = 1.0
            else:
                arr = np.array(value, dtype=float).reshape(-1)
            if arr.shape != (size,):
                raise IlcDimensionError(f'{name} must have {size} values; got {arr.size}')
            if not np.all(np.isfinite(arr)):
                raise IlcValueError(f'{name} contains NaN or Inf: {arr.tolist()}')
            values[name] = arr
        quat = values['base_q'][3:]
        if abs(np.linalg.norm(quat) - 1.0) > 1e-9:
            raise IlcValueError(f'base quaternion must have unit length; |q| = '
                                f'{np.linalg.norm(quat)}')
        self.q = np.concatenate((values['base_q'], values['arm_q'], values['wheel_q']))
        self.v = np.concatenate((values['base_v'], values['arm_dq'], values['wheel_dq']))
        self.effort = np.zeros(n + 3)
        self.t = 0.0

    def set_state(self, q, v):
        """Set the full Pinocchio state ``(q, v)`` directly (shapes (n + 10,), (n + 9,))."""
        q = np.array(q, dtype=float).reshape(-1)
        v = np.array(v, dtype=float).reshape(-1)
        if q.shape != (self.model.nq,) or v.shape != (self.model.nv,):
            raise IlcDimensionError(f'state must have shapes ({self.model.nq},), '
                                    f'({self.model.nv},); got {q.shape}, {v.shape}')
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            raise IlcValueError('state contains NaN or Inf')
        self.q, self.v = q, v

    # --- stepping --------------------------------------------------------------------------

    def limit(self, tau_cmd):
        """Apply the torque limits and the wheel speed limits to a command.

        Returns
        -------
        applied : ndarray, shape (n + 3,)
            Torques actually applied (N m).
        saturated : ndarray of bool, shape (n + 3,)
            Where the torque limit clipped the command.
        speed_limited : ndarray of bool, shape (3,)
            Wheels whose torque was zeroed at their speed limit.
        """
        lim = self.torque_limits
        applied = np.minimum(np.maximum(tau_cmd, -lim), lim)
        saturated = applied != tau_cmd
        rates = self.v[self._wheel_v]
        wheel_tau = applied[self.n_links:]
        speed_limited = (np.abs(rates) >= self.speed_limits) & (wheel_tau * rates > 0)
        if speed_limited.any():
            applied = applied.copy()
            applied[self.n_links:][speed_limited] = 0.0
        return applied, saturated, speed_limited

    def step(self, tau_cmd):
        """Hold ``tau_cmd`` (limited) over one sample and integrate.

        Parameters
        ----------
        tau_cmd : array_like, shape (n + 3,)
            Commanded torques ``[arm (n), wheel_x, wheel_y, wheel_z]`` (N m), finite.

        Returns
        -------
        applied, saturated, speed_limited
            As :meth:`limit`.
        """
        tau_cmd = np.asarray(tau_cmd, dtype=float)
        if tau_cmd.shape != self.torque_limits.shape:
            raise IlcDimensionError(f'torque command must have shape {self.torque_limits.shape}'
                                    f' ([arm (n), wheels (3)]); got {tau_cmd.shape}')
        if not np.all(np.isfinite(tau_cmd)):
            raise IlcValueError(f'torque command contains NaN or Inf: {tau_cmd.tolist()}')
        applied, saturated, speed_limited = self.limit(tau_cmd)
        tau = self._tau
        tau[6:] = applied
        q, v, h = self.q, self.v, self._h
        for _ in range(self.substeps):
            q, v = self._rkmk4(q, v, tau, h)
        self.q, self.v = q, v
        self.t += self.dt
        self.effort = applied
        return applied, saturated, speed_limited

    def _rkmk4(self, q, v, tau, h):
        model, data = self.model, self.data
        half = 0.5 * h
        a1 = _aba(model, data, q, v, tau).copy()
        q2 = _integrate(model, q, half * v)
        v2 = v + half * a1
        a2 = _aba(model, data, q2, v2, tau).copy()
        k2 = _ddiff(model, q, q2, _ARG1) @ v2
        q3 = _integrate(model, q, half * k2)
        v3 = v + half * a2
        a3 = _aba(model, data, q3, v3, tau).copy()
        k3 = _ddiff(model, q, q3, _ARG1) @ v3
        q4 = _integrate(model, q, h * k3)
        v4 = v + h * a3
        a4 = _aba(model, data, q4, v4, tau).copy()
        k4 = _ddiff(model, q, q4, _ARG1) @ v4
        h6 = h / 6.0
        q_next = _integrate(model, q, h6 * (v + 2.0 * (k2 + k3) + k4))
        v_next = v + h6 * (a1 + 2.0 * (a2 + a3) + a4)
        return q_next, v_next

    # --- what the node publishes -------------------------------------------------------------

    @property
    def base_rotation(self):
        """Return the base attitude R (base frame to world), shape (3, 3)."""
        x, y, z, w = self.q[3:7]
        return pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()

    def measurement(self):
        """Return what the controllers measure, in their layout.

        Returns
        -------
        q_meas : ndarray, shape (n + 7,)
            ``[arm joints (n, rad), wheel angles (3, rad), base quaternion (x, y, z, w)]``.
        dq_meas : ndarray, shape (n + 6,)
            ``[arm rates (n, rad/s), wheel rates (3, rad/s), base body rate (3, rad/s)]``.
        """
        q, v = self.q, self.v
        return (np.concatenate((q[self._arm_q], q[self._wheel_q], q[3:7])),
                np.concatenate((v[self._arm_v], v[self._wheel_v], v[3:6])))

    def joint_state(self):
        """``sensor_msgs/JointState`` content: names, position (rad), velocity, effort (N m).

        Names are ``arm_joint1..n, wheel_x, wheel_y, wheel_z``; effort is the torque applied
        over the last sample (after the limits).
        """
        q, v = self.q, self.v
        return {'name': self.joint_names,
                'position': np.concatenate((q[self._arm_q], q[self._wheel_q])),
                'velocity': np.concatenate((v[self._arm_v], v[self._wheel_v])),
                'effort': self.effort.copy()}

    def imu(self):
        """``sensor_msgs/Imu`` content: base attitude and body rate; no linear measurement.

        Returns ``orientation`` (x, y, z, w; base frame to world) and ``angular_velocity``
        (rad/s, base frame). The base's linear acceleration is not measured in this setting.
        """
        return {'orientation': self.q[3:7].copy(), 'angular_velocity': self.v[3:6].copy()}

    def odometry(self):
        """``nav_msgs/Odometry`` content (ground truth, for analysis).

        Returns ``position`` (m, world), ``orientation`` (x, y, z, w), and the twist in the base
        (child) frame: ``linear_velocity`` (m/s), ``angular_velocity`` (rad/s).
        """
        return {'position': self.q[:3].copy(), 'orientation': self.q[3:7].copy(),
                'linear_velocity': self.v[:3].copy(), 'angular_velocity': self.v[3:6].copy()}

    def base_linear_velocity_world(self):
        """Velocity of the base frame origin in the world frame (m/s)."""
        return self.base_rotation @ self.v[:3]

    def momentum(self):
        """Centroidal momentum in world axes: linear (N s) and angular about the COM (N m s).

        With no external force and torque both are constant; shape (6,).
        """
        return pin.computeCentroidalMomentum(self.model, self.data, self.q, self.v).vector.copy()

    def kinetic_energy(self):
        """Kinetic energy (J)."""
        return float(pin.computeKineticEnergy(self.model, self.data, self.q, self.v))
