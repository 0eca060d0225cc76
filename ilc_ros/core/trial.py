"""The sample bookkeeping every sample-by-sample controller shares (ROS-free).

A trial is samples k = 0..N of a reference. A controller answers them in order; with
``allow_gap`` a later sample is accepted (the skipped ones are counted and the trial can no
longer be learned from), an earlier or repeated one never. The shared trial machinery of the
nodes (:mod:`ilc_ros.ros.trial_controller`) reads exactly these properties.
"""

from ilc_ros.core.errors import IlcValueError


class TrialBookkeeping:
    """Mixin: ``in_trial``, ``next_sample``, ``trial_ended``, ``trial_complete``, gaps, gains.

    The subclass sets ``self.reference`` (with ``n_samples``), ``self.gains``, ``self._next_k``
    (None outside a trial, 0 at its start), ``self.missing_samples`` and ``self._pending_gains``,
    and calls :meth:`_swap_pending_gains` when it begins a trial.
    """

    @property
    def in_trial(self):
        """Whether a trial is running."""
        return self._next_k is not None

    @property
    def next_sample(self):
        """Index of the sample the running trial expects next (None outside a trial)."""
        return self._next_k

    @property
    def trial_ended(self):
        """Whether the last sample N of the running trial has been commanded."""
        return self._next_k == self.reference.n_samples

    @property
    def trial_complete(self):
        """Whether every sample 0..N of the running trial has been commanded, with no gap."""
        return self._next_k == self.reference.n_samples and not self.missing_samples

    @property
    def gains_pending(self):
        """Whether new gains wait for the next trial boundary."""
        return self._pending_gains is not None

    def set_gains(self, gains):
        """Schedule new gains for the next trial boundary (now, if no trial is running)."""
        if self.in_trial:
            self._pending_gains = gains
        else:
            self.gains = gains

    def _swap_pending_gains(self):
        """At a trial's start: the scheduled gains, if any, become ``self.gains``."""
        if self._pending_gains is not None:
            self.gains = self._pending_gains
            self._pending_gains = None

    def _check_order(self, k, allow_gap):
        """Raise IlcValueError unless ``k`` is the awaited sample (or, with a gap, a later one)."""
        if k != self._next_k:
            if self._next_k is None:
                raise IlcValueError('no trial is running')
            if not (allow_gap and self._next_k < k < self.reference.n_samples):
                raise IlcValueError(f'sample {k} out of order: expected sample {self._next_k}')

    def _advance(self, k):
        """Record that sample ``k`` was answered (counting any samples skipped before it)."""
        if k != self._next_k:
            self.missing_samples += k - self._next_k
        self._next_k = k + 1
