"""Norm-optimal ILC (Amann, Owens, Rogers 1996) solved by a Riccati recursion in O(N).

For a lifted model ``e_{i+1} = e_i - G (u_{i+1} - u_i)`` (:class:`~ilc_ros.core.ilc.lifted.
LtvModel`, the error in state coordinates), the update is

    du = argmin ||e_i - G du||_Q^2 + ||du||_R^2 = (G^T Q G + R)^{-1} G^T Q e_i,

with Q and R block diagonal over time (one weight per state and per input). Instead of the
``N n_u`` square dense system, :class:`NormOptimalSolver` solves it as the finite-horizon
linear-quadratic tracking problem it is: minimise ``sum_{k=1}^{N} (e_k - z_k)^T Q (e_k - z_k)
+ sum_{k=0}^{N-1} du_k^T R du_k`` subject to ``z_{k+1} = A_k z_k + B_k du_k, z_0 = 0``. With
the value function ``V_k(z) = z^T P_k z - 2 xi_k^T z + c_k``:

    P_N = Q,  S_k = R + B_k^T P_{k+1} B_k,  F_k = S_k^{-1} B_k^T P_{k+1} A_k,
    P_k = Q_k + A_k^T P_{k+1} (A_k - B_k F_k)            (Q_0 = 0: dx_0 = 0 is fixed)
    xi_N = Q e_N,  xi_k = Q_k e_k + (A_k - B_k F_k)^T xi_{k+1}
    du_k = -F_k z_k + S_k^{-1} B_k^T xi_{k+1}            (forward from z_0 = 0)

``P, F`` depend on the model and the weights only, so they are computed once; each update is
one backward and one forward sweep. The result is the lifted argmin exactly (to rounding; a test
compares it with the dense solve), not an approximation. It is the feedforward form of the
law: the update is applied between trials, the in-trial PD feedback is left as it is (the
causal form of Amann et al. also feeds ``-F_k z_k`` back during the trial; that would change the
controller's per-sample command and is not used here).

For an exact linear model the theory guarantees monotone convergence:
``||e_{i+1}||_Q^2 + ||du||_R^2 <= ||e_i||_Q^2`` (du = 0 is feasible).
"""

import numpy as np

from ilc_ros.core.errors import IlcDimensionError, IlcValueError


def _weights(name, value, n):
    w = np.array(value, dtype=float)
    if w.ndim == 0:
        w = np.full(n, float(w))
    if w.ndim == 1:
        if w.shape != (n,):
            raise IlcDimensionError(f'{name} must have {n} diagonal weights; got {w.shape}')
        w = np.diag(w)
    if w.shape != (n, n):
        raise IlcDimensionError(f'{name} must be ({n},) or ({n}, {n}); got {w.shape}')
    if not np.all(np.isfinite(w)) or not np.allclose(w, w.T, rtol=0, atol=1e-12 * abs(w).max()):
        raise IlcValueError(f'{name} must be finite and symmetric')
    return w


class NormOptimalSolver:
    """Riccati solution of the norm-optimal ILC step on an :class:`LtvModel`.

    Parameters
    ----------
    model : LtvModel
        ``dx_{k+1} = A_k dx_k + B_k du_k`` over the trial.
    Q : array_like, shape (n_x,) or (n_x, n_x)
        Weight of the predicted error at every sample 1..N (>= 0).
    R : array_like, shape (n_u,) or (n_u, n_u)
        Weight of the input change at every sample 0..N-1 (> 0).
    """

    def __init__(self, model, Q, R):
        self.model = model
        nx, nu, N = model.n_states, model.n_inputs, model.n_steps
        self.Q = _weights('Q', Q, nx)
        self.R = _weights('R', R, nu)
        if np.linalg.eigvalsh(self.Q).min() < -1e-12 * max(1.0, abs(self.Q).max()):
            raise IlcValueError('Q must be positive semi-definite')
        if np.linalg.eigvalsh(self.R).min() <= 0:
            raise IlcValueError('R must be positive definite')
        A, B = model.A, model.B
        self._F = np.empty((N, nu, nx))         # feedback gain on the predicted state change
        self._G = np.empty((N, nu, nx))         # S^{-1} B^T: gain on xi_{k+1}
        self._Acl_T = np.empty((N, nx, nx))     # (A - B F)^T
        P = self.Q.copy()
        for k in range(N - 1, -1, -1):
            BtP = B[k].T @ P
            S = self.R + BtP @ B[k]
            SinvBt = np.linalg.solve(S, B[k].T)
            F = SinvBt @ P @ A[k]
            Acl = A[k] - B[k] @ F
            self._F[k] = F
            self._G[k] = SinvBt
            self._Acl_T[k] = Acl.T
            P = A[k].T @ P @ Acl
            if k:
                P = P + self.Q
            P = 0.5 * (P + P.T)
        self.P0 = P

    def solve(self, e):
        """Return ``du = argmin ||e - G du||_Q^2 + ||du||_R^2`` and the predicted error.

        Parameters
        ----------
        e : ndarray, shape (N + 1, n_x)
            The error of the last trial in state coordinates at samples 0..N (``e[0]`` has no
            weight: ``dx_0 = 0``).

        Returns
        -------
        du : ndarray, shape (N, n_u)
            The input change for samples 0..N-1.
        e_next : ndarray, shape (N + 1, n_x)
            The model's prediction of the next trial's error, ``e - G du``.
        """
        model = self.model
        N, nx = model.n_steps, model.n_states
        e = np.asarray(e, dtype=float)
        if e.shape != (N + 1, nx):
            raise IlcDimensionError(f'e must have shape ({N + 1}, {nx}); got {e.shape}')
        if not np.all(np.isfinite(e)):
            raise IlcValueError('e contains NaN or Inf')
        Qe = e @ self.Q.T
        ff = np.empty((N, model.n_inputs))
        xi = Qe[N]
        G, Acl_T = self._G, self._Acl_T
        for k in range(N - 1, -1, -1):
            ff[k] = G[k] @ xi
            xi = Acl_T[k] @ xi
            if k:
                xi = xi + Qe[k]
        du = np.empty_like(ff)
        z = np.zeros((N + 1, nx))
        zk = z[0]
        A, B, F = model.A, model.B, self._F
        for k in range(N):
            duk = ff[k] - F[k] @ zk
            du[k] = duk
            zk = A[k] @ zk + B[k] @ duk
            z[k + 1] = zk
        return du, e - z

    def cost(self, e, du=None):
        """Return ``||e||_Q^2 (+ ||du||_R^2)`` over samples 1..N (0..N-1 for du)."""
        e = np.asarray(e, dtype=float)[1:]
        out = float(np.einsum('ki,ij,kj->', e, self.Q, e))
        if du is not None:
            du = np.asarray(du, dtype=float)
            out += float(np.einsum('ki,ij,kj->', du, self.R, du))
        return out


def dense_solve(G, Q, R, e, factor=None):
    """Solve the same step by the dense normal equations (the baseline; the tests' reference).

    Parameters
    ----------
    G : ndarray, shape (N n_x, N n_u)
        Lifted model (:meth:`LtvModel.dense`).
    Q, R : ndarray, shape (n_x,) and (n_u,)
        Diagonal weights.
    e : ndarray, shape (N + 1, n_x)
        Error at samples 0..N (``e[0]`` unused).
    factor : tuple, optional
        A Cholesky factor of ``G^T Q G + R`` from :func:`dense_factor`, reused across updates.

    Returns
    -------
    ndarray, shape (N, n_u)
    """
    from scipy.linalg import cho_solve

    nu = len(R)
    q = np.tile(np.asarray(Q, dtype=float), G.shape[0] // len(Q))
    if factor is None:
        factor = dense_factor(G, Q, R)
    rhs = G.T @ (q * np.asarray(e, dtype=float)[1:].reshape(-1))
    return cho_solve(factor, rhs).reshape(-1, nu)


def dense_factor(G, Q, R):
    """Cholesky factor of ``G^T Q G + R`` (diagonal Q, R), for :func:`dense_solve`."""
    from scipy.linalg import cho_factor

    q = np.tile(np.asarray(Q, dtype=float), G.shape[0] // len(Q))
    r = np.tile(np.asarray(R, dtype=float), G.shape[1] // len(R))
    H = G.T @ (q[:, None] * G)
    H[np.diag_indices_from(H)] += r
    return cho_factor(H, lower=True, overwrite_a=True, check_finite=False)
