"""A stray publisher floods the inputs: no trial stalls, aborts or changes; junk is counted.

The flood (test/junk.py, 500 rounds a second) sends samples stamped in the future, off the grid,
with NaN, unknown names or wrong lengths; commands for samples that do not exist; malformed and
foreign references; statuses of trials that do not exist. The learning run under the flood must
give exactly the clean batch run's per-trial errors.

Refusing junk must stay cheap: rclpy's throttled logging costs about a millisecond a call even
when it drops the line, and calling it for every refused message made the plant and the
controller spend most of a core on a 500 Hz flood, so under the load of the test suite they fell
behind their own samples and trials aborted. The nodes now call the logger only when a line is
due; a test counts the calls.
"""

import os
from pathlib import Path
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter

from ilc_ros.bag.trials import load_trials
from ilc_ros.core.models.manipulator import PayloadSchedule
from ilc_ros.ros.recorder import TrialRecorderNode
from ilc_ros.systems.kuc1991.analysis import load_bag
from ilc_ros.systems.kuc1991.core.batch import KucExperiment, run_batch
from ilc_ros.systems.kuc1991.nodes.controller import Kuc1991ControllerNode
from ilc_ros.systems.kuc1991.nodes.plant import Kuc1991PlantNode

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE.parent))
import junk  # noqa: E402,I100 -- test/junk.py, the stray publisher


def plant_params(**values):
    """Parameter overrides of a plant node."""
    return [Parameter(k, value=v) for k, v in values.items()]


def test_flood_changes_nothing_and_is_counted(ros, tmp_path):
    """Lockstep under a junk flood: every trial completes, errors equal the batch run's."""
    bag = str(tmp_path / 'flood')
    rec = ros.add(TrialRecorderNode(context=ros.context, parameter_overrides=[
        Parameter('bag_path', value=bag)]))
    flood = ros.add(junk.make_node(context=ros.context, rate=500.0))
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context))
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=plant_params(
        t_f=1.0, n_trials=4, payload_first_trial=3, min_subscribers=2, exit_when_done=True)))
    assert ros.spin_until(lambda: rec.run_status is not None, timeout=120)
    assert ros.spin_until(lambda: rec.n_iterations == 4, timeout=10)
    assert plant.n_complete == 4 and plant.n_aborted == 0, plant.last_abort_reason
    assert ctrl.stats['learned'] == 4 and ctrl.stats['discarded'] == 0
    # The junk was seen and counted, on every input.
    assert flood.junk_count > 100
    assert ctrl.stats['rejected_samples'] > 100
    assert ctrl.stats['ignored_references'] > 0 and ctrl.stats['ignored_statuses'] > 0
    assert plant.n_ignored > 100
    assert 0 < rec.run_status['ignored_commands'] <= plant.n_ignored
    # Identical to the clean run, from the controller's memory and from the bag.
    batch = run_batch(KucExperiment(t_f=1.0, n_iterations=4, payload=PayloadSchedule(5.0, 3)))
    rec.close()
    done = load_bag(bag).completed()
    assert [t.iteration for t in done] == [1, 2, 3, 4]
    # The cut-short bytes are in the bag as sent; reading skips and counts them.
    from ilc_ros.bag.reader import open_bag
    reader = open_bag(bag)
    decoded = sum(1 for _ in reader.messages(['/joint_states', '/joint_commands']))
    assert reader.undecodable['/joint_states'] > 10 and reader.undecodable['/joint_commands'] > 5
    counts = reader.message_counts
    assert decoded + sum(reader.undecodable.values()) == \
        counts['/joint_states'] + counts['/joint_commands']
    for i, ref in enumerate(batch):
        for name in ('rms_e', 'rms_de', 'sum_H2', 'sum_Te2', 'peak_torque'):
            np.testing.assert_allclose(ctrl.memory.history[name][i], ref[name], rtol=1e-12)
            np.testing.assert_allclose(done[i].metrics[name], ref[name], rtol=1e-9, atol=1e-12)
        assert done[i].reported['rejected_samples'] > 0


def test_sample_stamped_after_the_trial_does_not_block_it(ros):
    """One valid-looking sample of a later trial, queued early, never blocks the running one."""
    from ilc_ros.ros import conversions as conv
    from ilc_ros.ros import qos
    from sensor_msgs.msg import JointState
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context))
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=plant_params(
        t_f=0.5, n_trials=3, payload_first_trial=0, exit_when_done=True)))
    probe = ros.add(__import__('rclpy').create_node('probe', context=ros.context))
    pub = probe.create_publisher(JointState, 'joint_states', qos.STREAM)
    assert ros.spin_until(lambda: ctrl.trial is not None, timeout=20)
    # On the grid, just after the first trial's slot (and after the second trial): finite.
    for k in (102, 200, 303):
        pub.publish(conv.joint_state_msg(k * 5_000_000, junk.NAMES, [0.1] * 3, [0.0] * 3))
    assert ros.spin_until(lambda: plant.done, timeout=60)
    assert plant.n_complete == 3 and plant.n_aborted == 0, plant.last_abort_reason
    assert ros.spin_until(lambda: ctrl.stats['learned'] == 3, timeout=10)


def test_held_sample_ahead_is_answered_only_when_the_awaited_one_is_overdue(ros):
    """A sample ahead of the awaited one waits gap_timeout; the real one, when it comes, wins."""
    from ilc_ros.ros import conversions as conv
    from ilc_ros.ros import qos
    from ilc_ros.systems.kuc1991.core.trajectory import sample_reference
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context, parameter_overrides=[
        Parameter('gap_timeout', value=0.3)]))
    probe = ros.add(__import__('rclpy').create_node('probe', context=ros.context))
    commands = []
    probe.create_subscription(JointState, 'joint_commands', commands.append, qos.STREAM)
    pub = probe.create_publisher(JointState, 'joint_states', qos.STREAM)
    pub_ref = probe.create_publisher(JointTrajectory, 'ilc/reference', qos.REFERENCE)
    ref = sample_reference(t_f=0.5, dt=0.005)
    ros.spin_until(lambda: ctrl.count_publishers('ilc/reference') > 0, timeout=5)
    pub_ref.publish(conv.reference_msg(0, junk.NAMES, ref))
    assert ros.spin_until(lambda: 0 in ctrl.pending_refs, timeout=10)

    def sample(k, q):
        pub.publish(conv.joint_state_msg(k * 5_000_000, junk.NAMES, q, ref.dq[k]))

    sample(0, ref.q[0])
    assert ros.spin_until(lambda: len(commands) == 1, timeout=5)
    sample(2, ref.q[2] + 1.0)                  # junk ahead: held, not answered
    ros.spin_for(0.1)
    assert len(commands) == 1 and 2 in ctrl.ahead
    sample(1, ref.q[1])                        # the awaited one is answered at once
    assert ros.spin_until(lambda: len(commands) == 2, timeout=5)
    sample(2, ref.q[2])                        # the real sample 2 is answered, not the junk
    assert ros.spin_until(lambda: len(commands) == 3, timeout=5)
    assert conv.stamp_ns(commands[2].header.stamp) == 2 * 5_000_000
    assert max(abs(x) for x in commands[2].effort) < 1e-9      # e = 0: the junk gave 100 N m
    ros.spin_for(0.5)
    assert len(commands) == 3 and not ctrl.ahead
    # Without the awaited sample, a held one is answered after gap_timeout (a lost sample).
    sample(5, ref.q[5])
    ros.spin_for(0.1)
    assert len(commands) == 3
    assert ros.spin_until(lambda: len(commands) == 4, timeout=5)
    assert conv.stamp_ns(commands[3].header.stamp) == 5 * 5_000_000


@pytest.mark.slow
def test_experiment_under_a_flood_from_another_process(tmp_path, domain_id):
    """ilc_experiment with a stray publisher process on its domain: it completes, clean errors."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED='1',
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    stray = subprocess.Popen([sys.executable, str(HERE.parent / 'junk.py'), '--rate', '500'],
                             env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    bag = str(tmp_path / 'exp')
    try:
        out = subprocess.run([sys.executable, '-m', 'ilc_ros.cli.experiment', 'kuc1991',
                              '--iterations', '3', '--bag', bag, '--no-progress', '--no-figure',
                              '--domain-id', str(domain_id),
                              '--params', str(ROOT / 'config' / 'kuc1991.yaml')],
                             env=env, capture_output=True, text=True, timeout=240)
    finally:
        stray.terminate()
        stray.wait(timeout=10)
    # Every trial completes; if not, say which did not and why (the plant's abort reasons).
    trials = load_trials(bag, sample_topic='joint_states').trials \
        if Path(bag, 'metadata.yaml').exists() else []
    missed = [(t.index, t.reason or 'not learned from') for t in trials
              if t.reason or t.figures is None]
    assert out.returncode == 0 and len(trials) == 3 and not missed, (
        f'exit code {out.returncode}, {len(trials)} of 3 trials in the bag; not completed: '
        f'{missed}\n{out.stdout[-3000:]}{out.stderr[-2000:]}')
    assert out.stdout.strip().splitlines()[-1] == 'ilc_experiment: all 3 trials completed'
    done = load_bag(bag).completed()
    batch = run_batch(KucExperiment(n_iterations=3))
    assert [t.iteration for t in done] == [1, 2, 3]
    for tr, ref in zip(done, batch):
        np.testing.assert_allclose(tr.metrics['rms_e'], ref['rms_e'], rtol=1e-9)
        np.testing.assert_allclose(tr.metrics['rms_de'], ref['rms_de'], rtol=1e-9)
    # Rejections are logged at most once a second per kind, not once per junk message.
    log = Path(bag, 'kuc1991_controller.log').read_text()
    assert log.count('rejected joint_states sample') < 60, log.count('rejected')


def test_refusing_junk_calls_the_logger_only_when_a_line_is_due(ros, monkeypatch):
    """2000 refused samples and 2000 ignored commands: at most one log call a second each."""
    from rclpy.impl.rcutils_logger import RcutilsLogger
    from rclpy.serialization import serialize_message

    from ilc_ros.ros import conversions as conv
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context))
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=plant_params(
        min_subscribers=5)))
    junk_states = [serialize_message(conv.joint_state_msg(
        k * junk.DT, ['a', 'b', 'c'], [0.0] * 3, [0.0] * 3)) for k in range(2000)]
    junk_commands = [serialize_message(conv.joint_state_msg(
        k * junk.DT + 7, junk.NAMES, effort=[1.0] * 3)) for k in range(2000)]
    calls = {}
    log = RcutilsLogger.log

    def counting(self, message, severity, **kwargs):     # every call into rclpy's logging
        calls[self.name] = calls.get(self.name, 0) + 1
        return log(self, message, severity, **kwargs)
    monkeypatch.setattr(RcutilsLogger, 'log', counting)
    t0 = time.monotonic()
    for data in junk_states:
        ctrl._on_state(data)
    for data in junk_commands:
        plant._on_raw_command(data)
    seconds = time.monotonic() - t0
    assert ctrl.stats['rejected_samples'] == 2000 and plant.n_ignored == 2000
    assert 1 <= calls.get('kuc1991_controller', 0) <= 2 + seconds, calls
    assert 1 <= calls.get('kuc1991_plant', 0) <= 2 + seconds, calls


def test_log_rate_is_once_per_period_and_kind():
    """LogRate: the first call of a kind is due, the next ones only after the period."""
    from ilc_ros.ros.node import LogRate
    rate = LogRate(0.2)
    assert rate('a') and not rate('a') and rate('b') and not rate('b')
    time.sleep(0.25)
    assert rate('a') and not rate('a')
