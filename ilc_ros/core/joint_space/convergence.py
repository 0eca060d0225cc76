"""The sufficient convergence conditions of the Theorem of Kuc, Nam and Lee (1991).

Along the desired trajectory, the linearisation (eq. 3) of ``D(q) ddq + B(q, dq) + G(q) = T`` is
``C_d = D(q_d)``, ``E_d = dB/d(dq)``, ``F_d = d(D ddq_d + B + G)/dq``: the derivatives of the
inverse dynamics (RNEA) with respect to velocity and position, from Pinocchio's analytical
derivatives. ``dC_d/dt = C + C^T`` (the Coriolis matrix; dD/dt - 2C is skew). With ``K = a L``::

    l_a = lambda_min((2 - beta) L) - (2 a ||C_d||_m + ||dC_d/dt||_m) > 0
    l_b = lambda_min((2 - beta) L) - (2 / a) ||F_d||_m > 0
    sqrt(l_a l_b) > ||F_d||_m / a

``||.||_m`` is the largest induced 2-norm over the trajectory; beta is a scalar in the proof
(for per-joint beta, ``(2 - beta) L`` is the diagonal matrix with entries (2 - beta_j) L_j).

K not a multiple of L: the proof needs ``K = a L`` exactly. For a diagonal K that is not, the
conditions are evaluated with ``a = min_j K_jj / L_jj``, the largest a with ``K - a L >= 0``,
and the result is flagged ``proportional=False``: the extra stiffness ``K - a L`` is not covered
by the proof, so the verdict is then an indication, not a guarantee. The conditions are
sufficient, not necessary: failing them is a warning, never a refusal.
"""

from dataclasses import dataclass

import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class ConvergenceReport:
    """Result of :func:`check_conditions` (norms in SI units of the respective matrices)."""

    a: float
    proportional: bool
    lambda_min: float        # lambda_min((2 - beta) L)
    C_max: float             # ||C_d||_m  (kg m^2)
    Cdot_max: float          # ||dC_d/dt||_m
    F_max: float             # ||F_d||_m  (N m/rad)
    E_max: float             # ||E_d||_m  (N m s/rad), for information
    l_a: float
    l_b: float
    lhs: float               # sqrt(l_a l_b) (nan if l_a or l_b < 0)
    rhs: float               # ||F_d||_m / a

    @property
    def holds(self):
        """Whether all three conditions hold."""
        return bool(self.l_a > 0 and self.l_b > 0 and self.lhs > self.rhs)

    @property
    def margins(self):
        """``(l_a, l_b, sqrt(l_a l_b) - ||F_d||_m / a)``: positive means satisfied."""
        return self.l_a, self.l_b, self.lhs - self.rhs

    def summary(self):
        """One line for the log."""
        verdict = 'hold' if self.holds else 'do NOT hold'
        note = '' if self.proportional else (
            f' (K is not a multiple of L: evaluated with a = min K/L = {self.a:.4g}; '
            'indicative only)')
        if np.isfinite(self.lhs):
            third = f'sqrt(l_a l_b) = {self.lhs:.4g} vs ||F_d||_m/a = {self.rhs:.4g}'
        else:
            failed = ' and '.join(n for n, v in (('l_a', self.l_a), ('l_b', self.l_b))
                                  if not v > 0)
            third = (f'sqrt(l_a l_b) > ||F_d||_m/a = {self.rhs:.4g} not evaluated '
                     f'({failed} <= 0 already fails)')
        return (f'convergence conditions {verdict}: l_a = {self.l_a:.4g}, l_b = {self.l_b:.4g}, '
                f'{third}; '
                f'||C_d||_m = {self.C_max:.4g}, ||dC_d/dt||_m = {self.Cdot_max:.4g}, '
                f'||F_d||_m = {self.F_max:.4g}{note}')

    def as_dict(self):
        """Plain dict (for diagnostics and bag metadata)."""
        d = dict(self.__dict__)
        d['holds'] = self.holds
        return d


def linearisation(model, reference):
    """``C_d, dC_d/dt, E_d, F_d`` along the reference, each of shape (n_samples, n, n)."""
    data = model.createData()
    n = reference.n_joints
    out = {name: np.zeros((reference.n_samples, n, n)) for name in ('C', 'Cdot', 'E', 'F')}
    for k in range(reference.n_samples):
        q, dq, ddq = reference.q[k], reference.dq[k], reference.ddq[k]
        dtau_dq, dtau_dv, M = pin.computeRNEADerivatives(model, data, q, dq, ddq)
        M = np.triu(M) + np.triu(M, 1).T
        cor = pin.computeCoriolisMatrix(model, data, q, dq)
        out['C'][k] = M
        out['Cdot'][k] = cor + cor.T
        out['E'][k] = dtau_dv
        out['F'][k] = dtau_dq
    return out['C'], out['Cdot'], out['E'], out['F']


def check_conditions(model, reference, gains):
    """Evaluate the Theorem's conditions for ``gains`` along ``reference``.

    Returns
    -------
    ConvergenceReport
    """
    C, Cdot, E, F = linearisation(model, reference)
    K, L, beta = (np.asarray(x, dtype=float) for x in (gains.K, gains.L, gains.beta))
    ratios = K / L
    a = float(ratios.min())
    proportional = bool(np.allclose(ratios, ratios[0], rtol=1e-12, atol=0.0))
    norm = lambda arr: float(np.linalg.norm(arr, ord=2, axis=(1, 2)).max())  # noqa: E731
    C_max, Cdot_max, F_max, E_max = norm(C), norm(Cdot), norm(F), norm(E)
    lam = float(np.min((2.0 - beta) * L))
    l_a = lam - (2.0 * a * C_max + Cdot_max)
    l_b = lam - (2.0 / a) * F_max
    lhs = float(np.sqrt(l_a * l_b)) if (l_a > 0 and l_b > 0) else float('nan')
    return ConvergenceReport(a=a, proportional=proportional, lambda_min=lam, C_max=C_max,
                             Cdot_max=Cdot_max, F_max=F_max, E_max=E_max, l_a=l_a, l_b=l_b,
                             lhs=lhs, rhs=F_max / a)
