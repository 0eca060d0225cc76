"""Learning visual servoing of Jiang and Unbehauen (2002): deadzone ILC with depth learning.

Per sample k of trial i, with image error ``s = p_d - p`` of the three feature points (6,):

* deadzone (2): ``s_D = s - eps(t) sat(s / eps(t))``, with the exponential width (21)
  ``eps(t) = eps0 exp(-K_d t)`` and feedback (19) ``u_f = K_d s``, or the quadratic width (16)
  ``eps(t) = eps0 (t - T)^2 / T^2`` (t <= T) and feedback (17)
  ``u_f = 2 eps0 (T - t) sgn(s_D) / T^2``;
* learning law (10) with kernel W: P-type ``u_l(i) = u_l(i-1) + F s_D(i)``, or the low-pass
  kernel (13) ``W(i) = a W(i-1) + (1 - a) s_D(i); u_l(i) = u_l(i-1) + F W(i)``; the error is the
  current trial's (13) or, as an option, the previous trial's (12);
* depth learning, Theorem 2 with the bounded scheme (27): per point j,
  ``1/Z_j = 1/Z_o - R_z . P_j / Z_o^2 - |delta|_max sgn(g_j)``, the estimate ``P_j`` of the
  point in the tool frame accumulating ``G d_j``, ``d_j = g_j R_z / Z_o^2``, inside the prior
  box; ``g_j = s_Dj . (V'_x - x_j V'_z, V'_y - y_j V'_z)``;
* control (26): ``T = Theta^{-1} J^{-1} (u_l + u_f)``, J from (24) with the estimated depths.

Decisions (the paper leaves them open; each is a parameter):
* coordinates: normalized (unit focal length) image coordinates in every equation, as (24) is
  written; ``eps0`` and ``|delta|_max`` in those units, Z_o in metres;
* "F = diag[10]" is the learning gain multiplying W in (13) (``gain``); the literal unit gain is
  ``gain = 1``;
* ``g_j`` needs the twist being applied, which the control of the same sample computes. The
  twist T'(k-1) held over [t_k-1, t_k) shows first in s_D(k), so g_j pairs s_D(k) with T'(k-1)
  and the points of J-hat(k-1), and the step goes to P-hat(k-1), the estimate T'(k-1) was
  computed with (``depth_pairing = 'aligned'``; ``'legacy'``: the step went to P-hat(k)).

Options beside the paper's law (issue 9; defaults keep the paper's law):
* ``feedforward = 'reference'``: u_l(t, 0) = dp_d/dt (forward difference of the taught
  trajectory) instead of 0. Inside the deadzone s_D = 0 and nothing is learned, so with
  u_l(t, 0) = 0 the error lags dp_d/dt / K_d there; when the deadzone closes that lag is
  learned as depth error and drives the estimates to the box edges.
* ``learning_shift = 1``: the stored W of (13) is built from s_D(k + 1), the first error the
  input held over [t_k, t_k+1) produces (the one-sample lead; see :func:`iteration_contraction`
  and :func:`time_axis_positive_real`).
* ``delta_smooth`` > 0: a boundary layer on sgn(g_j) in the robust term, which otherwise
  switches on rounding noise once g_j -> 0.
* ``det_rel_min``: the singularity monitor relative to |det J| with the prior depths at the
  measured points; ``initial_points``: P-hat(t, 0) other than the prior (Fig. 5).
"""

from dataclasses import dataclass, field

import numpy as np

from ilc_ros.core.errors import IlcConfigError, IlcValueError
from ilc_ros.core.ilc.filters import shift_rows, ZeroPhaseLowpass
from ilc_ros.core.ilc.stability import positive_real

try:    # LAPACK's det and solve without np.linalg's checks around them: the same routines and
    # results, a few microseconds less per sample (J-hat is 6x6 float64, checked nonsingular)
    from numpy.linalg import _umath_linalg

    def _det(a):
        return _umath_linalg.det(a, signature='d->d')

    def _solve(a, b):
        return _umath_linalg.solve1(a, b, signature='dd->d')
except ImportError:       # pragma: no cover - another numpy layout: the public functions
    _det, _solve = np.linalg.det, np.linalg.solve


def kernel_check(kernel, a, learning_error='current'):
    """Positive-realness of ``F(z) = W(z) z / (z - 1)`` for a kernel; returns (ok, reason).

    ``p``: W = 1. ``lowpass``: W = (1 - a) z / (z - a) with the current error (13), or
    (1 - a) / (z - a) with the previous trial's (12).
    """
    if kernel == 'p':
        return positive_real([1.0, 0.0], [1.0, -1.0])
    if kernel != 'lowpass':
        return False, f'unknown kernel {kernel!r}; use p or lowpass'
    if not 0.0 < a < 1.0:
        return False, f'a must lie in (0, 1); got {a}'
    if learning_error == 'current':
        ok, why = positive_real([1 - a, 0.0, 0.0], np.polymul([1.0, -1.0], [1.0, -a]))
    else:
        ok, why = positive_real([1 - a, 0.0], np.polymul([1.0, -1.0], [1.0, -a]))
    return ok, (why if ok else f'F(z) = W(z) z/(z-1) is not positive real for a = {a}: {why}')


# The VisualIlcConfig fields that are controller parameters under the same name.
CONFIG_KEYS = ('coordinates', 'Kd', 'gain', 'kernel', 'a', 'learning_error', 'deadzone', 'eps0',
               'T_quadratic', 'delta_max', 'G', 'box', 'learn_depth', 'det_min', 'q_cutoff',
               'depth_leak', 'depth_update', 'depth_pairing', 'learning_shift', 'feedforward',
               'delta_smooth', 'det_rel_min')


def _loop_gain(cfg, m):
    """Feedback gain of one trial on the error once the deadzone has closed, and 1 - dt m c."""
    c = (cfg.gain * (1 - cfg.a) if cfg.kernel == 'lowpass' else cfg.gain) + cfg.Kd
    return c, 1.0 - cfg.dt * m * c


def iteration_contraction(cfg, shift=0, m=1.0, omega=None):
    """Per-trial spectral radius of the learned term, per frequency along the trial.

    Sampled-data model once the deadzone has closed (s_D = s), with ``J J-hat^-1 = m I``
    frozen (m may be complex: an eigenvalue of J J-hat^-1) and the exponential deadzone:
    ``s(k+1) = s(k) + dt (r(k) - m (v(k) + c s(k)))``, where v is the stored part of u_l
    applied in the trial and ``c = F (1 - a) + K_d`` the current-trial gain of (13) plus (19).
    The stored part is updated by (13) from ``s_D(k + shift)``; ``shift = 0`` is the paper's
    (13) stored as is, ``shift = 1`` is ``learning_shift = 1``. Returns rho(omega) (< 1: that
    frequency converges monotonically from trial to trial, > 1: it grows).
    """
    omega = np.linspace(0.0, np.pi, 512) if omega is None else np.asarray(omega, float)
    z = np.exp(1j * omega)
    c, b = _loop_gain(cfg, m)
    h = z ** shift * m * cfg.dt / (z - b)          # stored input -> s(k + shift)
    F = cfg.gain
    a = cfg.a if cfg.kernel == 'lowpass' else 0.0
    out = np.empty(omega.shape)
    for i, hi in enumerate(h):
        A = np.array([[1 - F * (1 - a) * hi, F * a * (1 - (1 - a) * F * hi)],
                      [-(1 - a) * hi, a * (1 - (1 - a) * F * hi)]])
        out[i] = np.max(np.abs(np.linalg.eigvals(A)))
    return out


def time_axis_positive_real(cfg, shift=0):
    """Whether ``H(z) = z^shift dt / (z - 1 + dt c)`` (stored input -> error) is positive real.

    The discrete counterpart of the passivity ``s_D^T ds/dt`` that the paper's continuous proof
    uses pointwise in t: with the one-sample lead (shift 1) the map from the stored input held
    over [t_k, t_k+1) to the error at t_k+1 is positive real; at the same sample it is not.
    Returns ``(ok, reason)`` of :func:`positive_real`.
    """
    _, b = _loop_gain(cfg, 1.0)
    num = [cfg.dt, 0.0] if shift == 1 else [cfg.dt]
    if shift not in (0, 1):
        raise IlcConfigError(f'shift must be 0 or 1; got {shift}')
    return positive_real(num, [1.0, -b])


@dataclass(frozen=True)
class VisualIlcConfig:
    """Settings; defaults are the paper's section IV (see the module docstring for units)."""

    dt: float = 0.02                      # servo period (s)
    Kd: float = 10.0                      # feedback gain K_d (1/s), all six components
    gain: float = 10.0                    # learning gain F
    kernel: str = 'lowpass'               # lowpass (13) or p
    a: float = 0.2                        # low-pass coefficient, 0 < a < 1/3
    learning_error: str = 'current'       # current (13) or previous (12)
    deadzone: str = 'exponential'         # exponential (19)-(21) or quadratic (16)-(17)
    eps0: float = 0.12                    # initial deadzone width (normalized units)
    T_quadratic: float = 1.0              # run-up time of the quadratic deadzone (s)
    delta_max: float = 0.001              # |delta|_max
    G: float = 50.0                       # depth-learning gain G_jm
    prior: tuple = ((0.1, 0.1, 0.0), (0.1, 0.0, 0.1), (0.0, 0.1, 0.1))   # (28), m
    box: float = 0.05                     # Delta (m)
    learn_depth: bool = True
    learning: bool = True
    coordinates: str = 'normalized'       # normalized (unit focal length) or pixel
    focal: tuple = (1600.0, 1600.0)       # fx, fy (px), used by coordinates = pixel
    det_min: float = 1e-9                 # |det J| below this stops the trial
    learning_shift: int = 0               # remedy: store W from s_D(k + shift) (0: the paper)
    q_cutoff: float = 0.0                 # remedy: zero-phase low-pass of u_l, Hz (0: off)
    depth_leak: float = 0.0               # remedy: pull P-hat back to the prior, per trial
    depth_update: str = 'previous'        # trial i uses P-hat(t, i-1) ('current': P-hat(t, i))
    delta_smooth: float = 0.0             # boundary layer of sgn(g_j) in the robust term (0: sgn)
    feedforward: str = 'none'             # 'reference': u_l(t, 0) = dp_d/dt (forward difference)
    initial_points: tuple = ()            # P-hat(t, 0) (3x3, m); () = the prior (28)
    det_rel_min: float = 1e-3             # stop when |det J-hat| <= this x |det J(prior depths)|
    depth_pairing: str = 'aligned'        # step of s_D(k), T'(k-1) to P-hat(k-1); legacy: P-hat(k)

    @classmethod
    def from_params(cls, values, dt=0.02, focal=(1600.0, 1600.0)):
        """Build and validate the config from the controller's parameter values.

        ``values`` holds the names of the parameter table
        (:data:`ilc_ros.systems.jiang2002.params.CONTROLLER_PARAMS`).
        """
        kw = {k: values[k] for k in CONFIG_KEYS}
        kw['focal'] = tuple(float(f) for f in focal)
        kw['learning'] = values['learning_enabled']
        kw['prior'] = tuple(tuple(r) for r in np.reshape(values['prior'], (3, 3)).tolist())
        if values.get('random_prior'):
            box = np.asarray(kw['prior'], dtype=float)
            rng = np.random.default_rng([int(values['prior_seed']), 0x9E3779B9])
            kw['initial_points'] = tuple(map(tuple, (box + rng.uniform(
                -values['box'], values['box'], box.shape)).tolist()))
        return cls(dt=dt, **kw).validate()

    def validate(self):
        """Raise :class:`IlcConfigError` naming the first invalid setting.

        Each setting's range is the parameter table's (one place for every range:
        :data:`ilc_ros.systems.jiang2002.params.CONTROLLER_PARAMS`, and the plant's ``dt``);
        here only what ties settings together is checked on top.
        """
        from ilc_ros.core.params import check_value
        from ilc_ros.systems.jiang2002.params import CONTROLLER_PARAMS, PLANT_PARAMS
        table = {s.name: s for s in CONTROLLER_PARAMS}
        checks = [(table[k], getattr(self, k)) for k in CONFIG_KEYS]
        checks += [(table['learning_enabled'], self.learning),
                   (table['prior'], list(np.asarray(self.prior, dtype=float).reshape(-1))),
                   (next(s for s in PLANT_PARAMS if s.name == 'dt'), self.dt)]
        for spec, value in checks:
            reason = check_value(spec, value)
            if reason:
                raise IlcConfigError(reason)
        if self.coordinates == 'pixel' and not (self.focal[0] > 0 and self.focal[1] > 0):
            raise IlcConfigError(f'focal lengths must be > 0 px; got {self.focal}')
        ok, why = kernel_check(self.kernel, self.a, self.learning_error)
        if not ok:
            raise IlcConfigError(f'kernel: {why}')
        if len(self.initial_points):
            ip = np.asarray(self.initial_points, dtype=float)
            if ip.shape != (3, 3) or not np.all(np.isfinite(ip)):
                raise IlcConfigError(f'initial_points must be 3x3 finite values; got '
                                     f'{self.initial_points}')
            if np.any(np.abs(ip - np.asarray(self.prior, dtype=float)) > self.box + 1e-12):
                raise IlcConfigError('initial_points must lie inside the prior box')
        if self.depth_pairing == 'aligned' and self.depth_update != 'previous':
            raise IlcConfigError('depth_update current needs depth_pairing legacy (the aligned '
                                 'step lands on the previous sample, already commanded)')
        if self.q_cutoff >= 0.5 / self.dt:
            raise IlcConfigError(f'q_cutoff must be below the Nyquist frequency '
                                 f'{0.5 / self.dt} Hz (0 = off); got {self.q_cutoff}')
        return self


@dataclass
class VisualTrialRecord:
    """One trial: per-sample arrays (n_samples, ...)."""

    iteration: int
    s: np.ndarray            # image error (n, 6), normalized
    s_delta: np.ndarray      # deadzone error (n, 6)
    twist: np.ndarray        # commanded twist T (n, 6)
    det_J: np.ndarray        # |det J-hat| (n,)
    depth_est: np.ndarray    # estimated depths (n, 3)
    completed: bool = True
    stop_reason: str = ''
    extra: dict = field(default_factory=dict)


class SingularJacobian(IlcValueError):
    """|det J-hat| fell below the threshold (``values``: the numbers, e.g. ``det``)."""

    def __init__(self, message, **values):
        super().__init__(message)
        self.values = values


class VisualLearningController:
    """Sample-by-sample controller of Jiang and Unbehauen with per-iteration memory.

    Parameters
    ----------
    p_d : ndarray, shape (n_samples, 6)
        Desired normalized image coordinates of P1, P2, P3 at each servo sample.
    config : VisualIlcConfig
    """

    reference: object        # the Reference it learns
    iteration: int           # number of the next (or running) trial, 1-based
    missing_samples: int     # samples skipped in the running trial

    def __init__(self, p_d, config, reference=None):
        self.cfg = config.validate()
        self.reference = reference      # the pixel-space Reference (identifies the experiment)
        self.p_d = np.array(p_d, dtype=float)
        n = self.p_d.shape[0]
        self.n_samples = n
        self.u_l = np.zeros((n, 6))          # learned term u_l(t, i-1)
        self.W = np.zeros((n, 6))            # filter state W(t, i-1)
        self.s_prev = np.zeros((n, 6))       # s_D(t, i-1) (for the 'previous' option)
        box = np.asarray(config.prior, dtype=float)
        self.prior = box
        self.P_init = (np.asarray(config.initial_points, dtype=float)
                       if len(config.initial_points) else box)
        self.P_hat = np.repeat(self.P_init[None], n, axis=0)    # (n, 3, 3) estimates per sample
        self.iteration = 1
        self._k = None
        self.missing_samples = 0
        self._f6 = (np.tile(np.asarray(config.focal, dtype=float), 3)
                    if config.coordinates == 'pixel' else np.ones(6))
        t = np.arange(n) * config.dt
        if config.deadzone == 'exponential':
            self.eps = config.eps0 * np.exp(-config.Kd * t)
        else:
            T = config.T_quadratic
            self.eps = np.where(t <= T, config.eps0 * (t - T) ** 2 / T ** 2, 0.0)
        self.t = t
        ff = np.zeros((n, 6))
        if config.feedforward == 'reference' and n > 1:
            ff[:-1] = np.diff(self.p_d, axis=0) / config.dt
            ff[-1] = ff[-2]
        self.u_ff = self._f6 * ff
        # Per-run constants of the per-sample path.
        self._pixel = config.coordinates == 'pixel'
        self._hi, self._lo = box + config.box, box - config.box     # the prior box (27)
        self._vxy = np.empty(6)
        self._J = np.zeros((6, 6))          # J-hat, rebuilt in place each sample
        self._J0 = np.zeros((6, 6))         # J with the prior's depths (det_rel_min)
        self._theta_inv = np.eye(6)         # Theta^{-1} of the sample's tool origin
        self._theta_inv[(0, 1, 2), (3, 4, 5)] = -0.0     # -skew(p)'s diagonal, as theta_inverse

    # ------------------------------------------------------------------ trial state
    @property
    def in_trial(self):
        """Whether a trial is running."""
        return self._k is not None

    @property
    def next_sample(self):
        """Return the sample the running trial expects next (None outside a trial)."""
        return self._k

    @property
    def trial_ended(self):
        """Whether the last sample has been commanded."""
        return self._k == self.n_samples

    def abort_trial(self):
        """Discard the running trial; nothing is learned."""
        self._k = None

    def reset(self):
        """Forget what was learned (u_l = 0, W = 0, initial estimates, iteration 1)."""
        n = self.n_samples
        self.u_l = np.zeros((n, 6))
        self.W = np.zeros((n, 6))
        self.s_prev = np.zeros((n, 6))
        self.P_hat = np.repeat(self.P_init[None], n, axis=0)
        self.iteration = 1
        self._k = None

    def _pairing(self, s_d, xy, Vp):
        """``g_j = s_Dj . (V'_x - x_j V'_z, V'_y - y_j V'_z)`` of Theorem 2, (3,)."""
        # Elementwise on the (6,) rows x1, y1, x2, y2, x3, y3: the same operations, in the
        # same order, as component by component (bit-identical), with fewer calls.
        vxy = self._vxy                      # (V'_x, V'_y) for each point
        vxy[0::2] = Vp[0]
        vxy[1::2] = Vp[1]
        v = vxy - np.asarray(xy).reshape(6) * Vp[2]
        if self._pixel:
            v = self._f6 * v
        vv = v * v
        self._v_norm = np.sqrt(vv[0::2] + vv[1::2])
        sv = s_d * v
        return sv[0::2] + sv[1::2]

    def _robust_sign(self, g, v_norm):
        """``sgn(g_j)`` of the robust term of Theorem 2, or its boundary layer (delta_smooth).

        With ``delta_smooth`` = e > 0: ``sat(g_j / (e |v_j|))``, i.e. the full robust term
        once the error along v_j exceeds e, linear below (no switching on rounding noise).
        """
        e = self.cfg.delta_smooth
        if e <= 0:
            return np.sign(g)
        return np.clip(g / np.maximum(e * v_norm, 1e-300), -1.0, 1.0)

    def _bounded_step(self, P_hat, g, Rz, Z_o):
        """One step of the bounded scheme (27) on the estimates ``P_hat`` (3, 3); returns it."""
        # All three points at once (row j: point j), elementwise as point by point.
        d = g[:, None] * Rz / Z_o ** 2
        cand = P_hat + self.cfg.G * d
        cand = np.where((cand > self._hi) & (d > 0), self._hi, cand)
        return np.where((cand < self._lo) & (d < 0), self._lo, cand)

    def _jacobian(self, out, xy, Z):
        """J of (24) for the points ``xy`` (3, 2) at depths ``Z`` (3,), written into ``out``.

        The entries of :func:`~ilc_ros.core.models.camera.image_jacobian` (times the focal
        lengths in pixel coordinates), computed by the same operations.
        """
        x, y = xy[:, 0], xy[:, 1]
        out[0::2, 0] = out[1::2, 1] = 1.0 / Z
        out[0::2, 2] = -x / Z
        out[1::2, 2] = -y / Z
        out[0::2, 3] = -x * y
        out[1::2, 3] = -1.0 - y * y
        out[0::2, 4] = 1.0 + x * x
        out[1::2, 4] = x * y
        out[0::2, 5] = -y
        out[1::2, 5] = x
        return self._f6[:, None] * out if self._pixel else out

    def _theta_inverse(self, p):
        """Theta^{-1} of (23) at the tool origin ``p`` (3,): the values of theta_inverse."""
        th = self._theta_inv
        th[0, 4], th[0, 5] = p[2], -p[1]
        th[1, 3], th[1, 5] = -p[2], p[0]
        th[2, 3], th[2, 4] = p[1], -p[0]
        return th

    # ------------------------------------------------------------------ per sample
    def begin_trial(self):
        """Start a trial."""
        n = self.n_samples
        self._k = 0
        self.missing_samples = 0
        self._buf = {'s': np.zeros((n, 6)), 's_delta': np.zeros((n, 6)),
                     'twist': np.zeros((n, 6)), 'det_J': np.zeros(n),
                     'depth_est': np.zeros((n, 3)), 'u_l': self.u_l.copy(),
                     'W': self.W.copy(), 'P_hat': self.P_hat.copy(), 'g': np.zeros((n, 3)),
                     'twist_prime': np.zeros((n, 6)), 'xy': np.zeros((n, 6)),
                     'Z_o': np.zeros(n), 'u_f': np.zeros((n, 6)), 'det_rel': np.full(n, np.nan)}
        self._last_twist_prime = np.zeros(6)
        self._last = None        # (k, xy, Rz, Z_o, twist_prime) of the previous sample

    def deadzone(self, s, k):
        """``s_D`` of eq. (2) at sample k."""
        eps = self.eps[k]
        if eps <= 0:
            return s.copy()
        # sat = clip to [-1, 1] (np.minimum/np.maximum: the same values, a cheaper call)
        return s - eps * np.minimum(np.maximum(s / eps, -1.0), 1.0)

    def command(self, k, xy, R, p_origin, Z_true=None, allow_gap=False):
        """Twist T (6,) for sample k from the measured normalized points ``xy`` (3, 2).

        ``R``, ``p_origin``: the tool pose in the camera frame (the paper's measured
        ``F_c R_F_t`` and ``F_c P_F_t o``). ``Z_true`` (3,): use these depths instead of the
        estimates (the ideal-Jacobian baseline). Raises :class:`SingularJacobian` when |det J-hat|
        falls below ``det_min`` (the caller must stop commanding).
        """
        if k != self._k:
            if self._k is None:
                raise IlcValueError('no trial is running')
            if not (allow_gap and self._k < k < self.n_samples):
                raise IlcValueError(f'sample {k} out of order: expected {self._k}')
        cfg, b = self.cfg, self._buf
        xy = np.asarray(xy, dtype=float).reshape(3, 2)
        # Pixel coordinates scale the errors and the Jacobian rows by the focal lengths
        # (u = fx x + cx), so eps0 is then in pixels; the twist law is otherwise the same.
        f6 = self._f6
        s = self.p_d[k] - xy.reshape(6)
        if self._pixel:
            s = f6 * s
        s_d = self.deadzone(s, k)
        if cfg.deadzone == 'exponential':
            u_f = cfg.Kd * s
        else:
            T = cfg.T_quadratic
            u_f = (2 * cfg.eps0 * (T - self.t[k]) * np.sign(s_d) / T ** 2 if self.t[k] <= T
                   else np.zeros(6))
        # Learning term u_l(t, i) (current-trial error: eq. 13, causal in time).
        if cfg.learning:
            err = s_d if cfg.learning_error == 'current' else self.s_prev[k]
            if cfg.kernel == 'lowpass':
                W_k = cfg.a * self.W[k] + (1 - cfg.a) * err
            else:
                W_k = err
            u_l = self.u_l[k] + cfg.gain * W_k
        else:
            W_k, u_l = self.W[k], self.u_l[k]
        # Depth learning (Theorem 2, bounded scheme 27).
        Rz = np.asarray(R, dtype=float)[2]
        Z_o = float(p_origin[2])
        if not Z_o > 0:
            raise SingularJacobian(f'tool origin depth Z_o = {Z_o} m is not positive at t = '
                                   f'{self.t[k]:.2f} s (sample {k})')
        Vp = self._last_twist_prime
        g = self._pairing(s_d, xy, Vp)
        sgn_g = self._robust_sign(g, self._v_norm)
        P_hat = self.P_hat[k]          # (a view: _bounded_step returns a new array)
        P_use = P_hat
        aligned = cfg.depth_pairing == 'aligned'
        if cfg.learn_depth and cfg.learning:
            if aligned:
                # The twist T'(k-1), computed at sample k-1 with the estimate P-hat(k-1), shows
                # first in the error s_D(k): g_j pairs s_D(k) with T'(k-1) and the points x(k-1)
                # of J-hat(k-1), and the step goes to P-hat(k-1), the estimate that produced it.
                if self._last is not None and self._last[0] == k - 1:
                    _, xy1, Rz1, Zo1, Vp1 = self._last
                    g1 = self._pairing(s_d, xy1, Vp1)
                    b['P_hat'][k - 1] = self._bounded_step(self.P_hat[k - 1], g1, Rz1, Zo1)
                    b['g'][k - 1] = g1
            else:
                # legacy: the same error and twist, with x(k), stepping P-hat(k) (one late)
                P_hat = self._bounded_step(P_hat, g, Rz, Z_o)
            if cfg.depth_update == 'current':
                P_use = P_hat
            else:
                P_use = self.P_hat[k]      # this trial uses what earlier trials learned
        inv_Z = 1.0 / Z_o - (P_use @ Rz) / Z_o ** 2 - cfg.delta_max * sgn_g
        Z_hat = 1.0 / inv_Z if Z_true is None else np.asarray(Z_true, dtype=float)
        if Z_true is not None:
            inv_Z = 1.0 / Z_hat
        J = self._jacobian(self._J, xy, Z_hat)
        det = abs(_det(J))
        b['s'][k], b['s_delta'][k], b['det_J'][k], b['depth_est'][k] = s, s_d, det, Z_hat
        if (inv_Z <= 0).any():
            raise SingularJacobian(f'estimated depth not positive (1/Z = {inv_Z.tolist()}) at '
                                   f't = {self.t[k]:.2f} s (sample {k})')
        if not np.isfinite(det) or det <= cfg.det_min:
            raise SingularJacobian(f'|det J-hat| = {det:.3g} <= {cfg.det_min:.3g} at t = '
                                   f'{self.t[k]:.2f} s (sample {k})', det=float(det))
        if cfg.det_rel_min > 0:
            # The scale of the problem: |det J| with the prior's depths at the same points.
            inv_Z0 = 1.0 / Z_o - (self.prior @ Rz) / Z_o ** 2
            det0 = (abs(_det(self._jacobian(self._J0, xy, 1.0 / inv_Z0)))
                    if (inv_Z0 > 0).all() else np.inf)
            b['det_rel'][k] = det / det0
            if det <= cfg.det_rel_min * det0:
                raise SingularJacobian(f'|det J-hat| = {det:.3g} <= {cfg.det_rel_min:.3g} x '
                                       f'{det0:.3g} (|det J| at the prior) at t = '
                                       f'{self.t[k]:.2f} s (sample {k})', det=float(det),
                                       det_prior=float(det0))
        # |det J-hat| > det_min >= 0 here, so LAPACK finds no zero pivot; a non-finite answer
        # (overflow) is still a singular J-hat.
        twist_prime = _solve(J, self.u_ff[k] + u_l + u_f)
        if not np.isfinite(twist_prime).all():
            raise SingularJacobian(f'J-hat is singular at t = {self.t[k]:.2f} s (sample {k})')
        twist = self._theta_inverse(np.asarray(p_origin, dtype=float)) @ twist_prime
        b['u_l'][k], b['W'][k] = u_l, W_k
        if not aligned:
            b['P_hat'][k] = P_hat
            b['g'][k] = g
        b['twist'][k] = twist
        b['twist_prime'][k], b['xy'][k] = twist_prime, xy.reshape(6)
        b['Z_o'][k], b['u_f'][k] = Z_o, u_f
        self._last_twist_prime = twist_prime
        self._last = (k, xy.copy(), Rz.copy(), Z_o, twist_prime.copy())
        self.missing_samples += k - self._k
        self._k = k + 1
        return twist

    def close_trial(self):
        """End the completed trial and return its record; nothing is learned yet."""
        if not self.trial_ended or self.missing_samples:
            raise IlcValueError(f'trial {self.iteration} is incomplete; it is not learned from')
        b = self._buf
        rec = VisualTrialRecord(self.iteration, b['s'], b['s_delta'], b['twist'], b['det_J'],
                                b['depth_est'], completed=True)
        rec.extra.update(u_l=b['u_l'], W=b['W'], P_hat=b['P_hat'], g=b['g'],
                         twist_prime=b['twist_prime'], xy=b['xy'], Z_o=b['Z_o'], u_f=b['u_f'],
                         det_rel=b['det_rel'], u_ff=self.u_ff,
                         coordinates=self.cfg.coordinates)
        self._k = None
        return rec

    def learn(self, record):
        """Take over what a closed trial learned (with the remedy options applied)."""
        cfg = self.cfg
        if cfg.learning:
            u_l, W = record.extra['u_l'], record.extra['W']
            if cfg.learning_shift:
                # Remedy: the twist held over sample k shows in the error at k + shift.
                shifted = shift_rows(record.s_delta, cfg.learning_shift)
                W = (cfg.a * self.W + (1 - cfg.a) * shifted if cfg.kernel == 'lowpass'
                     else shifted)
                u_l = self.u_l + cfg.gain * W
            if cfg.q_cutoff > 0:
                u_l = ZeroPhaseLowpass(cfg.q_cutoff, cfg.dt, order=1, padtype=None,
                                       kind='exponential')(u_l)
            P_hat = record.extra['P_hat']
            if cfg.depth_leak > 0:
                P_hat = P_hat - cfg.depth_leak * (P_hat - self.prior[None])
            self.u_l, self.W, self.P_hat = u_l, W, P_hat
            self.s_prev = record.s_delta
        self.iteration = record.iteration + 1

    def end_trial(self, completed=True, reason=''):
        """Close the trial and learn from it if ``completed`` (all samples commanded)."""
        if completed and self.trial_ended and not self.missing_samples:
            rec = self.close_trial()
            self.learn(rec)
            return rec
        b = self._buf
        rec = VisualTrialRecord(self.iteration, b['s'], b['s_delta'], b['twist'], b['det_J'],
                                b['depth_est'], completed=False, stop_reason=reason)
        rec.extra.update(coordinates=self.cfg.coordinates, det_rel=b['det_rel'])
        self._k = None
        return rec
