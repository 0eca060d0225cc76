"""What a ROS user meets, as a user would try it.

Namespaces, parameter types and descriptors, the latest metrics, plottable figures, a run that
stops itself, loopback discovery, clean exits of every command.
"""

import json
import os
from pathlib import Path
import subprocess
import sys

import pytest
from rclpy.parameter import Parameter

from ilc_ros.ros import qos
from ilc_ros.systems.kuc1991.nodes.controller import Kuc1991ControllerNode
from ilc_ros.systems.kuc1991.nodes.plant import Kuc1991PlantNode

ROOT = Path(__file__).resolve().parents[2]
CONFIG = str(ROOT / 'config' / 'kuc1991.yaml')


def params(**values):
    """Parameter overrides."""
    return [Parameter(k, value=v) for k, v in values.items()]


def env_for(domain_id):
    """Environment of a node or tool process on its own domain, on loopback."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED='1',
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    return env


def test_two_namespaced_systems_share_one_graph(ros):
    """Two plant/controller pairs in robot1 and robot2 on one domain both learn, unmixed."""
    pairs = []
    for ns in ('robot1', 'robot2'):
        clock = ['--ros-args', '-r', f'/clock:=/{ns}/clock']
        ctrl = ros.add(Kuc1991ControllerNode(context=ros.context, namespace=ns, cli_args=clock))
        plant = ros.add(Kuc1991PlantNode(
            context=ros.context, namespace=ns, cli_args=clock, parameter_overrides=params(
                t_f=0.5, n_trials=3, payload_first_trial=0, exit_when_done=True)))
        pairs.append((ctrl, plant))
    assert ros.spin_until(lambda: all(p.done for _, p in pairs), timeout=60)
    for ctrl, plant in pairs:
        assert plant.n_complete == 3 and plant.n_aborted == 0, plant.last_abort_reason
        assert ros.spin_until(lambda c=ctrl: c.stats['learned'] == 3, timeout=10)
        assert ctrl.stats['rejected_samples'] == 0       # nothing of the other robot arrived
    names = dict(pairs[0][0].get_topic_names_and_types())
    for ns in ('robot1', 'robot2'):
        for topic in ('joint_states', 'joint_commands', 'ilc/reference', 'ilc/trial_status',
                      'ilc/metrics', 'clock'):
            assert f'/{ns}/{topic}' in names, (ns, topic, sorted(names))
    assert '/joint_states' not in names


def test_parameter_of_the_wrong_type_ends_cleanly(domain_id):
    """-p beta:=0.5 (a number for a list): exit 1, the reason; -p K:=[100,200,100] is accepted."""
    base = [sys.executable, '-m', 'ilc_ros.systems.kuc1991.nodes.controller', '--ros-args',
            '--params-file', CONFIG]
    out = subprocess.run(base + ['-p', 'beta:=0.5'], env=env_for(domain_id),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 1
    assert 'beta must be a list' in out.stderr and 'Traceback' not in out.stderr, out.stderr
    out = subprocess.run(base + ['-p', 'memory_mode:=3'], env=env_for(domain_id),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and 'memory_mode' in out.stderr
    assert 'Traceback' not in out.stderr, out.stderr
    out = subprocess.run(base + ['-p', 'shift:=0.5'], env=env_for(domain_id),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and 'shift must be an integer' in out.stderr, out.stderr


def test_integers_for_doubles_are_accepted(ros):
    """-p payload_mass:=5 and K:=[100, 200, 100] (integers) are the numbers the user meant."""
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=params(
        payload_mass=5, n_trials=1, min_subscribers=0, command_timeout=0.1)))
    assert plant.params['payload_mass'] == 5.0 and isinstance(plant.params['payload_mass'], float)
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context, parameter_overrides=params(
        K=[100, 200, 100])))
    assert ctrl.params['K'] == [100.0, 200.0, 100.0]


def test_describe_shows_the_constraints(ros):
    """ros2 param describe: ranges of scalars, constraints of arrays, read-only rows."""
    ctrl = ros.add(Kuc1991ControllerNode(context=ros.context))
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=params(
        n_trials=1, min_subscribers=0, command_timeout=0.1)))
    beta = ctrl.describe_parameter('beta')
    assert beta.additional_constraints == ('exactly 3 values; every element in (0.0, 2.0); '
                                           'takes effect at the next trial boundary (recorded '
                                           'with that trial)')
    assert not beta.read_only
    assert 'every element > 0' in ctrl.describe_parameter('K').additional_constraints
    shift = ctrl.describe_parameter('shift').integer_range[0]
    assert (shift.from_value, shift.to_value) == (0, 100)
    dt = plant.describe_parameter('dt')
    assert dt.floating_point_range[0].to_value == 1.0
    assert dt.additional_constraints.startswith('in (0.0, 1.0]; read-only while running')
    assert dt.read_only
    assert plant.describe_parameter('torque_limits').read_only


def test_latest_metrics_for_a_late_subscriber_and_plottable_values(ros):
    """A subscriber joining after 3 iterations gets iteration 3 (not 1); the values are numbers."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray
    from ilc_ros.ros import conversions as conv
    ros.add(Kuc1991ControllerNode(context=ros.context))
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=params(
        t_f=0.5, n_trials=3, payload_first_trial=0, exit_when_done=True)))
    assert ros.spin_until(lambda: plant.done, timeout=60)
    ros.spin_for(0.5)
    late = ros.add(__import__('rclpy').create_node('late', context=ros.context))
    got, values = [], []
    late.create_subscription(DiagnosticArray, 'ilc/metrics', got.append, qos.PER_TRIAL_READER)
    late.create_subscription(Float64MultiArray, 'ilc/metrics_values', values.append,
                             qos.PER_TRIAL_READER)
    assert ros.spin_until(lambda: got and values, timeout=10)
    ros.spin_for(0.3)
    iterations = [conv.parse_values(s)['iteration'] for m in got for s in m.status
                  if s.name.endswith('/iteration')]
    assert iterations == [3]
    labels = [d.label for d in values[-1].layout.dim]
    data = dict(zip(labels, values[-1].data))
    assert data['iteration'] == 3.0
    assert {'rms_e.1', 'rms_e.2', 'rms_e.3', 'rms_de.1', 'K.2'} <= set(data)
    status = next(s for m in got for s in m.status if s.name.endswith('/iteration'))
    raw = {kv.key: kv.value for kv in status.values}
    assert json.loads(raw['rms_e']) == pytest.approx([data['rms_e.1'], data['rms_e.2'],
                                                      data['rms_e.3']])


def test_run_forever_stops_after_consecutive_aborts(ros):
    """n_trials 0 with nothing answering: after max_consecutive_aborts the run stops, ERROR."""
    from diagnostic_msgs.msg import DiagnosticArray
    from ilc_ros.ros import conversions as conv
    probe = ros.add(__import__('rclpy').create_node('probe', context=ros.context))
    statuses = []
    probe.create_subscription(DiagnosticArray, 'ilc/trial_status',
                              lambda m: statuses.extend(m.status), qos.PER_TRIAL_READER)
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=params(
        n_trials=0, min_subscribers=0, command_timeout=0.1, max_consecutive_aborts=3,
        exit_when_done=True)))
    assert ros.spin_until(lambda: plant.done, timeout=20)
    assert plant.n_aborted == 3 and plant.exit_code == 1
    assert ros.spin_until(lambda: any(s.name.endswith('/run') for s in statuses), timeout=5)
    run = next(s for s in statuses if s.name.endswith('/run'))
    assert conv.status_level(run) == 2 and run.message.startswith('stopped: 3 consecutive')
    assert 'max_consecutive_aborts' in conv.parse_values(run)['reason']


def test_package_processes_stay_on_loopback_unless_told_otherwise():
    """ROS_AUTOMATIC_DISCOVERY_RANGE defaults to LOCALHOST; a user's explicit setting wins."""
    from ilc_ros.cli.common import ros_environment
    assert ros_environment(7, env={})['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert ros_environment(7, env={})['ROS_DOMAIN_ID'] == '7'
    assert ros_environment(7, env={'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'})[
        'ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'


@pytest.mark.parametrize('args, words', [
    (['nosuchsystem'], ['unknown system', 'kuc1991']),
    (['kuc1991', '--iterations', '0'], ['--iterations must be >= 1']),
    (['--set', 'controller.beta=0.5'], ['beta must be a list']),
    (['--set', 'controller.nope=1'], ["no parameter 'nope'"]),
    (['--set', 'beta'], ['NODE.PARAM=VALUE']),
    (['--params', '/nonexistent.yaml'], ['cannot read parameter file']),
    (['jiang2002', '--box', '-1'], ['box must be > 0.0']),
    (['--domain-id', '500'], ['0..101']),
])
def test_experiment_refuses_bad_input_cleanly(args, words, tmp_path, domain_id):
    """A user's mistake: exit code 2, one line naming it, no traceback, no node started."""
    out = subprocess.run([sys.executable, '-m', 'ilc_ros.cli.experiment', *args, '--bag',
                          str(tmp_path / 'bag')], env=env_for(domain_id), capture_output=True,
                         text=True, timeout=60, cwd=str(ROOT))
    assert out.returncode == 2, (args, out.stdout, out.stderr)
    assert 'Traceback' not in out.stderr
    for word in words:
        assert word in out.stderr, (args, out.stderr)
    assert not (tmp_path / 'bag').exists()


def test_analyze_with_no_completed_trial_exits_2(ros, tmp_path):
    """A bag whose trials all aborted: ilc_analyze says so and exits 2 (no traceback)."""
    from ilc_ros.ros.recorder import TrialRecorderNode
    bag = str(tmp_path / 'aborted')
    rec = ros.add(TrialRecorderNode(context=ros.context, parameter_overrides=params(
        bag_path=bag)))
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=params(
        t_f=0.5, n_trials=2, command_timeout=0.2, exit_when_done=True, min_subscribers=0)))
    assert ros.spin_until(lambda: plant.done and rec.run_status is not None, timeout=30)
    rec.close()
    out = subprocess.run([sys.executable, '-m', 'ilc_ros.cli.analyze', bag],
                         env=env_for(ros.domain_id),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stderr
    assert 'no trial was completed' in out.stderr and 'Traceback' not in out.stderr
