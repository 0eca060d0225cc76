"""The arm experiment run in-process, without ROS: the reference for the ROS run.

The same core objects the nodes use (the robot and trajectory of :mod:`.setup`, a plant of
:func:`ilc_ros.core.engines.make_plant`, the joint-space controller), in the same order, so a
lockstep ROS run reproduces these figures to rounding.
"""

from dataclasses import dataclass

from ilc_ros.core.joint_space import (JointLearningController, law_figures, LawSettings,
                                      record_metrics, run_trial)
from ilc_ros.systems.arm.core.setup import (gains_for, initial_feedforward, reference_from,
                                            robot_from, substeps_for)


@dataclass(frozen=True)
class ArmExperiment:
    """One learning experiment on a robot (built from the nodes' settings)."""

    arm: object                      # ArmModel
    reference: object                # Reference
    engine: str
    substeps: int
    gains: object                    # JointGains
    law: LawSettings
    n_iterations: int
    learning: bool = True
    sizing: dict = None              # how unset gains were sized (None: given)
    H0: object = None                # the first trial's feedforward (None: zero)

    @classmethod
    def from_settings(cls, settings, n_iterations=None):
        """Build the experiment the nodes run with ``settings`` (``{executable: {param: v}}``)."""
        plant, ctrl = settings['arm_plant'], settings['arm_controller']
        arm = robot_from(plant)
        reference, _ = reference_from(plant, arm)
        gains, sizing = gains_for(ctrl, arm, reference)
        law = LawSettings.from_params(ctrl, n=len(arm.joint_names))
        H0 = initial_feedforward(ctrl, arm, reference)
        return cls(arm=arm, reference=reference, engine=plant['engine'], H0=H0,
                   substeps=substeps_for(plant, arm), gains=gains, law=law,
                   n_iterations=plant['n_trials'] if n_iterations is None else n_iterations,
                   learning=ctrl['learning_enabled'], sizing=sizing)

    def make_plant(self):
        """Return a fresh plant of the experiment's engine."""
        from ilc_ros.core.engines import make_plant
        return make_plant(self.arm, self.engine, self.reference.dt, self.substeps)


def run_batch(exp, progress=None):
    """Run ``exp.n_iterations`` trials; returns a list of per-trial metric dicts."""
    law = exp.law.build(exp.reference, exp.gains, exp.arm.model)
    controller = JointLearningController(exp.reference, exp.gains, H=exp.H0, law=law)
    plant = exp.make_plant()
    results = []
    for trial in range(1, exp.n_iterations + 1):
        record = run_trial(plant, controller, learn=exp.learning)
        metrics = record_metrics(record, exp.arm.effort_limits)
        metrics['iteration'] = record.iteration
        if exp.learning:
            metrics.update(law_figures(law))
        results.append(metrics)
        if progress is not None:
            progress(trial, metrics)
    return results


def run(settings, iterations=None, progress=None):
    """Run the system in-process with ``settings`` as the nodes would run them."""
    return run_batch(ArmExperiment.from_settings(settings, iterations), progress=progress)


def stackable(exps):
    """Whether these experiments can run as one stack (Pinocchio, one grid and joint count)."""
    first = exps[0]
    return all(e.engine == 'pinocchio' and e.substeps == first.substeps
               and e.n_iterations == first.n_iterations
               and e.reference.n_samples == first.reference.n_samples
               and e.reference.dt == first.reference.dt
               and len(e.arm.joint_names) == len(first.arm.joint_names) for e in exps)


def run_batches(exps, progress=None):
    """Run several experiments together, one numpy expression per RK4 stage for all.

    The stacked form of ``[run_batch(e) for e in exps]`` (a
    :class:`~ilc_ros.core.engines.pinocchio.PinocchioStack` and
    :func:`~ilc_ros.core.joint_space.run_trials`), equal to it to round-off; experiments that
    cannot share a stack (MuJoCo, another grid or joint count) run one by one.
    """
    from ilc_ros.core.engines.pinocchio import PinocchioStack
    from ilc_ros.core.joint_space import run_trials
    exps = list(exps)
    if len(exps) < 2 or not stackable(exps):
        return [run_batch(e) for e in exps]
    laws = [e.law.build(e.reference, e.gains, e.arm.model) for e in exps]
    controllers = [JointLearningController(e.reference, e.gains, H=e.H0, law=law)
                   for e, law in zip(exps, laws)]
    stack = PinocchioStack([e.make_plant() for e in exps])
    results = [[] for _ in exps]
    for trial in range(1, exps[0].n_iterations + 1):
        records = run_trials(stack, controllers, learn=[e.learning for e in exps])
        for i, (e, record) in enumerate(zip(exps, records)):
            metrics = record_metrics(record, e.arm.effort_limits)
            metrics['iteration'] = record.iteration
            if e.learning:
                metrics.update(law_figures(laws[i]))
            results[i].append(metrics)
        if progress is not None:
            progress(trial, [r[-1] for r in results])
    return results


def run_many(settings_list, iterations=None):
    """Run several settings at once (:func:`run_batches`); one figure list per settings."""
    return run_batches([ArmExperiment.from_settings(s, iterations) for s in settings_list])
