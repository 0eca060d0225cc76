"""CDR encoding and decoding of ROS 2 messages from their definitions, without rclpy.

Only public APIs of the dependencies are used: decoding with mcap-ros2-support's
:class:`mcap_ros2.decoder.DecoderFactory` (the objects it returns have the fields as
attributes), encoding with rosbags' type store (:meth:`rosbags.typesys.store.Typestore.
serialize_cdr`), both built from the ``ros2msg`` definition text that the bag stores.
"""

import array
import dataclasses
import functools

from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import get_types_from_msg, get_typestore, Stores

from ilc_ros.bag.definitions import message_definition, normalize_msgtype
from ilc_ros.core.errors import BagError

__all__ = ['decode_message', 'encode_message']

_DTYPES = {'bool': np.bool_, 'byte': np.uint8, 'char': np.uint8, 'int8': np.int8,
           'uint8': np.uint8, 'int16': np.int16, 'uint16': np.uint16, 'int32': np.int32,
           'uint32': np.uint32, 'int64': np.int64, 'uint64': np.uint64,
           'float32': np.float32, 'float64': np.float64}


def _plain(value):
    """Turn rclpy / rosbags / mcap_ros2 / numpy values into dicts, lists and scalars."""
    if hasattr(value, 'get_fields_and_field_types'):          # rclpy message
        return {name: _plain(getattr(value, name))
                for name in value.get_fields_and_field_types()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):   # rosbags message
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if not f.name.startswith('__')}
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (bytes, bytearray)):
        return bytes(value)
    if isinstance(value, (list, tuple)):
        if value and all(isinstance(v, bytes) and len(v) == 1 for v in value):
            return b''.join(value)                              # rclpy byte[]: list of bytes
        return [_plain(v) for v in value]
    if hasattr(value, 'dtype') and hasattr(value, 'tolist'):   # numpy array or scalar
        return value
    if hasattr(value, '__slots__') and not isinstance(value, (str, int, float, bool)):
        return {name: _plain(getattr(value, name)) for name in value.__slots__}
    return value


def _field_defaults(text, msgtype):
    """``{msgtype: {field: value}}`` of the default values written in a definition text."""
    import yaml
    out = {}
    current = normalize_msgtype(msgtype)
    for line in text.splitlines():
        if line.startswith('MSG: '):
            current = normalize_msgtype(line[5:].strip())
            continue
        words = line.split('#', 1)[0].split(None, 2)
        if len(words) == 3 and '=' not in words[1] and not words[2].startswith('='):
            try:
                out.setdefault(current, {})[words[1]] = yaml.safe_load(words[2])
            except yaml.YAMLError:
                pass
    return out


@functools.lru_cache(maxsize=None)
def _store(msgtype, text):
    try:
        types = get_types_from_msg(text, msgtype)
        store = get_typestore(Stores.EMPTY)
        store.register(types)
    except Exception as exc:   # noqa: B902 -- the msg parser raises several kinds
        raise BagError(f'cannot parse the definition of {msgtype}: {exc}') from None
    store.ilc_defaults = _field_defaults(text, msgtype)
    return store


def _scalar(base, value, where):
    if base in ('string', 'wstring'):
        if not isinstance(value, str):
            raise TypeError(f'{where} must be a string, got {value!r}')
        return value
    if value is None:
        raise TypeError(f'{where} is None')
    if isinstance(value, bytes):
        if len(value) != 1:
            raise TypeError(f'{where} must be one byte, got {value!r}')
        value = value[0]
    if base == 'bool':
        return bool(value)
    if base in ('float32', 'float64'):
        return float(value)
    if isinstance(value, float) or not isinstance(value, (int, np.integer, bool)):
        raise TypeError(f'{where} must be an integer, got {value!r}')
    return int(value)


def _default(store, node, where):
    kind, spec = node
    if kind == Nodetype.BASE:
        base = spec[0]
        return '' if base in ('string', 'wstring') else (False if base == 'bool' else 0)
    if kind == Nodetype.NAME:
        return _build(store, spec, {}, where)
    return _build_array(store, node, [], where)


def _build_array(store, node, value, where):
    kind, (inner, length) = node
    if isinstance(value, (bytes, bytearray)):
        value = np.frombuffer(bytes(value), dtype=np.uint8)
    if isinstance(value, array.array):
        value = np.frombuffer(value, dtype=np.dtype(value.typecode)) if len(value) \
            else np.zeros(0)
    if not isinstance(value, (list, tuple, np.ndarray)):
        raise TypeError(f'{where} must be a list, got {value!r}')
    if kind == Nodetype.ARRAY and len(value) != length:
        raise ValueError(f'{where} must have {length} elements, got {len(value)}')
    inner_kind, inner_spec = inner
    if inner_kind == Nodetype.BASE and inner_spec[0] in _DTYPES:
        base = inner_spec[0]
        if len(value) and any(isinstance(v, str) for v in np.asarray(value, dtype=object)):
            raise TypeError(f'{where} must hold numbers')
        arr = np.asarray(value, dtype=float if base.startswith('float') else None)
        return np.ascontiguousarray(arr.astype(_DTYPES[base], casting='unsafe')) if arr.size \
            else np.zeros(0, dtype=_DTYPES[base])
    if inner_kind == Nodetype.BASE:
        return [_scalar(inner_spec[0], v, f'{where}[{i}]') for i, v in enumerate(value)]
    return [_build(store, inner_spec, v, f'{where}[{i}]') for i, v in enumerate(value)]


def _build(store, msgtype, value, where):
    """Build the rosbags message object of ``msgtype`` from nested dicts (defaults filled)."""
    cls = store.types[msgtype]
    _, fields = store.fielddefs[msgtype]
    value = _plain(value)
    if not isinstance(value, dict):
        value = {name: getattr(value, name) for name, _ in fields if hasattr(value, name)}
    unknown = set(value) - {name for name, _ in fields}
    if unknown:
        raise KeyError(f'{where} has no field(s) {sorted(unknown)}')
    kwargs = {}
    written = getattr(store, 'ilc_defaults', {}).get(msgtype, {})
    for name, node in fields:
        here = f'{where}.{name}'
        if name not in value and name not in written:
            kwargs[name] = _default(store, node, here)
            continue
        if name not in value:
            value = dict(value, **{name: written[name]})
        kind, spec = node
        if kind == Nodetype.BASE:
            kwargs[name] = _scalar(spec[0], value[name], here)
        elif kind == Nodetype.NAME:
            kwargs[name] = _build(store, spec, value[name], here)
        else:
            kwargs[name] = _build_array(store, node, value[name], here)
    return cls(**kwargs)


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
        Where to look for definitions (see :func:`~ilc_ros.bag.definitions.message_definition`).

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
    store = _store(msgtype, message_definition(msgtype, prefix))
    try:
        obj = _build(store, msgtype, msg, msgtype.rsplit('/', 1)[-1])
        return bytes(store.serialize_cdr(obj, msgtype))
    except (TypeError, ValueError, AttributeError, OverflowError, KeyError) as exc:
        text = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        raise BagError(f'cannot encode {type(msg).__name__} as {msgtype}: {text}') from None


@functools.lru_cache(maxsize=None)
def _decoder(msgtype, text):
    schema = Schema(id=1, name=msgtype, encoding='ros2msg', data=text.encode())
    try:
        return DecoderFactory().decoder_for('cdr', schema)
    except Exception as exc:   # noqa: B902 -- the vendored rosidl parser raises many kinds
        raise BagError(f'cannot parse the definition of {msgtype}: {exc}') from None


def decode_message(msgtype, data, definition=None):
    """Decode CDR bytes into an ``mcap_ros2`` message object (fields as attributes).

    Parameters
    ----------
    msgtype : str
        ``pkg/msg/Type``.
    data : bytes
        CDR bytes with encapsulation header.
    definition : str, optional
        Full definition text (default: the definition found under the ament prefixes).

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
    decoder = _decoder(msgtype, definition or message_definition(msgtype))
    try:
        return decoder(bytes(data))
    except Exception as exc:   # noqa: B902 -- struct, unicode and index errors alike
        raise BagError(f'cannot decode {len(data)} bytes as {msgtype}: {exc}') from None
