"""The interface of a feedforward learning law: what a controller calls after each trial.

A law maps the feedforward a trial ran with and what the trial measured to the feedforward of
the next trial::

    H_next = law.update(H, record)

``H`` has shape (n_samples, n) (N m for a joint-space arm); ``record`` offers at least ``e`` and
``de``, the position and velocity errors ``q_d - q``, ``dq_d - dq`` at samples 0..N (same shape).
Laws keep no per-trial state (what they learned is H), so a memory of H resumes any of them.
Implementations: :class:`ilc_ros.core.ilc.q_filter.PdQLaw`, :class:`NormOptimalLaw` (below);
the kuc1991 system's own law is ``kuc_update`` in its core.
"""

from typing import Protocol

import numpy as np

from ilc_ros.core.errors import IlcDimensionError


class FeedforwardLaw(Protocol):
    """A feedforward update law (see the module docstring)."""

    name: str

    def update(self, H, record):
        """Return the feedforward of the next trial, shape (n_samples, n)."""


class NormOptimalLaw:
    """Norm-optimal ILC of the feedforward of a joint-space arm under PD feedback.

    The error state is ``(e, de) = -(q - q_d, dq - dq_d)``, the model
    :class:`~ilc_ros.core.ilc.lifted.LtvModel` of the closed loop from the feedforward to that
    state, and the update ``H_{i+1}(k) = H_i(k) + du_k`` (k = 0..N-1; the last sample's torque
    is never applied, so ``H(N)`` keeps its value) with ``du`` from
    :class:`~ilc_ros.core.ilc.norm_optimal.NormOptimalSolver`.

    Parameters
    ----------
    solver : NormOptimalSolver
        Built on the law's model of the closed loop with its weights.

    Attributes
    ----------
    last : dict
        Figures of the last update: ``cost`` (``||e_i||_Q^2``), ``predicted_cost``
        (``||e_{i+1}||_Q^2`` predicted by the model), ``step_cost`` (``||du||_R^2``).
    """

    name = 'norm_optimal'

    def __init__(self, solver):
        self.solver = solver
        self.last = {}

    def update(self, H, record):
        """Return ``H + du`` for the trial's errors (see the class docstring)."""
        H = np.asarray(H, dtype=float)
        N = self.solver.model.n_steps
        if H.shape != record.e.shape or H.shape != record.de.shape or H.shape[0] != N + 1:
            raise IlcDimensionError(f'H, e and de must have shape ({N + 1}, n); got {H.shape}, '
                                    f'{record.e.shape}, {record.de.shape}')
        e = np.hstack((record.e, record.de))
        du, e_next = self.solver.solve(e)
        self.last = {'cost': self.solver.cost(e), 'predicted_cost': self.solver.cost(e_next),
                     'step_cost': self.solver.cost(np.zeros_like(e), du)}
        out = H.copy()
        out[:N] += du
        return out
