"""The learning laws of the joint-space controller, and the model the model-based ones use.

``law`` (a parameter of every joint-space controller) selects:

* ``kuc``: Kuc, Nam and Lee's ``H^{i+1}(k) = H^i(k) + beta T_e^i(k + shift)``
  (:func:`~ilc_ros.core.joint_space.controller.kuc_update`);
* ``norm_optimal``: :class:`ilc_ros.core.ilc.laws.NormOptimalLaw` on the lifted closed loop (PD
  feedback K, L plus the feedforward) of the law's model of the arm, linearised along the
  desired trajectory (:func:`ilc_ros.core.ilc.lifted.manipulator_closed_loop`), with the
  weights ``noilc_q_e``, ``noilc_q_de``, ``noilc_r``;
* ``pd_q``: :class:`ilc_ros.core.ilc.q_filter.PdQLaw` with ``pdq_kp``, ``pdq_kd``, ``shift`` and
  a zero-phase Butterworth Q-filter (``pdq_cutoff``, ``pdq_order``).

The law's model is the system's nominal arm (a Pinocchio model, no payload) with every inertial
parameter scaled by ``1 + model_error`` (:func:`scaled_model`), integrated like the plant with
one RK4 step per sample (the plants' default ``substeps``).

The vector settings may be left empty (``()``): they are then derived from the gains as the
kuc1991 defaults are, ``noilc_q_e = K^2``, ``noilc_q_de = L^2``, ``noilc_r = 0.01``,
``pdq_kp = beta K``, ``pdq_kd = beta L`` (:meth:`LawSettings.resolved`).
"""

import dataclasses
from dataclasses import dataclass
import multiprocessing
import multiprocessing.connection
import multiprocessing.popen_forkserver  # noqa: F401 -- imported at start-up, not at a check
import os
import threading

import numpy as np
import pinocchio as pin

from ilc_ros.core.errors import IlcConfigError
from ilc_ros.core.params import check_value, ParamSpec

LAWS = ('kuc', 'norm_optimal', 'pd_q')
#: The controller parameters that configure the laws (besides K, L, beta, shift).
LAW_PARAMS = ('law', 'model_error', 'noilc_q_e', 'noilc_q_de', 'noilc_r', 'pdq_kp', 'pdq_kd',
              'pdq_cutoff', 'pdq_order')
_VECTORS = ('noilc_q_e', 'noilc_q_de', 'noilc_r', 'pdq_kp', 'pdq_kd')


def law_rows(defaults=None, length=None, model='the arm', model_note=''):
    """Return the parameter rows of :data:`LAW_PARAMS` (defaults: ``defaults`` over the base).

    Parameters
    ----------
    defaults : dict, optional
        Default values by name; vectors not given default to ``[]`` (derived from the gains).
    length : int or None
        Fixed number of joints of the vector rows (None: checked against the joint list).
    model : str
        What the law's model is a model of (for the descriptions).
    model_note : str
        A sentence appended to ``model_error``'s description.
    """
    d = {'law': 'kuc', 'model_error': 0.0, 'pdq_cutoff': 10.0, 'pdq_order': 2,
         **{name: [] for name in _VECTORS}, **(defaults or {})}
    derived = ' Unset: derived from the gains ({}).'

    def vector(name, text, note, **checks):
        value = list(d[name])
        return ParamSpec(name, value, text + derived.format(note), length=length,
                         element_kind=None if value else float, **checks)
    return (
        ParamSpec('law', d['law'],
                  'Learning law: kuc (Kuc-Nam-Lee: H += beta T_e(k + shift)), norm_optimal '
                  '(Amann-Owens-Rogers norm-optimal ILC on the lifted closed loop linearised '
                  'along the reference) or pd_q (Q-filtered PD-type ILC). The feedback '
                  'T_e = K e + L de is the same for all three.', choices=LAWS),
        ParamSpec('model_error', float(d['model_error']),
                  f'Relative error of the model of {model} the law uses (norm_optimal"s lifted '
                  "model, pd_q's convergence check; the kuc law uses none): every link mass and "
                  'rotational inertia (about the centre of mass, which stays where it is) and '
                  'every armature are scaled by (1 + model_error); kinematics, gravity and '
                  'limits stay exact. 0.2: the law assumes a 20 % heavier arm.' + model_note,
                  low=-0.5, high=1.0),
        vector('noilc_q_e', 'norm_optimal: weight Q of the position error per joint (1/rad^2) '
               'at every sample 1..N in ||e||_Q^2 + ||dH||_R^2, >= 0. K^2: an error costs what '
               'the squared feedback torque K e would.', 'K^2', low=0.0),
        vector('noilc_q_de', 'norm_optimal: weight Q of the velocity error per joint '
               '(s^2/rad^2), >= 0.', 'L^2', low=0.0),
        vector('noilc_r', 'norm_optimal: weight R of the change of the feedforward between '
               'trials per joint (1/(N m)^2), > 0: the trade-off; smaller learns faster and '
               'trusts the model more.', '0.01', positive_elements=True),
        vector('pdq_kp', 'pd_q: learning gain on the position error e(k + shift) per joint '
               '(N m/rad), >= 0.', 'beta K', low=0.0),
        vector('pdq_kd', 'pd_q: learning gain on the velocity error de(k + shift) per joint '
               '(N m s/rad), >= 0.', 'beta L', low=0.0),
        ParamSpec('pdq_cutoff', float(d['pdq_cutoff']),
                  'pd_q: cutoff of the Q-filter (Hz), a Butterworth low-pass run forward and '
                  'backward (zero phase, -6 dB here); below the Nyquist frequency 1/(2 dt).',
                  low=0.0, open_low=True, high=1.0e6),
        ParamSpec('pdq_order', int(d['pdq_order']),
                  'pd_q: order of the one-way Butterworth Q-filter.', low=1, high=8),
    )


_ROWS = {row.name: row for row in law_rows()}


def scaled_model(model, model_error=0.0):
    """Return a copy of ``model`` with every inertial parameter scaled by ``1 + model_error``.

    Scaled: each body's mass and its rotational inertia about its centre of mass (the centre of
    mass stays where it is, so the first moments scale too), and each joint's armature. Kept:
    the kinematics, gravity, the limits. So ``D``, ``B`` and ``G`` of the scaled model are
    ``1 + model_error`` times the model's.
    """
    s = 1.0 + float(model_error)
    if not s > 0.0:
        raise IlcConfigError(f'model_error must be > -1; got {model_error}')
    out = model.copy()
    for i in range(1, out.njoints):
        inertia = out.inertias[i]
        out.inertias[i] = pin.Inertia(inertia.mass * s, inertia.lever.copy(),
                                      inertia.inertia * s)
    out.armature = np.asarray(model.armature, dtype=float) * s
    return out


@dataclass(frozen=True)
class LawSettings:
    """The law and its parameters (the controller parameters of :data:`LAW_PARAMS`).

    Vector fields left empty are derived from the gains (:meth:`resolved`).
    """

    law: str = 'kuc'
    model_error: float = 0.0
    noilc_q_e: tuple = ()
    noilc_q_de: tuple = ()
    noilc_r: tuple = ()
    pdq_kp: tuple = ()
    pdq_kd: tuple = ()
    pdq_cutoff: float = 10.0
    pdq_order: int = 2

    @classmethod
    def from_params(cls, values, n=3):
        """Build from parameter values (``{name: value}``); IlcConfigError names a bad one."""
        out = {}
        for name in LAW_PARAMS:
            spec = _ROWS[name]
            value = values.get(name, spec.default)
            length = None
            if isinstance(spec.default, list):
                value = [float(v) for v in np.asarray(value, dtype=float).reshape(-1)]
                length = n if value else None
            elif isinstance(spec.default, float) and isinstance(value, int) \
                    and not isinstance(value, bool):
                value = float(value)
            reason = check_value(spec, value, length=length)
            if reason:
                raise IlcConfigError(reason)
            out[name] = tuple(value) if isinstance(value, list) else value
        return cls(**out)

    def resolved(self, gains):
        """Return these settings with every empty vector derived from ``gains``."""
        derived = {'noilc_q_e': gains.K ** 2, 'noilc_q_de': gains.L ** 2,
                   'noilc_r': np.full(gains.n_joints, 0.01), 'pdq_kp': gains.beta * gains.K,
                   'pdq_kd': gains.beta * gains.L}
        changes = {name: tuple(float(v) for v in derived[name])
                   for name in _VECTORS if not getattr(self, name)}
        for name in _VECTORS:
            given = getattr(self, name)
            if given and len(given) != gains.n_joints:
                raise IlcConfigError(f'{name} has {len(given)} values; the controller has '
                                     f'{gains.n_joints} joints')
        return dataclasses.replace(self, **changes) if changes else self

    def as_dict(self):
        """Return the settings as plain values (lists for vectors)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self.__dict__.items()}

    def build(self, reference, gains, model):
        """Return the law object for ``reference`` under ``gains``, or None for ``kuc``.

        ``model``: the nominal Pinocchio model of the arm (scaled by ``model_error`` here).
        ``kuc`` is the controller's built-in update (None keeps it). The norm-optimal law's
        linearisation and Riccati gains are computed here, once (about half a second for the
        PUMA 560's 1200 samples).
        """
        if self.law == 'kuc':
            return None
        s = self.resolved(gains)
        if s.law == 'pd_q':
            from ilc_ros.core.ilc.q_filter import PdQLaw
            return PdQLaw(s.pdq_kp, s.pdq_kd, gains.shift, s.q_filter(reference.dt))
        if s.law == 'norm_optimal':
            from ilc_ros.core.ilc.laws import NormOptimalLaw
            from ilc_ros.core.ilc.norm_optimal import NormOptimalSolver
            lifted = s.linear_model(reference, gains, model)
            return NormOptimalLaw(NormOptimalSolver(lifted, s.noilc_q_e + s.noilc_q_de,
                                                    s.noilc_r))
        raise IlcConfigError(f'law must be one of {list(LAWS)}; got {self.law!r}')

    def q_filter(self, dt):
        """Return pd_q's zero-phase Q-filter for sample period ``dt``."""
        from ilc_ros.core.ilc.filters import ZeroPhaseLowpass
        return ZeroPhaseLowpass(self.pdq_cutoff, dt, self.pdq_order)

    def linear_model(self, reference, gains, model):
        """Return the law's lifted closed-loop model along ``reference`` (an LtvModel)."""
        from ilc_ros.core.ilc.lifted import manipulator_closed_loop, nominal_torque
        law_model = scaled_model(model, self.model_error)
        tau = nominal_torque(law_model, reference.q, reference.dq, reference.ddq)
        return manipulator_closed_loop(law_model, reference.q, reference.dq, tau, reference.dt,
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


def pd_q_report(settings, reference, gains, model):
    """Evaluate pd_q's monotone-convergence conditions on the law's model (several seconds).

    A module-level function, so a controller can run it in a worker process (it is Python-heavy
    and would hold the interpreter lock of the node's own process for seconds).

    Returns
    -------
    QFilterReport
    """
    from ilc_ros.core.ilc.q_filter import check_pd_q
    s = settings.resolved(gains)
    lifted = s.linear_model(reference, gains, model)
    return check_pd_q(lifted, s.pdq_kp, s.pdq_kd, gains.shift, s.q_filter(reference.dt))


def _lower_priority(nice=10):
    """Give the calling thread normal scheduling (not SCHED_FIFO) at nice >= ``nice``."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError):
        pass
    try:
        current = os.getpriority(os.PRIO_PROCESS, 0)    # this thread's, on Linux
        if current < nice:
            os.setpriority(os.PRIO_PROCESS, 0, nice)
    except (AttributeError, OSError):
        pass


def kuc_report(reference, gains, model):
    """Evaluate the Theorem of Kuc, Nam and Lee along the reference (about 1 s at 1 kHz, 6 s).

    Returns
    -------
    ConvergenceReport
    """
    from ilc_ros.core.joint_space.convergence import check_conditions
    return check_conditions(model, reference, gains)


def check_worker(sender, settings, reference, gains, model):
    """Body of a check process: send ``('report', report)`` or ``('error', text)``.

    Module-level (not in the node's ``__main__``), so a fresh process can find it.
    It leaves the CPU to the loop it was started beside: normal scheduling (not the SCHED_FIFO
    a realtime owner may have passed on) at a lower priority (nice 10).
    """
    _lower_priority()
    try:
        if settings.law == 'pd_q':
            outcome = ('report', pd_q_report(settings, reference, gains, model))
        else:
            outcome = ('report', kuc_report(reference, gains, model))
    except (IlcConfigError, ValueError, ArithmeticError) as exc:
        outcome = ('error', repr(exc))
    sender.send(outcome)
    sender.close()


@dataclass(frozen=True)
class ConvergenceOutcome:
    """A convergence report ready to publish: verdict, one line, values (JSON-able)."""

    law: str
    holds: object            # True, False, or None (no condition: norm_optimal's text)
    summary: str
    values: dict
    report: object = None    # the ConvergenceReport / QFilterReport, if any


class ConvergenceCheck:
    """The convergence conditions of a joint-space law for one reference, gains and model.

    ``kuc``: the Theorem of Kuc, Nam and Lee (:func:`~.convergence.check_conditions`; about
    1 s at 1 kHz for a 6 s reference). ``pd_q``: the lifted monotone-convergence check (several
    seconds of Python). Both run in a worker process (forked from a fork server, at a lower
    priority), so the process that owns the check keeps answering samples (a thread would hold
    its interpreter lock); :meth:`poll` returns the outcome once it is ready.
    ``norm_optimal``: no condition to check (its cost decrease holds for the model by
    construction); the outcome says so, at once.

    Parameters
    ----------
    settings : LawSettings
    reference : Reference
    gains : JointGains
    model : pinocchio.Model
        The nominal model (the law's model is it scaled by ``settings.model_error``).
    background : bool
        Run the check in a worker process (False: in this thread, at construction).
    """

    def __init__(self, settings, reference, gains, model, background=True):
        self.settings, self.gains = settings, gains
        self._outcome = None
        self._process = None
        self._receiver = None
        self._starter = None
        if settings.law == 'norm_optimal':
            text = ('norm-optimal ILC: ||e_(i+1)||_Q^2 + ||dH||_R^2 <= ||e_i||_Q^2 holds for the '
                    f"law's linearised model (model_error {settings.model_error:g}) by "
                    'construction (Amann, Owens, Rogers); the plant departs from it by its '
                    'nonlinearity, the payload and the model error: each iteration reports the '
                    'predicted and the measured cost (noilc_predicted_cost, noilc_cost of the '
                    'next)')
            values = settings.resolved(gains).as_dict()
            values.update(K=gains.K.tolist(), L=gains.L.tolist())
            self._outcome = ConvergenceOutcome(settings.law, None, text, values)
        elif background:
            self._start(settings, reference, gains, model)
        elif settings.law == 'pd_q':
            self._outcome = self._make_outcome(
                ('report', pd_q_report(settings, reference, gains, model)))
        else:
            self._outcome = self._make_outcome(('report', kuc_report(reference, gains, model)))

    def _start(self, settings, reference, gains, model):
        # A process, not a thread: the check is Python-heavy and would hold the interpreter
        # lock of the owner's process for a second or more. Forked from a fork server (a
        # clean process, started once per owner, that has imported the check's modules), not
        # from the owner (its DDS threads), and not spawned afresh (0.5 s of imports a check).
        context = multiprocessing.get_context('forkserver')
        context.set_forkserver_preload([__name__, 'ilc_ros.core.joint_space.convergence',
                                        'ilc_ros.core.ilc.q_filter'])
        self._receiver, sender = context.Pipe(duplex=False)
        process = self._process = context.Process(
            target=check_worker, daemon=True, name=f'{settings.law}-check',
            args=(sender, settings, reference, gains, model))

        def launch():
            # start() writes the pickled arguments into a pipe the new interpreter reads only
            # once it has imported what they need (0.5 s): a thread waits for that, not the
            # owner (its write releases the interpreter lock). The thread takes normal
            # scheduling at nice 10 first (on Linux both are per thread), so the fork server it
            # starts, and its imports, do not compete with a SCHED_FIFO owner's loop.
            _lower_priority()
            try:
                process.start()
            finally:
                sender.close()
        self._starter = threading.Thread(target=launch, daemon=True, name='check-start')
        self._starter.start()

    def _make_outcome(self, outcome):
        kind, report = outcome
        law = self.settings.law
        if kind == 'error':
            return ConvergenceOutcome(law, None, f'{law} convergence check failed: {report}',
                                      {'error': str(report)})
        gains = self.gains
        if law == 'pd_q':
            s = self.settings.resolved(gains)
            values = report.as_dict()
            values.update(kp=list(s.pdq_kp), kd=list(s.pdq_kd), shift=gains.shift,
                          model_error=s.model_error)
        else:
            values = report.as_dict()
            values.update(K=gains.K.tolist(), L=gains.L.tolist(), beta=gains.beta.tolist())
        return ConvergenceOutcome(law, report.holds, report.summary(), values, report)

    @property
    def running(self):
        """Whether a worker process is still computing."""
        return self._process is not None

    def poll(self):
        """Return the outcome once (a :class:`ConvergenceOutcome`), then None; None meanwhile."""
        if self._process is not None:
            try:
                ready = self._receiver.poll()
                raw = self._receiver.recv() if ready else None
            except (EOFError, OSError):
                ready, raw = True, ('error', f'the check process ended with exit code '
                                             f'{self._process.exitcode}')
            if not ready:
                return None
            self.stop()
            self._outcome = self._make_outcome(raw)
        outcome, self._outcome = self._outcome, None
        return outcome

    def stop(self):
        """End the worker process, if any (idempotent)."""
        if self._process is not None:
            process, self._process = self._process, None
            self._starter.join()
            self._receiver.close()
            if process.pid is None:        # it could not be started
                return
            if process.is_alive():
                process.terminate()
            process.join(timeout=2.0)
