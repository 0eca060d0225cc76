"""Q-filtered PD-type ILC: a zero-phase low-pass Q (scipy.signal) and its convergence check.

The law (Bristow, Tharayil, Alleyne, "A survey of iterative learning control", IEEE Control
Systems 2006, eq. 7 with a PD-type learning function)::

    u_{i+1}(k) = Q[ u_i + k_p e_i(k + shift) + k_d de_i(k + shift) ],   k = 0..N-1,

with ``Q`` a Butterworth low-pass run forward and backward
(:class:`~ilc_ros.core.ilc.filters.ZeroPhaseLowpass`, ``scipy.signal.sosfiltfilt``): zero
phase, magnitude ``|B(e^{jw})|^2``. Where ``k + shift > N`` the last error is used
(:func:`~ilc_ros.core.ilc.filters.shift_rows`). The filter runs over the applied inputs
0..N-1 only: the input of the last sample N is never applied (the trial ends there), so it is
set to ``u(N - 1)`` and takes no part in the iteration.

Monotone convergence. Along a linearisation ``dx = G du + dx_free`` of the closed loop
(:class:`~ilc_ros.core.ilc.lifted.LtvModel`, ``e = -dx``), the update is the affine map
``u_{i+1} = T u_i + c`` with ``T = Q (I - Gamma S G)`` (S: the shift; Gamma: the PD gains), so
``||u_{i+1} - u_inf|| <= ||T||_2 ||u_i - u_inf||``: ``||T||_2 < 1`` (the largest singular value
of the lifted matrix, filter edges included) is the sufficient condition for monotone
convergence of the feedforward in the 2-norm, for this trial length. The classic
frequency-domain form of the same condition, ``sup_w sigma_max(Q(e^{jw}) (I - e^{j w shift}
Gamma P(e^{jw}))) < 1``, needs a time-invariant plant; it is evaluated here with the
linearisation frozen at each sample (an indication for the time-varying loop, not a proof).
"""

from dataclasses import dataclass

import numpy as np

from ilc_ros.core.errors import IlcDimensionError
# ZeroPhaseLowpass is re-exported: the Q of this law, imported from here by its users.
from ilc_ros.core.ilc.filters import shift_rows, ZeroPhaseLowpass  # noqa: F401


class PdQLaw:
    """The Q-filtered PD-type update of the feedforward (see the module docstring).

    Parameters
    ----------
    kp : array_like, shape (n,)
        Learning gain on the position error (N m/rad).
    kd : array_like, shape (n,)
        Learning gain on the velocity error (N m s/rad).
    shift : int
        Samples of lead: the error at k + shift updates the input at k.
    q_filter : ZeroPhaseLowpass
    """

    name = 'pd_q'

    def __init__(self, kp, kd, shift, q_filter):
        self.kp = np.asarray(kp, dtype=float)
        self.kd = np.asarray(kd, dtype=float)
        self.shift = int(shift)
        self.q_filter = q_filter

    def update(self, H, record):
        """Return the next feedforward, shape (n_samples, n), from a trial record (e, de)."""
        H = np.asarray(H, dtype=float)
        if H.shape != record.e.shape or H.shape != record.de.shape:
            raise IlcDimensionError(f'H, e and de must share a shape; got {H.shape}, '
                                    f'{record.e.shape}, {record.de.shape}')
        learn = self.kp * shift_rows(record.e, self.shift) + self.kd * shift_rows(record.de,
                                                                                  self.shift)
        out = np.empty_like(H)
        out[:-1] = self.q_filter(H[:-1] + learn[:-1])
        out[-1] = out[-2]
        return out


@dataclass(frozen=True)
class QFilterReport:
    """Result of :func:`check_pd_q`: the monotone-convergence conditions, measured."""

    lifted_norm: float          # ||Q (I - Gamma S G)||_2 of the lifted linearised loop
    filter_norm: float          # ||Q||_2 of the lifted filter alone (edges included)
    frequency_bound: float      # max over frozen samples and w of sigma_max(Q (I - z^s Gamma P))
    worst_frequency: float      # Hz, where the frequency bound is reached
    worst_time: float           # s, the frozen sample where it is reached
    q_gain_at_worst: float      # |Q| there
    cutoff: float               # Hz
    order: int

    @property
    def holds(self):
        """Return whether the lifted sufficient condition ``||T||_2 < 1`` holds."""
        return bool(self.lifted_norm < 1.0)

    def summary(self):
        """One line for the log."""
        verdict = 'holds' if self.holds else 'does NOT hold'
        return (f'Q-filtered PD-type ILC: monotone convergence condition {verdict}: '
                f'||Q(I - Gamma S G)||_2 = {self.lifted_norm:.4g} (lifted, linearised along the '
                f'reference; ||Q||_2 = {self.filter_norm:.4g}); frequency-domain bound '
                f'sup_w sigma_max(Q(I - z^s Gamma P)) = '
                f'{self.frequency_bound:.4g} at {self.worst_frequency:.3g} Hz, t = '
                f'{self.worst_time:.3g} s (|Q| = {self.q_gain_at_worst:.3g}; frozen-time, '
                f'indicative); Q: order-{self.order} Butterworth at {self.cutoff:g} Hz, '
                'forward-backward')

    def as_dict(self):
        """Plain dict (for diagnostics)."""
        d = dict(self.__dict__)
        d['holds'] = self.holds
        return d


def _gamma(kp, kd):
    return np.hstack((np.diag(np.asarray(kp, dtype=float)), np.diag(np.asarray(kd, dtype=float))))


def lifted_norm(model, kp, kd, shift, q_filter, tol=1e-6, ncv=60):
    """``||Q (I - Gamma S G)||_2`` of the update of the applied inputs u_0..u_{N-1}.

    ``G`` maps u_0..u_{N-1} to the state deviations dx_1..dx_N; ``S`` picks
    ``dx_{min(k + shift, N)}`` for input k; ``e = -dx``, so the learning term is
    ``-Gamma S dx``. Computed with ARPACK on operators (forward and adjoint sweeps of the model,
    the filter's matrix), never forming the lifted matrix.
    """
    from scipy.sparse.linalg import LinearOperator, svds

    N, n = model.n_steps, model.n_inputs
    gamma = _gamma(kp, kd)
    Qm = q_filter.matrix(N)
    size = N * n
    rows = np.minimum(np.arange(N) + shift, N)    # state row each input learns from

    def learn(u):                    # Gamma S G u, u of shape (N, n, m)
        x = model.simulate(u)
        return np.einsum('ij,kjm->kim', gamma, x[rows])

    def learn_T(y):                  # (Gamma S G)^T y
        w = np.einsum('ji,kjm->kim', gamma, y)
        ws = np.zeros((N + 1, 2 * n) + y.shape[2:])
        np.add.at(ws, rows, w)
        return model.adjoint(ws)

    def mat(x):
        u = x.reshape(N, n, -1)
        return np.einsum('kl,lim->kim', Qm, u - learn(u)).reshape(size, -1)

    def rmat(y):
        v = np.einsum('lk,lim->kim', Qm, y.reshape(N, n, -1))
        return (v - learn_T(v)).reshape(size, -1)

    op = LinearOperator((size, size), matvec=lambda x: mat(x[:, None])[:, 0],
                        rmatvec=lambda y: rmat(y[:, None])[:, 0], matmat=mat, rmatmat=rmat,
                        dtype=float)
    s = svds(op, k=1, which='LM', tol=tol, ncv=ncv, return_singular_vectors=False,
             random_state=np.random.default_rng(0))
    return float(s[0])


def frequency_bound(model, kp, kd, shift, q_filter, stride=10, n_freq=400):
    """Frozen-time ``sup_w sigma_max(Q(e^{jw}) (I - e^{j w shift} Gamma P_k(e^{jw})))``.

    ``P_k(z) = (z I - A_k)^{-1} B_k`` (feedforward to state deviation) at every ``stride``-th
    sample; the learning acts on ``e = -dx``, hence the ``I - ...`` with P's sign.

    Returns
    -------
    (bound, w_worst (rad/sample), k_worst, |Q| at w_worst)
    """
    gamma = _gamma(kp, kd)
    w = np.linspace(1e-3, np.pi, n_freq)
    z = np.exp(1j * w)
    ks = np.arange(0, model.n_steps, max(1, int(stride)))
    A, B = model.A[ks], model.B[ks]
    nx = model.n_states
    M = z[None, :, None, None] * np.eye(nx) - A[:, None]            # (K, W, nx, nx)
    P = np.linalg.solve(M, np.broadcast_to(B[:, None], M.shape[:2] + B.shape[1:]))
    lead = (z ** shift)[None, :, None, None]
    T = np.eye(gamma.shape[0]) - lead * np.einsum('ij,kwjm->kwim', gamma, P)
    qg = q_filter.gain(w)
    s = np.linalg.svd(T, compute_uv=False)[..., 0] * qg[None, :]
    i, j = np.unravel_index(np.argmax(s), s.shape)
    return float(s[i, j]), float(w[j]), int(ks[i]), float(qg[j])


def check_pd_q(model, kp, kd, shift, q_filter):
    """Evaluate both conditions for the given gains and filter: a :class:`QFilterReport`."""
    bound, w, k, qg = frequency_bound(model, kp, kd, shift, q_filter)
    return QFilterReport(lifted_norm=lifted_norm(model, kp, kd, shift, q_filter),
                         filter_norm=float(np.linalg.norm(q_filter.matrix(model.n_steps), 2)),
                         frequency_bound=bound, worst_frequency=w / (2 * np.pi * model.dt),
                         worst_time=k * model.dt, q_gain_at_worst=qg,
                         cutoff=q_filter.cutoff, order=q_filter.order)
