"""Several kuc1991 configurations run as one stack equal the serial runs bit for bit.

The stacked run (:class:`ManipulatorStack`, :func:`run_trials`, :func:`run_batches`) exists
only for speed: it must change no figure. These tests compare it with the serial batch run
(:func:`run_batch`, what the ROS nodes reproduce) with ``==``, across gains, payloads, a
disturbance, saturation, a frozen controller and another learning law, and check that bad
input to the stack is refused without touching its state.
"""

import dataclasses

import numpy as np
import pytest

from ilc_ros.core.errors import IlcValueError
from ilc_ros.core.joint_space.controller import JointGains, JointLearningController
from ilc_ros.core.joint_space.laws import LawSettings
from ilc_ros.core.models.manipulator import (ManipulatorStack, PayloadSchedule,
                                             SinusoidalDisturbance)
from ilc_ros.systems import get
from ilc_ros.systems.base import load
from ilc_ros.systems.kuc1991.core.batch import (KucExperiment, make_plant, run_batch,
                                                run_batches, run_trial, run_trials)

BASE = KucExperiment(n_iterations=3, payload=PayloadSchedule(5.0, 2))


def _assert_identical(serial, stacked):
    assert len(serial) == len(stacked)
    for trial, (a, b) in enumerate(zip(serial, stacked), 1):
        assert a.keys() == b.keys()
        for name in a:
            assert np.array_equal(np.asarray(a[name]), np.asarray(b[name])), (trial, name)


def test_stacked_experiments_equal_the_serial_ones_bit_for_bit():
    """Gains, payload, disturbance, saturation, no learning and the pd_q law, in one stack."""
    exps = [
        BASE,
        dataclasses.replace(BASE, gains=JointGains.create(K=(400, 800, 400), L=(5, 10, 5),
                                                          beta=1.5)),
        dataclasses.replace(BASE, payload=PayloadSchedule(0.0, 0), disturbance=(
            SinusoidalDisturbance((8.0, 4.0, 2.0), (1.0, 0.5, 2.0), (0.0, 1.0, 2.0),
                                  (1.0, 0.0, -1.0)))),
        dataclasses.replace(BASE, learning=False),
        dataclasses.replace(BASE, law=LawSettings(law='pd_q')),
    ]
    serial = [run_batch(e) for e in exps]
    stacked = run_batches(exps)
    for a, b in zip(serial, stacked):
        _assert_identical(a, b)
    # The stack saw what the checks are about: heavy saturation in one configuration.
    saturated = [sum(np.sum(m['saturated_samples']) for m in r) for r in serial]
    assert saturated[1] > 10 * saturated[0] > 0
    assert all(not np.any(m['sum_H2']) for m in serial[3])       # frozen: H stays 0
    assert np.any(serial[0][-1]['sum_H2'])


def test_run_many_equals_run_for_each_settings():
    """The sweep's entry (SystemSpec.batch_many) equals the system's batch run per settings."""
    system = get('kuc1991')
    settings = [system.settings({'kuc1991_controller': {'beta': [b] * 3}}) for b in (0.3, 1.2)]
    many = load(system.batch_many)(settings, iterations=2)
    for s, got in zip(settings, many):
        _assert_identical(load(system.batch)(s, iterations=2), got)


def test_one_stacked_trial_equals_run_trial_and_leaves_the_plants_where_it_ended():
    exp = KucExperiment()
    ref = exp.reference()
    serial_plant, serial_ctrl = make_plant(exp), JointLearningController(ref, exp.gains)
    record = run_trial(serial_plant, serial_ctrl)
    plants = [make_plant(exp) for _ in range(2)]
    ctrls = [JointLearningController(ref, exp.gains) for _ in range(2)]
    records = run_trials(ManipulatorStack(plants), ctrls)
    for r, p, c in zip(records, plants, ctrls):
        for name in ('e', 'de', 'H', 'Te', 'T'):
            assert np.array_equal(getattr(r, name), getattr(record, name)), name
        assert np.array_equal(p.q, serial_plant.q) and np.array_equal(c.H, serial_ctrl.H)
        assert c.iteration == serial_ctrl.iteration == 2


def test_the_stack_refuses_bad_input_and_keeps_its_state():
    exp = KucExperiment()
    slow = make_plant(dataclasses.replace(exp, dt=0.01))
    with pytest.raises(IlcValueError, match='share the joint count, dt'):
        ManipulatorStack([make_plant(exp), slow])
    with pytest.raises(IlcValueError, match='at least one plant'):
        ManipulatorStack([])
    stack = ManipulatorStack([make_plant(exp), make_plant(exp)])
    stack.reset(np.zeros(3), np.zeros(3))
    q0 = stack.q.copy()
    bad = np.zeros((2, 3))
    bad[1, 2] = np.nan
    with pytest.raises(IlcValueError, match=r'stacked plants \[1\]'):
        stack.step(bad)
    with pytest.raises(Exception, match='shape'):
        stack.step(np.zeros(3))
    assert np.array_equal(stack.q, q0) and stack.t == 0.0
    # Actuator limits hold per plant whatever the stack is told.
    applied, saturated = stack.step(np.full((2, 3), 1e9))
    assert np.array_equal(applied, np.tile(stack.plants[0].torque_limits, (2, 1)))
    assert saturated.all()
    ctrl = JointLearningController(exp.reference(), exp.gains)
    with pytest.raises(IlcValueError, match='no trial is running'):
        ctrl.feedback_terms
    ctrl.begin_trial()
    with pytest.raises(IlcValueError, match='shape'):
        ctrl.record_trial(np.zeros((3, 3)), np.zeros((3, 3)))
    n = exp.reference().n_samples
    nan = np.zeros((n, 3))
    nan[5, 0] = np.inf
    with pytest.raises(IlcValueError, match='NaN or Inf'):
        ctrl.record_trial(nan, np.zeros((n, 3)))
    assert not ctrl.trial_ended
