"""Gains of the joint-space learning controller, and the parameter rows that declare them.

Every system that runs the joint-space controller (:mod:`ilc_ros.core.joint_space`) declares
its gains with :func:`gain_rows` in its parameter table, with its own defaults; the checks
(``K``, ``L`` > 0, ``beta`` in (0, 2), ``shift`` >= 0) are the same everywhere, so a gain vector
that one system refuses, every system refuses.
"""

from dataclasses import dataclass
import math

import numpy as np

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.params import check_value, ParamSpec

GAIN_NAMES = ('K', 'L', 'beta', 'shift')


def gain_rows(K, L, beta, shift=1, length=None, auto=False):
    """Return the parameter rows ``K``, ``L``, ``beta``, ``shift`` with these defaults.

    Parameters
    ----------
    K, L, beta : list of float
        Defaults per joint (N m/rad, N m s/rad, 1). With ``auto``, an empty list means "sized
        from the model" (the system fills it in before building :class:`JointGains`).
    shift : int
        Default update time shift (samples).
    length : int or None
        Fixed number of joints (None: set by the system's joint list, checked across fields).
    auto : bool
        Whether an empty default (sized from the model) is allowed.
    """
    sized = ' Unset: sized from the model along the trajectory.' if auto else ''

    def kind(default):
        return float if not default else None
    return (
        ParamSpec('K', list(K), 'Position gains K (N m/rad), diagonal, > 0.' + sized,
                  length=length, positive_elements=True, element_kind=kind(K)),
        ParamSpec('L', list(L), 'Velocity gains L (N m s/rad), diagonal, > 0.' + sized,
                  length=length, positive_elements=True, element_kind=kind(L)),
        ParamSpec('beta', list(beta), 'Training factor beta per joint, in (0, 2).',
                  length=length, element_open_range=(0.0, 2.0), element_kind=kind(beta)),
        ParamSpec('shift', int(shift),
                  'Update time shift (samples): H(k) += beta T_e(k + shift); 1 is the '
                  'sampled-data form, 0 the literal same-sample rule (its first sample never '
                  'learns and its velocity error stalls; it can diverge on stiff plants).',
                  low=0, high=100),
    )


_ROWS = {row.name: row for row in gain_rows([1.0], [1.0], [1.0])}


def gain_vector(name, value, n):
    """Return gain ``name`` as a vector of ``n`` joints, checked by its row (IlcConfigError).

    A single value is repeated for every joint.
    """
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise IlcConfigError(f'{name} must be numbers; got {value!r}') from None
    if arr.size == 1 and n > 1:
        arr = np.full(n, float(arr[0]))
    reason = check_value(_ROWS[name], arr.tolist(), length=n)
    if reason:
        raise IlcConfigError(reason)
    return arr


@dataclass(frozen=True)
class JointGains:
    """Gains of the learning controller.

    Attributes
    ----------
    K : ndarray, shape (n,)
        Position gains (N m/rad), > 0.
    L : ndarray, shape (n,)
        Velocity gains (N m s/rad), > 0.
    beta : ndarray, shape (n,)
        Training factor per joint, in (0, 2) (Kuc, Nam, Lee, Appendix A).
    shift : int
        Time shift of the update in samples (>= 0): 1 = sampled-data form, 0 = same sample.
    """

    K: np.ndarray
    L: np.ndarray
    beta: np.ndarray
    shift: int = 1

    @classmethod
    def create(cls, K, L, beta, shift=1, n=3):
        """Validate and build; raises :class:`IlcConfigError` naming the offending gain."""
        K = gain_vector('K', K, n)
        L = gain_vector('L', L, n)
        beta = gain_vector('beta', beta, n)
        if isinstance(shift, float) and math.isfinite(shift) and int(shift) == shift:
            shift = int(shift)              # 1.0 is the integer meant
        reason = check_value(_ROWS['shift'], shift)
        if reason:
            raise IlcConfigError(reason)
        for arr in (K, L, beta):
            arr.setflags(write=False)
        return cls(K=K, L=L, beta=beta, shift=int(shift))

    @classmethod
    def from_params(cls, values, n):
        """Build from parameter values ``{'K': ..., 'L': ..., 'beta': ..., 'shift': ...}``."""
        return cls.create(values['K'], values['L'], values['beta'], values['shift'], n=n)

    @property
    def n_joints(self):
        """Return the number of joints."""
        return len(self.K)

    def as_dict(self):
        """Return the gains as plain values (lists for vectors)."""
        return {'K': self.K.tolist(), 'L': self.L.tolist(), 'beta': self.beta.tolist(),
                'shift': self.shift}


#: Default closed-loop bandwidth (Hz) and damping ratio of sized gains, and the bound on the
#: fastest sampled mode ``lambda_max(M^-1 L) dt`` they keep (a discrete mode near
#: ``1 - lambda dt``: stable below 2; 1 leaves a margin for model error).
SIZED_BANDWIDTH = 2.0
SIZED_DAMPING = 1.0
SAMPLED_RATE_LIMIT = 1.0


def mass_diagonals(model, q, stride=1):
    """Return ``M(q_k)`` (with armature) at every ``stride``-th row of ``q`` (list of arrays)."""
    import pinocchio as pin
    data = model.createData()
    out = []
    for k in range(0, len(q), max(1, int(stride))):
        M = pin.crba(model, data, np.asarray(q[k], dtype=float))
        out.append(np.triu(M) + np.triu(M, 1).T)
    return out


def sampled_rate(masses, L, dt):
    """Return ``max_k lambda_max(M_k^-1 diag(L)) dt``: the fastest mode of the velocity loop."""
    L = np.asarray(L, dtype=float)
    return max(float(np.linalg.eigvals(np.linalg.solve(M, np.diag(L))).real.max())
               for M in masses) * dt


def size_gains(model, reference, bandwidth=SIZED_BANDWIDTH, damping=SIZED_DAMPING, beta=0.5,
               shift=1, rate_limit=SAMPLED_RATE_LIMIT, stride=None):
    """Return PD gains sized from the model along the trajectory, and how they were sized.

    For each joint j, with ``m_j`` the largest diagonal entry of the mass matrix (armature
    included) along the reference and ``w = 2 pi bandwidth``: ``K_j = m_j w^2`` and
    ``L_j = 2 damping m_j w`` (a second-order loop of that bandwidth and damping ratio on the
    joint's largest inertia); where the joint's own viscous damping ``D_j`` (``model.damping``,
    the URDF's) dominates, ``K_j = w D_j`` (the first-order loop ``K / D = w`` it then is).
    Then, while the sampled velocity loop's fastest mode
    ``lambda_max(M^-1 L) dt`` along the reference exceeds ``rate_limit``, the bandwidth of the
    joint with the largest ``L_j (M^-1)_jj`` is lowered by 20 % (its K and L recomputed).
    Deterministic.

    Parameters
    ----------
    model : pinocchio.Model
        The arm (armature set).
    reference : Reference
        The trajectory (positions used).
    bandwidth : float
        Closed-loop bandwidth (Hz), > 0.
    damping : float
        Damping ratio, > 0.
    beta, shift
        The learning factor (every joint) and the update shift of the gains.
    rate_limit : float
        Bound on ``lambda_max(M^-1 L) dt``.
    stride : int, optional
        Evaluate every ``stride``-th sample (default: about 100 points along the trial).

    Returns
    -------
    (JointGains, dict)
        The gains, and the sizing figures: ``bandwidth_hz`` per joint, ``damping``, ``m_max``
        (kg m^2), ``sampled_rate``.
    """
    if not (np.isfinite(bandwidth) and bandwidth > 0 and np.isfinite(damping) and damping > 0):
        raise IlcConfigError(f'bandwidth and damping ratio must be > 0; got {bandwidth}, '
                             f'{damping}')
    n = reference.n_joints
    stride = stride or max(1, reference.n_samples // 100)
    masses = mass_diagonals(model, reference.q, stride)
    K, L, f, rate = _sized(masses, reference.dt, bandwidth, damping, rate_limit,
                           np.asarray(getattr(model, 'damping', np.zeros(n)), dtype=float))
    m = np.max([np.diag(M) for M in masses], axis=0)
    return (JointGains.create(K, L, np.full(n, float(beta)), shift, n=n),
            {'bandwidth_hz': f.tolist(), 'damping': float(damping), 'm_max': m.tolist(),
             'sampled_rate': rate})


def sized_pd_gains(model, q, dt, bandwidth=SIZED_BANDWIDTH, damping=SIZED_DAMPING,
                   rate_limit=SAMPLED_RATE_LIMIT):
    """Return ``(kp, kd)`` sized as :func:`size_gains` does, at the poses ``q`` (k, n) only.

    For a PD loop about a few poses (a drive holding a robot, homing): each joint's largest
    inertia at those poses, the bandwidth lowered where the sampled loop at ``dt`` needs it.
    """
    masses = mass_diagonals(model, np.atleast_2d(np.asarray(q, dtype=float)))
    K, L, _, _ = _sized(masses, dt, bandwidth, damping, rate_limit)
    return K, L


def _sized(masses, dt, bandwidth, damping, rate_limit, viscous=None):
    """K, L, the per-joint bandwidths and the sampled rate (see :func:`size_gains`).

    ``viscous``: the joints' own damping (N m s/rad); where it dominates the inertia's share,
    ``K = w D`` keeps the loop's bandwidth (a first-order joint: K / D = w).
    """
    n = masses[0].shape[0]
    viscous = np.zeros(n) if viscous is None else np.asarray(viscous, dtype=float)
    m = np.max([np.diag(M) for M in masses], axis=0)
    inv_diag = np.max([np.diag(np.linalg.inv(M)) for M in masses], axis=0)
    f = np.full(n, float(bandwidth))

    def gains(freq):
        w = 2.0 * np.pi * freq
        return np.maximum(m * w * w, w * viscous), 2.0 * damping * m * w
    K, L = gains(f)
    rate = sampled_rate(masses, L, dt)
    for _ in range(1000):
        if rate <= rate_limit:
            break
        j = int(np.argmax(L * inv_diag))
        f[j] *= 0.8
        K, L = gains(f)
        rate = sampled_rate(masses, L, dt)
    return K, L, f, rate
