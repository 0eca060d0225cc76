"""The toy pendulum's plant, learning core, memory and batch run (ROS-free)."""

from dataclasses import dataclass, field

import numpy as np

from ilc_ros.core.arrayfile import read_arrays_checked, write_arrays_atomic
from ilc_ros.core.errors import IlcValueError, MemoryFileError
from ilc_ros.core.models.manipulator import rk4_stages
from ilc_ros.core.trajectory import Reference
from ilc_ros.core.trial import TrialBookkeeping

G = 9.81


def reference(t_f, dt):
    """Return a swing from rest to 1 rad and back, shape (N + 1, 1)."""
    n = int(round(t_f / dt))
    s = np.arange(n + 1) * dt / t_f
    w = 2.0 * np.pi
    q = 0.5 * (1.0 - np.cos(w * s))
    dq = 0.5 * w * np.sin(w * s) / t_f
    ddq = 0.5 * w * w * np.cos(w * s) / t_f ** 2
    return Reference(dt=float(dt), q=q[:, None], dq=dq[:, None], ddq=ddq[:, None])


class Pendulum:
    """``m l^2 ddq + c dq + m g l sin q = u``, RK4 with the torque held over dt."""

    def __init__(self, mass, length, damping, dt):
        self.inertia, self.c, self.dt = mass * length ** 2, damping, dt
        self.mgl = mass * G * length
        self.q, self.dq = np.zeros(1), np.zeros(1)

    def reset(self, q0, dq0):
        """Put the pendulum at ``(q0, dq0)``."""
        self.q, self.dq = np.array(q0, dtype=float), np.array(dq0, dtype=float)

    def step(self, u):
        """Hold torque ``u`` (N m, shape (1,)) over one sample."""
        u = np.asarray(u, dtype=float)
        if u.shape != (1,) or not np.all(np.isfinite(u)):
            raise IlcValueError(f'torque must be one finite number; got {u.tolist()}')

        def accel(q, v, tau):
            return (tau - self.c * v - self.mgl * np.sin(q)) / self.inertia
        self.q, self.dq = rk4_stages(accel, self.q, self.dq, u, u, u, self.dt)


@dataclass
class Record:
    """What one trial measured: errors and the feedforward it ran with."""

    iteration: int
    e: np.ndarray
    te: np.ndarray
    u_ff: np.ndarray


class PdTypeIlc(TrialBookkeeping):
    """PD feedback plus PD-type ILC (the learning core of the toy system)."""

    reference: Reference
    iteration: int
    missing_samples: int

    def __init__(self, ref, kp, kd, beta, u_ff=None, iteration=1):
        self.reference, self.kp, self.kd, self.beta = ref, float(kp), float(kd), float(beta)
        self.u_ff = np.zeros(ref.n_samples) if u_ff is None else np.array(u_ff, dtype=float)
        self.iteration = int(iteration)
        self.gains, self._pending_gains = None, None
        self._next_k, self.missing_samples = None, 0
        self._e = np.zeros(ref.n_samples)
        self._te = np.zeros(ref.n_samples)

    def begin_trial(self):
        """Start a trial."""
        self._next_k, self.missing_samples = 0, 0

    def command(self, k, q, dq, allow_gap=False):
        """Torque for sample k at angle ``q`` (rad) and rate ``dq`` (rad/s)."""
        self._check_order(k, allow_gap)
        if not (np.isfinite(q) and np.isfinite(dq)):
            raise IlcValueError(f'sample {k}: angle or rate is not finite')
        e = self.reference.q[k, 0] - q
        self._e[k] = e
        self._te[k] = self.kp * e + self.kd * (self.reference.dq[k, 0] - dq)
        self._advance(k)
        return np.array([self.u_ff[k] + self._te[k]])

    def close_trial(self):
        """End the completed trial; its record."""
        if not self.trial_complete:
            raise IlcValueError(f'trial {self.iteration} is incomplete')
        self._next_k = None
        return Record(self.iteration, self._e.copy(), self._te.copy(), self.u_ff.copy())

    def learn(self, record, update=True):
        """``u_ff(k) += beta T_e(k + 1)`` (the last sample's torque is never applied)."""
        if update:
            self.u_ff = record.u_ff.copy()
            self.u_ff[:-1] += self.beta * record.te[1:]
        self.iteration = record.iteration + 1

    def abort_trial(self):
        """Discard the running trial."""
        self._next_k = None

    def reset(self):
        """Forget what was learned."""
        self.u_ff[:] = 0.0
        self.iteration = 1


@dataclass
class ToyMemory:
    """The learned feedforward and the per-trial rms errors."""

    u_ff: np.ndarray
    iteration: int = 1
    rms: list = field(default_factory=list)

    @property
    def n_completed(self):
        """Return the number of learned trials."""
        return len(self.rms)


def save_memory(memory, path):
    """Write the memory atomically."""
    write_arrays_atomic(path, {'format_version': np.array(1), 'u_ff': memory.u_ff,
                               'iteration': np.array(memory.iteration),
                               'rms': np.array(memory.rms, dtype=float)})


def load_memory(path):
    """Read a memory written by :func:`save_memory`."""
    a = read_arrays_checked(path, 1)
    try:
        return ToyMemory(np.array(a['u_ff'], dtype=float), int(a['iteration']),
                         [float(x) for x in a['rms']])
    except KeyError as exc:
        raise MemoryFileError(f'memory file {path} lacks {exc}') from None


def run(settings, iterations=None, progress=None):
    """Run the batch: one figure dict per trial, as the controller publishes them."""
    p, c = settings['toy_pendulum_plant'], settings['toy_pendulum_controller']
    ref = reference(p['t_f'], p['dt'])
    plant = Pendulum(p['mass'], p['length'], p['damping'], p['dt'])
    ctrl = PdTypeIlc(ref, c['kp'], c['kd'], c['beta'])
    out = []
    for i in range(1, (iterations or p['n_trials']) + 1):
        plant.reset(ref.q[0], ref.dq[0])
        ctrl.begin_trial()
        for k in range(ref.n_samples - 1):
            plant.step(ctrl.command(k, plant.q[0], plant.dq[0]))
        ctrl.command(ref.n_samples - 1, plant.q[0], plant.dq[0])
        record = ctrl.close_trial()
        ctrl.learn(record, update=c['learning_enabled'])
        out.append({'iteration': i, 'rms_e': float(np.sqrt(np.mean(record.e ** 2)))})
        if progress is not None:
            progress(i, out[-1])
    return out
