"""Lifted (trial-domain) models of a sampled closed loop, linearised along a reference.

A trial of N samples of a sampled system linearised along its desired trajectory is

    dx_{k+1} = A_k dx_k + B_k du_k,   dx_0 = 0,   k = 0..N-1,

with ``dx = x - x_d`` the state deviation (here ``x = (q, dq)``) and ``du`` the change of the
feedforward input held over ``[t_k, t_k+1)``. Stacking a trial gives the lifted relation
``dX = G dU`` with ``X = (dx_1, ..., dx_N)``, ``U = (du_0, ..., du_{N-1})`` and ``G`` block lower
triangular: block (k, s) is ``A_{k-1} ... A_{s+1} B_s`` for k > s (the impulse responses, or
Markov parameters, of the time-varying system), zero otherwise. :class:`LtvModel` applies
``G`` and ``G^T`` by forward and backward sweeps in O(N) and builds ``G`` densely only when
asked (tests, benchmarks: it has ``N^2 n_x n_u / 2`` non-zero entries).

:func:`manipulator_closed_loop` builds the model of a rigid-body arm under PD feedback plus a
feedforward torque, ``T_k = K (q_d - q_k) + L (dq_d - dq_k) + H_k``, held over each sample and
integrated with RK4 exactly as :class:`ilc_ros.core.models.manipulator.ManipulatorPlant` does:
``A_k, B_k`` are the Jacobians of that RK4 step, chained through its four stages with
Pinocchio's analytical forward-dynamics derivatives (``computeABADerivatives``), evaluated at
``x_d(t_k)`` and the torque that drives the arm along the reference.
"""

from dataclasses import dataclass

import numpy as np

from ilc_ros.core.errors import IlcDimensionError, IlcValueError


@dataclass(frozen=True)
class LtvModel:
    """A linear time-varying sampled system over one trial (see the module docstring).

    Attributes
    ----------
    A : ndarray, shape (N, n_x, n_x)
        State transition of each sample period.
    B : ndarray, shape (N, n_x, n_u)
        Input matrix of each sample period (the input is held over the period).
    dt : float
        Sample period (s).
    """

    A: np.ndarray
    B: np.ndarray
    dt: float

    def __post_init__(self):
        A = np.array(self.A, dtype=float)
        B = np.array(self.B, dtype=float)
        if A.ndim != 3 or A.shape[1] != A.shape[2] or B.ndim != 3 or B.shape[:2] != A.shape[:2]:
            raise IlcDimensionError(f'A must be (N, n_x, n_x) and B (N, n_x, n_u); got '
                                    f'{A.shape} and {B.shape}')
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
            raise IlcValueError('A or B contains NaN or Inf')
        for arr in (A, B):
            arr.setflags(write=False)
        object.__setattr__(self, 'A', A)
        object.__setattr__(self, 'B', B)

    @property
    def n_steps(self):
        """Return N, the number of sample periods (inputs u_0..u_{N-1}, states x_0..x_N)."""
        return self.A.shape[0]

    @property
    def n_states(self):
        """Return n_x."""
        return self.A.shape[1]

    @property
    def n_inputs(self):
        """Return n_u."""
        return self.B.shape[2]

    def _check_input(self, u):
        u = np.asarray(u, dtype=float)
        if u.shape[:2] != (self.n_steps, self.n_inputs):
            raise IlcDimensionError(f'input must have shape ({self.n_steps}, {self.n_inputs}'
                                    f'[, m]); got {u.shape}')
        return u

    def simulate(self, u):
        """Return the states ``dx_0..dx_N`` driven by ``u`` from ``dx_0 = 0``: ``G u``.

        Parameters
        ----------
        u : ndarray, shape (N, n_u) or (N, n_u, m)
            Inputs (m columns at once with the 3-D form).

        Returns
        -------
        ndarray, shape (N + 1, n_x) or (N + 1, n_x, m)
        """
        u = self._check_input(u)
        x = np.zeros((self.n_steps + 1, self.n_states) + u.shape[2:])
        A, B = self.A, self.B
        xk = x[0]
        for k in range(self.n_steps):
            xk = A[k] @ xk + B[k] @ u[k]
            x[k + 1] = xk
        return x

    def adjoint(self, w):
        """Return ``G^T w``: the inputs' sensitivities to a weight ``w`` on the states.

        Parameters
        ----------
        w : ndarray, shape (N + 1, n_x) or (N + 1, n_x, m)
            Weights of the states ``dx_0..dx_N`` (``w[0]`` has no effect: dx_0 = 0).

        Returns
        -------
        ndarray, shape (N, n_u) or (N, n_u, m)
        """
        w = np.asarray(w, dtype=float)
        if w.shape[:2] != (self.n_steps + 1, self.n_states):
            raise IlcDimensionError(f'weights must have shape ({self.n_steps + 1}, '
                                    f'{self.n_states}[, m]); got {w.shape}')
        out = np.zeros((self.n_steps, self.n_inputs) + w.shape[2:])
        A_T = np.swapaxes(self.A, 1, 2)
        B_T = np.swapaxes(self.B, 1, 2)
        lam = w[self.n_steps]
        for k in range(self.n_steps - 1, -1, -1):
            out[k] = B_T[k] @ lam
            lam = w[k] + A_T[k] @ lam
        return out

    def dense(self):
        """Return the lifted matrix ``G`` (N n_x, N n_u): rows dx_1..dx_N, cols u_0..u_{N-1}.

        It costs ``N^2 n_x^2 n_u / 2`` multiplications and ``8 N^2 n_x n_u`` bytes (207 MB for
        N = 1200, n_x = 6, n_u = 3): for tests, short trials and baselines.
        """
        N, nx, nu = self.n_steps, self.n_states, self.n_inputs
        G = np.zeros((N, nx, N, nu))
        cols = np.zeros((N, nx, nu))     # cols[s] = response at the current sample to u_s
        for k in range(N):
            if k:
                cols[:k] = np.matmul(self.A[k], cols[:k])
            cols[k] = self.B[k]
            G[k, :, :k + 1, :] = np.transpose(cols[:k + 1], (1, 0, 2))
        return G.reshape(N * nx, N * nu)


def _rk4_step_jacobian(model, data, q, v, tau, h):
    """One RK4 step of ``ddq = aba(q, v, tau)`` (tau held) and its Jacobian.

    Returns ``(q_next, v_next, J)`` with J of shape (2n, 3n): the derivatives of
    ``(q_next, v_next)`` with respect to ``(q, v, tau)``. The stages are those of
    :meth:`ilc_ros.core.models.manipulator.ManipulatorPlant._rk4`.
    """
    import pinocchio as pin

    n = q.shape[0]
    eye = np.eye(n)
    zero = np.zeros((n, n))
    dq1 = np.hstack((eye, zero, zero))      # d(q)/d(q, v, tau)
    dv1 = np.hstack((zero, eye, zero))
    dtau = np.hstack((zero, zero, eye))
    half = 0.5 * h

    def stage(qs, vs, dqs, dvs):
        da_dq, da_dv, minv = pin.computeABADerivatives(model, data, qs, vs, tau)
        acc = np.array(data.ddq)
        return acc, da_dq @ dqs + da_dv @ dvs + minv @ dtau

    a1, da1 = stage(q, v, dq1, dv1)
    v2, dv2 = v + half * a1, dv1 + half * da1
    a2, da2 = stage(q + half * v, v2, dq1 + half * dv1, dv2)
    v3, dv3 = v + half * a2, dv1 + half * da2
    a3, da3 = stage(q + half * v2, v3, dq1 + half * dv2, dv3)
    v4, dv4 = v + h * a3, dv1 + h * da3
    a4, da4 = stage(q + h * v3, v4, dq1 + h * dv3, dv4)
    h6 = h / 6.0
    q_next = q + h6 * (v + 2.0 * (v2 + v3) + v4)
    v_next = v + h6 * (a1 + 2.0 * (a2 + a3) + a4)
    J = np.vstack((dq1 + h6 * (dv1 + 2.0 * (dv2 + dv3) + dv4),
                   dv1 + h6 * (da1 + 2.0 * (da2 + da3) + da4)))
    return q_next, v_next, J


def nominal_torque(model, q_d, dq_d, ddq_d):
    """Torque held over each sample that drives the arm along the reference (N m).

    The inverse dynamics (RNEA) at ``t_k`` and ``t_{k+1}``, averaged: the held torque whose
    integral over the period matches the varying one to second order in dt.

    Parameters
    ----------
    model : pinocchio.Model
        The arm.
    q_d, dq_d, ddq_d : ndarray, shape (N + 1, n)
        Desired positions (rad), velocities (rad/s), accelerations (rad/s^2).

    Returns
    -------
    ndarray, shape (N, n)
    """
    import pinocchio as pin

    data = model.createData()
    tau = np.array([pin.rnea(model, data, q, v, a) for q, v, a in zip(q_d, dq_d, ddq_d)])
    return 0.5 * (tau[:-1] + tau[1:])


def manipulator_closed_loop(model, q_d, dq_d, tau_d, dt, K, L, substeps=1):
    """Lifted model of PD feedback plus held feedforward on a Pinocchio arm, along a reference.

    The plant is integrated from ``x_d(t_k)`` over one period with ``substeps`` RK4 steps under
    the held torque ``tau_d[k]``; the Jacobian of that step map with respect to the state and
    the torque is ``[A_ol | B_ol]``. The torque is ``T_k = -K dq_k - L ddq_k + H_k`` around the
    nominal, so the closed loop is ``A_k = A_ol - B_ol [K L]``, ``B_k = B_ol``, with the state
    ``dx = (q - q_d, dq - dq_d)`` and the input the change of the feedforward ``H``.

    Parameters
    ----------
    model : pinocchio.Model
        The arm the law assumes (its ``nq == nv == n``).
    q_d, dq_d : ndarray, shape (N + 1, n)
        Desired positions (rad) and velocities (rad/s) at samples 0..N.
    tau_d : ndarray, shape (N, n)
        Nominal torque held over each period (N m), e.g. :func:`nominal_torque`.
    dt : float
        Sample period (s).
    K, L : array_like, shape (n,)
        Diagonal position (N m/rad) and velocity (N m s/rad) gains.
    substeps : int
        RK4 steps per sample period (as the plant).

    Returns
    -------
    LtvModel
        ``n_x = 2n`` (positions then velocities), ``n_u = n``.
    """
    q_d = np.asarray(q_d, dtype=float)
    dq_d = np.asarray(dq_d, dtype=float)
    tau_d = np.asarray(tau_d, dtype=float)
    n = model.nv
    N = q_d.shape[0] - 1
    if q_d.shape != (N + 1, n) or dq_d.shape != q_d.shape or tau_d.shape != (N, n):
        raise IlcDimensionError(f'q_d, dq_d must be (N + 1, {n}) and tau_d (N, {n}); got '
                                f'{q_d.shape}, {dq_d.shape}, {tau_d.shape}')
    if int(substeps) != substeps or substeps < 1:
        raise IlcValueError(f'substeps must be an integer >= 1; got {substeps}')
    gain = np.hstack((np.diag(np.asarray(K, dtype=float)), np.diag(np.asarray(L, dtype=float))))
    data = model.createData()
    h = float(dt) / int(substeps)
    A = np.empty((N, 2 * n, 2 * n))
    B = np.empty((N, 2 * n, n))
    for k in range(N):
        q, v = q_d[k], dq_d[k]
        Ak, Bk = np.eye(2 * n), np.zeros((2 * n, n))
        for _ in range(int(substeps)):
            q, v, J = _rk4_step_jacobian(model, data, q, v, tau_d[k], h)
            Ak, Bk = J[:, :2 * n] @ Ak, J[:, :2 * n] @ Bk + J[:, 2 * n:]
        A[k] = Ak - Bk @ gain
        B[k] = Bk
    return LtvModel(A=A, B=B, dt=float(dt))
