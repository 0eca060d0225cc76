"""Every registered system, walked from the registry: settings, topics, executables, a short run.

For each system: its YAML in config/ equals its parameter tables' defaults; every topic it
declares has a findable definition, a known QoS profile and a publishing node; its executables
are installed; a short experiment runs in-process (batch) and over DDS, the bag is analysed, the
topics recorded are exactly the ones the system declares, and the ROS run's figures equal the
batch run's. (That its core imports no rclpy is test_layout.py's walk.)
"""

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from ilc_ros.bag import message_definition, open_bag
from ilc_ros.core.params import check_value, RECORDER_PARAMS
from ilc_ros.systems import all_systems, DEFAULT, get, names, REGISTRY
from ilc_ros.systems.base import load

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = list(names())


def test_registry_names_and_default():
    """The registry names each system once, as its folder; kuc1991 is the default."""
    assert DEFAULT == 'kuc1991' and DEFAULT in REGISTRY
    for name in SYSTEMS:
        system = get(name)
        assert system.name == name
        assert (ROOT / 'ilc_ros' / 'systems' / name / '__init__.py').exists()
    with pytest.raises(KeyError, match='unknown system'):
        get('nope')


@pytest.mark.parametrize('name', SYSTEMS)
def test_yaml_equals_the_tables_defaults(name):
    """config/<system>.yaml: a /**/<node> section per node (and the recorder), the defaults."""
    system = get(name)
    with open(ROOT / 'config' / system.config_file, encoding='utf-8') as f:
        doc = yaml.safe_load(f)
    recorder = tuple(dataclasses.replace(s, default=name) if s.name == 'system' else s
                     for s in RECORDER_PARAMS)
    tables = {n.executable: n.table for n in system.nodes}
    tables['trial_recorder'] = recorder
    # Keyed /**/<node>: a section applies in any namespace (rclpy matches the wildcard).
    assert set(doc) == {f'/**/{node}' for node in tables}
    for node, table in tables.items():
        params = doc[f'/**/{node}']['ros__parameters']
        assert set(params) == {s.name for s in table}, node
        for spec in table:
            value = params[spec.name]
            assert value == spec.default, (node, spec.name, value, spec.default)
            assert type(value) is type(spec.default), (node, spec.name)
            assert check_value(spec, value) is None


@pytest.mark.parametrize('name', SYSTEMS)
def test_declared_topics_are_well_formed(name):
    """Each topic: a findable message definition, a QoS profile, a publishing node, unique."""
    from ilc_ros.ros import qos
    system = get(name)
    roles = {n.role for n in system.nodes}
    seen = set()
    for topic in system.topics:
        assert topic.name not in seen
        seen.add(topic.name)
        assert message_definition(topic.msgtype)
        assert topic.qos in qos.PROFILES
        assert topic.publisher in roles, topic
        assert not topic.name.startswith('/') or topic.name in ('/clock', '/diagnostics'), \
            f'{topic.name}: topics are relative so a namespace moves them'
    for role in ('plant', 'controller'):
        assert system.node(role).in_experiment
    assert system.topic(system.sample_topic).publisher == 'plant'
    assert system.topic(system.command_topic).publisher == 'controller'
    analysis = load(system.analysis)
    for attr in ('load', 'table', 'claims', 'format_claims', 'figure', 'write_csv'):
        assert callable(getattr(analysis, attr)), (name, attr)
    cli = load(system.cli)
    for attr in ('add_arguments', 'overrides', 'progress_text'):
        assert callable(getattr(cli, attr)), (name, attr)


def test_executables_come_from_the_registry():
    """The installed console scripts are exactly the registry's nodes and tools plus the shared."""
    from importlib.metadata import entry_points, PackageNotFoundError, distribution
    try:
        distribution('ilc_ros')
    except PackageNotFoundError:
        pytest.skip('ilc_ros is not installed (pip install . does it)')
    installed = {ep.name: ep.value for ep in entry_points(group='console_scripts')
                 if ep.value.startswith('ilc_ros.')}
    want = {'trial_recorder': 'ilc_ros.ros.recorder:main',
            'ilc_experiment': 'ilc_ros.cli.experiment:main',
            'ilc_analyze': 'ilc_ros.cli.analyze:main', 'ilc_replay': 'ilc_ros.cli.replay:main'}
    for system in all_systems():
        want.update({n.executable: n.entry for n in system.nodes})
        want.update(system.extra_tools)
    assert {k: v for k, v in installed.items() if k in want} == want
    assert set(want) <= set(installed), set(want) - set(installed)


def _numbers(values):
    out = {}
    for key, value in values.items():
        if isinstance(value, (list, tuple, np.ndarray)):
            arr = np.asarray(value, dtype=object).reshape(-1)
        else:
            arr = [value]
        if len(arr) and all(isinstance(v, (int, float, np.integer, np.floating))
                            and not isinstance(v, (bool, np.bool_)) for v in arr):
            out[key] = np.asarray(arr, dtype=float)
    return out


# spacearm's is the longest (about 25 s); its nodes are covered over DDS by test_spacearm_nodes
# and by the side-by-side run with kuc1991 (test_ros_user), so it runs with the long tests.
@pytest.mark.slow
@pytest.mark.parametrize('name', [pytest.param(n, marks=pytest.mark.long) if n == 'spacearm'
                                  else n for n in SYSTEMS])
def test_short_experiment_in_process_and_over_dds(name, tmp_path, domain_id):
    """Two trials in the batch run and over DDS: same figures; the bag: the declared topics."""
    from ilc_ros.cli.analyze import analyse
    from ilc_ros.cli.experiment import run_experiment
    system = get(name)
    os.environ['PYTHONPATH'] = str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', '')
    overrides = {'plant': {'n_trials': 2}, 'controller': {}}
    if any(s.name == 'memory_path' for s in system.node('controller').table):
        overrides['controller']['memory_path'] = str(tmp_path / 'm.npz')
    batch = load(system.batch)(system.settings(overrides), iterations=2)
    assert [r['iteration'] for r in batch] == [1, 2]
    bag, status = run_experiment(system, str(ROOT / 'config' / system.config_file),
                                 str(tmp_path / 'bag'), overrides, domain_id, progress=False)
    assert status['complete'] == 2 and status['aborted'] == 0, status
    lines = []
    analyse(system, bag, figure=True, out=lines.append)
    assert (tmp_path / 'bag' / 'figure.png').stat().st_size > 20_000
    assert (tmp_path / 'bag' / 'table.csv').exists()
    reader = open_bag(bag)
    required = {t.name for t in system.topics if not t.optional}
    from ilc_ros.ros.recorder import viewer_topics
    viewer = set(viewer_topics(system))
    declared = {t.name for t in system.topics} | viewer
    recorded = {t.lstrip('/') if not t.startswith('/clock') and t not in viewer else t
                for t in reader.topics}
    assert required <= recorded <= declared, (recorded - declared, required - recorded)
    assert reader.custom_data['ilc_ros.system'] == name
    for node in system.experiment_nodes:
        assert f'{node.executable}.parameters' in reader.custom_data
    # The figures the controller published equal the batch run's.
    from ilc_ros.bag.trials import load_trials
    learned = load_trials(bag).learned()
    assert [t.iteration for t in learned] == [1, 2]
    for trial, ref in zip(learned, batch):
        ros, want = _numbers(trial.figures), _numbers(ref)
        common = set(ros) & set(want) - {'iteration', 'start_ns'}
        assert common, (sorted(ros), sorted(want))
        for key in common:
            assert np.all(np.isfinite(ros[key])), (name, key)
            np.testing.assert_allclose(ros[key], want[key], rtol=system.ros_batch_rtol,
                                       atol=1e-12, err_msg=f'{name} {key}')


def test_pip_extras_match_requirements_txt():
    """setup.py's standalone extra lists exactly requirements.txt's runtime dependencies."""
    import ast
    tree = ast.parse((ROOT / 'setup.py').read_text())
    lists = {node.targets[0].id: ast.literal_eval(node.value) for node in tree.body
             if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name)
             and node.targets[0].id in ('RUNTIME', 'TESTS')}
    lines = (ROOT / 'requirements.txt').read_text().splitlines()
    cut = lines.index('# tests only')
    runtime = [ln for ln in lines[:cut] if ln and not ln.startswith('#')]
    tests = [ln for ln in lines[cut:] if ln and not ln.startswith('#')]
    assert sorted(lists['RUNTIME']) == sorted(runtime)
    assert sorted(lists['TESTS']) == sorted(tests)
    locked = {ln.split('==')[0].lower() for ln in (ROOT / 'requirements.lock').read_text()
              .splitlines() if '==' in ln}
    for req in runtime + tests:
        name = req.split('[')[0].split('<')[0].lower().replace('_', '-')
        assert name in {n.replace('_', '-') for n in locked}, f'{req} is not pinned'


WRAPPED = [n for n in SYSTEMS if (ROOT / 'launch' / f'{n}.launch.py').exists()]


@pytest.mark.parametrize('name', WRAPPED)
def test_launch_file_launches_the_system(name):
    """A thin launch/<system>.launch.py (optional) fixes the system of the shared helper."""
    import ast
    tree = ast.parse((ROOT / 'launch' / f'{name}.launch.py').read_text())
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
             and getattr(n.func, 'id', '') == 'system_launch_description']
    assert [ast.literal_eval(c.args[0]) for c in calls] == [name]
    import ilc_ros.ros.launching as launching    # importable without launch installed
    assert callable(launching.system_launch_description)


class _FakeLaunch:
    """Just enough of launch / launch_ros to evaluate our launch descriptions (not installable).

    Records what the description declares and the actions its OpaqueFunction builds.
    """

    def __init__(self, share):
        import types
        self.modules = {}
        self.share = share

        class Described(list):
            pass

        class Declare:
            def __init__(self, name, default_value='', description='', choices=None):
                self.name, self.default, self.choices = name, default_value, choices
                self.description = description

        class Opaque:
            def __init__(self, function):
                self.function = function

        class Action:
            def __init__(self, *args, **kwargs):
                self.args, self.kwargs = args, kwargs

        class Node(Action):
            pass

        def module(name, **attrs):
            mod = types.ModuleType(name)
            mod.__dict__.update(attrs)
            self.modules[name] = mod
        module('launch', LaunchDescription=Described)
        module('launch.actions', DeclareLaunchArgument=Declare, OpaqueFunction=Opaque,
               EmitEvent=Action, RegisterEventHandler=Action)
        module('launch.event_handlers', OnProcessExit=Action)
        module('launch.events', Shutdown=Action)
        module('launch_ros', actions=None)
        module('launch_ros.actions', Node=Node)
        module('ament_index_python.packages',
               get_package_share_directory=lambda pkg: str(self.share))
        self.Node = Node


@pytest.fixture
def fake_launch(tmp_path, monkeypatch):
    """Put the stand-in for launch/launch_ros in sys.modules (a share folder with no config)."""
    import sys
    fake = _FakeLaunch(tmp_path / 'share')
    for mod, obj in fake.modules.items():
        monkeypatch.setitem(sys.modules, mod, obj)
    return fake


def _describe(file):
    import runpy
    return runpy.run_path(str(ROOT / 'launch' / file))['generate_launch_description']()


def _launch(fake, description, **arguments):
    """Evaluate a description with ``name:=value`` arguments: its ros Nodes (or the error)."""
    import types
    opaque = [a for a in description if hasattr(a, 'function')]
    assert len(opaque) == 1
    context = types.SimpleNamespace(launch_configurations={
        **{a.name: a.default for a in description if hasattr(a, 'name')}, **arguments})
    actions = opaque[0].function(context)
    return [a for a in actions if isinstance(a, fake.Node)], actions


@pytest.mark.parametrize('name', SYSTEMS)
def test_generic_launch_starts_each_systems_nodes(name, fake_launch):
    """system.launch.py system:=NAME: the recorder and the experiment nodes, each its values.

    Evaluated with a stand-in for launch/launch_ros (not installable here); a system without
    an installed config gets one generated from its tables; each node is given exactly its
    values of it (as ilc_experiment resolves them); the launch ends with the plant.
    """
    from ilc_ros.cli.common import node_params, read_params_file
    from ilc_ros.ros.launching import ARGUMENTS
    description = _describe('system.launch.py')
    declared = {a.name: a for a in description if hasattr(a, 'name')}
    assert list(declared) == list(ARGUMENTS)
    for arg in declared.values():                          # --show-args documents each
        assert len(arg.description) > 20, arg.name
    assert name in declared['system'].choices
    nodes, actions = _launch(fake_launch, description, system=name)
    system = get(name)
    want = ['trial_recorder'] + [n.executable for n in system.experiment_nodes]
    assert [n.kwargs['executable'] for n in nodes] == want
    assert not (fake_launch.share / 'config').exists()     # generated from the tables:
    same = fake_launch.share.parent / system.config_file
    same.write_text(system.config_text())
    resolved = node_params(system, read_params_file(str(same)))
    plant = system.node('plant').executable
    for node in nodes:
        exe = node.kwargs['executable']
        params, = node.kwargs['parameters']
        extra = {'exit_when_done': True, 'min_subscribers': 2} if exe == plant else {}
        if exe == 'trial_recorder':
            extra = {'system': name, 'bag_path': ''}
        assert params == dict(resolved[exe], **extra), exe
        assert node.kwargs['remappings'] == [] and node.kwargs['namespace'] == ''
    handlers = [a for a in actions if not isinstance(a, fake_launch.Node)]
    assert len(handlers) == 1                              # the plant's exit ends the launch
    assert handlers[0].args[0].kwargs['target_action'].kwargs['executable'] == plant


def test_launch_in_a_namespace_with_the_runs_settings(fake_launch, tmp_path):
    """namespace:=r1: every node, the recorder too, on /r1/clock; a bare-keyed file applies."""
    params = tmp_path / 'p.yaml'
    params.write_text('kuc1991_controller:\n  ros__parameters:\n    beta: [0.3, 0.3, 0.3]\n')
    nodes, _ = _launch(fake_launch, _describe('kuc1991.launch.py'), namespace='r1',
                       params_file=str(params), n_trials='3', mode='realtime', law='pd_q',
                       bag_path=str(tmp_path / 'bag'), domain_id='17')
    by = {n.kwargs['executable']: n.kwargs for n in nodes}
    assert set(by) == {'trial_recorder', 'kuc1991_plant', 'kuc1991_controller'}
    for kwargs in by.values():
        assert kwargs['namespace'] == 'r1'
        assert kwargs['remappings'] == [('/clock', '/r1/clock')]
        assert kwargs['additional_env'] == {'ROS_DOMAIN_ID': '17'}
    assert by['kuc1991_controller']['parameters'] == [{'beta': [0.3] * 3, 'law': 'pd_q'}]
    assert by['kuc1991_plant']['parameters'] == [{'n_trials': 3, 'mode': 'realtime',
                                                  'exit_when_done': True,
                                                  'min_subscribers': 2}]
    assert by['trial_recorder']['parameters'][0]['bag_path'] == str(tmp_path / 'bag')


@pytest.mark.parametrize('file, arguments, words', [
    ('system.launch.py', {'params_file': '/nonexistent.yaml'}, ['no such file']),
    ('system.launch.py', {'n_trails': '3'}, ["unknown launch argument 'n_trails'",
                                             "closest known: 'n_trials'"]),
    ('kuc1991.launch.py', {'system': 'spacearm'}, ["unknown launch argument 'system'"]),
    ('system.launch.py', {'system': 'kuc199'}, ["closest known: 'kuc1991'"]),
    ('system.launch.py', {'law': 'foo'}, ["law must be one of ['kuc', 'norm_optimal'"]),
    ('system.launch.py', {'system': 'tseng1991', 'law': 'kuc'}, ['has no learning law']),
    ('system.launch.py', {'n_trials': 'many'}, ['not an integer']),
    ('system.launch.py', {'n_trials': '-1'}, ['n_trials']),
    ('system.launch.py', {'nodes': 'plant,controler'}, ["closest known: 'controller'"]),
    ('system.launch.py', {'record': 'yes'}, ['true or false']),
    ('system.launch.py', {'domain_id': '500'}, ['0..101']),
])
def test_launch_refuses_with_one_line(file, arguments, words, fake_launch, tmp_path):
    """A missing file, an unknown argument or name, a bad value: one line, nothing started."""
    bad = tmp_path / 'bad.yaml'
    bad.write_text('kuc1991_controler:\n  ros__parameters:\n    beta: [0.3, 0.3, 0.3]\n')
    with pytest.raises(RuntimeError) as err:
        _launch(fake_launch, _describe(file), **arguments)
    text = str(err.value)
    assert text.startswith('ilc_ros launch refused: ') and '\n' not in text
    for word in words:
        assert word in text, text
    with pytest.raises(RuntimeError, match="unknown node section 'kuc1991_controler'"):
        _launch(fake_launch, _describe('kuc1991.launch.py'), params_file=str(bad))


@pytest.mark.parametrize('name', SYSTEMS)
def test_every_node_of_every_system_is_launchable(name, fake_launch):
    """nodes:=all starts every node of the system; each role alone by nodes:=ROLE."""
    system = get(name)
    description = _describe('system.launch.py')
    nodes, _ = _launch(fake_launch, description, system=name, nodes='all', record='false')
    assert [n.kwargs['executable'] for n in nodes] == [n.executable for n in system.nodes]
    for spec in system.nodes:
        nodes, _ = _launch(fake_launch, description, system=name, nodes=spec.role,
                           record='false')
        assert [n.kwargs['executable'] for n in nodes] == [spec.executable]


def test_features_launch_file(fake_launch):
    """launch/jiang2002_features.launch.py: the marker extractor alone, with its parameters."""
    nodes, actions = _launch(fake_launch, _describe('jiang2002_features.launch.py'),
                             namespace='cam')
    assert [n.kwargs['executable'] for n in nodes] == ['jiang2002_features'] == \
        [a.kwargs['executable'] for a in actions]
    table = {s.name: s.default for s in get('jiang2002').node('features').table}
    assert nodes[0].kwargs['parameters'] == [table]


@pytest.mark.parametrize('name', WRAPPED)
def test_wrappers_declare_law_only_where_there_is_one(name, fake_launch):
    """launch/<system>.launch.py: no system argument; law with the system's choices, if any."""
    from ilc_ros.ros.launching import law_param
    declared = {a.name: a for a in _describe(f'{name}.launch.py') if hasattr(a, 'name')}
    assert 'system' not in declared
    param = law_param(get(name))
    assert ('law' in declared) == (param is not None)
    if param is not None:
        choices = get(name).node('controller').table
        choices = next(s.choices for s in choices if s.name == param)
        assert all(c in declared['law'].description for c in choices)
