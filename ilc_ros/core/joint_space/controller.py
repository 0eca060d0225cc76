"""The joint-space learning controller: PD feedback plus a learned feedforward, for n joints.

The controller of Kuc, Nam and Lee (1991), the one every joint-space system of the package runs
(``kuc1991``, ``arm``, ``spacearm``'s ILC). Per sample k of trial i (eq. 4 and 8 of the paper,
discrete form)::

    T_e^i(k) = K (q_d(k) - q^i(k)) + L (dq_d(k) - dq^i(k))
    T^i(k)   = T_e^i(k) + H^i(k)
    H^{i+1}(k) = H^i(k) + beta T_e^i(k + shift)

With the torque held over each sample, the command at sample k first shows in the state at
k + 1, so ``shift = 1`` is the faithful sampled-data form of the continuous rule; ``shift = 0``
is the literal same-sample update (its first sample never learns: q(0) = q_d(0) makes
T_e(0) = 0). Near the end of the trial, where ``k + shift > N``, the last error T_e(N) is used.
K, L and beta are diagonal (per-joint vectors). Another update law (norm-optimal, Q-filtered
PD: :mod:`ilc_ros.core.joint_space.laws`) can take the paper's place; the feedback is the same.
"""

from dataclasses import dataclass
import math

import numpy as np

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.core.ilc.filters import shift_rows
from ilc_ros.core.joint_space.gains import JointGains
from ilc_ros.core.trial import TrialBookkeeping

__all__ = ['JointGains', 'JointLearningController', 'kuc_update', 'TrialRecord']


def kuc_update(H, Te, beta, shift):
    """Learning update ``H^{i+1}(k) = H^i(k) + beta T_e^i(min(k + shift, N))``.

    Parameters
    ----------
    H, Te : ndarray, shape (n_samples, n)
        Feedforward used in trial i and the feedback torque measured in it (N m).
    beta : ndarray, shape (n,)
        Training factor per joint.
    shift : int
        Time shift of the update in samples (>= 0).

    Returns
    -------
    ndarray, shape (n_samples, n)
        The feedforward for trial i + 1.
    """
    if H.shape != Te.shape:
        raise IlcDimensionError(f'H and T_e must share a shape; got {H.shape} and {Te.shape}')
    return H + beta * shift_rows(Te, shift)


@dataclass
class TrialRecord:
    """What one completed trial measured, all with shape (n_samples, n)."""

    iteration: int
    e: np.ndarray        # q_d - q (rad)
    de: np.ndarray       # dq_d - dq (rad/s)
    H: np.ndarray        # feedforward used (N m)
    Te: np.ndarray       # feedback torque (N m)
    T: np.ndarray        # commanded torque T_e + H (N m)
    gains: JointGains = None   # the gains the trial ran with (and that learn() uses)


class JointLearningController(TrialBookkeeping):
    """Sample-by-sample joint-space learning controller (Kuc-Nam-Lee) with its per-trial buffers.

    Drive it with :meth:`begin_trial`, then :meth:`command` for k = 0..N in order, then
    :meth:`finish_trial` (learn) or :meth:`abort_trial` (discard). Gains given to
    :meth:`set_gains` take effect at the next :meth:`begin_trial`, never mid-trial.

    Parameters
    ----------
    reference : Reference
        The desired trajectory, N + 1 samples.
    gains : JointGains
    H : ndarray, shape (n_samples, n), optional
        Learned feedforward to start from (default 0, as H^1 = 0 in the paper).
    iteration : int
        Number of the next trial (1-based).
    law : FeedforwardLaw, optional
        Another update law (:mod:`ilc_ros.core.ilc.laws`: ``law.update(H, record)``) in place
        of the paper's; None (default) is :func:`kuc_update`.
    """

    reference: object        # the Reference it learns
    iteration: int           # number of the next (or running) trial, 1-based
    missing_samples: int     # samples skipped in the running trial (allow_gap)
    H: np.ndarray            # the learned feedforward of the next trial (N m)

    def __init__(self, reference, gains, H=None, iteration=1, law=None):
        self.reference = reference
        shape = (reference.n_samples, reference.n_joints)
        if H is None:
            H = np.zeros(shape)
        H = np.array(H, dtype=float)
        if H.shape != shape:
            raise IlcDimensionError(f'H must have shape {shape}; got {H.shape}')
        if not np.all(np.isfinite(H)):
            raise IlcValueError('H contains NaN or Inf')
        self.H = H
        self.iteration = int(iteration)
        self.gains = gains
        self.law = law
        self._pending_gains = None
        self._shape1 = (reference.n_joints,)
        self._q = np.zeros(shape)       # measured positions of the running trial (rad)
        self._dq = np.zeros(shape)      # measured velocities (rad/s)
        self._next_k = None        # None: no trial running
        self.missing_samples = 0   # samples skipped in the running trial (allow_gap)

    def begin_trial(self):
        """Start a trial: swap in pending gains, clear the buffers."""
        self._swap_pending_gains()
        g, ref = self.gains, self.reference
        # T(k) = K (q_d - q) + L (dq_d - dq) + H  =  c(k) - K q - L dq,  c = K q_d + L dq_d + H,
        # so each sample costs two products and two differences.
        self._offset = g.K * ref.q + g.L * ref.dq + self.H
        self._K, self._L = g.K, g.L
        self._rows = None              # c as Python floats, made at the first command_values
        self._next_k = 0
        self.missing_samples = 0

    def command(self, k, q, dq, allow_gap=False):
        """Torque command for sample k of the running trial (N m), shape (n,).

        ``q`` (rad) and ``dq`` (rad/s) must be finite, shape (n,); ``k`` must be the next
        sample. Raises :class:`IlcValueError` otherwise, and then nothing is stored. With
        ``allow_gap``, a later sample is accepted (the feedback keeps acting), the skipped
        samples are counted in :attr:`missing_samples`, and the trial can no longer be learned
        from; an earlier or repeated sample is always refused.
        """
        self._check_order(k, allow_gap)
        try:
            bad_shape = q.shape != self._shape1 or dq.shape != self._shape1
        except AttributeError:      # not an ndarray
            bad_shape = True
        if bad_shape:
            raise IlcValueError(f'sample {k}: q and dq must have shape {self._shape1}; got '
                                f'{np.shape(q)} and {np.shape(dq)}')
        T = self._offset[k] - self._K * q - self._L * dq
        if not math.isfinite(T.dot(T)) and not np.all(np.isfinite(T)):
            raise IlcValueError(f'torque at sample {k} is not finite: {T.tolist()}')
        self._q[k] = q
        self._dq[k] = dq
        self._advance(k)
        return T

    def command_values(self, k, q, dq, allow_gap=False):
        """:meth:`command` on tuples of n Python floats (a sample read off the wire).

        Returns the torque as a tuple of floats: the same operations on the same float64 values
        as :meth:`command`, so the same values bit for bit, stored alike; the same checks and
        errors. Anything that is not two tuples of n values (ndarrays, other lengths) takes
        :meth:`command` (and gets an ndarray back).
        """
        n = self._shape1[0]
        if type(q) is not tuple or type(dq) is not tuple or len(q) != n or len(dq) != n:
            return self.command(k, q, dq, allow_gap)
        self._check_order(k, allow_gap)
        rows = self._rows
        if rows is None:
            rows = self._rows = (self._offset.tolist(), self._K.tolist(), self._L.tolist())
        c, K, L = rows
        T = tuple([ci - Ki * qi - Li * dqi
                   for ci, Ki, qi, Li, dqi in zip(c[k], K, q, L, dq)])
        if not math.isfinite(sum([t * t for t in T])) and not all(map(math.isfinite, T)):
            raise IlcValueError(f'torque at sample {k} is not finite: {list(T)}')
        self._q[k] = q
        self._dq[k] = dq
        self._advance(k)
        return T

    @property
    def feedback_terms(self):
        """``(c, K, L)`` of the running trial: ``T(k) = c[k] - K q - L dq`` is :meth:`command`.

        ``c`` has shape (n_samples, n). For running many controllers as one stack
        (:func:`ilc_ros.core.joint_space.batch.run_trials`); read-only views.
        """
        if not self.in_trial:
            raise IlcValueError('no trial is running')
        c = self._offset.view()
        c.setflags(write=False)
        return c, self._K, self._L

    def record_trial(self, q, dq):
        """Take the measurements of every sample of the running trial at once.

        The stacked form of calling :meth:`command` for k = 0..N: ``q`` (rad) and ``dq``
        (rad/s) have shape (n_samples, n), are finite, and the trial must not have started
        commanding. Afterwards the trial is complete (:meth:`close_trial` may follow).
        """
        if self._next_k != 0:
            raise IlcValueError('record_trial needs a trial begun and not yet commanded')
        shape = self._q.shape
        q, dq = np.asarray(q, dtype=float), np.asarray(dq, dtype=float)
        if q.shape != shape or dq.shape != shape:
            raise IlcValueError(f'q and dq must have shape {shape}; got {q.shape} and {dq.shape}')
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
            raise IlcValueError("the trial's measurements contain NaN or Inf")
        self._q[:] = q
        self._dq[:] = dq
        self._next_k = self.reference.n_samples

    def close_trial(self, measured=None):
        """End the completed trial and return its :class:`TrialRecord`; H is not changed yet.

        Use :meth:`learn` once the trial is known to be good (e.g. the plant confirmed it).

        ``measured``: ``(q, dq)`` of shape (n_samples, n), the states on the trial's grid to
        learn from when they are not the ones the commands were computed from (a robot whose
        samples arrive off the grid: each command used the newest state, learning uses the
        states interpolated at the grid times). ``T`` stays what was commanded.
        """
        if not self.trial_complete:
            got = (self._next_k or 0) - self.missing_samples
            raise IlcValueError(
                f'trial {self.iteration} is incomplete ({got} of '
                f'{self.reference.n_samples} samples); it is not learned from')
        g, ref = self.gains, self.reference
        q_used, dq_used = self._q, self._dq
        if measured is not None:
            q_used, dq_used = (np.asarray(a, dtype=float) for a in measured)
            if q_used.shape != self._q.shape or dq_used.shape != self._q.shape or not (
                    np.all(np.isfinite(q_used)) and np.all(np.isfinite(dq_used))):
                raise IlcValueError(f'measured states must be finite, shape {self._q.shape}')
        e = ref.q - q_used
        de = ref.dq - dq_used
        # The same element-wise operations as command(), so T equals what was commanded.
        T = self._offset - g.K * self._q - g.L * self._dq
        record = TrialRecord(iteration=self.iteration, e=e, de=de, H=self.H,
                             Te=g.K * e + g.L * de, T=T, gains=g)
        self._next_k = None
        return record

    def learn(self, record, update=True):
        """Apply the update law for a closed trial (``update=False``: count it, keep H).

        The paper's update uses the beta and shift the trial ran with (``record.gains``), even
        if new gains were set since; another law (:attr:`law`) gets the record as it is.
        """
        if update and self.law is not None:
            H = np.asarray(self.law.update(record.H, record), dtype=float)
            if H.shape != record.H.shape or not np.all(np.isfinite(H)):
                raise IlcValueError(f'the {self.law.name} law returned a feedforward of shape '
                                    f'{H.shape} or with NaN/Inf; H is kept')
            self.H = H
        elif update:
            g = record.gains or self.gains
            self.H = kuc_update(record.H, record.Te, g.beta, g.shift)
        self.iteration = record.iteration + 1
        return self.H

    def finish_trial(self, learn=True):
        """:meth:`close_trial` and :meth:`learn` in one step; returns the record."""
        record = self.close_trial()
        self.learn(record, update=learn)
        return record

    def abort_trial(self):
        """Discard the running trial; H and the iteration number stay as they were."""
        self._next_k = None

    def reset(self):
        """Forget what was learned: H = 0, iteration 1."""
        self.H = np.zeros_like(self.H)
        self.iteration = 1
        self._next_k = None
