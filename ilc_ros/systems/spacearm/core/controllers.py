"""Controllers of the space manipulator, driven sample by sample like the Kuc-Nam-Lee law.

Every controller here has the protocol of
:class:`~ilc_ros.core.joint_space.controller.JointLearningController`: ``reference``,
``iteration``, ``in_trial``, ``next_sample``, ``missing_samples``, ``trial_ended``,
``trial_complete``, ``begin_trial()``, ``command(k, q, dq, allow_gap=False)`` -> effort,
``close_trial()`` -> record, ``learn(record, update=True)``, ``finish_trial(learn=True)``,
``abort_trial()``, ``reset()``, ``set_gains(gains)`` (taking effect at the next trial).

The measurement is what the plant publishes (:meth:`~.plant.SpaceArmPlant.measurement`):
``q = [arm (n, rad), wheel angles (3, rad), base quaternion (x, y, z, w)]`` and
``dq = [arm rates (n, rad/s), wheel rates (3, rad/s), base body rate (3, rad/s)]``. The effort
is ``[arm (n), wheel_x, wheel_y, wheel_z]`` (N m). The controlled coordinates are
``y = (yaw, pitch, roll, arm)``; the attitude is actuated through the wheels
(:meth:`~.reduced.SpaceArmControlModel.wheel_torques`).

* :class:`SpaceArmAdaptiveController` (``adaptive``; ``computed_torque`` = the same law with
  ``adapt=False``, i.e. the nominal, wrong parameters): the passivity-based law of Slotine-Li /
  Ortega-Spong as used by Walker and Wee, with ``e = y - y_d``::

      s = de + Lambda e,    dy_r = dy_d - Lambda e,    ddy_r = ddy_d - Lambda de
      Q = Y(y, dy, dy_r, ddy_r) theta_hat + G(y, h) dy_r - K_D s
      theta_hat(k + 1) = theta_hat(k) - dt Gamma Y^T s            (forward Euler)

  computed in recursive form (:meth:`~.reduced.SpaceArmControlModel.torque_and_gradient`).
  The estimates are the per-iteration memory: each trial starts from the estimates the last
  learned trial ended with.
* :class:`SpaceArmIlcController` (``ilc``): the Kuc-Nam-Lee law itself (reused, not copied) on
  the coordinates ``y``, its attitude torques mapped to the wheels.
"""

from dataclasses import dataclass
import functools
import math

import numpy as np

from ilc_ros.core.errors import IlcConfigError, IlcValueError
from ilc_ros.core.joint_space.controller import JointGains, JointLearningController
from ilc_ros.core.trial import TrialBookkeeping
from ilc_ros.systems.spacearm.core.reduced import GROUPS

ATTITUDE_KD = 400.0         # N m s/rad
ARM_KD_FIRST = 300.0        # N m s/rad at joint 1, falling linearly to ARM_KD_FIRST / n
KD_RATE_LIMIT = 1.0         # the default K_D keeps lambda_max(M^-1 K_D) dt at most this
LAMBDA = 2.0                # 1/s
GAMMA = (5e4, 1e4, 1e4, 1e3)   # per group of GROUPS
ESTIMATE_LIMIT = 1000.0
PUMA_K = (100.0, 200.0, 100.0)  # the PUMA 560 gain pattern of Kuc, Nam and Lee, cycled
PUMA_L = (30.0, 70.0, 30.0)


class AdaptationRunaway(IlcValueError):
    """The parameter estimates became non-finite or left their bound; the trial must stop."""


def _vector(name, value, n, low=None, strict=True):
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.size == 1 and n > 1:
        arr = np.full(n, float(arr[0]))
    if arr.shape != (n,):
        raise IlcConfigError(f'{name} must have {n} values (or one for all); got {arr.size}')
    if not np.all(np.isfinite(arr)):
        raise IlcConfigError(f'{name} must be finite; got {arr.tolist()}')
    if low is not None and (np.any(arr <= low) if strict else np.any(arr < low)):
        rel = '>' if strict else '>='
        raise IlcConfigError(f'{name} must be {rel} {low} (every element); got {arr.tolist()}')
    arr.setflags(write=False)
    return arr


def default_arm_kd(n_links):
    """Arm K_D pattern (N m s/rad): 300 at joint 1 falling linearly, ``300 (1 - i / n)``."""
    return tuple(ARM_KD_FIRST * (1.0 - i / n_links) for i in range(n_links))


@functools.lru_cache(maxsize=None)
def sized_arm_kd(n_links):
    """Return the default arm K_D for ``n_links``: the pattern, lowered where needed.

    The distal joints of a long arm move little inertia (0.03 kg m^2 at some joints of n = 12
    against 2.96 at the last joint of n = 3), so the pattern alone puts the fastest closed-loop
    mode far beyond the sample rate (:func:`~.convergence.sampled_rate` 25 at n = 6, 169 at
    n = 12, against 0.97 at n = 3) and the adaptation runs away. The rule: while that rate,
    along the default reference and with the nominal model, exceeds :data:`KD_RATE_LIMIT`,
    lower by 20 % the arm gain whose ``K_D,i (M^-1)_ii`` is largest (the rate of
    :func:`~.convergence.sampled_rate`, on inverses computed once). For n = 3 nothing changes.
    Deterministic; about 0.15 s at n = 12, cached.
    """
    from ilc_ros.systems.spacearm.core.convergence import inverse_masses, rate_of
    from ilc_ros.systems.spacearm.core.model import SpaceArmParams
    from ilc_ros.systems.spacearm.core.reduced import parameters_of, SpaceArmControlModel
    from ilc_ros.systems.spacearm.core.trajectory import sample_reference
    nominal = SpaceArmParams.default(n_links).nominal()
    model = SpaceArmControlModel(nominal, 'reduced')
    theta = parameters_of(nominal, model.layout)
    reference = sample_reference(n_links)
    KD = np.array((ATTITUDE_KD,) * 3 + default_arm_kd(n_links))
    inv = inverse_masses(model, theta, reference)
    diag = np.max([np.diag(a) for a in inv], axis=0)
    while rate_of(inv, KD, reference.dt) > KD_RATE_LIMIT:
        i = 3 + int(np.argmax((KD * diag)[3:]))
        KD[i] *= 0.8
    return tuple(float(v) for v in KD[3:])


@dataclass(frozen=True)
class AdaptiveGains:
    """Gains of the passivity-based law.

    Attributes
    ----------
    Lambda : ndarray, shape (n + 3,)
        ``s = de + Lambda e`` (1/s), > 0; channels ``(yaw, pitch, roll, arm)``.
    KD : ndarray, shape (n + 3,)
        Feedback on s (N m s/rad), > 0.
    gamma : ndarray, shape (4,)
        Adaptation gain per parameter group ``(mass, first_moment, inertia, pair)``, >= 0; a
        zero group is not adapted. ``s^T Y theta`` is a power (W), so a gain is in
        (parameter unit)^2 / J: kg^2/J, (kg m)^2/J, (kg m^2)^2/J, and the pair entries' units.
    adapt : bool
        False: the computed-torque law with the nominal parameters (no adaptation).
    estimate_limit : float
        Runaway bound: an estimate farther from its nominal value than ``estimate_limit`` times
        the largest nominal magnitude of its group stops the trial.
    leakage : float
        sigma (1/s) of the sigma-modification ``theta_hat_dot = -Gamma Y^T s - sigma (theta_hat -
        theta_nominal)``, >= 0; 0 (default) is the paper's law. A leak bounds the estimates of
        poorly excited parameters (the drift of long arms) at the price of some accuracy: the
        estimates no longer settle where Y^T s = 0 alone would put them.
    """

    Lambda: np.ndarray
    KD: np.ndarray
    gamma: np.ndarray
    adapt: bool = True
    estimate_limit: float = ESTIMATE_LIMIT
    leakage: float = 0.0

    @classmethod
    def create(cls, Lambda=LAMBDA, KD=None, gamma=GAMMA, adapt=True,
               estimate_limit=ESTIMATE_LIMIT, n_links=3, leakage=0.0):
        """Validate and build; raises :class:`IlcConfigError` naming the offending gain.

        ``KD`` defaults to ``[400] * 3`` for the attitude and :func:`sized_arm_kd` for the arm.
        """
        ny = n_links + 3
        if KD is None:
            KD = (ATTITUDE_KD,) * 3 + sized_arm_kd(n_links)
        gamma = _vector('gamma', gamma, len(GROUPS), low=0.0, strict=False)
        if not isinstance(adapt, (bool, np.bool_)):
            raise IlcConfigError(f'adapt must be true or false; got {adapt!r}')
        if isinstance(estimate_limit, bool) or not isinstance(estimate_limit, (int, float)) \
                or not math.isfinite(estimate_limit) or estimate_limit <= 0:
            raise IlcConfigError(f'estimate_limit must be finite and > 0; got {estimate_limit!r}')
        if isinstance(leakage, bool) or not isinstance(leakage, (int, float)) \
                or not math.isfinite(leakage) or leakage < 0:
            raise IlcConfigError(f'leakage must be finite and >= 0; got {leakage!r}')
        return cls(Lambda=_vector('Lambda', Lambda, ny, low=0.0),
                   KD=_vector('KD', KD, ny, low=0.0), gamma=gamma, adapt=bool(adapt),
                   estimate_limit=float(estimate_limit), leakage=float(leakage))

    def gamma_vector(self, layout):
        """Per-parameter adaptation gains, shape (layout.size,)."""
        return self.gamma[layout.groups()]


def default_ilc_gains(n_links, beta=0.6, shift=1):
    """Return the Kuc-Nam-Lee PUMA 560 gains K = (100, 200, 100), L = (30, 70, 30), cycled."""
    ny = n_links + 3
    return JointGains.create(K=[PUMA_K[i % 3] for i in range(ny)],
                             L=[PUMA_L[i % 3] for i in range(ny)], beta=beta, shift=shift, n=ny)


@dataclass
class AdaptiveTrialRecord:
    """One completed trial of the adaptive (or computed-torque) law.

    Per-sample arrays have n_samples rows; ``e = y - y_d`` (rad), ``de`` (rad/s), ``s``
    (rad/s), ``Q`` the generalized command on ``y`` (N m), ``effort`` the command
    ``[arm, wheels]`` (N m; the last row is the measured-only sample N, never applied),
    ``V`` the Lyapunov function (J) when a monitor was given, else None.
    """

    iteration: int
    e: np.ndarray
    de: np.ndarray
    s: np.ndarray
    Q: np.ndarray
    effort: np.ndarray
    theta_start: np.ndarray
    theta_end: np.ndarray
    V: np.ndarray = None
    base_velocity: np.ndarray = None      # world-frame base velocity used (measured_base)
    base_acceleration: np.ndarray = None
    gains: AdaptiveGains = None


class LyapunovMonitor:
    """``V = 1/2 s^T M(y) s + 1/2 theta_tilde^T Gamma^-1 theta_tilde`` from the truth (J).

    A simulation diagnostic: it needs the true parameters. For ``adapt=False`` (or a zero gain
    group) the parameter term leaves the groups that are not adapted out.

    Parameters
    ----------
    model : SpaceArmControlModel
    theta_true : ndarray, shape (layout.size,)
    gamma : ndarray, shape (layout.size,)
        Per-parameter adaptation gains (0: not adapted).
    """

    def __init__(self, model, theta_true, gamma):
        self.model = model
        self.theta_true = np.asarray(theta_true, dtype=float)
        gamma = np.asarray(gamma, dtype=float)
        self._inv = np.divide(1.0, gamma, out=np.zeros_like(gamma), where=gamma > 0)

    def __call__(self, x, s_x, theta_hat):
        """V at coordinates x with sliding variable ``s_x`` and estimates ``theta_hat``."""
        mass = self.model.mass_matrix(x, self.theta_true)
        tilde = theta_hat - self.theta_true
        return 0.5 * float(s_x @ mass @ s_x) + 0.5 * float(tilde @ (self._inv * tilde))


class _TrialBuffers(TrialBookkeeping):
    """Sample bookkeeping shared by the controllers (order, gaps, completeness)."""

    def _init_protocol(self, reference, iteration):
        self.reference = reference
        self.iteration = int(iteration)
        self._next_k = None
        self.missing_samples = 0
        self._pending_gains = None


def _check_measurement(k, q, dq):
    try:
        finite = bool(np.all(np.isfinite(q)) and np.all(np.isfinite(dq)))
    except TypeError:
        finite = False
    if not finite:
        raise IlcValueError(f'sample {k}: measurement contains NaN, Inf or non-numbers')


class SpaceArmAdaptiveController(_TrialBuffers):
    """Passivity-based adaptive law (or computed torque) on the momentum-reduced model.

    Parameters
    ----------
    reference : Reference
        Desired ``y`` (n + 3 channels), N + 1 samples.
    model : SpaceArmControlModel
        Formulation ``'reduced'`` (the paper's) or ``'measured_base'``.
    gains : AdaptiveGains
    theta_nominal : ndarray, shape (layout.size,)
        Prior parameters: the computed-torque model, the start of learning, the bound's centre.
    theta : ndarray, optional
        Estimates to start the next trial from (default ``theta_nominal``).
    iteration : int
        Number of the next trial (1-based).
    monitor : LyapunovMonitor, optional
        When given, V is evaluated at every sample and kept in the record.
    """

    reference: object        # the Reference it learns
    iteration: int           # number of the next (or running) trial, 1-based
    missing_samples: int     # samples skipped in the running trial

    def __init__(self, reference, model, gains, theta_nominal, theta=None, iteration=1,
                 monitor=None):
        if reference.n_joints != model.ny:
            raise IlcConfigError(f'reference has {reference.n_joints} channels; the model '
                                 f'controls {model.ny} (attitude 3 + arm {model.n_links})')
        self._init_protocol(reference, iteration)
        self.model = model
        self.gains = gains
        self.monitor = monitor
        size = model.layout.size
        self.theta_nominal = self._checked_theta('theta_nominal', theta_nominal, size)
        self.theta = self._checked_theta('theta', self.theta_nominal if theta is None else theta,
                                         size)
        groups = model.layout.groups()
        scale = np.array([np.abs(self.theta_nominal[groups == g]).max(initial=0.0)
                          for g in range(len(GROUPS))])
        self.group_scale = np.maximum(scale, 1e-6)[groups]
        self.theta_hat = self.theta.copy()
        self._V = None

    @staticmethod
    def _checked_theta(name, theta, size):
        theta = np.array(theta, dtype=float).reshape(-1)
        if theta.shape != (size,):
            raise IlcConfigError(f'{name} must have {size} parameters; got {theta.size}')
        if not np.all(np.isfinite(theta)):
            raise IlcConfigError(f'{name} contains NaN or Inf')
        return theta

    @property
    def last_lyapunov(self):
        """Return V (J) at the last commanded sample of the running trial (None: no monitor)."""
        if self._V is None or not self._next_k:
            return None
        return float(self._V[self._next_k - 1])

    def set_theta(self, theta):
        """Replace the estimates the next trial starts from (e.g. resumed from a memory)."""
        if self.in_trial:
            raise IlcValueError('estimates can only be replaced between trials')
        self.theta = self._checked_theta('theta', theta, self.model.layout.size)

    def begin_trial(self):
        """Start a trial from the memory's estimates; swap in pending gains."""
        self._swap_pending_gains()
        g, ny, n_samples = self.gains, self.model.ny, self.reference.n_samples
        self._gamma = g.gamma_vector(self.model.layout) if g.adapt else None
        self.theta_hat = self.theta.copy()
        self._theta_start = self.theta.copy()
        self._y = np.zeros((n_samples, ny))
        self._dy = np.zeros((n_samples, ny))
        self._s = np.zeros((n_samples, ny))
        self._Q = np.zeros((n_samples, ny))
        self._effort = np.zeros((n_samples, self.model.n_links + 3))
        self._V = np.full(n_samples, np.nan) if self.monitor is not None else None
        measured = self.model.formulation == 'measured_base'
        self._vb = np.zeros((n_samples, 3)) if measured else None
        self._ab = np.zeros((n_samples, 3)) if measured else None
        self._last_vb = None
        self._next_k = 0
        self.missing_samples = 0

    def command(self, k, q, dq, allow_gap=False, base_velocity=None):
        """Effort ``[arm (n), wheels (3)]`` (N m) for sample k of the running trial.

        Parameters
        ----------
        k : int
            The sample awaited (a later one with ``allow_gap``).
        q, dq : ndarray, shapes (n + 7,), (n + 6,)
            The measurement (see the module docstring).
        allow_gap : bool
            Accept a later sample; skipped samples are counted and the trial is not learned.
        base_velocity : ndarray, shape (3,)
            Only for ``'measured_base'``: base linear velocity in the base frame (m/s), the
            twist of ``/base/odom``; its acceleration is the backward difference over the
            samples (one sample late).

        Raises
        ------
        IlcValueError
            Out-of-order sample, bad measurement, non-finite effort; nothing is stored.
        AdaptationRunaway
            The updated estimates are non-finite or beyond the bound: stop the trial (abort);
            the memory keeps the estimates the trial started from.
        """
        self._check_order(k, allow_gap)
        _check_measurement(k, q, dq)
        model, g, ref = self.model, self.gains, self.reference
        y, dy, h, rot = model.coordinates(np.asarray(q, dtype=float),
                                          np.asarray(dq, dtype=float))
        e = y - ref.q[k]
        e[:3] = (e[:3] + np.pi) % (2.0 * np.pi) - np.pi
        de = dy - ref.dq[k]
        lam = g.Lambda
        s = de + lam * e
        dy_r = ref.dq[k] - lam * e
        ddy_r = ref.ddq[k] - lam * de
        if model.formulation == 'measured_base':
            vb = np.asarray(base_velocity, dtype=float) if base_velocity is not None else None
            if vb is None or vb.shape != (3,) or not np.all(np.isfinite(vb)):
                raise IlcValueError(f'sample {k}: the measured_base formulation needs a finite '
                                    f'base_velocity (3,); got {base_velocity!r}')
            vw = rot @ vb
            if self._last_vb is None:
                aw = np.zeros(3)
            else:
                k_prev, v_prev = self._last_vb
                aw = (vw - v_prev) / (ref.dt * (k - k_prev))
            pad = np.zeros(3)
            x = np.concatenate((pad, y))
            dx = np.concatenate((vw, dy))
            dx_r = np.concatenate((vw, dy_r))
            ddx_r = np.concatenate((aw, ddy_r))
            s_x = np.concatenate((pad, s))
        else:
            x, dx, dx_r, ddx_r, s_x = y, dy, dy_r, ddy_r, s
        theta_hat = self.theta_hat
        tau, grad = model.torque_and_gradient(x, dx, dx_r, ddx_r, h, theta_hat,
                                              s_x if self._gamma is not None else None)
        Q = tau[model.controlled] - g.KD * s
        effort = np.concatenate((Q[3:], model.wheel_torques(y, Q[:3])))
        if not np.all(np.isfinite(effort)):
            raise IlcValueError(f'effort at sample {k} is not finite: {effort.tolist()}')
        new_theta = theta_hat
        if self._gamma is not None:
            new_theta = theta_hat - ref.dt * self._gamma * grad
            if g.leakage:
                new_theta -= (ref.dt * g.leakage) * (theta_hat - self.theta_nominal)
            self._check_runaway(k, new_theta)
        if self._V is not None:
            self._V[k] = self.monitor(x, s_x, theta_hat)
        self._y[k], self._dy[k], self._s[k], self._Q[k], self._effort[k] = y, dy, s, Q, effort
        if self._vb is not None:
            self._vb[k], self._ab[k] = vw, aw
            self._last_vb = (k, vw)
        self.theta_hat = new_theta
        self._advance(k)
        return effort

    def _check_runaway(self, k, theta):
        bad = ~np.isfinite(theta)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise AdaptationRunaway(f'sample {k}: parameter estimate {self.parameter_name(i)} '
                                    f'became {theta[i]}; trial stopped, memory kept')
        excess = np.abs(theta - self.theta_nominal) / self.group_scale
        worst = int(np.argmax(excess))
        if excess[worst] > self.gains.estimate_limit:
            raise AdaptationRunaway(
                f'sample {k}: parameter estimate {self.parameter_name(worst)} = '
                f'{theta[worst]:.6g} is {excess[worst]:.3g} group scales from its nominal '
                f'{self.theta_nominal[worst]:.6g} (limit {self.gains.estimate_limit}); trial '
                'stopped, memory kept')

    def parameter_name(self, i):
        """Human-readable name of parameter i (body, group, component)."""
        lay = self.model.layout
        std_names = ('m', 'mcx', 'mcy', 'mcz', 'Ixx', 'Ixy', 'Iyy', 'Ixz', 'Iyz', 'Izz')
        body = ('base',) + tuple(f'link{j}' for j in range(1, lay.n_bodies))
        if i < lay.n_std:
            return f'{body[i // 10]}.{std_names[i % 10]}'
        j, rest = divmod(i - lay.n_std, 16 * lay.n_bodies)
        kk, ab = divmod(rest, 16)
        return f'U[{body[j]},{body[kk]}][{ab // 4},{ab % 4}]'

    def close_trial(self):
        """End the completed trial; returns its :class:`AdaptiveTrialRecord` (memory unchanged)."""
        if not self.trial_complete:
            got = (self._next_k or 0) - self.missing_samples
            raise IlcValueError(f'trial {self.iteration} is incomplete ({got} of '
                                f'{self.reference.n_samples} samples); it is not learned from')
        ref = self.reference
        e = self._y - ref.q
        e[:, :3] = (e[:, :3] + np.pi) % (2.0 * np.pi) - np.pi
        record = AdaptiveTrialRecord(
            iteration=self.iteration, e=e, de=self._dy - ref.dq, s=self._s, Q=self._Q,
            effort=self._effort, theta_start=self._theta_start, theta_end=self.theta_hat.copy(),
            V=self._V, base_velocity=self._vb, base_acceleration=self._ab, gains=self.gains)
        self._next_k = None
        return record

    def learn(self, record, update=True):
        """Carry the trial's final estimates into the memory (``update=False``: count only)."""
        if update and record.gains is not None and record.gains.adapt:
            self.theta = record.theta_end.copy()
        self.iteration = record.iteration + 1
        return self.theta

    def finish_trial(self, learn=True):
        """:meth:`close_trial` and :meth:`learn` in one step; returns the record."""
        record = self.close_trial()
        self.learn(record, update=learn)
        return record

    def abort_trial(self):
        """Discard the running trial; the memory's estimates and the iteration stay."""
        self._next_k = None
        self.theta_hat = self.theta.copy()

    def reset(self):
        """Forget what was learned: estimates back to nominal, iteration 1."""
        self.theta = self.theta_nominal.copy()
        self.theta_hat = self.theta.copy()
        self.iteration = 1
        self._next_k = None


class SpaceArmIlcController:
    """The Kuc-Nam-Lee learning law on the coordinates ``y``, attitude through the wheels.

    The law is :class:`~ilc_ros.core.joint_space.controller.JointLearningController` itself; this
    class only converts the measurement to ``(y, dy)`` and the attitude torques to wheel
    torques. Its records and memory are the Kuc law's (``H`` per sample and channel).

    Parameters
    ----------
    reference : Reference
        Desired ``y`` (n + 3 channels).
    model : SpaceArmControlModel
        For the coordinates and the wheel map only (no parameters are used).
    gains : JointGains
        n + 3 channels (:func:`default_ilc_gains`).
    H : ndarray, optional
        Learned feedforward (n_samples, n + 3) to start from.
    iteration : int
    """

    def __init__(self, reference, model, gains, H=None, iteration=1):
        if reference.n_joints != model.ny:
            raise IlcConfigError(f'reference has {reference.n_joints} channels; the model '
                                 f'controls {model.ny}')
        self.model = model
        self.law = JointLearningController(reference, gains, H=H, iteration=iteration)

    reference = property(lambda self: self.law.reference, doc='The desired trajectory.')
    in_trial = property(lambda self: self.law.in_trial, doc='Whether a trial is running.')
    next_sample = property(lambda self: self.law.next_sample, doc='Sample awaited next.')
    trial_ended = property(lambda self: self.law.trial_ended, doc='Last sample commanded.')
    trial_complete = property(lambda self: self.law.trial_complete, doc='All samples, no gap.')
    missing_samples = property(lambda self: self.law.missing_samples, doc='Skipped samples.')
    gains = property(lambda self: self.law.gains, doc='Gains of the running trial.')
    gains_pending = property(lambda self: self.law.gains_pending, doc='Gains wait.')
    H = property(lambda self: self.law.H, doc='Learned feedforward (N m).')

    @property
    def iteration(self):
        """Return the number of the next (or running) trial."""
        return self.law.iteration

    @iteration.setter
    def iteration(self, value):
        self.law.iteration = int(value)

    def set_gains(self, gains):
        """Schedule new gains for the next trial boundary."""
        self.law.set_gains(gains)

    def begin_trial(self):
        """Start a trial."""
        self.law.begin_trial()

    def command(self, k, q, dq, allow_gap=False, base_velocity=None):
        """Effort ``[arm (n), wheels (3)]`` (N m) for sample k (see JointLearningController).

        ``base_velocity`` is accepted for a uniform call and ignored.
        """
        if not self.law.in_trial:
            raise IlcValueError('no trial is running')
        _check_measurement(k, q, dq)
        y, dy, _, _ = self.model.coordinates(np.asarray(q, dtype=float),
                                             np.asarray(dq, dtype=float))
        T = self.law.command(k, y, dy, allow_gap=allow_gap)
        return np.concatenate((T[3:], self.model.wheel_torques(y, T[:3])))

    def close_trial(self):
        """End the completed trial; returns the Kuc law's ``TrialRecord``."""
        return self.law.close_trial()

    def learn(self, record, update=True):
        """Apply the Kuc update; returns H."""
        return self.law.learn(record, update=update)

    def finish_trial(self, learn=True):
        """:meth:`close_trial` and :meth:`learn`."""
        return self.law.finish_trial(learn=learn)

    def abort_trial(self):
        """Discard the running trial."""
        self.law.abort_trial()

    def reset(self):
        """Forget what was learned."""
        self.law.reset()
