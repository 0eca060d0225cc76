"""Stability and passivity checks shared by the learning laws."""

import numpy as np


def positive_real(num, den, n_grid=4000, tol=1e-12):
    """Whether ``F(z) = num(z)/den(z)`` is positive real (discrete), with a pole at z = 1 allowed.

    Checks: poles inside the unit circle except simple poles on it with positive residue, and
    ``Re F(e^{j w}) >= 0`` on the unit circle away from the poles. Polynomials in z, highest
    power first. Returns ``(ok, reason)``.
    """
    num, den = np.atleast_1d(np.asarray(num, float)), np.atleast_1d(np.asarray(den, float))
    poles = np.roots(den)
    for pole in poles:
        r = abs(pole)
        if r > 1 + 1e-9:
            return False, f'pole {pole:.4g} outside the unit circle'
        if abs(r - 1) <= 1e-9:
            mult = np.sum(np.abs(poles - pole) < 1e-6)
            if mult > 1:
                return False, f'multiple pole {pole:.4g} on the unit circle'
            other = np.atleast_1d(np.poly(np.delete(poles, np.argmin(np.abs(poles - pole)))))
            residue = np.polyval(num, pole) / (den[0] * np.polyval(other, pole))
            if residue.real <= 0 or abs(residue.imag) > 1e-9:
                return False, f'residue {residue:.4g} at the pole {pole:.4g} is not positive'
    w = np.linspace(1e-4, np.pi, n_grid)
    z = np.exp(1j * w)
    near = np.min(np.abs(z[:, None] - poles[None, :]), axis=1) < 1e-3
    re = (np.polyval(num, z) / np.polyval(den, z)).real
    worst = np.min(np.where(near, np.inf, re))
    if worst < -tol:
        return False, f'Re F(e^jw) reaches {worst:.3g} < 0'
    return True, 'positive real'
