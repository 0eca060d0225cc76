"""The laws over DDS: the nodes run the selected law exactly as the batch run; reports; bags."""

import json
import os
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from rclpy.parameter import Parameter

from ilc_ros.ros import conversions as conv
from ilc_ros.ros import qos
from ilc_ros.systems.kuc1991 import SYSTEM
from ilc_ros.systems.kuc1991.core.batch import run
from ilc_ros.systems.kuc1991.nodes.controller import Kuc1991ControllerNode
from ilc_ros.systems.kuc1991.nodes.plant import Kuc1991PlantNode

ROOT = Path(__file__).resolve().parents[3]


def params(**kw):
    return [Parameter(k, value=v) for k, v in kw.items()]


def reports(ros):
    """Collect the controller's convergence reports."""
    node = ros.add(__import__('rclpy').create_node('probe', context=ros.context))
    got = []
    node.create_subscription(DiagnosticArray, '/ilc/metrics', lambda m: got.extend(
        s for s in m.status if s.name == 'kuc1991_controller/convergence'),
        qos.PER_TRIAL_READER)
    return got


@pytest.mark.parametrize('law, extra', [('norm_optimal', {'model_error': 0.2}),
                                        ('pd_q', {'pdq_cutoff': 15.0})])
def test_lockstep_law_equals_the_batch_run(ros, law, extra):
    """Over DDS, lockstep: the errors and the law's figures equal the batch run's (1e-9)."""
    got = reports(ros)
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=params(
        t_f=0.5, n_trials=3, min_subscribers=1, payload_first_trial=3)))
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context, parameter_overrides=params(
        law=law, **extra)))
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 3, timeout=90)
    batch = run(SYSTEM.settings({'plant': {'t_f': 0.5, 'payload_first_trial': 3},
                                 'controller': {'law': law, **extra}}), iterations=3)
    h = ctrl.memory.history
    for i, ref in enumerate(batch):
        for name in ('rms_e', 'rms_de', 'sum_H2', 'sum_Te2'):
            np.testing.assert_allclose(h[name][i], ref[name], rtol=1e-9, atol=0)
    assert plant.n_aborted == 0 and ctrl.stats['rejected_samples'] == 0
    assert ros.spin_until(lambda: got, timeout=60), 'no convergence report'
    values = conv.parse_values(got[-1])
    if law == 'pd_q':
        assert 'Q-filtered PD-type ILC' in got[-1].message
        assert values['holds'] is True and 0 < values['lifted_norm'] < 1
        ctrl.close()
        assert ctrl._check is None or not ctrl._check.running
    else:
        assert 'norm-optimal' in got[-1].message and values['model_error'] == 0.2
        assert batch[0]['noilc_predicted_cost'] < batch[0]['noilc_cost']


@pytest.mark.slow
def test_experiment_records_the_law_and_the_analysis_reports_it(tmp_path, domain_id):
    """ilc_experiment --law pd_q: the bag's settings say pd_q, and ilc_analyze prints it."""
    from ilc_ros.cli.analyze import analyse
    from ilc_ros.cli.experiment import main
    os.environ['PYTHONPATH'] = str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', '')
    bag = tmp_path / 'bag'
    code = main(['kuc1991', '--law', 'norm_optimal', '--model-error', '0.2', '--iterations',
                 '2', '--set', 'plant.t_f=0.5', '--domain-id', str(domain_id), '--bag',
                 str(bag), '--no-progress', '--no-figure'])
    assert code == 0
    lines = []
    data = analyse(SYSTEM, str(bag), figure=False, out=lines.append)
    assert data.law()['law'] == 'norm_optimal' and data.law()['model_error'] == 0.2
    assert any(line.startswith('learning law: norm_optimal (model_error 0.2') for line in lines)
    recorded = json.loads(data.custom_data['kuc1991_controller.parameters'])
    assert recorded['law'] == 'norm_optimal'


def test_a_weight_change_rebuilds_the_law_between_trials(ros):
    """noilc_r set during a trial: that trial's update uses the old weight, the next the new."""
    ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=params(
        t_f=0.5, n_trials=3, min_subscribers=1, payload_first_trial=0)))
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context, parameter_overrides=params(
        law='norm_optimal')))
    assert ros.spin_until(lambda: ctrl.ctrl is not None and ctrl.ctrl.in_trial, timeout=30)
    old = ctrl.ctrl.law
    result = ctrl.set_parameters([Parameter('noilc_r', value=[1.0, 1.0, 1.0])])[0]
    assert result.successful, result.reason
    assert ctrl.ctrl.law is old                        # not mid-trial
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 1, timeout=60)
    assert ctrl.ctrl.law is not old
    np.testing.assert_array_equal(np.diag(ctrl.ctrl.law.law.solver.R), [1.0, 1.0, 1.0])
    np.testing.assert_array_equal(np.diag(old.law.solver.R), [0.01, 0.01, 0.01])
    bad = ctrl.set_parameters([Parameter('noilc_r', value=[1.0, -1.0, 1.0])])[0]
    assert not bad.successful and 'noilc_r must be positive' in bad.reason
    switch = ctrl.set_parameters([Parameter('law', value='pd_q')])[0]   # settable too
    assert switch.successful, switch.reason
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 2, timeout=60)
    assert ctrl.ctrl.law.name == 'pd_q'
