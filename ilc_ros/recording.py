"""Record and read ROS 2 bags (rosbag2 folder layout, MCAP storage) without rosbag2_py.

A bag written by :class:`BagWriter` is a folder holding ``<name>_0.mcap`` and ``metadata.yaml``,
as ``ros2 bag record -s mcap`` writes it on Jazzy, so ``ros2 bag`` and ``rosbags`` read it.
The writer survives being killed: chunks are flushed as they complete and ``metadata.yaml`` is
rewritten atomically after each one, so a killed recording is readable up to its last chunk with
``open_bag(path, allow_truncated=True)``.

Nothing here imports rclpy: messages are encoded and decoded with the pure-Python CDR code of
``mcap_ros2`` from the ``.msg`` definitions found under the ament prefixes.
"""

import dataclasses
import functools
import heapq
import io
import os
from pathlib import Path
import re
import sys
import time

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Header, Message, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, LIBRARY_IDENTIFIER, Writer as McapWriter
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic
import yaml

from ilc_ros import __version__
from ilc_ros.core.errors import BagError

__all__ = ['BagReader', 'BagWriter', 'decode_message', 'encode_message', 'message_definition',
           'normalize_msgtype', 'open_bag', 'qos_profile']

MCAP_MAGIC = b'\x89MCAP0\r\n'
_FOOTER_TAIL = 1 + 8 + 20 + 8   # footer record (opcode, length, 20-byte body) + closing magic
_SEPARATOR = '=' * 80
_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'))
_TYPE_RE = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)/(?:msg/)?([A-Za-z][A-Za-z0-9_]*)$')
_INFINITE = {'sec': 9223372036, 'nsec': 854775807}   # RMW_DURATION_INFINITE as Jazzy writes it
_QOS_DEFAULTS = {
    'history': 'keep_last', 'depth': 10, 'reliability': 'reliable', 'durability': 'volatile',
    'deadline': _INFINITE, 'lifespan': _INFINITE, 'liveliness': 'automatic',
    'liveliness_lease_duration': _INFINITE, 'avoid_ros_namespace_conventions': False}
_QOS_ENUMS = {
    'history': ('system_default', 'keep_last', 'keep_all', 'unknown'),
    'reliability': ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available'),
    'durability': ('system_default', 'transient_local', 'volatile', 'unknown', 'best_available'),
    'liveliness': ('system_default', 'automatic', 'manual_by_node', 'manual_by_topic', 'unknown',
                   'best_available')}


# --------------------------------------------------------------------------- definitions


def _split_type(msgtype):
    """Return ``(package, name)`` of ``pkg/Type`` or ``pkg/msg/Type``, or raise BagError."""
    match = _TYPE_RE.match(msgtype.strip())
    if match is None:
        raise BagError(f'not a ROS 2 message type name: {msgtype!r} (expected pkg/msg/Type)')
    return match.group(1), match.group(2)


def normalize_msgtype(msgtype):
    """Return the ``pkg/msg/Type`` spelling of ``pkg/Type`` or ``pkg/msg/Type``.

    Parameters
    ----------
    msgtype : str
        Message type name.

    Returns
    -------
    str
        The canonical name.
    """
    pkg, name = _split_type(msgtype)
    return f'{pkg}/msg/{name}'


def _search_prefixes(prefix=None):
    """Return the ament prefixes to search: ``prefix`` or $AMENT_PREFIX_PATH, then sys.prefix."""
    if prefix is not None:
        return tuple(p for p in str(prefix).split(os.pathsep) if p)
    env = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    return tuple(dict.fromkeys(env + [sys.prefix]))


def _dependencies(text, pkg):
    """Return the sorted set of non-builtin field types (``pkg/Type``) a .msg text uses."""
    deps = set()
    for line in text.splitlines():
        words = line.split('#', 1)[0].split()
        if len(words) < 2:
            continue
        base = re.sub(r'\[[^\]]*\]$', '', words[0]).split('<=', 1)[0]
        if base in _PRIMITIVES:
            continue
        if '/' in base:
            dep_pkg, dep_name = _split_type(base)
        else:
            dep_pkg, dep_name = pkg, base
        deps.add(f'{dep_pkg}/{dep_name}')
    return sorted(deps)


@functools.lru_cache(maxsize=None)
def _definition(msgtype, prefixes):
    """Build the concatenated definition like rosbag2_storage_mcap (cached per search path)."""
    seen = set()

    def load(pkg, name, needed_by):
        for root in prefixes:
            path = Path(root, 'share', pkg, 'msg', f'{name}.msg')
            if path.is_file():
                return path.read_text(encoding='utf-8')
        where = f' (needed by {needed_by})' if needed_by else ''
        raise BagError(f'no message definition for {pkg}/msg/{name}{where}: {name}.msg not in '
                       f'share/{pkg}/msg/ of any of {list(prefixes)}; source the workspace '
                       'that provides it or set AMENT_PREFIX_PATH')

    def expand(pkg, name, needed_by):
        text = load(pkg, name, needed_by)
        for dep in _dependencies(text, pkg):
            if dep not in seen:
                seen.add(dep)
                dep_pkg, dep_name = dep.split('/')
                sub = expand(dep_pkg, dep_name, f'{pkg}/{name}')
                text += f'\n{_SEPARATOR}\nMSG: {dep}\n{sub}'
        return text

    return expand(*_split_type(msgtype), None)


def message_definition(msgtype, prefix=None):
    """Return the full ``ros2msg`` definition of a message type, as rosbag2 stores it in MCAP.

    The text is the type's ``.msg`` file followed, for every nested non-builtin type (each once,
    depth first, sorted per level like rosbag2_storage_mcap), by a line of 80 ``=``, a line
    ``MSG: pkg/Type`` and that type's ``.msg`` file.

    Parameters
    ----------
    msgtype : str
        ``pkg/msg/Type`` or ``pkg/Type``.
    prefix : str, optional
        Ament prefix (or ``os.pathsep``-separated list) to search instead of
        ``$AMENT_PREFIX_PATH`` followed by ``sys.prefix``.

    Returns
    -------
    str
        The definition text.

    Raises
    ------
    BagError
        When the name is malformed or a ``.msg`` file cannot be found.
    """
    return _definition(normalize_msgtype(msgtype), _search_prefixes(prefix))


def qos_profile(qos=None):
    """Return a complete rosbag2 (Jazzy, metadata v9) QoS dict, defaults filled in.

    Parameters
    ----------
    qos : dict, optional
        Any of history, depth, reliability, durability, deadline, lifespan, liveliness,
        liveliness_lease_duration, avoid_ros_namespace_conventions. Policies are names
        ('reliable', 'transient_local', ...) or their rmw enum integers; durations are
        ``{'sec': s, 'nsec': ns}`` or seconds.

    Returns
    -------
    dict
        The profile with every key; unspecified durations are infinite.

    Raises
    ------
    BagError
        On an unknown key or policy value.
    """
    out = dict(_QOS_DEFAULTS)
    for key, value in (qos or {}).items():
        if key not in out:
            raise BagError(f'unknown QoS key {key!r}; expected one of {sorted(out)}')
        if key in _QOS_ENUMS:
            names = _QOS_ENUMS[key]
            value = names[value] if isinstance(value, int) and 0 <= value < len(names) else value
            value = str(value).lower()
            if value not in names:
                raise BagError(f'bad QoS {key} {value!r}; expected one of {list(names)}')
        elif isinstance(out[key], dict):
            if not isinstance(value, dict):
                sec = int(value // 1)
                value = {'sec': sec, 'nsec': int(round((value - sec) * 1e9))}
            value = {'sec': int(value['sec']), 'nsec': int(value['nsec'])}
        elif key == 'depth':
            value = int(value)
        else:
            value = bool(value)
        out[key] = value
    return out


def _plain(value, ftype=''):
    """Turn rclpy / rosbags / numpy values into what the mcap_ros2 encoder accepts."""
    if hasattr(value, 'get_fields_and_field_types'):          # rclpy message
        return {name: _plain(getattr(value, name), t)
                for name, t in value.get_fields_and_field_types().items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):   # rosbags message
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, bytes) and ftype == 'octet':          # rclpy 'byte' is bytes of len 1
        return value[0]
    if isinstance(value, (list, tuple)):
        if value and all(isinstance(v, bytes) for v in value):  # rclpy byte[]: list of bytes
            return b''.join(value)
        return [_plain(v) for v in value]
    if hasattr(value, 'dtype') and hasattr(value, 'tolist'):   # numpy array or scalar
        return value.tolist()
    return value


@functools.lru_cache(maxsize=None)
def _codec(kind, msgtype, text):
    """Return the mcap_ros2 encoder or decoder of ``msgtype`` built from its definition text."""
    build = serialize_dynamic if kind == 'encode' else generate_dynamic
    try:
        return build(msgtype, text)[msgtype]
    except Exception as exc:   # noqa: B902 -- the vendored rosidl parser raises many kinds
        raise BagError(f'cannot parse the definition of {msgtype}: {exc}') from None


def encode_message(msgtype, msg, prefix=None):
    """Return the exact CDR bytes of a message (pure Python, no rclpy).

    Parameters
    ----------
    msgtype : str
        ``pkg/msg/Type``.
    msg : object
        An rclpy message, a rosbags message, a dict, or any object with the fields as attributes;
        missing fields take their defaults.
    prefix : str, optional
        Where to look for definitions (see :func:`message_definition`).

    Returns
    -------
    bytes
        CDR with its 4-byte encapsulation header and no trailing padding.

    Raises
    ------
    BagError
        If the definition is not found or the message does not fit it.
    """
    msgtype = normalize_msgtype(msgtype)
    encoder = _codec('encode', msgtype, message_definition(msgtype, prefix))
    try:
        return encoder(_plain(msg))
    except (TypeError, ValueError, AttributeError, OverflowError, KeyError) as exc:
        raise BagError(f'cannot encode {type(msg).__name__} as {msgtype}: {exc}') from None


def decode_message(msgtype, data, definition=None):
    """Decode CDR bytes into an ``mcap_ros2`` message object (fields as attributes).

    Parameters
    ----------
    msgtype : str
        ``pkg/msg/Type``.
    data : bytes
        CDR bytes with encapsulation header.
    definition : str, optional
        Full definition text (default: :func:`message_definition` of ``msgtype``).

    Returns
    -------
    object
        The message; ``uint8[]`` fields are ``bytes``, other arrays lists.

    Raises
    ------
    BagError
        If the bytes do not match the definition.
    """
    msgtype = normalize_msgtype(msgtype)
    decoder = _codec('decode', msgtype, definition or message_definition(msgtype))
    try:
        return decoder(bytes(data))
    except Exception as exc:   # noqa: B902 -- struct, unicode and index errors alike
        raise BagError(f'cannot decode {len(data)} bytes as {msgtype}: {exc}') from None


# --------------------------------------------------------------------------- writing


class BagWriter:
    """Write a rosbag2 (Jazzy) MCAP bag folder, robust to the process being killed.

    Parameters
    ----------
    bag_dir : str or os.PathLike
        Folder to create (or an existing empty one); the MCAP file is ``<name>_0.mcap``.
    custom_data : dict of str to str, optional
        Stored in metadata.yaml ``custom_data`` (and in the MCAP ``rosbag2`` metadata record).
    chunk_size : int, optional
        Uncompressed chunk size in bytes; a kill loses at most the chunk being filled.
    flush_interval : float, optional
        Seconds after which a partly filled chunk is closed anyway (checked at each write and by
        :meth:`flush`), bounding the loss for slow topics.

    Raises
    ------
    BagError
        If ``bag_dir`` exists and is not an empty folder.
    """

    def __init__(self, bag_dir, custom_data=None, chunk_size=256 * 1024, flush_interval=5.0):
        self.path = Path(bag_dir)
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise BagError(f'refusing to overwrite {self.path}: it exists and is not empty')
        self.path.mkdir(parents=True, exist_ok=True)
        self.file_name = f'{self.path.resolve().name}_0.mcap'
        self._custom = {}
        for key, value in (custom_data or {}).items():
            self._check_custom(key, value)
            self._custom[key] = value
        self._flush_interval = flush_interval
        self._topics = {}       # name -> (msgtype, qos dict, channel id)
        self._schemas = {}      # msgtype -> schema id
        self._counts = {}
        self._times = None      # (first, last) log time
        self._durable = ({}, None)   # counts and times as of the last flushed chunk
        self._closed = False
        self._fh = open(self.path / self.file_name, 'wb')
        self._mcap = McapWriter(self._fh, chunk_size=chunk_size,
                                compression=CompressionType.ZSTD)
        self._mcap.start(profile='ros2', library=f'ilc_ros/{__version__} ({LIBRARY_IDENTIFIER})')
        self._fh.flush()
        self._pos = self._fh.tell()
        self._last_flush = time.monotonic()
        self._write_metadata(final=False)

    @staticmethod
    def _check_custom(key, value):
        if not isinstance(key, str) or not isinstance(value, str):
            raise BagError(f'custom_data must map str to str, got {key!r}: {value!r}')

    @property
    def topics(self):
        """Map of topic name to ``pkg/msg/Type``."""
        return {name: entry[0] for name, entry in self._topics.items()}

    @property
    def message_counts(self):
        """Map of topic name to the number of messages written."""
        return dict(self._counts)

    @property
    def message_count(self):
        """Total number of messages written."""
        return sum(self._counts.values())

    def add_topic(self, name, msgtype, qos=None):
        """Register a topic (idempotent for the same type).

        Parameters
        ----------
        name : str
            Topic name.
        msgtype : str
            ``pkg/msg/Type``; its definition must be findable (see :func:`message_definition`).
        qos : dict, optional
            Offered QoS, completed by :func:`qos_profile`.

        Raises
        ------
        BagError
            If the topic exists with another type, the writer is closed, or the type is unknown.
        """
        msgtype = normalize_msgtype(msgtype)
        self._check_open()
        if name in self._topics:
            if self._topics[name][0] != msgtype:
                raise BagError(f'topic {name} already recorded as {self._topics[name][0]}, '
                               f'not {msgtype}')
            return
        profile = qos_profile(qos)
        if msgtype not in self._schemas:
            text = message_definition(msgtype)
            self._schemas[msgtype] = self._mcap.register_schema(
                msgtype, 'ros2msg', text.encode())
        channel_id = self._mcap.register_channel(
            name, 'cdr', self._schemas[msgtype],
            {'offered_qos_profiles': _qos_yaml([profile]), 'topic_type_hash': ''})
        self._topics[name] = (msgtype, profile, channel_id)
        self._counts[name] = 0
        self._after_write()

    def write(self, topic, data, log_time_ns, publish_time_ns=None):
        """Write one CDR-serialized message.

        Parameters
        ----------
        topic : str
            A topic registered with :meth:`add_topic`.
        data : bytes
            Exact CDR bytes including the 4-byte encapsulation header.
        log_time_ns : int
            Receive time in nanoseconds (the bag timestamp).
        publish_time_ns : int, optional
            Publish time; defaults to ``log_time_ns``.
        """
        self._check_open()
        if topic not in self._topics:
            raise BagError(f'topic {topic} was not added (call add_topic first)')
        log_time_ns = int(log_time_ns)
        self._mcap.add_message(
            channel_id=self._topics[topic][2], log_time=log_time_ns, data=bytes(data),
            publish_time=log_time_ns if publish_time_ns is None else int(publish_time_ns),
            sequence=self._counts[topic] & 0xFFFFFFFF)
        self._counts[topic] += 1
        first, last = self._times or (log_time_ns, log_time_ns)
        self._times = (min(first, log_time_ns), max(last, log_time_ns))
        self._after_write()

    def write_message(self, topic, msg, log_time_ns, publish_time_ns=None):
        """CDR-encode and write a message object.

        Parameters
        ----------
        topic : str
            A topic registered with :meth:`add_topic`.
        msg : object
            An rclpy message, a rosbags message, a dict, or any object with the fields as
            attributes (missing fields take their defaults).
        log_time_ns : int
            Bag timestamp in nanoseconds.
        publish_time_ns : int, optional
            Publish time; defaults to ``log_time_ns``.
        """
        if topic not in self._topics:
            raise BagError(f'topic {topic} was not added (call add_topic first)')
        data = encode_message(self._topics[topic][0], msg)
        self.write(topic, data, log_time_ns, publish_time_ns)

    def set_custom_data(self, key, value):
        """Set a ``custom_data`` entry (written with the next metadata update and at close).

        Parameters
        ----------
        key : str
            Key.
        value : str
            Value.
        """
        self._check_custom(key, value)
        self._custom[key] = value
        if not self._closed:
            self._write_metadata(final=False)

    def flush(self):
        """Close the current chunk (if it has messages) and update metadata.yaml."""
        self._check_open()
        self._mcap.flush()
        self._after_write(force=True)

    def close(self):
        """Finish the MCAP file (summary, footer) and write the final metadata.yaml."""
        if self._closed:
            return
        self._closed = True
        try:
            self._mcap.add_metadata('rosbag2', {'serialized_metadata': self._metadata_text(True)})
            self._mcap.finish()
        finally:
            self._fh.close()
        self._write_metadata(final=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close()

    def _check_open(self):
        if self._closed:
            raise BagError(f'bag {self.path} is closed')

    def _after_write(self, force=False):
        """Flush the file and metadata when the MCAP writer completed a chunk."""
        if not force and time.monotonic() - self._last_flush >= self._flush_interval:
            self._mcap.flush()
            force = True
        pos = self._fh.tell()
        if force or pos != self._pos:
            self._fh.flush()
            self._pos = pos
            self._last_flush = time.monotonic()
            self._durable = (dict(self._counts), self._times)
            self._write_metadata(final=False)

    def _metadata_text(self, final):
        counts, times = (self._counts, self._times) if final else self._durable
        first, last = times or (0, 0)
        total = sum(counts.values())
        topics = [{'topic_metadata': {'name': name, 'type': msgtype,
                                      'serialization_format': 'cdr',
                                      'offered_qos_profiles': [qos],
                                      'type_description_hash': ''},
                   'message_count': counts.get(name, 0)}
                  for name, (msgtype, qos, _) in self._topics.items()]
        info = {
            'version': 9, 'storage_identifier': 'mcap',
            'duration': {'nanoseconds': last - first},
            'starting_time': {'nanoseconds_since_epoch': first},
            'message_count': total, 'topics_with_message_count': topics,
            'compression_format': '', 'compression_mode': '',
            'relative_file_paths': [self.file_name],
            'files': [{'path': self.file_name,
                       'starting_time': {'nanoseconds_since_epoch': first},
                       'duration': {'nanoseconds': last - first}, 'message_count': total}],
            'custom_data': dict(self._custom), 'ros_distro': 'jazzy'}
        return _dump({'rosbag2_bagfile_information': info})

    def _write_metadata(self, final):
        tmp = self.path / '.metadata.yaml.tmp'
        tmp.write_text(self._metadata_text(final), encoding='utf-8')
        os.replace(tmp, self.path / 'metadata.yaml')


class _Dumper(yaml.SafeDumper):
    """Safe YAML dumper that writes shared values out instead of as anchors and aliases."""

    def ignore_aliases(self, data):
        return True


def _dump(data):
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=False)


def _qos_yaml(profiles):
    """Serialize QoS profiles as the YAML text rosbag2 puts in MCAP channel metadata."""
    return _dump(profiles).strip()


# --------------------------------------------------------------------------- reading


def _load_yaml(path):
    try:
        return yaml.safe_load(path.read_text(encoding='utf-8'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise BagError(f'cannot read {path}: {exc}') from None


class _McapFile:
    """One MCAP file of a bag: validated at open, complete (indexed) or truncated (scanned)."""

    def __init__(self, path, allow_truncated):
        self.path = path
        try:
            with open(path, 'rb') as fh:
                head = fh.read(len(MCAP_MAGIC))
                size = fh.seek(0, io.SEEK_END)
                fh.seek(max(0, size - _FOOTER_TAIL))
                tail = fh.read()
        except OSError as exc:
            raise BagError(f'cannot read {path}: {exc.strerror}') from None
        self.size = size
        if head != MCAP_MAGIC:
            raise BagError(f'{path} is not an MCAP file (bad magic)')
        self.truncated = not (size >= 2 * len(MCAP_MAGIC) + _FOOTER_TAIL
                              and tail.endswith(MCAP_MAGIC)
                              and tail[:9] == b'\x02' + (20).to_bytes(8, 'little'))
        self.schemas, self.channels, self.counts = {}, {}, {}
        self.embedded_metadata = None
        self.summary = None
        if self.truncated:
            for _schema, channel, _msg in self._scan():
                self.counts[channel.id] = self.counts.get(channel.id, 0) + 1
            if not allow_truncated:
                raise BagError(
                    f'{path} is truncated (no MCAP footer/summary: recorder killed?); '
                    f'{sum(self.counts.values())} messages in complete chunks are readable, '
                    'pass allow_truncated=True to read them')
        else:
            self._read_summary()

    def _check(self, header=None, schema=None, channel=None):
        if header is not None and header.profile != 'ros2':
            raise BagError(f'{self.path} is not a ROS 2 bag: MCAP profile {header.profile!r}, '
                           "expected 'ros2'")
        if channel is not None and channel.message_encoding != 'cdr':
            raise BagError(f'{self.path}: topic {channel.topic} has message encoding '
                           f'{channel.message_encoding!r}, expected cdr')
        if schema is not None and schema.encoding != 'ros2msg':
            raise BagError(f'{self.path}: schema {schema.name} has encoding '
                           f'{schema.encoding!r}, expected ros2msg')

    def _read_summary(self):
        try:
            with open(self.path, 'rb') as fh:
                reader = make_reader(fh)
                self._check(header=reader.get_header())
                self.summary = reader.get_summary()
                meta = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
        except BagError:
            raise
        except Exception as exc:   # noqa: B902 -- any decoding failure means a corrupt file
            raise BagError(f'{self.path} is not a readable MCAP file: {exc}') from None
        if meta:
            self.embedded_metadata = meta[-1].metadata.get('serialized_metadata')
        if self.summary is None:    # valid file written without a summary section: scan it
            for _schema, channel, _msg in self._scan():
                self.counts[channel.id] = self.counts.get(channel.id, 0) + 1
            return
        self.schemas, self.channels = dict(self.summary.schemas), dict(self.summary.channels)
        for channel in self.channels.values():
            self._check(schema=self.schemas.get(channel.schema_id), channel=channel)
            if channel.schema_id not in self.schemas:
                raise BagError(f'{self.path}: topic {channel.topic} has no schema')
        stats = self.summary.statistics
        self.counts = dict(stats.channel_message_counts) if stats else {}

    def _scan(self):
        """Yield (schema, channel, message) in file order, stopping at a torn or bad record."""
        readers = {Opcode.HEADER: Header.read, Opcode.SCHEMA: Schema.read,
                   Opcode.CHANNEL: Channel.read, Opcode.CHUNK: Chunk.read}
        with open(self.path, 'rb') as fh:
            fh.seek(len(MCAP_MAGIC))
            while True:
                head = fh.read(9)
                length = int.from_bytes(head[1:], 'little') if len(head) == 9 else -1
                if length < 0 or length > self.size - fh.tell() or head[0] in (
                        Opcode.DATA_END, Opcode.FOOTER):
                    return          # end of the data section, or the truncation point
                body = fh.read(length)
                if head[0] != Opcode.MESSAGE and head[0] not in readers:
                    continue
                try:
                    stream = ReadDataStream(io.BytesIO(body))
                    if head[0] == Opcode.MESSAGE:
                        items = [Message.read(stream, length)]
                    else:
                        items = [readers[head[0]](stream)]
                    if head[0] == Opcode.CHUNK:
                        items = breakup_chunk(items[0], validate_crc=True)
                except Exception:   # noqa: B902 -- corrupt record (CRC, compression): stop
                    return
                for item in items:
                    if isinstance(item, Header):
                        self._check(header=item)
                    elif isinstance(item, Schema):
                        self._check(schema=item)
                        self.schemas[item.id] = item
                    elif isinstance(item, Channel):
                        self._check(channel=item)
                        if item.schema_id not in self.schemas:
                            raise BagError(f'{self.path}: topic {item.topic} has no schema')
                        self.channels[item.id] = item
                    elif isinstance(item, Message) and item.channel_id in self.channels:
                        channel = self.channels[item.channel_id]
                        yield self.schemas[channel.schema_id], channel, item

    def iter_messages(self, topics):
        """Yield (schema, channel, message) in log-time order."""
        if self.summary is None:
            items = [x for x in self._scan() if topics is None or x[1].topic in topics]
            yield from sorted(items, key=lambda x: x[2].log_time)   # stable: keeps file order
            return
        with open(self.path, 'rb') as fh:
            yield from make_reader(fh).iter_messages(topics=topics, log_time_order=True)


class BagReader:
    """Read a ROS 2 MCAP bag: a rosbag2 folder or a bare ``.mcap`` file; rclpy is not needed.

    Parameters
    ----------
    path : str or os.PathLike
        Bag folder (with or without metadata.yaml) or ``.mcap`` file.
    allow_truncated : bool, optional
        Read files without footer (killed recorder) up to their last complete chunk instead of
        raising. Such files are scanned instead of indexed: :meth:`messages` sorts them in
        memory.

    Attributes
    ----------
    metadata : dict or None
        The ``rosbag2_bagfile_information`` mapping of metadata.yaml (None for a bare file).
        During a recording, or after a kill, its counts lag behind the MCAP file.
    custom_data : dict of str to str
        From metadata.yaml, or for a bare file from its embedded ``rosbag2`` metadata record.
    truncated : bool
        Whether a file lacked its footer (only possible with ``allow_truncated``).

    Raises
    ------
    BagError
        If the path is missing, holds no MCAP file, is not a ROS 2 MCAP (profile ``ros2``,
        ``ros2msg`` schemas, ``cdr`` messages), or is truncated and ``allow_truncated`` is False.
    """

    def __init__(self, path, allow_truncated=False):
        self.path = Path(path)
        self.metadata = None
        if not self.path.exists():
            raise BagError(f'bag {self.path} does not exist')
        if self.path.is_dir():
            files = self._folder_files()
        else:
            files = [self.path]
        self._files = [_McapFile(f, allow_truncated) for f in files]
        self.truncated = any(f.truncated for f in self._files)
        custom = None
        if self.metadata is not None:
            custom = self.metadata.get('custom_data')
        elif self._files[0].embedded_metadata:
            try:
                info = yaml.safe_load(self._files[0].embedded_metadata)
                custom = info['rosbag2_bagfile_information'].get('custom_data')
            except (yaml.YAMLError, TypeError, KeyError, AttributeError):
                custom = None
        self.custom_data = {str(k): str(v) for k, v in (custom or {}).items()}

    def _folder_files(self):
        meta_path = self.path / 'metadata.yaml'
        if meta_path.is_file():
            doc = _load_yaml(meta_path)
            if not isinstance(doc, dict) or not isinstance(
                    doc.get('rosbag2_bagfile_information'), dict):
                raise BagError(f'{meta_path} has no rosbag2_bagfile_information mapping')
            self.metadata = doc['rosbag2_bagfile_information']
            storage = self.metadata.get('storage_identifier', 'mcap')
            if storage != 'mcap':
                raise BagError(f'{self.path} uses storage {storage!r}; only mcap is supported')
            if str(self.metadata.get('compression_mode') or 'none').lower() != 'none':
                raise BagError(f'{self.path} is a compressed bag (compression_mode '
                               f"{self.metadata['compression_mode']!r}); decompress it first")
            files = [self.path / Path(p).name
                     for p in self.metadata.get('relative_file_paths') or []]
            missing = [str(f) for f in files if not f.is_file()]
            if missing:
                raise BagError(f'{self.path}: files listed in metadata.yaml missing: {missing}')
            if files:
                return files
        files = sorted(self.path.glob('*.mcap'))
        if not files:
            raise BagError(f'{self.path} holds no .mcap file')
        return files

    @property
    def topics(self):
        """Map of topic name to ``pkg/msg/Type``."""
        return {ch.topic: f.schemas[ch.schema_id].name
                for f in self._files for ch in f.channels.values()}

    @property
    def message_counts(self):
        """Map of topic name to the number of readable messages."""
        counts = dict.fromkeys(self.topics, 0)
        for f in self._files:
            for cid, n in f.counts.items():
                counts[f.channels[cid].topic] += n
        return counts

    @property
    def message_count(self):
        """Total number of readable messages."""
        return sum(self.message_counts.values())

    def _iter(self, topics):
        if isinstance(topics, str):
            topics = [topics]
        topics = None if topics is None else set(topics)
        per_file = [f.iter_messages(topics) for f in self._files]
        merged = per_file[0] if len(per_file) == 1 else heapq.merge(
            *per_file, key=lambda x: x[2].log_time)
        try:
            yield from merged
        except BagError:
            raise
        except Exception as exc:   # noqa: B902 -- corrupt chunk in an indexed file
            raise BagError(f'{self.path}: cannot read messages: {exc}') from None

    def raw_messages(self, topics=None):
        """Yield ``(topic, msgtype, log_time_ns, cdr_bytes)`` in log-time order.

        Parameters
        ----------
        topics : str or iterable of str, optional
            Only these topics.

        Yields
        ------
        tuple
            Topic, ``pkg/msg/Type``, log time in ns, CDR bytes.
        """
        for schema, channel, msg in self._iter(topics):
            yield channel.topic, schema.name, msg.log_time, msg.data

    def messages(self, topics=None):
        """Yield ``(topic, msgtype, log_time_ns, msg)`` in log-time order, decoded.

        The messages are ``mcap_ros2`` objects with the fields as attributes (``uint8[]`` is
        ``bytes``, other arrays are lists).

        Parameters
        ----------
        topics : str or iterable of str, optional
            Only these topics.

        Yields
        ------
        tuple
            Topic, ``pkg/msg/Type``, log time in ns, decoded message.
        """
        for schema, channel, msg in self._iter(topics):
            try:
                decoded = decode_message(schema.name, msg.data, schema.data.decode())
            except BagError as exc:
                raise BagError(f'{self.path}: topic {channel.topic} at {msg.log_time}: {exc}') \
                    from None
            yield channel.topic, schema.name, msg.log_time, decoded

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        return None


def open_bag(path, allow_truncated=False):
    """Open a bag folder or ``.mcap`` file for reading (see :class:`BagReader`).

    Parameters
    ----------
    path : str or os.PathLike
        Bag folder or MCAP file.
    allow_truncated : bool, optional
        Read a killed recording up to its last complete chunk.

    Returns
    -------
    BagReader
        The reader.
    """
    return BagReader(path, allow_truncated=allow_truncated)
