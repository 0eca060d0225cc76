"""The Kuc-Nam-Lee experiment run in-process, without ROS: the reference for the ROS run.

The ROS nodes call exactly the same core objects (:class:`ManipulatorPlant`,
:class:`KucLearningController`) in the same order, so a lockstep ROS run reproduces the batch
run's numbers to rounding.
"""

from dataclasses import dataclass, field

import numpy as np

from ilc_ros.core.errors import IlcValueError
from ilc_ros.core.models.manipulator import (ManipulatorPlant, ManipulatorStack, PayloadSchedule,
                                             SinusoidalDisturbance)
from ilc_ros.core.models.puma560 import build_model, PUMA560_KUC
from ilc_ros.systems.kuc1991.core.law import KucGains, KucLearningController
from ilc_ros.systems.kuc1991.core.laws import law_figures, LawSettings
from ilc_ros.systems.kuc1991.core.metrics import record_metrics
from ilc_ros.systems.kuc1991.core.trajectory import sample_reference


@dataclass(frozen=True)
class KucExperiment:
    """Settings of one learning experiment; defaults are the paper's section IV."""

    trajectory: str = 'kuc1991'
    t_f: float = 6.0                 # s
    dt: float = 0.005                # s
    substeps: int = 1
    gains: KucGains = field(default_factory=lambda: KucGains.create(
        K=(100.0, 200.0, 100.0), L=(30.0, 70.0, 30.0), beta=0.6, shift=1))
    payload: PayloadSchedule = PayloadSchedule(mass=5.0, first_trial=51)
    disturbance: object = None       # callable T_a(t) or None
    n_iterations: int = 80
    learning: bool = True
    law: LawSettings = LawSettings()   # the paper's law by default

    def reference(self):
        """Return the sampled desired trajectory."""
        return sample_reference(self.trajectory, self.t_f, self.dt)

    @classmethod
    def from_settings(cls, settings, n_iterations=None):
        """Build the experiment the nodes run with ``settings`` (``{executable: {param: v}}``).

        ``settings`` is what :meth:`ilc_ros.systems.base.SystemSpec.settings` returns: the
        parameter tables' defaults (the paper's settings) with overrides applied.
        """
        plant, ctrl = settings['kuc1991_plant'], settings['kuc1991_controller']
        n = len(plant['joint_names'])
        dist = SinusoidalDisturbance(tuple(plant['disturbance_amplitude']),
                                     tuple(plant['disturbance_frequency']),
                                     tuple(plant['disturbance_phase']),
                                     tuple(plant['disturbance_offset']))
        return cls(trajectory=plant['trajectory'], t_f=plant['t_f'], dt=plant['dt'],
                   substeps=plant['substeps'],
                   gains=KucGains.create(ctrl['K'], ctrl['L'], ctrl['beta'], ctrl['shift'], n=n),
                   payload=PayloadSchedule(plant['payload_mass'], plant['payload_first_trial']),
                   disturbance=None if dist.is_zero else dist,
                   n_iterations=plant['n_trials'] if n_iterations is None else n_iterations,
                   learning=ctrl['learning_enabled'], law=LawSettings.from_params(ctrl, n))


def make_plant(exp, trial=1):
    """Build a plant for ``exp`` with the payload of trial number ``trial``."""
    return ManipulatorPlant(build_model(exp.payload.mass_at(trial)), PUMA560_KUC.torque_limits,
                            exp.dt, exp.substeps, exp.disturbance)


def run_trial(plant, controller, learn=True):
    """Run one trial from the reference's initial state; returns its record."""
    ref = controller.reference
    plant.reset(ref.q[0], ref.dq[0])
    controller.begin_trial()
    last = ref.n_samples - 1
    command, step = controller.command, plant.step
    for k in range(last):
        step(command(k, plant.q, plant.dq))
    command(last, plant.q, plant.dq)       # the last sample is measured, not applied
    return controller.finish_trial(learn=learn)


def run_trials(stack, controllers, learn=True):
    """Run one trial of every controller on its plant of ``stack``, all samples in lockstep.

    The stacked form of :func:`run_trial` for many configurations (a
    :class:`ManipulatorStack` and one controller per plant, sharing one reference): the same
    element-wise operations, so each record equals what :func:`run_trial` gives bit for bit,
    at a fraction of the per-sample Python cost. ``learn`` is one flag for all or one per
    controller. Returns the records in the controllers' order.
    """
    if len(controllers) != len(stack):
        raise IlcValueError(f'{len(controllers)} controllers for {len(stack)} plants')
    ref = controllers[0].reference
    if any(c.reference.n_samples != ref.n_samples for c in controllers):
        raise IlcValueError('stacked controllers must share the number of samples')
    stack.reset(np.array([c.reference.q[0] for c in controllers]),
                np.array([c.reference.dq[0] for c in controllers]))
    for c in controllers:
        c.begin_trial()
    terms = [c.feedback_terms for c in controllers]
    offset = np.stack([t[0] for t in terms], axis=1)     # (n_samples, m, n)
    K = np.array([t[1] for t in terms])
    L = np.array([t[2] for t in terms])
    qs, dqs = np.empty_like(offset), np.empty_like(offset)
    last = ref.n_samples - 1
    step = stack.step
    for k in range(last):
        q, dq = stack.q, stack.dq
        qs[k] = q
        dqs[k] = dq
        step(offset[k] - K * q - L * dq)
    qs[last] = stack.q
    dqs[last] = stack.dq
    stack.sync()
    flags = [learn] * len(controllers) if isinstance(learn, bool) else list(learn)
    records = []
    for i, (c, flag) in enumerate(zip(controllers, flags)):
        c.record_trial(qs[:, i], dqs[:, i])
        records.append(c.finish_trial(learn=flag))
    return records


def trial_verdict(record, metrics):
    """Add ``completed`` and ``reason`` to a trial's figures; NaN figures if it did not complete.

    The plant aborts a trial at the first non-finite command (a diverging law): such a trial
    has no figures, every one NaN, and the reason names the sample.
    """
    bad = ~np.isfinite(record.T).all(axis=1)
    if not bad.any():
        metrics.update(completed=True, reason='')
        return metrics
    for key, value in metrics.items():
        if key != 'iteration':
            metrics[key] = np.full(np.shape(value), np.nan) if np.ndim(value) else np.nan
    metrics.update(completed=False, reason=f'aborted: non-finite command at sample '
                                           f'{int(np.argmax(bad))} (the plant aborts the trial)')
    return metrics


def run_batch(exp, progress=None):
    """Run ``exp.n_iterations`` trials; returns a list of per-trial metric dicts.

    ``progress(iteration, metrics)`` is called after every trial when given.
    """
    ref = exp.reference()
    law = exp.law.build(ref, exp.gains)
    controller = KucLearningController(ref, exp.gains, law=law)
    plant = make_plant(exp, 1)
    results = []
    for trial in range(1, exp.n_iterations + 1):
        plant.set_model(build_model(exp.payload.mass_at(trial)))
        record = run_trial(plant, controller, learn=exp.learning)
        metrics = record_metrics(record, PUMA560_KUC.torque_limits)
        metrics['iteration'] = record.iteration
        if exp.learning:
            metrics.update(law_figures(law))
        results.append(trial_verdict(record, metrics))
        if progress is not None:
            progress(trial, metrics)
    return results


def run_batches(exps, progress=None):
    """Run several experiments together (:func:`run_trials`); one result list per experiment.

    Equal to ``[run_batch(exp) for exp in exps]`` bit for bit. The experiments must share the
    trajectory sampling (``t_f``, ``dt``, ``substeps``) and the number of trials; gains, laws,
    payloads and disturbances may differ. ``progress(iteration, metrics_list)`` is called after
    every trial when given.
    """
    exps = list(exps)
    first = exps[0]
    for e in exps[1:]:
        if (e.t_f, e.dt, e.substeps, e.n_iterations) != (first.t_f, first.dt, first.substeps,
                                                         first.n_iterations):
            raise IlcValueError('stacked experiments must share t_f, dt, substeps and the '
                                'number of trials')
    controllers, laws = [], []
    for e in exps:
        ref = e.reference()
        laws.append(e.law.build(ref, e.gains))
        controllers.append(KucLearningController(ref, e.gains, law=laws[-1]))
    plants = [make_plant(e, 1) for e in exps]
    stack = ManipulatorStack(plants)     # each plant's model is swapped per trial below
    results = [[] for _ in exps]
    models = {}
    for trial in range(1, first.n_iterations + 1):
        for e, p in zip(exps, plants):
            mass = e.payload.mass_at(trial)
            if mass not in models:
                models[mass] = build_model(mass)
            p.set_model(models[mass])
        records = run_trials(stack, controllers, learn=[e.learning for e in exps])
        for i, (e, record) in enumerate(zip(exps, records)):
            metrics = record_metrics(record, PUMA560_KUC.torque_limits)
            metrics['iteration'] = record.iteration
            if e.learning:
                metrics.update(law_figures(laws[i]))
            results[i].append(trial_verdict(record, metrics))
        if progress is not None:
            progress(trial, [r[-1] for r in results])
    return results


def run(settings, iterations=None, progress=None):
    """Run the system in-process with ``settings`` as the nodes would run them.

    Returns one dict of figures per trial (the iteration figures the controller publishes).
    """
    return run_batch(KucExperiment.from_settings(settings, iterations), progress=progress)


def run_many(settings_list, iterations=None):
    """Run several settings at once (:func:`run_batches`); one figure list per settings.

    Each list equals ``run(settings, iterations)`` for its settings, bit for bit.
    """
    return run_batches([KucExperiment.from_settings(s, iterations) for s in settings_list])
