"""Tests of ilc_ros.cli.replay: schedule math, in-process replay, CLI errors, a subprocess run."""

import os
from pathlib import Path
import select
import shutil
import signal
import subprocess
import sys
import threading
import time

from mcap.writer import Writer as McapWriter
import pytest
import rclpy
from rclpy.context import Context
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ilc_ros.bag import BagWriter, open_bag
from ilc_ros.cli.replay import DEFAULT_QOS, main, qos_for, Replayer, schedule
from ilc_ros.core.errors import IlcConfigError, IlcValueError
from ilc_ros.ros import qos
from ilc_ros.ros.node import make_executor

ROOT = Path(__file__).resolve().parents[2]
T0 = 1_000_000_000_000
SUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)


@pytest.fixture(autouse=True)
def _ament_prefix(monkeypatch):
    """Find .msg files in this interpreter's prefix even if AMENT_PREFIX_PATH is unset."""
    paths = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join(paths + [sys.prefix]))


def make_bag(path, close=True):
    """Bag with /joint_states (every 50 ms) and /effort (every 100 ms) over 0..0.5 s."""
    writer = BagWriter(path, chunk_size=512)
    writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState', qos.as_dict(qos.STREAM))
    writer.add_topic('/effort', 'std_msgs/msg/Float64MultiArray')
    for k in range(11):
        t = T0 + k * 50_000_000
        writer.write_message('/joint_states', {
            'header': {'stamp': {'sec': t // 10**9, 'nanosec': t % 10**9}, 'frame_id': 'base'},
            'name': ['j1', 'j2'], 'position': [0.1 * k, -0.2 * k],
            'velocity': [1.0, float(k)], 'effort': []}, t)
        if k % 2 == 0:
            writer.write_message('/effort', {'data': [float(k), 2.5 * k, -1.0]}, t + 1)
    if close:
        writer.close()
    return writer


@pytest.fixture
def bag(tmp_path):
    make_bag(tmp_path / 'bag')
    return tmp_path / 'bag'


@pytest.fixture
def ros(domain_id):
    """Yield an initialized context on a domain id of the session's."""
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    yield context
    context.try_shutdown()


def spin_until(executor, predicate, timeout):
    """Spin in short steps until ``predicate()`` or ``timeout`` seconds passed."""
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    return predicate()


# ----------------------------------------------------------------------------- schedule


def test_schedule_rate_one_and_two():
    times = [T0, T0 + 100_000_000, T0 + 250_000_000, T0 + 1_000_000_000]
    assert schedule(times, 1.0) == pytest.approx([0.0, 0.1, 0.25, 1.0], abs=1e-12)
    assert schedule(times, 2) == pytest.approx([0.0, 0.05, 0.125, 0.5], abs=1e-12)
    assert schedule(times, 0.5) == pytest.approx([0.0, 0.2, 0.5, 2.0], abs=1e-12)
    assert schedule(times, 1.0, origin_ns=T0 + 100_000_000) == pytest.approx(
        [0.0, 0.0, 0.15, 0.9], abs=1e-12)
    assert schedule([], 1.0) == []


def test_schedule_rate_zero_and_negative():
    assert schedule([T0, T0 + 5, T0 + 10**12], 0) == [0.0, 0.0, 0.0]
    for bad in (-1, -0.001, float('nan'), float('inf'), 'fast'):
        with pytest.raises(IlcValueError, match='rate'):
            schedule([T0], bad)
    with pytest.raises(ValueError):     # also a builtin ValueError
        schedule([T0], -2)


def test_qos_choice():
    assert qos_for('/joint_states', 'sensor_msgs/msg/JointState') is qos.STREAM
    assert qos_for('/ilc/reference', 'trajectory_msgs/msg/JointTrajectory') is qos.REFERENCE
    assert qos_for('/joint_states', 'std_msgs/msg/Float64MultiArray') is DEFAULT_QOS
    assert qos_for('/other', 'std_msgs/msg/Float64MultiArray') is DEFAULT_QOS
    assert DEFAULT_QOS.depth == 100
    assert DEFAULT_QOS.reliability == ReliabilityPolicy.RELIABLE
    assert DEFAULT_QOS.durability == DurabilityPolicy.VOLATILE


# ----------------------------------------------------------------------------- in process


def test_replay_in_process_content_order_timing(bag, ros):
    expected = [(topic, bytes(data)) for topic, _, _, data in open_bag(bag).raw_messages()]
    assert len(expected) == 17
    node = rclpy.create_node('replay_listener', context=ros)
    executor = make_executor(ros)
    received = []
    for topic, cls in (('/joint_states', JointState), ('/effort', Float64MultiArray)):
        node.create_subscription(cls, topic, lambda data, topic=topic: received.append(
            (topic, data)), SUB_QOS, raw=True)
    executor.add_node(node)
    rate = 5.0
    with Replayer(bag, ros, rate=rate, wait_subscribers=5.0) as replayer:
        executor.add_node(replayer.node)
        assert replayer.node.get_name() == 'ilc_replay'
        replayer.run(executor)
        assert replayer.matched is True
        assert spin_until(executor, lambda: len(received) >= len(expected), 5.0)
        spin_until(executor, lambda: False, 0.1)         # nothing extra may come
        assert replayer.counts == {'/effort': 6, '/joint_states': 11}
        expected_duration = 0.5 / rate
        assert 0.5 * expected_duration <= replayer.wall_duration <= 3 * expected_duration
        line = replayer.summary()
    assert line.startswith('ilc_replay: published 17 messages in ')
    assert '/joint_states 11' in line and '/effort 6' in line
    # every message, byte for byte, in log order on each topic (DDS orders per topic only)
    for topic in ('/joint_states', '/effort'):
        assert [d for t, d in received if t == topic] == [d for t, d in expected if t == topic]
    assert sorted(received) == sorted(expected)
    states = [deserialize_message(d, JointState) for t, d in received if t == '/joint_states']
    assert all(list(m.name) == ['j1', 'j2'] and m.header.frame_id == 'base' for m in states)
    assert [m.header.stamp.nanosec for m in states] == [k * 50_000_000 for k in range(11)]
    assert list(states[-1].position) == pytest.approx([1.0, -2.0])
    efforts = [deserialize_message(d, Float64MultiArray) for t, d in received if t == '/effort']
    assert [list(m.data) for m in efforts] == [[k, 2.5 * k, -1.0] for k in range(0, 11, 2)]
    executor.shutdown()
    node.destroy_node()


def test_replay_topics_offset_clock(bag, ros):
    node = rclpy.create_node('clock_listener', context=ros)
    executor = make_executor(ros)
    clocks, states = [], []
    node.create_subscription(Clock, '/clock', lambda m: clocks.append(
        m.clock.sec * 10**9 + m.clock.nanosec), qos.STREAM)
    node.create_subscription(JointState, '/joint_states', states.append, SUB_QOS)
    executor.add_node(node)
    with Replayer(bag, ros, rate=10.0, topics=['/joint_states'], start_offset=0.2,
                  clock=True, wait_subscribers=5.0) as replayer:
        assert list(replayer.publishers) == ['/joint_states']
        replayer.run(executor)
        # log times 0.2 .. 0.5 s after the first message: 7 of the 11
        assert replayer.counts == {'/joint_states': 7}
        assert replayer.clock_count >= 7
        assert replayer.matched is True
        assert spin_until(executor, lambda: len(clocks) >= replayer.clock_count
                          and len(states) >= 7, 5.0)
        assert '/clock' in replayer.summary()
    assert clocks == sorted(clocks)
    assert clocks[0] >= T0 + 200_000_000 - 1
    assert clocks[-1] == T0 + 500_000_000
    assert [list(m.position) for m in states] == [
        pytest.approx([0.1 * k, -0.2 * k]) for k in range(4, 11)]
    with pytest.raises(IlcConfigError, match='/nope'):
        Replayer(bag, ros, topics=['/nope'])
    with pytest.raises(IlcValueError, match='start offset'):
        Replayer(bag, ros, start_offset=-1)
    executor.shutdown()
    node.destroy_node()


def test_replay_loop_stops(bag, ros):
    with Replayer(bag, ros, rate=0, loop=True, wait_subscribers=0) as replayer:
        timer = threading.Timer(0.3, replayer.stop)
        timer.start()
        start = time.monotonic()
        replayer.run()
        elapsed = time.monotonic() - start
        timer.join()
        assert elapsed < 3.0
        assert replayer.loops >= 2
        assert sum(replayer.counts.values()) >= 17 * replayer.loops
        assert replayer.stopped and 'stopped' in replayer.summary()


# ----------------------------------------------------------------------------- CLI


def write_non_ros_mcap(path):
    with open(path, 'wb') as fh:
        writer = McapWriter(fh)
        writer.start(profile='', library='test')
        schema = writer.register_schema('x', 'jsonschema', b'{}')
        channel = writer.register_channel('/x', 'json', schema)
        writer.add_message(channel, log_time=1, data=b'{}', publish_time=1)
        writer.finish()


def make_truncated(tmp_path):
    writer = make_bag(tmp_path / 'live', close=False)
    writer.flush()
    target = tmp_path / 'killed.mcap'
    shutil.copy(writer.path / writer.file_name, target)
    writer.close()
    return target


def make_unknown_type_bag(tmp_path, monkeypatch):
    msg_dir = tmp_path / 'prefix' / 'share' / 'nowhere_msgs' / 'msg'
    msg_dir.mkdir(parents=True)
    (msg_dir / 'Thing.msg').write_text('float64 x\n')
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join(
        [str(tmp_path / 'prefix'), os.environ['AMENT_PREFIX_PATH']]))
    with BagWriter(tmp_path / 'unknown') as writer:
        writer.add_topic('/thing', 'nowhere_msgs/msg/Thing')
        writer.write_message('/thing', {'x': 1.0}, T0)
    return tmp_path / 'unknown'


@pytest.mark.parametrize('case, message', [
    ('missing', 'does not exist'),
    ('text', 'not an MCAP'),
    ('rate', 'rate must be'),
    ('non_ros', 'not a ROS 2 bag'),
    ('truncated', 'truncated'),
    ('unknown_type', 'cannot import message type nowhere_msgs/msg/Thing'),
    ('unknown_topic', 'topics not in the bag'),
])
def test_cli_errors(case, message, tmp_path, monkeypatch, capsys, domain_id):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    args = ['--wait-subscribers', '0']
    if case == 'missing':
        args += [str(tmp_path / 'nope')]
    elif case == 'text':
        (tmp_path / 'x.mcap').write_text('hello, not a bag\n')
        args += [str(tmp_path / 'x.mcap')]
    elif case == 'rate':
        make_bag(tmp_path / 'bag')
        args += [str(tmp_path / 'bag'), '--rate', '-1']
    elif case == 'non_ros':
        write_non_ros_mcap(tmp_path / 'plain.mcap')
        args += [str(tmp_path / 'plain.mcap')]
    elif case == 'truncated':
        args += [str(make_truncated(tmp_path))]
    elif case == 'unknown_type':
        args += [str(make_unknown_type_bag(tmp_path, monkeypatch))]
    else:
        make_bag(tmp_path / 'bag')
        args += [str(tmp_path / 'bag'), '--topics', '/joint_states', '/nope']
    assert main(args) == 2
    out, err = capsys.readouterr()
    assert message in err
    assert err.startswith('ilc_replay: error: ')
    assert 'Traceback' not in err and 'Traceback' not in out
    assert 'published' not in out


def test_cli_truncated_allowed(tmp_path, monkeypatch, capsys, domain_id):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain_id))
    path = make_truncated(tmp_path)
    assert main([str(path), '--allow-truncated', '--rate', '0', '--wait-subscribers', '0']) == 0
    out, err = capsys.readouterr()
    assert out.startswith('ilc_replay: published ')
    assert 'Traceback' not in err


# ----------------------------------------------------------------------------- subprocess


def run_replay(args, domain, timeout=20.0, term_after=None):
    """Run ``python -m ilc_ros.cli.replay``; SIGTERM it ``term_after`` s after it starts replaying.

    The process is killed if it outlives ``timeout``.
    """
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, '-m', 'ilc_ros.cli.replay', *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    early = b''
    try:
        if term_after is not None:
            deadline = time.monotonic() + timeout
            while b'replaying' not in early and time.monotonic() < deadline:
                ready, _, _ = select.select([proc.stderr], [], [], 0.1)
                if ready:
                    chunk = os.read(proc.stderr.fileno(), 4096)
                    if not chunk:
                        break
                    early += chunk
            assert b'replaying' in early, early.decode(errors='replace')
            time.sleep(term_after)
            assert proc.poll() is None, 'replay ended before it was signalled'
            proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, out.decode(), (early + err).decode(errors='replace')


@pytest.mark.slow
def test_subprocess_rate_zero(bag, domain_id):
    code, out, err = run_replay([str(bag), '--rate', '0', '--wait-subscribers', '0.2'],
                                domain_id)
    assert code == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith('ilc_replay: published 17 messages in ')
    assert '/joint_states 11' in lines[0] and '/effort 6' in lines[0]
    assert 'Traceback' not in err


@pytest.mark.slow
def test_subprocess_sigterm_stops_loop(bag, domain_id):
    start = time.monotonic()
    code, out, err = run_replay([str(bag), '--loop', '--wait-subscribers', '0'], domain_id,
                                timeout=10.0, term_after=0.7)
    assert code == 0, err
    assert time.monotonic() - start < 10.0
    assert 'stopped' in out and 'loops' in out
    assert 'Traceback' not in err
