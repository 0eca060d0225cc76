"""The paper's claims, measured from a recorded bag (and the same-sample variant in batch).

The experiment runs over DDS with plant, controller and recorder in one process (one
executor, own domain); the claims are then computed by the analysis code from the bag alone.
The asserted figures are the ones the README reports. The runs over DDS (the full 80 trials,
payload from 51, two minutes; its first 35 trials, a minute) are marked ``long``; the default
suite computes the same claims with the same analysis code on the batch run (which equals the
run over DDS: test_processes and test_registry).
"""

from types import SimpleNamespace

import numpy as np
import pytest
from rclpy.parameter import Parameter

from ilc_ros.cli.analyze import main as analyze_main
from ilc_ros.core.joint_space.controller import JointGains
from ilc_ros.core.models.manipulator import PayloadSchedule, SinusoidalDisturbance
from ilc_ros.ros.recorder import TrialRecorderNode
from ilc_ros.systems.kuc1991.analysis import load_bag, paper_claims
from ilc_ros.systems.kuc1991.core.batch import KucExperiment, run_batch
from ilc_ros.systems.kuc1991.nodes.controller import Kuc1991ControllerNode
from ilc_ros.systems.kuc1991.nodes.plant import Kuc1991PlantNode


def _run_recorded(ros, bag, n_trials=None):
    rec = ros.add(TrialRecorderNode(context=ros.context, parameter_overrides=[
        Parameter('bag_path', value=bag)]))
    ros.add(Kuc1991ControllerNode(context=ros.context))
    extra = [] if n_trials is None else [Parameter('n_trials', value=n_trials)]
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=[
        Parameter('min_subscribers', value=2), Parameter('exit_when_done', value=True),
        *extra]))
    assert ros.spin_until(lambda: rec.run_status is not None, timeout=240)
    assert ros.spin_until(lambda: rec.counts['joint_commands'] == plant.n_commands
                          and rec.n_iterations == (n_trials or 80), timeout=10)
    rec.close()
    return load_bag(bag)


def _assert_claims_before_the_payload(c):
    # Position errors < 1 % of iteration 1 after 30 iterations; velocity of joint 1 not yet.
    assert np.all(c['ratio_e_30'] < 0.01)
    np.testing.assert_allclose(c['ratio_de_30'], [0.01223, 0.00815, 0.00294], rtol=0.01)
    assert not c['claim_1pct_after_30']
    assert c['first_iteration_below_1pct'] == 34
    assert c['role_exchange']


class _BatchAnalysis:
    """The batch run's rows seen through the members paper_claims reads of a bag's analysis."""

    def __init__(self, rows):
        self.rows = rows

    def law(self):
        return 'kuc'

    def skipped(self):
        return []

    def completed(self):
        return [SimpleNamespace(iteration=r['iteration'], payload_mass=0.0) for r in self.rows]

    def series(self, name):
        return (np.array([r['iteration'] for r in self.rows]),
                np.array([r[name] for r in self.rows], dtype=float))


def test_claims_before_the_payload_on_the_batch_run():
    """35 trials in batch, through the analysis's claims: the figures the README reports."""
    rows = run_batch(KucExperiment(n_iterations=35))
    assert all(r['completed'] for r in rows) and [r['iteration'] for r in rows][-1] == 35
    c = paper_claims(_BatchAnalysis(rows))
    _assert_claims_before_the_payload(c)


@pytest.mark.long
def test_claims_from_the_bag_of_the_first_35_trials(ros, tmp_path):
    """35 trials over DDS, recorded: the claims before the payload, from the bag."""
    bag = str(tmp_path / 'kuc35')
    analysis = _run_recorded(ros, bag, n_trials=35)
    assert [t.iteration for t in analysis.completed()] == list(range(1, 36))
    c = paper_claims(analysis)
    _assert_claims_before_the_payload(c)
    assert 'payload_trial' not in c
    assert analyze_main([bag, '--figure', str(tmp_path / 'fig.png')]) == 0
    assert (tmp_path / 'fig.png').stat().st_size > 50_000


def test_payload_claims_on_the_batch_run():
    """The full 80 trials in batch: every error jumps at 51 and falls back within 10."""
    res = run_batch(KucExperiment(n_iterations=80))
    e = np.array([r['rms_e'] for r in res])
    assert np.all(e[50] / e[49] > 100)             # iteration 51: the payload
    assert np.all(e[60] / e[50] < 0.1)
    assert np.all(e[60] / e[0] < 0.035)


@pytest.mark.long
def test_claims_from_the_bag_of_the_full_experiment(ros, tmp_path):
    """80 trials over DDS, recorded; the analysis of the bag shows the paper's behaviour."""
    bag = str(tmp_path / 'kuc80')
    analysis = _run_recorded(ros, bag)
    assert [t.iteration for t in analysis.completed()] == list(range(1, 81))
    c = paper_claims(analysis)
    _assert_claims_before_the_payload(c)
    # The payload makes every error jump and they fall back steeply within 10 iterations.
    assert c['payload_trial'] == 51 and np.all(c['jump_e'] > 100)
    assert np.all(c['recovered_e'] < 0.1)
    assert np.all(c['after_settle_vs_first_e'] < 0.035)
    # The same bag through the command-line tool: table, claims, csv and figure.
    assert analyze_main([bag, '--figure', str(tmp_path / 'fig.png')]) == 0
    assert (tmp_path / 'fig.png').stat().st_size > 50_000
    assert (tmp_path / 'kuc80' / 'table.csv').exists()


def test_same_sample_update_stalls():
    """With shift = 0: H(0) never learns and the velocity error stops falling (joint 3 rises)."""
    gains0 = JointGains.create((100.0, 200.0, 100.0), (30.0, 70.0, 30.0), 0.6, shift=0)
    exp = KucExperiment(gains=gains0, n_iterations=50, payload=PayloadSchedule(0.0, 0))
    res = run_batch(exp)
    de = np.array([r['rms_de'] for r in res])
    ratio = de / de[0]
    assert not np.any(np.all(ratio < 0.01, axis=1))
    assert ratio[49, 2] > 1.5 * ratio[17, 2]       # joint 3: worse at 50 than at 18
    from ilc_ros.core.joint_space.controller import JointLearningController
    from ilc_ros.systems.kuc1991.core.batch import make_plant, run_trial
    ctrl = JointLearningController(exp.reference(), gains0)
    plant = make_plant(exp)
    for _ in range(3):
        run_trial(plant, ctrl)
    assert not ctrl.H[0].any() and ctrl.H[1].any()


def test_learning_rejects_a_repetitive_disturbance():
    """With T_a(t) repeating each trial, learning reaches the undisturbed errors."""
    dist = SinusoidalDisturbance(amplitude=(20.0, 30.0, 10.0), frequency=(0.5, 1.0, 2.0),
                                 phase=(0.0, 0.0, 0.0), offset=(5.0, -10.0, 3.0))
    clean = run_batch(KucExperiment(n_iterations=30, payload=PayloadSchedule(0.0, 0)))
    dist_run = run_batch(KucExperiment(n_iterations=30, payload=PayloadSchedule(0.0, 0),
                                       disturbance=dist))
    assert np.all(dist_run[0]['rms_e'] > clean[0]['rms_e'] * 1.05)   # it does disturb
    np.testing.assert_allclose(dist_run[29]['rms_e'], clean[29]['rms_e'], rtol=0.05)
    assert np.all(dist_run[29]['rms_e'] < 0.01 * dist_run[0]['rms_e'])
