"""The learning laws the kuc1991 system can run, and the model the model-based ones use.

``law`` (a parameter of the controller) selects:

* ``kuc``: the paper's ``H^{i+1}(k) = H^i(k) + beta T_e^i(k + shift)``
  (:func:`~ilc_ros.systems.kuc1991.core.law.kuc_update`);
* ``norm_optimal``: :class:`ilc_ros.core.ilc.laws.NormOptimalLaw` on the lifted closed loop (PD
  feedback K, L plus the feedforward) of the law's PUMA 560 model, linearised along the
  desired trajectory (:func:`ilc_ros.core.ilc.lifted.manipulator_closed_loop`), with the
  weights ``noilc_q_e``, ``noilc_q_de``, ``noilc_r``;
* ``pd_q``: :class:`ilc_ros.core.ilc.q_filter.PdQLaw` with ``pdq_kp``, ``pdq_kd``, ``shift`` and
  a zero-phase Butterworth Q-filter (``pdq_cutoff``, ``pdq_order``).

The law's model is the nominal arm (no payload) with every inertial parameter scaled by
``1 + model_error`` (:func:`law_params`), integrated like the plant with one RK4 step per sample
(the plant's default ``substeps``).
"""

import dataclasses
from dataclasses import dataclass

import numpy as np

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.models.puma560 import build_model, LinkInertia, PUMA560_KUC
from ilc_ros.core.params import check_value

LAWS = ('kuc', 'norm_optimal', 'pd_q')
#: The controller parameters that configure the laws (besides K, L, beta, shift).
LAW_PARAMS = ('law', 'model_error', 'noilc_q_e', 'noilc_q_de', 'noilc_r', 'pdq_kp', 'pdq_kd',
              'pdq_cutoff', 'pdq_order')


def _table():
    from ilc_ros.systems.kuc1991.params import CONTROLLER_PARAMS
    return {s.name: s for s in CONTROLLER_PARAMS}


def law_params(model_error=0.0, params=PUMA560_KUC):
    """Return the arm's parameters with every inertial parameter scaled by ``1 + model_error``.

    Scaled: each link's mass and its rotational inertia about the centre of mass (the centre of
    mass stays where it is, so the first moments scale too), and each rotor's armature. Kept:
    the kinematics (Table I), gravity, the torque limits. So ``D``, ``B`` and ``G`` of the law's
    model are ``1 + model_error`` times the plant's (without payload).
    """
    s = 1.0 + float(model_error)
    if not s > 0.0:
        raise IlcConfigError(f'model_error must be > -1; got {model_error}')
    links = tuple(LinkInertia(link.mass * s, link.com, tuple(i * s for i in link.inertia_diag))
                  for link in params.links)
    return dataclasses.replace(params, links=links,
                               armature=tuple(a * s for a in params.armature))


def law_model(model_error=0.0):
    """Return the Pinocchio model the model-based laws assume (no payload)."""
    return build_model(0.0, law_params(model_error))


@dataclass(frozen=True)
class LawSettings:
    """The law and its parameters (the controller parameters of :data:`LAW_PARAMS`)."""

    law: str = 'kuc'
    model_error: float = 0.0
    noilc_q_e: tuple = (1.0e4, 4.0e4, 1.0e4)
    noilc_q_de: tuple = (900.0, 4900.0, 900.0)
    noilc_r: tuple = (0.01, 0.01, 0.01)
    pdq_kp: tuple = (60.0, 120.0, 60.0)
    pdq_kd: tuple = (18.0, 42.0, 18.0)
    pdq_cutoff: float = 10.0
    pdq_order: int = 2

    @classmethod
    def from_params(cls, values, n=3):
        """Build from parameter values (``{name: value}``); IlcConfigError names a bad one."""
        table = _table()
        out = {}
        for name in LAW_PARAMS:
            spec = table[name]
            value = values.get(name, spec.default)
            length = None
            if isinstance(spec.default, list):
                value = [float(v) for v in np.asarray(value, dtype=float).reshape(-1)]
                length = n
            elif isinstance(spec.default, float) and isinstance(value, int) \
                    and not isinstance(value, bool):
                value = float(value)
            reason = check_value(spec, value, length=length)
            if reason:
                raise IlcConfigError(reason)
            out[name] = tuple(value) if isinstance(value, list) else value
        return cls(**out)

    def as_dict(self):
        """Return the settings as plain values (lists for vectors)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self.__dict__.items()}

    def build(self, reference, gains):
        """Return the law object for ``reference`` under ``gains``, or None for ``kuc``.

        ``kuc`` is the controller's built-in update (None keeps it). The norm-optimal law's
        linearisation and Riccati gains are computed here, once (about half a second).
        """
        if self.law == 'kuc':
            return None
        if self.law == 'pd_q':
            from ilc_ros.core.ilc.q_filter import PdQLaw
            return PdQLaw(self.pdq_kp, self.pdq_kd, gains.shift, self.q_filter(reference.dt))
        if self.law == 'norm_optimal':
            from ilc_ros.core.ilc.laws import NormOptimalLaw
            from ilc_ros.core.ilc.norm_optimal import NormOptimalSolver
            model = self.linear_model(reference, gains)
            return NormOptimalLaw(NormOptimalSolver(model, self.noilc_q_e + self.noilc_q_de,
                                                    self.noilc_r))
        raise IlcConfigError(f'law must be one of {list(LAWS)}; got {self.law!r}')

    def q_filter(self, dt):
        """Return pd_q's zero-phase Q-filter for sample period ``dt``."""
        from ilc_ros.core.ilc.q_filter import ZeroPhaseLowpass
        return ZeroPhaseLowpass(self.pdq_cutoff, dt, self.pdq_order)

    def linear_model(self, reference, gains):
        """Return the law's lifted closed-loop model along ``reference`` (an LtvModel)."""
        from ilc_ros.core.ilc.lifted import manipulator_closed_loop, nominal_torque
        model = law_model(self.model_error)
        tau = nominal_torque(model, reference.q, reference.dq, reference.ddq)
        return manipulator_closed_loop(model, reference.q, reference.dq, tau, reference.dt,
                                       gains.K, gains.L)


def law_figures(law):
    """Per-iteration figures of a law's last update (norm_optimal: its costs; else none)."""
    last = getattr(law, 'last', None)
    if not last:
        return {}
    return {f'noilc_{name}': float(value) for name, value in last.items()}


class BackgroundLaw:
    """A law built in a worker thread (the norm-optimal precomputation takes about a second).

    The controller node must answer the first sample of the first trial at once; the law is
    needed only after that trial. :meth:`update` waits for the build to finish. The numbers are
    those of a build in the calling thread (the same operations in the same order).

    Parameters
    ----------
    build : callable
        Returns the law; runs in the thread.
    name : str
        The law's name (for messages before it exists).
    """

    def __init__(self, build, name):
        import threading
        self.name = name
        self._law = None
        self._error = None
        self._thread = threading.Thread(target=self._run, args=(build,), daemon=True,
                                        name=f'build-{name}-law')
        self._thread.start()

    def _run(self, build):
        try:
            self._law = build()
        except (IlcConfigError, ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            self._error = exc

    @property
    def ready(self):
        """Whether the build has finished (successfully or not)."""
        return not self._thread.is_alive()

    @property
    def law(self):
        """Return the law, waiting for the build (IlcConfigError if it failed)."""
        self._thread.join()
        if self._error is not None:
            raise IlcConfigError(f'building the {self.name} law failed: {self._error}')
        return self._law

    @property
    def last(self):
        """Figures of the law's last update (see the law)."""
        return getattr(self.law, 'last', {})

    def update(self, H, record):
        """Wait for the law, then update."""
        return self.law.update(H, record)


def pd_q_report(settings, reference, gains):
    """Evaluate pd_q's monotone-convergence conditions on the law's model (several seconds).

    A module-level function, so a controller can run it in a worker process (it is Python-heavy
    and would hold the interpreter lock of the node's own process for seconds).

    Returns
    -------
    QFilterReport
    """
    from ilc_ros.core.ilc.q_filter import check_pd_q
    model = settings.linear_model(reference, gains)
    return check_pd_q(model, settings.pdq_kp, settings.pdq_kd, gains.shift,
                      settings.q_filter(reference.dt))


def pd_q_worker(sender, settings, reference, gains):
    """Body of a check process: send ``('report', QFilterReport)`` or ``('error', text)``.

    Module-level (not in the node's ``__main__``), so the ``spawn`` start method can find it.
    """
    try:
        outcome = ('report', pd_q_report(settings, reference, gains))
    except (IlcConfigError, ValueError, ArithmeticError) as exc:
        outcome = ('error', repr(exc))
    sender.send(outcome)
    sender.close()
