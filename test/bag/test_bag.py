"""Tests of ilc_ros.bag: bag writing/reading, cross-checked with rosbags and mcap."""

import dataclasses
import importlib
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import textwrap

from mcap.reader import make_reader
from mcap.writer import Writer as McapWriter
import numpy as np
import pytest
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import get_typestore, Stores
import yaml

from ilc_ros.bag import (BagWriter, decode_message, encode_message, message_definition, open_bag,
                         qos_profile)
from ilc_ros.core.errors import BagError

ROOT = Path(__file__).resolve().parents[2]
T0 = 1_700_000_000_000_000_000
QOS = {'reliability': 'reliable', 'durability': 'transient_local', 'history': 'keep_last',
       'depth': 10}
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


@pytest.fixture(autouse=True)
def _ament_prefix(monkeypatch):
    """Find .msg files in this interpreter's prefix even if AMENT_PREFIX_PATH is unset."""
    paths = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join(paths + [sys.prefix]))


# ----------------------------------------------------------------------------- helpers


def plain(obj):
    """Turn rosbags / mcap_ros2 messages into nested dicts and lists."""
    if dataclasses.is_dataclass(obj):
        return {f.name: plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if hasattr(obj, '__slots__') and not isinstance(obj, (str, bytes)):
        return {s: plain(getattr(obj, s)) for s in obj.__slots__}
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (list, tuple)):
        return [plain(x) for x in obj]
    if isinstance(obj, bytes):
        return list(obj)
    return obj


def assert_fields(actual, expected, path='msg'):
    """Assert every field given in ``expected`` (nested dicts/lists) equals ``actual``."""
    if isinstance(expected, dict):
        for key, value in expected.items():
            assert key in actual, f'{path}.{key} missing'
            assert_fields(actual[key], value, f'{path}.{key}')
    elif isinstance(expected, list):
        assert len(actual) == len(expected), f'{path}: length {len(actual)} != {len(expected)}'
        for i, (a, e) in enumerate(zip(actual, expected)):
            assert_fields(a, e, f'{path}[{i}]')
    else:
        assert actual == expected, f'{path}: {actual!r} != {expected!r}'


def to_rclpy(cls, data):
    """Build an rclpy message of class ``cls`` from a nested dict."""
    msg = cls()
    types = cls.get_fields_and_field_types()
    for key, value in data.items():
        ftype = types[key]
        if ftype == 'octet':
            value = bytes([value])
        elif '/' in ftype:
            pkg, name = re.search(r'(\w+)/(\w+)', ftype).groups()
            sub = getattr(importlib.import_module(f'{pkg}.msg'), name)
            value = ([to_rclpy(sub, v) for v in value] if isinstance(value, list)
                     else to_rclpy(sub, value))
        setattr(msg, key, value)
    return msg


def rclpy_class(msgtype):
    pkg, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def rosbags_cdr(msgtype, data):
    """Serialize a nested dict with rosbags (an encoder independent of mcap_ros2)."""
    def build(typename, value):
        cls = TYPESTORE.types[typename]
        kwargs = {}
        for field in dataclasses.fields(cls):
            if field.name not in value:
                continue
            v = value[field.name]
            sub = {'header': 'std_msgs/msg/Header', 'stamp': 'builtin_interfaces/msg/Time'}
            if field.name in sub:
                v = build(sub[field.name], v)
            elif isinstance(v, list) and v and isinstance(v[0], float):
                v = np.array(v, dtype=np.float64)
            kwargs[field.name] = v
        return cls(**kwargs)
    return bytes(TYPESTORE.serialize_cdr(build(msgtype, data), msgtype))


def sections(text, msgtype):
    """Parse a concatenated ros2msg definition into {pkg/Type: [normalized field lines]}."""
    out = {}
    name = '/'.join(msgtype.split('/')[::2])
    for part in re.split(r'^=+$', text, flags=re.MULTILINE):
        lines = [ln.split('#', 1)[0].strip() for ln in part.strip().splitlines()]
        lines = [ln for ln in lines if ln]
        if lines and lines[0].startswith('MSG: '):
            name, lines = lines.pop(0)[5:].strip(), lines
        pkg = name.split('/')[0]
        fields = []
        for line in lines:
            ftype, rest = line.split(None, 1)
            base, suffix = re.match(r'([^\[]+)(.*)', ftype).groups()
            if base.split('<=')[0] not in ('bool', 'byte', 'char', 'string', 'wstring') and \
                    not re.fullmatch(r'u?int\d+|float\d+', base):
                base = base.replace('/msg/', '/') if '/' in base else f'{pkg}/{base}'
            fields.append(f'{base}{suffix} ' + re.sub(r'\s*=\s*', '=', rest))
        out[name] = fields
    return out


def make_records(rng):
    """Seeded test content: (topic, msgtype, log_time_ns, fields) in time order."""
    names = ['shoulder', 'elbow', 'wrist']
    recs = []
    for k in range(20):
        t = T0 + k * 10_000_000
        recs.append(('/joint_states', 'sensor_msgs/msg/JointState', t, {
            'header': {'stamp': {'sec': t // 10**9, 'nanosec': t % 10**9}, 'frame_id': 'base'},
            'name': names, 'position': rng.normal(size=3).tolist(),
            'velocity': rng.normal(size=3).tolist(), 'effort': rng.normal(size=3).tolist()}))
    for k in range(5):
        recs.append(('/ilc/feedforward', 'std_msgs/msg/Float64MultiArray', T0 + k * 40_000_001, {
            'layout': {'dim': [{'label': 'sample', 'size': 4, 'stride': 12},
                               {'label': 'joint', 'size': 3, 'stride': 3}], 'data_offset': 0},
            'data': rng.uniform(-1, 1, size=12).tolist()}))
    for k in range(3):
        recs.append(('/trajectory', 'trajectory_msgs/msg/JointTrajectory', T0 + k * 70_000_003, {
            'header': {'stamp': {'sec': 12, 'nanosec': 345 + k}, 'frame_id': ''},
            'joint_names': names,
            'points': [{'positions': rng.normal(size=3).tolist(),
                        'velocities': [0.0, 0.5, -0.5], 'accelerations': [], 'effort': [],
                        'time_from_start': {'sec': i, 'nanosec': 250_000_000 * i}}
                       for i in range(4)]}))
    for k in range(4):
        recs.append(('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', T0 + k * 50_000_007, {
            'header': {'stamp': {'sec': 1, 'nanosec': 2}, 'frame_id': 'diag'},
            'status': [{'level': k % 3, 'name': 'ilc: tracking', 'message': f'rms {k}',
                        'hardware_id': 'arm', 'values': [
                            {'key': 'iteration', 'value': str(k)},
                            {'key': 'rms_error', 'value': f'{rng.uniform():.6f}'}]}]}))
    for k in range(10):
        t = T0 + k * 19_999_999
        recs.append(('/clock', 'rosgraph_msgs/msg/Clock', t,
                     {'clock': {'sec': t // 10**9, 'nanosec': t % 10**9}}))
    return sorted(recs, key=lambda r: r[2])


# ----------------------------------------------------------------------------- definitions


def test_message_definition_joint_state():
    text = message_definition('sensor_msgs/msg/JointState')
    own = (Path(sys.prefix) / 'share/sensor_msgs/msg/JointState.msg').read_text()
    assert text.startswith(own)
    assert text.count('MSG: std_msgs/Header\n') == 1
    assert text.count('MSG: builtin_interfaces/Time\n') == 1
    assert '\n' + '=' * 80 + '\nMSG: std_msgs/Header\n' in text
    assert message_definition('sensor_msgs/JointState') is text    # normalized and cached
    assert sections(text, 'sensor_msgs/msg/JointState') == sections(
        TYPESTORE.generate_msgdef('sensor_msgs/msg/JointState', ros_version=2)[0],
        'sensor_msgs/msg/JointState')


def test_message_definition_errors():
    with pytest.raises(BagError, match='nope_msgs/msg/Nope'):
        message_definition('nope_msgs/msg/Nope')
    with pytest.raises(BagError, match='type name'):
        message_definition('JointState')


def test_message_definition_custom_package(tmp_path):
    msg_dir = tmp_path / 'share' / 'my_msgs' / 'msg'
    msg_dir.mkdir(parents=True)
    (msg_dir / 'Inner.msg').write_text(textwrap.dedent("""\
        # An inner type; the comment mentions Fake fake
        float64 x 1.5   # default value
        string<=8 label 'abc'
        int32 K=5
        """))
    (msg_dir / 'Outer.msg').write_text(textwrap.dedent("""\
        std_msgs/Header header
        Inner single          # relative name in the same package
        Inner[] many
        Inner[2] pair
        my_msgs/Inner[<=3] few
        uint8[4] raw
        string<=5[<=2] names
        int32 LIMIT=-3  # constant
        """))
    prefix = f'{tmp_path}{os.pathsep}{sys.prefix}'
    text = message_definition('my_msgs/msg/Outer', prefix=prefix)
    assert re.findall(r'^MSG: (\S+)$', text, flags=re.MULTILINE) == [
        'my_msgs/Inner', 'std_msgs/Header', 'builtin_interfaces/Time']
    with pytest.raises(BagError, match='std_msgs'):
        message_definition('my_msgs/msg/Outer', prefix=str(tmp_path))

    data = encode_message('my_msgs/msg/Outer', {
        'single': {'x': 2.0, 'label': 'hi'}, 'many': [{}, {'x': -1.0}],
        'pair': [{'x': 3.0}, {}], 'few': [{'label': 'a'}] * 2, 'raw': [1, 2, 3, 4],
        'names': ['ab', 'cd']}, prefix=prefix)
    msg = decode_message('my_msgs/msg/Outer', data, definition=text)
    assert (msg.single.x, msg.single.label) == (2.0, 'hi')
    assert [m.x for m in msg.many] == [1.5, -1.0]            # .msg default filled in
    assert [m.label for m in msg.many] == ['abc', 'abc']
    assert [m.x for m in msg.pair] == [3.0, 1.5]
    with pytest.raises(BagError, match='pair must have 2 elements'):   # fixed size is fixed
        encode_message('my_msgs/msg/Outer', {'pair': [{'x': 3.0}]}, prefix=prefix)
    assert [m.label for m in msg.few] == ['a', 'a']
    assert msg.raw == bytes([1, 2, 3, 4]) and msg.names == ['ab', 'cd']


# ----------------------------------------------------------------------------- writing


@pytest.mark.parametrize('flavor', ['dict', 'rclpy'])
def test_bag_roundtrip_rosbags_mcap_and_reader(tmp_path, flavor):
    if flavor == 'rclpy':
        pytest.importorskip('rclpy')
    rng = np.random.default_rng(1234)
    recs = make_records(rng)
    bag = tmp_path / 'trial_0007'
    with BagWriter(bag, custom_data={'experiment': 'ilc', 'iteration': '7'},
                   chunk_size=4096) as writer:
        writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState', QOS)
        for topic, msgtype, _, _ in recs:
            writer.add_topic(topic, msgtype)        # idempotent after the explicit one
        for k, (topic, msgtype, t, fields) in enumerate(recs):
            if topic == '/joint_states' and k % 2:   # raw CDR from an independent encoder
                writer.write(topic, rosbags_cdr(msgtype, fields), t)
            else:
                msg = to_rclpy(rclpy_class(msgtype), fields) if flavor == 'rclpy' else fields
                writer.write_message(topic, msg, t)
        writer.set_custom_data('result', 'converged')
        assert writer.message_counts['/clock'] == 10
    assert sorted(p.name for p in bag.iterdir()) == ['metadata.yaml', 'trial_0007_0.mcap']

    counts = {}
    for topic, *_ in recs:
        counts[topic] = counts.get(topic, 0) + 1
    custom = {'experiment': 'ilc', 'iteration': '7', 'result': 'converged'}

    # rosbags reads the folder: counts, QoS, custom data, timestamps and values
    with RosbagsReader(bag) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == counts
        assert reader.message_count == len(recs)
        assert reader.storage.metadata.custom == custom
        assert reader.ros_distro == 'jazzy'
        qos = next(c for c in reader.connections if c.topic == '/joint_states')
        qos = qos.ext.offered_qos_profiles[0]
        assert (qos.reliability.name, qos.durability.name, qos.depth) == (
            'RELIABLE', 'TRANSIENT_LOCAL', 10)
        got = [(c.topic, t, plain(TYPESTORE.deserialize_cdr(raw, c.msgtype)))
               for c, t, raw in reader.messages()]
    assert len(got) == len(recs)
    for (topic, t, msg), (etopic, _, et, fields) in zip(got, recs):
        assert (topic, t) == (etopic, et)
        assert_fields(msg, fields, topic)

    # plain mcap: profile, encodings, channel metadata, schema text vs rosbags' definition
    with open(bag / 'trial_0007_0.mcap', 'rb') as fh:
        reader = make_reader(fh)
        header = reader.get_header()
        assert header.profile == 'ros2' and 'ilc_ros' in header.library
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(recs)
        assert summary.statistics.chunk_count > 1
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == 'cdr' and schema.encoding == 'ros2msg'
            assert channel.metadata['topic_type_hash'] == ''
            profile = yaml.safe_load(channel.metadata['offered_qos_profiles'])
            assert len(profile) == 1 and set(profile[0]) == {
                'history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
                'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions'}
            ref, _ = TYPESTORE.generate_msgdef(schema.name, ros_version=2)
            assert sections(schema.data.decode(), schema.name) == sections(ref, schema.name)

    # metadata.yaml as rosbag2 Jazzy writes it
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['message_count'] == len(recs) and info['custom_data'] == custom
    assert info['starting_time']['nanoseconds_since_epoch'] == recs[0][2]
    assert info['duration']['nanoseconds'] == recs[-1][2] - recs[0][2]
    assert info['files'][0]['message_count'] == len(recs)
    assert '&' not in (bag / 'metadata.yaml').read_text()   # no YAML anchors/aliases

    # our reader, on the folder and on the bare file
    for path in (bag, bag / 'trial_0007_0.mcap'):
        reader = open_bag(path)
        assert not reader.truncated and reader.custom_data == custom
        assert reader.message_counts == counts
        assert reader.topics['/diagnostics'] == 'diagnostic_msgs/msg/DiagnosticArray'
        decoded = list(reader.messages())
        assert [(d[0], d[2]) for d in decoded] == [(r[0], r[2]) for r in recs]
        for (_, msgtype, _, msg), rec in zip(decoded, recs):
            assert msgtype == rec[1]
            assert_fields(plain(msg), rec[3])
    assert open_bag(bag / 'trial_0007_0.mcap').metadata is None
    assert open_bag(bag).metadata['message_count'] == len(recs)
    raw = list(open_bag(bag).raw_messages(topics='/joint_states'))
    assert len(raw) == 20 and all(isinstance(r[3], bytes) for r in raw)
    joint_states = [r[3] for r in recs if r[0] == '/joint_states']
    assert raw[1][3] == rosbags_cdr('sensor_msgs/msg/JointState', joint_states[1])


def test_encoding_matches_rclpy_and_rosbags():
    rclpy_serialization = pytest.importorskip('rclpy.serialization')
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import ByteMultiArray, UInt8MultiArray
    rng = np.random.default_rng(7)
    imu = Imu()
    imu.header.frame_id = 'imu'
    imu.orientation_covariance = rng.normal(size=9)          # numpy fixed-size array
    msgs = [
        to_rclpy(JointState, {'header': {'stamp': {'sec': 3, 'nanosec': 4}, 'frame_id': 'b'},
                              'name': ['a', 'bc'], 'position': rng.normal(size=2).tolist()}),
        to_rclpy(DiagnosticArray, {'status': [{'level': 2, 'name': 'x', 'values': [
            {'key': 'k', 'value': 'v'}]}]}),
        imu, UInt8MultiArray(data=[1, 2, 250]), ByteMultiArray(data=[b'\x01', b'\xff']),
    ]
    for msg in msgs:
        msgtype = f'{type(msg).__module__.split(".")[0]}/msg/{type(msg).__name__}'
        ours = encode_message(msgtype, msg)
        # rosbags accepts the bytes (no "CDR message size mismatch") and re-encodes them equally
        again = TYPESTORE.serialize_cdr(TYPESTORE.deserialize_cdr(ours, msgtype), msgtype)
        assert bytes(again) == ours, msgtype
        # rclpy decodes them to the very same message; its own bytes are at least as long
        assert rclpy_serialization.deserialize_message(ours, type(msg)) == msg, msgtype
        assert len(rclpy_serialization.serialize_message(msg)) >= len(ours)


def test_writer_errors(tmp_path):
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'x').write_text('x')
    with pytest.raises(BagError, match='not empty'):
        BagWriter(tmp_path / 'full')
    with pytest.raises(BagError, match='str'):
        BagWriter(tmp_path / 'b0', custom_data={'n': 3})
    writer = BagWriter(tmp_path / 'b1')
    assert (tmp_path / 'b1' / 'metadata.yaml').is_file()     # written at open
    writer.add_topic('/a', 'std_msgs/msg/Float64MultiArray')
    with pytest.raises(BagError, match='already recorded'):
        writer.add_topic('/a', 'sensor_msgs/msg/JointState')
    with pytest.raises(BagError, match='add_topic'):
        writer.write('/b', b'\x00\x01\x00\x00', 1)
    with pytest.raises(BagError, match='nope_msgs'):
        writer.add_topic('/c', 'nope_msgs/msg/Nope')
    with pytest.raises(BagError, match='QoS'):
        writer.add_topic('/d', 'std_msgs/msg/Float64MultiArray', {'reliablity': 'reliable'})
    with pytest.raises(BagError, match='encode'):
        writer.write_message('/a', {'data': 'not a list'}, 1)
    writer.close()
    writer.close()                                           # idempotent
    with pytest.raises(BagError, match='closed'):
        writer.write_message('/a', {'data': [1.0]}, 2)
    assert open_bag(tmp_path / 'b1').message_counts == {'/a': 0}


def test_flush_makes_data_durable_while_open(tmp_path):
    bag = tmp_path / 'open'

    def snapshot():
        """Metadata count and messages readable from a copy of the file as it is on disk."""
        info = yaml.safe_load((bag / 'metadata.yaml').read_text())
        copy = tmp_path / 'copy.mcap'
        copy.write_bytes((bag / 'open_0.mcap').read_bytes())
        reader = open_bag(copy, allow_truncated=True)
        assert reader.truncated
        return info['rosbag2_bagfile_information']['message_count'], reader.message_count

    writer = BagWriter(bag, chunk_size=1 << 20, flush_interval=3600)
    writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
    for i in range(3):
        writer.write_message('/clock', {'clock': {'sec': i}}, T0 + i)
    assert snapshot() == (0, 0)                  # still in the open chunk
    writer.flush()
    assert snapshot() == (3, 3)
    writer.close()

    every = tmp_path / 'every'
    with BagWriter(every, flush_interval=0.0) as writer:   # each write closes a chunk
        writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        for i in range(5):
            writer.write_message('/clock', {'clock': {'sec': i}}, T0 + i)
    with open(every / 'every_0.mcap', 'rb') as fh:
        assert make_reader(fh).get_summary().statistics.chunk_count == 5


def test_qos_profile_normalization():
    profile = qos_profile({'reliability': 2, 'durability': 'TRANSIENT_LOCAL', 'deadline': 0.25,
                           'lifespan': {'sec': 1, 'nsec': 5}, 'depth': '5'})
    assert profile['reliability'] == 'best_effort' and profile['durability'] == 'transient_local'
    assert profile['deadline'] == {'sec': 0, 'nsec': 250_000_000}
    assert profile['lifespan'] == {'sec': 1, 'nsec': 5} and profile['depth'] == 5
    assert profile['history'] == 'keep_last' and profile['liveliness'] == 'automatic'
    with pytest.raises(BagError, match='reliability'):
        qos_profile({'reliability': 'sometimes'})


# ----------------------------------------------------------------------------- truncation


CHILD = """
import sys
sys.path.insert(0, {root!r})
from ilc_ros.bag import BagWriter
writer = BagWriter(sys.argv[1], custom_data={{'trial': '7'}}, chunk_size=2048)
writer.add_topic('/cmd', 'std_msgs/msg/Float64MultiArray', {qos!r})
i = 0
while True:
    writer.write_message('/cmd', {{'data': [float(i), i * 0.5, -1.0 * i]}}, {t0} + i * 1000)
    i += 1
    if i == 400:
        print('ready', flush=True)
"""


def test_killed_writer_is_readable(tmp_path):
    bag = tmp_path / 'killed'
    script = tmp_path / 'child.py'
    script.write_text(CHILD.format(root=str(ROOT), qos=QOS, t0=T0))
    proc = subprocess.Popen([sys.executable, str(script), str(bag)], stdout=subprocess.PIPE,
                            env=dict(os.environ), text=True)
    try:
        assert proc.stdout.readline().strip() == 'ready'
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL

    with pytest.raises(BagError, match='truncated.*recorder killed.*allow_truncated'):
        open_bag(bag)
    reader = open_bag(bag, allow_truncated=True)
    assert reader.truncated and reader.custom_data == {'trial': '7'}
    got = list(reader.messages())
    assert len(got) >= 100 and reader.message_counts == {'/cmd': len(got)}
    for i, (topic, msgtype, t, msg) in enumerate(got):
        assert (topic, msgtype, t) == ('/cmd', 'std_msgs/msg/Float64MultiArray', T0 + i * 1000)
        assert msg.data == [float(i), i * 0.5, -1.0 * i]
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert 0 < info['message_count'] <= len(got)
    assert info['custom_data'] == {'trial': '7'}


def test_truncated_at_every_offset_reads_a_prefix(tmp_path):
    bag = tmp_path / 'full'
    with BagWriter(bag, chunk_size=600) as writer:
        writer.add_topic('/js', 'sensor_msgs/msg/JointState')
        for i in range(60):
            writer.write_message('/js', {'name': ['a'], 'position': [i / 7]}, T0 + i)
    data = (bag / 'full_0.mcap').read_bytes()
    full = [(t, raw) for _, _, t, raw in open_bag(bag).raw_messages()]
    assert len(full) == 60
    cut_file = tmp_path / 'cut.mcap'
    seen = []
    for cut in sorted(set(range(0, len(data), 23)) | {len(data) - 1, len(data) - 8}):
        cut_file.write_bytes(data[:cut])
        try:
            reader = open_bag(cut_file, allow_truncated=True)
        except BagError as exc:
            assert cut < 64, (cut, exc)                      # only header damage is fatal
            continue
        got = [(t, raw) for _, _, t, raw in reader.raw_messages()]
        assert reader.truncated and got == full[:len(got)], cut
        assert reader.message_counts == {'/js': len(got)} or not got
        seen.append(len(got))
    assert seen == sorted(seen) and 0 < seen[-1] == 60 and seen[0] == 0


# ----------------------------------------------------------------------------- bad input


def test_reader_errors(tmp_path):
    with pytest.raises(BagError, match='does not exist'):
        open_bag(tmp_path / 'missing')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match='no .mcap'):
        open_bag(tmp_path / 'empty')
    (tmp_path / 'x.mcap').write_text('just some text, not a bag\n')
    with pytest.raises(BagError, match='not an MCAP'):
        open_bag(tmp_path / 'x.mcap')
    (tmp_path / 'bad_yaml').mkdir()
    (tmp_path / 'bad_yaml' / 'metadata.yaml').write_text('a: [unclosed')
    with pytest.raises(BagError, match='metadata.yaml'):
        open_bag(tmp_path / 'bad_yaml')

    def plain_mcap(path, profile, encoding):
        with open(path, 'wb') as fh:
            writer = McapWriter(fh)
            writer.start(profile=profile, library='test')
            schema = writer.register_schema('std_msgs/msg/String', 'ros2msg', b'string data')
            channel = writer.register_channel('/s', encoding, schema)
            writer.add_message(channel, log_time=1, data=b'\x00\x01\x00\x00\x01\x00\x00\x00\x00',
                               publish_time=1)
            writer.finish()

    plain_mcap(tmp_path / 'noprofile.mcap', '', 'cdr')
    with pytest.raises(BagError, match="profile ''"):
        open_bag(tmp_path / 'noprofile.mcap')
    plain_mcap(tmp_path / 'json.mcap', 'ros2', 'json')
    with pytest.raises(BagError, match='cdr'):
        open_bag(tmp_path / 'json.mcap')
    plain_mcap(tmp_path / 'ok.mcap', 'ros2', 'cdr')          # the same file, valid: readable
    assert [m[3].data for m in open_bag(tmp_path / 'ok.mcap').messages()] == ['']


def test_module_does_not_import_rclpy(tmp_path):
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(ROOT)!r})
        from ilc_ros.bag import BagWriter, open_bag
        with BagWriter({str(tmp_path / 'b')!r}) as writer:
            writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
            writer.write_message('/clock', {{'clock': {{'sec': 4}}}}, 5)
        assert [m[3].clock.sec for m in open_bag({str(tmp_path / 'b')!r}).messages()] == [4]
        assert 'rclpy' not in sys.modules, 'rclpy was imported'
        """)
    subprocess.run([sys.executable, '-c', code], check=True, env=dict(os.environ))
