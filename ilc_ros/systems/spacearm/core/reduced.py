"""The controllers' model: base translation eliminated, wheels as momentum + modified base.

Walker and Wee's two transformations, written for this package:

1. **Linear momentum.** With no external force the centre of mass moves uniformly, and the
   kinetic energy splits into ``1/2 M |dc/dt|^2`` plus the energy relative to it. The latter is
   that of the system with the base origin *pinned* minus ``|P|^2 / (2 M)``, ``P = sum_j p_j``
   the linear momentum of the pinned system. So the base position leaves the equations; what is
   left has the generalized coordinates ``y = (yaw, pitch, roll, q_1..q_n)`` (Z-Y-X Euler angles
   of the base, holonomic) and a term that couples every pair of bodies j, k through the
   *pairwise parameters* ``U_jk = pi_j pi_k^T / M`` (4 x 4, ``pi_j = (m_j, m_j c_j)``), with
   ``U_kj = U_jk^T``. Linear in the lifted parameters ``theta = (10 standard parameters per body,
   16 per ordered pair of bodies)``, their count grows as n^2.
2. **Wheels.** An axisymmetric rotor's kinetic energy is ``1/2 omega^T (J - J_a a a^T) omega +
   p^2 / (2 J_a)`` with its spin momentum ``p = J_a (a . omega + dtheta_w)``: the first part is a
   change of the base's inertia (the *modified base*), the second depends on the wheel momentum
   only. Routh's reduction over the cyclic wheel angles leaves the gyroscopic force
   ``E^T (omega x h)`` on the attitude, ``h = A p`` the wheels' momentum in the base frame, and
   the wheel torque acting on the attitude as ``Q_att = -E^T A tau_w`` (while ``dp/dt = tau_w``).

The result, with ``E`` from :func:`~.model.euler_rate_matrix`::

    M(y) ddy + C(y, dy) dy + G(y, h) dy = [-E^T A tau_w ; tau_arm]

In the passivity (Christoffel) form used by the adaptive law,
``Y(y, dy, dy_r, ddy_r) theta = M ddy_r + C(y, dy) dy_r`` with ``C`` built from the Christoffel
symbols of M, so that ``dM/dt - 2 C`` is skew and ``G = -E^T [h]x E`` is skew.

**Recursive form** (:meth:`SpaceArmControlModel.torque_and_gradient`): three forward kinematic
passes (velocities ``dy +- dy_r`` with accelerations ``+-2 ddy_r``, and ``s``), a per-body
passivity wrench from the body regressor (Pinocchio's ``bodyRegressor``, batched over the
bodies; the polarization of the Newton-Euler quadratic terms:
``1/4 [f(v + v_r, 2 a_r) - f(v - v_r, -2 a_r)]``), the pairwise force
``sum_k D_k U_jk^T`` of each body (the O(n^2) part) and one backward accumulation; ``Y^T s`` is
assembled per body (standard part) and per pair. The explicit regressor
(:meth:`SpaceArmControlModel.regressor`) is for checks and the cost comparison only.

``formulation='measured_base'`` is the O(n) alternative: the base translation kept as three
prismatic coordinates whose velocity and acceleration are *measured* (so their reference equals
the measurement and their ``s`` is zero); no pairwise parameters, 10 per body.
"""

import numpy as np
import pinocchio as pin

from ilc_ros.core.errors import IlcConfigError, IlcDimensionError, IlcValueError
from ilc_ros.systems.spacearm.core.model import (
    ATTITUDE_NAMES, build_pinned_model, euler_from_rotation, euler_rate_matrix,
    rotation_from_quaternion)

FORMULATIONS = ('reduced', 'measured_base')
GROUPS = ('mass', 'first_moment', 'inertia', 'pair')
_STD_GROUP = np.array([0, 1, 1, 1, 2, 2, 2, 2, 2, 2])


def _cross(a, b):
    """Batched cross product over the last axis (np.cross is ~10x slower for small arrays)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def _skew(w):
    """Batched cross-product matrices, w shape (..., 3) -> (..., 3, 3)."""
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


def _body_regressors(v, a):
    """Batched Pinocchio body regressors: ``f = Y(v, a) pi = I a + v x* I v``, (nb, 6, 10).

    ``v, a`` (nb, 6) are spatial velocity and acceleration ``[linear, angular]`` in each body's
    frame; ``pi`` the dynamic parameters ``(m, m c, Ixx, Ixy, Iyy, Ixz, Iyz, Izz)``. Columns:
    mass ``[a_v + w x v; 0]``, first moment ``[[a_w]x + [w]x^2; -[a_v + w x v]x]``, inertia
    ``[0; N(a_w) + [w]x N(w)]`` with ``N(w) I6 = I w``.
    """
    lin, ang = v[:, :3], v[:, 3:]
    acc_lin, acc_ang = a[:, :3], a[:, 3:]
    nb = v.shape[0]
    out = np.zeros((nb, 6, 10))
    cl = acc_lin + _cross(ang, lin)
    out[:, :3, 0] = cl
    w = _skew(ang)
    out[:, :3, 1:4] = _skew(acc_ang) + w @ w
    out[:, 3:, 1:4] = -_skew(cl)
    out[:, 3:, 4:] = _inertia_map(acc_ang) + w @ _inertia_map(ang)
    return out


def _inertia_map(w):
    """``N(w)`` with ``N(w) (Ixx, Ixy, Iyy, Ixz, Iyz, Izz) = I w``, batched (nb, 3, 6)."""
    out = np.zeros(w.shape[:-1] + (3, 6))
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 3] = x, y, z
    out[..., 1, 1], out[..., 1, 2], out[..., 1, 4] = x, y, z
    out[..., 2, 3], out[..., 2, 4], out[..., 2, 5] = x, y, z
    return out


class ParameterLayout:
    """Where each parameter sits in the lifted vector theta.

    ``theta = [std (n_bodies x 10), pair (n_bodies x n_bodies x 4 x 4)]``: per body (0 = the
    modified base, 1..n = arm links) Pinocchio's dynamic parameters ``(m, m c_x, m c_y, m c_z,
    I_xx, I_xy, I_yy, I_xz, I_yz, I_zz)`` in its joint frame (kg, kg m, kg m^2; inertia about
    the frame origin); per ordered pair ``U_jk[a, b] = pi_j[a] pi_k[b] / M`` with
    ``pi = (m, m c)`` (kg, kg m, kg m^2), row-major.
    """

    def __init__(self, n_bodies, pairwise=True):
        self.n_bodies = int(n_bodies)
        self.pairwise = bool(pairwise)
        self.n_std = 10 * self.n_bodies
        self.n_pair = 16 * self.n_bodies ** 2 if self.pairwise else 0
        self.size = self.n_std + self.n_pair

    def std(self, theta):
        """View of the standard parameters, shape (n_bodies, 10)."""
        return theta[:self.n_std].reshape(self.n_bodies, 10)

    def pair(self, theta):
        """View of the pairwise parameters, shape (n_bodies, n_bodies, 4, 4)."""
        nb = self.n_bodies
        return theta[self.n_std:].reshape(nb, nb, 4, 4)

    def groups(self):
        """Group index (into :data:`GROUPS`) of each parameter, shape (size,)."""
        return np.concatenate((np.tile(_STD_GROUP, self.n_bodies),
                               np.full(self.n_pair, 3, dtype=int)))

    def signature(self):
        """Return a short string identifying the layout (stored in memory files)."""
        return f'bodies={self.n_bodies};pairwise={int(self.pairwise)};size={self.size}'


def parameters_of(params, layout):
    """Return the lifted parameter vector of a :class:`~.model.SpaceArmParams` (true or nominal).

    Returns
    -------
    ndarray, shape (layout.size,)
    """
    inertias = [params.modified_base_inertia()] + params.link_inertias()
    if len(inertias) != layout.n_bodies:
        raise IlcDimensionError(f'parameter layout has {layout.n_bodies} bodies; the system '
                                f'has {len(inertias)}')
    std = np.array([inertia.toDynamicParameters() for inertia in inertias])
    theta = [std.reshape(-1)]
    if layout.pairwise:
        pi = std[:, :4]
        total = float(std[:, 0].sum())
        theta.append((pi[:, None, :, None] * pi[None, :, None, :] / total).reshape(-1))
    return np.concatenate(theta)


class SpaceArmControlModel:
    """The model the model-based controllers use, with the parameters as an argument.

    Parameters
    ----------
    params : SpaceArmParams
        Geometry and wheel data (the inertias in it are not used: they come as ``theta``).
    formulation : str
        ``'reduced'`` (the paper's: base translation eliminated, pairwise parameters) or
        ``'measured_base'`` (base translation as measured prismatic coordinates, O(n)).

    Notes
    -----
    Model coordinates ``x`` are ``y = (yaw, pitch, roll, q_1..q_n)`` for ``'reduced'`` and
    ``(p_x, p_y, p_z, y)`` for ``'measured_base'`` (base origin in the world, m). The
    controlled coordinates are always ``y`` (:attr:`controlled`).
    """

    def __init__(self, params, formulation='reduced'):
        if formulation not in FORMULATIONS:
            raise IlcConfigError(f'formulation must be one of {list(FORMULATIONS)}; '
                                 f'got {formulation!r}')
        self.params = params
        self.formulation = formulation
        measured = formulation == 'measured_base'
        self.model = build_pinned_model(params, base_translation=measured)
        self.n_links = params.n_links
        self.nx = self.model.nv
        self.ny = 3 + self.n_links
        off = 3 if measured else 0
        self.offset = off
        self.attitude = slice(off, off + 3)
        self.controlled = slice(off, off + self.ny)
        self.body_joints = tuple(range(off + 3, off + 4 + self.n_links))   # Pinocchio ids
        self.layout = ParameterLayout(self.n_links + 1, pairwise=not measured)
        self.wheel_axes = params.wheel_axes
        self.spin_inertias = params.wheel_spin_inertias
        self.coordinate_names = (('base_x', 'base_y', 'base_z') if measured else ()) \
            + ATTITUDE_NAMES + tuple(f'arm_joint{i + 1}' for i in range(self.n_links))
        self._d0, self._dp, self._dm, self._ds = (self.model.createData() for _ in range(4))
        self._zeros = np.zeros(self.nx)

    # --- measurements -----------------------------------------------------------------------

    def coordinates(self, q_meas, dq_meas):
        """Convert a measurement to the controlled coordinates, rates and wheel momentum.

        Parameters
        ----------
        q_meas : ndarray, shape (n + 7,)
            ``[arm (n, rad), wheel angles (3, rad), base quaternion (x, y, z, w)]``.
        dq_meas : ndarray, shape (n + 6,)
            ``[arm rates (n, rad/s), wheel rates (3, rad/s), base body rate (3, rad/s)]``.

        Returns
        -------
        y, dy : ndarray, shape (n + 3,)
            ``(yaw, pitch, roll, arm)`` (rad) and rates (rad/s).
        h : ndarray, shape (3,)
            Wheel spin momentum in the base frame, ``A J_a (A^T omega + dtheta_w)`` (N m s).
        rot : ndarray, shape (3, 3)
            Base attitude.
        """
        n = self.n_links
        if np.shape(q_meas) != (n + 7,) or np.shape(dq_meas) != (n + 6,):
            raise IlcDimensionError(
                f'measurement must have shapes ({n + 7},) [arm, wheels, quaternion] and '
                f'({n + 6},) [arm rates, wheel rates, body rate]; got {np.shape(q_meas)} and '
                f'{np.shape(dq_meas)}')
        rot = rotation_from_quaternion(q_meas[n + 3:])
        euler = euler_from_rotation(rot)
        if abs(euler[1]) > np.radians(85.0):
            raise IlcValueError(f'base pitch {np.degrees(euler[1]):.1f} deg is too close to the '
                                'Z-Y-X Euler singularity at +-90 deg')
        omega = dq_meas[n + 3:]
        dy = np.concatenate((np.linalg.solve(euler_rate_matrix(euler), omega), dq_meas[:n]))
        y = np.concatenate((euler, q_meas[:n]))
        A = self.wheel_axes
        h = A @ (self.spin_inertias * (A.T @ omega + dq_meas[n:n + 3]))
        return y, dy, h, rot

    def wheel_torques(self, y, q_att):
        """Wheel torques that put the generalized force ``q_att`` on the attitude (N m).

        Solves ``-E(y)^T A tau_w = q_att``.
        """
        return -np.linalg.solve(euler_rate_matrix(y[:3]).T @ self.wheel_axes, q_att)

    def attitude_force(self, y, tau_w):
        """Return the generalized force the wheel torques put on the attitude, ``-E^T A tau_w``."""
        return -euler_rate_matrix(y[:3]).T @ (self.wheel_axes @ tau_w)

    # --- dynamics ------------------------------------------------------------------------

    def gyroscopic(self, x, dx_r, h):
        """Return the wheel-momentum term ``G(y, h) dx_r`` on the model coordinates (N m)."""
        out = np.zeros(self.nx)
        att = self.attitude
        E = euler_rate_matrix(x[att])
        out[att] = E.T @ _cross(E @ dx_r[att], h)
        return out

    def torque(self, x, dx, dx_r, ddx_r, h, theta):
        """``Y(x, dx, dx_r, ddx_r) theta + G(y, h) dx_r`` in recursive form, shape (nx,)."""
        return self.torque_and_gradient(x, dx, dx_r, ddx_r, h, theta)[0]

    def inverse_dynamics(self, x, dx, ddx, h, theta):
        """Euler-Lagrange inverse dynamics ``M ddx + C dx + G dx`` (N m), shape (nx,)."""
        return self.torque_and_gradient(x, dx, dx, ddx, h, theta)[0]

    def torque_and_gradient(self, x, dx, dx_r, ddx_r, h, theta, s=None):
        """Recursive passivity torque and, given ``s``, the adaptation direction ``Y^T s``.

        Parameters
        ----------
        x, dx : ndarray, shape (nx,)
            Coordinates (rad, m) and rates.
        dx_r, ddx_r : ndarray, shape (nx,)
            Reference velocity and acceleration.
        h : ndarray, shape (3,)
            Wheel momentum in the base frame (N m s).
        theta : ndarray, shape (layout.size,)
            Parameters (estimated or true).
        s : ndarray, shape (nx,), optional
            Sliding variable; when given, ``Y^T s`` is returned too.

        Returns
        -------
        tau : ndarray, shape (nx,)
            ``Y theta + G dx_r`` (N m, N).
        grad : ndarray, shape (layout.size,) or None
            ``Y^T s``.
        """
        model, lay = self.model, self.layout
        d0, dp, dm = self._d0, self._dp, self._dm
        jac = pin.computeJointJacobians(model, d0, x)
        pin.forwardKinematics(model, dp, x, dx + dx_r, 2.0 * ddx_r)
        pin.forwardKinematics(model, dm, x, dx - dx_r, -2.0 * ddx_r)
        joints = self.body_joints
        nb = lay.n_bodies
        rot, org, vp, ap, vm, am = self._gather(joints, d0, dp, dm)
        yb = 0.25 * (_body_regressors(vp, ap) - _body_regressors(vm, am))
        std = lay.std(theta)
        f_loc = np.einsum('bij,bj->bi', yb, std)
        force = np.einsum('bij,bj->bi', rot, f_loc[:, :3])
        moment = np.einsum('bij,bj->bi', rot, f_loc[:, 3:]) + _cross(org, force)
        if lay.pairwise:
            dmat = self._momentum_rate(rot, vp, ap, vm, am)
            g = np.einsum('kib,jkab->jia', dmat, lay.pair(theta))
            f_pair = g[:, :, 0]
            n_pair = _cross(rot.transpose(0, 2, 1), g[:, :, 1:].transpose(0, 2, 1)).sum(axis=1)
            force = force - f_pair
            moment = moment - n_pair - _cross(org, f_pair)
        wrench = np.zeros((self.nx + 1, 6))
        wrench[list(joints), :3] = force
        wrench[list(joints), 3:] = moment
        wrench = np.cumsum(wrench[::-1], axis=0)[::-1]
        tau = np.einsum('il,li->l', jac, wrench[1:])
        tau += self.gyroscopic(x, dx_r, h)
        if s is None:
            return tau, None
        ds = self._ds
        pin.forwardKinematics(model, ds, x, s)
        vs = np.array([ds.v[j].vector for j in joints])
        grad = [np.einsum('bij,bi->bj', yb, vs).reshape(-1)]
        if lay.pairwise:
            w = np.empty((nb, 3, 4))
            w[:, :, 0] = np.einsum('bij,bj->bi', rot, vs[:, :3])
            w[:, :, 1:] = _skew(np.einsum('bij,bj->bi', rot, vs[:, 3:])) @ rot
            grad.append(-np.einsum('jia,kib->jkab', w, dmat).reshape(-1))
        return tau, np.concatenate(grad)

    @staticmethod
    def _gather(joints, d0, dp, dm):
        """Placements (world) and the two polarization passes' body motions, per body."""
        nb = len(joints)
        rot, org = np.empty((nb, 3, 3)), np.empty((nb, 3))
        vp, ap, vm, am = (np.empty((nb, 6)) for _ in range(4))
        for b, j in enumerate(joints):
            placement = d0.oMi[j]
            rot[b] = placement.rotation
            org[b] = placement.translation
            vp[b], ap[b] = dp.v[j].vector, dp.a[j].vector
            vm[b], am[b] = dm.v[j].vector, dm.a[j].vector
        return rot, org, vp, ap, vm, am

    @staticmethod
    def _momentum_rate(rot, vp, ap, vm, am):
        """Polarized ``D_k`` with ``dp_k/dt = D_k pi_k`` in world axes, shape (nb, 3, 4)."""
        out = np.zeros((rot.shape[0], 3, 4))
        for v, a, sign in ((vp, ap, 0.25), (vm, am, -0.25)):
            acc = np.einsum('bij,bj->bi', rot, a[:, :3] + _cross(v[:, 3:], v[:, :3]))
            omega = _skew(np.einsum('bij,bj->bi', rot, v[:, 3:]))
            domega = _skew(np.einsum('bij,bj->bi', rot, a[:, 3:]))
            out[:, :, 0] += sign * acc
            out[:, :, 1:] += sign * ((domega + omega @ omega) @ rot)
        return out

    # --- explicit forms (checks, cost comparison) ----------------------------------------

    def _momentum_jacobians(self, x):
        """``B[j, l]`` with ``d p_j / d dx_l = B[j, l] pi_j`` (world), shape (nb, nx, 3, 4)."""
        jac = pin.computeJointJacobians(self.model, self._d0, x)
        nb = self.layout.n_bodies
        out = np.zeros((nb, self.nx, 3, 4))
        lin, ang = jac[:3].T, jac[3:].T
        for b, j in enumerate(self.body_joints):
            placement = self._d0.oMi[j]
            o, r = placement.translation, placement.rotation
            out[b, :j, :, 0] = lin[:j] + _cross(ang[:j], o)
            out[b, :j, :, 1:] = _cross(ang[:j, None, :], r.T[None, :, :]).transpose(0, 2, 1)
        return out

    def regressor(self, x, dx, dx_r, ddx_r):
        """Explicit ``Y(x, dx, dx_r, ddx_r)``, shape (nx, layout.size); ``G`` is not in it.

        The standard part is Pinocchio's joint-torque regressor polarized,
        ``1/4 [Y_EL(x, dx + dx_r, 2 ddx_r) - Y_EL(x, dx - dx_r, -2 ddx_r)]``.
        """
        model, data = self.model, self._dp
        y_el = (pin.computeJointTorqueRegressor(model, data, x, dx + dx_r, 2.0 * ddx_r).copy()
                - pin.computeJointTorqueRegressor(model, data, x, dx - dx_r, -2.0 * ddx_r))
        cols = np.concatenate([np.arange(10 * (j - 1), 10 * j) for j in self.body_joints])
        parts = [0.25 * y_el[:, cols]]
        if self.layout.pairwise:
            bmat = self._momentum_jacobians(x)
            pin.forwardKinematics(model, self._dp, x, dx + dx_r, 2.0 * ddx_r)
            pin.forwardKinematics(model, self._dm, x, dx - dx_r, -2.0 * ddx_r)
            rot, _, vp, ap, vm, am = self._gather(self.body_joints, self._d0, self._dp,
                                                  self._dm)
            dmat = self._momentum_rate(rot, vp, ap, vm, am)
            parts.append(-np.einsum('jlia,kib->ljkab', bmat, dmat).reshape(self.nx, -1))
        return np.concatenate(parts, axis=1)

    def mass_matrix(self, x, theta):
        """Inertia matrix ``M(x)`` of the model coordinates for parameters ``theta``."""
        model, data, lay = self.model, self._d0, self.layout
        pin.computeJointJacobians(model, data, x)
        out = np.zeros((self.nx, self.nx))
        for b, j in enumerate(self.body_joints):
            jac = pin.getJointJacobian(model, data, j, pin.LOCAL)
            inertia = pin.Inertia.FromDynamicParameters(lay.std(theta)[b]).matrix()
            out += jac.T @ inertia @ jac
        if lay.pairwise:
            bmat = self._momentum_jacobians(x)
            out -= np.einsum('jlia,jkab,kmib->lm', bmat, lay.pair(theta), bmat, optimize=True)
        return out
