"""The space manipulator experiment run in-process, without ROS: the reference for a ROS run.

The plant (:class:`~.plant.SpaceArmPlant`) and a controller (:mod:`.controllers`) are called in
the order a lockstep ROS run calls them: reset, ``begin_trial``, then per sample k = 0..N-1
``command(k, measurement)`` -> ``step(effort)``, the last sample N measured only, then
``finish_trial``. The payload is in the plant; the model-based controllers start from the
nominal parameters (:meth:`~.model.SpaceArmParams.nominal`) and never see the true ones (only
the diagnostics do: V and the parameter errors).

Two entry points:

* :func:`run` (the registry's batch run): from the parameter tables' settings, through the very
  code the nodes run (:mod:`.session`); returns the figures the controller node publishes.
  A lockstep ROS run equals it to rounding (``test/test_registry.py``).
* :func:`run_batch`: the study form on a :class:`SpaceArmExperiment` (plant-side figures such
  as the momentum drift; used by ``bench/bench_spacearm.py`` and the core tests).
"""

from dataclasses import dataclass, field
import os
import time

import numpy as np

from ilc_ros.core.errors import IlcConfigError, IlcValueError
from ilc_ros.core.joint_space import memory as kuc_memory
from ilc_ros.core.joint_space.controller import JointGains
from ilc_ros.core.joint_space.metrics import record_metrics as kuc_record_metrics
from ilc_ros.systems.spacearm.core import memory as adaptive_memory
from ilc_ros.systems.spacearm.core import session as sess
from ilc_ros.systems.spacearm.core.controllers import (
    AdaptiveGains, default_ilc_gains, LyapunovMonitor, SpaceArmAdaptiveController,
    SpaceArmIlcController)
from ilc_ros.systems.spacearm.core.metrics import (
    adaptive_metrics, model_torque_error, plant_metrics, TrialLog)
from ilc_ros.systems.spacearm.core.model import SpaceArmParams
from ilc_ros.systems.spacearm.core.plant import SpaceArmPlant
from ilc_ros.systems.spacearm.core.reduced import FORMULATIONS, parameters_of, \
    SpaceArmControlModel
from ilc_ros.systems.spacearm.core.trajectory import (
    DEFAULT_DELTA, DEFAULT_START, sample_reference, TRAJECTORIES)

CONTROLLERS = ('adaptive', 'computed_torque', 'ilc')


@dataclass(frozen=True)
class SpaceArmExperiment:
    """Settings of one experiment; the defaults are the documented example system.

    Attributes
    ----------
    controller : str
        ``'adaptive'``, ``'computed_torque'`` or ``'ilc'``.
    formulation : str
        ``'reduced'`` (the paper's) or ``'measured_base'`` (model-based controllers only).
    n_links : int
        Arm joints n.
    trajectory, t_f, dt, substeps
        Desired trajectory name, duration (s), sample period (s), RK steps per sample.
    arm_start, arm_delta : tuple
        Start and motion of the arm joints (rad), cycled over the joints.
    payload_mass : float
        The payload in the plant (kg); the controllers do not know it.
    n_iterations : int
        Trials.
    adaptive_gains : AdaptiveGains or None
        None: :meth:`AdaptiveGains.create` defaults for ``n_links``.
    ilc_gains : JointGains or None
        None: :func:`default_ilc_gains` (the PUMA 560 pattern).
    learning : bool
        Carry what is learned to the next trial (false: every trial from the same memory).
    monitor : bool
        Evaluate the Lyapunov function per sample (adaptive and computed torque).
    torque_error_stride : int
        Every how many samples the model torque error is evaluated.
    """

    controller: str = 'adaptive'
    formulation: str = 'reduced'
    n_links: int = 3
    trajectory: str = 'quadratic'
    t_f: float = 8.0
    dt: float = 0.005
    substeps: int = 1
    arm_start: tuple = DEFAULT_START
    arm_delta: tuple = DEFAULT_DELTA
    payload_mass: float = 20.0
    n_iterations: int = 20
    adaptive_gains: AdaptiveGains = None
    ilc_gains: JointGains = None
    learning: bool = True
    monitor: bool = True
    torque_error_stride: int = 10
    params_override: SpaceArmParams = field(default=None, compare=False)

    def __post_init__(self):
        if self.controller not in CONTROLLERS:
            raise IlcConfigError(f'controller must be one of {list(CONTROLLERS)}; '
                                 f'got {self.controller!r}')
        if self.formulation not in FORMULATIONS:
            raise IlcConfigError(f'formulation must be one of {list(FORMULATIONS)}; '
                                 f'got {self.formulation!r}')
        if self.trajectory not in TRAJECTORIES:
            raise IlcConfigError(f'trajectory must be one of {list(TRAJECTORIES)}; '
                                 f'got {self.trajectory!r}')
        if isinstance(self.n_iterations, bool) or int(self.n_iterations) != self.n_iterations \
                or self.n_iterations < 1:
            raise IlcConfigError(f'n_iterations must be an integer >= 1; '
                                 f'got {self.n_iterations!r}')

    def params(self):
        """Return the true system."""
        if self.params_override is not None:
            return self.params_override
        return SpaceArmParams.default(self.n_links, payload_mass=self.payload_mass)

    def reference(self):
        """Return the sampled desired ``y``."""
        return sample_reference(self.n_links, self.trajectory, self.t_f, self.dt,
                                self.arm_start, self.arm_delta)

    def gains(self):
        """Return the gains the controller runs with."""
        if self.controller == 'ilc':
            return self.ilc_gains or default_ilc_gains(self.n_links)
        gains = self.adaptive_gains or AdaptiveGains.create(n_links=self.n_links)
        if self.controller == 'computed_torque' and gains.adapt:
            gains = AdaptiveGains(gains.Lambda, gains.KD, gains.gamma, False,
                                  gains.estimate_limit, gains.leakage)
        return gains


@dataclass
class Setup:
    """Everything one experiment runs on (see :func:`make_setup`)."""

    experiment: SpaceArmExperiment
    params: SpaceArmParams
    reference: object
    plant: SpaceArmPlant
    model: SpaceArmControlModel
    controller: object
    theta_true: np.ndarray = None
    theta_nominal: np.ndarray = None


def make_setup(exp, theta=None, H=None, iteration=1):
    """Build plant, control model and controller for ``exp``.

    ``theta`` (adaptive) or ``H`` (ilc) and ``iteration`` resume a memory.
    """
    params = exp.params()
    reference = exp.reference()
    plant = SpaceArmPlant(params, exp.dt, exp.substeps)
    formulation = 'reduced' if exp.controller == 'ilc' else exp.formulation
    model = SpaceArmControlModel(params, formulation)
    gains = exp.gains()
    if exp.controller == 'ilc':
        controller = SpaceArmIlcController(reference, model, gains, H=H, iteration=iteration)
        return Setup(exp, params, reference, plant, model, controller)
    theta_true = parameters_of(params, model.layout)
    theta_nominal = parameters_of(params.nominal(), model.layout)
    monitor = None
    if exp.monitor:
        gamma = gains.gamma_vector(model.layout) if gains.adapt else np.zeros(theta_true.size)
        monitor = LyapunovMonitor(model, theta_true, gamma)
    controller = SpaceArmAdaptiveController(reference, model, gains, theta_nominal, theta=theta,
                                            iteration=iteration, monitor=monitor)
    return Setup(exp, params, reference, plant, model, controller, theta_true, theta_nominal)


def run_trial(plant, controller, reference, learn=True):
    """Run one trial from the reference's initial state.

    Returns
    -------
    record
        The controller's trial record.
    log : TrialLog
    """
    n = plant.n_links
    plant.reset(reference.q[0, 3:], reference.dq[0, 3:])
    controller.begin_trial()
    n_samples = reference.n_samples
    arm_q = np.empty((n_samples, n))
    quat = np.empty((n_samples, 4))
    wheel = np.empty((n_samples, 3))
    applied = np.empty((n_samples - 1, n + 3))
    saturated = np.empty((n_samples - 1, n + 3), dtype=bool)
    limited = np.empty((n_samples - 1, 3), dtype=bool)
    momentum_start = plant.momentum()
    measured = getattr(getattr(controller, 'model', None), 'formulation', '') == 'measured_base'
    command, step = controller.command, plant.step
    for k in range(n_samples):
        q_meas, dq_meas = plant.measurement()
        arm_q[k], wheel[k], quat[k] = q_meas[:n], dq_meas[n:n + 3], q_meas[n + 3:]
        base_velocity = plant.v[:3].copy() if measured else None
        effort = command(k, q_meas, dq_meas, base_velocity=base_velocity)
        if k < n_samples - 1:        # the last sample is measured, not applied
            applied[k], saturated[k], limited[k] = step(effort)
    record = controller.finish_trial(learn=learn)
    log = TrialLog(arm_q, quat, wheel, applied, saturated, limited, momentum_start,
                   plant.momentum())
    return record, log


def run_batch(exp, progress=None, memory_path=None, keep_last=0):
    """Run ``exp.n_iterations`` trials; returns a list of per-trial metric dicts.

    Parameters
    ----------
    exp : SpaceArmExperiment
        The settings.
    progress : callable, optional
        ``progress(trial, metrics)`` after every trial.
    memory_path : str, optional
        Save the memory (atomic npz) after every trial; resume from it if it exists.
    keep_last : int
        Memory: keep per-trial arrays of only the last that many trials (0: all).

    Returns
    -------
    list of dict
        :func:`~.metrics.plant_metrics` of each trial plus ``iteration``, ``seconds`` (wall
        time), and for the model-based laws :func:`~.metrics.adaptive_metrics` and
        ``model_torque_error``; for ``ilc`` the Kuc figures ``sum_H2`` and ``sum_Te2``.
    """
    memory = _open_memory(exp, memory_path)
    resume = {}
    if memory is not None and memory.iteration > 1:
        resume = {'iteration': memory.iteration,
                  ('H' if exp.controller == 'ilc' else 'theta'):
                  memory.H if exp.controller == 'ilc' else memory.theta}
    setup = make_setup(exp, **resume)
    if memory is not None and exp.controller != 'ilc':
        memory.check_compatible(setup.reference, setup.model, exp.controller)
    elif memory is not None:
        memory.check_compatible(setup.reference, setup.model.coordinate_names)
    controller, reference, plant = setup.controller, setup.reference, setup.plant
    limits = plant.torque_limits
    results = []
    for trial in range(1, exp.n_iterations + 1):
        start = time.perf_counter()
        record, log = run_trial(plant, controller, reference, learn=exp.learning)
        metrics = plant_metrics(log, reference, limits)
        metrics['iteration'] = record.iteration
        metrics['seconds'] = time.perf_counter() - start
        if exp.controller == 'ilc':
            kuc = kuc_record_metrics(record, np.full(reference.n_joints, np.inf))
            metrics['sum_H2'] = kuc['sum_H2']
            metrics['sum_Te2'] = kuc['sum_Te2']
            if memory is not None:
                memory.append(record, kuc, controller.H, keep_last=keep_last)
        else:
            metrics.update(adaptive_metrics(
                record, setup.theta_true, record.gains.estimate_limit, setup.theta_nominal,
                controller.group_scale))
            metrics['model_torque_error'] = model_torque_error(
                setup.model, reference, record.theta_end, setup.theta_true,
                exp.torque_error_stride, record.base_velocity, record.base_acceleration)
            if memory is not None:
                memory.append(record, controller.theta, keep_last=keep_last)
        if memory is not None:
            (kuc_memory if exp.controller == 'ilc' else adaptive_memory).save_memory(
                memory, memory_path)
        results.append(metrics)
        if progress is not None:
            progress(trial, metrics)
    return results


def _open_memory(exp, path):
    if path is None:
        return None
    ilc = exp.controller == 'ilc'
    module = kuc_memory if ilc else adaptive_memory
    if os.path.exists(path):
        return module.load_memory(path)
    reference = exp.reference()
    params = exp.params()
    if ilc:
        names = SpaceArmControlModel(params).coordinate_names
        return kuc_memory.LearningMemory.empty(reference, names)
    model = SpaceArmControlModel(params, exp.formulation)
    return adaptive_memory.AdaptiveMemory.empty(
        reference, model, parameters_of(params.nominal(), model.layout), exp.controller)


def run(settings, iterations=None, progress=None):
    """Run the system in-process with ``settings`` exactly as the nodes run them.

    ``settings`` is ``{executable: {param: value}}``
    (:meth:`ilc_ros.systems.base.SystemSpec.settings`). The plant is built by
    :func:`~.session.make_plant`, the controller by :class:`~.session.ControllerSession`,
    sample by sample in the lockstep order of the nodes (the effort a sample reports is the
    torque applied over the sample before). A trial whose law raises (a runaway adaptation) is
    stopped as the node stops it: zero torque for the rest of the trial, not learned from, no
    figures (its row has ``completed`` false, ``iteration`` None and the ``reason``). The
    memory starts empty and stays in RAM (``memory_path`` is the node's file; the
    batch run neither reads nor writes it, so it can run beside a ROS run of the same settings).

    Every value, and each node's values together (the per-joint lengths), have been checked by
    the tables (:meth:`~ilc_ros.systems.base.SystemSpec.settings`); this checks what involves
    both nodes: they must agree on ``n_links``.

    Returns
    -------
    list of dict
        One per trial: the iteration figures the controller node publishes for a learned
        trial, with ``iteration``, ``completed`` true and ``reason`` ''; for a stopped trial
        only ``iteration`` None, ``completed`` false and the ``reason``.
    """
    plant_v, ctrl_v = settings['spacearm_plant'], settings['spacearm_controller']
    if plant_v['n_links'] != ctrl_v['n_links']:
        raise IlcConfigError(f'n_links differs: plant {plant_v["n_links"]}, controller '
                             f'{ctrl_v["n_links"]}')
    plant, reference = sess.make_plant(plant_v)
    truth = sess.true_system(plant_v) if ctrl_v['monitor'] else None
    session = sess.ControllerSession(ctrl_v, truth=truth)
    memory = session.new_memory(reference)
    ctrl = session.make_controller(reference, memory)
    n_trials = iterations if iterations is not None else (plant_v['n_trials'] or 1)
    last = reference.n_samples - 1
    zero = np.zeros(plant.n_links + 3)
    results = []
    for trial in range(1, int(n_trials) + 1):
        plant.reset(reference.q[0, 3:], reference.dq[0, 3:])
        ctrl.begin_trial()
        stopped = ''
        for k in range(last + 1):
            q_meas, dq_meas = plant.measurement()
            reported = plant.effort.copy()
            vb = plant.v[:3].copy() if session.measured_base else None
            effort = zero
            if not stopped:
                try:
                    effort = session.command(k, q_meas, dq_meas, reported, base_velocity=vb)
                except IlcValueError as exc:
                    stopped = str(exc) or type(exc).__name__
                    ctrl.abort_trial()
                    effort = zero
            if k < last:
                plant.step(effort)
        if stopped:
            results.append({'iteration': None, 'completed': False,
                            'reason': f'stopped by the controller: {stopped}'})
            continue
        record = ctrl.close_trial()
        figures = session.learn(record, memory, update=bool(ctrl_v['learning_enabled']),
                                keep_last=int(ctrl_v['memory_keep_trials']))
        figures.update(iteration=record.iteration, completed=True, reason='')
        results.append(figures)
        if progress is not None:
            progress(trial, figures)
    return results
