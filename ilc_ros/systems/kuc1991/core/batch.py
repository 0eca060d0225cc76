"""The Kuc-Nam-Lee experiment run in-process, without ROS: the reference for the ROS run.

The ROS nodes call exactly the same core objects (:class:`ManipulatorPlant`, the joint-space
:class:`~ilc_ros.core.joint_space.JointLearningController`) in the same order, so a lockstep
ROS run reproduces the batch run's numbers to rounding.
"""

from dataclasses import dataclass

import numpy as np

from ilc_ros.core.errors import IlcValueError
from ilc_ros.core.joint_space import (JointGains, JointLearningController, law_figures,
                                      LawSettings, record_metrics, run_trial, run_trials)
from ilc_ros.core.models.manipulator import (ManipulatorPlant, ManipulatorStack, PayloadSchedule,
                                             SinusoidalDisturbance)
from ilc_ros.core.models.puma560 import build_model, PUMA560_KUC
from ilc_ros.systems.kuc1991.core.trajectory import sample_reference
from ilc_ros.systems.kuc1991.params import CONTROLLER_PARAMS

#: The paper's gains and law (the controller table's defaults).
PAPER_GAINS = JointGains.from_params({s.name: s.default for s in CONTROLLER_PARAMS}, n=3)
PAPER_LAW = LawSettings.from_params({s.name: s.default for s in CONTROLLER_PARAMS}, n=3)


@dataclass(frozen=True)
class KucExperiment:
    """Settings of one learning experiment; defaults are the paper's section IV."""

    trajectory: str = 'kuc1991'
    t_f: float = 6.0                 # s
    dt: float = 0.005                # s
    substeps: int = 1
    gains: JointGains = PAPER_GAINS
    payload: PayloadSchedule = PayloadSchedule(mass=5.0, first_trial=51)
    disturbance: object = None       # callable T_a(t) or None
    n_iterations: int = 80
    learning: bool = True
    law: LawSettings = PAPER_LAW     # the paper's law (kuc) and the tables' law settings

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
                   gains=JointGains.from_params(ctrl, n),
                   payload=PayloadSchedule(plant['payload_mass'], plant['payload_first_trial']),
                   disturbance=None if dist.is_zero else dist,
                   n_iterations=plant['n_trials'] if n_iterations is None else n_iterations,
                   learning=ctrl['learning_enabled'], law=LawSettings.from_params(ctrl, n))


def make_plant(exp, trial=1):
    """Build a plant for ``exp`` with the payload of trial number ``trial``."""
    return ManipulatorPlant(build_model(exp.payload.mass_at(trial)), PUMA560_KUC.torque_limits,
                            exp.dt, exp.substeps, exp.disturbance)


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
    law = exp.law.build(ref, exp.gains, build_model(0.0))
    controller = JointLearningController(ref, exp.gains, law=law)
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
        laws.append(e.law.build(ref, e.gains, build_model(0.0)))
        controllers.append(JointLearningController(ref, e.gains, law=laws[-1]))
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
