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
