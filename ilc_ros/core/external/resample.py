"""A robot's joint states, sampled onto a trial's time grid by their stamps.

A robot under ros2_control publishes ``joint_states`` at its own rate, stamped with its own clock
(sim or wall time), and they reach the controller late, sometimes not at all, twice, out of
order, or, when the robot's clock restarts, with a stamp far in the past. The learning needs the
state at the trial's grid points ``t_k = start_ns + k dt_ns`` (k = 0..N), and nothing else.

Rules (:class:`GridSampler`; times are integer nanoseconds on the robot's stamp clock):

- **Order.** A message is *used* when its stamp is newer than every message used before. One
  with the newest stamp again is a *duplicate*; one with an older stamp is *out of order*
  (counted; a duplicate if that stamp was already used) and is dropped: the grid points it
  could have served were already resolved from the messages around it. A stamp more than
  ``backwards_ns`` before the newest is a *backwards jump*: the robot's clock restarted, the
  trial is invalid (:attr:`GridSampler.reason`), nothing after it is used.
- **Interpolation.** Grid point k is resolved when the first used message with a stamp
  ``>= t_k`` arrives: with stamps ``s_a <= t_k <= s_b`` of the two used messages around it,
  ``q_k`` is the cubic Hermite interpolant of ``(q_a, dq_a)`` and ``(q_b, dq_b)`` (it uses the
  measured velocities as the end slopes) and ``dq_k`` the linear interpolant of ``dq_a`` and
  ``dq_b`` (``velocity='hermite'``: the Hermite cubic's derivative instead). A message stamped
  exactly ``t_k`` is taken as it is. Nothing is extrapolated.
- **Missing.** Grid point k is *missing* when ``s_b - s_a > max_gap_ns``, when no message is
  stamped at or before it (the first message came after it), or when the trial ends (``finish``)
  before any message stamped at or after it. A missing point's arrays hold NaN and it is
  returned with ``missing=True``: it is never filled in.
- **Late.** A resolved grid point is *late* when the message that resolved it arrived (``now_ns``
  given to :meth:`GridSampler.add`, on the same clock as the stamps) more than ``latency_ns``
  after ``t_k``. The interpolated values of a late point are exact (they use the stamps), so a
  late point is still learned from; the count tells what the command at that tick had to do
  without. Set ``latency_ns`` to the robot's period plus the transport allowance.
- **Learning.** :attr:`GridSampler.valid_for_learning` holds once every grid point is resolved
  and none is missing and the clock never jumped back.
- **Feedback.** :meth:`GridSampler.latest` is the freshest used message, or the newest one
  stamped at or before a given time: the extrapolation-free policy of a command at tick k, which
  uses the newest measurement not after ``t_k``.

Why Hermite in q and linear in dq: measured with this class on ``q = sin(2 pi f t)`` (rad),
exact velocities, stamps offset 0.37 ms from the grid (``test_external.py::
test_interpolation_error_table``), the largest error over 2 s:

=====  ==========  ====  ==========  ==========  ============  ============
f, Hz  robot rate  grid  q linear    q Hermite   dq linear     dq Hermite
=====  ==========  ====  ==========  ==========  ============  ============
1      250 Hz      5 ms  7.63e-05    9.69e-10    4.78e-04      7.55e-07
1      250 Hz      4 ms  7.63e-05    9.69e-10    4.79e-04      3.71e-07
1      250 Hz      1 ms  7.63e-05    9.69e-10    4.79e-04      7.56e-07
1      1 kHz       5 ms  4.60e-06    3.53e-12    2.89e-05      7.87e-09
1      1 kHz       4 ms  4.60e-06    3.53e-12    2.89e-05      7.87e-09
1      1 kHz       1 ms  4.60e-06    3.53e-12    2.89e-05      7.87e-09
5      250 Hz      5 ms  1.91e-03    6.06e-07    5.71e-02      4.69e-04
5      250 Hz      4 ms  1.91e-03    6.06e-07    5.98e-02      2.32e-04
5      250 Hz      1 ms  1.91e-03    6.06e-07    5.98e-02      4.72e-04
5      1 kHz       5 ms  1.15e-04    2.21e-09    3.61e-03      4.92e-06
5      1 kHz       4 ms  1.15e-04    2.21e-09    3.61e-03      4.92e-06
5      1 kHz       1 ms  1.15e-04    2.21e-09    3.61e-03      4.92e-06
=====  ==========  ====  ==========  ==========  ============  ============

(rad and rad/s; "q linear" is ``numpy.interp`` of the same messages). Each column is within
its classical bound (cubic Hermite ``h^4/384 max|q''''|``, linear ``h^2/8 max|f''|``, h the
robot period), which the test asserts. The Hermite q is three to five orders better at no
risk: its weights on the measured positions are a partition of unity in [0, 1] and the
velocities enter scaled by the interval, so it passes measurement noise unamplified (rms
7.6e-06 rad for 1e-05 rad of position noise). Its derivative divides position differences by
the interval: with 1e-05 rad of position noise and 1e-03 rad/s of velocity noise at 1 kHz its
rms dq error is 2e-02 rad/s against 7e-04 for the linear dq, which never amplifies noise; hence
linear dq by default (``test_noise_is_not_amplified_by_hermite_positions``).
"""

from collections import deque
from typing import NamedTuple

import numpy as np

from ilc_ros.core.errors import IlcConfigError, IlcValueError

VELOCITY_METHODS = ('linear', 'hermite')
# Counts :meth:`GridSampler.counts` reports (integers), then the timing figures (ns, floats).
COUNT_NAMES = ('n_samples', 'resolved', 'missing', 'late', 'received', 'used', 'duplicates',
               'out_of_order', 'backwards_jumps', 'ignored')
TIMING_NAMES = ('period_p50_ns', 'period_p99_ns', 'period_max_ns', 'delay_p50_ns',
                'delay_p99_ns', 'delay_max_ns')


class GridPoint(NamedTuple):
    """A grid point the sampler has just resolved (in grid order)."""

    k: int                      # grid index, t_k = start_ns + k dt_ns
    q: object                   # ndarray (n,) rad, or None when missing
    dq: object                  # ndarray (n,) rad/s, or None when missing
    missing: bool


class Measurement(NamedTuple):
    """One used joint-state message."""

    stamp_ns: int
    q: np.ndarray
    dq: np.ndarray


def _int_ns(name, value):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        if isinstance(value, (float, np.floating)) and np.isfinite(value) and value == int(value):
            return int(value)
        raise IlcValueError(f'{name} must be an integer number of nanoseconds; got {value!r}')
    return int(value)


class GridSampler:
    """Resample one trial's joint states onto ``t_k = start_ns + k dt_ns``, k = 0..n_samples-1.

    Parameters
    ----------
    start_ns : int
        Stamp of grid point 0 (ns, robot clock).
    dt_ns : int
        Grid period (ns), > 0.
    n_samples : int
        Grid points (N + 1), >= 1.
    n_joints : int
        Joints per message, >= 1.
    max_gap_ns : int
        Widest pair of stamps a grid point may be interpolated across (ns); wider is missing.
        Default 20 ms (five periods of a 250 Hz robot).
    latency_ns : int or None
        A point resolved more than this after it was due is late (ns). Default ``max_gap_ns``.
    backwards_ns : int
        A stamp more than this before the newest is a clock restart (ns). Default 50 ms.
    velocity : str
        ``'linear'`` (default) or ``'hermite'``: how ``dq_k`` is interpolated (module docstring).
    joint_names : sequence of str or None
        Names used in error messages (default ``joint1..``).
    history : int
        Used messages kept for :meth:`latest` (>= 2).
    """

    def __init__(self, start_ns, dt_ns, n_samples, n_joints, max_gap_ns=20_000_000,
                 latency_ns=None, backwards_ns=50_000_000, velocity='linear', joint_names=None,
                 history=64):
        try:
            self.start_ns = _int_ns('start_ns', start_ns)
            self.dt_ns = _int_ns('dt_ns', dt_ns)
            self.max_gap_ns = _int_ns('max_gap_ns', max_gap_ns)
            self.latency_ns = self.max_gap_ns if latency_ns is None else _int_ns('latency_ns',
                                                                                 latency_ns)
            self.backwards_ns = _int_ns('backwards_ns', backwards_ns)
        except IlcValueError as exc:
            raise IlcConfigError(f'GridSampler: {exc}') from None
        for name in ('dt_ns', 'max_gap_ns', 'backwards_ns'):
            if getattr(self, name) <= 0:
                raise IlcConfigError(f'GridSampler: {name} must be > 0; got {getattr(self, name)}')
        if self.latency_ns < 0:
            raise IlcConfigError(f'GridSampler: latency_ns must be >= 0; got {self.latency_ns}')
        for name, value, low in (('n_samples', n_samples, 1), ('n_joints', n_joints, 1),
                                 ('history', history, 2)):
            if isinstance(value, bool) or int(value) != value or value < low:
                raise IlcConfigError(f'GridSampler: {name} must be an integer >= {low}; '
                                     f'got {value!r}')
        if velocity not in VELOCITY_METHODS:
            raise IlcConfigError(f'GridSampler: velocity must be one of {VELOCITY_METHODS}; '
                                 f'got {velocity!r}')
        self.n_samples, self.n_joints = int(n_samples), int(n_joints)
        self.velocity = velocity
        names = tuple(joint_names) if joint_names is not None else tuple(
            f'joint{j + 1}' for j in range(self.n_joints))
        if len(names) != self.n_joints:
            raise IlcConfigError(f'GridSampler: {len(names)} joint names for {self.n_joints} '
                                 f'joints')
        self.joint_names = names
        shape = (self.n_samples, self.n_joints)
        self.q = np.full(shape, np.nan)                 # rad, NaN where missing / unresolved
        self.dq = np.full(shape, np.nan)                # rad/s
        self.missing = np.zeros(self.n_samples, dtype=bool)
        self.late = np.zeros(self.n_samples, dtype=bool)
        self.gap_ns = np.full(self.n_samples, -1, dtype=np.int64)   # bracket width, 0: exact
        self.next_k = 0                                  # first unresolved grid point
        self.reason = None                               # why the trial is invalid
        self.finished = False
        self._recent = deque(maxlen=int(history))
        self._stamps = deque(maxlen=int(history))        # for duplicate detection
        self._periods, self._delays = [], []
        self._n = dict.fromkeys(('received', 'used', 'duplicates', 'out_of_order',
                                 'backwards_jumps', 'ignored'), 0)

    # ------------------------------------------------------------------ grid
    @property
    def end_ns(self):
        """Stamp of the last grid point (ns)."""
        return self.start_ns + (self.n_samples - 1) * self.dt_ns

    def t_ns(self, k):
        """Stamp of grid point ``k`` (ns)."""
        return self.start_ns + int(k) * self.dt_ns

    @property
    def complete(self):
        """Whether every grid point is resolved (interpolated or missing)."""
        return self.next_k >= self.n_samples

    @property
    def valid_for_learning(self):
        """Every grid point resolved, none missing, and no backwards jump of the clock."""
        return self.complete and not self.missing.any() and self.reason is None

    # ------------------------------------------------------------------ input
    def _check(self, stamp_ns, q, dq, now_ns):
        stamp_ns = _int_ns('joint_states stamp', stamp_ns)
        if now_ns is not None:
            now_ns = _int_ns('now_ns', now_ns)
        out = []
        for label, value in (('position', q), ('velocity', dq)):
            try:
                arr = np.array(value, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise IlcValueError(f'joint_states {label} is not numeric: {value!r}') from None
            if arr.shape != (self.n_joints,):
                raise IlcValueError(f'joint_states {label} has {arr.size} values, expected '
                                    f'{self.n_joints}')
            bad = np.nonzero(~np.isfinite(arr))[0]
            if bad.size:
                j = int(bad[0])
                raise IlcValueError(f'joint_states {label} of {self.joint_names[j]} is {arr[j]}')
            out.append(arr)
        return stamp_ns, out[0], out[1], now_ns

    def add(self, stamp_ns, q, dq, now_ns=None):
        """Take one message; return the grid points it resolves, in order (list of GridPoint).

        Parameters
        ----------
        stamp_ns : int
            The message's stamp (ns, robot clock).
        q, dq : array_like, shape (n_joints,)
            Positions (rad) and velocities (rad/s), in the sampler's joint order.
        now_ns : int or None
            Arrival time on the stamp clock (ns), for the ``late`` count and the delay figures.

        Raises
        ------
        IlcValueError
            Non-integer stamp, wrong length or a non-finite value (naming the joint); the
            sampler is left as it was.
        """
        stamp_ns, q, dq, now_ns = self._check(stamp_ns, q, dq, now_ns)
        self._n['received'] += 1
        if self.reason is not None or self.finished:
            self._n['ignored'] += 1
            return []
        newest = self._recent[-1] if self._recent else None
        if newest is not None and stamp_ns <= newest.stamp_ns:
            back = newest.stamp_ns - stamp_ns
            if back > self.backwards_ns:
                self._n['backwards_jumps'] += 1
                self.reason = (f'joint_states stamp jumped back {back * 1e-9:.6g} s (from '
                               f'{newest.stamp_ns * 1e-9:.9f} to {stamp_ns * 1e-9:.9f}): the '
                               f"robot's clock restarted; trial invalid at grid point "
                               f'{self.next_k}')
            elif back == 0 or stamp_ns in self._stamps:
                self._n['duplicates'] += 1
            else:
                self._n['out_of_order'] += 1
            return []
        if newest is not None:
            self._periods.append(stamp_ns - newest.stamp_ns)
        if now_ns is not None:
            self._delays.append(now_ns - stamp_ns)
        self._n['used'] += 1
        cur = Measurement(stamp_ns, q, dq)
        self._recent.append(cur)
        self._stamps.append(stamp_ns)
        return self._resolve(newest, cur, now_ns)

    def _resolve(self, prev, cur, now_ns):
        out = []
        while self.next_k < self.n_samples:
            k = self.next_k
            t = self.t_ns(k)
            if t > cur.stamp_ns:
                break
            if t == cur.stamp_ns:
                self._store(k, cur.q, cur.dq, 0)
                out.append(GridPoint(k, self.q[k].copy(), self.dq[k].copy(), False))
            elif prev is None or cur.stamp_ns - prev.stamp_ns > self.max_gap_ns:
                # (every grid point at or before prev's stamp was resolved when prev came)
                self._flag_missing(k, -1 if prev is None else cur.stamp_ns - prev.stamp_ns)
                out.append(GridPoint(k, None, None, True))
            else:
                q, dq = self._interpolate(prev, cur, t)
                self._store(k, q, dq, cur.stamp_ns - prev.stamp_ns)
                out.append(GridPoint(k, q.copy(), dq.copy(), False))
            if not self.missing[k] and now_ns is not None and now_ns - t > self.latency_ns:
                self.late[k] = True
            self.next_k = k + 1
        return out

    def _store(self, k, q, dq, gap):
        self.q[k], self.dq[k], self.gap_ns[k] = q, dq, gap

    def _flag_missing(self, k, gap):
        self.missing[k] = True
        self.gap_ns[k] = gap

    def _interpolate(self, a, b, t):
        span = b.stamp_ns - a.stamp_ns
        u = (t - a.stamp_ns) / span
        h = span * 1e-9                                     # s
        u2, u3 = u * u, u * u * u
        q = ((2.0 * u3 - 3.0 * u2 + 1.0) * a.q + (u3 - 2.0 * u2 + u) * h * a.dq
             + (-2.0 * u3 + 3.0 * u2) * b.q + (u3 - u2) * h * b.dq)
        if self.velocity == 'linear':
            dq = a.dq + u * (b.dq - a.dq)
        else:
            dq = ((6.0 * u2 - 6.0 * u) / h * (a.q - b.q) + (3.0 * u2 - 4.0 * u + 1.0) * a.dq
                  + (3.0 * u2 - 2.0 * u) * b.dq)
        return q, dq

    def finish(self):
        """End the trial: every unresolved grid point is missing. Returns :meth:`counts`."""
        while self.next_k < self.n_samples:
            self._flag_missing(self.next_k, -1)
            self.next_k += 1
        self.finished = True
        return self.counts()

    # ------------------------------------------------------------------ output
    def latest(self, at_ns=None):
        """Return the newest used message, or the newest stamped at or before ``at_ns``; or None.

        Only the last ``history`` used messages are kept: an ``at_ns`` older than all of them
        gives None, as it does before the first message.
        """
        if at_ns is None:
            return self._recent[-1] if self._recent else None
        at_ns = _int_ns('at_ns', at_ns)
        for m in reversed(self._recent):
            if m.stamp_ns <= at_ns:
                return m
        return None

    def counts(self):
        """Return the counts and timing figures so far (dict).

        ``n_samples``, ``resolved``, ``missing``, ``late`` (grid points), ``received``, ``used``,
        ``duplicates``, ``out_of_order``, ``backwards_jumps`` and ``ignored`` (messages after a
        backwards jump or after :meth:`finish`) are integers; ``period_*_ns`` (the intervals
        between used stamps) and ``delay_*_ns`` (arrival minus stamp, when ``now_ns`` was given)
        are the 50th and 99th percentiles and the maximum, NaN when there is nothing to measure.
        """
        out = {
            'n_samples': self.n_samples, 'resolved': int(self.next_k),
            'missing': int(self.missing.sum()), 'late': int(self.late.sum()),
        }
        out.update(self._n)
        for prefix, values in (('period', self._periods), ('delay', self._delays)):
            if values:
                arr = np.asarray(values, dtype=float)
                p50, p99 = np.percentile(arr, [50.0, 99.0])
                out.update({f'{prefix}_p50_ns': float(p50), f'{prefix}_p99_ns': float(p99),
                            f'{prefix}_max_ns': float(arr.max())})
            else:
                out.update({f'{prefix}_{s}_ns': float('nan') for s in ('p50', 'p99', 'max')})
        return out


class JointOrder:
    """Pick a controller's joints out of ``joint_states`` (any order, extra joints ignored).

    Parameters
    ----------
    joints : sequence of str
        The controlled joints, in the controller's order.
    """

    def __init__(self, joints):
        self.joints = tuple(str(j) for j in joints)
        if not self.joints:
            raise IlcConfigError('JointOrder: no joints')
        if len(set(self.joints)) != len(self.joints):
            raise IlcConfigError(f'JointOrder: joints repeat: {list(self.joints)}')
        self._cache = {}

    def index(self, names):
        """Return the controlled joints' indices in a message's ``name`` list (cached)."""
        names = tuple(names)
        idx = self._cache.get(names)
        if idx is None:
            if len(set(names)) != len(names):
                raise IlcValueError(f'joint_states names repeat: {list(names)}')
            lookup = {name: i for i, name in enumerate(names)}
            absent = [j for j in self.joints if j not in lookup]
            if absent:
                raise IlcValueError(f'joint_states lacks {", ".join(absent)} (it has: '
                                    f'{", ".join(names) or "no joints"})')
            idx = np.array([lookup[j] for j in self.joints], dtype=int)
            if len(self._cache) > 16:
                self._cache.clear()
            self._cache[names] = idx
        return idx

    def pick(self, names, position, velocity):
        """Return ``(q, dq)`` of the controlled joints, float arrays in the controller's order.

        Raises IlcValueError when a joint is absent, ``position`` or ``velocity`` does not have
        one value per name (an empty velocity included), or a controlled joint's value is not
        finite (NaN in an ignored joint is ignored).
        """
        names = tuple(names)
        idx = self.index(names)
        out = []
        for label, values in (('position', position), ('velocity', velocity)):
            arr = np.asarray(values, dtype=float).reshape(-1)
            if arr.size != len(names):
                raise IlcValueError(f'joint_states has {len(names)} names but {arr.size} '
                                    f'{label} values')
            picked = arr[idx]
            bad = np.nonzero(~np.isfinite(picked))[0]
            if bad.size:
                j = int(bad[0])
                raise IlcValueError(f'joint_states {label} of {self.joints[j]} is {picked[j]}')
            out.append(picked)
        return out[0], out[1]
