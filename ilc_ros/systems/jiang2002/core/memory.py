"""Per-iteration memory of the visual learning controller (u_l, W, the point estimates).

Written and read like :mod:`ilc_ros.core.joint_space.memory` (atomic, checksummed, no pickles).
"""

from dataclasses import dataclass, field

import numpy as np

from ilc_ros.core.arrayfile import read_arrays_checked, write_arrays_atomic
from ilc_ros.core.errors import MemoryFileError

VISUAL_FORMAT = 101
HISTORY = ('iterations', 'rms_px_after', 'rms_px', 'min_det')
# Per-sample arrays of every learned trial: image error s (normalized) and |det J-hat|.
TRIAL_ARRAYS = ('s', 'det_J')


@dataclass
class VisualMemory:
    """What the visual controller learned, and the figures of every learned trial."""

    u_l: np.ndarray          # (n, 6) learned term
    W: np.ndarray            # (n, 6) filter state
    P_hat: np.ndarray        # (n, 3, 3) estimates of P1, P2, P3 in the tool frame (m)
    s_prev: np.ndarray       # (n, 6) last trial's deadzone error
    iteration: int
    fingerprint: str
    dt: float
    history: dict = field(default_factory=dict)

    @classmethod
    def empty(cls, reference, prior):
        """Return a fresh memory (nothing learned) for a pixel-space reference."""
        n = reference.n_samples
        history = {name: np.zeros(0) for name in HISTORY}
        history.update(s=np.zeros((0, n, 6)), det_J=np.zeros((0, n)))
        return cls(np.zeros((n, 6)), np.zeros((n, 6)),
                   np.repeat(np.asarray(prior, float).reshape(1, 3, 3), n, axis=0),
                   np.zeros((n, 6)), 1, reference.fingerprint(), reference.dt, history)

    @property
    def n_completed(self):
        """Return the number of learned trials."""
        return len(self.history['iterations'])

    def check_compatible(self, reference):
        """Raise MemoryFileError unless the memory was learned on this reference."""
        if self.fingerprint != reference.fingerprint() or abs(self.dt - reference.dt) > 1e-12 \
                or self.u_l.shape != (reference.n_samples, 6):
            raise MemoryFileError(
                f'memory belongs to another taught trajectory or servo period (fingerprint '
                f'{self.fingerprint}, dt {self.dt} s; experiment {reference.fingerprint()}, '
                f'{reference.dt} s)')

    def take(self, ctrl, record, figures):
        """Copy what the controller holds after learning ``record``; append its figures."""
        self.u_l, self.W, self.P_hat, self.s_prev = ctrl.u_l, ctrl.W, ctrl.P_hat, ctrl.s_prev
        self.iteration = ctrl.iteration
        h = self.history
        h['iterations'] = np.append(h['iterations'], record.iteration)
        for name in HISTORY[1:]:
            h[name] = np.append(h[name], figures[name])
        h['s'] = np.concatenate((h['s'], record.s[None]), axis=0)
        h['det_J'] = np.concatenate((h['det_J'], record.det_J[None]), axis=0)


def save_visual_memory(memory, path):
    """Write the memory atomically."""
    arrays = {'format_version': np.array(VISUAL_FORMAT), 'u_l': memory.u_l, 'W': memory.W,
              'P_hat': memory.P_hat, 's_prev': memory.s_prev,
              'iteration': np.array(memory.iteration, dtype=np.int64),
              'fingerprint': np.array(memory.fingerprint), 'dt': np.array(memory.dt)}
    for name, arr in memory.history.items():
        arrays['history_' + name] = np.asarray(arr, dtype=float)
    write_arrays_atomic(path, arrays)


def load_visual_memory(path):
    """Read a memory file; MemoryFileError with the reason if it is unusable."""
    a = read_arrays_checked(path, VISUAL_FORMAT)
    try:
        mem = VisualMemory(np.array(a['u_l'], float), np.array(a['W'], float),
                           np.array(a['P_hat'], float), np.array(a['s_prev'], float),
                           int(a['iteration']), str(a['fingerprint']), float(a['dt']),
                           {name: a['history_' + name] for name in HISTORY + TRIAL_ARRAYS})
    except (KeyError, TypeError, ValueError) as exc:
        raise MemoryFileError(f'memory file {path} lacks or mangles a field: {exc}') from None
    n = mem.u_l.shape[0]
    if mem.u_l.shape != (n, 6) or mem.W.shape != (n, 6) or mem.P_hat.shape != (n, 3, 3):
        raise MemoryFileError(f'memory file {path}: inconsistent array shapes')
    for name in ('u_l', 'W', 'P_hat', 's_prev'):
        if not np.all(np.isfinite(getattr(mem, name))):
            raise MemoryFileError(f'memory file {path}: {name} holds NaN or Inf')
    return mem
