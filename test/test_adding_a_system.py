"""A new system is its folder plus one registry line: the toy pendulum of the test tree.

``test/toysys`` (a pendulum with PD-type ILC, about 300 lines) joins the registry through
``ILC_ROS_SYSTEMS`` and runs through everything shared, unchanged: the contract check, the
parameter tables, the batch run, the nodes in-process with the recorder, the analysis of the
bag, and ``ilc_experiment`` as a user runs it (its parameter file generated from its tables).
"""

import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from rclpy.parameter import Parameter

from ilc_ros import systems
from ilc_ros.core.errors import IlcConfigError
from ilc_ros.systems.base import load, NodeSpec

HERE = Path(__file__).resolve().parent
ENTRY = 'toy_pendulum=toysys:SYSTEM'


@pytest.fixture
def toy(monkeypatch):
    """Register the toy system for this test (and its subprocesses)."""
    monkeypatch.setenv(systems.ENV, ENTRY)
    monkeypatch.syspath_prepend(str(HERE))
    monkeypatch.setenv('PYTHONPATH', os.pathsep.join(
        [str(HERE)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    return systems.get('toy_pendulum')


def test_the_registry_checks_the_toy_against_the_contract(toy):
    """It loads, passes the contract, and gets the protocol topics without declaring them."""
    assert 'toy_pendulum' in systems.names()
    names = [t.name for t in toy.topics]
    assert names[0] == '/clock' and names[1:3] == ['joint_states', 'joint_commands']
    assert {'ilc/reference', 'ilc/trial_status', 'ilc/metrics',
            'ilc/metrics_values'} <= set(names)
    assert toy.topic_type('joint_commands') == 'sensor_msgs/msg/JointState'


def test_a_missing_member_is_named_when_the_registry_loads(toy):
    """The contract's members are checked: a gap is an error naming it, before anything runs."""
    import dataclasses
    bad = dataclasses.replace(toy, cores=('toysys.core:Pendulum',))
    with pytest.raises(IlcConfigError, match=r'learning core toysys.core:Pendulum lacks '
                       r'abort_trial, begin_trial, close_trial'):
        bad.check()
    no_guard = dataclasses.replace(toy, nodes=(
        NodeSpec('plant', 'x', 'toysys.core:run', 'toysys.params:PLANT_PARAMS'),
        toy.nodes[1]))
    with pytest.raises(IlcConfigError, match=r'toysys.core \(x\) has no if __name__ == '
                       r'.__main__. guard'):
        no_guard.check()
    assert dataclasses.replace(toy).topics == toy.topics           # idempotent
    from ilc_ros.systems.base import TopicSpec
    mine = TopicSpec('ilc/metrics', 'std_msgs/msg/String', 'per_trial', 'controller', 'x')
    with pytest.raises(IlcConfigError, match='declares the protocol topics'):
        dataclasses.replace(toy, topics=toy.topics + (mine,))


def test_batch_run_learns(toy):
    """The toy learns: the error of trial 8 is below a tenth of trial 1's (and decreasing)."""
    rows = load(toy.batch)(toy.settings(), iterations=8)
    e = np.array([r['rms_e'] for r in rows])
    assert e[-1] < 0.1 * e[0] and np.all(np.diff(e) < 0), e


def test_nodes_record_and_the_bag_is_analysed(toy, ros, tmp_path):
    """In-process over DDS with the shared recorder: the bag's figures equal the batch run's."""
    from ilc_ros.ros.recorder import TrialRecorderNode
    from toysys.controller import ToyControllerNode
    from toysys.plant import ToyPlantNode
    bag = str(tmp_path / 'toy')
    rec = ros.add(TrialRecorderNode(context=ros.context, parameter_overrides=[
        Parameter('bag_path', value=bag), Parameter('system', value='toy_pendulum')]))
    ctrl = ros.add(ToyControllerNode(context=ros.context))
    ros.add(ToyPlantNode(context=ros.context, parameter_overrides=[
        Parameter('n_trials', value=4), Parameter('min_subscribers', value=2),
        Parameter('exit_when_done', value=True)]))
    assert ros.spin_until(lambda: rec.run_status is not None, timeout=60)
    assert ros.spin_until(lambda: rec.n_iterations == 4, timeout=10)
    assert ctrl.stats['learned'] == 4
    rec.close()
    analysis = load(toy.analysis)
    data = analysis.load(bag)
    batch = load(toy.batch)(toy.settings(), iterations=4)
    got = [t.figures['rms_e'] for t in data.trials]
    np.testing.assert_allclose(got, [r['rms_e'] for r in batch], rtol=1e-9)
    assert analysis.claims(data)['ratio'] < 1.0
    analysis.write_csv(data, str(tmp_path / 'table.csv'))
    assert analysis.figure(data, str(tmp_path / 'figure.png'))


@pytest.mark.slow
def test_ilc_experiment_runs_the_toy_without_a_config_file(toy, tmp_path, domain_id):
    """``ilc_experiment toy_pendulum``: nodes as processes, YAML generated, bag analysed."""
    bag = tmp_path / 'bag'
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    out = subprocess.run(
        [sys.executable, '-m', 'ilc_ros.cli.experiment', 'toy_pendulum', '--iterations', '3',
         '--bag', str(bag), '--no-progress', '--no-figure', '--domain-id', str(domain_id),
         '--beta', '0.6'],
        cwd=str(tmp_path), env=env, capture_output=True, text=True, timeout=180)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert 'parameters /' in out.stdout and 'ilc_ros-toy_pendulum-' in out.stdout
    assert 'last / first rms error' in out.stdout
    assert (bag / 'table.csv').exists()
