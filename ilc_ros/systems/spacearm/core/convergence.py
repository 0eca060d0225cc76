"""Angular momentum of the reduced model, and Kuc's convergence conditions on this plant.

With the base translation eliminated, the generalized momentum of the attitude is
``dL/d(d euler) = M[att, :] dy + E^T h``, i.e. the total angular momentum about the centre of
mass in the base frame is ``L_b = E^-T M[att, :] dy + h`` (:func:`angular_momentum`). Started
at rest it stays zero, so the wheel momentum is then a function of the motion,
``h = -E^-T M[att, :] dy`` (:func:`zero_momentum_wheels`), and the system on ``y`` has the form
``D(y) ddy + B(y, dy) = T`` that Kuc, Nam and Lee linearise.

:func:`sampled_rate` is the fastest closed-loop mode of the passivity-based law's feedback,
``lambda_max(M^-1 K_D) dt`` along the reference: ``M ds/dt = -K_D s + ...`` held over a sample
has a discrete mode near ``1 - lambda dt`` per eigenvalue, stable only below 2.

:func:`check_ilc_conditions` evaluates their Theorem's sufficient conditions along the desired
trajectory with the same formulas as :func:`ilc_ros.core.joint_space.convergence.
check_conditions` (which needs a Pinocchio model of ``D, B`` and so cannot take this reduced
one): ``C_d = M(y_d)``, ``dC_d/dt``, ``E_d = dB/d(dy)`` and ``F_d = d(M ddy_d + B)/dy`` by
central differences of the recursive model.
"""

import numpy as np

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.joint_space.convergence import ConvergenceReport
from ilc_ros.systems.spacearm.core.model import euler_rate_matrix


def angular_momentum(model, y, dy, h, theta):
    """Total angular momentum about the centre of mass, base frame (N m s), shape (3,)."""
    if model.formulation != 'reduced':
        raise IlcConfigError('angular_momentum needs the reduced formulation')
    mass = model.mass_matrix(y, theta)
    return np.linalg.solve(euler_rate_matrix(y[:3]).T, mass[:3] @ dy) + h


def zero_momentum_wheels(model, y, dy, theta):
    """Wheel momentum (base frame, N m s) that makes the total angular momentum zero."""
    mass = model.mass_matrix(y, theta)
    return -np.linalg.solve(euler_rate_matrix(y[:3]).T, mass[:3] @ dy)


def _bias(model, theta, y, dy, ddy):
    """``M ddy + B(y, dy)`` with the zero-momentum wheel state."""
    return model.inverse_dynamics(y, dy, ddy, zero_momentum_wheels(model, y, dy, theta), theta)


def ilc_linearisation(model, theta, reference, stride=10, eps=1e-6):
    """``C_d, dC_d/dt, E_d, F_d`` at every ``stride``-th sample, each (m, n + 3, n + 3)."""
    idx = np.arange(0, reference.n_samples, max(1, int(stride)))
    ny = model.ny
    eye = np.eye(ny)
    out = {name: np.zeros((len(idx), ny, ny)) for name in ('C', 'Cdot', 'E', 'F')}
    zero = np.zeros(ny)
    for i, k in enumerate(idx):
        y, dy, ddy = reference.q[k], reference.dq[k], reference.ddq[k]
        out['C'][i] = model.mass_matrix(y, theta)
        out['Cdot'][i] = (model.mass_matrix(y + eps * dy, theta)
                          - model.mass_matrix(y - eps * dy, theta)) / (2 * eps)
        for j in range(ny):
            d = eps * eye[j]
            out['E'][i][:, j] = (_bias(model, theta, y, dy + d, zero)
                                 - _bias(model, theta, y, dy - d, zero)) / (2 * eps)
            out['F'][i][:, j] = (_bias(model, theta, y + d, dy, ddy)
                                 - _bias(model, theta, y - d, dy, ddy)) / (2 * eps)
    return out['C'], out['Cdot'], out['E'], out['F']


def sampled_rate(model, theta, reference, KD, stride=100):
    """``max_k lambda_max(M(y_d(k))^-1 diag(KD)) dt`` over every ``stride``-th sample.

    ``model``, ``theta``: the controller's model and parameters (the nominal ones: what a
    designer knows); ``KD`` (N m s/rad), one per channel of ``y``. Above about 2 the sampled
    feedback is unstable; the default gains keep it at most 1
    (:func:`~.controllers.sized_arm_kd`).
    """
    return rate_of(inverse_masses(model, theta, reference, stride), KD, reference.dt)


def inverse_masses(model, theta, reference, stride=100):
    """``M(y_d(k))^-1`` at every ``stride``-th sample of ``reference`` (list of ndarrays)."""
    return [np.linalg.inv(model.mass_matrix(reference.q[k], theta))
            for k in range(0, reference.n_samples, max(1, int(stride)))]


def rate_of(inverses, KD, dt):
    """``max lambda_max(M^-1 diag(KD)) dt`` over the given inverse mass matrices."""
    KD = np.asarray(KD, dtype=float)
    return max(float(np.linalg.eigvals(inv * KD).real.max()) for inv in inverses) * dt


def check_ilc_conditions(model, theta, reference, gains, stride=10):
    """Kuc, Nam and Lee's sufficient conditions for ``gains`` on this plant.

    Parameters
    ----------
    model : SpaceArmControlModel
        Reduced formulation.
    theta : ndarray
        Parameters of the plant (true, for the analysis).
    reference : Reference
        Desired ``y``.
    gains : JointGains
        n + 3 channels.
    stride : int
        Evaluate every ``stride``-th sample.

    Returns
    -------
    ConvergenceReport
    """
    C, Cdot, E, F = ilc_linearisation(model, theta, reference, stride)
    K, L, beta = (np.asarray(x, dtype=float) for x in (gains.K, gains.L, gains.beta))
    ratios = K / L
    a = float(ratios.min())
    proportional = bool(np.allclose(ratios, ratios[0], rtol=1e-12, atol=0.0))

    def norm(arr):
        return float(np.linalg.norm(arr, ord=2, axis=(1, 2)).max())

    C_max, Cdot_max, F_max, E_max = norm(C), norm(Cdot), norm(F), norm(E)
    lam = float(np.min((2.0 - beta) * L))
    l_a = lam - (2.0 * a * C_max + Cdot_max)
    l_b = lam - (2.0 / a) * F_max
    lhs = float(np.sqrt(l_a * l_b)) if (l_a > 0 and l_b > 0) else float('nan')
    return ConvergenceReport(a=a, proportional=proportional, lambda_min=lam, C_max=C_max,
                             Cdot_max=Cdot_max, F_max=F_max, E_max=E_max, l_a=l_a, l_b=l_b,
                             lhs=lhs, rhs=F_max / a)
