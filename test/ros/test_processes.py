"""The real executables as separate processes over DDS: the experiment, recording, faults."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from ilc_ros.core.errors import BagError

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..', '..'))
CONFIG = os.path.join(ROOT, 'config', 'kuc1991.yaml')


def module_of(executable):
    """Return the module of a console script (from the registry)."""
    from ilc_ros.systems import all_systems
    if executable == 'trial_recorder':
        return 'ilc_ros.ros.recorder'
    for system in all_systems():
        for node in system.nodes:
            if node.executable == executable:
                return node.entry.partition(':')[0]
    raise KeyError(executable)


def env_for(domain_id):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED='1',
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env['PYTHONPATH'] = ROOT + os.pathsep + env.get('PYTHONPATH', '')
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    return env


class Procs:
    """Started processes, always stopped (SIGINT, then SIGKILL) at the end of a test."""

    def __init__(self, env):
        self.env = env
        self.procs = []

    def node(self, name, *ros_args, log=None, config=CONFIG):
        cmd = [sys.executable, '-m', module_of(name), '--ros-args', '--params-file', config,
               *ros_args]
        p = subprocess.Popen(cmd, env=self.env, stdout=log or subprocess.DEVNULL,
                             stderr=subprocess.STDOUT if log else subprocess.DEVNULL)
        self.procs.append(p)
        return p

    def stop(self):
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture
def procs(domain_id):
    ps = Procs(env_for(domain_id))
    try:
        yield ps
    finally:
        ps.stop()


def wait_for(cond, timeout, period=0.1):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(period)
    return bool(cond())


@pytest.mark.slow
def test_experiment_over_ros_equals_batch_and_bag_is_complete(tmp_path, domain_id):
    """3 trials, payload from trial 3: bag-derived errors equal the batch run; nothing lost."""
    from ilc_ros.systems.kuc1991.analysis import load_bag
    from ilc_ros.systems.kuc1991.core.batch import KucExperiment, run_batch
    from ilc_ros.core.models.manipulator import PayloadSchedule
    from ilc_ros.cli.experiment import run_experiment
    os.environ['PYTHONPATH'] = ROOT + os.pathsep + os.environ.get('PYTHONPATH', '')
    bag = str(tmp_path / 'bag')
    bag, status = run_experiment('kuc1991', CONFIG, bag,
                                 {'plant': {'n_trials': 3, 'payload_first_trial': 3},
                                  'controller': {'memory_path': str(tmp_path / 'mem.npz')}},
                                 domain_id, progress=False)
    assert status['complete'] == 3 and status['aborted'] == 0
    analysis = load_bag(bag)
    batch = run_batch(KucExperiment(n_iterations=3, payload=PayloadSchedule(5.0, 3)))
    done = analysis.completed()
    assert [t.iteration for t in done] == [1, 2, 3]
    assert [t.payload_mass for t in done] == [0.0, 0.0, 5.0]
    for tr, ref in zip(done, batch):
        for name in ('rms_e', 'rms_de', 'sum_H2', 'sum_Te2', 'peak_torque'):
            np.testing.assert_allclose(tr.metrics[name], ref[name], rtol=1e-9, atol=1e-12)
            # The controller's own figures agree with what the bag shows.
            np.testing.assert_allclose(tr.reported[name], ref[name], rtol=1e-9, atol=1e-12)

    # Independent reader: rosbags sees every message the plant and controller published.
    from rosbags.highlevel import AnyReader
    from pathlib import Path
    with AnyReader([Path(bag)]) as reader:
        counts = {c.topic: 0 for c in reader.connections}
        for conn, _, raw in reader.messages():
            counts[conn.topic] += 1
            if conn.topic == '/joint_states' and counts[conn.topic] == 5:
                msg = reader.deserialize(raw, conn.msgtype)
                assert list(msg.name) == ['joint1', 'joint2', 'joint3']
    assert counts['/joint_states'] == status['states_published'] == 3 * 1201
    assert counts['/joint_commands'] == status['commands_received'] == 3 * 1201
    assert counts['/ilc/reference'] == 3
    import yaml
    with open(os.path.join(bag, 'metadata.yaml'), encoding='utf-8') as f:
        info = yaml.safe_load(f)['rosbag2_bagfile_information']
    custom = info['custom_data']
    assert custom['ilc_ros.system'] == 'kuc1991'
    ctrl = json.loads(custom['kuc1991_controller.parameters'])
    plant = json.loads(custom['kuc1991_plant.parameters'])
    assert ctrl['K'] == [100.0, 200.0, 100.0] and ctrl['shift'] == 1
    assert plant['payload_first_trial'] == 3 and plant['dt'] == 0.005
    from mcap.reader import make_reader
    mcap_files = [f for f in os.listdir(bag) if f.endswith('.mcap')]
    with open(os.path.join(bag, mcap_files[0]), 'rb') as f:
        reader = make_reader(f)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        assert {c.message_encoding for c in summary.channels.values()} == {'cdr'}


@pytest.mark.slow
def test_invalid_parameter_file_exits_with_reason(tmp_path, domain_id):
    """A YAML with beta = 2.5 or dt = -1: the node exits 1 and names the parameter."""
    import yaml
    with open(CONFIG, encoding='utf-8') as f:
        cfg = yaml.safe_load(f)
    cfg['/**/kuc1991_controller']['ros__parameters']['beta'] = [0.6, 2.5, 0.6]
    cfg['/**/kuc1991_plant']['ros__parameters']['dt'] = -1.0
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump(cfg))
    for node, word in (('kuc1991_controller', 'beta'), ('kuc1991_plant', 'dt')):
        out = subprocess.run([sys.executable, '-m', module_of(node), '--ros-args',
                              '--params-file', str(bad)], env=env_for(domain_id),
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 1, out.stderr
        assert word in out.stderr and 'Traceback' not in out.stderr, out.stderr


@pytest.mark.slow
def test_recorder_killed_leaves_readable_bag(tmp_path, procs):
    """SIGKILL the recorder mid-run: the bag reads up to its last chunk, in order."""
    from ilc_ros.bag import open_bag
    bag = str(tmp_path / 'killed')
    rec = procs.node('trial_recorder', '-p', f'bag_path:={bag}', '-p', 'chunk_size:=65536')
    procs.node('kuc1991_controller')
    procs.node('kuc1991_plant', '-p', 'n_trials:=20', '-p', 'min_subscribers:=2')
    mcap = os.path.join(bag, 'killed_0.mcap')
    assert wait_for(lambda: os.path.exists(mcap) and os.path.getsize(mcap) > 400_000, 60)
    rec.send_signal(signal.SIGKILL)
    rec.wait(timeout=10)
    assert os.path.exists(os.path.join(bag, 'metadata.yaml'))
    with pytest.raises(BagError, match='truncated'):
        open_bag(bag)
    reader = open_bag(bag, allow_truncated=True)
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
              for _, _, _, m in reader.messages(['/joint_states'])]
    assert len(stamps) > 1000
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)


@pytest.mark.slow
def test_controller_sigkill_keeps_last_memory(tmp_path, procs, domain_id):
    """SIGKILL the controller at random moments: the memory file always loads, consistent."""
    from ilc_ros.core.joint_space.memory import load_memory
    path = str(tmp_path / 'mem.npz')
    rng = np.random.default_rng(3)
    procs.node('kuc1991_plant', '-p', 'n_trials:=0', '-p', 'command_timeout:=0.5', '-p',
               'min_subscribers:=1', '-p', 't_f:=1.0', '-p', 'max_consecutive_aborts:=0')
    last = 0
    for attempt in range(3):
        ctrl = procs.node('kuc1991_controller', '-p', f'memory_path:={path}')
        assert wait_for(lambda: os.path.exists(path) and load_memory(path).n_completed > last,
                        60), f'no trial learned (attempt {attempt})'
        time.sleep(float(rng.uniform(0.0, 1.5)))
        ctrl.send_signal(signal.SIGKILL)
        ctrl.wait(timeout=10)
        mem = load_memory(path)          # never corrupt
        assert mem.iteration == mem.n_completed + 1
        assert list(mem.history['iterations']) == list(range(1, mem.n_completed + 1))
        assert mem.n_completed > last
        last = mem.n_completed
    leftovers = [f for f in os.listdir(tmp_path) if f.endswith('.tmp')]
    assert len(leftovers) <= 1      # at most the temp file of the write that was killed


def test_analyze_cli_errors_are_clean(tmp_path):
    """Missing, non-MCAP, truncated and non-ROS bags: exit code 2, a message, no traceback."""
    from mcap.writer import Writer
    text = tmp_path / 'x.mcap'
    text.write_text('not an mcap')
    plain = tmp_path / 'plain.mcap'
    with open(plain, 'wb') as f:
        w = Writer(f)
        w.start(profile='', library='test')
        sid = w.register_schema('s', 'jsonschema', b'{}')
        cid = w.register_channel('/t', 'json', sid)
        w.add_message(cid, log_time=1, data=b'{}', publish_time=1)
        w.finish()
    from ilc_ros.bag import BagWriter
    good = tmp_path / 'good'
    with BagWriter(str(good)) as bw:
        bw.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
        for i in range(2000):
            bw.write_message('/joint_states', {'name': ['joint1'], 'position': [float(i)]}, i)
    cut = tmp_path / 'cut'
    shutil.copytree(good, cut)
    mcap = next(p for p in cut.iterdir() if p.suffix == '.mcap')
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) // 2])
    cases = {'missing': str(tmp_path / 'nope'), 'text': str(text), 'plain': str(plain),
             'truncated': str(cut), 'not ilc': str(good)}
    for what, path in cases.items():
        for tool in ('ilc_ros.cli.analyze', 'ilc_ros.cli.replay'):
            if tool == 'ilc_ros.cli.replay' and what == 'not ilc':
                continue
            out = subprocess.run([sys.executable, '-m', tool, path], capture_output=True,
                                 text=True, timeout=60, env=env_for(99))
            assert out.returncode == 2, (what, tool, out.stderr)
            assert 'error' in out.stderr and 'Traceback' not in out.stderr, (what, out.stderr)


def test_installed_layout_serves_ros2_run():
    """After ``pip install .``: the ament marker and lib/ilc_ros/<exe> launchers exist and run."""
    from ament_index_python.packages import (PackageNotFoundError, get_package_prefix,
                                             get_package_share_directory)
    try:
        prefix = get_package_prefix('ilc_ros')
    except PackageNotFoundError:
        pytest.skip('ilc_ros is not installed in this environment (pip install . does it)')
    share = get_package_share_directory('ilc_ros')
    assert os.path.exists(os.path.join(share, 'config', 'kuc1991.yaml'))
    assert os.path.exists(os.path.join(share, 'launch', 'kuc1991.launch.py'))
    assert os.path.exists(os.path.join(share, 'config', 'trajectories', 'ur5_wave.yaml'))
    assert os.path.exists(os.path.join(share, 'launch', 'system.launch.py'))
    assert os.path.exists(os.path.join(share, 'config', 'fastdds_large_messages.xml'))
    assert os.path.exists(os.path.join(share, 'package.xml'))
    from ilc_ros.systems import all_systems
    exes = ['trial_recorder', 'ilc_experiment', 'ilc_analyze', 'ilc_replay']
    for system in all_systems():
        assert os.path.exists(os.path.join(share, 'config', system.config_file))
        assert os.path.exists(os.path.join(share, 'launch', 'system.launch.py'))
        exes += [n.executable for n in system.nodes] + list(system.extra_tools)
    for exe in exes:
        path = os.path.join(prefix, 'lib', 'ilc_ros', exe)
        assert os.access(path, os.X_OK), path
    out = subprocess.run([os.path.join(prefix, 'lib', 'ilc_ros', 'ilc_analyze'), '--help'],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and 'ilc_analyze' in out.stdout


@pytest.mark.slow
def test_teach_then_learn_visual_over_ros(tmp_path, domain_id):
    """ilc_teach writes a demonstration bag; the visual run over ROS learns it, recorded."""
    from ilc_ros.cli.experiment import run_experiment
    from ilc_ros.systems.jiang2002.teach import record
    from ilc_ros.systems.jiang2002.analysis import load_visual_bag
    os.environ['PYTHONPATH'] = ROOT + os.pathsep + os.environ.get('PYTHONPATH', '')
    demo, (mean_err, max_err) = record(str(tmp_path / 'teach'))
    assert mean_err < 0.05 and max_err < 0.2
    cfg = os.path.join(ROOT, 'config', 'jiang2002.yaml')
    bag, status = run_experiment('jiang2002', cfg, str(tmp_path / 'vis'),
                                 {'plant': {'n_trials': 3, 'demonstration_bag': demo},
                                  'controller': {'memory_path': str(tmp_path / 'vis_mem.npz')}},
                                 domain_id, progress=False)
    assert status['complete'] == 3
    data = load_visual_bag(bag)
    errs = [t['metrics']['rms_px_after'] for t in data['trials']]
    assert len(errs) == 3 and errs[2] < 0.5 * errs[0]
    from pathlib import Path
    from rosbags.highlevel import AnyReader
    with AnyReader([Path(bag)]) as reader:
        counts = {}
        for conn, _, _ in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    assert counts['/camera/features'] == counts['/servo_node/delta_twist_cmds'] == 3 * 251
    settings = json.loads(data['custom_data']['jiang2002_controller.parameters'])
    assert settings['G'] == 50.0 and settings['kernel'] == 'lowpass'
    out = subprocess.run([sys.executable, '-m', 'ilc_ros.cli.analyze', demo],
                         capture_output=True, text=True, timeout=60, env=env_for(99))
    assert out.returncode == 2 and 'Traceback' not in out.stderr
