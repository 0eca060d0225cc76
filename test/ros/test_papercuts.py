"""Issue 18's papercuts, each as a user met it: --help, integer set, a bad --set, wording, logs."""

import importlib
import os
from pathlib import Path
import subprocess
import sys

import pytest
from rclpy.parameter import Parameter

from ilc_ros.systems import all_systems

ROOT = Path(__file__).resolve().parents[2]
NODES = [(n.executable, n.entry) for s in all_systems() for n in s.nodes] + [
    ('trial_recorder', 'ilc_ros.ros.recorder:main')]


def env_for(domain_id):
    """Environment of a tool process on its own domain, on loopback."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED='1',
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    return env


@pytest.mark.parametrize('exe, entry', NODES, ids=[exe for exe, _ in NODES])
def test_help_prints_usage_and_exits_0_without_starting_ros(exe, entry, capsys, monkeypatch):
    """``<node> --help`` / ``-h``: the usage and the parameters, exit 0, rclpy not initialised."""
    import rclpy
    module, func = entry.split(':')
    main = getattr(importlib.import_module(module), func)
    started = []
    monkeypatch.setattr(rclpy, 'init', lambda *a, **k: started.append(True))
    for flag in ('--help', '-h'):
        assert main([exe, flag]) == 0
        out = capsys.readouterr().out
        assert out.startswith(f'usage: {exe} ') and 'ROS parameters' in out, out
    assert not started


def test_only_the_nodes_own_arguments_ask_for_help():
    """-h after --ros-args belongs to ROS: it does not stop the node from starting."""
    from ilc_ros.ros.node import _wants_help
    assert _wants_help(['kuc1991_plant', '-h']) and _wants_help(['x', '--help', '--ros-args'])
    assert not _wants_help(['kuc1991_plant', '--ros-args', '-p', 'a:=1', '-h'])
    assert not _wants_help(['kuc1991_plant'])


def test_help_of_a_console_script(domain_id):
    """The installed-style entry: ``python -m ...plant --help`` prints the table and exits 0."""
    out = subprocess.run([sys.executable, '-m', 'ilc_ros.systems.kuc1991.nodes.plant', '--help'],
                         env=env_for(domain_id), capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert 'payload_mass (default 5.0)' in out.stdout and 'Traceback' not in out.stderr


def test_an_integer_for_a_float_parameter_is_accepted_at_run_time(ros):
    """``ros2 param set /kuc1991_plant payload_mass 2`` (an integer) sets 2.0, lists too."""
    from ilc_ros.systems.kuc1991.nodes.plant import Kuc1991PlantNode
    plant = ros.add(Kuc1991PlantNode(context=ros.context, parameter_overrides=[
        Parameter('n_trials', value=1), Parameter('min_subscribers', value=0),
        Parameter('command_timeout', value=0.1)]))
    results = plant.set_parameters([Parameter('payload_mass', value=2)])
    assert results[0].successful, results[0].reason
    assert plant.params['payload_mass'] == 2.0 and isinstance(plant.params['payload_mass'], float)
    assert plant.get_parameter('payload_mass').type_ == Parameter.Type.DOUBLE
    # The parameter service (ros2 param set) goes through set_parameters_atomically.
    assert plant.set_parameters_atomically([Parameter('payload_mass', value=3)]).successful
    assert plant.params['payload_mass'] == 3.0
    assert plant.set_parameters([Parameter('payload_mass', value=2)])[0].successful
    results = plant.set_parameters([Parameter('disturbance_offset', value=[1, 0, 2])])
    assert results[0].successful, results[0].reason
    assert plant.params['disturbance_offset'] == [1.0, 0.0, 2.0]
    # Still checked: a negative mass and a string are refused, the value unchanged.
    assert not plant.set_parameters([Parameter('payload_mass', value=-3)])[0].successful
    assert not plant.set_parameters([Parameter('payload_mass', value='2')])[0].successful
    assert plant.params['payload_mass'] == 2.0
    # An integer row keeps refusing a float (nothing is narrowed).
    assert not plant.set_parameters([Parameter('n_trials', value=2.5)])[0].successful


def test_a_bad_set_is_refused_before_anything_starts(tmp_path, domain_id):
    """A value the node's own check refuses (t_f not a whole number of dt): exit 2, no bag."""
    bag = tmp_path / 'bag'
    out = subprocess.run([sys.executable, '-m', 'ilc_ros.cli.experiment', 'kuc1991',
                          '--set', 'plant.t_f=6.0021', '--bag', str(bag)],
                         env=env_for(domain_id), capture_output=True, text=True, timeout=60,
                         cwd=str(ROOT))
    assert out.returncode == 2, (out.stdout, out.stderr)
    assert 'kuc1991_plant: t_f (6.0021 s) must be a whole number of samples dt' in out.stderr
    assert 'Traceback' not in out.stderr and not bag.exists()


def test_node_checks_run_before_start_for_every_system():
    """Every experiment node's own check passes the defaults and catches a bad combination."""
    from ilc_ros.cli.experiment import node_cross_check
    for system in all_systems():
        defaults = system.settings()
        for node in system.experiment_nodes:
            assert node_cross_check(system, node, defaults[node.executable]) is None
            names = {s.name for s in node.table}
            if {'t_f', 'dt'} <= names and node.role == 'plant':
                bad = dict(defaults[node.executable], t_f=defaults[node.executable]['dt'] * 2.5)
                assert 'whole number of samples' in node_cross_check(system, node, bad)


def test_the_projector_axis_error_names_the_axis_not_joints():
    """A 2-vector for a projector axis: the message says 3 values, no word of joints."""
    from ilc_ros.core.params import check_value
    from ilc_ros.systems.tseng1991.params import CONTROLLER_PARAMS
    spec = next(s for s in CONTROLLER_PARAMS if s.name == 'projector_x_axis')
    reason = check_value(spec, [1.0, 0.0])
    assert reason == 'projector_x_axis must have 3 values; got 2'
    assert 'joint' not in reason


def test_system_nodes_rate_limit_with_lograte_not_rclpy_throttle():
    """No system node uses rclpy's throttle (1 ms a call even when dropped): LogRate instead."""
    offenders = []
    for path in sorted((ROOT / 'ilc_ros' / 'systems').glob('*/nodes/*.py')):
        if 'throttle_duration_sec' in path.read_text(encoding='utf-8'):
            offenders.append(str(path.relative_to(ROOT)))
    assert not offenders
    for module in ('jiang2002.nodes.controller', 'jiang2002.nodes.features',
                   'tseng1991.nodes.laser_grid'):
        text = (ROOT / 'ilc_ros' / 'systems' / (module.replace('.', '/') + '.py')).read_text(
            encoding='utf-8')
        assert 'LogRate(' in text, module


def test_a_second_run_on_the_same_domain_is_refused(tmp_path, domain_id):
    """Another run's kuc1991_plant already on the domain: exit 2 naming it, not mixed trials."""
    import rclpy
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain_id)
    stray = rclpy.create_node('kuc1991_plant', context=context)
    try:
        out = subprocess.run([sys.executable, '-m', 'ilc_ros.cli.experiment', 'kuc1991',
                              '--iterations', '3', '--set', 'plant.t_f=0.5', '--no-progress',
                              '--no-figure', '--bag', str(tmp_path / 'bag')],
                             env=env_for(domain_id), capture_output=True, text=True,
                             timeout=120, cwd=str(ROOT))
    finally:
        stray.destroy_node()
        rclpy.try_shutdown(context=context)
    assert out.returncode == 2, (out.stdout, out.stderr)
    assert f'another run uses ROS_DOMAIN_ID {domain_id} in namespace /: kuc1991_plant run ' \
        'twice there' in out.stderr, out.stderr
    assert 'Traceback' not in out.stderr
