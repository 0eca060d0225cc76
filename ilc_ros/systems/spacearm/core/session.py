"""Trials as the nodes run them, without ROS: the code the nodes and the batch run share.

The ``spacearm_plant`` node and :func:`.batch.run` build the plant with :func:`make_plant`; the
``spacearm_controller`` node and :func:`.batch.run` drive a :class:`ControllerSession`: it builds
the law from the controller's parameter values (its model, prior and gains), opens and writes
the memory, answers each sample (:meth:`ControllerSession.command`) while keeping what the
controller saw (:class:`TrialSignals`), and turns a closed trial into its iteration figures
(:meth:`ControllerSession.learn`). Both call the same methods in the same order on the same
float64 numbers, so a lockstep ROS run reproduces the batch run's figures to rounding.

**What the controller knows.** The geometry (reach, mount, wheels; ``reach`` in its own table)
and a prior derived from its ``arm_mass`` row: :meth:`~.model.SpaceArmParams.nominal`, i.e. no
payload, the arm 10 % light, the base inertia 10 % high, the base centre of mass at the frame
origin. It never sees the payload or the true inertias.

**Truth for the diagnostics.** The Lyapunov function ``V = 1/2 s^T M s + 1/2 theta~^T Gamma^-1
theta~``, the parameter error and the model torque error ``||Y_d (theta_hat - theta)|| /
||Y_d theta||`` need the true parameters ``theta``. They are simulation diagnostics: the
session gets the true system only through :meth:`ControllerSession.set_truth` (the node reads
it from the plant node's parameters, :data:`TRUTH_PARAMS`; the batch run from the plant's
settings, through the same :func:`true_system`) and uses it in the figures and the monitor
only, never in the law. Without it those figures are left out.
"""

import numpy as np

from ilc_ros.core.errors import IlcConfigError, MemoryFileError
from ilc_ros.core.joint_space import memory as kuc_memory
from ilc_ros.core.joint_space.controller import JointGains
from ilc_ros.core.joint_space.metrics import record_metrics as kuc_record_metrics
from ilc_ros.systems.spacearm.core import memory as adaptive_memory
from ilc_ros.systems.spacearm.core.controllers import (
    AdaptiveGains, LyapunovMonitor, SpaceArmAdaptiveController, SpaceArmIlcController)
from ilc_ros.systems.spacearm.core.convergence import sampled_rate
from ilc_ros.systems.spacearm.core.metrics import (adaptive_metrics, attitude_angles,
                                                   model_torque_error)
from ilc_ros.systems.spacearm.core.model import SpaceArmParams
from ilc_ros.systems.spacearm.core.plant import SpaceArmPlant
from ilc_ros.systems.spacearm.core.reduced import parameters_of, SpaceArmControlModel
from ilc_ros.systems.spacearm.core.trajectory import sample_reference

#: The plant parameters that define the true system (read by the controller node for the
#: diagnostics, from the plant node's parameter service).
TRUTH_PARAMS = ('n_links', 'reach', 'arm_mass', 'payload_mass', 'arm_torque_limit',
                'wheel_torque_limit', 'wheel_speed_limit')
TORQUE_ERROR_STRIDE = 10       # samples between evaluations of the model torque error


def true_system(plant_values):
    """Return the true :class:`~.model.SpaceArmParams` of the plant's parameter values."""
    p = plant_values
    return SpaceArmParams.default(
        int(p['n_links']), reach=float(p['reach']), arm_mass=float(p['arm_mass']),
        payload_mass=float(p['payload_mass']), arm_torque_limit=float(p['arm_torque_limit']),
        wheel_torque_limit=float(p['wheel_torque_limit']),
        wheel_speed_limit=float(p['wheel_speed_limit']))


def plant_reference(plant_values):
    """Return the sampled desired ``y`` (attitude held at identity, then the arm)."""
    p = plant_values
    return sample_reference(int(p['n_links']), p['trajectory'], float(p['t_f']),
                            float(p['dt']), tuple(p['arm_start']), tuple(p['arm_delta']))


def make_plant(plant_values):
    """Return ``(SpaceArmPlant, Reference)`` of the plant's parameter values."""
    p = plant_values
    plant = SpaceArmPlant(true_system(p), float(p['dt']), int(p['substeps']))
    return plant, plant_reference(p)


def model_system(controller_values):
    """Return the geometry the controller knows; its prior is ``.nominal()`` of it."""
    c = controller_values
    return SpaceArmParams.default(int(c['n_links']), reach=float(c['reach']),
                                  arm_mass=float(c['arm_mass']))


def _per_joint(values, n):
    values = [float(v) for v in values]
    return values * n if len(values) == 1 else values


def adaptive_gains(controller_values):
    """Return the :class:`AdaptiveGains` of the controller's values (adapt: ``adaptive``)."""
    c = controller_values
    n = int(c['n_links'])
    return AdaptiveGains.create(
        Lambda=c['Lambda'], KD=[float(c['KD_attitude'])] * 3 + _per_joint(c['KD_arm'], n),
        gamma=c['gamma'], adapt=c['controller'] == 'adaptive',
        estimate_limit=float(c['estimate_limit']), n_links=n, leakage=float(c['leakage']))


def ilc_gains(controller_values):
    """Return the Kuc-Nam-Lee :class:`JointGains` (n + 3 channels) of the controller's values."""
    c = controller_values
    return JointGains.create(K=c['K'], L=c['L'], beta=c['beta'], shift=c['shift'],
                             n=int(c['n_links']) + 3)


class TrialSignals:
    """What the controller saw in one trial (rows: samples k = 0..N; NaN where none came).

    Attributes
    ----------
    arm_q : ndarray, shape (N + 1, n)
        Arm joint positions (rad).
    quaternion : ndarray, shape (N + 1, 4)
        Base attitude (x, y, z, w).
    wheel_rate : ndarray, shape (N + 1, 3)
        Wheel rates relative to the base (rad/s).
    reported : ndarray, shape (N + 1, n + 3)
        The effort each sample reports: the torque the plant applied over the sample before
        (N m; 0 at k = 0).
    commanded : ndarray, shape (N + 1, n + 3)
        The controller's answer to each sample (N m; the last one is never applied).
    """

    def __init__(self, n_samples, n_links):
        n = int(n_links)
        self.n_links = n
        self.arm_q = np.full((n_samples, n), np.nan)
        self.quaternion = np.full((n_samples, 4), np.nan)
        self.wheel_rate = np.full((n_samples, 3), np.nan)
        self.reported = np.full((n_samples, n + 3), np.nan)
        self.commanded = np.full((n_samples, n + 3), np.nan)

    def add(self, k, q_meas, dq_meas, reported, commanded):
        """Keep sample k: the measurement, the effort it reports and the answer to it."""
        n = self.n_links
        self.arm_q[k] = q_meas[:n]
        self.quaternion[k] = q_meas[n + 3:]
        self.wheel_rate[k] = dq_meas[n:n + 3]
        self.reported[k] = reported
        self.commanded[k] = commanded

    @property
    def applied(self):
        """Torques applied over the samples 0..N-1 (N m), shape (N, n + 3)."""
        return self.reported[1:]


def tracking_figures(signals, reference):
    """Tracking figures of one trial from what the controller saw.

    Parameters
    ----------
    signals : TrialSignals
        What the controller saw and answered.
    reference : Reference
        Desired ``y`` (attitude channels first, then the arm).

    Returns
    -------
    dict
        ``rms_arm_error`` (rad, per joint), ``rms_arm_error_total`` (rad, over joints and
        samples), ``max_arm_error`` (rad), ``rms_attitude_error`` and ``max_attitude_error``
        (rad, rotation angle from the initial attitude), ``peak_wheel_speed`` (rad/s, per
        wheel), ``peak_arm_torque`` and ``peak_wheel_torque`` (N m, applied, per joint and
        wheel), ``limited_samples`` (samples whose applied torque differs from the command: the
        plant's torque or wheel speed limits acted).
    """
    n = signals.n_links
    err = signals.arm_q - reference.q[:, 3:]
    angle = attitude_angles(signals.quaternion)
    applied = signals.applied
    limited = np.any(applied != signals.commanded[:-1], axis=1)
    return {
        'rms_arm_error': np.sqrt(np.mean(err ** 2, axis=0)),
        'rms_arm_error_total': float(np.sqrt(np.mean(err ** 2))),
        'max_arm_error': float(np.abs(err).max()),
        'rms_attitude_error': float(np.sqrt(np.mean(angle ** 2))),
        'max_attitude_error': float(angle.max()),
        'peak_wheel_speed': np.abs(signals.wheel_rate).max(axis=0),
        'peak_arm_torque': np.abs(applied[:, :n]).max(axis=0),
        'peak_wheel_torque': np.abs(applied[:, n:]).max(axis=0),
        'limited_samples': int(limited.sum()),
    }


class ControllerSession:
    """The controller of the node, its memory and its figures, from its parameter values.

    Parameters
    ----------
    values : dict
        The controller's parameter values (:data:`~.settings.CONTROLLER_PARAMS`).
    truth : SpaceArmParams, optional
        The true system, for the diagnostics only (see the module docstring).

    Raises
    ------
    IlcConfigError
        Values the core rejects (gains, per-joint lengths).
    """

    def __init__(self, values, truth=None):
        self.values = dict(values)
        self.kind = values['controller']
        self.ilc = self.kind == 'ilc'
        self.n_links = int(values['n_links'])
        self.system = model_system(values)
        formulation = 'reduced' if self.ilc else values['formulation']
        self.model = SpaceArmControlModel(self.system, formulation)
        self.measured_base = self.model.formulation == 'measured_base'
        self.gains = ilc_gains(values) if self.ilc else adaptive_gains(values)
        self.theta_nominal = None
        if not self.ilc:
            self.theta_nominal = parameters_of(self.system.nominal(), self.model.layout)
        self.joint_names = tuple(self.system.joint_names)
        self.channel_names = tuple(self.model.coordinate_names[self.model.controlled])
        self.true_params = None
        self.theta_true = None
        self.ctrl = None
        self.signals = None
        self.closed_signals = None
        self._monitor_pending = False
        if truth is not None:
            self.set_truth(truth)

    # --- truth (diagnostics only) -----------------------------------------------------------

    def set_truth(self, params):
        """Give the true system for the diagnostics; the monitor starts at the next trial."""
        if params.n_links != self.n_links:
            raise IlcConfigError(f'the true system has {params.n_links} arm joints; the '
                                 f'controller {self.n_links}')
        self.true_params = params
        if not self.ilc:
            self.theta_true = parameters_of(params, self.model.layout)
        self._monitor_pending = True
        self._attach_monitor()

    def _monitor(self):
        if self.ilc or not self.values['monitor'] or self.theta_true is None:
            return None
        g = self.gains
        gamma = g.gamma_vector(self.model.layout) if g.adapt else np.zeros(self.theta_true.size)
        return LyapunovMonitor(self.model, self.theta_true, gamma)

    def _attach_monitor(self):
        if self._monitor_pending and self.ctrl is not None and not self.ctrl.in_trial:
            if not self.ilc:
                self.ctrl.monitor = self._monitor()
            self._monitor_pending = False

    # --- memory ---------------------------------------------------------------------------

    def new_memory(self, reference):
        """Return an empty memory: nominal estimates (model-based) or H = 0 (ilc)."""
        if self.ilc:
            return kuc_memory.LearningMemory.empty(reference, self.channel_names)
        return adaptive_memory.AdaptiveMemory.empty(reference, self.model, self.theta_nominal,
                                                    self.kind)

    def load_memory(self, path):
        """Read a memory file of this controller's kind (MemoryFileError if unusable)."""
        if self.ilc:
            try:
                return kuc_memory.load_memory(path)
            except MemoryFileError as exc:
                raise MemoryFileError(f'{exc} (the ilc controller needs an H memory)') from None
        return adaptive_memory.load_memory(path)

    def save_memory(self, memory, path):
        """Write the memory atomically."""
        (kuc_memory if self.ilc else adaptive_memory).save_memory(memory, path)

    def make_controller(self, reference, memory):
        """Build the law for ``reference``, resuming from ``memory`` (MemoryFileError if unfit)."""
        if reference.n_joints != self.model.ny:
            raise IlcConfigError(f'the reference has {reference.n_joints} channels; this '
                                 f'controller controls {self.model.ny} (attitude 3 + arm '
                                 f'{self.n_links})')
        if self.ilc:
            memory.check_compatible(reference, self.channel_names)
            H = memory.H if memory.n_completed else None
            self.ctrl = SpaceArmIlcController(reference, self.model, self.gains, H=H,
                                              iteration=memory.iteration)
        else:
            memory.check_compatible(reference, self.model, self.kind)
            if memory.theta_nominal.shape != self.theta_nominal.shape or not np.allclose(
                    memory.theta_nominal, self.theta_nominal, rtol=1e-12, atol=0.0):
                raise MemoryFileError('memory belongs to another experiment: its prior '
                                      "(nominal parameters) differs from this controller's "
                                      '(reach, arm_mass)')
            self.ctrl = SpaceArmAdaptiveController(
                reference, self.model, self.gains, self.theta_nominal, theta=memory.theta,
                iteration=memory.iteration, monitor=self._monitor())
        self._monitor_pending = False
        return self.ctrl

    def sampled_rate(self, reference):
        """``lambda_max(M^-1 K_D) dt`` of the model-based law along ``reference`` (None: ilc)."""
        if self.ilc:
            return None
        model, theta = self.model, self.theta_nominal
        if model.formulation != 'reduced':       # the same channels y, on the reduced model
            model = SpaceArmControlModel(self.system, 'reduced')
            theta = parameters_of(self.system.nominal(), model.layout)
        return sampled_rate(model, theta, reference, self.gains.KD)

    # --- samples --------------------------------------------------------------------------

    def command(self, k, q_meas, dq_meas, reported, base_velocity=None, allow_gap=False):
        """Answer sample k; keep what was seen. Returns the effort ``[arm, wheels]`` (N m).

        Parameters
        ----------
        k : int
            Sample index in the running trial.
        q_meas, dq_meas : ndarray, shapes (n + 7,), (n + 6,)
            The measurement (:meth:`~.plant.SpaceArmPlant.measurement` layout).
        reported : ndarray, shape (n + 3,)
            The effort the sample reports (torque applied over the sample before, N m).
        base_velocity : ndarray, shape (3,), optional
            Base linear velocity, base frame (m/s); only the measured_base formulation uses it.
        allow_gap : bool
            Accept a later sample than the awaited one (the trial is then not learned from).

        Raises
        ------
        IlcValueError
            From the law: a runaway adaptation (:class:`~.controllers.AdaptationRunaway`), a
            non-finite effort, the attitude at the Euler singularity. The trial must stop.
        """
        ctrl = self.ctrl
        if ctrl.next_sample == 0:
            self.signals = TrialSignals(ctrl.reference.n_samples, self.n_links)
        effort = ctrl.command(k, q_meas, dq_meas, allow_gap=allow_gap,
                              base_velocity=base_velocity)
        self.signals.add(k, q_meas, dq_meas, reported, effort)
        if ctrl.trial_ended:
            self.closed_signals = self.signals
        return effort

    # --- learning -------------------------------------------------------------------------

    def learn(self, record, memory, update=True, keep_last=0):
        """Learn from a closed trial: update the law and the memory; return the figures.

        Parameters
        ----------
        record
            ``close_trial()`` of the law.
        memory : AdaptiveMemory or LearningMemory
            Appended to (the caller saves it).
        update : bool
            Carry what was learned into the next trial (``learning_enabled``).
        keep_last : int
            Keep per-trial arrays of only the last that many trials (0: all).

        Returns
        -------
        dict
            :meth:`figures` of the trial.
        """
        figures = self.figures(record, self.closed_signals)
        figures['learned'] = bool(update)
        if self.ilc:
            kuc = kuc_record_metrics(record, np.full(self.model.ny, np.inf))
            H_next = self.ctrl.learn(record, update=update)
            memory.append(record, kuc, H_next, keep_last)
        else:
            theta_next = self.ctrl.learn(record, update=update)
            memory.append(record, theta_next, keep_last)
        self._attach_monitor()
        return figures

    def figures(self, record, signals):
        """Return the iteration figures of a closed trial.

        Every controller: :func:`tracking_figures` and ``controller``. ``ilc``: ``sum_H2`` and
        ``sum_Te2`` per channel (N^2 m^2, Kuc-Nam-Lee Fig. 4) and ``rms_e`` per channel (rad).
        ``adaptive`` and ``computed_torque``: :func:`~.metrics.adaptive_metrics` (``rms_s``,
        ``theta_change``, ``theta_max_abs``, ``theta_excess``, ``bounded``), and with the
        truth ``theta_error``, ``model_torque_error``, the V figures and ``V`` itself (J, one
        value per sample).
        """
        reference = self.ctrl.reference
        out = {'controller': self.kind}
        out.update(tracking_figures(signals, reference))
        if self.ilc:
            kuc = kuc_record_metrics(record, np.full(self.model.ny, np.inf))
            out.update(rms_e=kuc['rms_e'], sum_H2=kuc['sum_H2'], sum_Te2=kuc['sum_Te2'])
            return out
        out.update(adaptive_metrics(record, self.theta_true, self.gains.estimate_limit,
                                    self.theta_nominal, self.ctrl.group_scale))
        if self.theta_true is not None:
            out['model_torque_error'] = model_torque_error(
                self.model, reference, record.theta_end, self.theta_true, TORQUE_ERROR_STRIDE,
                record.base_velocity, record.base_acceleration)
        if record.V is not None:
            out['V'] = np.asarray(record.V, dtype=float)
        return out
