"""The adaptive law's per-iteration memory: the parameter estimates, persisted atomically.

A NumPy ``.npz`` written by :func:`ilc_ros.core.arrayfile.write_arrays_atomic` (temp file, fsync,
rename; SHA-256 checksum; read without pickles). It holds the estimates the next trial starts
from, the nominal (prior) parameters, what identifies the experiment (trajectory fingerprint,
sample time, channel names, formulation, parameter layout), and the history of completed trials:
each one's final estimates and a few figures.

The ``ilc`` controller is the Kuc-Nam-Lee law and uses that system's memory
(:mod:`ilc_ros.core.joint_space.memory`) with the channel names of ``y``.
"""

from dataclasses import dataclass, field

import numpy as np

from ilc_ros.core.arrayfile import read_arrays_checked, write_arrays_atomic
from ilc_ros.core.errors import MemoryFileError

FORMAT_VERSION = 1
SYSTEM = 'spacearm'
HISTORY_FIGURES = ('rms_e', 'max_abs_e', 'rms_s')


@dataclass
class AdaptiveMemory:
    """What the adaptive law has learned.

    Attributes
    ----------
    theta : ndarray, shape (P,)
        Estimates for trial ``iteration``.
    theta_nominal : ndarray, shape (P,)
        The prior (where learning started; the computed-torque parameters).
    iteration : int
        Number of the next trial (1-based).
    controller : str
        ``'adaptive'`` or ``'computed_torque'``.
    formulation : str
        ``'reduced'`` or ``'measured_base'``.
    layout : str
        :meth:`~.reduced.ParameterLayout.signature` of theta.
    fingerprint, dt, channel_names
        Identify the experiment.
    history : dict of ndarray
        ``iterations`` (m,), ``theta_end`` (m, P), and per figure of :data:`HISTORY_FIGURES`
        (m, n + 3) (rad, rad, rad/s).
    """

    theta: np.ndarray
    theta_nominal: np.ndarray
    iteration: int
    controller: str
    formulation: str
    layout: str
    fingerprint: str
    dt: float
    channel_names: tuple
    history: dict = field(default_factory=dict)

    @classmethod
    def empty(cls, reference, model, theta_nominal, controller='adaptive'):
        """Return a fresh memory: the nominal estimates, iteration 1, no history."""
        theta_nominal = np.array(theta_nominal, dtype=float)
        ny = reference.n_joints
        history = {'iterations': np.zeros(0, dtype=np.int64),
                   'theta_end': np.zeros((0, theta_nominal.size))}
        for name in HISTORY_FIGURES:
            history[name] = np.zeros((0, ny))
        return cls(theta=theta_nominal.copy(), theta_nominal=theta_nominal, iteration=1,
                   controller=controller, formulation=model.formulation,
                   layout=model.layout.signature(), fingerprint=reference.fingerprint(),
                   dt=reference.dt, channel_names=tuple(model.coordinate_names[model.controlled]),
                   history=history)

    @property
    def n_completed(self):
        """Return the number of completed trials in the history."""
        return len(self.history['iterations'])

    def append(self, record, theta_next, keep_last=0):
        """Add a completed trial and the estimates the next trial starts from.

        ``keep_last`` > 0 keeps only that many trials' final estimates (figures are kept for
        every trial).
        """
        h = self.history
        h['iterations'] = np.append(h['iterations'], int(record.iteration))
        h['theta_end'] = np.concatenate((h['theta_end'], record.theta_end[None]), axis=0)
        if keep_last > 0 and len(h['theta_end']) > keep_last:
            h['theta_end'] = h['theta_end'][-keep_last:]
        figures = {'rms_e': np.sqrt(np.mean(record.e ** 2, axis=0)),
                   'max_abs_e': np.abs(record.e).max(axis=0),
                   'rms_s': np.sqrt(np.mean(record.s ** 2, axis=0))}
        for name in HISTORY_FIGURES:
            h[name] = np.concatenate((h[name], figures[name][None]), axis=0)
        self.theta = np.array(theta_next, dtype=float)
        self.iteration = int(record.iteration) + 1

    def check_compatible(self, reference, model, controller=None):
        """Raise :class:`MemoryFileError` unless the memory belongs to this experiment."""
        problems = []
        if abs(self.dt - reference.dt) > 1e-12:
            problems.append(f'sample time {self.dt} s, experiment {reference.dt} s')
        if self.fingerprint != reference.fingerprint():
            problems.append(f'trajectory fingerprint {self.fingerprint}, experiment '
                            f'{reference.fingerprint()}')
        if self.formulation != model.formulation:
            problems.append(f'formulation {self.formulation}, experiment {model.formulation}')
        if self.layout != model.layout.signature():
            problems.append(f'parameter layout {self.layout}, experiment '
                            f'{model.layout.signature()}')
        names = tuple(model.coordinate_names[model.controlled])
        if tuple(self.channel_names) != names:
            problems.append(f'channels {list(self.channel_names)}, experiment {list(names)}')
        if controller is not None and controller != self.controller:
            problems.append(f'controller {self.controller}, experiment {controller}')
        if problems:
            raise MemoryFileError('memory belongs to another experiment: ' + '; '.join(problems))


def save_memory(memory, path):
    """Write ``memory`` to ``path`` atomically (temp file, fsync, rename, fsync dir)."""
    arrays = {
        'format_version': np.array(FORMAT_VERSION),
        'system': np.array(SYSTEM),
        'theta': np.asarray(memory.theta, dtype=float),
        'theta_nominal': np.asarray(memory.theta_nominal, dtype=float),
        'iteration': np.array(memory.iteration, dtype=np.int64),
        'controller': np.array(memory.controller),
        'formulation': np.array(memory.formulation),
        'layout': np.array(memory.layout),
        'fingerprint': np.array(memory.fingerprint),
        'dt': np.array(memory.dt, dtype=float),
        'channel_names': np.array(list(memory.channel_names)),
    }
    for name, arr in memory.history.items():
        arrays['history_' + name] = np.asarray(arr)
    write_arrays_atomic(path, arrays)


def load_memory(path):
    """Read a memory file; raises :class:`MemoryFileError` with the reason if it is unusable."""
    arrays = read_arrays_checked(path, FORMAT_VERSION)
    try:
        if str(arrays['system']) != SYSTEM:
            raise MemoryFileError(f'memory file {path} belongs to system '
                                  f'{str(arrays["system"])!r}, not {SYSTEM!r}')
        history = {name[len('history_'):]: arr for name, arr in arrays.items()
                   if name.startswith('history_')}
        memory = AdaptiveMemory(
            theta=np.array(arrays['theta'], dtype=float),
            theta_nominal=np.array(arrays['theta_nominal'], dtype=float),
            iteration=int(arrays['iteration']), controller=str(arrays['controller']),
            formulation=str(arrays['formulation']), layout=str(arrays['layout']),
            fingerprint=str(arrays['fingerprint']), dt=float(arrays['dt']),
            channel_names=tuple(str(s) for s in arrays['channel_names']), history=history)
    except KeyError as exc:
        raise MemoryFileError(f'memory file {path} lacks field {exc}') from None
    except (TypeError, ValueError) as exc:
        raise MemoryFileError(f'memory file {path} has a malformed field: {exc}') from None
    if memory.theta.shape != memory.theta_nominal.shape or memory.theta.ndim != 1:
        raise MemoryFileError(f'memory file {path}: theta {memory.theta.shape} and '
                              f'theta_nominal {memory.theta_nominal.shape} disagree')
    if not (np.all(np.isfinite(memory.theta)) and np.all(np.isfinite(memory.theta_nominal))):
        raise MemoryFileError(f'memory file {path} holds non-finite parameter estimates')
    missing = {'iterations', 'theta_end', *HISTORY_FIGURES} - set(history)
    if missing:
        raise MemoryFileError(f'memory file {path} lacks history fields {sorted(missing)}')
    return memory
