"""Write ROS 2 bags (rosbag2 folder layout, MCAP storage) without rosbag2_py.

A bag written by :class:`BagWriter` is a folder holding ``<name>_0.mcap`` and ``metadata.yaml``,
as ``ros2 bag record -s mcap`` writes it on Jazzy, so ``ros2 bag`` and ``rosbags`` read it.
The writer survives being killed: chunks are flushed as they complete and ``metadata.yaml`` is
rewritten atomically after each one, so a killed recording is readable up to its last chunk
(``open_bag(path, allow_truncated=True)``). Only public APIs of ``mcap`` are used.
"""

import os
from pathlib import Path
import time

from mcap.writer import CompressionType, LIBRARY_IDENTIFIER, Writer as McapWriter
import yaml

from ilc_ros import __version__
from ilc_ros.bag.codec import encode_message
from ilc_ros.bag.definitions import message_definition, normalize_msgtype
from ilc_ros.bag.qos import qos_profile
from ilc_ros.core.errors import BagError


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
    def custom_data(self):
        """Return the ``custom_data`` entries so far (a copy)."""
        return dict(self._custom)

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

    @property
    def closed(self):
        """Whether :meth:`close` was called (writes then raise BagError)."""
        return self._closed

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
