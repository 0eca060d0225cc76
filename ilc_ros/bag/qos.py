"""QoS profiles as rosbag2 (Jazzy, metadata version 9) writes them, as plain dicts."""

from ilc_ros.core.errors import BagError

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
