"""The one module that reads and writes message fields: ndarrays <-> ROS messages.

Times cross this boundary as integer nanoseconds. Every parser raises
:class:`~ilc_ros.core.errors.IlcValueError` (or ``IlcDimensionError``) with a message that names
the problem; nothing half-parsed is returned.
"""

import array
import math

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ilc_ros.core.errors import IlcDimensionError, IlcValueError
from ilc_ros.core.trajectory import Reference

NS = 1_000_000_000


def to_time(ns):
    """builtin_interfaces/Time from integer nanoseconds."""
    ns = int(ns)
    return Time(sec=ns // NS, nanosec=ns % NS)


def to_duration(ns):
    """builtin_interfaces/Duration from integer nanoseconds."""
    ns = int(ns)
    return Duration(sec=ns // NS, nanosec=ns % NS)


def stamp_ns(stamp):
    """Integer nanoseconds of a Time or Duration."""
    return int(stamp.sec) * NS + int(stamp.nanosec)


def seconds_to_ns(seconds):
    """Round seconds to integer nanoseconds."""
    return int(round(float(seconds) * NS))


def clock_msg(ns):
    """rosgraph_msgs/Clock at ``ns``."""
    return Clock(clock=to_time(ns))


def _doubles(values):
    """``array.array('d')``: rosidl's fast path for float64 sequences (no per-element checks)."""
    out = array.array('d')
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


def joint_state_msg(ns, names, position=None, velocity=None, effort=None):
    """sensor_msgs/JointState stamped ``ns``; the arrays are copied."""
    msg = JointState()
    stamp = msg.header.stamp
    stamp.sec, stamp.nanosec = divmod(int(ns), NS)
    msg.name = list(names)
    if position is not None:
        msg.position = _doubles(position)
    if velocity is not None:
        msg.velocity = _doubles(velocity)
    if effort is not None:
        msg.effort = _doubles(effort)
    return msg


class JointStateFiller:
    """Fill one reused JointState per publish (no message construction on the hot path).

    Safe because ``Publisher.publish`` serializes the message before it returns.
    """

    def __init__(self, names):
        self.msg = JointState()
        self.msg.name = list(names)
        self._stamp = self.msg.header.stamp

    def __call__(self, ns, position=None, velocity=None, effort=None):
        """Return the message stamped ``ns`` with the given arrays (others left empty)."""
        msg = self.msg
        self._stamp.sec, self._stamp.nanosec = divmod(int(ns), NS)
        msg.position = _doubles(position) if position is not None else array.array('d')
        msg.velocity = _doubles(velocity) if velocity is not None else array.array('d')
        msg.effort = _doubles(effort) if effort is not None else array.array('d')
        return msg


class ClockFiller:
    """Fill one reused rosgraph_msgs/Clock per publish."""

    def __init__(self):
        self.msg = Clock()

    def __call__(self, ns):
        """Return the message at ``ns``."""
        self.msg.clock.sec, self.msg.clock.nanosec = divmod(int(ns), NS)
        return self.msg


def _order(msg_names, expected, what):
    names = list(msg_names)
    if names == list(expected):
        return None
    if len(names) != len(expected) or set(names) != set(expected):
        unknown = sorted(set(names) - set(expected))
        missing = sorted(set(expected) - set(names))
        raise IlcValueError(f'{what}: joint names {names} do not match {list(expected)}'
                            + (f'; unknown {unknown}' if unknown else '')
                            + (f'; missing {missing}' if missing else ''))
    if len(set(names)) != len(names):
        raise IlcValueError(f'{what}: duplicate joint names {names}')
    return [names.index(n) for n in expected]


def _field(values, n, order, what, field):
    if isinstance(values, array.array) and values.typecode == 'd':
        arr = np.frombuffer(values, dtype=np.float64)
    else:
        arr = np.asarray(values, dtype=float)
    if arr.shape != (n,):
        raise IlcDimensionError(f'{what}: {field} has {arr.size} values for {n} joints')
    if not math.isfinite(arr.sum()) and not np.all(np.isfinite(arr)):
        raise IlcValueError(f'{what}: {field} contains NaN or Inf: {arr.tolist()}')
    return arr if order is None else arr[order]


def parse_joint_state(msg, expected_names, fields=('position', 'velocity'),
                      what='joint state'):
    """Check a JointState and return ``(stamp_ns, {field: ndarray in expected order})``."""
    order = _order(msg.name, expected_names, what)
    n = len(expected_names)
    out = {f: _field(getattr(msg, f), n, order, what, f) for f in fields}
    return stamp_ns(msg.header.stamp), out


def reference_msg(start_ns, names, reference):
    """trajectory_msgs/JointTrajectory of a :class:`Reference`, stamped at the trial start."""
    msg = JointTrajectory()
    msg.header.stamp = to_time(start_ns)
    msg.joint_names = list(names)
    dt_ns = seconds_to_ns(reference.dt)
    q, dq, ddq = reference.q.tolist(), reference.dq.tolist(), reference.ddq.tolist()
    msg.points = [JointTrajectoryPoint(positions=q[k], velocities=dq[k], accelerations=ddq[k],
                                       time_from_start=to_duration(k * dt_ns))
                  for k in range(reference.n_samples)]
    return msg


def parse_reference(msg, expected_names):
    """Return ``(start_ns, dt_ns, Reference)`` from a JointTrajectory; checks the sample grid."""
    what = 'reference'
    order = _order(msg.joint_names, expected_names, what)
    pts = msg.points
    if len(pts) < 2:
        raise IlcValueError(f'{what}: needs >= 2 points; got {len(pts)}')
    dt_ns = stamp_ns(pts[1].time_from_start)
    if dt_ns <= 0:
        raise IlcValueError(f'{what}: non-positive sample time {dt_ns} ns')
    n = len(expected_names)
    times = np.array([stamp_ns(p.time_from_start) for p in pts], dtype=np.int64)
    off = np.nonzero(times != np.arange(len(pts), dtype=np.int64) * dt_ns)[0]
    if len(off):
        k = int(off[0])
        raise IlcValueError(f'{what}: point {k} at {int(times[k])} ns is off the uniform grid '
                            f'of {dt_ns} ns')

    def table(field, optional=False):
        rows = [getattr(p, field) for p in pts]
        lengths = {len(r) for r in rows}
        if optional and lengths == {0}:
            return None
        if lengths != {n}:
            bad = next(k for k, r in enumerate(rows) if len(r) != n)
            raise IlcDimensionError(f'{what}: {field}[{bad}] has {len(rows[bad])} values for '
                                    f'{n} joints')
        arr = np.array(rows, dtype=float)
        if not np.all(np.isfinite(arr)):
            bad = int(np.nonzero(~np.isfinite(arr).all(axis=1))[0][0])
            raise IlcValueError(f'{what}: {field}[{bad}] contains NaN or Inf')
        return arr if order is None else arr[:, order]

    q = table('positions')
    dq = table('velocities')
    ddq = table('accelerations', optional=True)
    if ddq is None:
        ddq = np.full_like(q, np.nan)
    if np.isnan(ddq).any():
        ddq = np.gradient(dq, dt_ns / NS, axis=0)
    return stamp_ns(msg.header.stamp), dt_ns, Reference(dt=dt_ns / NS, q=q, dq=dq, ddq=ddq)


def float_array_msg(values):
    """std_msgs/Float64MultiArray (ros2_control forward-command convention)."""
    return Float64MultiArray(data=np.asarray(values, dtype=float).tolist())


def diagnostic_msg(ns, statuses):
    """Build a DiagnosticArray from ``[(level, name, message, hardware_id, {key: value})]``."""
    arr = DiagnosticArray()
    arr.header.stamp = to_time(ns)
    for level, name, message, hardware_id, values in statuses:
        arr.status.append(DiagnosticStatus(
            level=bytes([int(level)]), name=name, message=message, hardware_id=hardware_id,
            values=[KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]))
    return arr


def _fmt(v):
    if isinstance(v, (list, tuple, np.ndarray)):
        return '[' + ', '.join(_fmt(x) for x in np.asarray(v).reshape(-1).tolist()) + ']'
    if isinstance(v, float):
        return repr(v)
    return str(v)


def parse_values(status):
    """``{key: value}`` of a DiagnosticStatus, numbers and lists of numbers parsed."""
    return {kv.key: parse_value(kv.value) for kv in status.values}


def parse_value(text):
    """Parse a value written by :func:`diagnostic_msg`."""
    text = text.strip()
    if text.startswith('[') and text.endswith(']'):
        inner = text[1:-1].strip()
        return [parse_value(x) for x in inner.split(',')] if inner else []
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def status_level(status):
    """Integer level of a DiagnosticStatus (its ``level`` is a one-byte bytes object)."""
    lvl = status.level
    return lvl[0] if isinstance(lvl, (bytes, bytearray)) else int(lvl)
