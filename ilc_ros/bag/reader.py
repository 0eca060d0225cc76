"""Read ROS 2 bags (a rosbag2 MCAP folder or a bare ``.mcap`` file) without rclpy.

Complete files are read through their index; files without footer (a killed recorder) are
scanned up to their last complete chunk when ``allow_truncated`` is given. Messages are decoded
with mcap-ros2-support's public decoder factory.
"""

import collections
import heapq
import io
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Header, Message, Schema
from mcap.stream_reader import breakup_chunk
import yaml

from ilc_ros.bag.codec import decode_message
from ilc_ros.core.errors import BagError

MCAP_MAGIC = b'\x89MCAP0\r\n'
_FOOTER_TAIL = 1 + 8 + 20 + 8   # footer record (opcode, length, 20-byte body) + closing magic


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
        self.undecodable = collections.Counter()    # topic -> messages skipped by messages()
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
        ``bytes``, other arrays are lists). A message whose bytes do not decode as its type (a
        stray publisher's junk that the recorder kept, as the nodes saw it and rejected it) is
        skipped and counted in :attr:`undecodable`; the file's own integrity is checked by the
        MCAP layer (chunk CRCs), not here.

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
            except BagError:
                self.undecodable[channel.topic] += 1
                continue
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
