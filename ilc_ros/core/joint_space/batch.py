"""Trials of the joint-space controller run in-process on a plant, one or many in lockstep.

The ROS nodes call exactly the same core objects (a plant with ``reset``/``step``, a
:class:`~ilc_ros.core.joint_space.controller.JointLearningController`) in the same order, so a
lockstep ROS run reproduces these numbers to rounding.
"""

import numpy as np

from ilc_ros.core.errors import IlcValueError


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
