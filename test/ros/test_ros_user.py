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
    # No convergence report: it is published when its worker is done, which may be after
    # these short trials (the publisher keeps only the latest message).
    ros.add(Kuc1991ControllerNode(context=ros.context,
                                  parameter_overrides=params(check_convergence=False)))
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


def test_unknown_parameter_stops_a_node_before_it_starts(domain_id):
    """-p betta:=0.5: exit 1, one line naming it and the closest known name, nothing started.

    The shipped /**/<node> file (every node's names) and rclpy's own parameters are accepted.
    """
    base = [sys.executable, '-m', 'ilc_ros.systems.kuc1991.nodes.controller', '--ros-args',
            '--params-file', CONFIG, '-r', '__ns:=/r1']
    out = subprocess.run(base + ['-p', 'betta:=0.5'], env=env_for(domain_id),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 1, out.stderr
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert lines == ["[kuc1991_controller] error: unknown parameter 'betta' (closest known: "
                     "'beta'): no node declares it"], out.stderr
    assert 'controller ready' not in out.stdout + out.stderr


def test_start_parameters_known_from_the_system_are_accepted():
    """A name another node of the system declares (a shared /** section) is not unknown."""
    from ilc_ros.ros.parameters import unknown_parameter
    own, others = {'n_trials', 't_f'}, {'beta', 'K'}
    assert unknown_parameter({'beta', 'use_sim_time', 't_f',
                              'qos_overrides./clock.subscription.depth'}, own, others) is None
    assert unknown_parameter({'n_trails'}, own, others) == \
        "unknown parameter 'n_trails' (closest known: 'n_trials'): no node declares it"
    assert "closest known: 'beta'" in unknown_parameter({'betta'}, own, others)


@pytest.mark.parametrize('text, words', [
    ('kuc1991_controler:\n  ros__parameters:\n    beta: [0.3, 0.3, 0.3]\n',
     ["unknown node section 'kuc1991_controler'", "closest known: 'kuc1991_controller'"]),
    ('/**:\n  ros__parameters:\n    betta: [0.3, 0.3, 0.3]\n',
     ["unknown parameter 'betta'", "closest known: 'beta'"]),
    ('/**/kuc1991_plant:\n  ros__parameters:\n    n_trails: 3\n',
     ["kuc1991_plant: unknown parameter 'n_trails'", "closest known: 'n_trials'"]),
    ('/r2/kuc1991_plant:\n  ros__parameters:\n    n_trials: 3\n',
     ['section /r2/kuc1991_plant does not apply to /kuc1991_plant']),
])
def test_unknown_names_in_a_parameter_file_are_refused(text, words, tmp_path):
    """A misspelled section or parameter: a UsageError naming it and the closest name."""
    from ilc_ros.cli.common import node_params, read_params_file, UsageError
    from ilc_ros.systems import get
    params = tmp_path / 'p.yaml'
    params.write_text(text)
    with pytest.raises(UsageError) as err:
        node_params(get('kuc1991'), read_params_file(str(params)), None, str(params))
    for word in words:
        assert word in str(err.value)


def test_set_names_are_checked():
    """--set controller.betta / controler.beta: the one line names it and the closest name."""
    from ilc_ros.cli.common import parse_set, set_by_executable, UsageError
    from ilc_ros.systems import get
    system = get('kuc1991')
    assert set_by_executable(system, parse_set(['controller.beta=[0.5,0.5,0.5]'])) == {
        'kuc1991_controller': {'beta': [0.5, 0.5, 0.5]}}
    with pytest.raises(UsageError, match="no parameter 'betta' .closest known: 'beta'"):
        set_by_executable(system, parse_set(['controller.betta=[0.5,0.5,0.5]']))
    with pytest.raises(UsageError, match="no node 'controler' .closest known: 'controller'"):
        set_by_executable(system, parse_set(['controler.beta=[0.5,0.5,0.5]']))


def test_experiment_refuses_a_misspelled_section(tmp_path, domain_id):
    """ilc_experiment --params F with kuc1991_controler: exit 2, one line, no bag created."""
    params = tmp_path / 'p.yaml'
    params.write_text('kuc1991_controler:\n  ros__parameters:\n    beta: [0.3, 0.3, 0.3]\n')
    out = subprocess.run([sys.executable, '-m', 'ilc_ros.cli.experiment', '--params',
                          str(params), '--bag', str(tmp_path / 'bag')], env=env_for(domain_id),
                         capture_output=True, text=True, timeout=60, cwd=str(ROOT))
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip().splitlines() == [
        f"ilc_experiment: error: {params}: unknown node section 'kuc1991_controler' (closest "
        "known: 'kuc1991_controller'); the nodes of kuc1991: kuc1991_plant, "
        'kuc1991_controller, trial_recorder'], out.stderr
    assert not (tmp_path / 'bag').exists()


def test_parameter_file_forms_resolve_alike():
    """Bare names, /**, /**/node and a dump's /ns/node (nested names) give the same values."""
    from ilc_ros.cli.common import node_params, read_params_file, UsageError
    from ilc_ros.systems import get
    system = get('kuc1991')
    shipped = node_params(system, read_params_file(CONFIG), 'r1')
    assert shipped['kuc1991_controller']['beta'] == [0.6, 0.6, 0.6]
    forms = {
        'bare': 'kuc1991_controller:\n  ros__parameters:\n    beta: [0.3, 0.3, 0.3]\n',
        'all': '/**:\n  ros__parameters:\n    beta: [0.3, 0.3, 0.3]\n    use_sim_time: true\n',
        'wild': '/**/kuc1991_controller:\n  ros__parameters:\n    beta: [0.3, 0.3, 0.3]\n',
        'dump': '/r1/kuc1991_controller:\n  ros__parameters:\n    beta: [0.3, 0.3, 0.3]\n'
                '    qos_overrides:\n      /clock:\n        subscription:\n          depth: 1\n'
                '    start_type_description_service: true\n',
    }
    import tempfile
    for form, text in forms.items():
        with tempfile.NamedTemporaryFile('w', suffix='.yaml') as f:
            f.write(text)
            f.flush()
            got = node_params(system, read_params_file(f.name), 'r1')
        assert got['kuc1991_controller']['beta'] == [0.3, 0.3, 0.3], form
        assert 'beta' not in got['kuc1991_plant'], form       # not the plant's parameter
    assert got['kuc1991_controller']['qos_overrides./clock.subscription.depth'] == 1
    with pytest.raises(UsageError, match='does not apply to /kuc1991_controller'):
        node_params(system, [('/r1/kuc1991_controller', {'beta': [0.3] * 3})], None)


def test_two_systems_side_by_side_on_one_graph(ros, tmp_path):
    """kuc1991 in /ra and spacearm in /rb on one graph, each with its own clock: no trial lost.

    Plant, controller and recorder of each remap /clock to /<ns>/clock together (what
    ilc_experiment --namespace and the launch file do); the long test below runs the two
    ilc_experiment processes.
    """
    from ilc_ros.bag import open_bag
    from ilc_ros.ros.recorder import TrialRecorderNode
    from ilc_ros.systems.spacearm.nodes.controller import SpaceArmControllerNode
    from ilc_ros.systems.spacearm.nodes.plant import SpaceArmPlantNode
    runs = {'ra': ('kuc1991', Kuc1991ControllerNode, Kuc1991PlantNode, {},
                   {'payload_first_trial': 0}),
            'rb': ('spacearm', SpaceArmControllerNode, SpaceArmPlantNode,
                   {'controller': 'computed_torque'}, {})}
    plants, recorders = {}, {}
    for ns, (name, ctrl_cls, plant_cls, ctrl_params, plant_params) in runs.items():
        clock = ['--ros-args', '-r', f'/clock:=/{ns}/clock']
        recorders[ns] = ros.add(TrialRecorderNode(
            context=ros.context, namespace=ns, cli_args=clock, parameter_overrides=params(
                system=name, bag_path=str(tmp_path / ns))))
        ros.add(ctrl_cls(context=ros.context, namespace=ns, cli_args=clock,
                         parameter_overrides=params(**ctrl_params)))
        plants[ns] = ros.add(plant_cls(
            context=ros.context, namespace=ns, cli_args=clock, parameter_overrides=params(
                t_f=0.5, n_trials=2, exit_when_done=True, min_subscribers=2, **plant_params)))
    assert ros.spin_until(lambda: all(p.done for p in plants.values()), timeout=120)
    for ns, plant in plants.items():
        assert plant.n_complete == 2 and plant.n_aborted == 0, (ns, plant.last_abort_reason)
    assert ros.spin_until(lambda: all(r.settings_recorded and r.run_status
                                      for r in recorders.values()), timeout=10)
    for ns, rec in recorders.items():
        rec.close()
        reader = open_bag(str(tmp_path / ns))
        assert f'/{ns}/clock' in reader.topics and '/clock' not in reader.topics, reader.topics
        assert reader.custom_data['ilc_ros.namespace'] == f'/{ns}'


@pytest.mark.long
def test_two_systems_side_by_side_on_one_domain(tmp_path, domain_id):
    """kuc1991 in /ra and spacearm in /rb, two ilc_experiment runs at once on one domain.

    Each has its own clock (/ra/clock, /rb/clock: plant, controller and recorder remapped
    together): every trial of both completes. The kuc1991 file is keyed by the bare node name,
    yet applies in the namespace, and the bag records the value the controller ran with
    (read back from it).
    """
    from ilc_ros.bag import open_bag
    params = tmp_path / 'bare.yaml'
    params.write_text('kuc1991_controller:\n  ros__parameters:\n    beta: [0.3, 0.3, 0.3]\n')
    common = ['--iterations', '2', '--set', 'plant.t_f=0.5', '--no-figure', '--no-progress',
              '--domain-id', str(domain_id)]
    runs = {
        'ra': ['kuc1991', '--params', str(params), '--set', 'plant.payload_first_trial=0'],
        'rb': ['spacearm', '--controller', 'computed_torque'],
    }
    procs = {ns: subprocess.Popen(
        [sys.executable, '-m', 'ilc_ros.cli.experiment', *args, *common, '--namespace', ns,
         '--bag', str(tmp_path / ns)], env=env_for(domain_id), stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True, cwd=str(ROOT)) for ns, args in runs.items()}
    outs = {ns: p.communicate(timeout=240)[0] for ns, p in procs.items()}
    for ns, p in procs.items():
        assert p.returncode == 0, outs[ns][-2000:]
        assert 'all 2 trials completed' in outs[ns] and '0 aborted' in outs[ns], outs[ns]
        reader = open_bag(str(tmp_path / ns))
        assert f'/{ns}/clock' in reader.topics and '/clock' not in reader.topics
        assert reader.custom_data['ilc_ros.namespace'] == f'/{ns}'
    ran = json.loads(open_bag(str(tmp_path / 'ra')).custom_data['kuc1991_controller.parameters'])
    assert ran['beta'] == [0.3, 0.3, 0.3]
    assert '/ra/kuc1991_controller:' in (tmp_path / 'ra' / 'parameters.yaml').read_text()


def param_dump(node, target, spin_until):
    """``ros2 param dump target`` through rclpy's services, in ros2param's exact format.

    As ros2param/verb/dump.py (jazzy) writes it: every listed name, sorted, values by
    ``parameter_value_to_python``, nested on '.', under the node's full name with
    ``ros__parameters``, ``yaml.dump(default_flow_style=False)`` (checked byte for byte
    against ``ros2 param dump`` of a namespaced controller).
    """
    from rcl_interfaces.srv import GetParameters, ListParameters
    from rclpy.parameter import parameter_value_to_python
    import yaml

    def call(srv, name, request):
        client = node.create_client(srv, f'{target}/{name}')
        assert spin_until(client.service_is_ready)
        future = client.call_async(request)
        assert spin_until(future.done)
        node.destroy_client(client)
        return future.result()

    names = sorted(call(ListParameters, 'list_parameters', ListParameters.Request()).result.names)
    values = call(GetParameters, 'get_parameters', GetParameters.Request(names=names)).values
    out = {target: {'ros__parameters': {}}}
    for name, value in zip(names, values):
        split = name.split('.', 1)           # DumpVerb.insert_dict
        where = out[target]['ros__parameters']
        while len(split) > 1:
            where = where.setdefault(split[0], {})
            split = split[1].split('.', 1)
        where[split[0]] = parameter_value_to_python(value)
    return yaml.dump(out, default_flow_style=False) + '\n'      # print() adds one


def test_param_dump_round_trips(ros, tmp_path):
    """A dump of a running controller in /r1 (beta 0.3, K changed) given back reproduces it.

    The dump (rclpy's own use_sim_time and start_type_description_service included, under
    /r1/kuc1991_controller) passes the start-up check of a node, starts a node with exactly
    the dumped values, and gives ilc_experiment the same settings.
    """
    import rclpy
    import yaml
    from ilc_ros.cli.common import node_params, read_params_file
    from ilc_ros.cli.experiment import check_settings
    from ilc_ros.ros.node import check_start_parameters
    from ilc_ros.systems import get
    ctrl = ros.add(Kuc1991ControllerNode(
        context=ros.context, namespace='r1', parameter_overrides=params(
            beta=[0.3, 0.4, 0.5], K=[110.0, 210.0, 120.0], law='pd_q')))
    client = ros.add(rclpy.create_node('dumper', context=ros.context))
    text = param_dump(client, '/r1/kuc1991_controller', ros.spin_until)
    dump = tmp_path / 'dump.yaml'
    dump.write_text(text)
    doc = yaml.safe_load(text)
    body = doc['/r1/kuc1991_controller']['ros__parameters']
    assert {'use_sim_time', 'start_type_description_service'} <= set(body)
    assert body['beta'] == [0.3, 0.4, 0.5] and body['law'] == 'pd_q'
    system = get('kuc1991')
    resolved = node_params(system, read_params_file(str(dump)), 'r1')
    want = {name: ctrl.params[name] for name in ctrl.params.values}
    assert check_settings(system, resolved, {})['kuc1991_controller'] == want
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=ros.domain_id,
               args=['--ros-args', '--params-file', str(dump)])
    try:
        assert check_start_parameters(Kuc1991ControllerNode, 'kuc1991_controller',
                                      context=context) is None
        again = Kuc1991ControllerNode(context=context, namespace='r1')
        try:
            assert again.params.values == ctrl.params.values
        finally:
            again.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
