"""Learning the reference of a position-controlled robot (joint_trajectory_controller).

An industrial arm takes positions; its own servo loop tracks them with a lag. The learning
controller cannot touch the torque, so it learns what to *ask for*: trial i commands the
positions ``r_i(k)`` and velocities ``v_i(k)`` on the trial grid ``t_k = k dt`` (k = 0..N, s)
and measures ``q_i(k)``; with the error ``e_i = q_d - q_i`` (rad) the update is

    r_{i+1}(k) = q_d(k) + Q[ delta_i + L e_i(k + shift) ](k),    delta_i = r_i - q_d,

i.e. ``r_{i+1} = r_i + L e_i(k + shift)`` when there is no Q-filter (``q_filter=None``), the
form used on industrial robots. ``L`` is a per-joint gain in (0, 1] (1: the whole error at
once; smaller: slower and more robust to noise and to a servo that is not unity-gain), ``shift``
samples of lead make up for the servo's lag (the error at k + shift updates the command at k;
past the end the last error is used, as :func:`ilc_ros.core.ilc.filters.shift_rows` does) and
``Q`` is a zero-phase low-pass (:class:`ilc_ros.core.ilc.filters.ZeroPhaseLowpass`, run
forward and backward over the whole trial) applied to the learned *offset* ``delta``, never to
the desired trajectory itself, so a filter cannot distort ``q_d``.

Commanded velocities (rad/s), ``velocity=``:

- ``'derivative'`` (default): ``v_i = dq_d + d(delta_i)/dt`` (``numpy.gradient``: central
  differences, one-sided at the ends), consistent with the positions, so the controller's cubic
  spline through (r, v) reproduces r between the points. The difference divides measurement
  noise by ``dt`` (1e-5 rad of noise at 1 kHz: ~1e-2 rad/s in the commanded velocity, times
  ``L``); a Q-filter removes it;
- ``'learned'``: ``v_{i+1} = dq_d + Q[nu_i + L de_i(k + shift)]`` with ``de_i = dq_d -
  dq_i`` (needs the measured velocities).

With ``rest_at_end`` (default) the last commanded velocity is exactly 0: jazzy's
joint_trajectory_controller refuses a trajectory whose last point moves, unless its
``allow_nonzero_velocity_at_trajectory_end`` is set; the reference must then itself end at rest.

A measured trial with a NaN (a grid point the sampler flagged missing) is refused, never learned
from. Memory (:meth:`ReferenceIlc.memory_arrays`) holds the reference, the offsets of every
iteration and the per-trial rms errors, for :mod:`ilc_ros.core.arrayfile`.
"""

import numpy as np

from ilc_ros.core.errors import IlcConfigError, IlcValueError, MemoryFileError
from ilc_ros.core.ilc.filters import shift_rows

VELOCITY_RULES = ('derivative', 'learned')
MEMORY_VERSION = 1


class ReferenceIlc:
    """Reference learning for a position-controlled robot (see the module docstring).

    Parameters
    ----------
    reference : ilc_ros.core.trajectory.Reference
        The desired trajectory (``dt`` s, ``q`` rad, ``dq`` rad/s; (N + 1, n)).
    gain : float or array_like, shape (n,)
        Learning gain per joint, in (0, 1].
    shift : int
        Samples of lead, 0 <= shift < N + 1.
    q_filter : callable or None
        Zero-phase filter along axis 0 (e.g. ``ZeroPhaseLowpass(cutoff, reference.dt)``).
    velocity : str
        ``'derivative'`` or ``'learned'``.
    rest_at_end : bool
        Command zero velocity at the last sample (the reference must end at rest).
    joint_names : sequence of str or None
        For messages.
    """

    def __init__(self, reference, gain, shift=1, q_filter=None, velocity='derivative',
                 rest_at_end=True, joint_names=None):
        for attr in ('dt', 'q', 'dq'):
            if not hasattr(reference, attr):
                raise IlcConfigError(f'reference ILC: the reference has no {attr}')
        self.dt = float(reference.dt)
        self.q_d = np.array(reference.q, dtype=float)
        self.dq_d = np.array(reference.dq, dtype=float)
        if self.q_d.ndim != 2 or self.q_d.shape != self.dq_d.shape or self.q_d.shape[0] < 2:
            raise IlcConfigError(f'reference ILC: reference q and dq must share a shape '
                                 f'(n_samples >= 2, n_joints); got {self.q_d.shape}, '
                                 f'{self.dq_d.shape}')
        if not (np.all(np.isfinite(self.q_d)) and np.all(np.isfinite(self.dq_d))):
            raise IlcConfigError('reference ILC: the reference contains NaN or Inf')
        self.n_samples, self.n = self.q_d.shape
        names = tuple(joint_names) if joint_names is not None else tuple(
            f'joint{j + 1}' for j in range(self.n))
        if len(names) != self.n:
            raise IlcConfigError(f'reference ILC: {len(names)} joint names for {self.n} joints')
        self.joint_names = names
        self.gain = self._gain(gain)
        if isinstance(shift, bool) or int(shift) != shift or not 0 <= shift < self.n_samples:
            raise IlcConfigError(f'reference ILC: shift must be an integer in [0, '
                                 f'{self.n_samples - 1}]; got {shift!r}')
        self.shift = int(shift)
        if q_filter is not None:
            if not callable(q_filter):
                raise IlcConfigError('reference ILC: q_filter must be callable (a zero-phase '
                                     'filter along axis 0)')
            fdt = getattr(q_filter, 'dt', None)
            if fdt is not None and abs(float(fdt) - self.dt) > 1e-12 * self.dt:
                raise IlcConfigError(f'reference ILC: the Q-filter is for dt = {fdt} s, the '
                                     f'reference has dt = {self.dt} s')
        self.q_filter = q_filter
        if velocity not in VELOCITY_RULES:
            raise IlcConfigError(f'reference ILC: velocity must be one of {VELOCITY_RULES}; '
                                 f'got {velocity!r}')
        self.velocity = velocity
        self.rest_at_end = bool(rest_at_end)
        if self.rest_at_end:
            moving = np.nonzero(np.abs(self.dq_d[-1]) > 1e-6)[0]
            if moving.size:
                j = int(moving[0])
                raise IlcConfigError(
                    f'reference ILC: the reference ends moving ({names[j]} at '
                    f'{self.dq_d[-1, j]:.6g} rad/s) and joint_trajectory_controller refuses a '
                    f'trajectory whose last point moves unless allow_nonzero_velocity_at_'
                    f'trajectory_end is set; give rest_at_end=False then')
        zeros = np.zeros_like(self.q_d)
        self.offsets = [zeros.copy()]          # delta_i, i = 0..iteration
        self.velocity_offsets = [zeros.copy()]  # nu_i ('learned'), else derived
        self.rms_e = []                         # per learned trial (rad)

    def _gain(self, gain):
        try:
            arr = np.array(gain, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise IlcConfigError(f'reference ILC: gain is not numeric: {gain!r}') from None
        if arr.size == 1:
            arr = np.repeat(arr, self.n)
        if arr.shape != (self.n,):
            raise IlcConfigError(f'reference ILC: gain must have 1 or {self.n} values; got '
                                 f'{arr.size}')
        bad = np.nonzero(~((arr > 0.0) & (arr <= 1.0)))[0]
        if bad.size:
            j = int(bad[0])
            raise IlcConfigError(f'reference ILC: gain of {self.joint_names[j]} must lie in '
                                 f'(0, 1]; got {arr[j]}')
        return arr

    @property
    def iteration(self):
        """Trials learned so far (the next trial commands ``commanded(iteration)``)."""
        return len(self.offsets) - 1

    def commanded(self, iteration=None):
        """Commanded ``(positions, velocities)`` of trial ``iteration`` (default: the next one).

        Returns new arrays of shape (N + 1, n), rad and rad/s.
        """
        i = self.iteration if iteration is None else iteration
        if isinstance(i, bool) or int(i) != i or not 0 <= i <= self.iteration:
            raise IlcValueError(f'reference ILC: iteration must be an integer in [0, '
                                f'{self.iteration}]; got {iteration!r}')
        delta = self.offsets[int(i)]
        positions = self.q_d + delta
        if self.velocity == 'derivative':
            velocities = self.dq_d + np.gradient(delta, self.dt, axis=0)
        else:
            velocities = self.dq_d + self.velocity_offsets[int(i)]
        if self.rest_at_end:
            velocities[-1] = 0.0
        return positions, velocities

    def _measured(self, name, value):
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            raise IlcValueError(f'reference ILC: measured {name} is not numeric') from None
        if arr.shape != self.q_d.shape:
            raise IlcValueError(f'reference ILC: measured {name} must have shape '
                                f'{self.q_d.shape}; got {arr.shape}')
        bad = np.argwhere(~np.isfinite(arr))
        if bad.size:
            k, j = (int(x) for x in bad[0])
            raise IlcValueError(f'reference ILC: measured {name} of {self.joint_names[j]} at '
                                f'sample {k} is {arr[k, j]} ({len(bad)} such values: missing '
                                f'grid points are never learned from)')
        return arr

    def _update(self, memory, error):
        out = memory + self.gain * shift_rows(error, self.shift)
        if self.q_filter is not None:
            out = np.asarray(self.q_filter(out), dtype=float)
            if out.shape != memory.shape or not np.all(np.isfinite(out)):
                raise IlcValueError('reference ILC: the Q-filter returned a wrong shape or NaN')
        return out

    def learn(self, measured_q, measured_dq=None):
        """Learn from one trial's measured positions (and velocities) on the grid.

        Parameters
        ----------
        measured_q : array_like, shape (N + 1, n)
            rad, finite.
        measured_dq : array_like, shape (N + 1, n) or None
            rad/s; required with ``velocity='learned'``.

        Returns
        -------
        dict
            ``iteration`` (the trial just learned, 0-based), ``rms_e`` and ``max_abs_e`` (rad,
            of that trial), ``rms_offset`` (rad, of the next command's offset).
        """
        q = self._measured('q', measured_q)
        dq = None
        if self.velocity == 'learned':
            if measured_dq is None:
                raise IlcValueError("reference ILC: velocity='learned' needs the measured "
                                    'velocities')
            dq = self._measured('dq', measured_dq)
        e = self.q_d - q
        delta = self._update(self.offsets[-1], e)
        nu = self._update(self.velocity_offsets[-1], self.dq_d - dq) if dq is not None else \
            self.velocity_offsets[-1]
        rms = float(np.sqrt(np.mean(e * e)))
        self.offsets.append(delta)
        self.velocity_offsets.append(nu)
        self.rms_e.append(rms)
        return {'iteration': self.iteration - 1, 'rms_e': rms,
                'max_abs_e': float(np.max(np.abs(e))),
                'rms_offset': float(np.sqrt(np.mean(delta * delta)))}

    # ------------------------------------------------------------------ memory
    def memory_arrays(self):
        """Named arrays describing the learning so far (for an atomic array file)."""
        return {
            'format_version': np.array(MEMORY_VERSION),
            'dt': np.array(self.dt), 'reference_q': self.q_d.copy(),
            'reference_dq': self.dq_d.copy(), 'gain': self.gain.copy(),
            'shift': np.array(self.shift), 'velocity_rule': np.array(self.velocity),
            'offsets': np.array(self.offsets), 'velocity_offsets': np.array(self.velocity_offsets),
            'rms_e': np.array(self.rms_e, dtype=float),
        }

    def load_memory(self, arrays):
        """Continue from :meth:`memory_arrays` of an earlier run of the same trajectory.

        Refuses (MemoryFileError) memory of another trajectory, sample time, joint count or
        velocity rule; the gains and filter are this object's own.
        """
        try:
            version = int(arrays['format_version'])
            dt = float(arrays['dt'])
            ref_q, ref_dq = np.asarray(arrays['reference_q']), np.asarray(arrays['reference_dq'])
            rule = str(arrays['velocity_rule'])
            offsets = np.array(arrays['offsets'], dtype=float)
            vel_offsets = np.array(arrays['velocity_offsets'], dtype=float)
            rms = np.array(arrays['rms_e'], dtype=float).reshape(-1)
        except (KeyError, TypeError, ValueError) as exc:
            raise MemoryFileError(f'reference ILC memory is incomplete or malformed: '
                                  f'{exc}') from None
        if version != MEMORY_VERSION:
            raise MemoryFileError(f'reference ILC memory has format {version}, this version '
                                  f'reads {MEMORY_VERSION}')
        if abs(dt - self.dt) > 1e-12 * self.dt or ref_q.shape != self.q_d.shape:
            raise MemoryFileError(f'reference ILC memory is for dt = {dt} s and shape '
                                  f'{ref_q.shape}, not dt = {self.dt} s and {self.q_d.shape}')
        if not (np.allclose(ref_q, self.q_d, rtol=0.0, atol=1e-12)
                and np.allclose(ref_dq, self.dq_d, rtol=0.0, atol=1e-12)):
            raise MemoryFileError('reference ILC memory belongs to another trajectory')
        if rule != self.velocity:
            raise MemoryFileError(f'reference ILC memory learned velocities by {rule!r}, this '
                                  f'run by {self.velocity!r}')
        count = offsets.shape[0] if offsets.ndim == 3 else -1
        if (offsets.shape[1:] != self.q_d.shape or vel_offsets.shape != offsets.shape
                or rms.shape != (count - 1,) or not np.all(np.isfinite(offsets))
                or not np.all(np.isfinite(vel_offsets))):
            raise MemoryFileError('reference ILC memory arrays have inconsistent shapes or NaN')
        self.offsets = list(offsets)
        self.velocity_offsets = list(vel_offsets)
        self.rms_e = rms.tolist()


def subsample(positions, velocities, stride, dt):
    """Every ``stride``-th grid point (and always the last) as JointTrajectory points.

    Parameters
    ----------
    positions, velocities : array_like, shape (N + 1, n)
        rad, rad/s on the grid ``t_k = k dt``.
    stride : int
        >= 1; 1 keeps every point.
    dt : float
        Grid period (s), > 0.

    Returns
    -------
    times : ndarray, shape (m,)
        ``time_from_start`` (s) of the points: ``k dt`` for k = 0, stride, 2 stride, ..., N.
    positions, velocities : ndarray, shape (m, n)
    """
    pos = np.asarray(positions, dtype=float)
    vel = np.asarray(velocities, dtype=float)
    if pos.ndim != 2 or pos.shape != vel.shape or pos.shape[0] < 1:
        raise IlcValueError(f'subsample: positions and velocities must share a shape (n_samples,'
                            f' n_joints); got {pos.shape}, {vel.shape}')
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))):
        raise IlcValueError('subsample: positions or velocities contain NaN or Inf')
    if isinstance(stride, bool) or int(stride) != stride or stride < 1:
        raise IlcValueError(f'subsample: stride must be an integer >= 1; got {stride!r}')
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise IlcValueError(f'subsample: dt must be a number; got {dt!r}') from None
    if not (np.isfinite(dt) and dt > 0.0):
        raise IlcValueError(f'subsample: dt must be finite and > 0; got {dt}')
    last = pos.shape[0] - 1
    idx = np.arange(0, last + 1, int(stride))
    if idx[-1] != last:
        idx = np.append(idx, last)
    return idx * dt, pos[idx].copy(), vel[idx].copy()
