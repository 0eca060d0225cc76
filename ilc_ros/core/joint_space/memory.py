"""The controller's per-iteration memory, persisted atomically in a NumPy ``.npz`` file.

The file holds the feedforward H^i for the next trial, the history of completed trials (the
feedforward each used, its errors, its figures), and what identifies the experiment (trajectory
fingerprint, sample time, joint names). It is read with ``allow_pickle=False`` (no code runs),
checked against a SHA-256 of its arrays, and written to a temporary file that is fsync'ed and
then renamed over the old one, so a process killed at any moment leaves either the old or the
new complete file.
"""

from dataclasses import dataclass, field

import numpy as np

from ilc_ros.core.arrayfile import read_arrays_checked, write_arrays_atomic
from ilc_ros.core.errors import MemoryFileError
from ilc_ros.core.joint_space.metrics import METRIC_NAMES

FORMAT_VERSION = 1
_TRIAL_ARRAYS = ('H', 'e', 'de')


@dataclass
class LearningMemory:
    """What the controller has learned.

    Attributes
    ----------
    H : ndarray, shape (n_samples, n)
        Feedforward (N m) for trial ``iteration``.
    iteration : int
        Number of the next trial to run (1-based).
    fingerprint, dt, joint_names
        Identify the experiment the memory belongs to.
    identity : dict of str
        Further keys of the experiment (e.g. ``robot``: a hash of the model, ``trajectory``:
        its source): a memory is applied only where every key matches.
    history : dict of ndarray
        Completed trials: ``iterations`` (m,), ``H``, ``e``, ``de`` (m, n_samples, n), and each
        metric of :data:`~ilc_ros.core.joint_space.metrics.METRIC_NAMES` (m, n).
    """

    H: np.ndarray
    iteration: int
    fingerprint: str
    dt: float
    joint_names: tuple
    history: dict = field(default_factory=dict)
    identity: dict = field(default_factory=dict)

    @classmethod
    def empty(cls, reference, joint_names, identity=None):
        """Return a fresh memory: H = 0, iteration 1, no history."""
        shape = (reference.n_samples, reference.n_joints)
        return cls(H=np.zeros(shape), iteration=1, fingerprint=reference.fingerprint(),
                   dt=reference.dt, joint_names=tuple(joint_names),
                   history=_empty_history(shape),
                   identity={str(k): str(v) for k, v in (identity or {}).items()})

    @property
    def n_completed(self):
        """Return the number of completed trials in the history."""
        return len(self.history['iterations'])

    def append(self, record, metrics, H_next, keep_last=0):
        """Add a completed trial and the feedforward learned from it.

        ``keep_last`` > 0 keeps only that many trials' per-sample arrays (metrics are kept
        for every trial).
        """
        h = self.history
        h['iterations'] = np.append(h['iterations'], record.iteration)
        for name in _TRIAL_ARRAYS:
            h[name] = np.concatenate((h[name], getattr(record, name)[None]), axis=0)
            if keep_last > 0 and len(h[name]) > keep_last:
                h[name] = h[name][-keep_last:]
        for name in METRIC_NAMES:
            h[name] = np.concatenate((h[name], np.asarray(metrics[name])[None]), axis=0)
        self.H = np.array(H_next, dtype=float)
        self.iteration = int(record.iteration) + 1

    def check_compatible(self, reference, joint_names, identity=None):
        """Raise :class:`MemoryFileError` unless the memory belongs to this experiment.

        ``identity``: the experiment's further keys (see the attribute); every key of either
        side must match.
        """
        problems = []
        want = {str(k): str(v) for k, v in (identity or {}).items()}
        for key in sorted(set(want) | set(self.identity)):
            mine, theirs = self.identity.get(key), want.get(key)
            if mine != theirs:
                problems.append(f'{key} {mine or "(none)"}, experiment {theirs or "(none)"}')
        if abs(self.dt - reference.dt) > 1e-12:
            problems.append(f'sample time {self.dt} s, experiment {reference.dt} s')
        if self.H.shape != (reference.n_samples, reference.n_joints):
            problems.append(f'H shape {self.H.shape}, experiment '
                            f'{(reference.n_samples, reference.n_joints)}')
        if self.fingerprint != reference.fingerprint():
            problems.append(f'trajectory fingerprint {self.fingerprint}, experiment '
                            f'{reference.fingerprint()}')
        if tuple(self.joint_names) != tuple(joint_names):
            problems.append(f'joints {list(self.joint_names)}, experiment {list(joint_names)}')
        if problems:
            raise MemoryFileError('memory belongs to another experiment: ' + '; '.join(problems))


def _empty_history(shape):
    n_samples, n = shape
    h = {'iterations': np.zeros(0, dtype=np.int64)}
    for name in _TRIAL_ARRAYS:
        h[name] = np.zeros((0, n_samples, n))
    for name in METRIC_NAMES:
        h[name] = np.zeros((0, n))
    return h


def _arrays_of(memory):
    arrays = {
        'format_version': np.array(FORMAT_VERSION),
        'H': np.asarray(memory.H, dtype=float),
        'iteration': np.array(memory.iteration, dtype=np.int64),
        'fingerprint': np.array(memory.fingerprint),
        'dt': np.array(memory.dt, dtype=float),
        'joint_names': np.array(list(memory.joint_names)),
    }
    for name, arr in memory.history.items():
        arrays['history_' + name] = np.asarray(arr)
    for key, value in memory.identity.items():
        arrays['identity_' + key] = np.array(str(value))
    return arrays


def save_memory(memory, path):
    """Write ``memory`` to ``path`` atomically (temp file, fsync, rename, fsync dir)."""
    write_arrays_atomic(path, _arrays_of(memory))


def load_memory(path):
    """Read a memory file; raises :class:`MemoryFileError` with the reason if it is unusable."""
    arrays = read_arrays_checked(path, FORMAT_VERSION)
    try:
        history = {name[len('history_'):]: arr for name, arr in arrays.items()
                   if name.startswith('history_')}
        memory = LearningMemory(H=np.array(arrays['H'], dtype=float),
                                iteration=int(arrays['iteration']),
                                fingerprint=str(arrays['fingerprint']),
                                dt=float(arrays['dt']),
                                joint_names=tuple(str(s) for s in arrays['joint_names']),
                                history=history,
                                identity={name[len('identity_'):]: str(arr)
                                          for name, arr in arrays.items()
                                          if name.startswith('identity_')})
    except KeyError as exc:
        raise MemoryFileError(f'memory file {path} lacks field {exc}') from None
    except (TypeError, ValueError) as exc:
        raise MemoryFileError(f'memory file {path} has a malformed field: {exc}') from None
    if not np.all(np.isfinite(memory.H)):
        raise MemoryFileError(f'memory file {path} holds a non-finite feedforward H')
    missing = {'iterations', *_TRIAL_ARRAYS, *METRIC_NAMES} - set(history)
    if missing:
        raise MemoryFileError(f'memory file {path} lacks history fields {sorted(missing)}')
    return memory
