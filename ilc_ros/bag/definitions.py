"""ROS 2 message definitions as rosbag2 stores them in MCAP (``ros2msg`` schemas), no rclpy.

The ``.msg`` files are found under the ament prefixes (``$AMENT_PREFIX_PATH``, then
``sys.prefix``, where the PyPI wheels of the ROS 2 interfaces put them). A few types the bags
need that may not be installed (``tf2_msgs/msg/TFMessage``: no PyPI wheel) have their definition
built in (:data:`BUILTIN`), used only when no ``.msg`` file is found.
"""

import functools
import os
from pathlib import Path
import re
import sys

from ilc_ros.core.errors import BagError

_SEPARATOR = '=' * 80
_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'))
_TYPE_RE = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)/(?:msg/)?([A-Za-z][A-Za-z0-9_]*)$')

# The .msg text of tf2_msgs/msg/TFMessage (ROS 2 Jazzy): tf2_msgs has no PyPI wheel, while the
# types it nests (geometry_msgs, std_msgs) come with the common interfaces.
BUILTIN = {('tf2_msgs', 'TFMessage'): 'geometry_msgs/TransformStamped[] transforms\n'}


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
        if (pkg, name) in BUILTIN:
            return BUILTIN[pkg, name]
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
