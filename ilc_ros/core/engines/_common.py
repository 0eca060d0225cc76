"""What both engines share: torque checks, effort clipping, limit checks, the payload frame.

Every plant built by :func:`ilc_ros.core.engines.make_plant` validates a torque command the same
way (one line naming the joint), clips it to the effort limits with the same two numpy
operations (so ``applied`` is bit for bit the same in both engines) and reports a joint outside
its position or velocity limit the same way after a step.
"""

import math
from typing import NamedTuple

import numpy as np

from ilc_ros.core.errors import IlcConfigError, IlcDimensionError, IlcValueError


class TorqueCommandError(IlcValueError):
    """A torque command that cannot be applied (NaN, Inf); the plant state is unchanged."""


class TorqueShapeError(TorqueCommandError, IlcDimensionError):
    """A torque command of the wrong length or shape; the plant state is unchanged."""


class LimitViolation(NamedTuple):
    """The first joint found outside a limit after a step.

    ``which`` is ``'lower'`` or ``'upper'`` (position, rad or m), ``'velocity'`` (rad/s or m/s,
    ``value`` is the velocity and ``limit`` the bound on its magnitude) or ``'not finite'``
    (the state is NaN or Inf: the simulation diverged; ``limit`` is NaN).
    """

    joint: str
    value: float
    limit: float
    which: str

    def __str__(self):
        """One line for a log or an error: joint, value, which limit."""
        if self.which == 'not finite':
            return f'joint {self.joint!r}: state is not finite ({self.value})'
        if self.which == 'velocity':
            return (f'joint {self.joint!r}: velocity {self.value:.6g} outside the limit '
                    f'+-{self.limit:.6g}')
        return f'joint {self.joint!r}: position {self.value:.6g} beyond the {self.which} limit ' \
               f'{self.limit:.6g}'


def check_dt(dt, substeps):
    """Return ``(dt, substeps)`` as (float, int), refusing a non-positive dt or substeps < 1."""
    try:
        dt_f = float(dt)
    except (TypeError, ValueError):
        raise IlcValueError(f'dt must be a number of seconds; got {dt!r}') from None
    if not (np.isfinite(dt_f) and dt_f > 0.0):
        raise IlcValueError(f'dt must be finite and > 0; got {dt!r}')
    if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
        raise IlcValueError(f'substeps must be an integer >= 1; got {substeps!r}')
    return dt_f, int(substeps)


def as_torque(tau_cmd, joint_names):
    """Return ``tau_cmd`` as a float64 array of shape (n,), or raise naming what is wrong.

    Raises
    ------
    TorqueShapeError
        Not n numbers (n = ``len(joint_names)``).
    TorqueCommandError
        A NaN or Inf, naming the joint(s).
    """
    n = len(joint_names)
    # Fast path (every sample): a float64 (n,) array with a finite sum has finite elements.
    if (type(tau_cmd) is np.ndarray and tau_cmd.dtype == np.float64 and tau_cmd.shape == (n,)
            and math.isfinite(tau_cmd.sum())):
        return tau_cmd
    if type(tau_cmd) is not np.ndarray or tau_cmd.dtype != np.float64:
        try:
            tau_cmd = np.asarray(tau_cmd, dtype=float)
        except (TypeError, ValueError):
            raise TorqueShapeError(f'torque command must be {n} numbers (N m or N) for joints '
                                   f'{list(joint_names)}; got {tau_cmd!r}') from None
    if tau_cmd.shape != (n,):
        raise TorqueShapeError(f'torque command must have {n} values (joints '
                               f'{list(joint_names)}); got shape {tau_cmd.shape}')
    finite = np.isfinite(tau_cmd)
    if not finite.all():
        joints = ', '.join(f'{joint_names[i]!r}={tau_cmd[i]}' for i in np.flatnonzero(~finite))
        raise TorqueCommandError(f'torque command is not finite at joint {joints}')
    return tau_cmd


def clip(tau_cmd, limits, neg_limits):
    """Clip to the symmetric effort limits; returns ``(applied, saturated)``.

    The same two operations as :class:`ilc_ros.core.models.manipulator.ManipulatorPlant`, so
    both engines report the very same ``applied`` for one command.
    """
    applied = np.minimum(np.maximum(tau_cmd, neg_limits), limits)
    return applied, applied != tau_cmd


def first_violation(q, dq, joint_names, lower, upper, velocity_limits):
    """Return the first joint (URDF order) outside its position or velocity limit, or None.

    Per joint the position is checked first, then the velocity; a NaN or Inf counts as a
    violation (``which='not finite'``).
    """
    finite = np.isfinite(q) & np.isfinite(dq)
    bad = ~finite | (q < lower) | (q > upper) | (np.abs(dq) > velocity_limits)
    if not bad.any():
        return None
    i = int(np.flatnonzero(bad)[0])
    name = joint_names[i]
    if not finite[i]:
        value = q[i] if not np.isfinite(q[i]) else dq[i]
        return LimitViolation(name, float(value), float('nan'), 'not finite')
    if q[i] < lower[i]:
        return LimitViolation(name, float(q[i]), float(lower[i]), 'lower')
    if q[i] > upper[i]:
        return LimitViolation(name, float(q[i]), float(upper[i]), 'upper')
    return LimitViolation(name, float(dq[i]), float(velocity_limits[i]), 'velocity')


def limit_arrays(arm):
    """Return the position and velocity limits of ``arm`` (NaN bounds become inf)."""
    n = len(arm.joint_names)
    lower = np.asarray(arm.lower, dtype=float).reshape(n)
    upper = np.asarray(arm.upper, dtype=float).reshape(n)
    vel = np.asarray(arm.velocity_limits, dtype=float).reshape(n)
    return (np.where(np.isnan(lower), -np.inf, lower), np.where(np.isnan(upper), np.inf, upper),
            np.where(np.isnan(vel), np.inf, vel))


def effort_limits(arm):
    """Return the effort limits of ``arm`` as a float array, refusing any that is not > 0."""
    lim = np.asarray(arm.effort_limits, dtype=float).reshape(-1)
    names = list(arm.joint_names)
    if lim.shape != (len(names),):
        raise IlcValueError(f'{arm.name}: {len(names)} effort limits needed; got {lim.shape}')
    bad = np.flatnonzero(~(lim > 0))
    if bad.size:
        raise IlcValueError(f'{arm.name}: effort limit of joint {names[bad[0]]!r} must be > 0; '
                            f'got {lim[bad[0]]}')
    return lim


def per_joint(arm, attr):
    """Return ``arm.<attr>`` (damping, friction, armature) as (n,) floats, finite and >= 0."""
    names = list(arm.joint_names)
    value = getattr(arm, attr, None)
    if value is None:
        return np.zeros(len(names))
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (len(names),):
        raise IlcValueError(f'{arm.name}: {attr} needs {len(names)} values; got {arr.shape}')
    bad = np.flatnonzero(~(np.isfinite(arr) & (arr >= 0)))
    if bad.size:
        raise IlcValueError(f'{arm.name}: {attr} of joint {names[bad[0]]!r} must be finite and '
                            f'>= 0; got {arr[bad[0]]}')
    return arr


def payload_point(model, frame, joint_names):
    """Locate a point payload at ``frame``: ``(joint id, position in that joint's frame)``.

    Parameters
    ----------
    model : pinocchio.Model
        The arm's model.
    frame : str or None
        A frame of the model (a URDF link or joint name). None: the origin of the last link
        (the frame of the last joint).
    joint_names : sequence of str
        The controlled joints (the payload must ride on one of them).

    Returns
    -------
    (int, ndarray (3,))
        Pinocchio joint id carrying the payload and the point in that joint's frame (m).
    """
    if frame is None:
        return model.njoints - 1, np.zeros(3)
    if not isinstance(frame, str) or not model.existFrame(frame):
        names = sorted({f.name for f in model.frames} - {'universe'})
        raise IlcValueError(f'payload frame {frame!r} is not a frame of the model; '
                            f'frames: {names}')
    fid = model.getFrameId(frame)
    f = model.frames[fid]
    jid = int(f.parentJoint)
    if jid == 0:
        raise IlcValueError(f'payload frame {f.name!r} is fixed to the base: no joint carries it')
    if model.names[jid] not in joint_names:
        raise IlcValueError(f'payload frame {f.name!r} rides on joint {model.names[jid]!r}, '
                            'which is not controlled')
    return jid, np.array(f.placement.translation, dtype=float)


RK4_BOUND = 2.0     # largest h * lambda accepted (RK4's real-axis stability limit is ~2.785)
STIFFNESS_SAMPLES = 64  # seeded configurations (plus the neutral one) for lambda_max


def _configurations(model, lower, upper, samples, seed):
    lo = np.where(np.isfinite(lower), lower, -np.pi)
    hi = np.maximum(np.where(np.isfinite(upper), upper, np.pi), lo)
    rng = np.random.default_rng(seed)
    return [np.clip(np.zeros(model.nq), lo, hi)] + [rng.uniform(lo, hi) for _ in range(samples)]


def _minverse(pin, model, data, q):
    minv = pin.computeMinverse(model, data, q)
    return np.triu(minv) + np.triu(minv, 1).T


def max_minv_diagonal(model, lower, upper, samples=STIFFNESS_SAMPLES, seed=0):
    """Return the largest ``(M(q)^-1)_ii`` per joint over the configurations of the check.

    ``1 / (M^-1)_ii`` is joint i's smallest effective inertia (kg m^2, the other joints free).
    """
    import pinocchio as pin
    data = model.createData()
    return np.max([np.diag(_minverse(pin, model, data, q))
                   for q in _configurations(model, lower, upper, samples, seed)], axis=0)


def velocity_eigenvalue(model, coeffs, lower, upper, samples=STIFFNESS_SAMPLES, seed=0):
    """Return the largest eigenvalue of ``M(q)^-1 diag(coeffs)`` over seeded configurations.

    The rate (1/s) at which a velocity-proportional joint torque ``coeffs * v`` (damping, or
    the slope of a friction law) decays the joint velocities: an explicit RK4 step ``h`` is
    stable for ``h * lambda`` below about 2.785. ``M`` includes ``model.armature``.
    Configurations: the neutral one (clipped into the limits) and ``samples`` uniform draws
    inside the position limits (``[-pi, pi]`` where a bound is infinite).
    """
    import pinocchio as pin
    root = np.sqrt(np.asarray(coeffs, dtype=float))
    if not np.any(root):
        return 0.0
    data = model.createData()
    worst = 0.0
    for q in _configurations(model, lower, upper, samples, seed):
        sym = root[:, None] * _minverse(pin, model, data, q) * root[None, :]
        worst = max(worst, float(np.linalg.eigvalsh(sym)[-1]))
    return worst


def _damping_eigenvalue(arm, armature, damping, lower, upper):
    import pinocchio as pin
    model = pin.Model(arm.model)
    model.armature = np.asarray(armature, dtype=float).copy()
    return velocity_eigenvalue(model, damping, lower, upper)


def _fewest(dt, lam, extra, extra_scales, h):
    if extra_scales:
        return max(1, int(np.ceil(dt * (lam + extra / h) / RK4_BOUND)))
    return max(1, int(np.ceil(dt * lam / (RK4_BOUND - extra))))


def min_substeps(arm, armature, damping, lower, upper, dt, extra=0.0):
    """Return the fewest substeps of ``dt`` for which :func:`check_damping_step` passes.

    ``extra``: a friction share of ``h * lambda`` that stays the same at any step.
    """
    lam = _damping_eigenvalue(arm, armature, damping, lower, upper)
    return _fewest(dt, lam, extra, False, dt)


def check_damping_step(arm, armature, damping, lower, upper, dt, substeps, extra=0.0,
                       extra_scales=False):
    """Refuse a damping (plus ``extra``, a friction slope's share of h * lambda) RK4 can't step.

    ``M(q)`` is ``arm.model``'s with ``armature`` (n,) on the diagonal; ``extra`` is the
    friction's share of ``h * lambda`` at this step, which either stays the same at any step
    (``extra_scales=False``: a friction scale sized with the step) or scales with ``h``.
    Returns ``lambda_D`` (1/s, :func:`velocity_eigenvalue` of the damping). Raises
    IlcConfigError naming the fewest substeps that would pass when ``h * lambda_D + extra``
    exceeds :data:`RK4_BOUND` (``h = dt / substeps``).
    """
    lam = _damping_eigenvalue(arm, armature, damping, lower, upper)
    h = dt / substeps
    if h * lam + extra > RK4_BOUND:
        need = _fewest(dt, lam, extra, extra_scales, h)
        raise IlcConfigError(
            f'{arm.name}: the joint damping makes an RK4 step of {h:g} s unstable (h * lambda '
            f'= {h * lam + extra:.3g} > {RK4_BOUND}: light links with damping); use substeps '
            f'>= {need}, or add armature')
    return lam


def check_mass(mass):
    """Return ``mass`` (kg) as a float, refusing a NaN, Inf or negative value."""
    try:
        m = float(mass)
    except (TypeError, ValueError):
        raise IlcValueError(f'payload mass must be a number of kg; got {mass!r}') from None
    if not (np.isfinite(m) and m >= 0.0):
        raise IlcValueError(f'payload mass must be finite and >= 0 kg; got {mass!r}')
    return m
